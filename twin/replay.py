"""A session transcript replayed in a fresh twin, as frames or an mp4 video with subtitles.

``m2hri twin render <transcript.jsonl> --out video.mp4`` replays a session transcript in the twin and writes
a video of both robots acting, with what they say as subtitles (OpenCV writes the file; install the vision
extra).
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twin.mirror import Mirror, MirrorError
from twin.world import UserSpec, World


@dataclass(frozen=True)
class _Event:
    turn: int
    agent: str
    action: dict[str, Any]


def _read_transcript(path: Path) -> tuple[dict[str, Any], list[_Event]]:
    start: dict[str, Any] | None = None
    events: list[_Event] = []
    with path.open(encoding="utf-8") as fh:
        for n, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}:{n}: not JSON: {exc}") from None
            if not isinstance(rec, dict):
                raise ValueError(f"{path}:{n}: expected an object")
            kind = rec.get("type")
            if kind == "session_start" and start is None:
                start = rec
            elif kind == "execution":
                result = rec.get("result") or {}
                action = result.get("action")
                if isinstance(action, dict) and result.get("ok", True):
                    events.append(_Event(int(rec.get("turn", 0)), str(rec.get("agent", "")), action))
    if start is None:
        raise ValueError(f"{path}: no session_start record; is this a session transcript?")
    return start, events


def _twin_section(config: Any, transcript: Path) -> dict[str, Any]:
    """The [twin] settings of a session: inline in the transcript, or in the config file it names."""
    if isinstance(config, dict):
        return dict(config.get("twin") or {})
    if isinstance(config, str) and config:
        for candidate in (Path(config), transcript.parent / config):
            if candidate.is_file():
                try:
                    return dict(tomllib.loads(candidate.read_text(encoding="utf-8")).get("twin") or {})
                except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
                    break
    return {}


def _subtitle(frame: np.ndarray, text: str, cv2: Any) -> np.ndarray:
    out = frame.copy()
    h, w = out.shape[:2]
    words = text.split()
    lines: list[str] = []
    line = ""
    for word in words:
        if len(line) + len(word) + 1 > max(20, w // 11):
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    if line:
        lines.append(line)
    lines = lines[-3:]
    y = h - 14 - 22 * (len(lines) - 1)
    for ln in lines:
        cv2.putText(out, ln, (12, y), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 4, cv2.LINE_AA)
        cv2.putText(out, ln, (12, y), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
        y += 22
    return out


def transcript_frames(
    transcript: str | Path, fps: float = 10.0, width: int = 480, height: int = 360, speech_wps: float = 2.5
) -> Iterator[tuple[np.ndarray, str]]:
    """Replays a transcript's executed actions in a fresh World; yields (frame, subtitle) at ``fps``."""
    path = Path(transcript)
    start, events = _read_transcript(path)
    agents = start.get("agents") or []
    robots: dict[str, tuple[float, float, float]] = {}
    robot_of: dict[str, str] = {}
    for a in agents:
        pose = tuple(float(v) for v in (a.get("pose") or (0.0, 0.0, 0.0)))
        robots[str(a.get("robot_id", a.get("name")))] = pose  # type: ignore[assignment]
        robot_of[str(a.get("name"))] = str(a.get("robot_id", a.get("name")))
    twin_cfg = _twin_section(start.get("config"), path)
    room = tuple(twin_cfg.get("room_m", (6.0, 6.0)))
    user_pose = tuple(twin_cfg.get("user_pose", (1.2, 0.0, math.pi)))
    user = UserSpec(user_pose, float(twin_cfg.get("user_face_height_m", 1.2)))
    with World(room_m=room, robots=robots, user=user) as world:
        world.ensure_scene()
        mirror = Mirror(world)
        dt = 1.0 / fps
        yield world.scene_image(width, height), ""
        for ev in events:
            robot = robot_of.get(ev.agent, ev.agent)
            if robot not in robots:
                continue
            name = ev.action.get("name")
            params = ev.action.get("params") or {}
            if name == "speak":
                text = f"{ev.agent}: {params.get('text', '')}"
                n = max(1, int(len(str(params.get("text", "")).split()) / speech_wps * fps))
                frame = world.scene_image(width, height)
                for _ in range(n):
                    yield frame, text
                continue
            try:
                for _ in mirror.play(robot, ev.action, frame_dt_s=dt):
                    yield world.scene_image(width, height), f"[{ev.agent} {name}]"
            except MirrorError as exc:
                # the transcript says it ran, but the twin's state disagrees: show that instead of stopping
                yield (
                    world.scene_image(width, height),
                    f"[{ev.agent} {name}: not shown, {exc.verdict.reasons}]",
                )


def render_transcript(
    transcript: str | Path, out: str | Path, fps: float = 10.0, width: int = 480, height: int = 360
) -> int:
    """Writes the transcript's video to ``out`` (mp4); returns the number of frames."""
    try:
        import cv2
    except ImportError as exc:
        raise RuntimeError("writing a video needs OpenCV: pip install 'm2hri-edge[vision]'") from exc
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fourcc = cv2.VideoWriter_fourcc(*"mp4v")  # type: ignore[attr-defined]  # missing from cv2's stubs
    writer = cv2.VideoWriter(str(out), fourcc, fps, (width, height))
    if not writer.isOpened():
        raise RuntimeError(f"OpenCV cannot write {out}")
    count = 0
    try:
        for frame, text in transcript_frames(transcript, fps, width, height):
            if text:
                frame = _subtitle(frame, text, cv2)
            writer.write(np.ascontiguousarray(frame[:, :, ::-1]))
            count += 1
    finally:
        writer.release()
    return count
