"""A recording fake adapter: remembers every call and pretends actions take time. For tests."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from nao_client.adapters.base import AdapterError, Frame, RobotEvent


class RecordingAdapter:
    """Records actions, stops and frames; each action lasts ``durations_s[name]`` seconds.

    Args:
        robot_id: the robot this adapter stands for.
        durations_s: simulated duration per action name (default 0: instant).
        log_path: if set, every record is also appended to this JSONL file (for tests that run
            nao_client in another process).
        fail: action names that raise AdapterError, to test error paths.
    """

    def __init__(
        self,
        robot_id: str,
        durations_s: Mapping[str, float] | None = None,
        log_path: str | Path | None = None,
        fail: tuple[str, ...] = (),
    ) -> None:
        self.robot_id = robot_id
        self.durations_s = dict(durations_s or {})
        self.log_path = Path(log_path) if log_path else None
        self.fail = fail
        self.performed: list[dict[str, Any]] = []
        self.stops: list[float] = []
        self.started: list[float] = []
        self.pending_events: list[RobotEvent] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.closed = False

    def _record(self, kind: str, **data: Any) -> None:
        if self.log_path is not None:
            line = json.dumps({"kind": kind, "robot": self.robot_id, "t": time.time(), **data})
            with self._lock, self.log_path.open("a", encoding="utf-8") as f:
                f.write(line + "\n")

    def perform(self, action: Mapping[str, Any]) -> str:
        self._stop.clear()
        self.started.append(time.monotonic())
        self._record("start", action=dict(action))
        if action["name"] in self.fail:
            raise AdapterError(f"{action['name']} failed (injected)")
        duration = float(self.durations_s.get(action["name"], 0.0))
        if duration > 0 and self._stop.wait(duration):
            self._record("interrupted", action=dict(action))
            raise AdapterError(f"{action['name']} stopped")
        self.performed.append(dict(action))
        self._record("done", action=dict(action))
        return f"recorded {action['name']}"

    def stop(self) -> None:
        self.stops.append(time.monotonic())
        self._record("stop")
        self._stop.set()

    def frame(self, camera: str) -> Frame:
        width, height = 8, 6
        shade = 200 if camera == "top" else 50
        return Frame(width, height, bytes([shade, len(self.performed) % 256, 0]) * (width * height))

    def poll_events(self) -> list[RobotEvent]:
        events, self.pending_events = self.pending_events, []
        return events

    def close(self) -> None:
        self.closed = True
