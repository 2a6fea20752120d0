"""A small line file that survives the process being killed: the journal and the used approvals use it.

Lines are appended with a flush each, so a line written before an action ran is in the file even
if nao_client is SIGKILLed during the action. The file is compacted by rewriting only the lines
still needed to a temporary file (fsynced) and renaming it over the old one, so a crash during
compaction leaves either the old file or the new one, never a mix. A torn last line (a kill in
the middle of a write) is the reader's to ignore.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import TextIO


class AppendLog:
    """An ASCII line file: :meth:`read` it, :meth:`rewrite` it, :meth:`append` to it.

    Args:
        path: the file (its folder is created).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.lines = 0  # lines in the file, as far as this process wrote them
        self._file: TextIO | None = None

    def read(self) -> list[str]:
        """The file's lines (none when it does not exist yet)."""
        try:
            return self.path.read_text(encoding="ascii", errors="replace").splitlines()
        except FileNotFoundError:
            return []

    def rewrite(self, lines: Iterable[str]) -> None:
        """Replaces the whole file with ``lines``, atomically, and reopens it for appending."""
        if self._file is not None:
            self._file.close()
        tmp = self.path.with_suffix(f".{os.getpid()}.tmp")  # never another process's half-written file
        written = 0
        with tmp.open("w", encoding="ascii") as f:
            for line in lines:
                f.write(line + "\n")
                written += 1
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
        self._file = self.path.open("a", encoding="ascii")
        self.lines = written

    def append(self, line: str) -> None:
        """Adds one line; it is in the file (the OS's cache) when this returns."""
        if self._file is None:
            self._file = self.path.open("a", encoding="ascii")
        self._file.write(line + "\n")
        self._file.flush()
        self.lines += 1

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
