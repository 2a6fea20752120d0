"""The twin approvals nao_client has already executed, kept on disk until they expire.

An approval is good for one execution. Remembering that in memory only would make every
still-valid approval usable once more after nao_client restarts (a crash, a SIGKILL, a redeploy),
under a new command id the journal has never seen. So each approval's MAC is appended, with its
expiry, to a file (:class:`nao_client.applog.AppendLog`, flushed before the action runs) and read
back at start-up; expired ones are dropped whenever the file is rewritten, since :func:`twin.approval.verify`
refuses them anyway.

Each line is ``used MAC EXPIRES_AT`` (the MAC is the approval's 64 hex digits; it covers the
approval's id, robot, action and expiry).
"""

from __future__ import annotations

import math
import re
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path

from nao_client.applog import AppendLog

_MAC_RE = re.compile(r"^[0-9a-f]{64}$")
_MIN_COMPACT_LINES = 1024


class UsedApprovals:
    """A set of used approval MACs, each until its expiry, optionally persisted.

    Args:
        path: the file; None keeps them in memory only (tests, embedding).
        clock: wall-clock time source (approval expiry is wall-clock time).
        max_entries: the most unexpired approvals remembered (the oldest go first beyond it).
    """

    def __init__(
        self, path: str | Path | None, clock: Callable[[], float] = time.time, max_entries: int = 65536
    ) -> None:
        self._clock = clock
        self._max = max_entries
        self._lock = threading.Lock()
        self._used: OrderedDict[str, float] = OrderedDict()  # MAC -> expiry, in the order used
        self._log = AppendLog(path) if path is not None else None
        if self._log is not None:
            now = clock()
            for line in self._log.read():
                parts = line.split()
                # a torn last line (killed mid-write) fails these checks and is ignored
                if len(parts) == 3 and parts[0] == "used" and _MAC_RE.match(parts[1]):
                    expires = _number(parts[2])
                    if expires is not None and expires >= now:
                        self._used[parts[1]] = expires
            self._trim()
            self._compact(now)

    def __contains__(self, mac: object) -> bool:
        with self._lock:
            return mac in self._used

    def __len__(self) -> int:
        with self._lock:
            return len(self._used)

    def consume(self, mac: str, expires_at: float) -> bool:
        """Marks ``mac`` used until ``expires_at``; False when it already was (a replay).

        When this returns True the mark is in the file, so the action may run.
        """
        if not _MAC_RE.match(mac):
            raise ValueError("an approval MAC is 64 lowercase hex digits")
        now = self._clock()
        with self._lock:
            if mac in self._used:
                return False
            while self._used and next(iter(self._used.values())) < now:
                self._used.popitem(last=False)  # the oldest use expired: verify() refuses it anyway
            self._used[mac] = float(expires_at)
            self._trim()
            if self._log is not None:
                self._log.append(f"used {mac} {float(expires_at)!r}")
                if self._log.lines > max(_MIN_COMPACT_LINES, 2 * len(self._used)):
                    self._compact(now)
            return True

    def _trim(self) -> None:
        while len(self._used) > self._max:
            self._used.popitem(last=False)

    def _compact(self, now: float) -> None:
        for mac in [m for m, expires in self._used.items() if expires < now]:
            del self._used[mac]
        if self._log is not None:
            self._log.rewrite(f"used {mac} {expires!r}" for mac, expires in self._used.items())

    def close(self) -> None:
        with self._lock:
            if self._log is not None:
                self._log.close()


def _number(text: str) -> float | None:
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None
