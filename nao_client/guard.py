"""Defence in depth in nao_client: the twin's approval must be valid, and the twin's validator must agree.

The controller's twin approves each action with an HMAC (:mod:`twin.approval`) that names the
robot and the action's hash and expires. nao_client checks that approval on arrival, then, just
before running each action, runs the twin's pure validator itself against its own model of the
robot (a validation-only :class:`twin.world.World` built from the same config), and advances that
model after the action ran. So neither a forged command nor a controller whose twin is out of date
makes a robot do something the twin would refuse now.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any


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
    """

    def __init__(
        self, approval_key: bytes, world: Any, clock: Callable[[], float] = time.time, max_used: int = 65536
    ) -> None:
        self._key = approval_key
        self._world = world
        self._clock = clock
        self._lock = threading.Lock()
        self._pending: dict[str, Any] = {}
        # approval id -> its expiry: an approval covers one execution, not every command that carries it
        self._used: OrderedDict[str, float] = OrderedDict()
        self._max_used = max_used

    @classmethod
    def from_config(cls, cfg: Any, robots: Sequence[str], approval_key: bytes) -> Guard:
        """A guard whose model is the twin World the controller's gate builds from the same config."""
        from m2hri_edge.execution.twin import world_from_config

        return cls(approval_key, world_from_config(cfg))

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
        with self._lock:
            if approval["id"] in self._used:
                return Refusal(
                    "approval_invalid",
                    "twin approval refused (reused): it was already used once",
                    ("reused",),
                )
        return None

    def consume(self, approval: Mapping[str, Any]) -> bool:
        """Marks a verified approval used; False when it already was (a replay)."""
        now = self._clock()
        with self._lock:
            while self._used and (next(iter(self._used.values())) < now or len(self._used) >= self._max_used):
                self._used.popitem(last=False)  # expired approvals fail verify() anyway
            key = str(approval["id"])
            if key in self._used:
                return False
            self._used[key] = float(approval["expires_at"])
            return True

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
        self._world.close()
