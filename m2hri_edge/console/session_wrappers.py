"""The session's parts as the operator controls them, wrapped from outside the session.

- :class:`OperatorOverride` wraps the coordinator: the operator's pick ("Nova answers", "nobody
  answers") replaces the Decision's selection, and the decision says so (``rule = "operator"``);
- :class:`HaltableExecutor` wraps the executor: after an emergency stop it refuses every action until
  the operator resumes, so a turn that was already planning cannot start moving again;
- :func:`stop_and_confirm` stops every robot and says which acknowledged.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Mapping, Sequence
from typing import Any

from m2hri_edge.coordination.base import Candidate, Decider
from m2hri_edge.execution.base import Executor
from m2hri_edge.types import Action, Decision, ExecutionResult
from m2hri_edge.working_memory import WorkingMemory

# the operator's choice of speakers for the next turn: None = the coordinator decides
Choice = tuple[str, ...] | None


class OperatorOverride:
    """The session's coordinator, with the operator's pick replacing its selection when one is set.

    Args:
        inner: the session's real coordinator (its scores and reasons are kept in the decision).
    """

    def __init__(self, inner: Decider) -> None:
        self.inner = inner
        self._choice: Choice = None
        self._once = True
        self._lock = threading.Lock()

    def set(self, agents: Sequence[str] | None, *, once: bool = True) -> None:
        """``agents`` answer (``()``: nobody) for the next
        turn, or every turn until cleared when not ``once``."""
        with self._lock:
            self._choice = None if agents is None else tuple(agents)
            self._once = once

    @property
    def choice(self) -> Choice:
        with self._lock:
            return self._choice

    @property
    def tau(self) -> float:
        return self.inner.tau

    def decide(
        self, turn: int, text: str, candidates: Sequence[Candidate], memory: WorkingMemory
    ) -> Decision:
        decision = self.inner.decide(turn, text, candidates, memory)
        with self._lock:
            choice = self._choice
            if choice is not None and self._once:
                self._choice = None
        if choice is None or not text.strip():
            return decision
        chosen = ", ".join(decision.selected) or "nobody"
        note = f"operator override; the coordinator chose {chosen} ({decision.rule})"
        # the operator's pick is the whole outcome: no robot waits or checks beside it
        return dataclasses.replace(decision, selected=choice, rule="operator", error=note,
                                   outcome="answer" if choice else "silent", standby=(),
                                   outcome_reason="operator override")

    def heard(self, text: str) -> object:
        return self.inner.heard(text)

    def close(self) -> None:
        self.inner.close()

    def __getattr__(self, name: str) -> Any:
        # the wrapped coordinator's surface beyond the Decider contract
        return getattr(self.inner, name)


class HaltableExecutor:
    """The session's executor, refusing every action between an emergency stop and a resume."""

    def __init__(self, inner: Executor) -> None:
        self.inner = inner
        self.halted = threading.Event()

    def _refusal(self, agent: str, action: Action) -> ExecutionResult:
        return ExecutionResult(
            agent,
            action,
            ok=False,
            detail="emergency stop: the operator has not resumed",
            reasons=("emergency_stop",),
        )

    def execute(self, agent: str, action: Action) -> ExecutionResult:
        if self.halted.is_set():
            return self._refusal(agent, action)
        return self.inner.execute(agent, action)

    def execute_approved(
        self, agent: str, action: Action, approval: Mapping[str, Any] | None
    ) -> ExecutionResult:
        if self.halted.is_set():
            return self._refusal(agent, action)
        return self.inner.execute_approved(agent, action, approval)

    def stop(self) -> None:
        # a barge-in stop only interrupts what runs; the halt is the operator's emergency stop alone
        self.inner.stop()

    def __getattr__(self, name: str) -> Any:
        # frame(), client_for(), states() of the wrapped executor
        return getattr(self.inner, name)


def stop_and_confirm(
    executor: Any, robots: Mapping[str, str], timeout_s: float = 3.0
) -> dict[str, dict[str, Any]]:
    """Stops every robot and says, per robot id, whether its side acknowledged.

    Through the bridge each nao_client answers ``stopped`` with the robots it halted: only those count
    as confirmed. An in-process executor (the twin-only or recording executor) is the robot itself, so
    its ``stop()`` returning is the acknowledgement.

    Args:
        executor: the session's (unwrapped) executor.
        robots: agent name -> robot id.
    """
    client_for = getattr(executor, "client_for", None)
    if client_for is None:
        try:
            executor.stop()
        except Exception as exc:
            return {
                rid: {"confirmed": False, "detail": f"{type(exc).__name__}: {exc}"} for rid in robots.values()
            }
        return {
            rid: {"confirmed": True, "detail": f"{type(executor).__name__} stopped in this process"}
            for rid in robots.values()
        }
    by_client: dict[int, tuple[Any, list[str]]] = {}
    for agent, rid in robots.items():
        _, client = client_for(agent)
        by_client.setdefault(id(client), (client, []))[1].append(rid)
    out: dict[str, dict[str, Any]] = {}
    lock = threading.Lock()

    def stop_one(client: Any, rids: list[str]) -> None:
        try:
            reply = client.stop("*", "emergency stop from the operator console", timeout_s=timeout_s)
            halted = set(reply.body.get("robots", ())) if reply.type == "stopped" else set()
            detail = f"nao_client {reply.type}" + (
                f": {reply.body.get('detail')}" if reply.type != "stopped" else ""
            )
        except Exception as exc:  # a link that is down must be shown as unconfirmed, never as stopped
            halted, detail = set(), f"no acknowledgement from {client.endpoint}: {exc}"
        with lock:
            for rid in rids:
                out[rid] = {"confirmed": rid in halted, "detail": detail}

    threads = [threading.Thread(target=stop_one, args=c, daemon=True) for c in by_client.values()]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout_s + 1.0)
    for rid in robots.values():
        out.setdefault(rid, {"confirmed": False, "detail": "no acknowledgement in time"})
    return out
