"""Direct address: who the user names, and whether they speak to everyone.

Matching is fuzzy because names arrive through speech recognition ("Noah" or "Nover" for Nova).
A name counts as a vocative (the user speaks *to* that robot) at the start of the utterance,
after a greeting, before a comma, or at the very end; elsewhere it is a mention ("I agree with
Orion"), which is evidence but does not decide on its own.
"""

from __future__ import annotations

import re
import unicodedata
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from difflib import SequenceMatcher

_GREETINGS = {
    "hey",
    "hi",
    "hello",
    "ok",
    "okay",
    "so",
    "and",
    "well",
    "oh",
    "yo",
    "dear",
    "now",
    "please",
    "excuse",
    "me",
    "sorry",
    "thanks",
    "thank",
    "um",
    "uh",
}
# "you two" speaks to the robots whatever else is said; "everyone" only when no robot is the vocative
# ("Nova, everyone can learn that" is for Nova)
_PLURAL_YOU = re.compile(r"\b(both of you|you both|you two|the two of you|all of you|each of you|you guys)\b")
_PLURAL_GROUP = re.compile(r"\b(everyone|everybody|both robots|all robots|robots|guys)\b")
# when a name is heard exactly as the vocative, a merely similar word is more likely an ordinary word
# than a second name ("Orion: Noah's ark ..."); a misheard vocative beside an exact mention stays
# ("Orian, do you agree with Nova?")
_EXACT = 0.999
_FUZZY_BESIDE_EXACT = 0.9
# common words that are close to short names but are never names
_NEVER_NAMES = {
    "now",
    "no",
    "nope",
    "over",
    "novel",
    "notice",
    "of",
    "on",
    "or",
    "origin",
    "orange",
    "nor",
    "not",
    "know",
    "are",
    "area",
    "the",
    "you",
    "your",
    "you're",
}
# words ASR splits names into are rare; these frequent words never start or end a split name
_COMMON = {
    "a",
    "an",
    "the",
    "now",
    "know",
    "no",
    "i",
    "you",
    "is",
    "it",
    "to",
    "of",
    "and",
    "or",
    "in",
    "on",
    "at",
    "be",
    "me",
    "my",
    "we",
    "so",
    "do",
    "go",
    "what",
}
_WORD = re.compile(r"[a-z0-9']+")


def normalize(text: str) -> str:
    """Lower case, accents removed, punctuation kept only where it marks a pause."""
    text = unicodedata.normalize("NFKD", text)
    text = "".join(c for c in text if not unicodedata.combining(c))
    return text.lower()


def _phonetic(word: str) -> str:
    """A crude sound key: first letter, then consonant classes with vowels and repeats dropped."""
    word = re.sub(r"[^a-z]", "", word)
    if not word:
        return ""
    classes = {**dict.fromkeys("bfpv", "1"), **dict.fromkeys("cgjkqsxz", "2"), **dict.fromkeys("dt", "3"),
               "l": "4", **dict.fromkeys("mn", "5"), "r": "6"}
    key = word[0]
    prev = classes.get(word[0], "")
    for c in word[1:]:
        code = classes.get(c, "")
        if code and code != prev:
            key += code
        prev = code
    return key


def _soften(word: str) -> str:
    """Undoes spellings ASR uses for the same sound: "Nover"/"Novah" -> "nova", "Nowa" -> "nova"."""
    word = re.sub(r"[^a-z]", "", word)
    word = re.sub(r"(er|ah|ar)$", "a", word)
    word = re.sub(r"h$", "", word)
    return word.replace("ph", "f").replace("w", "v").replace("y", "i")


def name_similarity(token: str, name: str) -> float:
    """Similarity in [0, 1] of a heard token and a robot name."""
    if re.sub(r"[^a-z]", "", token) in _NEVER_NAMES:
        return 0.0
    token, name = _soften(token), _soften(name)
    if not token or not name:
        return 0.0
    if token == name:
        return 1.0
    ratio = SequenceMatcher(None, token, name).ratio()
    if _phonetic(token) == _phonetic(name) and abs(len(token) - len(name)) <= 2 and token[0] == name[0]:
        ratio = max(ratio, 0.85)
    return ratio


@dataclass(frozen=True)
class Addressing:
    """What the utterance says about who it is for.

    Attributes:
        named: agent -> best match similarity, for agents whose name was heard.
        vocative: agents addressed directly (in the order they were named).
        everyone: the user speaks to all robots ("both of you", "everyone").
    """

    named: Mapping[str, float]
    vocative: tuple[str, ...]
    everyone: bool

    @property
    def decided(self) -> tuple[str, ...] | None:
        """The agents the rule layer selects without a model, or None when it is not unambiguous."""
        if self.everyone:
            return None  # caller expands to all agents, ordered by score
        if len(self.vocative) >= 1 and (len(self.vocative) == 1 or len(self.vocative) == len(self.named)):
            return self.vocative
        if len(self.named) == 1:
            return tuple(self.named)
        return None


_INTRODUCTIONS = (("i'm",), ("im",), ("i", "am"), ("my", "name", "is"), ("call", "me"), ("this", "is"))


def _self_introduced(words: Sequence[str]) -> set[int]:
    """Positions of names the speaker gives themself ("I'm Noah", "my name is Noah"): never an address."""
    out = set()
    for i in range(len(words)):
        if any(tuple(words[max(0, i - len(p)) : i]) == p for p in _INTRODUCTIONS):
            out.add(i)
    return out


def find_addressing(text: str, names: Mapping[str, Sequence[str]], threshold: float = 0.78) -> Addressing:
    """Finds names (fuzzily) and plural address in ``text``.

    Args:
        text: the user's utterance.
        names: agent name -> all names it answers to (its name and aliases).
        threshold: minimum :func:`name_similarity` for a token to count as a name.
    """
    norm = normalize(text)
    spans = [(m.group(0), m.start(), m.end()) for m in _WORD.finditer(norm)]
    words = [w for w, _, _ in spans]
    introduced = _self_introduced(words)
    best: dict[str, tuple[float, int]] = {}
    for agent, aliases in names.items():
        for alias in aliases:
            alias_n = re.sub(r"[^a-z]", "", normalize(alias))
            for i, w in enumerate(words):
                if i in introduced:
                    continue
                candidates = [(w, i)]
                if i + 1 < len(words) and not {w, words[i + 1]} & _COMMON:  # "no va" -> "nova"
                    candidates.append((w + words[i + 1], i))
                for cand, pos in candidates:
                    s = name_similarity(cand, alias_n)
                    if s >= threshold and s > best.get(agent, (0.0, 0))[0]:
                        best[agent] = (s, pos)
    name_positions = {pos for _, pos in best.values()}
    vocative: list[tuple[int, str]] = []
    for agent, (_, pos) in best.items():
        start, end = spans[pos][1], spans[pos][2]
        sentence_start = max(norm.rfind(c, 0, start) for c in ".!?;") + 1
        # "Nova and Orion, ..." addresses both: other names in the opening do not make it a mention
        before = [
            w for j, (w, s0, _) in enumerate(spans[:pos])
            if s0 >= sentence_start and w not in _GREETINGS and j not in name_positions
        ]
        comma_before = norm[:start].rstrip().endswith(",")
        closes = re.match(r"\s*([,.!?;]|$)", norm[end:]) is not None
        if not before or (comma_before and closes):
            vocative.append((pos, agent))
    if any(best[a][0] >= _EXACT for _, a in vocative):
        best = {a: (sim, pos) for a, (sim, pos) in best.items() if sim >= _FUZZY_BESIDE_EXACT}
        vocative = [(pos, a) for pos, a in vocative if a in best]
    everyone = bool(_PLURAL_YOU.search(norm)) or (not vocative and bool(_PLURAL_GROUP.search(norm)))
    return Addressing(
        named={a: s for a, (s, _) in best.items()},
        vocative=tuple(a for _, a in sorted(vocative)),
        everyone=everyone,
    )
