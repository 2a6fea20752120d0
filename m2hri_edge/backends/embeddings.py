"""Sentence-transformers embeddings (all-MiniLM-L6-v2 from the offline package by default)."""

from __future__ import annotations

import os
import threading
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from m2hri_edge.backends.base import BackendError


class SentenceTransformerEmbedder:
    """Embeds on the CPU, never touching a model hub.

    Example:
        >>> emb = SentenceTransformerEmbedder("models/all-minilm-l6-v2")
        >>> emb.embed(["hello"]).shape
        (1, 384)
    """

    def __init__(self, model_path: str | Path, *, batch_size: int = 64) -> None:
        os.environ.setdefault("HF_HUB_OFFLINE", "1")
        os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
        try:
            from sentence_transformers import SentenceTransformer
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise BackendError("sentence-transformers is not installed; run scripts/setup.sh") from exc
        path = Path(model_path)
        if not path.is_dir():
            raise BackendError(f"embedding model folder not found: {path}")
        self._model = SentenceTransformer(str(path), device="cpu")
        # renamed in sentence-transformers 6; keep working on both sides of the rename
        get_dim = (
            getattr(self._model, "get_embedding_dimension", None)
            or self._model.get_sentence_embedding_dimension
        )
        dim = get_dim()
        if dim is None:
            raise BackendError(f"{path}: the embedding model does not say its dimension")
        self.dim = int(dim)
        self.model_id = path.name
        self.batch_size = batch_size
        # torch modules are not documented as thread-safe for concurrent forward passes
        self._lock = threading.Lock()

    def embed(self, texts: Sequence[str]) -> np.ndarray:
        if not texts:
            return np.zeros((0, self.dim), dtype=np.float32)
        with self._lock:
            vecs = self._model.encode(
                list(texts), batch_size=self.batch_size, normalize_embeddings=True, show_progress_bar=False
            )
        return np.asarray(vecs, dtype=np.float32)
