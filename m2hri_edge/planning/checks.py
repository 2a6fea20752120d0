"""The checks a reply passes before it is said or done: per action while it streams, or as a whole.

:class:`StreamChecks` offers each streamed action to the same checks the whole-policy path applies
(schema item, motion limit, echoes, character, word budget, memory use, the twin) and dispatches it
when it passes; :func:`cap_motions` and :func:`limit_speech` hold a whole policy to the limits.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from m2hri_edge.personality import Behaviour, character_violations, scrub
from m2hri_edge.planning.actions import MOTION_ACTIONS, ActionLibrary
from m2hri_edge.planning.requests import gives_user
from m2hri_edge.planning.retries import Retry, describe_retry
from m2hri_edge.planning.speech import (
    drop_echoed_sentences,
    is_echo,
    repaired,
    speaks_of_itself,
    split_sentences,
    uses_memory,
)
from m2hri_edge.planning.stream import Piece
from m2hri_edge.types import Action

# dispatch(action) -> None once the twin accepted the action and it was handed to execution, else why not
Dispatch = Callable[[Action], "str | None"]


class StreamChecks:
    """The per-action checks of one streamed attempt, and what it dispatched.

    A failed check asks for a retry only while nothing has been dispatched and the retry budget of
    its kind allows; otherwise the offending action (or sentence) is dropped and noted.
    """

    def __init__(self, library: ActionLibrary, behaviour: Behaviour, max_chars: int, previous: Sequence[str],
                 dispatch: Dispatch, allows: Callable[[Retry], bool], user: str = "",
                 memory_keys: frozenset[str] = frozenset(), stated: Sequence[str] = (),
                 said_before: Sequence[str] = (), placed: tuple[Action, ...] = (), name: str = "") -> None:
        self.library = library
        self.name = name  # the robot's own name, which it must not speak of itself by
        self.placed = placed  # the requested actions, dispatched before the model wrote anything
        self.said_before = said_before  # PlanRequest.said_before
        self.stated = stated  # the user's recalled statements: how their memory words are spelt
        self.memory_keys = memory_keys  # Planner.memory_keys: the first speech must use one
        self.user = user  # the user's name as the prompt gives it
        self.behaviour = behaviour
        self.max_chars = max_chars
        self.previous = list(previous)
        self.dispatch = dispatch
        self.allows = allows  # the retry budgets, owned by the planner's loop
        self.accepted: list[Action] = []
        self.notes: list[str] = []
        self.echoed = False
        self.unused = ""  # a first speech that used no memory word, as the model wrote it
        self._motions = len(placed)
        self._words_left = behaviour.max_words
        self._said: list[str] = []
        self._items = 0

    def _fail(self, kind: str, details: list[str]) -> Retry | None:
        if not self.accepted and self.allows(Retry(kind, details)):
            return Retry(kind, details)
        self.notes.extend(describe_retry(kind, details))
        return None

    def offer(self, piece: Piece) -> Retry | None:
        """Checks one piece and dispatches it; returns the retry when the attempt should be retried."""
        if not piece.partial:
            self._items += 1
        action, err = self.library.parse_one(piece.item, max_chars=self.max_chars)
        if action is None:
            return self._fail("format", [f"action {self._items}: {err}"])
        if action.name in MOTION_ACTIONS and action in self.placed:
            return None  # the model wrote the requested action as well: it is already done
        if action.name in MOTION_ACTIONS:
            self._motions += 1
            if self._motions > self.behaviour.max_motions:
                self.notes.append(f"{action} dropped: beyond this personality's limit of "
                                  f"{self.behaviour.max_motions} motion(s)")
                return None
        elif action.name == "speak":
            kept = drop_echoed_sentences(action, [*self.previous, *self._said], self.user, self.previous[0],
                                          self.memory_keys, self.said_before)
            if kept is None:
                self.echoed = True
                # retried at once: left to the end of the reply, a later gesture would go out alone
                return self._fail("character", ["echo"]) if not self._said else None
            said = str(kept.params["text"])
            broken = character_violations(said) + role_violations(said, self.placed, self.name)
            if broken and (retry := self._fail("character", broken)) is not None:
                return retry
            # scrub removes the sentences that break character and holds the word budget
            text = scrub(in_role(said, self.placed, self.name), self._words_left,
                         cut_long=not self._said) if self._words_left > 0 else ""
            text = repaired(text, self.stated, self.memory_keys, self.previous[0])
            if not text or is_echo(text, self._said):
                return None
            if self.memory_keys and not self._said and not uses_memory(text, self.memory_keys):
                self.unused = str(piece.item.get("text", text))  # as written: echoed sentences included
                if (retry := self._fail("memory", ["memory"])) is not None:
                    return retry
            self._words_left -= len(text.split())
            action = Action("speak", {"text": text})
        rejected = self.dispatch(action)
        if rejected:
            return self._fail("twin", [rejected])
        self.accepted.append(action)
        if action.name == "speak":
            self._said.append(str(action.params["text"]))
        return None

    def actions(self) -> tuple[Action, ...]:
        """What this attempt has done: the requested actions, then what the model wrote and passed."""
        return (*self.placed, *self.accepted)


def cap_motions(actions: tuple[Action, ...], limit: int) -> tuple[tuple[Action, ...], int]:
    """Keeps the first ``limit`` motions (personality's gesture rate) and every speak action, in order."""
    kept: list[Action] = []
    motions = 0
    for a in actions:
        if a.name in MOTION_ACTIONS:
            motions += 1
            if motions > limit:
                continue
        kept.append(a)
    return tuple(kept), max(0, motions - limit)


def role_violations(speech: str, requested: Sequence[Action], name: str) -> list[str]:
    """How ``speech`` leaves the robot's part in this turn: it gives the user an action asked of the robot
    (``user_part``, requests.gives_user) or speaks of the robot by its own ``name`` (``own_name``)."""
    return gives_user(speech, requested) + speaks_of_itself(speech, name)


def in_role(text: str, requested: Sequence[Action], name: str) -> str:
    """``text`` without its sentences that leave the robot's part (:func:`role_violations`)."""
    return " ".join(s for s in split_sentences(text) if not role_violations(s, requested, name))


def speech_in_role(action: Action, requested: Sequence[Action], name: str) -> Action | None:
    """A speak action as :func:`in_role` leaves it (None when nothing is left); any other action as it is."""
    if action.name != "speak":
        return action
    text = in_role(str(action.params["text"]), requested, name)
    return Action("speak", {"text": text}) if text else None


def limit_speech(actions: tuple[Action, ...], max_words: int) -> tuple[Action, ...]:
    """Scrubs every speak action and holds the whole reply to ``max_words``, saying nothing twice."""
    out: list[Action] = []
    said: list[str] = []
    budget = max_words
    for a in actions:
        if a.name != "speak":
            out.append(a)
            continue
        text = scrub(str(a.params["text"]), budget, cut_long=not said) if budget > 0 else ""
        if not text or is_echo(text, list(said)):
            continue
        said.append(text)
        budget -= len(text.split())
        out.append(Action("speak", {"text": text}))
    return tuple(out)
