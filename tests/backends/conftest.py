"""The real all-MiniLM-L6-v2 folder for the numpy encoder's tests; they skip where it is not installed."""

from __future__ import annotations

from pathlib import Path

import pytest

MINILM = "all-minilm-l6-v2"


@pytest.fixture(scope="session")
def model_path() -> Path:
    from m2hri_edge.models import ModelNotInstalledError, resolve

    try:
        return resolve(MINILM)
    except ModelNotInstalledError:
        pytest.skip(f"model {MINILM} is not installed: run `m2hri models install {MINILM}`")
