"""A small on-disk journal of command ids nao_client started, so a restart never runs one twice.

Each line is ``start ID`` or ``end ID ok|fail``. A command that was started but has no ``end`` line
when nao_client comes back was interrupted mid-way: a retry of it is answered "interrupted" and not
run again (a robot saying a sentence twice, or walking twice as far, is worse than not finishing).
The file (:class:`nao_client.applog.AppendLog`) is appended with a flush per line, so it survives
the process being killed, and is rewritten when it grows past twice its capacity.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from pathlib import Path

from nao_client.applog import AppendLog


class Journal:
    """Remembers the last ``capacity`` command ids and whether each finished.

    Args:
        path: the journal file (its folder is created).
        capacity: how many ids are kept.
    """

    def __init__(self, path: str | Path, capacity: int = 4096) -> None:
        self.path = Path(path)
        self.capacity = capacity
        self._lock = threading.Lock()
        self._ids: OrderedDict[str, str] = OrderedDict()  # id -> "started" | "ok" | "fail"
        self._log = AppendLog(self.path)
        self._load()
        self._rewrite()

    def _load(self) -> None:
        for line in self._log.read():
            parts = line.split()
            if len(parts) == 2 and parts[0] == "start":
                self._remember(parts[1], "started")
            elif len(parts) == 3 and parts[0] == "end" and parts[2] in ("ok", "fail"):
                self._remember(parts[1], parts[2])
            # a torn last line (killed mid-write) is simply ignored

    def _remember(self, cmd_id: str, status: str) -> None:
        self._ids.pop(cmd_id, None)
        self._ids[cmd_id] = status
        while len(self._ids) > self.capacity:
            self._ids.popitem(last=False)

    def _rewrite(self) -> None:
        self._log.rewrite(
            f"start {cmd_id}" if status == "started" else f"end {cmd_id} {status}"
            for cmd_id, status in self._ids.items()
        )

    def status(self, cmd_id: str) -> str | None:
        """ "started" (interrupted if not running now), "ok", "fail", or None if never seen."""
        with self._lock:
            return self._ids.get(cmd_id)

    def _append(self, line: str) -> None:
        self._log.append(line)
        if self._log.lines > 2 * self.capacity:
            self._rewrite()

    def started(self, cmd_id: str) -> None:
        with self._lock:
            self._remember(cmd_id, "started")
            self._append(f"start {cmd_id}")

    def ended(self, cmd_id: str, ok: bool) -> None:
        with self._lock:
            status = "ok" if ok else "fail"
            self._remember(cmd_id, status)
            self._append(f"end {cmd_id} {status}")

    def close(self) -> None:
        with self._lock:
            self._log.close()
