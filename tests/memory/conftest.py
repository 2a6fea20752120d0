"""Shared fixtures of the memory tests: a temporary memory config and embedders."""

from __future__ import annotations

from typing import Any

import pytest

from m2hri_edge.backends.fakes import HashEmbedder
from m2hri_edge.config import MemoryConfig


@pytest.fixture
def mem_cfg(tmp_path: Any) -> MemoryConfig:
    return MemoryConfig(long_term=True, data_dir=str(tmp_path / "memory"), fsync=False)


@pytest.fixture
def embedder() -> HashEmbedder:
    return HashEmbedder(dim=128)


@pytest.fixture(scope="session")
def real_embedder() -> Any:
    """all-MiniLM-L6-v2 through the session's own factory; skips when the model is not installed."""
    from m2hri_edge.backends.factory import make_embedder
    from m2hri_edge.config import EmbedConfig

    try:
        return make_embedder(EmbedConfig())
    except Exception as exc:  # noqa: BLE001 - any failure to load means "not installed here"
        pytest.skip(f"all-MiniLM-L6-v2 not available ({exc}); run `m2hri models install all-minilm-l6-v2`")
