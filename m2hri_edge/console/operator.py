"""The operator's controls, built around a running :class:`~m2hri_edge.session.Session`.

Nothing here changes how a turn runs inside the session; the controls wrap the parts the session
already exposes:

- :class:`OperatorOverride` wraps the coordinator: the operator's pick ("Nova answers", "nobody
  answers") replaces the Decision's selection, and the decision says so (``rule = "operator"``);
- :class:`HaltableExecutor` wraps the executor: after an emergency stop it refuses every action until
  the operator resumes, so a turn that was already planning cannot start moving again;
- :class:`Operator` owns the one thread that drives the session (the session is not thread-safe):
  user turns, Wizard-of-Oz actions and memory edits queue up there; pause holds user turns only, so the
  wizard can speak while the autonomous loop waits. The emergency stop never queues: it runs on the
  caller's thread and reports which robots acknowledged it.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from m2hri_edge.console.hub import EventHub
from m2hri_edge.coordination.base import Candidate, Decider
from m2hri_edge.execution.base import Executor
from m2hri_edge.memory.privacy import REDACTED
from m2hri_edge.scenario import Scenario, ScriptedTurn
from m2hri_edge.types import Action, Decision, ExecutionResult, Utterance
from m2hri_edge.working_memory import WorkingMemory

log = logging.getLogger(__name__)

# the operator's choice of speakers for the next turn: None = the coordinator decides
Choice = tuple[str, ...] | None


class OperatorError(ValueError):
    """An operator request that cannot be carried out; the message says what to change."""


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


@dataclasses.dataclass
class Job:
    """One item for the session thread; ``wait`` returns its result or raises its error."""

    kind: str  # "turn" (held while paused) or "control"
    run: Callable[[], Any]
    label: str
    id: int = 0
    done: threading.Event = dataclasses.field(default_factory=threading.Event)
    result: Any = None
    error: BaseException | None = None

    def wait(self, timeout_s: float) -> Any:
        if not self.done.wait(timeout_s):
            raise TimeoutError(f"{self.label} did not finish within {timeout_s:.0f} s")
        if self.error is not None:
            raise self.error
        return self.result


class Operator:
    """The console's side of a session: the session thread and every operator control.

    Args:
        session: a built session (its coordinator and executor get wrapped, its events go to ``hub``).
        hub: where events for the page are published.
        queue_size: how many jobs may wait before new ones are refused.
    """

    def __init__(
        self, session: Any, hub: EventHub, *, queue_size: int = 256, runs_dir: Path | None = None
    ) -> None:
        self.session = session
        self.hub = hub
        self.runs_dir = runs_dir  # where Forget also redacts other transcripts and study runs
        self.override = OperatorOverride(session.coordinator)
        session.coordinator = self.override
        self.raw_executor = session.executor
        self.executor = HaltableExecutor(session.executor)
        session.executor = self.executor
        previous = session.on_event

        def on_event(kind: str, payload: dict[str, Any]) -> None:
            if previous is not None:
                previous(kind, payload)
            hub.publish(kind, payload)

        session.on_event = on_event
        self._jobs: deque[Job] = deque()
        self._queue_size = queue_size
        self._cond = threading.Condition()
        self._paused = False
        self._closed = False
        self._busy: str | None = None
        self._next_id = 0
        self.last_stop: dict[str, Any] | None = None
        self._thread = threading.Thread(target=self._loop, name="console-session", daemon=True)
        self._thread.start()
        self._status()

    # -- the session thread ---------------------------------------------------------------------

    def submit(self, kind: str, label: str, run: Callable[[], Any]) -> Job:
        """Queues ``run`` for the session thread."""
        with self._cond:
            if self._closed:
                raise OperatorError("the console is shutting down")
            if len(self._jobs) >= self._queue_size:
                raise OperatorError(
                    f"{len(self._jobs)} requests are already waiting; try again when they ran"
                )
            self._next_id += 1
            job = Job(kind, run, label, self._next_id)
            self._jobs.append(job)
            self._cond.notify_all()
        self._status()
        return job

    def _take(self) -> Job | None:
        with self._cond:
            while True:
                for job in self._jobs:
                    if job.kind != "turn" or not self._paused:
                        self._jobs.remove(job)
                        self._busy = job.label
                        return job
                if self._closed:
                    return None
                self._cond.wait()

    def _loop(self) -> None:
        while (job := self._take()) is not None:
            self._status()
            try:
                job.result = job.run()
            except Exception as exc:  # one failed request must not end the session
                log.exception("console: %s failed", job.label)
                job.error = exc
                self.hub.publish(
                    "console_error",
                    {"job": job.id, "label": job.label, "error": f"{type(exc).__name__}: {exc}"},
                )
            finally:
                job.done.set()
                with self._cond:
                    self._busy = None
                self._status()

    def _status(self) -> None:
        self.hub.publish("status", self.status())

    def status(self) -> dict[str, Any]:
        """What the page's header shows."""
        with self._cond:
            queued = sum(j.kind == "turn" for j in self._jobs)
            busy, paused = self._busy, self._paused
        choice = self.override.choice
        return {
            "paused": paused,
            "busy": busy,
            "queued_turns": queued,
            "halted": self.executor.halted.is_set(),
            "override": None if choice is None else list(choice),
            "turn": self.session.turn_index,
        }

    def close(self, timeout_s: float = 30.0) -> None:
        """Lets the running job finish, drops the waiting ones and ends the session thread."""
        with self._cond:
            self._closed = True
            dropped = list(self._jobs)
            self._jobs.clear()
            self._cond.notify_all()
        for job in dropped:
            job.error = OperatorError("the console closed before this ran")
            job.done.set()
        self._thread.join(timeout_s)

    # -- user turns, pause / resume ----------------------------------------------------------------

    def user_turn(self, text: str, user_id: str | None = None) -> Job:
        """Queues one user turn typed by the operator."""
        if not isinstance(text, str):
            raise OperatorError("text: expected a string")
        return self.submit(
            "turn", f"turn: {text[:40]}", lambda: _summary(self.session.turn(text, user_id=user_id))
        )

    def queue_script(self, scenario: Scenario) -> list[Job]:
        """Queues every turn of a scenario (``m2hri_edge.scenario``) as ``m2hri run --script`` plays it:
        its WAVs and camera images, a reset between its sessions, and each expectation checked and logged."""
        jobs = []
        for i, scripted in enumerate(scenario.sessions):
            if i:
                reset = functools.partial(self.session.reset, scripted.user_id)
                jobs.append(self.submit("turn", f"new session for {scripted.user_id}", reset))
            for turn in scripted.turns:
                run = functools.partial(self._scripted_turn, turn, scripted.user_id)
                jobs.append(self.submit("turn", f"turn: {(turn.say or str(turn.audio))[:40]}", run))
        return jobs

    def _scripted_turn(self, turn: ScriptedTurn, user_id: str) -> dict[str, Any]:
        frames = None
        if turn.images:
            from m2hri_edge.perception.sources import load_frames

            frames = {agent: load_frames(path) for agent, path in turn.images.items()}
        result = self.session.turn(turn.say, user_id=user_id, audio=turn.audio, frames=frames)
        if turn.expect is not None:
            ok = set(result.speakers) == set(turn.expect)
            self.session.transcript.write(
                "expectation", result.turn, expect=list(turn.expect), answered=list(result.speakers), ok=ok
            )
        return _summary(result)

    def pause(self, why: str = "operator") -> None:
        """Holds user turns (the one running finishes); wizard actions and memory edits still run."""
        with self._cond:
            self._paused = True
        self._log("operator", control="pause", why=why)
        self._status()

    def resume(self) -> None:
        """Lets user turns run again and lifts an emergency stop's halt."""
        with self._cond:
            self._paused = False
            self._cond.notify_all()
        self.executor.halted.clear()
        self._log("operator", control="resume")
        self._status()

    # -- coordinator override ------------------------------------------------------------------------

    def set_override(self, agents: Sequence[str] | None, *, once: bool = True) -> None:
        """The next turn (or every turn, ``once=False``) is answered by ``agents``; None gives it back."""
        if agents is not None:
            if not isinstance(agents, (list, tuple)) or not all(isinstance(a, str) for a in agents):
                raise OperatorError(f"agents: expected a list of agent names or null, got {agents!r}")
            unknown = [a for a in agents if a not in self.session.agents]
            if unknown:
                raise OperatorError(
                    f"agents: unknown agent {unknown[0]!r}; agents are {', '.join(self.session.agents)}"
                )
        self.override.set(agents, once=once)
        self._log("operator", control="override", agents=None if agents is None else list(agents), once=once)
        self._status()

    # -- Wizard-of-Oz ----------------------------------------------------------------------------

    def wizard(self, agent: str, *, text: str = "", gesture: str = "") -> Job:
        """Queues what the operator makes ``agent`` say and do, after the action library's checks.

        The actions then go the planner's way: the twin's gate reviews them in order and only approved
        actions reach the executor. A rejected action means nothing of the request runs.
        """
        if agent not in self.session.agents:
            raise OperatorError(
                f"agent: unknown agent {agent!r}; agents are {', '.join(self.session.agents)}"
            )
        actions = []
        if text.strip():
            actions.append(Action("speak", {"text": " ".join(text.split())}))
        if gesture:
            actions.append(Action("gesture", {"name": gesture}))
        if not actions:
            raise OperatorError("type a line for the robot to say or pick a gesture")
        errors = self.session.agents[agent].capabilities.validate(actions)
        if errors:
            raise OperatorError("; ".join(errors))
        return self.submit("control", f"wizard: {agent}", lambda: self._wizard(agent, tuple(actions)))

    def _wizard(self, name: str, actions: tuple[Action, ...]) -> dict[str, Any]:
        agent = self.session.agents[name]
        self._log("operator", control="wizard", agent=name, actions=[a.to_dict() for a in actions])
        approvals: list[Mapping[str, Any] | None] = [None] * len(actions)
        gate = self.session.gate
        if gate is not None:
            verdicts = gate.review(agent.robot_id, actions)
            for action, (verdict, _) in zip(actions, verdicts, strict=True):
                self._log(
                    "verdict",
                    agent=name,
                    action=action.to_dict(),
                    accepted=bool(verdict.accepted),
                    reasons=list(verdict.reasons),
                    operator=True,
                )
            rejected = [
                f"{a} ({', '.join(v.reasons)})"
                for a, (v, _) in zip(actions, verdicts, strict=True)
                if not v.accepted
            ]
            if rejected:
                return {"ok": False, "rejected": rejected}
            approvals = [approval for _, approval in verdicts]
        results = []
        for action, approval in zip(actions, approvals, strict=True):
            result = self._execute(name, action, approval)
            results.append(result)
            self._log("execution", agent=name, result=result.to_dict(), operator=True)
            if not result.ok:
                break
        spoken = " ".join(r.action.params["text"] for r in results if r.ok and r.action.name == "speak")
        if spoken:
            self.session.working_memory.add(Utterance(name, spoken, self.session.turn_index))
        return {"ok": all(r.ok for r in results), "results": [r.to_dict() for r in results]}

    def _execute(self, agent: str, action: Action, approval: Mapping[str, Any] | None) -> ExecutionResult:
        start = time.perf_counter()
        try:
            if approval is not None:
                return self.executor.execute_approved(agent, action, approval)
            return self.executor.execute(agent, action)
        except Exception as exc:  # a robot failure is shown to the operator, not raised into the console
            return ExecutionResult(
                agent,
                action,
                ok=False,
                detail=f"{type(exc).__name__}: {exc}",
                duration_s=time.perf_counter() - start,
            )

    # -- emergency stop --------------------------------------------------------------------------

    def emergency_stop(self) -> dict[str, Any]:
        """Halts every robot now, pauses user turns and returns
        who acknowledged (runs on the caller's thread)."""
        self.executor.halted.set()
        dropped = self.session.actions.clear()  # what the planner dispatched but has not started
        with self._cond:
            self._paused = True
        requested = time.time()
        robots = {a.name: a.robot_id for a in self.session.agents.values()}
        self.hub.publish("stop", {"state": "sent", "robots": {}})
        acks = stop_and_confirm(self.raw_executor, robots)
        state = {
            "state": "confirmed" if all(a["confirmed"] for a in acks.values()) else "unconfirmed",
            "robots": acks,
            "requested_at": round(requested, 3),
            "ack_s": round(time.time() - requested, 3),
            "dropped": dropped,
        }
        self.last_stop = state
        self._log("operator", control="emergency_stop", **state)
        self.hub.publish("stop", state)
        self._status()
        return state

    # -- memory browser ------------------------------------------------------------------------------

    def _memory(self, agent: str) -> Any:
        if agent not in self.session.agents:
            raise OperatorError(
                f"agent: unknown agent {agent!r}; agents are {', '.join(self.session.agents)}"
            )
        memory = self.session.agents[agent].memory
        if memory is None or not hasattr(memory, "stores"):
            raise OperatorError(f"{agent} has no long-term memory in this session (memory.long_term = false)")
        return memory

    def memory_agents(self) -> list[str]:
        """Agents whose long-term memory can be browsed."""
        return [
            n for n, a in self.session.agents.items() if a.memory is not None and hasattr(a.memory, "stores")
        ]

    def memory_users(self, agent: str) -> list[str]:
        return list(self._memory(agent).users())

    def memory_records(self, agent: str, user: str) -> list[dict[str, Any]]:
        """Every active memory of ``agent`` about ``user``, with its provenance."""
        return [_record(r) for r in self._memory(agent).records(user)]

    def memory_search(self, agent: str, user: str, query: str, k: int = 10) -> list[dict[str, Any]]:
        """Ranked memories of ``user`` for ``query`` (hybrid search; recall is not marked)."""
        if not 1 <= k <= 100:
            raise OperatorError(f"k: {k} is out of range; allowed 1..100")
        hits = self._memory(agent).search(query, user, k=k)
        return [
            {"text": h.text, "kind": h.kind, "score": round(float(h.score), 4), "provenance": h.provenance}
            for h in hits
        ]

    def memory_delete(self, agent: str, kind: str, memory_id: str) -> int:
        """Deletes one memory; runs on the session thread so no write of a running turn races it."""
        memory = self._memory(agent)
        if kind not in memory.stores:
            raise OperatorError(f"kind: {kind!r} is not allowed; use one of {', '.join(memory.stores)}")

        def delete() -> int:
            memory.flush()
            return int(memory.stores[kind].delete([memory_id]))

        removed = self.submit("control", f"delete memory {memory_id}", delete).wait(60.0)
        if not removed:
            raise OperatorError(f"{agent} has no {kind} memory {memory_id!r}")
        self._log("operator", control="memory_delete", agent=agent, memory_kind=kind, memory_id=memory_id)
        return removed

    def forget_participant(self, user: str, confirm: str) -> dict[str, int]:
        """Removes everything every agent remembers about ``user``; ``confirm`` must repeat the id."""
        if not user.strip():
            raise OperatorError("user: name the participant to forget")
        if confirm != user:
            raise OperatorError(f"confirm: type the participant id {user!r} again to confirm forgetting them")
        memories = {n: self._memory(n) for n in self.memory_agents()}
        if not memories:
            raise OperatorError("no agent has long-term memory in this session")

        def forget() -> tuple[dict[str, int], dict[str, Any]]:
            removed = {n: int(m.forget(user)) for n, m in memories.items()}
            return removed, self._forget_in_runs(user)

        removed, transcripts = self.submit("control", f"forget {user}", forget).wait(120.0)
        # the record of the forget must not name who was forgotten
        self._log("operator", control="forget_participant", user=REDACTED, removed=removed, **transcripts)
        return removed

    def _forget_in_runs(self, user: str) -> dict[str, Any]:
        """The user's turns out of this session's transcript and, under ``runs_dir``, every other one."""
        from m2hri_edge.memory.api import forget_user
        from m2hri_edge.memory.privacy import memory_dirs_under, redact_transcripts

        own = self.session.transcript.redact(user)
        left: list[str] = []
        if self.runs_dir is not None:
            for data_dir in memory_dirs_under([self.runs_dir]):
                report = forget_user(data_dir, user)
                left += [f"{data_dir}/{a}" for a in (*report.locked, *report.failed)]
            own_path = [self.session.transcript.path] if self.session.transcript.path else []
            others = redact_transcripts([self.runs_dir], user, exclude=own_path)
            left += [str(p) for p in others.skipped]
            rewritten = len(others.rewritten)
        else:
            rewritten = 0
        return {"transcript_lines": own, "transcripts_redacted": rewritten, "left": left}

    # -- transcript ----------------------------------------------------------------------------

    def _log(self, kind: str, /, **payload: Any) -> None:
        """Writes an operator record to the session's transcript and to the page, like the session's own."""
        turn = self.session.turn_index
        self.session.transcript.write(kind, turn, **payload)
        self.hub.publish(kind, {"turn": turn, **payload})


def _summary(result: Any) -> dict[str, Any]:
    return {"turn": result.turn, "speakers": list(result.speakers), "rule": result.decision.rule}


def _record(r: Any) -> dict[str, Any]:
    return {
        "id": r.id,
        "kind": r.kind,
        "user_id": r.user_id,
        "text": r.text,
        "source_text": r.source_text,
        "session_id": r.session_id,
        "turn": r.turn,
        "created_at": r.created_at,
        "importance": r.importance,
        "evidence": list(r.evidence),
    }
