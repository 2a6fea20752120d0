"""What the session calls: :func:`open_memory`, :class:`AgentMemory`, :class:`NullMemory`,
:func:`forget_user`.

Recall runs on the response path (one embedding and two small index searches); everything that writes
(the controller's model calls, embedding candidates, journal appends, last-accessed updates) runs in one
background worker per agent, after the robot has answered. Each agent owns ``<data_dir>/<agent>/`` with
a ``semantic`` and an ``episodic`` store, locked against a second process.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import queue
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from m2hri_edge.backends.base import ChatBackend, Embedder
from m2hri_edge.backends.model_lock import background_priority
from m2hri_edge.config import MemoryConfig
from m2hri_edge.memory.controller import MemoryController, WriteOp
from m2hri_edge.memory.folders import MemoryLockedError, agent_dir, list_agents, lock_folder
from m2hri_edge.memory.index import IndexParams
from m2hri_edge.memory.kinds import affinity_of
from m2hri_edge.memory.persist import MemoryStoreError, stored_model
from m2hri_edge.memory.query_cache import QUERY_EMBEDDINGS, STATEMENT_EMBEDDINGS
from m2hri_edge.memory.records import (
    KINDS,
    SHARED_SCOPE,
    Kind,
    MemoryHit,
    MemoryRecord,
    MemoryTurn,
    content_hash,
    stated_part,
)
from m2hri_edge.memory.retrieval import Mode, RankWeights, fuse
from m2hri_edge.memory.store import MemoryStore
from m2hri_edge.types import Observation, new_id

log = logging.getLogger(__name__)

_STOP = object()

# memories open in this process, by resolved directory, so forget_user reaches them without a second lock
_OPEN: dict[Path, AgentMemory] = {}
_OPEN_LOCK = threading.Lock()


class AgentMemory:
    """One agent's long-term memory.

    Args:
        agent_name: the agent (its folder name under ``cfg.data_dir``).
        cfg: the memory section of the config.
        embedder: sentence embedder; None opens the stores with the model they were built with for
            reading, lexical search and forgetting only (the CLI's show/export/forget).
        chat: the shared chat model for the controller; None stores episodes only.
        session_id: id of the current session (provenance of new memories).
    """

    def __init__(
        self,
        agent_name: str,
        cfg: MemoryConfig,
        *,
        embedder: Embedder | None,
        chat: ChatBackend | None,
        session_id: str,
    ) -> None:
        self.agent = agent_name
        self.cfg = cfg
        self.embedder = embedder
        self.session_id = session_id
        self.directory = agent_dir(cfg.data_dir, agent_name)
        self.directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        self._lock_fd = lock_folder(self.directory)
        try:
            self.stores = self._open_stores()
        except BaseException:
            os.close(self._lock_fd)
            raise
        self.weights = RankWeights(
            relevance=cfg.weight_relevance,
            recency=cfg.weight_recency,
            importance=cfg.weight_importance,
            recency_half_life_h=cfg.recency_half_life_h,
            rrf_k=cfg.rrf_k,
            dense=cfg.weight_dense,
            lexical=cfg.weight_lexical,
        )
        self.controller = MemoryController(
            agent_name,
            chat,
            max_tokens=cfg.controller_max_tokens,
            dedup_similarity=cfg.dedup_similarity,
            related_similarity=cfg.related_similarity,
        )
        self.errors: list[str] = []
        self.dropped_turns = 0
        self.decisions: list[WriteOp] = []  # the last turns' decisions, newest last (bounded)
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=cfg.queue_size)
        self._idle = threading.Condition()
        self._pending = 0
        self._closed = False
        self._worker = threading.Thread(target=self._run, name=f"memory-{agent_name}", daemon=True)
        self._worker.start()
        with _OPEN_LOCK:
            _OPEN[self.directory.resolve()] = self

    def _open_stores(self) -> dict[Kind, MemoryStore]:
        params = IndexParams(
            kind=self.cfg.index,
            switch_at=self.cfg.index_switch_at,
            hnsw_ef_search=self.cfg.hnsw_ef_search,
            ivf_nprobe=self.cfg.ivf_nprobe,
        )
        stores: dict[Kind, MemoryStore] = {}
        for kind in KINDS:
            path = self.directory / kind
            if self.embedder is not None:
                model_id, dim = self.embedder.model_id, int(self.embedder.dim)
            else:
                found = stored_model(path)
                if found is None:
                    model_id, dim = "none", 1  # an empty store: nothing to read
                else:
                    model_id, dim = found
            stores[kind] = MemoryStore(
                path,
                kind=kind,
                model_id=model_id,
                dim=dim,
                index=params,
                fsync=self.cfg.fsync,
                snapshot_every=self.cfg.snapshot_every,
            )
        return stores

    # ------------------------------------------------------------------------------------- recall
    def scopes(self, user_id: str) -> list[str]:
        """The user scopes a recall for ``user_id`` searches."""
        return [user_id, SHARED_SCOPE] if self.cfg.shared_scope and user_id != SHARED_SCOPE else [user_id]

    def recall(
        self, observation: Observation, k: int | None = None, *, about_user: bool = False
    ) -> list[MemoryHit]:
        """m_t: the top ``k`` memories for this observation, scoped to its user (and the shared scope).

        ``about_user``: the user asks about themselves or for a suggestion ("Any ideas for what I could
        do this weekend?"). Then three times ``k`` candidates are ranked again with the kind affinity
        (:mod:`m2hri_edge.memory.kinds`) added, weighted by ``memory.kind_weight``: by meaning alone a
        hobby is no nearer to a weekend than the user's food is.
        """
        hits = self.ranked(observation.text, observation.user_id, k=k, about_user=about_user)
        if hits:
            self._submit(("touch", [(h.kind, h.id) for h in hits], time.time()))
        return hits

    def search(
        self,
        text: str,
        user_id: str,
        *,
        k: int | None = None,
        mode: Mode = "hybrid",
        now: float | None = None,
        kinds: Sequence[Kind] = KINDS,
        query_vec: np.ndarray | None = None,
    ) -> list[MemoryHit]:
        """Ranked memories of ``user_id`` for ``text`` without marking them accessed.

        ``query_vec`` is ``text``'s embedding when the caller already has it (batch evaluation).
        """
        k = self.cfg.top_k if k is None else int(k)
        if k <= 0 or not text.strip():
            return []
        qvec = None
        if mode != "lexical":
            if query_vec is not None:
                qvec = np.asarray(query_vec, dtype=np.float32)
            elif self.embedder is None:
                raise MemoryStoreError("dense search needs an embedder; use mode='lexical'")
            else:
                qvec = QUERY_EMBEDDINGS.get(self.embedder, text)
        n = max(self.cfg.candidates, k)
        scopes = self.scopes(user_id)
        per_store = []
        for kind in kinds:
            store = self.stores[kind]
            per_store.append(store.search(qvec, text if mode != "dense" else None, scopes, n))
        return fuse(per_store, k=k, weights=self.weights, mode=mode, now=time.time() if now is None else now)

    def ranked(
        self, text: str, user_id: str, *, k: int | None = None, about_user: bool = False
    ) -> list[MemoryHit]:
        """What :meth:`recall` returns for ``text``, without marking the memories accessed."""
        k = self.cfg.top_k if k is None else int(k)
        if about_user and self.cfg.kind_weight > 0 and self.embedder is not None:
            return self._by_kind(text, self.search(text, user_id, k=3 * k), k)
        return self.search(text, user_id, k=k)

    def _by_kind(self, text: str, hits: list[MemoryHit], k: int) -> list[MemoryHit]:
        """The top ``k`` of ``hits`` with ``kind_weight`` x their kind affinity to ``text`` added."""
        if len(hits) <= 1:
            return hits[:k]
        assert self.embedder is not None
        query = QUERY_EMBEDDINGS.get(self.embedder, text)
        # an episode's kind is what its user said (the robots' replies drift to other things); an episode
        # in which the user only asked says nothing about them and gains nothing
        said = [stated_part(h) for h in hits]
        kept = [i for i, t in enumerate(said) if t]
        affinity = np.zeros(len(hits), dtype=np.float32)
        if kept:
            vecs = STATEMENT_EMBEDDINGS.get_many(self.embedder, [said[i] for i in kept])
            affinity[kept] = affinity_of(self.embedder, query, vecs)
        ranked = []
        for hit, a in zip(hits, affinity.tolist(), strict=True):
            score = hit.score + self.cfg.kind_weight * a
            ranked.append(
                dataclasses.replace(hit, score=score, provenance={**hit.provenance, "kind_affinity": a})
            )
        ranked.sort(key=lambda h: -h.score)
        return ranked[:k]

    def relevance(self, text: str, statements: Sequence[str]) -> list[float]:
        """How near each of ``statements`` is to ``text``, in their order; [] without an embedder.

        The cosine similarity plus ``memory.kind_weight`` x the kind affinity. The planner's memory
        check asks for the memories nearest the question, and by cosine alone a hobby is no nearer to
        "What could I do this weekend?" than the user's food.
        """
        if self.embedder is None or not statements or not text.strip():
            return []
        query = QUERY_EMBEDDINGS.get(self.embedder, text)
        # the same recalled statements come back turn after turn, for both agents
        vecs = STATEMENT_EMBEDDINGS.get_many(self.embedder, list(statements))
        norms = np.linalg.norm(vecs, axis=1) * max(float(np.linalg.norm(query)), 1e-12)
        cosine = (vecs @ query) / np.maximum(norms, 1e-12)
        if self.cfg.kind_weight > 0:
            cosine = cosine + self.cfg.kind_weight * affinity_of(self.embedder, query, vecs)
        return [float(x) for x in cosine]

    # ------------------------------------------------------------------------------------ storage
    def remember(self, turn: MemoryTurn) -> None:
        """Queues a finished turn for the controller and returns at once."""
        if self.embedder is None:
            raise MemoryStoreError("this memory was opened without an embedder and cannot store turns")
        if not self._submit(("turn", turn)):
            self.dropped_turns += 1
            log.warning(
                "memory of %s: write queue full (%d); turn %s not stored",
                self.agent,
                self.cfg.queue_size,
                turn.turn,
            )

    def _submit(self, job: Any) -> bool:
        if self._closed:
            raise MemoryStoreError(f"memory of {self.agent} is closed")
        with self._idle:
            try:
                self._queue.put_nowait(job)
            except queue.Full:
                return False
            self._pending += 1
        return True

    def flush(self, timeout_s: float = 30.0) -> bool:
        """Waits until every queued write is applied; False on timeout."""
        deadline = time.monotonic() + timeout_s
        with self._idle:
            while self._pending:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._idle.wait(left)
        return True

    def _run(self) -> None:
        # the controller's model calls yield to the planner's: a write never delays a turn by more
        # than the one call it may already be running (m2hri_edge.backends.model_lock)
        with background_priority():
            self._work()

    def _work(self) -> None:
        while True:
            job = self._queue.get()
            if job is _STOP:
                return
            try:
                if job[0] == "turn":
                    self._store_turn(job[1])
                elif job[0] == "touch":
                    by_kind: dict[str, list[str]] = {}
                    for kind, rid in job[1]:
                        by_kind.setdefault(kind, []).append(rid)
                    for kind, ids in by_kind.items():
                        self.stores[kind].touch(ids, job[2])  # type: ignore[index]
            except Exception as exc:  # the worker must survive one bad turn
                log.exception("memory of %s: write failed", self.agent)
                self.errors.append(f"{type(exc).__name__}: {exc}")
                del self.errors[:-20]
            finally:
                with self._idle:
                    self._pending -= 1
                    self._idle.notify_all()

    def _nearest(self, kind: Kind, user_id: str, vec: np.ndarray, k: int) -> list[tuple[MemoryRecord, float]]:
        return self.stores[kind].search(vec, None, [user_id], k).dense

    def _find_hash(self, kind: Kind, user_id: str, hash_: str) -> str | None:
        return self.stores[kind].find_hash(hash_)

    def _store_turn(self, turn: MemoryTurn) -> None:
        assert self.embedder is not None
        ops = self.controller.process(
            turn, embed=self.embedder.embed, nearest=self._nearest, find_hash=self._find_hash
        )
        for op in ops:
            self._apply(op, turn)
        self.decisions.extend(ops)
        del self.decisions[:-200]

    def _apply(self, op: WriteOp, turn: MemoryTurn) -> None:
        store = self.stores[op.kind]
        if op.verdict == "NOOP":
            return
        if op.verdict == "DELETE":
            store.delete([op.target])
            return
        rec = MemoryRecord(
            id=new_id(),
            kind=op.kind,
            user_id=turn.user_id,
            text=op.text,
            source_text=turn.render(),
            session_id=turn.session_id,
            turn=turn.turn,
            created_at=turn.timestamp,
            importance=min(1.0, max(0.0, op.importance)),
        )
        if op.verdict == "UPDATE" and store.table.get(op.target) is not None:
            store.supersede(op.target, rec, op.vector)
        else:
            store.add([rec], op.vector.reshape(1, -1))

    def ingest(self, records: Sequence[MemoryRecord], *, batch_size: int = 256) -> int:
        """Stores ready-made memories directly (bulk import, evaluation), skipping exact duplicates.

        Synchronous, and uses the same stores, embedder and indexes as the controller's path.
        Returns how many were stored.
        """
        if self.embedder is None:
            raise MemoryStoreError("this memory was opened without an embedder and cannot store memories")
        stored = 0
        for start in range(0, len(records), batch_size):
            batch = []
            seen: set[str] = set()
            for rec in records[start : start + batch_size]:
                h = content_hash(rec.user_id, rec.text)
                if h in seen or self.stores[rec.kind].find_hash(h):
                    continue
                seen.add(h)
                batch.append(rec)
            if not batch:
                continue
            vecs = self.embedder.embed([r.index_text for r in batch])
            for kind in KINDS:
                rows = [i for i, r in enumerate(batch) if r.kind == kind]
                if rows:
                    self.stores[kind].add([batch[i] for i in rows], vecs[rows])
            stored += len(batch)
        return stored

    # ---------------------------------------------------------------------------------- inspection
    def records(self, user_id: str | None = None, *, include_history: bool = False) -> list[MemoryRecord]:
        """Every memory (of one user), semantic first, oldest first within a kind."""
        return [
            r for kind in KINDS for r in self.stores[kind].records(user_id, include_history=include_history)
        ]

    def users(self) -> list[str]:
        return sorted({r.user_id for kind in KINDS for _, r in self.stores[kind].table.live_records()})

    def stats(self) -> dict[str, Any]:
        return {
            "agent": self.agent,
            "directory": str(self.directory),
            **{k: self.stores[k].stats() for k in KINDS},
        }

    def forget(self, user_id: str) -> int:
        """Removes everything about ``user_id`` from both stores, their indexes and their files."""
        self.flush()
        return sum(self.stores[k].forget(user_id) for k in KINDS)

    def close(self, timeout_s: float = 30.0) -> None:
        """Finishes pending writes, writes a snapshot and releases the folder."""
        if self._closed:
            return
        self.flush(timeout_s)
        self._closed = True
        self._queue.put(_STOP)
        self._worker.join(timeout_s)
        for store in self.stores.values():
            try:
                if store.table.journal_ops:
                    store.snapshot()
            finally:
                store.close()
        with _OPEN_LOCK:
            _OPEN.pop(self.directory.resolve(), None)
        os.ftruncate(self._lock_fd, 0)
        os.close(self._lock_fd)

    def __enter__(self) -> AgentMemory:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class NullMemory:
    """The paper's without-memory condition: the same methods, nothing stored, nothing recalled."""

    def __init__(self, agent_name: str = "") -> None:
        self.agent = agent_name
        self.errors: list[str] = []

    def recall(
        self, observation: Observation, k: int | None = None, *, about_user: bool = False
    ) -> list[MemoryHit]:
        return []

    def search(self, text: str, user_id: str, **_: Any) -> list[MemoryHit]:
        return []

    def relevance(self, text: str, statements: Sequence[str]) -> list[float]:
        return []

    def remember(self, turn: MemoryTurn) -> None:
        return None

    def ingest(self, records: Sequence[MemoryRecord], **_: Any) -> int:
        return 0

    def records(self, user_id: str | None = None, **_: Any) -> list[MemoryRecord]:
        return []

    def forget(self, user_id: str) -> int:
        return 0

    def flush(self, timeout_s: float = 30.0) -> bool:
        return True

    def close(self, timeout_s: float = 30.0) -> None:
        return None

    def __enter__(self) -> NullMemory:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_memory(
    agent_name: str,
    cfg: MemoryConfig,
    *,
    embedder: Embedder,
    chat: ChatBackend | None,
    session_id: str,
) -> AgentMemory | NullMemory:
    """The agent's long-term memory, or a :class:`NullMemory` when ``cfg.long_term`` is off."""
    if not cfg.long_term:
        return NullMemory(agent_name)
    return AgentMemory(agent_name, cfg, embedder=embedder, chat=chat, session_id=session_id)


@dataclasses.dataclass
class ForgetReport:
    """What :func:`forget_user` did.

    Attributes:
        removed: agent -> memories removed.
        locked: agent -> why its memory could not be opened (another process holds it).
        holders: agent -> the lock holder recorded in its folder ({"pid", "argv"}), when known.
        failed: agent -> why its stores could not be opened otherwise (damaged, another embedding model).
    """

    removed: dict[str, int] = dataclasses.field(default_factory=dict)
    locked: dict[str, str] = dataclasses.field(default_factory=dict)
    holders: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    failed: dict[str, str] = dataclasses.field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return not self.locked and not self.failed


def forget_user(data_dir: str | Path, user_id: str) -> ForgetReport:
    """Removes everything about ``user_id`` from every agent's stores under ``data_dir``.

    Memories open in this process are forgotten through their open object; the others are opened
    (without an embedder) just for this. An agent whose memory another process holds is skipped and
    named in the report; every other agent is forgotten all the same.
    """
    report = ForgetReport()
    for agent in list_agents(data_dir):
        path = agent_dir(data_dir, agent).resolve()
        with _OPEN_LOCK:
            mem = _OPEN.get(path)
        if mem is not None:
            report.removed[agent] = mem.forget(user_id)
            continue
        cfg = MemoryConfig(long_term=True, data_dir=str(data_dir))
        try:
            opened = AgentMemory(agent, cfg, embedder=None, chat=None, session_id="forget")
        except MemoryLockedError as exc:
            report.locked[agent] = str(exc)
            report.holders[agent] = exc.holder
            continue
        except MemoryStoreError as exc:
            report.failed[agent] = str(exc)
            continue
        with opened:
            report.removed[agent] = opened.forget(user_id)
    return report
