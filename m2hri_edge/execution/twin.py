"""The twin in the loop: a gate that validates and approves policies, and an executor that mirrors them.

:class:`TwinGate` builds the twin's World from the app config (room, user, each agent's robot and pose) and
reviews a policy's actions in order, each against the state the previous one leaves, so a gesture after a
posture change is checked from the new posture. Accepted actions get an approval nao_client can verify.
:class:`TwinExecutor` is the executor of twin-only mode: it mirrors accepted actions into the World (the
twin *is* the robot there) and serves each robot's head-camera frame to perception.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from m2hri_edge.config import AppConfig
from m2hri_edge.execution.activity import SpeechActivity, speaking
from m2hri_edge.types import Action, ExecutionResult
from twin.approval import approve
from twin.mirror import Mirror
from twin.state import RobotState
from twin.validator import Verdict, validate
from twin.world import World, world_from_settings

ActionLike = Action | Mapping[str, Any]


def _as_dict(action: ActionLike) -> dict[str, Any]:
    if isinstance(action, Action):
        return action.to_dict()
    if isinstance(action, Mapping):
        return {"name": action.get("name"), "params": dict(action.get("params") or {})}
    raise TypeError(f"an action must be an Action or a mapping, got {type(action).__name__}")


def world_from_config(cfg: AppConfig) -> World:
    """The twin's World for ``cfg``: its room, its user, every agent's robot at its pose."""
    return world_from_settings(cfg.twin, {a.robot_id: a.pose for a in cfg.agents})


class TwinGate:
    """Validates each policy against the twin and approves what passes.

    Args:
        cfg: the app config.
        approval_key: the HMAC key shared with nao_client (at least 16 bytes); a random per-session key
            when None (fine for twin-only runs, where nothing verifies it outside this process).
        world: an existing World to use instead of building one from ``cfg``.
    """

    def __init__(self, cfg: AppConfig, approval_key: bytes | None = None, world: World | None = None) -> None:
        self.cfg = cfg
        self.approval_key = approval_key if approval_key is not None else os.urandom(32)
        self.world = world if world is not None else world_from_config(cfg)
        self._owns_world = world is None
        self.mirror = Mirror(self.world)
        self._robot_of = {a.name: a.robot_id for a in cfg.agents}

    def robot_id(self, agent_or_robot: str) -> str:
        """The robot id of an agent name (a robot id is returned as is)."""
        if agent_or_robot in self._robot_of:
            return self._robot_of[agent_or_robot]
        if agent_or_robot in self.world.robot_ids:
            return agent_or_robot
        raise KeyError(
            f"unknown agent or robot {agent_or_robot!r}; agents are {', '.join(self._robot_of)}, "
            f"robots are {', '.join(self.world.robot_ids)}"
        )

    def review(
        self, robot_id: str, actions: Iterable[ActionLike], start: RobotState | None = None
    ) -> list[tuple[Verdict, dict[str, Any] | None]]:
        """Validates ``actions`` in order for ``robot_id`` (an agent name works too).

        Each action is checked from the state the previous accepted one leaves; a rejected action leaves the
        state unchanged for the next. The first is checked from ``start`` (the end state of an earlier
        accepted verdict, for actions dispatched one at a time), else from the robot's current state.
        The twin's own state is not changed (the executor mirrors what runs).

        Returns:
            One (verdict, approval or None) per action.
        """
        robot = self.robot_id(robot_id)
        world = self.world
        out: list[tuple[Verdict, dict[str, Any] | None]] = []
        with world.lock:
            state = start if start is not None else world.state(robot)
            for action in actions:
                try:
                    wire = _as_dict(action)
                except TypeError as exc:
                    out.append((Verdict(False, ("bad_params",), str(exc)), None))
                    continue
                verdict = validate(wire, state, world.limits, world)
                approval = None
                if verdict.accepted and verdict.end_state is not None:
                    state = verdict.end_state
                    approval = approve(robot, wire, key=self.approval_key, ttl_s=self.cfg.twin.approval_ttl_s)
                out.append((verdict, approval))
        return out

    def commit(self, robot_id: str, verdict: Verdict) -> None:
        """Advances the twin to the state an accepted action leaves, once the robot has run it.

        The bridge's executor calls this after nao_client reports success, so the next review starts from
        where the real robot is; in twin-only mode :class:`TwinExecutor` does it itself.
        """
        if not verdict.accepted or verdict.end_state is None:
            raise ValueError(f"only an accepted verdict can be committed, got {verdict.reasons}")
        robot = self.robot_id(robot_id)
        if verdict.end_state.robot_id != robot:
            raise ValueError(f"the verdict is for robot {verdict.end_state.robot_id!r}, not {robot!r}")
        self.world.set_state(verdict.end_state)

    def head_camera(self, agent_or_robot: str, width: int = 320, height: int = 240) -> np.ndarray:
        """The robot's top head-camera view, (height, width, 3) uint8 RGB."""
        return self.world.head_camera(self.robot_id(agent_or_robot), width, height)

    def close(self) -> None:
        if self._owns_world:
            self.world.close()

    def __enter__(self) -> TwinGate:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class TwinExecutor:
    """Executes actions in the twin only (twin-only mode): validate, then mirror.

    Args:
        gate: the gate whose World is mirrored (shared, so review and execution see one state).
        realtime: sleep for each action's duration, so a watcher sees real timing.
        speech_activity: told when each speak action starts and ends (the microphone's
            ``SpeechInput``, so the robot's voice goes to barge-in detection); settable later.
    """

    def __init__(
        self, gate: TwinGate, realtime: bool = False, speech_activity: SpeechActivity | None = None
    ) -> None:
        self.gate = gate
        self.realtime = realtime
        self.speech_activity = speech_activity
        self._stop = threading.Event()
        self.stops = 0

    @classmethod
    def from_config(cls, cfg: AppConfig, realtime: bool = False) -> TwinExecutor:
        return cls(TwinGate(cfg), realtime=realtime)

    def execute(self, agent: str, action: Action) -> ExecutionResult:
        """Validates ``action`` from the robot's current twin state and mirrors it when accepted."""
        start = time.perf_counter()
        try:
            robot = self.gate.robot_id(agent)
            wire = _as_dict(action)
        except (KeyError, TypeError) as exc:
            return ExecutionResult(agent, action, ok=False, detail=str(exc), reasons=("bad_params",))
        self._stop.clear()
        with self.gate.world.lock:
            verdict = validate(wire, self.gate.world.state(robot), self.gate.world.limits, self.gate.world)
            if not verdict.accepted or verdict.end_state is None:
                return ExecutionResult(
                    agent, action, ok=False, detail=verdict.detail, duration_s=0.0, reasons=verdict.reasons
                )
            self.gate.world.set_state(verdict.end_state)
            self.gate.mirror.history.append((robot, wire, verdict.duration_s))
        with speaking(self.speech_activity, agent, str(wire["name"])):
            if self.realtime:
                self._stop.wait(verdict.duration_s)
        elapsed = time.perf_counter() - start
        return ExecutionResult(
            agent,
            action,
            ok=True,
            detail=f"twin: {verdict.detail}",
            duration_s=max(verdict.duration_s, elapsed),
        )

    def execute_approved(
        self, agent: str, action: Action, approval: Mapping[str, Any] | None
    ) -> ExecutionResult:
        """Runs ``action`` as :meth:`execute` does: the twin re-validates it, so the approval adds nothing."""
        return self.execute(agent, action)

    def stop(self) -> None:
        """Stops a realtime wait now; the twin itself has no motion in flight."""
        self.stops += 1
        self._stop.set()

    def head_camera(self, agent_or_robot: str, width: int = 320, height: int = 240) -> np.ndarray:
        """The robot's top head-camera view, for perception in twin-only mode."""
        return self.gate.head_camera(agent_or_robot, width, height)

    def states(self) -> Mapping[str, Any]:
        """Each robot's twin state as plain data (for the transcript or a UI)."""
        return {rid: s.to_dict() for rid, s in self.gate.world.states().items()}


__all__: Sequence[str] = ("TwinGate", "TwinExecutor", "world_from_config")
