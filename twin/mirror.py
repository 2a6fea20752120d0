"""The mirror: replays executed actions in the twin so its state tracks the robots.

Each action is planned with the validator's own trajectory code, so the mirror shows exactly what was
checked. :meth:`Mirror.apply` jumps to the end state (what the gate and executor need); :meth:`Mirror.play`
steps through the motion for rendering.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

from twin.state import RobotState
from twin.trajectory import to_mapping
from twin.validator import Verdict, validate
from twin.world import World


class MirrorError(RuntimeError):
    """An action could not be mirrored because the twin rejects it; ``verdict`` says why."""

    def __init__(self, robot_id: str, action: Mapping[str, Any], verdict: Verdict) -> None:
        super().__init__(
            f"{robot_id}: {action.get('name')} rejected ({', '.join(verdict.reasons)}): {verdict.detail}"
        )
        self.verdict = verdict


class Mirror:
    """Applies actions to a :class:`World`'s robot states."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.history: list[tuple[str, dict[str, Any], float]] = []

    def state(self, robot_id: str) -> RobotState:
        return self.world.state(robot_id)

    def _verdict(self, robot_id: str, action: Mapping[str, Any]) -> Verdict:
        verdict = validate(action, self.world.state(robot_id), self.world.limits, self.world)
        if not verdict.accepted or verdict.end_state is None:
            raise MirrorError(robot_id, action, verdict)
        return verdict

    def apply(self, robot_id: str, action: Mapping[str, Any]) -> Verdict:
        """Validates ``action`` from the robot's current state and moves the twin to its end state.

        Raises:
            MirrorError: the action is rejected (the state is unchanged).
        """
        with self.world.lock:
            verdict = self._verdict(robot_id, action)
            assert verdict.end_state is not None
            self.world.set_state(verdict.end_state)
            self.history.append((robot_id, dict(action), verdict.duration_s))
            return verdict

    def play(self, robot_id: str, action: Mapping[str, Any], frame_dt_s: float = 0.1) -> Iterator[float]:
        """Like :meth:`apply`, but sets the intermediate states every ``frame_dt_s``; yields each time.

        The caller renders between yields. The end state is set before the last yield.
        """
        if not frame_dt_s > 0:
            raise ValueError(f"frame_dt_s must be positive, got {frame_dt_s!r}")
        with self.world.lock:
            start = self.world.state(robot_id)
            verdict = self._verdict(robot_id, action)
        end = verdict.end_state
        assert end is not None
        n = max(1, math.ceil(verdict.duration_s / frame_dt_s))
        traj = verdict.trajectory
        for k in range(1, n):
            t = k * frame_dt_s
            u = t / verdict.duration_s
            if traj is not None:
                state = start.with_joints(to_mapping(traj.at(t)))
            else:
                state = start
            if end.pose != start.pose:
                state = state.with_pose(_lerp_pose(start.pose, end.pose, u))
            self.world.set_state(state)
            yield t
        self.world.set_state(end)
        self.history.append((robot_id, dict(action), verdict.duration_s))
        yield verdict.duration_s


def _lerp_pose(
    a: tuple[float, float, float], b: tuple[float, float, float], u: float
) -> tuple[float, float, float]:
    s = u * u * (3.0 - 2.0 * u)
    dth = math.atan2(math.sin(b[2] - a[2]), math.cos(b[2] - a[2]))
    p = np.array(a[:2]) + (np.array(b[:2]) - np.array(a[:2])) * s
    return (float(p[0]), float(p[1]), a[2] + dth * s)
