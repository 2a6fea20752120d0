"""Per-agent long-term memory: semantic and episodic stores, hybrid retrieval, an LLM controller.

The session calls :func:`open_memory` once per agent, :meth:`AgentMemory.recall` before planning
(rendered into the planner prompt with :func:`render_hits`) and :meth:`AgentMemory.remember` after the
robots answered. FAISS and torch are imported only when a store is opened or an embedder is built.
"""

from m2hri_edge.memory.api import (
    AgentMemory,
    MemoryLockedError,
    NullMemory,
    forget_user,
    list_agents,
    open_memory,
)
from m2hri_edge.memory.persist import CorruptStoreError, EmbeddingMismatchError, MemoryStoreError
from m2hri_edge.memory.records import SHARED_SCOPE, MemoryHit, MemoryRecord, MemoryTurn, render_hits

__all__ = [
    "SHARED_SCOPE",
    "AgentMemory",
    "CorruptStoreError",
    "EmbeddingMismatchError",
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
]
