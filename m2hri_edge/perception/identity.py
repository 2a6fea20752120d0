"""Who is speaking: a user identity from spoken self-introductions and the enrolled names in config.

Memories are stored per user, so a wrong switch hands one person another's memories. The session's
``user_id`` is the configured default (``session.user_id``) until the user introduces themselves,
and only a clear self-introduction changes it at once:

- an explicit phrase: "my name is Alex", "call me Alex", "the name's Alex", "I go by Alex";
- "I'm Alex" / "I am Alex" opening the utterance (after greetings or the robots' names) and ending
  the clause; "this is Alex" / "it's Alex" only after a greeting or followed by "speaking" or "here";
- "Alex here" / "Alex speaking" opening the utterance.

The name must look like a name: not a robot's name, not a possessive ("It's Orion's turn"), not a
weekday, month, nationality or other common word ("I'm Italian", "Call me later"), and capitalised
unless it is enrolled (``perception.users``) or follows an explicit phrase. A name heard in a weaker
form ("Nova, this is Alice on the photo") only becomes *pending*: the user stays who they were and
the robots are told the name is unconfirmed; it takes effect when one of the next turns gives the
same name again ("Yes, Alice", "I'm Alice"). ``scripts/identity_figures.py`` measures this on the
labelled set in ``tests/fixtures/identity/``.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

from m2hri_edge.perception.not_names import is_common_word

# letters of any script ("José", "Łukasz"), inner hyphens and apostrophes, but not a possessive 's
_NAME_RE = r"[^\W\d_](?:[^\W\d_]|-|'(?![sS]\b)[^\W\d_])+"
_TITLE = r"(?:(?:professor|prof|doctor|dr|mr|mrs|ms|miss|mx|sir|madam)\.?\s+)?"
_EXPLICIT = re.compile(
    r"(?:\b(?:my (?:first |full |real )?name(?: is|'s)|the name's)|(?:^|[.!?,]\s*)name's"
    r"|\b(?:(?:you can |you may |please |just )?call me|(?:everyone|everybody|people|friends) calls? me"
    r"|i'm called|i am called|i go by))"
    rf"\s+(?:actually\s+|just\s+)?{_TITLE}(?P<name>{_NAME_RE})",
    re.IGNORECASE,
)
_SELF = re.compile(
    r"\b(?P<verb>i'm|i am|this is|it's me(?: again)?,?|it is me(?: again)?,?|it's|it is)\s+"
    rf"{_TITLE}(?P<name>{_NAME_RE})",
    re.IGNORECASE,
)
_HERE = re.compile(rf"(?P<name>{_NAME_RE})\s+(?:here|speaking)\b", re.IGNORECASE)
_NEGATED = re.compile(r"\b(?:don't|do not|never|not|didn't|did not|doesn't|won't)\s+$", re.IGNORECASE)
# words that may come before a self-introduction that opens an utterance
_OPENERS = frozenset(
    """hi hello hey hiya howdy greetings good morning afternoon evening day there yes yeah yep ok okay oh well
    so and sorry um uh er hm hmm right robots robot everyone everybody both of you all guys folks again
    dear let me introduce myself allow first nice to meet you pleased thanks thank alright cool
    great""".split()
)
_GREETINGS = frozenset("hi hello hey hiya howdy greetings morning afternoon evening".split())
# words that may follow a name without making it part of a longer phrase ("I'm Alice's mother")
_FOLLOWERS = frozenset(
    """and but so by please here speaking again actually too though now nice what how from remember i i'm
    if okay ok you can could would will let pleased glad""".split()
)
_CONFIRM = re.compile(
    rf"^\s*(?:yes|yeah|yep|yup|correct|right|exactly|that's right|that is right|that's me|indeed)"
    rf"[\s,.!:;-]+(?:(?:it's|i'm|i am|my name is)\s+)?(?P<name>{_NAME_RE})\W*$",
    re.IGNORECASE,
)
_WORD = re.compile(r"[a-z][a-z'\-]*")


def user_slug(name: str) -> str:
    """The user id for a name: lower case, spaces and punctuation as ``-``, letters of any script kept."""
    slug = re.sub(r"[\W_]+", "-", name.strip().casefold()).strip("-")
    return slug or "participant"


@dataclass(frozen=True)
class Introduction:
    """A name heard in an utterance; ``clear`` when it may change the user at once."""

    name: str
    user_id: str
    enrolled: bool
    clear: bool = True


class _Names:
    """What counts as a name: enrolled names, robots' names, and common words that are not names."""

    def __init__(self, enrolled: Iterable[str], exclude: Iterable[str]) -> None:
        self.known = {n.casefold(): n for n in enrolled}
        self.banned = {n.casefold() for n in exclude}

    def accept(self, word: str, *, explicit: bool) -> str | None:
        """The canonical spelling of ``word`` as a user's name, or None."""
        key = word.casefold().strip("'-")
        if key in self.known:
            return self.known[key]
        if key in self.banned or is_common_word(key) or len(key) < 2:
            return None
        if not (explicit or word[0].isupper()):
            return None  # lower case and not enrolled: "i'm fine" is not a user called Fine
        return word[0].upper() + word[1:]


def _normalise(text: str) -> str:
    return text.replace("\u2019", "'").replace("\u2018", "'")


def _opens(before: str, names: _Names) -> bool:
    """Whether only greetings, the robots' names or a finished sentence come before a match."""
    tail = re.split(r"[.!?:;]\s", before + " ")[-1]
    return all(w in _OPENERS or w in names.banned for w in _WORD.findall(tail.casefold()))


def _after(text: str, end: int) -> tuple[str, bool]:
    """The next word after ``end`` ("" at a clause end) and whether the name ends its phrase there."""
    rest = text[end:]
    if re.match(r"'s\b", rest, re.IGNORECASE):
        return "'s", False  # a possessive: "It's Orion's turn"
    if not rest.strip() or re.match(r"\s*[,.!?;:)\-]", rest):
        return "", True
    m = re.match(r"\s+([^\W\d_][\w'\-]*)", rest)
    word = m.group(1) if m else ""
    return word, word.casefold() in _FOLLOWERS


def _second_name(text: str, end: int, names: _Names) -> tuple[str, int]:
    """A capitalised second part of a name ("Mary Ann"), and where it ends; ("", end) if none."""
    m = re.match(rf"\s+({_NAME_RE})", text[end:])
    if not m or not m.group(1)[0].isupper() or names.accept(m.group(1), explicit=False) is None:
        return "", end
    return m.group(1), end + m.end()


def _explicit(text: str, names: _Names) -> Introduction | None:
    for m in _EXPLICIT.finditer(text):
        if _NEGATED.search(text[: m.start()]):
            continue
        name = names.accept(m.group("name"), explicit=True)
        if name is None:
            continue
        extra, end = _second_name(text, m.end("name"), names)
        _, ends = _after(text, end)
        if extra:
            name = f"{name} {extra}"
        return _intro(name, names, clear=ends)
    return None


def _self(text: str, names: _Names) -> Introduction | None:
    for m in _SELF.finditer(text):
        name = names.accept(m.group("name"), explicit=False)
        if name is None:
            continue
        follower, ends = _after(text, m.end("name"))
        if follower == "'s":
            continue
        before = text[: m.start()]
        clear = ends and _opens(before, names)
        if m.group("verb").casefold() in ("this is", "it's", "it is"):
            greeted = any(w in _GREETINGS for w in _WORD.findall(before.casefold()))
            clear = clear and (greeted or follower.casefold() in ("speaking", "here", "again"))
        return _intro(name, names, clear=clear)
    for m in _HERE.finditer(text):
        name = names.accept(m.group("name"), explicit=False)
        if name is not None and _opens(text[: m.start()], names):
            return _intro(name, names, clear=True)
    return None


def _intro(name: str, names: _Names, *, clear: bool) -> Introduction:
    return Introduction(name, user_slug(name), name.casefold() in names.known, clear)


def find_name(text: str, enrolled: Iterable[str] = (), exclude: Iterable[str] = ()) -> Introduction | None:
    """The name the speaker gives for themselves in ``text``, if any (see the module docstring).

    Args:
        text: one utterance.
        enrolled: known user names (canonical spelling); matched case-insensitively.
        exclude: names that are never the user's (the robots' names and aliases).
    """
    names = _Names(enrolled, exclude)
    text = _normalise(text)
    return _explicit(text, names) or _self(text, names)


class IdentityTracker:
    """Keeps the current speaker's id across the turns of one session.

    Args:
        default_user: the id used until someone introduces themselves.
        enrolled: names from ``perception.users``.
        exclude: names that belong to the robots.
        confirm_turns: how many later turns may confirm a pending name.
    """

    def __init__(self, default_user: str, enrolled: Iterable[str] = (), exclude: Iterable[str] = (),
                 confirm_turns: int = 2) -> None:
        self.default_user = default_user
        self.enrolled = tuple(enrolled)
        self.exclude = tuple(exclude)
        self.confirm_turns = confirm_turns
        self.user_id = default_user
        self.name: str | None = None
        self.pending: Introduction | None = None
        self._pending_left = 0

    def update(self, text: str) -> tuple[str, str | None]:
        """Reads one utterance; returns the user id now in force and a note for the robots, if any."""
        intro = find_name(text, self.enrolled, self.exclude)
        confirmed = self._confirms(text, intro)
        if confirmed is not None:
            intro = confirmed
        elif intro is not None and not intro.clear:
            return self._hold(intro)
        self._pending_left -= 1
        if self._pending_left <= 0:
            self.pending = None
        if intro is None or intro.user_id == self.user_id:
            return self.user_id, None
        self.user_id, self.name, self.pending = intro.user_id, intro.name, None
        known = "an enrolled user" if intro.enrolled else "a new user"
        return self.user_id, f"The user introduced themselves as {intro.name} ({known})."

    def _confirms(self, text: str, intro: Introduction | None) -> Introduction | None:
        """The pending introduction when ``text`` repeats its name ("Yes, Alice", "I'm Alice")."""
        if self.pending is None:
            return None
        if intro is not None and intro.user_id == self.pending.user_id:
            return self.pending
        m = _CONFIRM.match(_normalise(text))
        if m and user_slug(m.group("name")) == self.pending.user_id:
            return self.pending
        return None

    def _hold(self, intro: Introduction) -> tuple[str, str | None]:
        if intro.user_id == self.user_id:
            return self.user_id, None
        self.pending, self._pending_left = intro, self.confirm_turns
        return self.user_id, (
            f"The user may have given the name {intro.name}, but it is not clear that they meant "
            "themselves; do not assume it is their name (ask if it matters)."
        )

    def reset(self) -> None:
        """A new session: back to the default user."""
        self.user_id, self.name, self.pending, self._pending_left = self.default_user, None, None, 0
