"""Backends: one small contract per kind (chat LLM, embedder), real implementations and fakes."""

from m2hri_edge.backends.base import BackendError, ChatBackend, ChatResult, Embedder, Message

__all__ = ["BackendError", "ChatBackend", "ChatResult", "Embedder", "Message"]
