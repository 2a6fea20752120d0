"""The n-gram ban a greedy reply is decoded under when it must not copy given lines."""

from __future__ import annotations

from m2hri_edge.backends.decoding import avoid_forms, banned_ngrams


def test_every_run_of_n_tokens_is_banned_after_its_first_n_minus_1():
    banned = banned_ngrams([[1, 2, 3, 4], [1, 2, 5]], n=3)
    assert banned == {(1, 2): {3, 5}, (2, 3): {4}}


def test_lines_shorter_than_n_ban_nothing():
    assert banned_ngrams([[7, 8]], n=3) == {}
    assert banned_ngrams([], n=3) == {}


def test_each_sentence_is_also_tokenized_on_its_own():
    # a sentence's first word is a different token after a space than at the start of a text
    forms = avoid_forms(["I am sad. It hurts! Why?", "Hello"])
    assert forms == ["I am sad. It hurts! Why?", "It hurts!", "Why?", "Hello"]
