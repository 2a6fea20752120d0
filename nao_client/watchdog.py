"""nao_client's watchdog: motion continues only while the controller that started it keeps talking.

Each controller connection (a ROUTER identity: one CURVE-authenticated DEALER socket) is watched on
its own. A command counts as motion in flight from its "ack" until its final reply. When a
controller with motion in flight has sent nothing for ``timeout_s``, the robots that motion runs on
are stopped, whatever other controllers (a status query, the console, a second run) keep sending.
When no controller at all has been heard for ``timeout_s``, every robot is stopped once.

Pure bookkeeping with an injected clock value: the server's loop thread calls it, tests drive it.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from itertools import islice


@dataclass(frozen=True)
class Trip:
    """One silence: ``robots`` to stop (None: all of them) and why, for the log."""

    robots: tuple[str, ...] | None
    why: str


class Watchdog:
    """Per-controller silence detection.

    Args:
        timeout_s: how long a controller may stay silent while its motion runs.
        max_idle: controllers without motion that are remembered (only the newest; bounded memory).

    Example:
        >>> w = Watchdog(1.0)
        >>> w.heard(b"A", 0.0); w.motion_started(b"A", "cmd-1", "nao_a"); w.heard(b"B", 1.5)
        >>> [t.robots for t in w.expired(1.6)]
        [('nao_a',)]
    """

    def __init__(self, timeout_s: float, max_idle: int = 4096) -> None:
        self.timeout_s = timeout_s
        self._max_idle = max_idle
        self._seen: OrderedDict[bytes, float] = OrderedDict()  # controller -> last message, oldest first
        self._motion: dict[str, tuple[bytes, str]] = {}  # command id -> (controller, robot)
        self._any = 0.0  # last message from any controller; 0 = none since the last global trip

    def heard(self, controller: bytes, now: float) -> None:
        """A valid message arrived from ``controller``."""
        self._seen.pop(controller, None)
        self._seen[controller] = now
        self._any = now
        excess = len(self._seen) - self._max_idle
        if excess > 0:
            busy = {c for c, _ in self._motion.values()}
            # the oldest idle ones go; a controller with motion in flight is never forgotten
            for old in list(islice((c for c in self._seen if c not in busy), excess)):
                del self._seen[old]

    def motion_started(self, controller: bytes, cmd_id: str, robot: str) -> None:
        """``controller``'s command ``cmd_id`` was queued for ``robot``."""
        self._motion[cmd_id] = (controller, robot)

    def motion_ended(self, cmd_id: str) -> None:
        """Its final reply went out (done, rejected, error, stopped)."""
        self._motion.pop(cmd_id, None)

    def in_flight(self, controller: bytes) -> list[str]:
        """The robots ``controller`` has motion in flight on."""
        return sorted({r for c, r in self._motion.values() if c == controller})

    def expired(self, now: float) -> list[Trip]:
        """The silences detected at ``now``; each trips once (the next message re-arms it)."""
        limit_ms = f"{self.timeout_s * 1000:.0f} ms"
        if self._any and now - self._any > self.timeout_s:
            # nobody is talking: one stop of everything covers every controller's motion
            self._any = 0.0
            self._motion.clear()
            return [Trip(None, f"watchdog: no controller heard for more than {limit_ms}")]
        silent = {c for c, _ in self._motion.values() if now - self._seen.get(c, 0.0) > self.timeout_s}
        trips = []
        for controller in sorted(silent):
            trips.append(
                Trip(
                    tuple(self.in_flight(controller)),
                    f"watchdog: the controller whose command moves it was silent for more than {limit_ms}",
                )
            )
            for cmd_id in [k for k, (c, _) in self._motion.items() if c == controller]:
                del self._motion[cmd_id]
        return trips
