"""Working memory c_t: a sliding window of the recent conversation, never written to disk."""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator

from m2hri_edge.types import Utterance


class WorkingMemory:
    """The last ``k`` user turns and everything said in them, shared by all agents of a session.

    It lives only in the process: a new session starts empty, which is what the paper's
    without-memory condition relies on.
    """

    def __init__(self, k: int) -> None:
        if k < 1:
            raise ValueError(f"working memory needs k >= 1 turns, got {k}")
        self.k = k
        self._lines: deque[Utterance] = deque()

    def add(self, utterance: Utterance) -> None:
        self._lines.append(utterance)
        turns = sorted({u.turn for u in self._lines})
        if len(turns) > self.k:
            oldest_kept = turns[-self.k]
            while self._lines and self._lines[0].turn < oldest_kept:
                self._lines.popleft()

    def reset(self) -> None:
        self._lines.clear()

    def __iter__(self) -> Iterator[Utterance]:
        return iter(list(self._lines))

    def __len__(self) -> int:
        return len(self._lines)

    def lines(self) -> list[str]:
        """The window as prompt lines, oldest first: ``Speaker: text``."""
        return [f"{u.speaker}: {u.text}" for u in self._lines]

    def last_robot_speaker(self, robots: set[str]) -> str | None:
        for u in reversed(self._lines):
            if u.speaker in robots:
                return u.speaker
        return None

    def said_by(self, speaker: str) -> list[str]:
        return [u.text for u in self._lines if u.speaker == speaker]
