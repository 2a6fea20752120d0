"""What the planner asks the model when a reply failed a check, and which retry budget that draws on.

A retry has a kind (``format``, ``character``, ``memory``, ``twin``) and details (the parse errors,
the character codes, the twin's rejections). These pure functions turn one into the next attempt's
messages and into the errors a policy records.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

from m2hri_edge.backends.base import Message
from m2hri_edge.perspective import fact_to_user
from m2hri_edge.planning.speech import memory_words

_HINTS = {
    "ai_disclaimer": "mentioning AI or language models",
    "names_trait": "naming or describing your own personality",
    "refusal": "refusing (this is a harmless chat)",
    "assistant": "offering help like an assistant",
    "list": "lists",
    "markup": "markdown",
    "garbled": "letters from other alphabets",
    "echo": "repeating what was just said (answer it instead)",
    "user_part": "speaking as if the user were doing what you are doing (you are the one doing it)",
    "own_name": "speaking of yourself by name (say I)",
}
_REMIND_AT_MOST = 4  # statements named when the planner asks again (worth_naming)


class Retry(NamedTuple):
    """A failed check that asks for another attempt: its kind and what exactly failed."""

    kind: str
    details: list[str]


def budget_key(retry: tuple[str, list[str]], budget: dict[str, int]) -> str:
    """Which retry budget a failed reply draws on: its kind's, except that a refusal after the
    character budget is spent gets one more try from the opening and "Well, " (a regenerated echo is
    often a refusal, which would leave the robot silent)."""
    kind, details = retry
    if kind == "character" and not budget["character"] and "refusal" in details:
        return "refusal"
    return kind


def describe_retry(kind: str, details: Sequence[str]) -> list[str]:
    """The errors a policy records for a failed check."""
    if kind == "character":
        return ["out of character: " + ", ".join(details)]
    if kind == "twin":
        return [f"twin: {d}" for d in details]
    if kind == "memory":
        return ["the reply used nothing recalled about the user"]
    return list(details)


def shown_its_reply(messages: list[Message], reply: str, kind: str, problems: Sequence[str], name: str
                    ) -> list[Message]:
    """The conversation extended with the model's failed reply and what to do differently."""
    if kind == "format":
        ask = "That reply was invalid: " + "; ".join(problems) + ". Reply again with valid JSON."
    elif kind == "character":
        ask = (f"Stay in character as {name}: speak naturally, without {_hint_text(problems)}. "
               "Reply again with JSON.")
    else:
        ask = ("The robot cannot do that safely: " + "; ".join(problems)
               + ". Plan again without those movements, as JSON.")
    return [*messages, Message("assistant", reply[:400]), Message("user", ask)]


def ask_again(messages: list[Message], name: str) -> list[Message]:
    """The prompt again, its last message closed by a request to answer in the agent's own words."""
    last = messages[-1]
    ask = f"\n\n(Answer as {name} in your own words: do not repeat what anyone just said.)"
    return [*messages[:-1], Message(last.role, last.content + ask)]


def remind(messages: list[Message], user: str, stated: Sequence[str], person: str = "third") -> list[Message]:
    """The prompt again, its last message closed by what the memories say about the user.

    Not shown its reply: what is asked is a different answer, not a correction of the first one.
    In the second person the memories are quoted as the robot would say them to the user.
    """
    last = messages[-1]
    if person == "second":
        known = " ".join(fact_to_user(s, user)[:1].upper() + fact_to_user(s, user)[1:]
                         for s in worth_naming(stated))
        ask = f'\n\n(Answer {user} with what you remember, for example: "{known}")'
        return [*messages[:-1], Message(last.role, last.content + ask)]
    known = "; ".join(s.rstrip(".") for s in worth_naming(stated))
    ask = f"\n\n(Answer {user} with what you remember: {known}.)"
    return [*messages[:-1], Message(last.role, last.content + ask)]


def worth_naming(stated: Sequence[str]) -> list[str]:
    """The first statements (facts come first) that each add a memory word the earlier ones lack: a
    greeting the user's reported words repeat a fact in ("Hi, this is Ruth. Ruth really loves the colour
    teal ...") was recited whole; a preference stored only as the user's words is still named."""
    named: list[str] = []
    covered: set[str] = set()
    for statement in stated:
        words = memory_words([statement], "")
        if words - covered:
            named.append(statement)
            covered |= words
        if len(named) == _REMIND_AT_MOST:
            break
    return named


def _hint_text(codes: Sequence[str]) -> str:
    return ", ".join(_HINTS.get(c, c) for c in codes)
