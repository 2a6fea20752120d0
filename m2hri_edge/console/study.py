"""Study blocks started from the console: ``m2hri study run`` and ``m2hri study report`` on a
background thread.

Each start gets its own folder (``<out>/<block>-<time>/``), so a block can be run again without
``--resume`` questions, and its report (``report/report.md``) is linked in the page when done. Study
runs use their own sessions and, from the console, the in-process twin executor only: the console's
emergency stop reaches the robots of the console's own session, so a block that must drive real robots
is run with ``m2hri study run`` beside ``m2hri bridge stop``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from m2hri_edge.console.operator import OperatorError


class StudyControl:
    """Starts one study block at a time and keeps where each block's last report is.

    Args:
        config: the config file the blocks run with (the console's own).
        out: the folder run folders go under.
        publish: the console's event publisher (progress and completion go to the page).
        components: the loaded chat model, embedder and action library, shared with the console's session.
        variations: user-script variations per condition.
        max_turns: cut every session to its first turns (None: the whole script).
    """

    def __init__(
        self,
        config: Path,
        out: Path,
        publish: Callable[[str, dict[str, Any]], Any],
        *,
        components: Any = None,
        variations: int = 2,
        max_turns: int | None = None,
    ) -> None:
        from m2hri_edge.study.blocks import BLOCK_NAMES

        self.blocks = tuple(BLOCK_NAMES)
        self.config = config
        self.out = out
        self.publish = publish
        self.components = components
        self.variations = variations
        self.max_turns = max_turns
        self._lock = threading.Lock()
        self._runs: dict[str, dict[str, Any]] = {}
        self._running: str | None = None
        self._thread: threading.Thread | None = None

    def describe(self) -> dict[str, Any]:
        with self._lock:
            return {
                "blocks": list(self.blocks),
                "running": self._running,
                "runs": {
                    b: {k: v for k, v in r.items() if k != "report_path"} for b, r in self._runs.items()
                },
            }

    def start(self, name: str) -> dict[str, Any]:
        """Starts block ``name`` in the background; refused while another block runs."""
        from m2hri_edge.study.blocks import BlockError, load_block

        try:
            block = load_block(name)
        except BlockError as exc:
            raise OperatorError(f"block: {exc}") from None
        with self._lock:
            if self._running is not None:
                raise OperatorError(f"block {self._running} is still running; start {name} when it is done")
            self._running = name
            folder = self.out / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
            self._runs[name] = {"block": name, "state": "running", "folder": str(folder)}
        self._publish(name)
        self._thread = threading.Thread(
            target=self._run, args=(block, folder), name=f"study-{name}", daemon=True
        )
        self._thread.start()
        return self.describe()

    def report(self, name: str) -> Path:
        """The Markdown report of block ``name``'s last finished run."""
        with self._lock:
            path = self._runs.get(name, {}).get("report_path")
        if path is None:
            raise OperatorError(f"block {name!r} has no finished report yet")
        return Path(path)

    def wait(self, timeout_s: float) -> bool:
        """True once no block is running (tests, shutdown)."""
        thread = self._thread
        if thread is not None:
            thread.join(timeout_s)
        return self._running is None

    def _run(self, block: Any, folder: Path) -> None:
        from m2hri_edge.study.report import write_report
        from m2hri_edge.study.runner import RunOptions, run_block

        name = block.name
        opts = RunOptions(self.config, folder, self.variations, executor="twin", max_turns=self.max_turns)
        try:
            run_block(
                block,
                opts,
                components=self.components,
                progress=lambda line: self._update(name, progress=line),
            )
            report = write_report(folder, folder / "report")
            self._update(
                name, state="done", report_path=str(report), report=f"/api/study/report?block={name}"
            )
        except Exception as exc:  # the console stays up; the page shows why the block failed
            self._update(name, state="failed", error=f"{type(exc).__name__}: {exc}")
        finally:
            with self._lock:
                self._running = None
            self._publish(name)

    def _update(self, name: str, **fields: Any) -> None:
        with self._lock:
            self._runs[name].update(fields)
        self._publish(name)

    def _publish(self, name: str) -> None:
        with self._lock:
            run = {k: v for k, v in self._runs[name].items() if k != "report_path"}
        self.publish("study", run)
