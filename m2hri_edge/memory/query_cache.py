"""Embeddings of recent query and statement texts, shared by every agent's recall in this process."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Sequence

import numpy as np

from m2hri_edge.backends.base import Embedder


class QueryEmbeddings:
    """The embeddings of recent query texts, by (embedding model, text).

    Embedding a query (~10 ms for MiniLM on 2 cores) costs several times the searches themselves, and
    both agents recall for the same utterance, so the second recall of a turn reuses the first's vector.
    """

    def __init__(self, size: int = 64) -> None:
        self.size = size
        self._vectors: OrderedDict[tuple[str, int, str], np.ndarray] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, embedder: Embedder, text: str) -> np.ndarray:
        """``text``'s embedding (read-only, shared), computed only when it is not among the recent ones."""
        return self._vectors_of(embedder, [text])[0]

    def get_many(self, embedder: Embedder, texts: Sequence[str]) -> np.ndarray:
        """The embeddings of ``texts`` (rows in order), the
        ones not among the recent computed in one batch."""
        if not texts:
            return np.zeros((0, int(embedder.dim)), np.float32)
        return np.stack(self._vectors_of(embedder, texts))

    def _vectors_of(self, embedder: Embedder, texts: Sequence[str]) -> list[np.ndarray]:
        keys = [(embedder.model_id, int(embedder.dim), t) for t in texts]
        found: dict[tuple[str, int, str], np.ndarray] = {}
        with self._lock:
            for k in keys:
                if k in self._vectors:
                    self._vectors.move_to_end(k)  # recently used: the last to be dropped
                    found[k] = self._vectors[k]
        missing = list(dict.fromkeys(k for k in keys if k not in found))
        if missing:
            vecs = np.asarray(embedder.embed([k[2] for k in missing]), dtype=np.float32)
            with self._lock:
                for k, v in zip(missing, vecs, strict=True):
                    v.setflags(write=False)  # shared between callers
                    found[k] = self._vectors[k] = v
                while len(self._vectors) > self.size:
                    self._vectors.popitem(last=False)
        return [found[k] for k in keys]


QUERY_EMBEDDINGS = QueryEmbeddings()
# what recalled memories say about their user, for the kind
# affinity: the same memories come back turn after turn
STATEMENT_EMBEDDINGS = QueryEmbeddings(size=1024)
