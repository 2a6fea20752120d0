"""The copy ban over word forms, on a small made-up vocabulary: no model file needed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from m2hri_edge.backends.decoding import CopyBan, WordForms, banned_ngrams

# token id -> its bytes; 0 prints nothing, as a special token does
PIECES = [
    b"",
    b" two",
    b"Two",
    b" TWO",
    b" hours",
    b"hours",
    b" per",
    b" days",
    b"\xe8\xaf\x84",
    b" ir",
    b" iron",
    b"ing",
    b"ons",
    b" ironic",
    b".",
    b" the",
    b" th",
    b" can",
    b"'t",
    b"\xe2\x80\x99t",
    b" I",
]
TOKEN = {piece: i for i, piece in enumerate(PIECES)}


@pytest.fixture(scope="module")
def forms() -> WordForms:
    return WordForms(PIECES)


def _ids(*pieces: bytes) -> list[int]:
    return [TOKEN[p] for p in pieces]


def _after(forms: WordForms, line: list[int], written: list[int]) -> CopyBan:
    ban = CopyBan(banned_ngrams([forms.of(line)]), forms)
    for token in written:
        ban.accept(token)
    return ban


def _blocked(ban: CopyBan, piece: bytes) -> bool:
    return math.isinf(ban.without_banned(np.zeros(len(PIECES), np.float32))[TOKEN[piece]])


def test_every_spelling_of_a_word_shares_one_form_and_blanks_are_left_out(forms):
    assert len({forms.of([t])[0] for t in _ids(b" two", b"Two", b" TWO")}) == 1
    assert forms.of(_ids(b"", b" two", b"")) == forms.of(_ids(b"Two"))
    assert sorted(forms.tokens(forms.of(_ids(b" hours"))[0])) == _ids(b" hours", b"hours")
    assert forms.of(_ids(b"'t")) == forms.of(_ids(b"\xe2\x80\x99t"))


def test_a_banned_run_is_banned_after_any_spelling_of_its_words(forms):
    line = _ids(b" two", b" hours", b" per", b" days")
    assert _blocked(_after(forms, line, _ids(b"Two", b"hours")), b" per")
    assert _blocked(_after(forms, line, _ids(b" TWO", b" hours")), b" per")
    assert not _blocked(_after(forms, line, _ids(b" two", b" days")), b" per")
    assert not _blocked(_after(forms, line, _ids(b"Two", b"hours")), b" the")


def test_the_ban_closes_the_other_alphabet_and_a_banned_words_fragments(forms):
    ban = _after(forms, _ids(b" I", b" the", b" iron", b"ing"), _ids(b" I", b" the"))
    assert _blocked(ban, b"\xe8\xaf\x84")  # another alphabet: the ban's way round
    assert _blocked(ban, b" iron") and _blocked(ban, b" ir")  # " ir" + "ons" would dodge it
    assert not _blocked(ban, b" ironic")  # a longer word of its own


def test_inside_a_word_the_models_own_token_is_kept(forms):
    ban = _after(forms, _ids(b" two", b" iron", b"ing"), _ids(b" two", b" iron"))
    assert ban.inside_word(TOKEN[b"ing"]) and not ban.inside_word(TOKEN[b" can"])
    logits = np.zeros(len(PIECES), np.float32)
    logits[TOKEN[b"ing"]] = 5.0
    assert math.isinf(ban.without_banned(logits)[TOKEN[b"ing"]])
    assert ban.without_banned(logits, keep=TOKEN[b"ing"])[TOKEN[b"ing"]] == 5.0


def test_without_a_ban_the_logits_are_untouched_and_a_ban_needs_word_forms(forms):
    logits = np.arange(len(PIECES), dtype=np.float32)
    assert CopyBan({}, None).without_banned(logits) is logits
    with pytest.raises(ValueError, match="WordForms"):
        CopyBan({(1, 2): {3}}, None)
    with pytest.raises(ValueError, match="WordForms"):
        CopyBan({}, None).inside_word(1)
