"""Who is speaking: a user identity from spoken introductions and the enrolled names in config.

Memories are stored per user, so the session needs a stable ``user_id``. Until the user says who they
are it is the configured default (``session.user_id``); "I'm Alex", "my name is Alex" or "call me
Alex" switch it to ``alex`` for the rest of the session. Enrolled names (``perception.users``) are
matched case-insensitively, so a lower-case transcript still maps onto "Alex"; a name that is not
enrolled is accepted only from the explicit phrases ("my name is", "call me") or when the
transcript capitalises it, because "I'm tired" must not make a user called Tired.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

# words that follow "I'm" / "I am" / "this is" without being a name
_NOT_NAMES = frozenset(
    """
    a an the and or but so just not no yes very really quite too also still here there back home ready
    fine good great ok okay well sorry sure glad happy sad tired hungry thirsty sleepy bored busy cold hot
    feeling going doing looking trying coming leaving talking asking saying thinking wondering waiting
    working playing listening sitting standing walking back new old fine afraid scared excited curious
    interested alone lost late early done finished sick ill better worse right wrong confused impressed
    from in on at with for to of about like your you it that this what me him her them us robot robots
    """.split()
)
_NAME = r"([A-Za-z][A-Za-z'\-]{1,30})"
_STRONG = re.compile(rf"\b(?:my name is|my name's|call me|you can call me)\s+{_NAME}", re.IGNORECASE)
_WEAK = re.compile(rf"\b(?:i am|i'm|this is|it's)\s+{_NAME}", re.IGNORECASE)


def user_slug(name: str) -> str:
    """The user id for a name: lower case, spaces and punctuation as ``-``."""
    slug = re.sub(r"[^a-z0-9]+", "-", name.strip().casefold()).strip("-")
    return slug or "participant"


@dataclass(frozen=True)
class Introduction:
    """A name heard in an utterance."""

    name: str
    user_id: str
    enrolled: bool


def find_name(text: str, enrolled: Iterable[str] = (), exclude: Iterable[str] = ()) -> Introduction | None:
    """The name the speaker gives for themselves in ``text``, if any.

    Args:
        text: one utterance.
        enrolled: known user names (canonical spelling); matched case-insensitively.
        exclude: names that are never the user's (the robots' names and aliases).
    """
    known = {n.casefold(): n for n in enrolled}
    banned = {n.casefold() for n in exclude}
    for pattern, strong in ((_STRONG, True), (_WEAK, False)):
        for m in pattern.finditer(text):
            word = m.group(1).strip("'-")
            key = word.casefold()
            if key in banned or key in _NOT_NAMES:
                continue
            if key in known:
                return Introduction(known[key], user_slug(known[key]), True)
            if strong or word[0].isupper():
                name = word[0].upper() + word[1:]
                return Introduction(name, user_slug(name), False)
    return None


class IdentityTracker:
    """Keeps the current speaker's id across the turns of one session.

    Args:
        default_user: the id used until someone introduces themselves.
        enrolled: names from ``perception.users``.
        exclude: names that belong to the robots.
    """

    def __init__(self, default_user: str, enrolled: Iterable[str] = (), exclude: Iterable[str] = ()) -> None:
        self.default_user = default_user
        self.enrolled = tuple(enrolled)
        self.exclude = tuple(exclude)
        self.user_id = default_user
        self.name: str | None = None

    def update(self, text: str) -> tuple[str, str | None]:
        """Reads one utterance; returns the user id now in force and a note when it changed."""
        intro = find_name(text, self.enrolled, self.exclude)
        if intro is None or intro.user_id == self.user_id:
            return self.user_id, None
        self.user_id, self.name = intro.user_id, intro.name
        known = "an enrolled user" if intro.enrolled else "a new user"
        return self.user_id, f"The user introduced themselves as {intro.name} ({known})."

    def reset(self) -> None:
        """A new session: back to the default user."""
        self.user_id, self.name = self.default_user, None
