"""The session's transcript: one JSON object per line, flushed as it is written (read by study.dialogue)."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any, TextIO


class Transcript:
    """Append-only JSONL log of a session; every line is flushed as it is written."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self._fh: TextIO | None = None
        self._lock = threading.Lock()
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = path.open("a", encoding="utf-8")

    def write(self, kind: str, turn: int, **payload: Any) -> None:
        if self._fh is None:
            return
        record = {"type": kind, "turn": turn, "t": round(time.time(), 3), **payload}
        line = json.dumps(record, ensure_ascii=False, default=str)
        with self._lock:
            self._fh.write(line + "\n")
            self._fh.flush()

    def redact(self, user_id: str) -> int:
        """Rewrites this transcript with ``user_id``'s turns redacted and appends to the new file after.

        Returns the lines changed. A forget request made while the session runs uses this: renaming the
        file under an open handle would send every later line to the old, unredacted file.
        """
        if self.path is None or not self.path.exists():
            return 0
        from m2hri_edge.memory.privacy import redact_file

        with self._lock:
            was_open = self._fh is not None
            if self._fh is not None:
                self._fh.close()
                self._fh = None
            try:
                return redact_file(self.path, user_id)
            finally:
                if was_open:
                    self._fh = self.path.open("a", encoding="utf-8")

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
