"""One memory store (semantic or episodic) of one agent: a persisted table plus per-user indexes.

Each user scope has its own dense index and BM25 index over that user's active memories only, so a
search can never return another user's memory, whatever the index type, and forgetting a user drops
whole indexes. The table (see :mod:`m2hri_edge.memory.persist`) is the source of truth; indexes are
rebuilt from it on open.
"""

from __future__ import annotations

import hashlib
import json
import os
from array import array
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from m2hri_edge.memory.index import IndexParams, VectorIndex
from m2hri_edge.memory.lexical import BM25
from m2hri_edge.memory.persist import Table
from m2hri_edge.memory.records import Kind, MemoryRecord


@dataclass
class _Scope:
    """The indexes of one user's active memories. ``rows[local_id]`` is the table row (-1: dropped)."""

    dense: VectorIndex
    lexical: BM25 = field(default_factory=BM25)
    rows: array[int] = field(default_factory=lambda: array("q"))
    inactive: int = 0

    def __len__(self) -> int:
        return len(self.rows)


@dataclass(frozen=True)
class Candidates:
    """Raw search results of one store: records with their similarity / BM25 score, best first.

    Records, not row numbers: a snapshot may renumber rows as soon as the store's lock is released.
    """

    dense: list[tuple[MemoryRecord, float]]
    lexical: list[tuple[MemoryRecord, float]]


class MemoryStore:
    """A semantic or episodic store.

    Args:
        directory: where its table lives.
        kind: "semantic" or "episodic".
        model_id: embedding model id (checked against the stored one).
        dim: embedding dimension.
        index: how dense indexes are built.
        fsync: fsync every journal write.
        snapshot_every: journal operations after which a snapshot is written.
    """

    def __init__(
        self,
        directory: str | Path,
        *,
        kind: Kind,
        model_id: str,
        dim: int,
        index: IndexParams | None = None,
        fsync: bool = True,
        snapshot_every: int = 2000,
    ) -> None:
        self.kind = kind
        self.index_params = index or IndexParams()
        self.snapshot_every = snapshot_every
        self.table = Table(directory, model_id=model_id, dim=dim, fsync=fsync)
        self.lock = self.table.lock
        self.scopes: dict[str, _Scope] = {}
        self.hashes: dict[str, str] = {}  # content hash -> id of the active memory holding it
        self._rebuild()

    # ------------------------------------------------------------------------------------- indexes
    def _rebuild(self, only_user: str | None = None) -> None:
        with self.lock:
            by_user: dict[str, list[int]] = {}
            for row, rec in self.table.live_records():
                if rec.status == "active" and (only_user is None or rec.user_id == only_user):
                    by_user.setdefault(rec.user_id, []).append(row)
            if only_user is None:
                self.scopes.clear()
                self.hashes.clear()
            else:
                self.scopes.pop(only_user, None)
            for user, rows in by_user.items():
                cached = self._load_index_cache(user, rows) if only_user is None else 0
                self._index_rows(user, rows, dense_from=cached)

    def _index_rows(self, user: str, rows: Sequence[int], *, dense_from: int = 0) -> None:
        scope = self.scopes.get(user)
        if scope is None:
            scope = self.scopes[user] = _Scope(VectorIndex(self.table.dim, self.index_params))
        recs = [self.table.records[r] for r in rows]
        if dense_from < len(rows):
            scope.dense.add(self.table.vectors[np.asarray(rows[dense_from:], dtype=np.int64)])
        scope.lexical.add([r.index_text for r in recs if r is not None])
        scope.rows.extend(rows)
        for r in recs:
            if r is not None:
                self.hashes[r.hash] = r.id

    def _deactivate(self, rec: MemoryRecord) -> None:
        scope = self.scopes.get(rec.user_id)
        if scope is not None:
            scope.inactive += 1
        self.hashes.pop(rec.hash, None)

    def _apply_remap(self, remap: np.ndarray | None) -> None:
        if remap is None:
            return
        for user in list(self.scopes):
            scope = self.scopes[user]
            old = np.frombuffer(scope.rows, dtype=np.int64) if len(scope.rows) else np.zeros(0, np.int64)
            valid = old >= 0
            new = np.full(old.shape, -1, dtype=np.int64)
            new[valid] = remap[old[valid]]
            scope.rows = array("q", new.tolist())  # type: ignore[call-overload]  # stubs: tolist() is int
            if not np.any(new >= 0):
                del self.scopes[user]

    def _maybe_rebuild_scope(self, user: str) -> None:
        scope = self.scopes.get(user)
        # search over-fetches by the number of inactive entries; rebuild before that gets wasteful
        if scope is not None and scope.inactive > max(64, len(scope) // 4):
            self._rebuild(only_user=user)

    # -------------------------------------------------------------------------------------- writes
    def add(self, records: Sequence[MemoryRecord], vectors: np.ndarray) -> None:
        """Stores records with their vectors (journal first, then the indexes)."""
        if not records:
            return
        for r in records:
            if r.kind != self.kind:
                raise ValueError(f"a {r.kind} memory cannot go into the {self.kind} store")
        with self.lock:
            rows = self.table.add(records, vectors)
            by_user: dict[str, list[int]] = {}
            for row, rec in zip(rows, records, strict=True):
                if rec.status == "active":
                    by_user.setdefault(rec.user_id, []).append(row)
            for user, urows in by_user.items():
                self._index_rows(user, urows)
            self._maybe_snapshot()

    def supersede(self, old_id: str, new: MemoryRecord, vector: np.ndarray) -> None:
        """UPDATE: stores ``new`` and keeps the old record as history, no longer recalled."""
        with self.lock:
            old = self.table.get(old_id)
            if old is None:
                raise KeyError(f"no memory {old_id!r} in the {self.kind} store")
            rec = new.evolve(supersedes=old_id)
            if rec.kind != self.kind:
                raise ValueError(f"a {rec.kind} memory cannot go into the {self.kind} store")
            # one journal frame: a crash keeps the old fact or its replacement recalled, never both
            rows = self.table.add(
                [rec],
                vector.reshape(1, -1),
                changes={old_id: {"status": "superseded", "superseded_by": new.id}},
            )
            if rec.status == "active":
                self._index_rows(rec.user_id, rows)
            self._deactivate(old)
            self._maybe_rebuild_scope(old.user_id)
            self._maybe_snapshot()

    def delete(self, ids: Iterable[str]) -> int:
        """DELETE: removes memories (dropped from disk at the next snapshot)."""
        with self.lock:
            recs = [r for r in (self.table.get(i) for i in ids) if r is not None]
            n = self.table.delete([r.id for r in recs])
            for r in recs:
                if r.status == "active":
                    self._deactivate(r)
            for user in {r.user_id for r in recs}:
                self._maybe_rebuild_scope(user)
            self._maybe_snapshot()
            return n

    def touch(self, ids: Sequence[str], when: float) -> None:
        """Marks memories as recalled at ``when``."""
        if ids:
            self.table.update({i: {"last_accessed": when} for i in ids})
            with self.lock:
                self._maybe_snapshot()

    def forget(self, user_id: str) -> int:
        """Removes every memory about ``user_id``, history included, from the indexes and from disk."""
        with self.lock:
            ids = [r.id for _, r in self.table.live_records() if r.user_id == user_id]
            if ids:
                self.table.delete(ids)
            self.scopes.pop(user_id, None)
            gone = set(ids)
            self.hashes = {h: i for h, i in self.hashes.items() if i not in gone}
            if ids or self.table.journal_ops:
                # a snapshot drops the tombstones and resets the journal: no byte of the user's text remains
                self._snapshot()
            return len(ids)

    def _maybe_snapshot(self) -> None:
        ops = self.table.journal_ops
        # a large store rewrites its snapshot only after a tenth of it has changed
        if ops >= self.snapshot_every and ops * 10 >= len(self.table):
            self._snapshot()

    def _snapshot(self) -> None:
        self._apply_remap(self.table.snapshot())
        self._save_index_cache()

    def snapshot(self) -> None:
        """Writes a snapshot now (e.g. on close, so the next open replays nothing)."""
        with self.lock:
            self._snapshot()

    # ---------------------------------------------------------------------------------- index cache
    # Rebuilding an HNSW index of 10^6 entries takes many minutes, so large indexes are saved beside the
    # snapshot. A cache is used only when it names the current snapshot's SHA-256 and lists exactly the
    # rows a rebuild would index, so it cannot pair a vector with another memory; anything else rebuilds.
    @property
    def _cache_dir(self) -> Path:
        return self.table.directory / "index-cache"

    @staticmethod
    def _cache_key(user: str) -> str:
        return hashlib.sha256(user.encode()).hexdigest()[:24]

    def _save_index_cache(self) -> None:
        keep: set[str] = set()
        digest = self.table.snapshot_digest
        for user, scope in self.scopes.items():
            rows = np.frombuffer(scope.rows, dtype=np.int64) if len(scope.rows) else None
            if rows is None or scope.dense.kind == "flat" or scope.inactive or rows.min() < 0:
                continue
            self._cache_dir.mkdir(mode=0o700, exist_ok=True)
            key = self._cache_key(user)
            scope.dense.save(self._cache_dir / f"{key}.faiss")
            np.save(self._cache_dir / f"{key}.rows.npy", rows)
            meta = self._cache_dir / f"{key}.json"
            tmp = meta.with_suffix(".json.tmp")
            tmp.write_text(json.dumps({"snapshot_sha256": digest, "entries": int(rows.shape[0])}))
            os.replace(tmp, meta)  # written last: a cache without it is ignored
            keep.update({f"{key}.faiss", f"{key}.rows.npy", f"{key}.json"})
        if self._cache_dir.is_dir():
            for f in self._cache_dir.iterdir():
                if f.name not in keep:
                    f.unlink(missing_ok=True)

    def _load_index_cache(self, user: str, rows: Sequence[int]) -> int:
        """Loads the user's cached dense index if it is valid; returns how many of ``rows`` it covers."""
        key = self._cache_key(user)
        meta_path = self._cache_dir / f"{key}.json"
        if not self.table.snapshot_digest or not meta_path.is_file():
            return 0
        try:
            meta = json.loads(meta_path.read_text())
            if meta.get("snapshot_sha256") != self.table.snapshot_digest:
                return 0
            cached_rows = np.load(self._cache_dir / f"{key}.rows.npy")
            n = int(cached_rows.shape[0])
            if n > len(rows) or not np.array_equal(cached_rows, np.asarray(rows[:n], dtype=np.int64)):
                return 0
            dense = VectorIndex.load(self._cache_dir / f"{key}.faiss", self.table.dim, self.index_params)
            if len(dense) != n:
                return 0
        except (OSError, ValueError, RuntimeError):
            return 0  # a damaged cache is only a slower open
        self.scopes[user] = _Scope(dense)
        return n

    def close(self) -> None:
        self.table.close()

    # -------------------------------------------------------------------------------------- reads
    def __len__(self) -> int:
        return len(self.table)

    def record(self, row: int) -> MemoryRecord | None:
        return self.table.records[row] if 0 <= row < self.table.count else None

    def find_hash(self, hash_: str) -> str | None:
        """Id of an active memory with exactly this content hash."""
        return self.hashes.get(hash_)

    def search(
        self, query_vec: np.ndarray | None, query_text: str | None, users: Sequence[str], n: int
    ) -> Candidates:
        """Up to ``n`` active candidates per signal from the given user scopes."""
        dense: list[tuple[MemoryRecord, float]] = []
        lexical: list[tuple[MemoryRecord, float]] = []
        with self.lock:
            for user in users:
                scope = self.scopes.get(user)
                if scope is None or not len(scope):
                    continue
                fetch = n + scope.inactive
                if query_vec is not None:
                    sims, ids = scope.dense.search(query_vec, fetch)
                    dense.extend(self._resolve(scope, ids, sims, user))
                if query_text:
                    scores, ids = scope.lexical.search(query_text, fetch)
                    lexical.extend(self._resolve(scope, ids, scores, user))
        dense.sort(key=lambda x: -x[1])
        lexical.sort(key=lambda x: -x[1])
        return Candidates(dense[:n], lexical[:n])

    def _resolve(
        self, scope: _Scope, local: np.ndarray, scores: np.ndarray, user: str
    ) -> list[tuple[MemoryRecord, float]]:
        out = []
        for lid, score in zip(local.tolist(), scores.tolist(), strict=True):
            row = scope.rows[lid]
            rec = self.table.records[row] if row >= 0 else None
            # the user check is redundant by construction; it stays as the last line of defence
            if rec is not None and rec.status == "active" and rec.user_id == user:
                out.append((rec, float(score)))
        return out

    def records(self, user_id: str | None = None, *, include_history: bool = False) -> list[MemoryRecord]:
        """All memories (of one user), oldest first."""
        return [
            r
            for _, r in self.table.live_records()
            if (user_id is None or r.user_id == user_id) and (include_history or r.status == "active")
        ]

    def stats(self) -> dict[str, Any]:
        with self.lock:
            return {
                "kind": self.kind,
                "records": len(self.table),
                "active": sum(len(s) - s.inactive for s in self.scopes.values()),
                "users": sorted(self.scopes),
                "index": sorted({s.dense.kind for s in self.scopes.values()}),
                "journal_ops": self.table.journal_ops,
            }
