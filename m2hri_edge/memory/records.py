"""The records long-term memory keeps, and the messages it exchanges with the session.

A :class:`MemoryRecord` is one stored memory with full provenance. :class:`MemoryTurn` is what the
session hands to :meth:`AgentMemory.remember` after a turn; :class:`MemoryHit` is what recall returns.
"""

from __future__ import annotations

import hashlib
import re
import time
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from m2hri_edge.perspective import (
    REQUEST,
    capitalized,
    display_name,
    fact_to_user,
    second_person,
    stated_sentences,
    third_person,
    without_vocative,
)

Kind = Literal["semantic", "episodic"]
KINDS: tuple[Kind, ...] = ("semantic", "episodic")
# status of a record: "active" records are recalled; "superseded" ones are kept as history
STATUSES = ("active", "superseded")

# user_id of the optional group scope every user of a session can see
SHARED_SCOPE = "__shared__"

_WS = re.compile(r"\s+")


def normalize_text(text: str) -> str:
    """Case- and whitespace-folded text, the form duplicates are detected on."""
    return _WS.sub(" ", text.casefold()).strip()


_QUOTE = re.compile(r'^(?P<who>[^"]+?) said: "(?P<said>[^"]*)"')
_THE_USER = re.compile(r"\b[Tt]he user\b")


def content_hash(user_id: str, text: str) -> str:
    """Hash of a memory's normalized text within one user's scope (exact-duplicate filter)."""
    return hashlib.sha256(f"{user_id}\x00{normalize_text(text)}".encode()).hexdigest()[:32]


@dataclass(frozen=True)
class MemoryRecord:
    """One long-term memory with its provenance.

    Attributes:
        id: unique id of the memory.
        kind: "semantic" (a fact about a user, object or the environment) or "episodic" (an experience).
        user_id: the user the memory is about; :data:`SHARED_SCOPE` for the group.
        text: the memory as recalled into prompts.
        source_text: the utterance(s) it was extracted from.
        session_id: session it came from.
        turn: turn number within that session.
        created_at: unix time it was stored.
        last_accessed: unix time it was last recalled (created_at until then).
        importance: 0..1, how much it should matter when ranking.
        status: "active" or "superseded".
        supersedes: id of the record this one replaced (UPDATE), if any.
        superseded_by: id of the record that replaced this one, if any.
        evidence: source references, e.g. LoCoMo dialogue ids.
        context: extra text indexed with the memory but not shown (e.g. the previous utterance).
    """

    id: str
    kind: Kind
    user_id: str
    text: str
    source_text: str = ""
    session_id: str = ""
    turn: int = 0
    created_at: float = field(default_factory=time.time)
    last_accessed: float = 0.0
    importance: float = 0.5
    status: str = "active"
    supersedes: str = ""
    superseded_by: str = ""
    evidence: tuple[str, ...] = ()
    context: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"memory kind {self.kind!r} is not allowed; use one of {', '.join(KINDS)}")
        if self.status not in STATUSES:
            raise ValueError(
                f"memory status {self.status!r} is not allowed; use one of {', '.join(STATUSES)}"
            )
        if not self.user_id:
            raise ValueError("a memory needs a user_id")
        if not self.text.strip():
            raise ValueError("a memory needs non-empty text")
        if not 0.0 <= self.importance <= 1.0:
            raise ValueError(f"memory importance must be within 0..1, got {self.importance!r}")
        if not self.last_accessed:
            object.__setattr__(self, "last_accessed", self.created_at)
        object.__setattr__(self, "evidence", tuple(self.evidence))

    @property
    def hash(self) -> str:
        """Exact-duplicate key (see :func:`content_hash`)."""
        return content_hash(self.user_id, self.text)

    @property
    def index_text(self) -> str:
        """What the lexical and dense indexes see: the text plus its hidden context."""
        return f"{self.text}\n{self.context}" if self.context else self.text

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "kind": self.kind,
            "user_id": self.user_id,
            "text": self.text,
            "source_text": self.source_text,
            "session_id": self.session_id,
            "turn": self.turn,
            "created_at": self.created_at,
            "last_accessed": self.last_accessed,
            "importance": self.importance,
            "status": self.status,
            "supersedes": self.supersedes,
            "superseded_by": self.superseded_by,
            "evidence": list(self.evidence),
            "context": self.context,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MemoryRecord:
        data = dict(data)
        data["evidence"] = tuple(data.get("evidence", ()))
        return cls(**data)

    def evolve(self, **changes: Any) -> MemoryRecord:
        """A copy with ``changes`` applied."""
        return replace(self, **changes)


@dataclass(frozen=True)
class MemoryHit:
    """One recalled memory with its fused score and where it came from.

    Attributes:
        text: the memory text.
        kind: "semantic" or "episodic".
        score: final ranking score (relevance, recency and importance combined).
        provenance: id, user, session, turn, created_at, evidence and the per-signal ranks.
    """

    text: str
    kind: Kind
    score: float
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def id(self) -> str:
        return str(self.provenance.get("id", ""))

    def to_dict(self) -> dict[str, Any]:
        return {
            "text": self.text,
            "kind": self.kind,
            "score": self.score,
            "provenance": dict(self.provenance),
        }


@dataclass(frozen=True)
class MemoryTurn:
    """One finished turn, handed to the memory controller after the robots answered.

    Attributes:
        user_id: who spoke.
        session_id: the session the turn belongs to.
        turn: turn number.
        user_text: what the user said.
        replies: (speaker, text) for each robot that answered.
        timestamp: when the turn happened (unix time).
    """

    user_id: str
    session_id: str
    turn: int
    user_text: str
    replies: tuple[tuple[str, str], ...] = ()
    timestamp: float = field(default_factory=time.time)

    def __post_init__(self) -> None:
        object.__setattr__(self, "replies", tuple((str(s), str(t)) for s, t in self.replies))

    def render(self) -> str:
        """The turn as a short transcript."""
        lines = [f"User ({self.user_id}): {self.user_text}"]
        lines.extend(f"{speaker}: {text}" for speaker, text in self.replies)
        return "\n".join(lines)


def render_hits(hits: list[MemoryHit], *, max_chars: int = 200, person: str = "third") -> str:
    """The recalled memories for the planner prompt: one short line per hit, empty when none.

    Facts come first (what is known about the user), then episodes (what happened), each in ranking
    order. With ``person="third"`` the user is named everywhere ("Ruth's favourite colour is teal",
    'Ruth said: "What does Ruth like?"'); with "second", what concerns the user reads as the robot
    would say it to them ('"Your favourite colour is teal."', "You told me: your dog is called Pepper."),
    so that a model copying it speaks to the user, never about them or as them.
    """
    lines = []
    for hit in sorted(hits, key=lambda h: h.kind != "semantic"):  # stable: ranking order within a kind
        text = _WS.sub(" ", hit.text).strip()
        if len(text) > max_chars:
            text = text[: max_chars - 1].rstrip() + "…"
        when = hit.provenance.get("created_at")
        stamp = time.strftime("%Y-%m-%d", time.gmtime(float(when))) if when else ""
        tag = "fact" if hit.kind == "semantic" else f"episode {stamp}".strip()
        said = _to_user(hit, text) if person == "second" else None
        named = said or _about_user(hit, text)
        lines.append(f"- ({tag}) {''.join(named) if named else text}")
    return "\n".join(lines)


def _to_user(hit: MemoryHit, text: str) -> tuple[str, str] | None:
    """``text`` as the robot would say it to the hit's user, and what follows it; None when it is not
    about the user (shared scope, no user, or an episode of someone else's words)."""
    user = hit.provenance.get("user_id")
    if not user or user == SHARED_SCOPE:
        return None
    if hit.kind == "episodic":
        quote = _QUOTE.match(text)
        heard = {str(user).casefold(), display_name(str(user)).casefold()}
        if not quote or quote["who"].casefold() not in heard:
            return None
        return f"You told me: {second_person(without_vocative(quote['said']))}", text[quote.end():]
    return f'"{capitalized(fact_to_user(text))}"', ""



def _about_user(hit: MemoryHit, text: str) -> tuple[str, str] | None:
    """``text`` (``hit``'s text, normalized) as a statement naming its user, and what follows it.

    A fact with "the user" replaced by the user's name, and nothing after it; an episode's user's
    words in reported form, so the robot never says them as its own, then the robots' replies.
    None when there is no such statement: a fact of the shared scope or without a user, an episode
    not in the 'X said: "..."' form.
    """
    if hit.kind == "episodic":
        quote = _QUOTE.match(text)
        if not quote:
            return None
        who = display_name(quote["who"])
        return f'{who} said: "{third_person(quote["said"], who)}"', text[quote.end():]
    user = hit.provenance.get("user_id")
    if not user or user == SHARED_SCOPE:
        return None
    return _THE_USER.sub(display_name(str(user)), text), ""


def user_statements(hits: list[MemoryHit]) -> list[str]:
    """What the recalled memories say about their user, facts first, each in ranking order: each fact
    about the user and the user's own words of each episode, named and reported as :func:`render_hits`
    shows them; the robots' replies and the shared scope are left out. The planner's memory check looks for
    these in a reply to a question about the user, and names them when it asks again.
    """
    out = []
    for hit in sorted(hits, key=lambda h: h.kind != "semantic"):  # facts first, as render_hits
        user = hit.provenance.get("user_id")
        if user and user != SHARED_SCOPE and (named := _about_user(hit, stated_part(hit))):
            out.append(named[0])
    return out


_REPLY = re.compile(r'(?P<who>[^"\s]+) replied: "(?P<said>[^"]*)"')


def recalled_replies(hits: list[MemoryHit]) -> list[str]:
    """What the robots said in the recalled episodes, as "Nova: ..." lines: a robot that says one of
    them again repeats itself (a model shown its earlier reply tends to say it word for word)."""
    return [f"{m['who']}: {m['said'].strip()}" for h in hits if h.kind == "episodic"
            for m in _REPLY.finditer(_WS.sub(" ", h.text))]


def stated_part(hit: MemoryHit) -> str:
    """``hit``'s normalized text, an episode's user's words without their questions and requests: they
    say nothing about the user, and an earlier "Suggest a hobby for me." was the statement nearest to
    the next request for a suggestion. "" when nothing is left."""
    text = _WS.sub(" ", hit.text).strip()
    quote = _QUOTE.match(text) if hit.kind == "episodic" else None
    if quote is None:
        return text
    kept = [s for s in stated_sentences(quote["said"]) if not REQUEST.match(s)]
    return f'{quote["who"]} said: "{" ".join(kept)}"' if kept else ""

