"""One agent's actions in one turn: validated by the twin and queued as the planner writes them."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from m2hri_edge.agent import Agent
from m2hri_edge.types import Action, ExecutionResult, Policy

if TYPE_CHECKING:
    from m2hri_edge.session import Session

log = logging.getLogger(__name__)


@dataclass
class AgentTurn:
    """What one selected agent did in one turn."""

    agent: str
    policy: Policy
    results: list[ExecutionResult] = field(default_factory=list)
    plan_s: float = 0.0
    # seconds from the start of the turn until the first action / first speech was dispatched
    first_action_s: float | None = None
    first_speech_s: float | None = None
    cue: tuple[Action, ...] = ()  # the turn-taking cue given before planning (not part of the policy)


# the approval of an action the twin refused in the final policy: it is reported, never run
REJECTED = object()


def rejection(action: Action, verdict: Any) -> str:
    """The twin's refusal of ``action`` in words the planner can act on."""
    detail = f": {verdict.detail}" if verdict.detail else ""
    return f"{action} rejected ({', '.join(verdict.reasons)}{detail})"


class Dispatcher:
    """One agent's actions in one turn, handed over as the planner writes them.

    Each offered action is validated by the twin from the state the agent's previously accepted
    action leaves (not the twin's current state, which lags while earlier actions still run), then
    queued for execution behind everything dispatched before it. Once an action fails on the robot
    the agent's later actions are refused.
    """

    def __init__(self, session: Session, agent: Agent, turn: int, turn_start: float) -> None:
        self.session = session
        self.agent = agent
        self.turn = turn
        self.turn_start = turn_start
        self.turn_result = AgentTurn(agent.name, Policy(agent.name, ()))
        self._state: Any = None
        self._failed = threading.Event()

    def offer(self, action: Action, *, cue: bool = False) -> str | None:
        """None when ``action`` was accepted and queued, else why it was not."""
        if self._failed.is_set():
            return "an earlier action failed on the robot"
        approval = None
        gate = self.session.gate
        if gate is not None:
            verdict, approval = gate.review(self.agent.robot_id, [action], start=self._state)[0]
            self.session._log("verdict", self.turn, agent=self.agent.name, action=action.to_dict(),
                              accepted=bool(verdict.accepted), reasons=list(verdict.reasons), cue=cue)
            if not verdict.accepted:
                return rejection(action, verdict)
            self._state = verdict.end_state
        self.submit(action, approval, cue=cue)
        return None

    def submit(self, action: Action, approval: Any, *, cue: bool = False) -> None:
        """Queues an action the twin has already approved (``approval`` None when there is no twin)."""
        if not cue:
            now = time.perf_counter() - self.turn_start
            r = self.turn_result
            r.first_action_s = now if r.first_action_s is None else r.first_action_s
            if action.name == "speak" and r.first_speech_s is None:
                r.first_speech_s = now
        self.session.actions.submit(lambda: self._run(action, approval, cue))

    def _run(self, action: Action, approval: Any, cue: bool) -> None:
        if self._failed.is_set():
            return
        res = self.session._execute(self.agent, action, approval)
        if not cue:
            self.turn_result.results.append(res)
        self.session._log("execution", self.turn, agent=self.agent.name, result=res.to_dict(), cue=cue)
        if not res.ok:
            log.warning("%s: %s failed: %s; the rest of the policy is dropped", self.agent.name, action,
                        res.detail)
            self._failed.set()

    def finish(self, policy: Policy, plan_s: float) -> AgentTurn:
        """The agent's turn once planning is done (its actions may still be running)."""
        self.turn_result.policy = policy
        self.turn_result.plan_s = plan_s
        return self.turn_result
