"""Joint trajectories: keyframes joined by smooth (cubic ease-in/ease-out) segments.

Between keyframes each joint follows ``q0 + (q1 - q0) * (3u^2 - 2u^3)``, the profile NAOqi's
``angleInterpolation`` approximates: it starts and stops at rest, and its peak speed is 1.5 times the
segment's mean speed, which is what the velocity check uses. The same code plans a trajectory for the
validator and plays it back in the mirror, so what is checked is what is shown.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from twin.library import NAO_JOINTS, Behaviours, Gesture, Support

PEAK_SPEED_FACTOR = 1.5
_INDEX = {name: i for i, name in enumerate(NAO_JOINTS)}


def to_vector(joints: Mapping[str, float]) -> np.ndarray:
    """Joint mapping -> vector in :data:`NAO_JOINTS` order (every joint must be present)."""
    return np.array([joints[name] for name in NAO_JOINTS], dtype=float)


def to_mapping(q: np.ndarray) -> dict[str, float]:
    return {name: float(v) for name, v in zip(NAO_JOINTS, q, strict=True)}


@dataclass(frozen=True)
class Trajectory:
    """Keyframe times (first is 0, the start state) and joint vectors, with the support of each segment."""

    times: np.ndarray  # (k,)
    q: np.ndarray  # (k, len(NAO_JOINTS))
    support: tuple[Support, ...]  # (k - 1,)

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])

    @property
    def final(self) -> np.ndarray:
        return self.q[-1]

    def segment_peak_speed(self) -> np.ndarray:
        """(k - 1, joints) peak speed of each joint in each segment, rad/s."""
        dt = np.diff(self.times)[:, None]
        return PEAK_SPEED_FACTOR * np.abs(np.diff(self.q, axis=0)) / dt

    def at(self, t: float) -> np.ndarray:
        """The joint vector at time ``t`` (clamped to the trajectory)."""
        if t <= 0.0:
            return self.q[0]
        if t >= self.times[-1]:
            return self.q[-1]
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        u = (t - self.times[i]) / (self.times[i + 1] - self.times[i])
        s = u * u * (3.0 - 2.0 * u)
        return self.q[i] + (self.q[i + 1] - self.q[i]) * s

    def samples(self, max_dt_s: float) -> tuple[np.ndarray, np.ndarray, list[Support]]:
        """Times, joint vectors and supports at every keyframe and at most ``max_dt_s`` apart between them."""
        times: list[float] = [0.0]
        supports: list[Support] = [self.support[0] if self.support else "feet"]
        for i in range(len(self.times) - 1):
            t0, t1 = float(self.times[i]), float(self.times[i + 1])
            n = max(1, int(np.ceil((t1 - t0) / max_dt_s - 1e-9)))
            for k in range(1, n + 1):
                times.append(t0 + (t1 - t0) * k / n)
                supports.append(self.support[i])
        qs = np.array([self.at(t) for t in times])
        return np.array(times), qs, supports


def stretch_segment(times: list[float], qs: list[np.ndarray], index: int, max_speed: np.ndarray) -> None:
    """Lengthens segment ``index`` (and shifts later keyframes) so its peak speed stays under
    ``max_speed``."""
    dt = times[index + 1] - times[index]
    need = float(np.max(PEAK_SPEED_FACTOR * np.abs(qs[index + 1] - qs[index]) / max_speed))
    if need > dt:
        shift = need - dt
        for k in range(index + 1, len(times)):
            times[k] += shift


def gesture_trajectory(
    gesture: Gesture, start: np.ndarray, approach_speed: np.ndarray | None = None
) -> Trajectory:
    """Resolves ``gesture``'s keyframes from the start vector.

    Args:
        gesture: the gesture.
        start: joint vector where it begins.
        approach_speed: when given, the first segment is slowed to stay under these speeds (moving from
            wherever the robot is to the first keyframe); later segments keep the gesture's timing.
    """
    times = [0.0]
    qs = [start.copy()]
    moved = [_INDEX[j] for j in sorted(gesture.joints)]
    current = start.copy()
    for frame in gesture.keyframes:
        target = current.copy()
        if frame.rest:
            target[moved] = start[moved]
        for name, value in frame.joints.items():
            i = _INDEX[name]
            target[i] = start[i] + value if name in gesture.relative else value
        times.append(frame.t_s)
        qs.append(target)
        current = target
    if approach_speed is not None and len(times) > 1:
        stretch_segment(times, qs, 0, approach_speed)
    # a repeated literal is typed tuple[str, ...], not the Support literal
    return Trajectory(
        np.array(times),
        np.array(qs),
        ("feet",) * (len(times) - 1),  # type: ignore[arg-type]
    )


def head_trajectory(start: np.ndarray, yaw_rad: float, pitch_rad: float, duration_s: float) -> Trajectory:
    """Head turn to (yaw, pitch) in ``duration_s``; the rest of the body holds still."""
    end = start.copy()
    end[_INDEX["HeadYaw"]] = yaw_rad
    end[_INDEX["HeadPitch"]] = pitch_rad
    return Trajectory(np.array([0.0, duration_s]), np.array([start, end]), ("feet",))


def posture_trajectory(
    behaviours: Behaviours,
    start: np.ndarray,
    start_posture: str | None,
    goal: str,
    max_speed: np.ndarray,
) -> Trajectory:
    """The move from ``start`` to posture ``goal`` along the library's transition graph.

    From an unknown posture the robot first settles into the nearest posture (in joint space), as NAOqi's
    goToPosture does. Every segment is slowed where needed to stay under ``max_speed``.
    """
    if goal not in behaviours.postures:
        raise KeyError(f"unknown posture {goal!r}; postures are {', '.join(sorted(behaviours.postures))}")
    if start_posture not in behaviours.postures:
        start_posture = min(
            behaviours.postures,
            key=lambda n: float(np.sum(np.abs(to_vector(behaviours.postures[n].joints) - start))),
        )
    times = [0.0]
    qs = [start.copy()]
    supports: list[Support] = []
    # first settle into the start posture exactly (the head or arms may have moved since)
    settle = to_vector(behaviours.postures[start_posture].joints)  # type: ignore[index]  # a posture by now
    if not np.allclose(settle, start, atol=1e-6):
        times.append(0.5)
        qs.append(settle)
        supports.append(behaviours.postures[start_posture].support)  # type: ignore[index]  # a posture by now
    for tr, forward in behaviours.route(start_posture, goal):  # type: ignore[arg-type]  # a posture by now
        end = tr.b if forward else tr.a
        via: Sequence[Mapping[str, float]] = tr.via if forward else tr.via[::-1]
        targets: list[Mapping[str, float]] = list(via)
        targets.append(dict(behaviours.postures[end].joints))
        step = tr.duration_s / len(targets)
        for tgt in targets:
            times.append(times[-1] + step)
            qs.append(to_vector({**to_mapping(qs[-1]), **tgt}))
            supports.append(tr.support)
    for i in range(len(times) - 1):
        stretch_segment(times, qs, i, max_speed)
    if len(times) == 1:
        # already there: a zero-motion trajectory of one short segment keeps callers uniform
        times.append(0.1)
        qs.append(start.copy())
        supports.append(behaviours.postures[goal].support)
    return Trajectory(np.array(times), np.array(qs), tuple(supports))


def straight_line(
    start: np.ndarray, end: np.ndarray, duration_s: float, support: Support = "feet"
) -> Trajectory:
    """A single-segment trajectory (used by tests and the mirror for direct joint moves)."""
    return Trajectory(np.array([0.0, duration_s]), np.array([start, end]), (support,))
