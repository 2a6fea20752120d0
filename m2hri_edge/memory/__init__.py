"""Per-agent long-term memory: semantic and episodic stores, hybrid retrieval, an LLM controller.

The session calls :func:`open_memory` once per agent, :meth:`AgentMemory.recall` before planning
(rendered into the planner prompt with :func:`render_hits`) and :meth:`AgentMemory.remember` after the
robots answered. Names are imported on first use (PEP 562), so ``import m2hri_edge.memory.persist`` (the
crash test's writer) stays light, and FAISS and torch load only when a store or an embedder is built.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "AgentMemory": "api",
    "ForgetReport": "api",
    "MemoryLockedError": "folders",
    "NullMemory": "api",
    "forget_user": "api",
    "list_agents": "folders",
    "open_memory": "api",
    "CorruptStoreError": "persist",
    "EmbeddingMismatchError": "persist",
    "MemoryStoreError": "persist",
    "SHARED_SCOPE": "records",
    "MemoryHit": "records",
    "MemoryRecord": "records",
    "MemoryTurn": "records",
    "render_hits": "records",
    "user_statements": "records",
    # the memory's own words: what the planner's memory check matches a reply's words with
    "stem": "lexical",
    "tokenize": "lexical",
}
__all__ = [
    "SHARED_SCOPE",
    "AgentMemory",
    "CorruptStoreError",
    "EmbeddingMismatchError",
    "ForgetReport",
    "MemoryHit",
    "MemoryLockedError",
    "MemoryRecord",
    "MemoryStoreError",
    "MemoryTurn",
    "NullMemory",
    "forget_user",
    "list_agents",
    "open_memory",
    "render_hits",
    "stem",
    "tokenize",
    "user_statements",
]

if TYPE_CHECKING:
    from m2hri_edge.memory.api import AgentMemory, ForgetReport, NullMemory, forget_user, open_memory
    from m2hri_edge.memory.folders import MemoryLockedError, list_agents
    from m2hri_edge.memory.lexical import stem, tokenize
    from m2hri_edge.memory.persist import CorruptStoreError, EmbeddingMismatchError, MemoryStoreError
    from m2hri_edge.memory.records import (
        SHARED_SCOPE,
        MemoryHit,
        MemoryRecord,
        MemoryTurn,
        render_hits,
        user_statements,
    )


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'm2hri_edge.memory' has no attribute {name!r}")
    return getattr(importlib.import_module(f"m2hri_edge.memory.{module}"), name)
