"""The coordination contract: who answers a user turn, decided from every agent's candidate view."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from m2hri_edge.types import Decision, Observation
from m2hri_edge.working_memory import WorkingMemory


@dataclass(frozen=True)
class Candidate:
    """What the coordinator knows about one agent: Z_t^(i) = (o_t^(i), c_t, B_i)."""

    name: str
    aliases: tuple[str, ...]
    observation: Observation
    volunteer: float  # from personality


@runtime_checkable
class Decider(Protocol):
    """Selects who answers each user turn (possibly nobody), in order.

    Example:
        >>> decider.decide(3, "Nova, what time is it?", candidates, memory).selected
        ('Nova',)
    """

    @property
    def tau(self) -> float:
        """The score an agent needs to be selected (shown to the operator)."""
        ...

    def decide(
        self, turn: int, text: str, candidates: Sequence[Candidate], memory: WorkingMemory
    ) -> Decision:
        """The decision for turn ``turn``, where the user said ``text``."""
        ...

    def heard(self, text: str) -> object:
        """A line just said in the conversation (a robot's reply as it goes out): the decider may prepare
        for the next turn with it while it is spoken (the coordinator embeds it in the background)."""
        ...

    def close(self) -> None:
        """Releases what the decider holds (threads, model handles); it is not used again."""
        ...
