"""Creates backends from config by short name, importing heavy libraries only when asked."""

from __future__ import annotations

import os

from m2hri_edge.backends.base import BackendError, ChatBackend, Embedder
from m2hri_edge.config import EmbedConfig, LLMConfig


def make_chat_backend(cfg: LLMConfig) -> ChatBackend:
    """The one chat backend of a session (shared by all agents and the coordinator)."""
    if cfg.backend == "llama_cpp":
        from m2hri_edge.backends.llama_cpp import LlamaCppChat
        from m2hri_edge.models import resolve

        return LlamaCppChat(
            resolve(cfg.model), n_ctx=cfg.n_ctx, n_threads=cfg.n_threads, n_batch=cfg.n_batch, seed=cfg.seed,
            prompt_cache_mb=cfg.prompt_cache_mb, state_dir=cfg.kv_state_dir or None,
            checked_greedy=cfg.checked_greedy,
        )
    if cfg.backend == "openai_http":
        from m2hri_edge.backends.openai_http import OpenAIHTTPChat

        return OpenAIHTTPChat(
            cfg.url, cfg.model, timeout_s=cfg.timeout_s, retries=cfg.http_retries, api_key=_api_key(cfg),
            schema_format=cfg.schema_format,
        )
    if cfg.backend == "replay":
        from m2hri_edge.backends.fakes import ReplayChat

        return ReplayChat.from_file(cfg.replay_file) if cfg.replay_file else ReplayChat(default='{"a":[]}')
    raise ValueError(f"unknown llm.backend {cfg.backend!r}")  # config validation makes this unreachable


def _api_key(cfg: LLMConfig) -> str:
    """The key named by ``llm.api_key_env``; a named variable that is unset is an error, not "no key"."""
    if not cfg.api_key_env:
        return ""
    key = os.environ.get(cfg.api_key_env, "")
    if not key:
        raise BackendError(
            f"llm.api_key_env names the environment variable {cfg.api_key_env!r}, which is not set"
        )
    return key


def make_embedder(cfg: EmbedConfig) -> Embedder:
    """The session's sentence embedder."""
    if cfg.backend == "sentence_transformers":
        from m2hri_edge.backends.embeddings import SentenceTransformerEmbedder
        from m2hri_edge.models import resolve

        return SentenceTransformerEmbedder(resolve(cfg.model))
    if cfg.backend == "numpy":
        from m2hri_edge.backends.minilm_numpy import NumpyMiniLMEmbedder
        from m2hri_edge.models import resolve

        return NumpyMiniLMEmbedder(resolve(cfg.model), runtime=cfg.runtime)
    if cfg.backend == "hash":
        from m2hri_edge.backends.fakes import HashEmbedder

        return HashEmbedder()
    raise ValueError(f"unknown embed.backend {cfg.backend!r}")
