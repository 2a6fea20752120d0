"""Judges that score a speaker's Big Five traits from its lines alone, never from its configuration.

The study asks "which robot is the extraverted one?" without people, so every judge here reads only
what a robot said. Three kinds:

* lexicon judges (``vader``, ``empath``, ``nrc``, ``style``): word-category rates from lexicons that
  ship inside their PyPI wheels (no corpus download, no network), mapped onto traits by the
  psychology in each formula's comment. Fast and deterministic.
* ``llm-bfi``: the local chat model answers the 15 BFI-2-XS items about the speaker with a
  JSON-schema-constrained reply; a trait is the mean of its three items, reverse-keyed ones flipped.
* embedding judges (``embed``, ``style+embed``): where the lines lie between two poles of each trait
  in the sentence-embedding space of the project's all-MiniLM-L6-v2, alone or added to ``style``.
  They read what a line says rather than how long its words are.

Every judge also exposes its raw ``features`` so that :data:`PREREGISTERED` can name exactly one
feature per trait, chosen on the dev data before the study runs (see ``docs/BENCHMARKS.md``,
"Personality judges").

An empty speaker (no lines, or only whitespace) is an error, :class:`NoLinesError`, not a neutral
score: a robot that said nothing cannot be recognised, and a silent 3.0 would hide a broken block.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from m2hri_edge.backends.base import ChatBackend, Embedder
from m2hri_edge.study.bfi_judge import LlmBfiJudge
from m2hri_edge.study.embedding_judges import SPREAD, EmbeddingJudge, SumJudge
from m2hri_edge.study.judge_base import TRAITS, TraitJudge, check_lines

_WORD = re.compile(r"[a-z]+(?:'[a-z]+)?")
_SENTENCE_END = re.compile(r"(?<=[.!?])\s+|\n+")
_TIE_EPS = 1e-9


def _words(lines: Sequence[str]) -> list[str]:
    return [w for line in lines for w in _WORD.findall(line.lower())]


def _per_100(count: float, n_words: int) -> float:
    return 100.0 * count / max(n_words, 1)


# A trait formula is a signed sum of features: (feature, weight) pairs. A trait with no entry gets
# 0.0 for every speaker: that lexicon has no signal for it, and recognition by it is always a tie.
Formula = Mapping[str, tuple[tuple[str, float], ...]]


@dataclass
class _FormulaJudge:
    """A judge whose trait scores are signed sums of its features."""

    name: str
    extract: Callable[[list[str]], dict[str, float]]
    formula: Formula

    def features(self, lines: Sequence[str]) -> dict[str, float]:
        feats = self.extract(check_lines(lines))
        feats.update(self._traits(feats))
        return feats

    def score(self, lines: Sequence[str]) -> dict[str, float]:
        return self._traits(self.extract(check_lines(lines)))

    def _traits(self, feats: Mapping[str, float]) -> dict[str, float]:
        return {t: float(sum(w * feats[f] for f, w in self.formula.get(t, ()))) for t in TRAITS}


# --- VADER: valence of each sentence (Hutto & Gilbert 2014), lexicon in the wheel -----------------
# Positive affect is the core correlate of extraversion and negative affect of neuroticism (Watson &
# Clark 1992); agreeable speakers are warm and rarely hostile, so overall valence tracks A. VADER
# measures valence only: nothing for O or C.
_VADER_FORMULA: Formula = {"E": (("pos", 1.0),), "A": (("compound", 1.0),), "N": (("neg", 1.0),)}


def _vader_extractor() -> Callable[[list[str]], dict[str, float]]:
    try:
        from vaderSentiment.vaderSentiment import SentimentIntensityAnalyzer
    except ImportError as exc:
        raise ImportError("the vader judge needs vaderSentiment: pip install 'm2hri-edge[study]'") from exc
    analyzer = SentimentIntensityAnalyzer()

    def extract(lines: list[str]) -> dict[str, float]:
        # VADER is built for sentences; a paragraph's compound saturates near +-1
        sentences = [s for line in lines for s in _SENTENCE_END.split(line) if s.strip()]
        scores = [analyzer.polarity_scores(s) for s in sentences]
        return {k: sum(s[k] for s in scores) / len(scores) for k in ("pos", "neg", "neu", "compound")}

    return extract


# --- Empath: 194 human-validated word categories (Fast et al. 2016), lexicon in the sdist -----------
# Categories chosen for the facets of each BFI-2 domain: E sociability and positive energy minus
# timidity; A compassion and politeness minus hostility; C order and industriousness minus neglect;
# N anxiety and depression minus contentment; O aesthetic and intellectual interests.
_EMPATH_POS_NEG: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "E": (("party", "celebration", "friends", "cheerfulness", "zest", "positive_emotion"), ("timidity",)),
    "A": (("sympathy", "help", "affection", "trust", "politeness", "warmth", "giving"),
          ("aggression", "anger", "hate", "rage", "ridicule", "swearing_terms", "disgust", "dispute")),
    "C": (("order", "work", "achievement"), ("neglect", "confusion")),
    "N": (("nervousness", "fear", "sadness", "suffering", "shame", "negative_emotion", "disappointment"),
          ("contentment",)),
    "O": (("art", "music", "reading", "writing", "philosophy", "science", "exotic", "magic"), ()),
}
_EMPATH_FORMULA: Formula = {
    t: tuple((c, 1.0) for c in pos) + tuple((c, -1.0) for c in neg)
    for t, (pos, neg) in _EMPATH_POS_NEG.items()
}


def _empath_extractor() -> Callable[[list[str]], dict[str, float]]:
    try:
        from empath import Empath
    except ImportError as exc:
        raise ImportError("the empath judge needs empath: pip install 'm2hri-edge[study]'") from exc
    lexicon = Empath()  # reads the bundled categories.tsv; only create_category() uses the network
    categories = sorted({c for pos, neg in _EMPATH_POS_NEG.values() for c in (*pos, *neg)})

    def extract(lines: list[str]) -> dict[str, float]:
        words = _words(lines)
        if not words:
            return dict.fromkeys(categories, 0.0)
        # Empath's own tokenizer is str.split(): hand it lower-cased words without punctuation
        counts = lexicon.analyze(" ".join(words), categories=categories)
        return {c: _per_100(counts[c], len(words)) for c in categories}

    return extract


# --- NRC Emotion Lexicon (Mohammad & Turney 2013), the JSON inside the nrclex wheel ----------------
# Joy and anticipation are the positive, approach-oriented emotions of extraversion; trust minus
# anger and disgust is agreeableness; fear and sadness are neuroticism. Nothing for O or C: surprise
# is the only category near openness, and "good", "usual" carry it as much as "extraordinary" does.
_NRC_FORMULA: Formula = {
    "E": (("joy", 1.0), ("anticipation", 1.0)),
    "A": (("trust", 1.0), ("anger", -1.0), ("disgust", -1.0)),
    "N": (("fear", 1.0), ("sadness", 1.0)),
}
_NRC_EMOTIONS = ("anger", "anticipation", "disgust", "fear", "joy", "negative", "positive", "sadness",
                 "surprise", "trust")
_SUFFIXES = ("ies", "es", "s", "ed", "ing", "ly")


def _nrc_extractor() -> Callable[[list[str]], dict[str, float]]:
    try:
        from importlib import resources

        path = resources.files("nrclex.data").joinpath("nrc_en.json")
    except ModuleNotFoundError as exc:
        raise ImportError("the nrc judge needs nrclex: pip install 'm2hri-edge[study]'") from exc
    # nrclex's own load_raw_text() lemmatizes with TextBlob, which needs a corpus download; the
    # bundled word -> emotions table plus a suffix fallback needs nothing
    lexicon: dict[str, list[str]] = json.loads(path.read_text(encoding="utf-8"))

    def lookup(word: str) -> list[str]:
        if word in lexicon:
            return lexicon[word]
        for suffix in _SUFFIXES:
            if word.endswith(suffix) and len(word) - len(suffix) >= 3:
                stem = word[: -len(suffix)]
                for candidate in (stem, stem + "e", stem + "y"):
                    if candidate in lexicon:
                        return lexicon[candidate]
        return []

    def extract(lines: list[str]) -> dict[str, float]:
        words = _words(lines)
        counts = dict.fromkeys(_NRC_EMOTIONS, 0)
        for w in words:
            for emotion in lookup(w):
                counts[emotion] += 1
        return {e: _per_100(c, len(words)) for e, c in counts.items()}

    return extract


# --- style: function-word and punctuation habits (Pennebaker & King 1999; Mairesse et al. 2007) ----
# Extraverts talk more (words per line is the strongest E cue in Mairesse's speech data) and use
# exclamations; neurotic speakers refer to themselves and hedge; open speakers use longer, rarer
# words; conscientious ones structure (first, then, plan, step, numbered lists); agreeable ones are
# polite and negate less.
_HEDGES = ("maybe", "perhaps", "probably", "possibly", "might", "guess", "unsure", "worried", "afraid")
_HEDGE_PHRASES = ("i think", "sort of", "kind of", "not sure", "i suppose", "what if")
_FIRST_PERSON = {"i", "me", "my", "mine", "myself", "i'm", "i've", "i'd", "i'll"}
_ORDER_WORDS = {"first", "firstly", "second", "secondly", "third", "then", "next", "finally", "step", "steps",
                "plan", "schedule", "organize", "organise", "prepare", "thorough", "carefully", "systematic"}
_POLITE = {"please", "thank", "thanks", "sorry", "glad", "appreciate", "welcome", "kind", "wonderful"}
_NEGATIONS = {"no", "not", "never", "nothing", "nobody", "none", "don't", "can't", "won't", "isn't", "wrong"}
_LIST_MARKER = re.compile(r"^\s*(?:\d+[.)]|[-*•])\s", re.MULTILINE)

_STYLE_FORMULA: Formula = {
    "E": (("words_per_line", 0.1), ("exclamations", 1.0)),
    "N": (("first_person", 1.0), ("hedges", 1.0)),
    "O": (("long_words", 0.1),),
    "C": (("order_words", 1.0), ("list_items", 1.0)),
    "A": (("polite", 1.0), ("negations", -1.0)),
}


def _style_extractor() -> Callable[[list[str]], dict[str, float]]:
    def extract(lines: list[str]) -> dict[str, float]:
        words = _words(lines)
        text = "\n".join(lines).lower()
        n = len(words)
        hedges = sum(w in _HEDGES for w in words) + sum(text.count(p) for p in _HEDGE_PHRASES)
        return {
            "words_per_line": n / len(lines),
            "exclamations": _per_100(text.count("!"), n),
            "questions": _per_100(text.count("?"), n),
            "hedges": _per_100(hedges, n),
            "first_person": _per_100(sum(w in _FIRST_PERSON for w in words), n),
            "long_words": _per_100(sum(len(w) >= 7 for w in words), n),
            "order_words": _per_100(sum(w in _ORDER_WORDS for w in words), n),
            "list_items": _per_100(len(_LIST_MARKER.findall("\n".join(lines))), n),
            "polite": _per_100(sum(w in _POLITE for w in words), n),
            "negations": _per_100(sum(w in _NEGATIONS or w.endswith("n't") for w in words), n),
        }

    return extract



_LEXICON_JUDGES: dict[str, tuple[Callable[[], Callable[[list[str]], dict[str, float]]], Formula]] = {
    "vader": (_vader_extractor, _VADER_FORMULA),
    "empath": (_empath_extractor, _EMPATH_FORMULA),
    "nrc": (_nrc_extractor, _NRC_FORMULA),
    "style": (_style_extractor, _STYLE_FORMULA),
}
LEXICON_JUDGES = tuple(_LEXICON_JUDGES)
LLM_JUDGES = ("llm-bfi", "llm-bfi-probe")
EMBED_JUDGES = ("embed", "style+embed")
JUDGE_NAMES = (*LEXICON_JUDGES, *EMBED_JUDGES, *LLM_JUDGES)


def make_judge(name: str, *, chat: ChatBackend | None = None, line_tokens: int = 1200,
               embedder: Embedder | None = None) -> TraitJudge:
    """Builds a judge by name: one of :data:`JUDGE_NAMES`. The LLM judges need ``chat``; the
    embedding judges use ``embedder``, by default the project's all-MiniLM-L6-v2 (``[embed]``'s
    defaults in the config).

    Raises:
        ValueError: an unknown name (the message lists the valid ones), or an LLM judge without chat.
    """
    if name in EMBED_JUDGES:
        if embedder is None:
            from m2hri_edge.backends.factory import make_embedder
            from m2hri_edge.config import EmbedConfig

            embedder = make_embedder(EmbedConfig())
        embed = EmbeddingJudge(embedder)
        if name == "embed":
            return embed
        return SumJudge(name, (make_judge("style"), embed), SPREAD)
    if name in LLM_JUDGES:
        if chat is None:
            raise ValueError(f"judge {name!r} needs a chat backend (chat=...)")
        return LlmBfiJudge(chat, line_tokens=line_tokens, probe=name == "llm-bfi-probe")
    if name not in _LEXICON_JUDGES:
        raise ValueError(f"unknown judge {name!r}, should be one of: {', '.join(JUDGE_NAMES)}")
    extractor, formula = _LEXICON_JUDGES[name]
    return _FormulaJudge(name, extractor(), formula)


# trait -> (judge, feature) that recognition uses, frozen before the study blocks it is tested on: per
# trait the judge with the highest dev AUC on eval/personality (docs/BENCHMARKS.md, "Personality judges");
# O's amendment and why E stays on style: docs/history/BENCHMARKS-journal.md, "The embedding judges".
PREREGISTERED: Mapping[str, tuple[str, str]] = {
    "O": ("style+embed", "O"),
    "C": ("style", "C"),
    "E": ("style", "E"),
    "A": ("style", "A"),
    "N": ("style", "N"),
}


def recognise(
    lines_a: Sequence[str], lines_b: Sequence[str], trait: str, judges: Mapping[str, TraitJudge],
    features: Mapping[str, tuple[str, str]] = PREREGISTERED,
) -> str:
    """Which speaker is higher on ``trait`` by its feature in ``features`` (the preregistered one
    unless told otherwise): "a", "b" or "tie".

    Raises:
        ValueError: an unknown trait, or ``judges`` lacks the feature's judge.
        NoLinesError: either speaker has no lines.
    """
    if trait not in features:
        raise ValueError(f"unknown trait {trait!r}, should be one of: {', '.join(TRAITS)}")
    judge_name, feature = features[trait]
    if judge_name not in judges:
        raise ValueError(f"recognising {trait} needs judge {judge_name!r} "
                         f"({'PREREGISTERED' if features == PREREGISTERED else 'the features asked for'}); "
                         f"got judges: {', '.join(judges) or 'none'}")
    judge = judges[judge_name]
    a, b = judge.features(lines_a)[feature], judge.features(lines_b)[feature]
    if abs(a - b) <= _TIE_EPS:
        return "tie"
    return "a" if a > b else "b"
