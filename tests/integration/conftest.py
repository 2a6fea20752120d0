"""Real components for integration tests: the installed chat models, MiniLM, the PyBullet twin.

Loaded once per test session. A test whose model is not installed skips and names the command that
installs it; CI's setup installs them all, so there they run.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from m2hri_edge.config import load_config

REPO = Path(__file__).resolve().parents[2]
CI_CONFIG = REPO / "configs" / "twin-ci.toml"
PLUMBING = "smollm2-135m-instruct-q4_1"
BEHAVIOUR = "qwen2.5-coder-0.5b-instruct-q4_k_m"


def _resolve(name: str) -> Path:
    from m2hri_edge.models import ModelNotInstalledError, resolve

    try:
        return resolve(name)
    except ModelNotInstalledError:
        pytest.skip(f"model {name} is not installed: run `m2hri models install {name}`")


@pytest.fixture(scope="session")
def ci_config():
    return load_config(CI_CONFIG)


@pytest.fixture(scope="session")
def real_embedder(ci_config):
    from m2hri_edge.backends.embeddings import SentenceTransformerEmbedder

    return SentenceTransformerEmbedder(_resolve(ci_config.embed.model))


def _chat(name: str, cfg):
    from m2hri_edge.backends.llama_cpp import LlamaCppChat

    return LlamaCppChat(
        _resolve(name), n_ctx=cfg.llm.n_ctx, n_threads=2, seed=0, prompt_cache_mb=cfg.llm.prompt_cache_mb
    )


@pytest.fixture(scope="session")
def chat_135m(ci_config):
    return _chat(PLUMBING, ci_config)


@pytest.fixture(scope="session")
def chat_05b(ci_config):
    return _chat(BEHAVIOUR, ci_config)


@pytest.fixture(scope="session")
def twin_library():
    from m2hri_edge.planning.actions import ActionLibrary

    return ActionLibrary.from_twin()
