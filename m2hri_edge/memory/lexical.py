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

    def __init__(self, k1: float = 1.2, b: float = 0.75) -> None:
        self.k1 = k1
        self.b = b
        self._rows: dict[str, array] = {}
        self._tfs: dict[str, array] = {}
        self._cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._lengths = array("f")
        self._total_len = 0.0

    def __len__(self) -> int:
        return len(self._lengths)

    def add(self, texts: list[str]) -> None:
        """Appends documents; they get the next document numbers."""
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
                self._cache.pop(term, None)
            length = float(sum(counts.values()))
            self._lengths.append(length)
            self._total_len += length

    def _postings(self, term: str) -> tuple[np.ndarray, np.ndarray] | None:
        cached = self._cache.get(term)
        if cached is None:
            rows = self._rows.get(term)
            if rows is None:
                return None
            cached = (np.array(rows, dtype=np.int64), np.array(self._tfs[term], dtype=np.float32))
            self._cache[term] = cached
        return cached

    def search(self, query: str, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Top ``k`` documents for ``query``: (scores descending, document numbers)."""
        n = len(self._lengths)
        terms = set(tokenize(query))
        if not n or not terms or k <= 0:
            return np.zeros(0, np.float32), np.zeros(0, np.int64)
        avgdl = self._total_len / n if self._total_len else 1.0
        # a view, not a copy; callers serialize add() and search() (the store's lock)
        lengths = np.frombuffer(self._lengths, dtype=np.float32)
        acc = np.zeros(n, dtype=np.float32)
        touched: list[np.ndarray] = []
        for term in terms:
            post = self._postings(term)
            if post is None:
                continue
            rows, tf = post
            df = rows.shape[0]
            idf = math.log(1.0 + (n - df + 0.5) / (df + 0.5))
            norm = tf + self.k1 * (1.0 - self.b + self.b * lengths[rows] / avgdl)
            acc[rows] += idf * tf * (self.k1 + 1.0) / norm
            touched.append(rows)
        if not touched:
            return np.zeros(0, np.float32), np.zeros(0, np.int64)
        # nonzero over the dense accumulator is O(n) but far cheaper than sorting long postings
        cand = np.flatnonzero(acc) if sum(t.shape[0] for t in touched) > n // 8 else np.unique(np.concatenate(touched))
        cand_scores = acc[cand]
        if cand.shape[0] > k:
            top = np.argpartition(-cand_scores, k - 1)[:k]
            cand, cand_scores = cand[top], cand_scores[top]
        order = np.argsort(-cand_scores, kind="stable")
        return cand_scores[order], cand[order]
