"""M_i <- M_i U S_mem(o_t, M_i): the LLM memory controller.

For each finished turn the controller (1) asks the chat model, under a JSON schema, for candidate facts
about the user with an importance; (2) embeds each candidate and looks up the nearest existing memories
of the same user; (3) drops exact and near duplicates without asking the model; (4) adds candidates
that resemble nothing stored; and (5) for the rest asks the model for a verdict, ADD, UPDATE (the new
fact supersedes the old one, which stays as history), DELETE (the old one no longer holds) or NOOP,
with a short reasoning field written before the verdict. The turn itself is stored as one episodic
memory: who said what, and when.

The controller only decides; :class:`m2hri_edge.memory.api.AgentMemory` applies its decisions.
"""

from __future__ import annotations

import json
import logging
import re
import threading
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import jsonschema
import numpy as np

from m2hri_edge.backends.base import BackendError, ChatBackend, Message
from m2hri_edge.memory.records import Kind, MemoryRecord, MemoryTurn
from m2hri_edge.perspective import display_name, stated_sentences, third_person

log = logging.getLogger(__name__)

Verdict = Literal["ADD", "UPDATE", "DELETE", "NOOP"]
VERDICTS: tuple[Verdict, ...] = ("ADD", "UPDATE", "DELETE", "NOOP")

EXTRACT_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "facts": {
            "type": "array",
            "maxItems": 3,
            "items": {
                "type": "object",
                "properties": {
                    "fact": {"type": "string", "minLength": 3, "maxLength": 120},
                    "importance": {"type": "integer", "minimum": 1, "maximum": 5},
                },
                "required": ["fact", "importance"],
                "additionalProperties": False,
            },
        },
        "episode_importance": {"type": "integer", "minimum": 1, "maximum": 5},
    },
    "required": ["facts", "episode_importance"],
    "additionalProperties": False,
}

_EXTRACT_SYSTEM = (
    "You extract facts about a user from what the user just said to a robot. Write each fact as one short "
    'sentence that starts with "The user". Keep only what the user stated about themselves: name, likes and '
    "dislikes, favourites, family, friends, pets, work, plans, habits, health. Never invent facts, never "
    "describe the robot, skip greetings and small talk. Return an empty list when the user stated no fact. "
    "importance: 1 (trivial) to 5 (essential to remember); episode_importance: how memorable the turn is."
)
# one example with facts and one without: small models copy the shape far better than they follow rules
_EXTRACT_EXAMPLES = (
    Message("user", 'The user (sam) said: "I\'m Sam, and I really like jazz. My sister lives in Lyon."'),
    Message(
        "assistant",
        json.dumps(
            {
                "facts": [
                    {"fact": "The user is named Sam", "importance": 4},
                    {"fact": "The user really likes jazz", "importance": 3},
                    {"fact": "The user's sister lives in Lyon", "importance": 3},
                ],
                "episode_importance": 3,
            }
        ),
    ),
    Message("user", 'The user (sam) said: "Hello! How are you today?"'),
    Message("assistant", json.dumps({"facts": [], "episode_importance": 1})),
)

_DECIDE_SYSTEM = (
    "You keep the long-term memory of a social robot. A new fact about the user was just learned. Compare "
    "it with the stored memories and decide:\n"
    "ADD: the new fact is new information; keep both.\n"
    "UPDATE: the new fact replaces a stored memory about the same thing (a changed preference, a "
    "correction, more detail); name that memory as target.\n"
    "DELETE: the new fact says a stored memory is no longer "
    "true, and adds nothing itself; name it as target.\n"
    "NOOP: the stored memories already say this.\n"
    "First write one short sentence of reasoning, then the verdict."
)

_DECIDE_EXAMPLES = (
    Message(
        "user",
        "Stored memories:\n1. The user's favourite colour is blue\n2. The user has a dog\n\n"
        "New fact: The user's favourite colour is now red",
    ),
    Message(
        "assistant",
        json.dumps(
            {
                "reasoning": "Memory 1 is about the same thing, the favourite colour, and "
                "the new fact changes it.",
                "verdict": "UPDATE",
                "target": "1",
            }
        ),
    ),
    Message(
        "user", "Stored memories:\n1. The user plays the piano\n\nNew fact: The user is learning Spanish"
    ),
    Message(
        "assistant",
        json.dumps(
            {
                "reasoning": "The new fact is about something no memory mentions.",
                "verdict": "ADD",
                "target": "none",
            }
        ),
    ),
)


def decide_schema(n_neighbours: int) -> dict[str, Any]:
    """Schema of a verdict about a candidate compared with ``n_neighbours`` numbered memories."""
    return {
        "type": "object",
        "properties": {
            # reasoning comes first so the model reasons before it commits to a verdict
            "reasoning": {"type": "string", "maxLength": 200},
            "verdict": {"enum": list(VERDICTS)},
            "target": {"enum": ["none", *[str(i) for i in range(1, n_neighbours + 1)]]},
        },
        "required": ["reasoning", "verdict", "target"],
        "additionalProperties": False,
    }


@dataclass(frozen=True)
class WriteOp:
    """One decision of the controller.

    Attributes:
        verdict: ADD, UPDATE, DELETE or NOOP.
        kind: store the candidate belongs to.
        text: the candidate memory text.
        importance: 0..1.
        vector: the candidate's embedding.
        target: id of the stored memory an UPDATE, DELETE or NOOP refers to.
        reasoning: the model's reasoning, or why no model was asked.
    """

    verdict: Verdict
    kind: Kind
    text: str
    importance: float
    vector: np.ndarray
    target: str = ""
    reasoning: str = ""


# chat backend -> {prompt: extraction}; weak keys, so a new backend never sees an old one's answers
_EXTRACTIONS: weakref.WeakKeyDictionary[Any, dict[str, dict[str, Any]]] = weakref.WeakKeyDictionary()
_EXTRACTIONS_LOCK = threading.Lock()

# (kind, user_id, vector, k) -> nearest active memories of that user with their cosine similarity
Nearest = Callable[[Kind, str, np.ndarray, int], list[tuple[MemoryRecord, float]]]
Embed = Callable[[Sequence[str]], np.ndarray]
FindHash = Callable[[Kind, str, str], str | None]


# importance of the episode of a turn that only asked questions (no model call rates it)
QUESTION_IMPORTANCE = 0.25
_WORD = re.compile(r"[a-z0-9]+(?:'[a-z]+)?")
# words an extraction adds around what the user said ("The user's favourite ... is", "The user enjoys")
_FRAME_WORDS = frozenset(
    "the a an and or but of to in on at for with by from as about this that these those it its is are was "
    "were be been being has have had do does did not no very really also just so too user user's users "
    "named name called favourite favorite favourites likes like liked loves love enjoys enjoy enjoyed "
    "prefers prefer wants want thinks think feels feel works work spends spend most some all lot lots "
    "their them they he she his her him can could would will should may might".split()
)


def statements(text: str) -> str:
    """The user's words without their questions (:func:`perspective.stated_sentences`)."""
    return " ".join(stated_sentences(text))


def _stem(word: str) -> str:
    for suffix in ("'s", "ing", "es", "ed", "s"):
        if word.endswith(suffix) and len(word) - len(suffix) >= 3:
            return word[: -len(suffix)][:6]
    return word[:6]


def ungrounded_words(fact: str, source: str, names: Sequence[str] = ()) -> list[str]:
    """The fact's content words that nothing in ``source`` supports (compared by a crude stem); the
    user's ``names`` are who the fact is about, never new."""
    said = {_stem(w) for w in _WORD.findall(" ".join([source, *names]).casefold())}
    return [w for w in _content(fact, names) if _stem(w) not in said]


def _content(fact: str, names: Sequence[str]) -> list[str]:
    who = {w for n in names for w in _WORD.findall(n.casefold())}
    return [
        w for w in _WORD.findall(fact.casefold()) if w not in _FRAME_WORDS and w.removesuffix("'s") not in who
    ]


def grounded(fact: str, source: str, names: Sequence[str] = ()) -> bool:
    """True when the fact restates what the user said: at most a third of its content words are new.

    Small models fill a slot they were not given ("Do you remember my favourite colour?" came back as
    "The user's favourite colour is red"); such a fact names a value the user never said. The user's
    ``names`` are not content: "Diego loves chess" restates Diego's "In my free time I love chess.".
    """
    content = _content(fact, names)
    return bool(content) and len(ungrounded_words(fact, source, names)) <= len(content) // 3


def episode_text(turn: MemoryTurn, *, max_reply_chars: int = 160) -> str:
    """The episodic memory of a turn: who said what."""
    parts = [f'{turn.user_id} said: "{turn.user_text.strip()}"']
    for speaker, text in turn.replies:
        text = text.strip()
        if len(text) > max_reply_chars:
            # at a word's end: a model may copy a recalled reply, cut words included
            text = text[: max_reply_chars - 1].rsplit(" ", 1)[0].rstrip() + "…"
        if text:
            parts.append(f'{speaker} replied: "{text}"')
    return " ".join(parts)


class MemoryController:
    """Decides what a turn adds to, changes in, or removes from an agent's long-term memory.

    Args:
        agent: the agent's name (for the prompt).
        chat: the shared chat model; None stores episodes only (no fact extraction).
        max_tokens: bound on each model answer.
        dedup_similarity: at or above this cosine similarity a candidate is a duplicate (NOOP).
        related_similarity: below this, a candidate resembles nothing stored and is added without asking.
        neighbours: how many stored memories the model compares a candidate with.
    """

    def __init__(
        self,
        agent: str,
        chat: ChatBackend | None,
        *,
        max_tokens: int = 200,
        dedup_similarity: float = 0.92,
        related_similarity: float = 0.6,
        neighbours: int = 3,
    ) -> None:
        self.agent = agent
        self.chat = chat
        self.max_tokens = max_tokens
        self.dedup_similarity = dedup_similarity
        self.related_similarity = related_similarity
        self.neighbours = neighbours

    # ------------------------------------------------------------------------------------ model calls
    def _ask(
        self, system: str, user: str, schema: dict[str, Any], examples: Sequence[Message] = ()
    ) -> dict[str, Any] | None:
        assert self.chat is not None
        try:
            messages = [Message("system", system), *examples, Message("user", user)]
            result = self.chat.chat(messages, schema=schema, max_tokens=self.max_tokens)
            data = json.loads(result.text)
            jsonschema.validate(data, schema)
            return data
        except (BackendError, json.JSONDecodeError, jsonschema.ValidationError) as exc:
            # a failed extraction loses this turn's facts, never the episode or earlier memories
            log.warning("memory controller of %s: model answer unusable: %s", self.agent, str(exc)[:200])
            return None

    def extract(self, turn: MemoryTurn) -> tuple[list[tuple[str, float]], float]:
        """Candidate facts (text, importance 0..1) and the episode's importance.

        Only the user's statements are shown to the model (a turn that only asks questions costs no
        call); each fact it returns is kept in the third person and only when it is grounded in them.
        """
        if self.chat is None:
            return [], 0.5
        stated = statements(turn.user_text)
        if not stated:
            return [], QUESTION_IMPORTANCE
        # only the user's words: facts come from what the user said, and a shorter prompt is faster
        said = f'The user ({turn.user_id}) said: "{stated}"'
        # every agent's controller asks the same question of the same greedy model about the same turn;
        # the first answer serves them all, halving the background load on the one shared model
        with _EXTRACTIONS_LOCK:
            try:
                cache = _EXTRACTIONS.setdefault(self.chat, {})
            except TypeError:  # a backend that cannot be weakly referenced is simply not shared
                cache = {}
            data = cache.get(said)
        if data is None:
            data = self._ask(_EXTRACT_SYSTEM, said, EXTRACT_SCHEMA, _EXTRACT_EXAMPLES)
            if data is not None:
                with _EXTRACTIONS_LOCK:
                    cache[said] = data
                    while len(cache) > 64:
                        cache.pop(next(iter(cache)))
        if data is None:
            return [], 0.5
        facts = []
        seen = set()
        names = (turn.user_id, display_name(turn.user_id))
        for item in data["facts"]:
            text = third_person(" ".join(str(item["fact"]).split()))
            if not grounded(text, stated, names):
                log.info("memory controller of %s: dropped a fact the user did not state: %r (new words: %s)",
                         self.agent, text, ", ".join(ungrounded_words(text, stated, names)))
                continue
            if text.casefold() not in seen:  # grounded: never empty
                seen.add(text.casefold())
                facts.append((text, (int(item["importance"]) - 1) / 4.0))
        # a turn is at least as memorable as what it taught: small models rate nearly every turn 1
        episode = max([(int(data["episode_importance"]) - 1) / 4.0, *(imp for _, imp in facts)])
        return facts, episode

    def decide(
        self, candidate: str, neighbours: Sequence[tuple[MemoryRecord, float]]
    ) -> tuple[Verdict, str, str]:
        """(verdict, target id or "", reasoning) for a candidate similar to stored memories."""
        if self.chat is None:
            return "ADD", "", "no model to compare with; kept"
        listing = "\n".join(f"{i}. {rec.text}" for i, (rec, _) in enumerate(neighbours, start=1))
        prompt = f"Stored memories:\n{listing}\n\nNew fact: {candidate}"
        data = self._ask(_DECIDE_SYSTEM, prompt, decide_schema(len(neighbours)), _DECIDE_EXAMPLES)
        if data is None:
            return "ADD", "", "verdict unusable; kept the new fact"
        verdict: Verdict = data["verdict"]
        target = ""
        if data["target"] != "none":
            target = neighbours[int(data["target"]) - 1][0].id
        if verdict in ("UPDATE", "DELETE") and not target:
            # an UPDATE or DELETE without a target would lose the new fact or change nothing
            verdict = "ADD"
        return verdict, target, str(data["reasoning"])

    # ------------------------------------------------------------------------------------- the turn
    def process(
        self, turn: MemoryTurn, *, embed: Embed, nearest: Nearest, find_hash: FindHash
    ) -> list[WriteOp]:
        """All decisions for one turn: the episode first, then each candidate fact."""
        from m2hri_edge.memory.records import content_hash

        facts, episode_importance = self.extract(turn)
        episode = episode_text(turn)
        texts = [episode] + [f for f, _ in facts]
        vectors = embed(texts)
        ops: list[WriteOp] = []
        candidates: list[tuple[Kind, str, float]] = [("episodic", episode, episode_importance)]
        candidates += [("semantic", text, imp) for text, imp in facts]
        for (kind, text, importance), vec in zip(candidates, vectors, strict=True):
            same = find_hash(kind, turn.user_id, content_hash(turn.user_id, text))
            if same:
                ops.append(WriteOp("NOOP", kind, text, importance, vec, same, "exact duplicate"))
                continue
            near = nearest(kind, turn.user_id, vec, self.neighbours)
            if near and near[0][1] >= self.dedup_similarity:
                ops.append(
                    WriteOp(
                        "NOOP",
                        kind,
                        text,
                        importance,
                        vec,
                        near[0][0].id,
                        f"near duplicate ({near[0][1]:.2f})",
                    )
                )
                continue
            related = [(r, s) for r, s in near if s >= self.related_similarity]
            if kind == "episodic" or not related:
                ops.append(WriteOp("ADD", kind, text, importance, vec, "", "nothing similar stored"))
                continue
            verdict, target, reasoning = self.decide(text, related)
            ops.append(WriteOp(verdict, kind, text, importance, vec, target, reasoning))
        return ops
