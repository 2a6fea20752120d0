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


# first-person words of a user's line, as a third person would report them
_FIRST_PERSON = (
    (re.compile(r"\bI'm\b|\bI am\b", re.I), "{who} is"),
    (re.compile(r"\bI've\b|\bI have\b", re.I), "{who} has"),
    (re.compile(r"\bI'd\b", re.I), "{who} would"),
    (re.compile(r"\bI'll\b", re.I), "{who} will"),
    (re.compile(r"\bmyself\b", re.I), "{who}"),
    (re.compile(r"\bmine\b", re.I), "{who}'s"),
    (re.compile(r"\bmy\b", re.I), "{who}'s"),
    (re.compile(r"\bme\b", re.I), "{who}"),
)
# a first-person word anywhere: what third_person rewrites
FIRST_PERSON = re.compile(r"\b(I|me|my|mine|myself)\b", re.I)
_QUOTE = re.compile(r'^(?P<who>[^"]+?) said: "(?P<said>[^"]*)"')
# an imperative that asks for something: "Suggest a hobby for me.", "Please recommend a film."
REQUEST = re.compile(r"^\W*(?:please\s+)?(?:suggest|recommend|tell|remind|pick|choose|name|give)\b", re.I)
# a question or request about the user: "What do I like?",
# "What should we eat tonight?", "Suggest a hobby for me."
_ABOUT_US = re.compile(r"\b(I|me|my|mine|myself|we|us|our)\b", re.I)
_SENTENCE = re.compile(r"[^.!?]+[.!?]*")
_THE_USER = re.compile(r"\b[Tt]he user\b")
# a question's auxiliary before "I": "do I like" -> "does Ruth like"
_INVERTED = re.compile(r"\b(do|don't|am|have|haven't|was|did|didn't|can|could|will|would|should)\s+I\b", re.I)
# "I" then its verb, perhaps after adverbs: "I really love" -> "Ruth really loves"; the word "I" only, not
# the capital that opens "In", "It", "If" or a name put in before it ("Ines" became "Inesnes")
# adverbs between a subject and its verb, which the verb agrees across ("I really love", "the user now lives")
_ADVERBS = (r"(?:\s+(?:really|also|just|always|usually|often|never|mostly|absolutely|honestly|totally|"
            r"actually|still|now|sometimes|rarely|especially|truly|definitely|mainly|generally|normally|even))*")
_SUBJECT = re.compile(rf"\bI\b({_ADVERBS})(?:\s+([A-Za-z][A-Za-z']*))?")
_SAME_FORM = {
    "can",
    "could",
    "will",
    "would",
    "shall",
    "should",
    "may",
    "might",
    "must",
    "can't",
    "cannot",
    "won't",
    "wouldn't",
    "couldn't",
    "shouldn't",
    "did",
    "didn't",
    "was",
    "wasn't",
    "had",
    "hadn't",
}
# past forms that do not end in -ed: the same after any subject ("I grew up" -> "Ruth grew up")
_IRREGULAR_PAST = frozenset("""grew went came saw took made got gave told said knew thought found left felt became
    began ran wrote drove bought brought ate drank met sang swam spoke broke chose fell flew forgot held kept
    lost paid sat slept spent stood taught understood won wore""".split())
# irregular third-person forms, after "I" and before it in a question ("am I" -> "is Ruth")
_VERB_FORMS = {"do": "does", "don't": "doesn't", "am": "is", "have": "has", "haven't": "hasn't", "go": "goes"}


def _third_person_verb(verb: str) -> str:
    low = verb.lower()
    if low in _VERB_FORMS:
        return _VERB_FORMS[low]
    if low in _SAME_FORM or low in _IRREGULAR_PAST or low.endswith("ed") or "'" in low:
        return verb
    if re.search(r"(s|sh|ch|x|z|o)$", low):
        return verb + "es"
    if re.search(r"[^aeiou]y$", low):
        return verb[:-1] + "ies"
    return verb + "s"


def introduction(name: str) -> re.Pattern[str]:
    """Someone saying they are ``name``: "I'm Ruth", "I am Ruth", "my name is Ruth", "call me Ruth"."""
    return re.compile(rf"\b(?:I'm|I am|my name is|call me)\s+{re.escape(name)}\b", re.I)


def third_person(text: str, who: str = "the user") -> str:
    """``text`` said by a user, with its first-person words turned into ``who`` and verbs to agree.

    A small model copies what it is shown: shown "My favourite colour is teal", a robot says it as
    its own favourite; shown "the user's favourite colour is teal", it tells the user. Verbs agree
    with ``who``, so that the report reads as one person telling about another.

    Example:
        >>> third_person("Hi, I'm Ruth. I really love teal. What do I like?", "Ruth")
        'Hi, this is Ruth. Ruth really loves teal. What does Ruth like?'
    """
    text = introduction(who).sub(f"this is {who}", text)
    for pattern, repl in _FIRST_PERSON:
        text = pattern.sub(repl.format(who=who), text)
    text = _INVERTED.sub(lambda m: f"{_VERB_FORMS.get(m[1].lower(), m[1])} {who}", text)

    def subject(m: re.Match[str]) -> str:
        verb = f" {_third_person_verb(m[2])}" if m[2] else ""
        return f"{who}{m[1]}{verb}"

    text = _SUBJECT.sub(subject, text)
    return text[:1].upper() + text[1:] if text else text


def display_name(user_id: str) -> str:
    """How a user id reads in a prompt: "ruth" -> "Ruth"; ids that are not a plain name stay as they are."""
    return user_id.capitalize() if re.fullmatch(r"[a-z]+", user_id) else user_id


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
        if not quote or quote["who"].casefold() not in {str(user).casefold(), display_name(str(user)).casefold()}:
            return None
        return f"You told me: {second_person(_without_vocative(quote['said']))}", text[quote.end():]
    return f'"{_capital(fact_to_user(text))}"', ""


_YOU_FORMS = (
    (re.compile(r"\bI'm\b|\bI am\b", re.I), "you're"),
    (re.compile(r"\bwas I\b", re.I), "were you"),
    (re.compile(r"\bam I\b", re.I), "are you"),
    (re.compile(r"\bI was\b", re.I), "you were"),
    (re.compile(r"\bI've\b", re.I), "you've"),
    (re.compile(r"\bI'd\b", re.I), "you'd"),
    (re.compile(r"\bI'll\b", re.I), "you'll"),
    (re.compile(r"\bmyself\b", re.I), "yourself"),
    (re.compile(r"\bmine\b", re.I), "yours"),
    (re.compile(r"\bmy\b", re.I), "your"),
    (re.compile(r"\bme\b", re.I), "you"),
    (re.compile(r"\bI\b"), "you"),
)
_BE_TO_YOU = {"is": "are", "was": "were", "has": "have", "does": "do"}


# a capitalized word and a comma that open the user's words are the robot addressed ("Nova, my dog ..."),
# unless it is one of these openers
_VOCATIVE = re.compile(r"^\s*(?:(?:hi|hey|hello|ok|okay|and|so),?\s+)?([A-Z][a-z]+),\s*")
_OPENERS = frozenset("well yes no oh so okay ok hi hey hello sorry thanks right now look honestly actually also "
                     "and but anyway please wow".split())


def _without_vocative(said: str) -> str:
    m = _VOCATIVE.match(said)
    return said[m.end():] if m and m[1].lower() not in _OPENERS else said


def second_person(text: str) -> str:
    """The user's own first-person words as said back to them: "My dog is Pepper" -> "your dog is Pepper"."""
    for pattern, repl in _YOU_FORMS:
        text = pattern.sub(repl, text)
    return text


def fact_to_user(fact: str, who: str = "the user") -> str:
    """A fact about ``who`` as said to them: "The user's sister lives in Lyon" -> "your sister lives in Lyon".

    ``who`` is "the user" for a stored fact, or the user's name for a statement that names them
    ('Ruth said: "Ruth really loves teal"' -> "you told me you really love teal").
    """
    name = rf"\b{re.escape(who)}" if who != "the user" else r"\b[Tt]he user"
    fact = re.sub(name + r' said: "([^"]*)"', lambda m: f"you told me: {_without_vocative(m[1])}", fact, flags=re.I)
    fact = re.sub(name + r"'s\b", "your", fact, flags=re.I)
    fact = re.sub(name + r" (is|was|has|does)\b", lambda m: f"you {_BE_TO_YOU[m[1].lower()]}", fact, flags=re.I)
    fact = re.sub(name + rf"({_ADVERBS})\s+([a-z]+s)\b", lambda m: f"you{m[1]} {_base_form(m[2])}", fact,
                  flags=re.I)
    fact = re.sub(name + r"\b", "you", fact, flags=re.I)
    return fact.rstrip(".") + "."


def _base_form(verb: str) -> str:
    """The form after "you" of a third-person verb: likes -> like, studies -> study, watches -> watch."""
    if verb.endswith("ies") and len(verb) > 4:
        return verb[:-3] + "y"
    if verb.endswith(("ches", "shes", "sses", "xes", "zzes", "oes")):
        return verb[:-2]
    if verb.endswith("s") and not verb.endswith("ss"):
        return verb[:-1]
    return verb


def _capital(text: str) -> str:
    return text[:1].upper() + text[1:]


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


def asks_about_user(words: str) -> bool:
    """True for a question or request that concerns the user: first person and a question mark, or an
    imperative asking for a suggestion. Recall ranks such a question by the kind of preference it asks
    for, and the planner's memory check applies to its answer."""
    return bool(_ABOUT_US.search(words)) and (words.rstrip().endswith("?") or bool(REQUEST.match(words)))


def stated_sentences(text: str) -> list[str]:
    """The sentences of ``text`` that are not questions: a
    question asks about facts, it does not state them."""
    return [s for raw in _SENTENCE.findall(text) if (s := raw.strip()) and not s.endswith("?")]
