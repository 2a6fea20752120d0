"""A robot agent a_i = <identity phi_i = <M_i, B_i>, loop Lambda_i = <P_i, R_i, E_i>, capabilities Gamma_i>.

All agents share this class and the models behind it; only their profiles differ: name,
personality, long-term memory, robot.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from m2hri_edge.config import AgentConfig, Personality
from m2hri_edge.coordination.base import Candidate
from m2hri_edge.memory.records import MemoryHit, recalled_replies, user_statements
from m2hri_edge.personality import Behaviour, behaviour_of
from m2hri_edge.perspective import asks_about_user
from m2hri_edge.planning.actions import ActionLibrary
from m2hri_edge.planning.checks import Dispatch
from m2hri_edge.planning.planner import Planner, PlanRequest, Review
from m2hri_edge.types import Action, Observation, Policy

log = logging.getLogger(__name__)


@dataclass
class Agent:
    """One robot's identity and cognitive loop.

    Attributes:
        profile: the agent's configuration (name, Big Five vector, robot).
        capabilities: Gamma_i, the action library this robot can execute.
        planner: R_i (the shared planner; one chat model serves every agent).
        memory: M_i, long-term memory, or None in the without-memory condition.
    """

    profile: AgentConfig
    capabilities: ActionLibrary
    planner: Planner
    memory: Any = None  # m2hri_edge.memory.AgentMemory when memory.long_term is on

    @property
    def name(self) -> str:
        return self.profile.name

    @property
    def robot_id(self) -> str:
        return self.profile.robot_id

    @property
    def personality(self) -> Personality:
        return self.profile.personality

    @property
    def behaviour(self) -> Behaviour:
        return behaviour_of(self.profile.personality)

    def candidate(self, observation: Observation) -> Candidate:
        """What the coordinator sees of this agent for one turn."""
        return Candidate(self.name, self.profile.aliases, observation, self.behaviour.volunteer)

    def recall(self, observation: Observation) -> tuple[str, list[Any]]:
        """m_t = R_mem(o_t, M_i): rendered memories for the prompt, and the hits themselves."""
        if self.memory is None:
            return "", []
        from m2hri_edge.memory import render_hits

        try:
            hits = self.memory.recall(observation, about_user=asks_about_user(observation.text))
        except Exception as exc:  # a broken store must not silence the robot
            log.error("%s: memory recall failed: %s", self.name, exc)
            return "", []
        return render_hits(hits, person=self.planner.cfg.memory_person), hits

    def plan(
        self,
        observation: Observation,
        context: Sequence[str],
        others: Sequence[str],
        memories: str = "",
        review: Review | None = None,
        dispatch: Dispatch | None = None,
        hits: Sequence[MemoryHit] = (),
        requested: Sequence[Action] = (),
    ) -> Policy:
        """pi_t = Planner(o_t, c_t, m_t, B_i, Gamma_i); with ``dispatch``, actions run as they are planned.

        ``hits`` are the recalled memories ``memories`` was rendered from: what they say about the
        user is what the planner's memory check looks for in the reply. ``requested`` are the library
        actions the user asked this robot for (planning.requests): they are placed before the model's words.
        """
        stated = tuple(user_statements(list(hits)))
        request = PlanRequest(observation, tuple(context), memories, tuple(others), stated,
                              self._relevance(observation, stated), tuple(recalled_replies(list(hits))),
                              tuple(requested))
        return self.planner.plan(self.name, self.personality, request, review, dispatch)

    def _relevance(self, observation: Observation, stated: Sequence[str]) -> tuple[float, ...]:
        """How near each statement is to the user's words, measured only when the memory check applies."""
        if not stated or self.memory is None or not self.planner.checks_memory(observation.text):
            return ()
        try:
            return tuple(self.memory.relevance(observation.text, stated))
        except Exception as exc:  # as in recall: the check then counts any memory
            log.error("%s: memory relevance failed: %s", self.name, exc)
            return ()
