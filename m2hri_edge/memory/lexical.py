"""Okapi BM25 over an incrementally growing set of documents (numpy only).

Documents are numbered 0..n-1 in the order they are added. Postings are kept per term in growable
arrays; a query touches only the postings of its own terms, so its cost grows with how common the query
terms are, not with the number of documents.
"""

from __future__ import annotations

import math
import re
from array import array
from collections import Counter

import numpy as np

_TOKEN = re.compile(r"[^\W_]+", re.UNICODE)
# function words carry no topic; dropping them keeps postings short and scores on content
STOPWORDS = frozenset(
    """a about above after again against all am an and any are as at be because been before being below
    between both but by can could did do does doing down during each few for from further had has have having
    he her here hers herself him himself his how i if in into is it its itself just me more most my myself no
    nor not now of off on once only or other our ours ourselves out over own same she should so some such than
    that the their theirs them themselves then there these they this those through to too under until up very
    was we were what when where which while who whom why will with would you your yours yourself yourselves
    s t don ll m re ve d also oh yeah yes hey hi wow really so gonna""".split()
)
_SUFFIXES = ("ingly", "edly", "ing", "ies", "ied", "ed", "es", "ly", "s")


def stem(word: str) -> str:
    """A light suffix stripper: enough to match "painted"/"painting"/"paints" without a stemmer library."""
    for suffix in _SUFFIXES:
        if word.endswith(suffix) and len(word) - len(suffix) >= 3:
            base = word[: -len(suffix)]
            if suffix in ("ies", "ied"):
                return base + "y"
            if suffix == "s" and word.endswith("ss"):
                return word
            if len(base) > 3 and base[-1] == base[-2]:  # "running" -> "runn" -> "run"
                base = base[:-1]
            return base
    return word


def tokenize(text: str) -> list[str]:
    """Lower-cased, stemmed content words of ``text``."""
    return [stem(t) for t in _TOKEN.findall(text.casefold()) if t not in STOPWORDS]


class BM25:
    """An append-only BM25 index.

    Args:
        k1: term-frequency saturation.
        b: length normalization.
    """

    # cached per-posting contributions are dropped past this many postings (a bound on memory)
    _CACHE_POSTINGS = 20_000_000

    def __init__(self, k1: float = 1.2, b: float = 0.75) -> None:
        self.k1 = k1
        self.b = b
        self._rows: dict[str, array[int]] = {}
        self._tfs: dict[str, array[float]] = {}
        # term -> (document numbers ascending, each document's score contribution); valid while no
        # document is added (every add changes idf and the average length, so it clears this)
        self._contrib: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._cached_postings = 0
        self._lengths = array("f")
        self._total_len = 0.0

    def __len__(self) -> int:
        return len(self._lengths)

    def add(self, texts: list[str]) -> None:
        """Appends documents; they get the next document numbers."""
        if texts:
            self._contrib.clear()
            self._cached_postings = 0
        for text in texts:
            doc = len(self._lengths)
            counts = Counter(tokenize(text))
            for term, tf in counts.items():
                rows = self._rows.get(term)
                if rows is None:
                    rows = self._rows[term] = array("i")
                    self._tfs[term] = array("f")
                rows.append(doc)
                self._tfs[term].append(tf)
            length = float(sum(counts.values()))
            self._lengths.append(length)
            self._total_len += length

    def _contribution(self, term: str) -> tuple[np.ndarray, np.ndarray] | None:
        """The term's postings with each document's BM25 term score (idf included), cached.

        Computing these is most of a query's cost; they stay valid until the next add, and a session
        queries far more often than it adds.
        """
        cached = self._contrib.get(term)
        if cached is not None:
            return cached
        posting = self._rows.get(term)
        if posting is None:
            return None
        n = len(self._lengths)
        rows = np.array(posting, dtype=np.int64)
        tf = np.array(self._tfs[term], dtype=np.float32)
        avgdl = self._total_len / n if self._total_len else 1.0
        # a view, not a copy; callers serialize add() and search() (the store's lock)
        lengths = np.frombuffer(self._lengths, dtype=np.float32)[rows]
        df = rows.shape[0]
        idf = math.log(1.0 + (n - df + 0.5) / (df + 0.5))
        score = (idf * (self.k1 + 1.0)) * tf / (tf + self.k1 * (1.0 - self.b + self.b * lengths / avgdl))
        cached = (rows, score.astype(np.float32))
        if self._cached_postings + df > self._CACHE_POSTINGS:
            self._contrib.clear()
            self._cached_postings = 0
        self._contrib[term] = cached
        self._cached_postings += df
        return cached

    def search(self, query: str, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Top ``k`` documents for ``query``: (scores descending, document numbers).

        A query adds up its terms' cached contributions, so it costs one vectorized pass over its own
        postings: into a dense accumulator when they cover a good share of the documents (no sort),
        merged by sorting when they are short (no pass over all documents). Ties rank by document number.
        """
        n = len(self._lengths)
        postings = [p for t in set(tokenize(query)) if (p := self._contribution(t)) is not None]
        if not n or k <= 0 or not postings:
            return np.zeros(0, np.float32), np.zeros(0, np.int64)
        if sum(rows.shape[0] for rows, _ in postings) * 8 > n:
            acc = np.zeros(n, dtype=np.float32)
            for rows, contrib in postings:
                acc[rows] += contrib  # a term's document numbers are unique
            docs = np.flatnonzero(acc)
            scores = acc[docs]
        else:
            docs, scores = _merge(postings)
        if docs.shape[0] > k:
            top = np.argpartition(-scores, k - 1)[:k]
            docs, scores = docs[top], scores[top]
        best = np.lexsort((docs, -scores))
        return scores[best], docs[best]


def _merge(postings: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Summed contributions per document of short postings (ascending document numbers)."""
    if len(postings) == 1:
        return postings[0]
    docs, inverse = np.unique(np.concatenate([p[0] for p in postings]), return_inverse=True)
    weights = np.concatenate([p[1] for p in postings])
    return docs, np.bincount(inverse, weights=weights, minlength=docs.shape[0]).astype(np.float32)
