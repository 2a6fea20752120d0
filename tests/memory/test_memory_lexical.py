"""BM25: the vectorized search returns exactly what scoring every document by the formula returns."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from m2hri_edge.backends.fakes import HashEmbedder
from m2hri_edge.memory.lexical import BM25, tokenize
from m2hri_edge.memory.query_cache import QueryEmbeddings


def _reference(docs: list[str], query: str, k1: float = 1.2, b: float = 0.75) -> np.ndarray:
    """Okapi BM25 of every document, one at a time, straight from the formula."""
    tokens = [tokenize(d) for d in docs]
    n = len(docs)
    avgdl = sum(len(t) for t in tokens) / n or 1.0
    df = Counter(term for t in tokens for term in set(t))
    scores = np.zeros(n)
    for i, t in enumerate(tokens):
        tf = Counter(t)
        for term in set(tokenize(query)):
            if tf[term]:
                idf = math.log(1.0 + (n - df[term] + 0.5) / (df[term] + 0.5))
                scores[i] += idf * tf[term] * (k1 + 1) / (tf[term] + k1 * (1 - b + b * len(t) / avgdl))
    return scores


def _corpus(rng: np.random.Generator, n: int, vocab: int) -> list[str]:
    # Zipf words: a few terms occur in most documents (the dense path), most in very few (the sparse one)
    return [
        " ".join(f"word{w}" for w in np.minimum(rng.zipf(1.3, rng.integers(1, 15)), vocab)) for _ in range(n)
    ]


@pytest.mark.parametrize("n", [40, 3000])
def test_search_matches_the_formula_through_adds(n: int) -> None:
    rng = np.random.default_rng(n)
    docs = _corpus(rng, n, 400)
    index = BM25()
    index.add(docs[: n // 2])
    for stage, size in (("half", n // 2), ("all", n)):
        if stage == "all":
            index.add(docs[n // 2 :])  # cached contributions must not survive an add
        for _ in range(60):
            query = " ".join(f"word{w}" for w in np.minimum(rng.zipf(1.3, rng.integers(1, 6)), 450))
            k = int(rng.choice([1, 5, 50]))
            scores, ids = index.search(query, k)
            ref = _reference(docs[:size], query)
            expected = np.sort(ref[ref > 0])[::-1][:k]
            assert scores.shape == expected.shape, (stage, query)
            np.testing.assert_allclose(scores, expected, rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(ref[ids], scores, rtol=1e-5, atol=1e-6)  # the ids carry those scores
            assert np.all(np.diff(scores) <= 1e-6), "scores must come best first"


def test_empty_and_unknown_queries_return_nothing() -> None:
    index = BM25()
    assert index.search("anything", 5)[1].shape == (0,)
    index.add(["the cat sat on the mat"])
    assert index.search("dog", 5)[1].shape == (0,)
    assert index.search("the of and", 5)[1].shape == (0,), "stop words alone match nothing"
    assert index.search("cat", 0)[1].shape == (0,)
    assert index.search("cats", 5)[1].tolist() == [0]


class Counting(HashEmbedder):
    """Counts the texts it embeds, over all instances (reset by each test)."""

    calls = 0

    def embed(self, texts: list[str]) -> np.ndarray:  # type: ignore[override]
        Counting.calls += len(texts)
        return super().embed(texts)


def test_query_embeddings_are_computed_once_per_model_and_text() -> None:
    Counting.calls = 0
    cache = QueryEmbeddings(size=2)
    small, large = Counting(dim=16), Counting(dim=32)
    a = cache.get(small, "what do I like?")
    assert cache.get(small, "what do I like?") is a and Counting.calls == 1
    assert cache.get(large, "what do I like?").shape == (32,), "another model is another entry"
    np.testing.assert_array_equal(a, small.embed(["what do I like?"])[0])
    with pytest.raises(ValueError):
        a[0] = 1.0  # shared between agents: read-only
    cache.get(small, "second")
    cache.get(small, "third")
    before = Counting.calls
    cache.get(small, "what do I like?")
    assert Counting.calls == before + 1, "the oldest entry is evicted past the size"


def test_a_batch_lookup_shares_the_cache_and_keeps_what_it_used() -> None:
    Counting.calls = 0
    cache, embedder = QueryEmbeddings(size=2), Counting(dim=16)
    one = cache.get(embedder, "I love tea.")
    rows = cache.get_many(embedder, ["I love tea.", "I love jazz.", "I love tea."])
    assert Counting.calls == 2, "the cached text is not embedded again, the repeated one only once"
    np.testing.assert_array_equal(rows[0], one)
    np.testing.assert_array_equal(rows[0], rows[2])
    cache.get_many(embedder, ["I love tea."])  # used last: "I love jazz." is now the oldest
    cache.get(embedder, "I love chess.")
    before = Counting.calls
    cache.get(embedder, "I love tea.")
    assert Counting.calls == before, "an entry a batch lookup used was evicted before an older one"
    assert cache.get_many(embedder, []).shape == (0, 16)
