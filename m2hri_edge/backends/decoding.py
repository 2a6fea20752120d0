"""Decoding rules over logits and token ids, with no model: bans on copied runs, word forms, guidance.

:mod:`m2hri_edge.backends.llama_sampling` applies them inside llama.cpp's sampling; everything here is
plain numpy over a vocabulary given as token pieces, so it is tested without a model file.
"""

from __future__ import annotations

import math
import re
import unicodedata
from collections.abc import Sequence
from typing import Any

import numpy as np

# (n - 1) tokens -> the tokens that may not follow them
Ngrams = dict[tuple[int, ...], set[int]]
# a reply asked not to copy given texts may repeat no run of this many of their tokens
AVOID_NGRAM = 3

def banned_ngrams(token_lists: Sequence[Sequence[int]], n: int = AVOID_NGRAM) -> Ngrams:
    """Every run of ``n`` tokens in ``token_lists``, as its first n - 1 tokens -> the banned n-th."""
    banned: Ngrams = {}
    for tokens in token_lists:
        for i in range(len(tokens) - n + 1):
            banned.setdefault(tuple(tokens[i : i + n - 1]), set()).add(tokens[i + n - 1])
    return banned



def avoid_forms(texts: Sequence[str]) -> list[str]:
    """Each text whole and each of its sentences alone: a sentence begins with a different token
    after a space than at the start of a text."""
    forms: list[str] = []
    for text in texts:
        forms.append(text)
        forms.extend(s.strip() for s in re.findall(r"[^.!?]+[.!?]*", text)[1:] if s.strip())
    return forms


class WordForms:
    """Each token's word form: tokens whose text differs only in case, surrounding whitespace and
    underscores, and the kind of apostrophe (" two", "two", "Two", "_two"; "'t", "’t") share one, so
    a ban on a run of forms bans every spelling of it.

    Banned token by token, a copied run comes back as the same words in other tokens ("Twohours per
    podcastepisode"). Tokens that print nothing but
    whitespace (or nothing, as special tokens do) have :data:`BLANK` and are skipped in runs.

    It also knows where words are split: :attr:`joins` (the token's text starts with a letter, digit or
    apostrophe, so it glues onto a word before it) and :attr:`open_end` (its text ends with one, so
    the next token may continue the word). A token whose bytes are not whole UTF-8 characters is
    both: it is inside a character. And :meth:`dodges` gives the fragments a word may be begun with
    ("ir" + "ons" for "iron"), the way round a ban on a word where it begins.
    """

    BLANK = 0
    # a banned word shorter than this has no fragments banned with it, and a fragment is shorter
    MIN_DODGED = 4

    def __init__(self, pieces: Sequence[bytes]) -> None:
        """``pieces``: each token's bytes as the tokenizer prints it, indexed by token id."""
        n_vocab = len(pieces)
        ids: dict[bytes, int] = {b"": self.BLANK}
        forms = np.empty(n_vocab, np.int32)
        foreign = np.zeros(n_vocab, bool)
        joins = np.zeros(n_vocab, bool)
        open_end = np.zeros(n_vocab, bool)
        for token, piece in enumerate(pieces):
            joins[token], open_end[token] = word_edges(piece)
            # a typographic apostrophe, or an underscore that glues words ("bus_routes"), keeps the word
            form = (piece.strip().strip(b"_").strip().lower()
                    .replace(b"\xe2\x80\x99", b"'").replace(b"\xe2\x80\x98", b"'"))
            forms[token] = ids.setdefault(form, len(ids))
            foreign[token] = _foreign(piece)
        self.forms = forms
        # tokens of another alphabet, or bytes of a split character: a banned copy's other way out
        self.foreign = foreign
        self.joins = joins
        self.open_end = open_end
        self._order = np.argsort(forms, kind="stable")
        self._starts = np.searchsorted(forms[self._order], np.arange(len(ids) + 1))
        self._text = list(ids)  # form -> its text (ids are handed out in insertion order)
        self._ids = ids
        self._dodges: dict[int, Any] = {}

    def of(self, tokens: Sequence[int]) -> list[int]:
        """The forms of a token sequence, blanks left out."""
        return [f for f in (int(self.forms[t]) for t in tokens) if f != self.BLANK]

    def tokens(self, form: int) -> Any:
        """Every token id of one form."""
        return self._order[self._starts[form] : self._starts[form + 1]]

    def dodges(self, form: int) -> Any:
        """The tokens that would begin ``form``'s word as a fragment, where a ban forbids it: its first
        two or three letters ("ir", "iro" for "iron"), for a form of at least :data:`MIN_DODGED`
        characters that begins with a letter; none otherwise. Longer beginnings are words of their
        own ("enjoy" of "enjoys") and stay allowed, as do longer words ("ironic")."""
        if form not in self._dodges:
            text = self._text[form]
            found: list[Any] = []
            if len(text) >= self.MIN_DODGED and text[:1].isalpha():
                found = [self.tokens(self._ids[text[:n]])
                         for n in range(2, self.MIN_DODGED) if text[:n] in self._ids]
            self._dodges[form] = np.concatenate(found) if found else np.empty(0, np.int64)
        return self._dodges[form]


def word_edges(piece: bytes) -> tuple[bool, bool]:
    """Whether a token's text would continue a word before it, and whether a word may go on after it."""
    try:
        text = piece.decode("utf-8")
    except UnicodeDecodeError:
        return bool(piece), bool(piece)  # part of a character split over tokens

    def wordish(ch: str) -> bool:
        return ch.isalnum() or ch in "'\u2019"

    return bool(text) and wordish(text[0]), bool(text) and wordish(text[-1])


def _foreign(piece: bytes) -> bool:
    """True for a token that is not Latin-script text: a letter of another script, or undecodable bytes."""
    try:
        text = piece.decode("utf-8")
    except UnicodeDecodeError:
        return True
    return any(ch.isalpha() and not unicodedata.name(ch, "").startswith("LATIN") for ch in text)


class CopyBan:
    """The run ban of one reply being decoded: which tokens would copy a banned run, given the tokens so far.

    ``banned`` (see :func:`banned_ngrams`) is over :class:`WordForms`: a reply asked not to copy a
    line cannot copy any run of ``n`` of its words' tokens, in any case or spacing, whatever the
    model prefers. Without ``banned`` it still knows, with ``forms``, whether a token continues the
    word the last one left open (:meth:`inside_word`), which guidance needs.
    """

    def __init__(self, banned: Ngrams, forms: WordForms | None) -> None:
        if banned and forms is None:
            raise ValueError("banned n-grams are in word forms: pass the vocabulary's WordForms")
        self.banned = banned
        self._forms = forms
        self._key = len(next(iter(banned))) if banned else 0
        self._history: list[int] = []
        self._last = -1  # the last token accepted (-1: none yet)

    @property
    def active(self) -> bool:
        """Whether any run is banned."""
        return bool(self._key)

    def inside_word(self, token: int) -> bool:
        """Whether the last token left a word open and ``token`` (the model's own best) would continue it."""
        if self._forms is None:
            raise ValueError("guidance keeps to the model's spelling in word forms: "
                             "pass the vocabulary's WordForms")
        forms = self._forms
        return self._last >= 0 and bool(forms.open_end[self._last]) and bool(forms.joins[token])

    def without_banned(self, logits: Any, keep: int = -1) -> Any:
        """``logits``, or with a ban a copy with -inf for every token that would complete a banned run
        and for every token of another alphabet (:attr:`WordForms.foreign`), the ban's other way out.

        ``keep``: a token the run ban leaves alone, the model's own best one inside a word (see
        :meth:`inside_word`): banned there, the model misspells the word to get round the ban, so the
        word is finished as the model spells it; the next word of a copied run is still banned.

        Where a banned word begins, the fragments it could be begun with are banned with it
        (:meth:`WordForms.dodges`), so " iron" banned cannot come back as " ir" + "ons".
        """
        if not self._key:
            return logits
        assert self._forms is not None
        logits = np.array(logits, dtype=np.float32)
        kept = float(logits[keep]) if keep >= 0 else 0.0
        for form in self.banned.get(tuple(self._history[-self._key:]), ()):
            logits[self._forms.tokens(form)] = -np.inf
            logits[self._forms.dodges(form)] = -np.inf
        if keep >= 0:
            logits[keep] = kept
        logits[self._forms.foreign] = -np.inf
        return logits

    def accept(self, token: int) -> None:
        """Records a token written (sampled, or a given opening)."""
        self._last = token
        if self._key and self._forms is not None:
            self._history.extend(self._forms.of([token]))


def guided_logits(logits: Any, contrast: Any, scale: float, plausible: float = 0.1) -> Any:
    """Contrastive guidance: log p + scale x (log p - log q), over the plausible tokens only.

    ``logits`` are the model's under its own prompt (p), ``contrast`` the same model's for the same
    text so far under a contrasting prompt (q). Tokens the prompt makes likelier than the contrast
    does gain, tokens the contrast prefers lose; with ``scale`` 0, or the same logits twice, the
    order of the tokens is unchanged. Only tokens with p at least ``plausible`` x the best p may be
    chosen: a token both prompts find unlikely can have a large ratio and would otherwise win
    (the plausibility constraint of contrastive decoding, Li et al. 2023).
    """
    p = np.asarray(logits, dtype=np.float32)
    q = np.asarray(contrast, dtype=np.float32)
    log_p = p - np.logaddexp.reduce(p)
    log_q = q - np.logaddexp.reduce(q)
    out = log_p + scale * (log_p - log_q)
    # below every plausible token, in the model's own order: what the grammar allows is still chosen
    # when it allows no plausible token
    implausible = log_p < log_p.max() + math.log(plausible)
    out[implausible] = log_p[implausible] - 1e4
    return out
