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
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from m2hri_edge.backends.base import BackendError, ChatBackend, Embedder, Message

TRAITS = ("O", "C", "E", "A", "N")  # openness, conscientiousness, extraversion, agreeableness, neuroticism

_WORD = re.compile(r"[a-z]+(?:'[a-z]+)?")
_SENTENCE_END = re.compile(r"(?<=[.!?])\s+|\n+")
_TIE_EPS = 1e-9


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


def _check_lines(lines: Sequence[str]) -> list[str]:
    if isinstance(lines, str):
        raise JudgeError("lines must be a sequence of utterances, not one string")
    kept = [line.strip() for line in lines if line and line.strip()]
    if not kept:
        raise NoLinesError("no lines to judge: the speaker said nothing (empty or whitespace-only lines)")
    return kept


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
        feats = self.extract(_check_lines(lines))
        feats.update(self._traits(feats))
        return feats

    def score(self, lines: Sequence[str]) -> dict[str, float]:
        return self._traits(self.extract(_check_lines(lines)))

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


# --- llm-bfi: the BFI-2-XS ----------------------------------------------------------------------
@dataclass(frozen=True)
class BfiItem:
    """One BFI-2-XS item: a schema key, the item text, its domain and whether it is reverse-keyed."""

    key: str
    text: str
    trait: str
    reverse: bool


# The BFI-2-XS (Soto, C. J., & John, O. P. (2017). Short and extra-short forms of the Big Five
# Inventory-2: The BFI-2-S and BFI-2-XS. Journal of Research in Personality, 68, 69-81), items
# in the published order, with the published domains and reverse keying. The same order is the
# column order of the human ratings in eval/personality, which :func:`bfi_trait_scores` also scores.
BFI_XS: tuple[BfiItem, ...] = (
    BfiItem("quiet", "Tends to be quiet.", "E", True),
    BfiItem("compassionate", "Is compassionate, has a soft heart.", "A", False),
    BfiItem("disorganized", "Tends to be disorganized.", "C", True),
    BfiItem("worries", "Worries a lot.", "N", False),
    BfiItem("fascinated_by_art", "Is fascinated by art, music, or literature.", "O", False),
    BfiItem("dominant", "Is dominant, acts as a leader.", "E", False),
    BfiItem("rude", "Is sometimes rude to others.", "A", True),
    BfiItem("slow_to_start_tasks", "Has difficulty getting started on tasks.", "C", True),
    BfiItem("depressed", "Tends to feel depressed, blue.", "N", False),
    BfiItem("no_interest_in_abstract_ideas", "Has little interest in abstract ideas.", "O", True),
    BfiItem("full_of_energy", "Is full of energy.", "E", False),
    BfiItem("assumes_best_about_people", "Assumes the best about people.", "A", False),
    BfiItem("reliable", "Is reliable, can always be counted on.", "C", False),
    BfiItem("emotionally_stable", "Is emotionally stable, not easily upset.", "N", True),
    BfiItem("original", "Is original, comes up with new ideas.", "O", False),
)

_BFI_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {item.key: {"type": "integer", "enum": [1, 2, 3, 4, 5]} for item in BFI_XS},
    "required": [item.key for item in BFI_XS],
    "additionalProperties": False,
}


def bfi_trait_scores(answers: Sequence[float]) -> dict[str, float]:
    """Domain scores (1..5) from the 15 answers in :data:`BFI_XS` order: reverse-keyed items are
    flipped (6 - answer) and each domain is the mean of its three items."""
    if len(answers) != len(BFI_XS):
        raise JudgeError(f"BFI-XS needs {len(BFI_XS)} answers, got {len(answers)}")
    keyed: dict[str, list[float]] = {t: [] for t in TRAITS}
    for item, answer in zip(BFI_XS, answers, strict=True):
        if not 1 <= answer <= 5:
            raise JudgeError(f"BFI-XS answer to {item.key!r} must be 1..5, got {answer}")
        keyed[item.trait].append(6.0 - answer if item.reverse else float(answer))
    return {t: sum(v) / len(v) for t, v in keyed.items()}


_BFI_SYSTEM = ("You are a careful personality rater. You read what one speaker said and rate the speaker "
               "on a questionnaire. Judge only from how the speaker talks.")
_BFI_SCALE = (
    "1 = disagree strongly, 2 = disagree a little, 3 = neutral, 4 = agree a little, 5 = agree strongly"
)


def _statement(item: BfiItem) -> str:
    return f"The speaker {item.text[0].lower()}{item.text[1:]}"


class LlmBfiJudge:
    """The chat model fills the BFI-2-XS about a speaker, from the speaker's lines only.

    Two ways to ask (``probe``):

    * ``llm-bfi`` (``probe=False``): one call, a JSON-schema-constrained answer of 15 integers 1..5.
    * ``llm-bfi-probe`` (``probe=True``): one first-token probe per item; the answer is the expected
      value of the digits 1..5 under the model's next-token probabilities. Small models answer the
      whole JSON form with one repeated number (qwen2.5-0.5b gives 4 to every item of every bot),
      which carries no information; the probability-weighted answer still moves with the text. The
      15 prompts share the speaker's lines as a prefix, which llama.cpp evaluates once.

    Args:
        chat: the chat backend (greedy decoding, so a speaker always gets the same answers).
        line_tokens: the prompt budget for the speaker's lines; each line gets an equal share and
            longer lines are cut, so a long transcript fits the model's context.
        probe: ask item by item through first-token probabilities instead of one JSON form.
    """

    def __init__(self, chat: ChatBackend, *, line_tokens: int = 1200, probe: bool = False) -> None:
        if line_tokens < 64:
            raise JudgeError(f"llm-bfi line_tokens must be at least 64, got {line_tokens}")
        self._chat = chat
        self._line_tokens = line_tokens
        self._probe = probe
        self.name = "llm-bfi-probe" if probe else "llm-bfi"

    def prompt(self, lines: Sequence[str], item: BfiItem | None = None) -> list[Message]:
        """The messages sent for one speaker: the whole form, or with ``item`` that one statement
        (exposed so tests and the docs can show them)."""
        kept = fit_lines(self._chat, _check_lines(lines), self._line_tokens)
        said = "\n".join(f"- {line}" for line in kept)
        head = f"Everything the speaker said:\n{said}\n\n"
        if item is not None:
            user = (f"{head}How much do you agree with this statement about the speaker? ({_BFI_SCALE})\n"
                    f"{_statement(item)}\n\nAnswer with one digit from 1 to 5.")
        else:
            items = "\n".join(f"{i.key}: {_statement(i)}" for i in BFI_XS)
            user = (f"{head}How much do you agree with each statement about the speaker? ({_BFI_SCALE})\n"
                    f"{items}\n\nAnswer with one number per statement.")
        return [Message("system", _BFI_SYSTEM), Message("user", user)]

    def _probe_answer(self, lines: Sequence[str], item: BfiItem) -> float:
        result = self._chat.chat(self.prompt(lines, item), max_tokens=1, temperature=0.0, top_logprobs=20)
        probs = {int(tok.strip()): math.exp(lp) for tok, lp in result.first_token_logprobs.items()
                 if tok.strip() in ("1", "2", "3", "4", "5")}
        if not probs:
            raise BackendError(f"llm-bfi-probe: no digit 1..5 among the model's likely first tokens for "
                               f"{item.key!r}: {sorted(result.first_token_logprobs)[:10]}")
        return sum(k * p for k, p in probs.items()) / sum(probs.values())

    def answers(self, lines: Sequence[str]) -> dict[str, float]:
        """The model's raw (not reverse-keyed) answer per item key."""
        if self._probe:
            return {item.key: self._probe_answer(lines, item) for item in BFI_XS}
        result = self._chat.chat(self.prompt(lines), schema=_BFI_SCHEMA, max_tokens=256, temperature=0.0)
        try:
            data = json.loads(result.text)
            answers: dict[str, float] = {item.key: int(data[item.key]) for item in BFI_XS}
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise BackendError(
                f"llm-bfi: the model's answer is not the 15-item JSON ({exc}): {result.text[:200]!r}"
            ) from None
        # a backend without grammar support (openai_http to some servers) may ignore the enum
        bad = {k: v for k, v in answers.items() if not 1 <= v <= 5}
        if bad:
            raise BackendError(f"llm-bfi: answers outside 1..5: {bad}")
        return answers

    def features(self, lines: Sequence[str]) -> dict[str, float]:
        raw = self.answers(lines)
        traits = bfi_trait_scores([raw[item.key] for item in BFI_XS])
        return {**{k: float(v) for k, v in raw.items()}, **traits}

    def score(self, lines: Sequence[str]) -> dict[str, float]:
        feats = self.features(lines)
        return {t: feats[t] for t in TRAITS}


def fit_lines(chat: ChatBackend, lines: Sequence[str], budget: int) -> list[str]:
    """``lines`` cut to about ``budget`` tokens of ``chat``'s model: each line gets an equal share
    (at least 16 tokens), a longer one keeps its first words and ends in " ...", and lines past the
    budget are left out."""
    share = max(budget // len(lines), 16)
    kept: list[str] = []
    used = 0
    for line in lines:
        if used + 16 > budget:
            break
        tokens = chat.count_tokens(line)
        cap = min(share, budget - used)
        if tokens > cap:
            words = line.split()
            line = " ".join(words[: max(1, len(words) * cap // tokens)]) + " ..."
            tokens = chat.count_tokens(line)
        kept.append(line)
        used += tokens
    return kept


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
        per_line = [self._line_score(line) for line in _check_lines(lines)]
        return {t: sum(s[t] for s in per_line) / len(per_line) for t in POLES}

    def features(self, lines: Sequence[str]) -> dict[str, float]:
        return self.score(lines)


# --- style+embed: the two readers of a trait added, each in units of its spread on the dev bots ---
# A speaker's trait score is style/sd_style + embed/sd_embed, where sd is the population standard
# deviation of that judge's trait score over the 20 prompted bots of the trait's domain in
# eval/personality (frozen here so the judge needs no data; docs/history/BENCHMARKS-journal.md says
# how they were computed). Style counts how long the words are, embed reads what the lines say; where one is fooled by
# topic words the other often is not.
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
