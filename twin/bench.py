"""Benchmarks of the twin: validation time per action, render time per frame, peak memory.

Run ``python -m twin.bench`` (pin it to one core with ``taskset -c 0`` to measure the one-core target);
it prints a Markdown table for docs/BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import math
import resource
import time
from collections.abc import Callable

import numpy as np

from twin.state import RobotState
from twin.validator import validate
from twin.world import UserSpec, World


def _percentiles(fn: Callable[[], object], repeats: int) -> tuple[float, float, float]:
    fn()  # warm up caches
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    p50, p90, p99 = np.percentile(np.array(times) * 1000.0, [50, 90, 99])
    return float(p50), float(p90), float(p99)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=50)
    args = parser.parse_args(argv)

    t0 = time.perf_counter()
    world = World(
        robots={"nao-a": (0.0, 0.4, 0.0), "nao-b": (0.0, -0.4, 0.0)}, user=UserSpec((1.2, 0.0, math.pi))
    )
    build_s = time.perf_counter() - t0
    lim = world.limits
    standing = RobotState.in_posture("nao-a", world.behaviours, "StandInit", (0.0, 0.4, 0.0))
    rows: list[tuple[str, float, tuple[float, float, float]]] = []
    cases = {
        "gesture wave (3.2 s)": {"name": "gesture", "params": {"name": "wave"}},
        "gesture hands_on_hips (3.2 s)": {"name": "gesture", "params": {"name": "hands_on_hips"}},
        "gesture bow (2.9 s)": {"name": "gesture", "params": {"name": "bow"}},
        "gesture nod (1.5 s)": {"name": "gesture", "params": {"name": "nod"}},
        "posture StandInit -> Sit (4.3 s)": {"name": "posture", "params": {"name": "Sit"}},
        "head (1.0 s)": {"name": "head", "params": {"yaw_rad": 0.5, "pitch_rad": -0.2, "duration_s": 1.0}},
        "walk_to": {"name": "walk_to", "params": {"x_m": -0.5, "y_m": 0.3, "theta_rad": 0.5}},
        "speak": {"name": "speak", "params": {"text": "Hello there, how are you today?"}},
    }
    for label, action in cases.items():
        verdict = validate(action, standing, lim, world)
        assert verdict.accepted, verdict.detail
        # the default binds this case's action (mypy cannot infer a lambda with defaults)
        stats = _percentiles(
            lambda a=action: validate(a, standing, lim, world), args.repeats  # type: ignore[misc]
        )
        rows.append((label, verdict.duration_s, stats))

    world.ensure_scene()
    render = {
        "scene 640x480": lambda: world.scene_image(640, 480),
        "scene 320x240": lambda: world.scene_image(320, 240),
        "head camera 320x240": lambda: world.head_camera("nao-a", 320, 240),
    }
    render_rows = [(label, _percentiles(fn, max(2, args.repeats // 3))) for label, fn in render.items()]
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    world.close()

    print(f"World build (model parse, two NAO bodies loaded later): {build_s * 1000:.0f} ms\n")
    print("| action | action duration s | validate p50 ms | p90 ms | p99 ms | x real time (p50) |")
    print("|---|---|---|---|---|---|")
    for label, duration, (p50, p90, p99) in rows:
        print(
            f"| {label} | {duration:.2f} | {p50:.2f} | {p90:.2f} | {p99:.2f} | {duration * 1000 / p50:.0f} |"
        )
    print("\n| frame | p50 ms | p90 ms | p99 ms |")
    print("|---|---|---|---|")
    for label, (p50, p90, p99) in render_rows:
        print(f"| {label} | {p50:.1f} | {p90:.1f} | {p99:.1f} |")
    print(f"\nPeak RSS of the process (World with scene, two robots, user): {rss_mb:.0f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
