"""Word error rate, for judging the recognizer on reference sentences."""

from __future__ import annotations

import re
from collections.abc import Iterable

# spoken forms Whisper writes either way; both sides are expanded before comparing
_CONTRACTIONS = {
    "i'm": "i am",
    "you're": "you are",
    "it's": "it is",
    "what's": "what is",
    "that's": "that is",
    "don't": "do not",
    "can't": "cannot",
    "can not": "cannot",
    "let's": "let us",
    "i'll": "i will",
    "you'll": "you will",
    "we're": "we are",
    "they're": "they are",
    "isn't": "is not",
}
_WORD = re.compile(r"[a-z0-9']+")


def normalize(text: str) -> list[str]:
    """Lower-cased words without punctuation, with common contractions expanded."""
    t = text.lower().replace("\u2019", "'")
    for short, long in _CONTRACTIONS.items():
        t = re.sub(rf"\b{re.escape(short)}\b", long, t)
    return [w.strip("'") for w in _WORD.findall(t) if w.strip("'")]


def edit_distance(ref: list[str], hyp: list[str]) -> int:
    """Levenshtein distance between two word lists (substitutions, insertions, deletions)."""
    prev = list(range(len(hyp) + 1))
    for i, r in enumerate(ref, 1):
        cur = [i] + [0] * len(hyp)
        for j, h in enumerate(hyp, 1):
            cur[j] = min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (r != h))
        prev = cur
    return prev[-1]


def word_error_rate(pairs: Iterable[tuple[str, str]]) -> float:
    """Corpus WER over (reference, hypothesis) pairs: total edits over total reference words.

    Raises:
        ValueError: when the references hold no words.
    """
    edits = words = 0
    for ref, hyp in pairs:
        r = normalize(ref)
        edits += edit_distance(r, normalize(hyp))
        words += len(r)
    if words == 0:
        raise ValueError("word_error_rate needs at least one reference word")
    return edits / words
