"""Telling the microphone when a robot talks, so barge-in knows the robot's own voice from the user's.

While a robot speaks, :class:`~m2hri_edge.perception.microphone.SpeechInput` sends microphone audio to
the barge-in detector instead of the utterance segmenter; it has to be told when speech starts and ends.
The executors (twin and bridge) do that through :func:`speaking`, around the time a ``speak`` action
runs on the robot. It lives with the executors, which call it; the microphone only matches the
:class:`SpeechActivity` protocol, so neither stage imports the other.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Protocol


class SpeechActivity(Protocol):
    """Anything that wants to know when a robot's speech starts and ends (``SpeechInput`` does)."""

    def robot_started(self, agent: str) -> None: ...

    def robot_stopped(self, agent: str) -> None: ...


@contextmanager
def speaking(listener: SpeechActivity | None, agent: str, action_name: str) -> Iterator[None]:
    """Brackets the block with ``robot_started(agent)`` / ``robot_stopped(agent)`` for a speak action.

    Any other action, or no listener, leaves the block alone. ``robot_stopped`` runs even when the block
    raises or the robot was stopped, so the microphone never stays in barge-in mode after a failure.
    """
    if listener is None or action_name != "speak":
        yield
        return
    listener.robot_started(agent)
    try:
        yield
    finally:
        listener.robot_stopped(agent)
