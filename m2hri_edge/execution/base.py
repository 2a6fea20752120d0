"""The executor contract and the recording executor used when no robot or twin is attached."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np

from m2hri_edge.types import Action, ExecutionResult


@runtime_checkable
class Executor(Protocol):
    """Runs one validated action on one robot and reports what happened.

    Example:
        >>> executor.execute("Nova", Action("speak", {"text": "Hello"}))
        ExecutionResult(agent='Nova', action=..., ok=True, ...)
    """

    def execute(self, agent: str, action: Action) -> ExecutionResult:
        """Executes ``action`` for ``agent``; blocks until it is done or failed."""
        ...

    def execute_approved(
        self, agent: str, action: Action, approval: Mapping[str, Any] | None
    ) -> ExecutionResult:
        """Executes ``action`` with the twin gate's ``approval`` of it (``TwinGate.review``).

        An executor that does not carry approvals to a robot runs it as :meth:`execute` does.
        """
        ...

    def stop(self) -> None:
        """Stops all motion on every robot now (emergency stop)."""
        ...


@runtime_checkable
class RobotCamera(Protocol):
    """An executor that can read a robot's own camera (optional: the bridge executor can).

    Example:
        >>> image = executor.frame("Nova") if isinstance(executor, RobotCamera) else None
    """

    def frame(self, agent: str, camera: str = "top") -> np.ndarray | None:
        """The camera's latest image as an (H, W, 3) uint8 array, or None when none could be read."""
        ...


class RecordingExecutor:
    """Prints speech and records every action; nothing moves. Used for text-only runs and tests."""

    def __init__(self, echo: Callable[[str], None] | None = None) -> None:
        self.echo = echo
        self.log: list[tuple[str, Action]] = []
        self.stopped = 0

    def execute(self, agent: str, action: Action) -> ExecutionResult:
        start = time.perf_counter()
        self.log.append((agent, action))
        if self.echo is not None:
            if action.name == "speak":
                self.echo(f"{agent}: {action.params.get('text', '')}")
            else:
                self.echo(f"  [{agent} {action}]")
        return ExecutionResult(
            agent, action, ok=True, detail="recorded", duration_s=time.perf_counter() - start
        )

    def execute_approved(
        self, agent: str, action: Action, approval: Mapping[str, Any] | None
    ) -> ExecutionResult:
        """Records ``action`` as :meth:`execute` does: nothing here needs the approval."""
        return self.execute(agent, action)

    def stop(self) -> None:
        self.stopped += 1
