"""Shared fixtures of the memory tests: a temporary memory config and an embedder."""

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
