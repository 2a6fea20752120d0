"""What every personality judge shares: the trait letters, its contract and its errors, the lines check."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

TRAITS = ("O", "C", "E", "A", "N")  # openness, conscientiousness, extraversion, agreeableness, neuroticism


class JudgeError(ValueError):
    """A judge could not score a speaker (bad input or an unusable model answer)."""


class NoLinesError(JudgeError):
    """The speaker has no words to judge."""


@runtime_checkable
class TraitJudge(Protocol):
    """Scores a speaker's traits from its lines.

    Example:
        >>> judge = make_judge("style")
        >>> lively = judge.score(["Wow, hello everyone!!", "I love meeting new people!"])
        >>> lively["E"] > judge.score(["Okay."])["E"]
        True
    """

    name: str

    def score(self, lines: Sequence[str]) -> dict[str, float]:
        """One value per trait in :data:`TRAITS`; higher means more of the trait."""
        ...

    def features(self, lines: Sequence[str]) -> dict[str, float]:
        """The judge's named raw features (trait scores included under their letters)."""
        ...


def check_lines(lines: Sequence[str]) -> list[str]:
    """The speaker's non-blank lines, stripped; an error when there are none."""
    if isinstance(lines, str):
        raise JudgeError("lines must be a sequence of utterances, not one string")
    kept = [line.strip() for line in lines if line and line.strip()]
    if not kept:
        raise NoLinesError("no lines to judge: the speaker said nothing (empty or whitespace-only lines)")
    return kept
