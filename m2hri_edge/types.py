"""Typed, immutable messages that cross stage boundaries.

Every record that leaves a stage (an observation, a policy, a coordinator decision, an execution
result) is a frozen dataclass with a ``to_dict`` for the JSONL transcript. Stages never pass raw
dicts to each other.
"""

from __future__ import annotations

import dataclasses
import time
import uuid
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

SCHEMA_VERSION = 1


def new_id() -> str:
    """A short random id for turns, commands and memories."""
    return uuid.uuid4().hex[:12]


def _plain(value: Any) -> Any:
    """Converts nested dataclasses, mappings and tuples to JSON-ready values."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


class Record:
    """Mixin: JSON-ready dict view of a frozen dataclass."""

    def to_dict(self) -> dict[str, Any]:
        return _plain(self)


@dataclass(frozen=True)
class VisualCues(Record):
    """What one robot's camera shows this turn (perception fills it; all fields optional).

    Attributes:
        faces: number of faces seen, or None when no camera is available.
        user_facing: True when the user shows a frontal face to this robot's camera.
        user_position: "left", "centre" or "right" in this robot's view.
        people: number of people detected.
        gesture: a coarse body cue such as "waving" or "pointing".
        scene: a free-text scene description from a vision-language model.
    """

    faces: int | None = None
    user_facing: bool | None = None
    user_position: str | None = None
    people: int | None = None
    gesture: str | None = None
    scene: str | None = None

    def describe(self) -> str:
        """One line for prompts; empty when nothing was perceived."""
        parts: list[str] = []
        if self.faces is not None:
            parts.append(f"{self.faces} face(s) in view")
        if self.user_position:
            parts.append(f"user at your {self.user_position}")
        if self.user_facing is True:
            parts.append("the user is looking at you")
        elif self.user_facing is False:
            parts.append("the user is not looking at you")
        if self.people is not None and self.people != self.faces:
            parts.append(f"{self.people} person(s) present")
        if self.gesture:
            parts.append(f"the user is {self.gesture}")
        if self.scene:
            parts.append(f"scene: {self.scene}")
        return "; ".join(parts)


@dataclass(frozen=True)
class Observation(Record):
    """o_t^(i): one agent's textual observation of one user turn.

    ``text`` is what the user said (typed or transcribed); ``cues`` is this agent's own view.
    """

    agent: str
    turn: int
    user_id: str
    text: str
    cues: VisualCues = field(default_factory=VisualCues)
    source: str = "text"
    timestamp: float = field(default_factory=time.time)
    notes: tuple[str, ...] = ()

    def render(self) -> str:
        """The observation as the planner and coordinator read it."""
        lines = [f'The user ({self.user_id}) says: "{self.text}"']
        seen = self.cues.describe()
        if seen:
            lines.append(f"You see: {seen}.")
        lines.extend(self.notes)
        return "\n".join(lines)


@dataclass(frozen=True)
class Action(Record):
    """One parameterized primitive of the action library, e.g. ``speak(text="hi")``."""

    name: str
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", MappingProxyType(dict(self.params)))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "params": dict(self.params)}

    def __str__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{self.name}({args})"


@dataclass(frozen=True)
class Policy(Record):
    """pi_t: the ordered actions one agent will execute for a turn (possibly none).

    ``fallback`` is True when the planner gave up on the model's output and produced the safe
    no-motion policy; ``errors`` keeps what was wrong with each rejected attempt.
    """

    agent: str
    actions: tuple[Action, ...] = ()
    attempts: int = 1
    fallback: bool = False
    errors: tuple[str, ...] = ()
    raw: str = ""

    @property
    def speech(self) -> str:
        """Everything the policy says, joined."""
        return " ".join(str(a.params.get("text", "")) for a in self.actions if a.name == "speak").strip()


@dataclass(frozen=True)
class AgentScore(Record):
    """The coordinator's view of one agent for one turn."""

    agent: str
    score: float
    addressed: bool
    reason: str
    features: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Decision(Record):
    """Who answers a user turn, and why.

    ``rule`` names the layer that decided: "name" (addressed by name), "all" (everyone addressed),
    "model" (calibrated score against tau), "fail_closed" (the model failed), "robot_turn_limit",
    "local" (coordination = "none": each agent decided alone), "empty" (nothing to answer).

    ``outcome`` says what the people should see: "answer" (one robot), "silent", and with
    ``coordinator.outcomes`` on also "wait" (``standby`` answers only if the selected robot does not),
    "unclear" (nobody is sure to be meant: ``standby`` asks briefly or looks at the user) and
    "to_group" (several may answer, in order). ``outcome_reason`` is the score comparison behind it.
    """

    turn: int
    selected: tuple[str, ...]
    scores: tuple[AgentScore, ...]
    rule: str
    tau: float
    latency_s: float = 0.0
    error: str = ""
    outcome: str = ""
    standby: tuple[str, ...] = ()
    outcome_reason: str = ""


@dataclass(frozen=True)
class ExecutionResult(Record):
    """What happened when one action was executed."""

    agent: str
    action: Action
    ok: bool
    detail: str = ""
    duration_s: float = 0.0
    reasons: tuple[str, ...] = ()


@dataclass(frozen=True)
class Utterance(Record):
    """One line of the shared conversation, as working memory keeps it."""

    speaker: str
    text: str
    turn: int
    timestamp: float = field(default_factory=time.time)
