"""``m2hri twin check | show | render`` end to end on the real twin."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from m2hri_edge.cli import main


def test_check_accepts_a_gesture_and_prints_the_verdict(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["twin", "check", "wave"]) == 0
    assert "ACCEPTED" in capsys.readouterr().out


def test_check_rejects_with_the_reason_and_exit_code(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["twin", "check", '{"name": "head", "params": {"yaw_rad": 1.6, "pitch_rad": 0.5}}', "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1 and out["reasons"] == ["head_coupling"] and not out["accepted"]


def test_check_from_a_posture_and_a_config(capsys: pytest.CaptureFixture[str]) -> None:
    cfg = str(Path(__file__).resolve().parents[2] / "configs" / "twin-ci.toml")
    assert main(["twin", "check", "wave", "--posture", "Sit", "--config", cfg, "--robot", "Orion"]) == 1
    assert "wrong_posture" in capsys.readouterr().out


def test_check_with_bad_json_exits_with_a_message() -> None:
    with pytest.raises(SystemExit, match="not valid JSON"):
        main(["twin", "check", "{oops"])


def test_show_writes_a_png(tmp_path: Path) -> None:
    cv2 = pytest.importorskip("cv2")
    out = tmp_path / "scene.png"
    assert main(["twin", "show", "--out", str(out), "--size", "160x120"]) == 0
    img = cv2.imread(str(out))
    assert img.shape == (120, 160, 3) and float(np.std(img)) > 5
    head = tmp_path / "head.png"
    assert main(["twin", "show", "--out", str(head), "--camera", "nao-a", "--size", "160x120"]) == 0
    assert head.stat().st_size > 1000


def test_render_turns_a_transcript_into_a_video(tmp_path: Path) -> None:
    cv2 = pytest.importorskip("cv2")
    transcript = tmp_path / "transcript.jsonl"
    agents = [
        {"name": "Nova", "robot_id": "nao_a", "pose": [0.0, 0.5, 0.0], "personality": {}},
        {"name": "Orion", "robot_id": "nao_b", "pose": [0.0, -0.5, 0.0], "personality": {}},
    ]
    records = [
        {"type": "session_start", "turn": 0, "agents": agents, "config": {"twin": {"room_m": [5, 5]}}},
        {"type": "user", "turn": 1, "text": "hello", "user_id": "p"},
        {
            "type": "execution",
            "turn": 1,
            "agent": "Nova",
            "result": {
                "action": {"name": "speak", "params": {"text": "Hi there"}},
                "ok": True,
                "detail": "",
                "duration_s": 1,
            },
        },
        {
            "type": "execution",
            "turn": 1,
            "agent": "Nova",
            "result": {
                "action": {"name": "gesture", "params": {"name": "nod"}},
                "ok": True,
                "detail": "",
                "duration_s": 1.5,
            },
        },
        {
            "type": "execution",
            "turn": 1,
            "agent": "Orion",
            "result": {
                "action": {"name": "gesture", "params": {"name": "wave"}},
                "ok": False,
                "detail": "",
                "duration_s": 0,
            },
        },
        # reported as run, but the twin (robots 1 m apart) rejects it: one frame says so, the render goes on
        {
            "type": "execution",
            "turn": 1,
            "agent": "Orion",
            "result": {"action": {"name": "walk_to", "params": {"x_m": 0.0, "y_m": 1.0}}, "ok": True},
        },
        {"type": "session_end", "turn": 1},
    ]
    transcript.write_text("\n".join(json.dumps(r) for r in records) + "\n", encoding="utf-8")
    out = tmp_path / "video.mp4"
    assert (
        main(["twin", "render", str(transcript), "--out", str(out), "--fps", "5", "--size", "160x120"]) == 0
    )
    cap = cv2.VideoCapture(str(out))
    frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    # 1 still + speech (2 words at 2.5 words/s -> 4 frames at 5 fps) + the nod (1.5 s -> 8 frames) + 1 frame
    # for the walk the twin rejects; the failed wave is skipped
    assert frames == 1 + 4 + 8 + 1


def test_render_of_a_non_transcript_fails_cleanly(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "x.jsonl"
    bad.write_text('{"type": "user", "turn": 1}\n', encoding="utf-8")
    assert main(["twin", "render", str(bad), "--out", str(tmp_path / "v.mp4")]) == 1
    assert "session_start" in capsys.readouterr().err


def test_render_reads_the_room_from_the_config_file_a_transcript_names(tmp_path: Path) -> None:
    from twin.replay import _twin_section, transcript_frames

    cfg = tmp_path / "lab.toml"
    cfg.write_text("[twin]\nroom_m = [3.0, 2.0]\nuser_pose = [1.0, 0.0, 3.14159]\n", encoding="utf-8")
    transcript = tmp_path / "t.jsonl"
    start = {
        "type": "session_start",
        "turn": 0,
        "config": str(cfg),
        "agents": [{"name": "Nova", "robot_id": "a"}],
    }
    transcript.write_text(json.dumps(start) + "\n", encoding="utf-8")
    assert _twin_section(str(cfg), transcript)["room_m"] == [3.0, 2.0]
    assert _twin_section({"twin": {"room_m": [4, 4]}}, transcript) == {"room_m": [4, 4]}
    assert _twin_section("missing.toml", transcript) == {}
    frames = list(transcript_frames(transcript, width=64, height=48))
    assert len(frames) == 1 and frames[0][0].shape == (48, 64, 3)


def test_the_benchmark_script_runs(capsys: pytest.CaptureFixture[str]) -> None:
    from twin import bench

    assert bench.main(["--repeats", "2"]) == 0
    out = capsys.readouterr().out
    assert "gesture wave" in out and "head camera 320x240" in out and "Peak RSS" in out
