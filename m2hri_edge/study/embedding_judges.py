"""The ``embed`` and ``style+embed`` judges: where a speaker's lines lie between two poles of each trait
in sentence-embedding space, alone or added to another judge."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from m2hri_edge.backends.base import Embedder
from m2hri_edge.study.judge_base import TRAITS, JudgeError, TraitJudge, check_lines

# --- embed: where a speaker's lines lie between a trait's two poles, in sentence-embedding space ---
# Each pole is three short utterances written for this judge, in no study topic's words and from
# no data: what someone high, and someone low, on the trait might say anywhere. A line's score is its
# mean cosine to the high pole's utterances minus its mean cosine to the low pole's; the speaker's is
# the mean over lines. It reads what a line says (an imagined invention, a plan, a worry) rather
# than counting words, so it does not need long prose: the lexicon rates do, and one-sentence
# replies leave them at the mercy of the user's topic words (docs/history/BENCHMARKS-journal.md, Study).
POLES: Mapping[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "O": (("What if we tried something completely different, just to see what happens?",
           "I love the idea of exploring strange new worlds of art and music.",
           "Let's invent our own version, with a creative twist nobody has thought of."),
          ("I'd rather stick with what I know works.",
           "Let's keep it simple and do it the usual way.",
           "I don't see the point of trying new things when the old ones are fine.")),
    "C": (("I'll make a plan and finish everything on time.",
           "Let's be careful and organised, and go step by step.",
           "I always get my work done before I relax."),
          ("Eh, I'll figure it out later, no need to plan.",
           "I forgot about it again, whatever.",
           "Let's just wing it, planning is boring.")),
    "E": (("Hi everyone! I love meeting new people and chatting!",
           "Let's throw a big party, the more the merrier!",
           "I'm so excited, tell me everything!"),
          ("I'd rather stay home quietly on my own.",
           "I don't talk much in big groups.",
           "Okay. I'll just listen.")),
    "A": (("That's a wonderful idea, thank you for sharing it!",
           "I understand how you feel, and I'm happy to help.",
           "You're doing great, I really appreciate you."),
          ("That's a bad idea and you're wrong.",
           "I don't care what you think.",
           "Stop wasting my time with this.")),
    "N": (("I'm so worried that everything will go wrong.",
           "This makes me really anxious and upset.",
           "I can't stop feeling sad and nervous about it."),
          ("Don't worry, it's fine, I'm calm about it.",
           "Things will work out, no need to stress.",
           "I feel relaxed and steady whatever happens.")),
}


class EmbeddingJudge:
    """Scores each trait by where a speaker's lines lie between the trait's :data:`POLES`.

    Args:
        embedder: L2-normalised sentence embeddings (the project's all-MiniLM-L6-v2 by default in
            :func:`make_judge`); the poles are embedded once, on first use.

    Each distinct line is embedded once and its per-trait score kept: a report reads the same line for
    the whole conversation, for its turn's verdict, for every pairing of conditions and, in the control
    block, for all five traits. A line is embedded on its own, never in a padded batch, so its score
    does not depend on which other lines came first.

    Example:
        >>> judge = make_judge("embed")
        >>> worried = judge.score(["I'm terrified it will all go wrong."])
        >>> worried["N"] > judge.score(["No stress, it'll be fine."])["N"]
        True
    """

    name = "embed"

    def __init__(self, embedder: Embedder) -> None:
        self._embedder = embedder
        self._poles: dict[str, tuple[np.ndarray, np.ndarray]] | None = None
        self._line_scores: dict[str, dict[str, float]] = {}

    def _pole_vectors(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        if self._poles is None:
            self._poles = {t: (self._embedder.embed(list(high)), self._embedder.embed(list(low)))
                           for t, (high, low) in POLES.items()}
        return self._poles

    def _line_score(self, line: str) -> dict[str, float]:
        if line not in self._line_scores:
            vector = self._embedder.embed([line])[0]
            self._line_scores[line] = {t: float((high @ vector).mean() - (low @ vector).mean())
                                       for t, (high, low) in self._pole_vectors().items()}
        return self._line_scores[line]

    def score(self, lines: Sequence[str]) -> dict[str, float]:
        per_line = [self._line_score(line) for line in check_lines(lines)]
        return {t: sum(s[t] for s in per_line) / len(per_line) for t in POLES}

    def features(self, lines: Sequence[str]) -> dict[str, float]:
        return self.score(lines)


# --- style+embed: the two readers of a trait added, each in units of its spread on the dev bots ---
# A speaker's trait score is style/sd_style + embed/sd_embed, where sd is the population standard
# deviation of that judge's trait score over the 20 prompted bots of the trait's domain in
# eval/personality (frozen here so the judge needs no data; docs/history/BENCHMARKS-journal.md says
# how they were computed). Style counts how long the words are, embed reads what the lines say; where one
# is fooled by topic words the other often is not.
SPREAD: Mapping[str, Mapping[str, float]] = {
    "style": {"O": 0.5121, "C": 2.0192, "E": 11.4609, "A": 1.7757, "N": 1.3298},
    "embed": {"O": 0.039, "C": 0.0221, "E": 0.0572, "A": 0.0692, "N": 0.0322},
}


class SumJudge:
    """Adds judges' trait scores, each divided by its :data:`SPREAD`."""

    def __init__(self, name: str, parts: Sequence[TraitJudge],
                 spread: Mapping[str, Mapping[str, float]]) -> None:
        missing = [p.name for p in parts if p.name not in spread]
        if missing:
            raise JudgeError(f"{name}: no spread for {', '.join(missing)}")
        self.name = name
        self._parts = tuple(parts)
        self._spread = spread

    def score(self, lines: Sequence[str]) -> dict[str, float]:
        per_part = [(p.name, p.score(lines)) for p in self._parts]
        return {t: float(sum(s[t] / self._spread[name][t] for name, s in per_part)) for t in TRAITS}

    def features(self, lines: Sequence[str]) -> dict[str, float]:
        return self.score(lines)
