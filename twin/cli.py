"""``m2hri twin check | show | render``: check an action, render a still, turn a transcript into a video."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any


def register(subparsers: Any) -> None:
    """Adds the ``twin`` command group to the ``m2hri`` parser."""
    twin = subparsers.add_parser("twin", help="the PyBullet digital twin: check, show, render")
    sub = twin.add_subparsers(dest="twin_command", metavar="SUBCOMMAND")

    check = sub.add_parser("check", help="validate one action (a gesture name or an action as JSON)")
    check.add_argument(
        "action",
        help='a gesture name such as "wave", a posture such as "Sit", or JSON '
        '{"name": "head", "params": {"yaw_rad": 0.5, "pitch_rad": 0.1}}',
    )
    check.add_argument("--posture", default="StandInit", help="the posture the robot starts in")
    check.add_argument(
        "--config", help="an m2hri config (room, user and robot poses); default: built-in layout"
    )
    check.add_argument("--robot", help="which robot (robot_id or agent name); default: the first")
    check.add_argument("--json", action="store_true", help="print the verdict as JSON")
    check.set_defaults(func=_check)

    show = sub.add_parser("show", help="render a still of the scene (or one robot's head camera)")
    show.add_argument("--out", required=True, help="PNG file to write")
    show.add_argument("--config", help="an m2hri config; default: built-in layout")
    show.add_argument(
        "--camera", default="overview", help="overview, side, or a robot id / agent name for its head camera"
    )
    show.add_argument("--size", default="640x480", help="WIDTHxHEIGHT")
    show.set_defaults(func=_show)

    render = sub.add_parser("render", help="turn a session transcript into a video with subtitles")
    render.add_argument("transcript", help="runs/<timestamp>/transcript.jsonl")
    render.add_argument("--out", required=True, help="video file to write (.mp4)")
    render.add_argument("--fps", type=float, default=10.0)
    render.add_argument("--size", default="480x360", help="WIDTHxHEIGHT")
    render.set_defaults(func=_render)
    twin.set_defaults(func=lambda args: (twin.print_help(), 2)[1])


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SystemExit(f"--size must look like 640x480, got {text!r}") from None
    return w, h


_DEFAULT_ROBOTS = {"nao-a": (0.0, 0.4, 0.0), "nao-b": (0.0, -0.4, 0.0)}


def _world(config: str | None, **kwargs: Any) -> tuple[Any, dict[str, str]]:
    """A World from a config file (agent name -> robot id map too), or the built-in two-robot layout."""
    from twin.world import UserSpec, World, world_from_settings

    if config:
        from m2hri_wire.settings import ConfigError, load_robot_side
        from twin.library import check_posture

        cfg = load_robot_side(config)
        problem = check_posture(cfg.twin.initial_posture)
        if problem:
            raise ConfigError(f"{cfg.source}: {problem}")
        world = world_from_settings(cfg.twin, {a.robot_id: a.pose for a in cfg.agents}, **kwargs)
        return world, {a.name: a.robot_id for a in cfg.agents}
    return World(robots=_DEFAULT_ROBOTS, user=UserSpec((1.2, 0.0, math.pi), 1.2), **kwargs), {}


def _parse_action(text: str, behaviours: Any) -> dict[str, Any]:
    text = text.strip()
    if text.startswith("{"):
        try:
            action = json.loads(text)
        except json.JSONDecodeError as exc:
            raise SystemExit(f"the action is not valid JSON: {exc}") from None
        if not isinstance(action, dict):
            raise SystemExit("the action JSON must be an object with name and params")
        return action
    if text in behaviours.postures:
        return {"name": "posture", "params": {"name": text}}
    return {"name": "gesture", "params": {"name": text}}


def _check(args: argparse.Namespace) -> int:
    from twin.state import RobotState
    from twin.validator import validate

    world, names = _world(args.config, initial_posture=args.posture, gaze_at_user=False)
    with world:
        robot = names.get(args.robot, args.robot) if args.robot else world.robot_ids[0]
        state = world.state(robot)
        if state.posture != args.posture:
            state = RobotState.in_posture(robot, world.behaviours, args.posture, state.pose)
        action = _parse_action(args.action, world.behaviours)
        verdict = validate(action, state, world.limits, world)
    if args.json:
        print(json.dumps({"action": action, **verdict.to_dict()}, ensure_ascii=False))
    else:
        status = "ACCEPTED" if verdict.accepted else "REJECTED " + ",".join(verdict.reasons)
        print(f"{status}  {verdict.detail}  ({verdict.duration_s:.2f} s)")
    return 0 if verdict.accepted else 1


def _show(args: argparse.Namespace) -> int:
    from twin.render import save_png

    w, h = _size(args.size)
    world, names = _world(args.config)
    with world:
        if args.camera in ("overview", "side"):
            image = world.scene_image(w, h, args.camera)
        else:
            image = world.head_camera(names.get(args.camera, args.camera), w, h)
        save_png(args.out, image)
    print(f"wrote {args.out} ({w}x{h})")
    return 0


def _render(args: argparse.Namespace) -> int:
    from twin.replay import render_transcript

    w, h = _size(args.size)
    try:
        frames = render_transcript(args.transcript, args.out, fps=args.fps, width=w, height=h)
    except (OSError, ValueError, RuntimeError) as exc:
        print(f"m2hri twin render: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {args.out}: {frames} frames at {args.fps:g} fps")
    return 0
