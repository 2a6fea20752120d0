"""Defence in depth in nao_client: the twin's approval must be valid, and the twin's validator must agree.

The controller's twin approves each action with an HMAC (:mod:`twin.approval`) that names the
robot and the action's hash and expires. nao_client checks that approval on arrival, then, just
before running each action, runs the twin's pure validator itself against its own model of the
robot (a validation-only :class:`twin.world.World` built from the same config), and advances that
model after the action ran. So neither a forged command nor a controller whose twin is out of date
makes a robot do something the twin would refuse now. Each approval runs once, across restarts too
(:mod:`nao_client.used_approvals`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nao_client.used_approvals import UsedApprovals


class GuardError(RuntimeError):
    """The guard cannot be set up."""


@dataclass(frozen=True)
class Refusal:
    """Why the guard refused: ``code`` is a bridge reason code, ``reasons`` the validator's codes."""

    code: str
    detail: str
    reasons: tuple[str, ...] = ()


class Guard:
    """Checks approvals and re-validates actions against nao_client's own twin model.

    Args:
        approval_key: the HMAC key the controller's twin signs with.
        world: a validation-only twin World holding the served robots.
        clock: wall-clock time source (tests pass a fake).
        used: the approvals already executed (default: in memory only, for tests).
    """

    def __init__(
        self,
        approval_key: bytes,
        world: Any,
        clock: Callable[[], float] = time.time,
        max_used: int = 65536,
        used: UsedApprovals | None = None,
    ) -> None:
        self._key = approval_key
        self._world = world
        self._clock = clock
        self._lock = threading.Lock()
        self._pending: dict[str, Any] = {}
        # an approval covers one execution, not every command that carries it
        self._used = used if used is not None else UsedApprovals(None, clock, max_used)

    @classmethod
    def from_config(cls, cfg: Any, robots: Sequence[str], approval_key: bytes) -> Guard:
        """A guard whose model is the twin World built from the same config as the controller's gate.

        Used approvals are kept in ``bridge.state_dir`` beside the command journal.

        Raises:
            GuardError: the state folder cannot be written.
        """
        from twin.world import world_from_settings

        state = Path(cfg.bridge.state_dir)
        try:
            used = UsedApprovals(state / f"approvals-{'-'.join(sorted(robots))}.log")
        except OSError as exc:
            raise GuardError(
                f"bridge.state_dir {str(state)!r}: cannot write the record of used approvals: {exc}"
            ) from None
        try:
            world = world_from_settings(cfg.twin, {a.robot_id: a.pose for a in cfg.agents})
            return cls(approval_key, world, used=used)
        except BaseException:
            used.close()
            raise

    def check_approval(
        self, robot_id: str, action: Mapping[str, Any], approval: Mapping[str, Any] | None
    ) -> Refusal | None:
        """None when ``approval`` is the twin's valid, unexpired approval of exactly this action."""
        from twin.approval import ApprovalError, verify

        if not approval:
            return Refusal("approval_missing", "no twin approval came with the action")
        try:
            verify(dict(approval), robot_id, dict(action), key=self._key, now=self._clock())
        except ApprovalError as exc:
            return Refusal("approval_invalid", f"twin approval refused ({exc.reason}): {exc}", (exc.reason,))
        if approval["mac"] in self._used:
            return Refusal(
                "approval_invalid", "twin approval refused (reused): it was already used once", ("reused",)
            )
        return None

    def consume(self, approval: Mapping[str, Any]) -> bool:
        """Marks a verified approval used (on disk before it returns); False when it already was."""
        return self._used.consume(str(approval["mac"]), float(approval["expires_at"]))

    def validate(self, robot_id: str, action: Mapping[str, Any]) -> Refusal | None:
        """None when the twin's validator accepts ``action`` from the robot's current modelled state."""
        from twin.validator import validate

        with self._lock:
            verdict = validate(dict(action), self._world.state(robot_id), self._world.limits, self._world)
            if verdict.accepted:
                self._pending[robot_id] = verdict.end_state
                return None
        return Refusal(
            "validation_failed", verdict.detail or ", ".join(verdict.reasons), tuple(verdict.reasons)
        )

    def commit(self, robot_id: str) -> None:
        """Advances the modelled robot to the state its last validated action leaves (it just ran)."""
        with self._lock:
            end = self._pending.pop(robot_id, None)
            if end is not None:
                self._world.set_state(end)

    def joints(self, robot_id: str) -> Mapping[str, float]:
        """The modelled joint angles (the qi adapter resolves relative gestures from them)."""
        with self._lock:
            return dict(self._world.state(robot_id).joints)

    def close(self) -> None:
        self._used.close()
        self._world.close()
