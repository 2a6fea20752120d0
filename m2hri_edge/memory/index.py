"""Dense vector index over FAISS whose type follows the store's size.

``flat`` (exact inner product) while small; past ``switch_at`` entries an ``auto`` index rebuilds itself as
HNSW (no training, incremental adds, sub-millisecond queries at 10^5-10^6 entries). ``ivf`` is the
choice for very large stores where HNSW's build time or memory matters; it trains on the vectors it has
when it switches. FAISS is imported on first use so the package imports without it.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

IndexKind = Literal["auto", "flat", "hnsw", "ivf"]


@dataclass(frozen=True)
class IndexParams:
    """How a :class:`VectorIndex` is built (from :class:`m2hri_edge.config.MemoryConfig`)."""

    kind: IndexKind = "auto"
    switch_at: int = 50_000
    hnsw_m: int = 32
    hnsw_ef_construction: int = 80
    hnsw_ef_search: int = 96
    ivf_nprobe: int = 24


_BULK = 10_000  # adds at least this large use every core; everything else runs on one


def faiss_module() -> Any:
    try:
        import faiss
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("long-term memory needs faiss: pip install 'm2hri-edge[embed]'") from exc
    return faiss


def _threads(n: int) -> None:
    # one query gains nothing from OpenMP, and on a loaded machine its spin-waiting threads turn a
    # 0.6 ms search into 15 ms at the 95th percentile; bulk adds (HNSW builds) do gain from them
    faiss_module().omp_set_num_threads(n)


class VectorIndex:
    """Inner-product search over L2-normalized vectors; ids are insertion order 0..n-1.

    Not thread-safe: the owning store serializes adds and searches (FAISS does not support concurrent adds).
    """

    def __init__(self, dim: int, params: IndexParams = IndexParams()) -> None:
        self.dim = dim
        self.params = params
        self.kind: Literal["flat", "hnsw", "ivf"] = "flat" if params.kind in ("auto", "ivf") else params.kind
        self._index = self._make(self.kind, None)

    def __len__(self) -> int:
        return int(self._index.ntotal)

    def _make(self, kind: str, train: np.ndarray | None) -> Any:
        faiss = faiss_module()
        if kind == "flat":
            return faiss.IndexFlatIP(self.dim)
        if kind == "hnsw":
            index = faiss.IndexHNSWFlat(self.dim, self.params.hnsw_m, faiss.METRIC_INNER_PRODUCT)
            index.hnsw.efConstruction = self.params.hnsw_ef_construction
            index.hnsw.efSearch = self.params.hnsw_ef_search
            return index
        if kind == "ivf":
            assert train is not None
            nlist = int(min(65536, max(16, 4 * math.sqrt(train.shape[0]))))
            quantizer = faiss.IndexFlatIP(self.dim)
            index = faiss.IndexIVFFlat(quantizer, self.dim, nlist, faiss.METRIC_INNER_PRODUCT)
            rng = np.random.default_rng(0)
            sample = (
                train
                if train.shape[0] <= 64 * nlist
                else train[rng.choice(train.shape[0], 64 * nlist, replace=False)]
            )
            index.train(np.ascontiguousarray(sample, dtype=np.float32))
            index.nprobe = self.params.ivf_nprobe
            return index
        raise ValueError(f"unknown index kind {kind!r}; use one of auto, flat, hnsw, ivf")

    def save(self, path: Path) -> None:
        """Writes the index to ``path`` (via a temporary name, renamed when complete)."""
        tmp = path.with_suffix(path.suffix + ".tmp")
        faiss_module().write_index(self._index, str(tmp))
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path, dim: int, params: IndexParams) -> VectorIndex:
        """Reads an index written by :meth:`save`; the caller checks it belongs to its data."""
        faiss = faiss_module()
        index = faiss.read_index(str(path))
        if index.d != dim:
            raise ValueError(f"{path}: index of dimension {index.d}, expected {dim}")
        self = cls.__new__(cls)
        self.dim, self.params = dim, params
        if isinstance(index, faiss.IndexHNSWFlat):
            self.kind = "hnsw"
            index.hnsw.efSearch = params.hnsw_ef_search
        elif isinstance(index, faiss.IndexIVFFlat):
            self.kind = "ivf"
            index.nprobe = params.ivf_nprobe
        else:
            self.kind = "flat"
        self._index = index
        return self

    def _all_vectors(self) -> np.ndarray:
        n = len(self)
        if n == 0:
            return np.zeros((0, self.dim), np.float32)
        return self._index.reconstruct_n(0, n)

    def add(self, vectors: np.ndarray) -> None:
        """Appends vectors; they get ids len(self)..len(self)+len(vectors)-1."""
        vectors = np.ascontiguousarray(vectors, dtype=np.float32).reshape(-1, self.dim)
        if not vectors.shape[0]:
            return
        switch = self.kind == "flat" and self.params.kind in ("auto", "ivf")
        if switch and len(self) + vectors.shape[0] >= self.params.switch_at:
            vectors = np.concatenate([self._all_vectors(), vectors])
            self.kind = "hnsw" if self.params.kind == "auto" else "ivf"
            self._index = self._make(self.kind, vectors)
        bulk = vectors.shape[0] >= _BULK and self.kind != "flat"
        if bulk:
            _threads(os.cpu_count() or 1)
        try:
            self._index.add(vectors)
        finally:
            if bulk:
                _threads(1)

    def search(self, query: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Top ``k`` by inner product: (similarities descending, ids)."""
        n = len(self)
        if n == 0 or k <= 0:
            return np.zeros(0, np.float32), np.zeros(0, np.int64)
        k = min(k, n)
        q = np.ascontiguousarray(query, dtype=np.float32).reshape(1, self.dim)
        if self.kind == "hnsw":
            # efSearch below k would return fewer than k results
            self._index.hnsw.efSearch = max(self.params.hnsw_ef_search, k)
        _threads(1)
        sims, ids = self._index.search(q, k)
        keep = ids[0] >= 0
        return sims[0][keep], ids[0][keep].astype(np.int64)
