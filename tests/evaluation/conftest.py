"""Shared fixtures of the evaluation tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from .eval_runs import hash_config as _hash_config


@pytest.fixture(scope="session")
def hash_config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The CI config with the hash embedder and no trained addressee model (see eval_runs.hash_config)."""
    return _hash_config(tmp_path_factory.mktemp("cfg"))
