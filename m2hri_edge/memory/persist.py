"""Crash-safe persistence of one memory table: a checksummed snapshot plus an append-only journal.

Layout of a table directory::

    snapshot.m2m   magic, header JSON, records (JSON lines), float32 vectors, SHA-256 of all before it
    journal.log    framed operations (u32 length, u32 CRC-32, payload) appended after the snapshot

Every operation carries a sequence number; the snapshot records the last one it contains, so a crash between
writing a snapshot and truncating the journal replays nothing twice. A snapshot is written to a temporary
name, fsynced and renamed, so a reader sees the old or the new one, never half of either. A vector travels in
the same journal frame (or the same snapshot) as its record, so a crash can never pair a vector with another
record's metadata. An UPDATE (the new record and its predecessor marked superseded) is one frame too, so a
crash keeps exactly one of the two recalled; a store left half-updated by the former two-frame format is
repaired when it is opened. A frame torn at the end of the journal (the write in flight when the process died)
is dropped; damage anywhere else is an error naming the file.

This module needs only numpy: it is what the crash test's writer process imports.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import struct
import threading
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from m2hri_edge.memory.records import MemoryRecord

log = logging.getLogger(__name__)

MAGIC = b"M2HRIMEM\x01\n"
FORMAT_VERSION = 1
SNAPSHOT_NAME = "snapshot.m2m"
JOURNAL_NAME = "journal.log"
_FRAME = struct.Struct("<II")  # payload length, crc32 of payload
_U64 = struct.Struct("<Q")
# fields a journal "update" may change; everything else about a memory is immutable once written
MUTABLE_FIELDS = frozenset({"last_accessed", "status", "superseded_by", "importance"})


class MemoryStoreError(RuntimeError):
    """A memory store cannot be opened or written. The message names the file and what to do."""


class CorruptStoreError(MemoryStoreError):
    """A snapshot or journal file is damaged."""


class EmbeddingMismatchError(MemoryStoreError):
    """The store was built with another embedding model or dimension than the one given now."""


def _fsync_dir(path: Path) -> None:
    # a rename is durable only once the directory entry is on disk
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _private_open(path: Path) -> Any:
    # memories are personal data: readable by their owner only
    return os.fdopen(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600), "wb")


def _encode_frame(op: dict[str, Any], vectors: np.ndarray | None) -> bytes:
    body = json.dumps(op, ensure_ascii=False, separators=(",", ":")).encode() + b"\n"
    if vectors is not None:
        body += np.ascontiguousarray(vectors, dtype="<f4").tobytes()
    return _FRAME.pack(len(body), zlib.crc32(body)) + body


@dataclass
class _Replay:
    ops: list[tuple[dict[str, Any], np.ndarray | None]] = field(default_factory=list)
    header: dict[str, Any] | None = None
    good_bytes: int = 0
    torn_tail: bool = False


def stored_model(directory: str | Path) -> tuple[str, int] | None:
    """(model_id, dim) a table directory was built with, or None when it holds nothing yet."""
    directory = Path(directory)
    snap = directory / SNAPSHOT_NAME
    if snap.exists():
        with open(snap, "rb") as fh:
            head = fh.read(len(MAGIC) + _U64.size)
            if not head.startswith(MAGIC) or len(head) < len(MAGIC) + _U64.size:
                raise CorruptStoreError(f"{snap}: not a memory snapshot (bad magic or truncated)")
            (hlen,) = _U64.unpack_from(head, len(MAGIC))
            try:
                header = json.loads(fh.read(min(hlen, 1 << 20)))
                return str(header["model_id"]), int(header["dim"])
            except (ValueError, KeyError) as exc:
                raise CorruptStoreError(f"{snap}: unreadable snapshot header: {exc}") from None
    journal = directory / JOURNAL_NAME
    if journal.exists():
        with open(journal, "rb") as fh:
            head = fh.read(_FRAME.size)
            if len(head) == _FRAME.size:
                length, crc = _FRAME.unpack(head)
                body = fh.read(length)
                if len(body) == length and zlib.crc32(body) == crc:
                    op = json.loads(body[: body.index(b"\n")])
                    if op.get("op") == "header":
                        return str(op["model_id"]), int(op["dim"])
            raise CorruptStoreError(f"{journal}: the journal header is damaged")
    return None


class Table:
    """Records and their vectors for one store kind, persisted crash-safely.

    Row ``i`` of :attr:`vectors` belongs to ``records[i]``; deleted rows are tombstoned (``None``) until
    the next snapshot drops them. All methods are thread-safe; writes are serialized.

    Args:
        directory: the table's directory (created if missing).
        model_id: embedding model the vectors come from; checked against the stored one.
        dim: embedding dimension; checked against the stored one.
        fsync: fsync the journal after every write (durable across power loss, slower).
    """

    def __init__(self, directory: str | Path, *, model_id: str, dim: int, fsync: bool = True) -> None:
        self.directory = Path(directory)
        self.model_id = model_id
        self.dim = int(dim)
        self.fsync = fsync
        self.lock = threading.RLock()
        self.records: list[MemoryRecord | None] = []
        self._vectors = np.zeros((0, self.dim), dtype=np.float32)
        self.count = 0  # rows in use, tombstones included
        self.row_of: dict[str, int] = {}
        self.seq = 0
        self.snapshot_seq = 0
        self.journal_ops = 0
        # rows 0..snapshot_count-1 came from the snapshot whose
        # SHA-256 is snapshot_digest (index caches key on it)
        self.snapshot_count = 0
        self.snapshot_digest = ""
        # bumped whenever rows are renumbered (a snapshot dropped tombstones): derived indexes rebuild
        self.generation = 0
        self._journal_fd: int | None = None
        self.directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        self._load()

    # ----------------------------------------------------------------------------------------- paths
    @property
    def snapshot_path(self) -> Path:
        return self.directory / SNAPSHOT_NAME

    @property
    def journal_path(self) -> Path:
        return self.directory / JOURNAL_NAME

    @property
    def vectors(self) -> np.ndarray:
        """The vectors of rows ``0..count-1`` (a view; do not modify)."""
        return self._vectors[: self.count]

    def __len__(self) -> int:
        return len(self.row_of)

    # ------------------------------------------------------------------------------------ open/replay
    def _reembed_command(self) -> str:
        agent = self.directory.parent
        return f"m2hri memory reembed --data-dir {agent.parent} --agent {agent.name}"

    def _check_model(self, path: Path, model_id: str, dim: int) -> None:
        if int(dim) != self.dim:
            raise EmbeddingMismatchError(
                f"{path}: vectors have dimension {dim} but the embedder {self.model_id!r} gives {self.dim}; "
                f"re-embed with `{self._reembed_command()}` or use the model the store was built with "
                f"({model_id!r})"
            )
        if model_id != self.model_id:
            raise EmbeddingMismatchError(
                f"{path}: built with embedding model {model_id!r}, but {self.model_id!r} is configured; "
                f"re-embed with `{self._reembed_command()}` or configure {model_id!r}"
            )

    def _load(self) -> None:
        for stale in (self.snapshot_path.with_suffix(".m2m.tmp"), self.journal_path.with_suffix(".log.tmp")):
            # a temporary file is only ever renamed once complete; one left behind is a crash's leftover
            stale.unlink(missing_ok=True)
        if self.snapshot_path.exists():
            self._read_snapshot()
        replay = self._read_journal()
        for op, vecs in replay.ops:
            if op["seq"] <= self.snapshot_seq:
                continue  # already in the snapshot (crash between snapshot rename and journal reset)
            self._apply(op, vecs)
            self.journal_ops += 1
        if replay.torn_tail:
            # drop the write that was in flight so later appends do not follow garbage
            with open(self.journal_path, "r+b") as fh:
                fh.truncate(replay.good_bytes)
                fh.flush()
                os.fsync(fh.fileno())
        self._closed = False
        if replay.header is not None:
            self._journal_fd = os.open(self.journal_path, os.O_WRONLY | os.O_APPEND)
        # else the journal is created by the first write, so merely opening an empty store leaves no file
        self._repair_supersessions()

    def _repair_supersessions(self) -> None:
        """Retires a fact still active although its replacement is stored.

        Older versions wrote an UPDATE as two frames; a crash between them left both recalled.
        """
        changes: dict[str, dict[str, Any]] = {}
        for rec in self.records[: self.count]:
            old = self.get(rec.supersedes) if rec is not None and rec.supersedes else None
            if rec is not None and old is not None and old.status == "active" and old.id not in changes:
                changes[old.id] = {"status": "superseded", "superseded_by": rec.id}
        if changes:
            log.warning("%s: %d memories were still active after their replacement was stored (an UPDATE "
                        "interrupted by a crash); marked superseded", self.directory, len(changes))
            self.update(changes)

    def _read_snapshot(self) -> None:
        path = self.snapshot_path
        data = path.read_bytes()
        if len(data) < len(MAGIC) + _U64.size + 32 or not data.startswith(MAGIC):
            raise CorruptStoreError(f"{path}: not a memory snapshot (bad magic or truncated)")
        body, digest = data[:-32], data[-32:]
        if hashlib.sha256(body).digest() != digest:
            raise CorruptStoreError(
                f"{path}: checksum mismatch, the snapshot is damaged; restore it from a backup or move the "
                f"directory {self.directory} away to start an empty memory"
            )
        pos = len(MAGIC)
        (hlen,) = _U64.unpack_from(body, pos)
        pos += _U64.size
        header = json.loads(body[pos : pos + hlen])
        pos += hlen
        if header.get("version") != FORMAT_VERSION:
            raise CorruptStoreError(f"{path}: snapshot format {header.get('version')!r} is not supported")
        self._check_model(path, header["model_id"], header["dim"])
        meta = body[pos : pos + header["meta_bytes"]]
        pos += header["meta_bytes"]
        n = header["count"]
        vecs = np.frombuffer(body, dtype="<f4", count=n * self.dim, offset=pos).reshape(n, self.dim)
        lines = meta.splitlines()
        if len(lines) != n:
            raise CorruptStoreError(f"{path}: {len(lines)} records for {n} vectors")
        records = [MemoryRecord.from_dict(json.loads(line)) for line in lines]
        self._vectors = np.array(vecs, dtype=np.float32)
        self.records = list(records)
        self.count = n
        self.row_of = {r.id: i for i, r in enumerate(records)}
        self.seq = self.snapshot_seq = int(header["seq"])
        self.snapshot_count = n
        self.snapshot_digest = digest.hex()

    def _read_journal(self) -> _Replay:
        out = _Replay()
        path = self.journal_path
        if not path.exists():
            return out
        data = path.read_bytes()
        pos = 0
        while pos < len(data):
            bad = ""
            if pos + _FRAME.size > len(data):
                bad = "truncated frame header"
            else:
                length, crc = _FRAME.unpack_from(data, pos)
                end = pos + _FRAME.size + length
                if end > len(data):
                    bad = "truncated frame"
                else:
                    body = data[pos + _FRAME.size : end]
                    if zlib.crc32(body) != crc:
                        bad = "CRC mismatch"
            if bad:
                if self._is_tail(data, pos):
                    out.torn_tail = True
                    break
                raise CorruptStoreError(
                    f"{path}: {bad} at byte {pos} with intact frames after it, the journal is damaged; "
                    f"move {self.directory} away to start an empty memory"
                )
            nl = body.index(b"\n")
            op = json.loads(body[:nl])
            if op.get("op") == "header":
                # before any vector is parsed: a wrong dimension must say so, not look like damage
                self._check_model(path, op["model_id"], op["dim"])
            raw = body[nl + 1 :]
            vecs = None
            if raw:
                if len(raw) % (4 * self.dim):
                    raise CorruptStoreError(f"{path}: frame at byte {pos} has a vector of the wrong size")
                vecs = np.frombuffer(raw, dtype="<f4").reshape(-1, self.dim)
            if op.get("op") == "header":
                out.header = op
            else:
                out.ops.append((op, vecs))
            pos = end
            out.good_bytes = pos
        return out

    @staticmethod
    def _is_tail(data: bytes, pos: int) -> bool:
        """True when no intact frame follows ``pos``: the damage is the one write a crash interrupted."""
        scan = pos + 1
        while scan + _FRAME.size <= len(data):
            length, crc = _FRAME.unpack_from(data, scan)
            end = scan + _FRAME.size + length
            if 0 < length and end <= len(data) and zlib.crc32(data[scan + _FRAME.size : end]) == crc:
                return False
            scan += 1
        return True

    def _reset_journal(self) -> None:
        """Replaces the journal with an empty one that names the model (atomic rename)."""
        tmp = self.journal_path.with_suffix(".log.tmp")
        header = {"op": "header", "model_id": self.model_id, "dim": self.dim, "base_seq": self.seq}
        with _private_open(tmp) as fh:
            fh.write(_encode_frame(header, None))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.journal_path)
        _fsync_dir(self.directory)
        self.journal_ops = 0

    # -------------------------------------------------------------------------------- apply and write
    def _grow(self, extra: int) -> None:
        need = self.count + extra
        if need > self._vectors.shape[0]:
            cap = max(need, 2 * self._vectors.shape[0], 64)
            grown = np.zeros((cap, self.dim), dtype=np.float32)
            grown[: self.count] = self._vectors[: self.count]
            self._vectors = grown

    def _apply(self, op: dict[str, Any], vecs: np.ndarray | None) -> None:
        kind = op["op"]
        if kind == "add":
            recs = [MemoryRecord.from_dict(r) for r in op["records"]]
            if vecs is None or vecs.shape[0] != len(recs):
                raise CorruptStoreError(
                    f"{self.journal_path}: add at seq {op['seq']} has no matching vectors"
                )
            self._grow(len(recs))
            for rec, vec in zip(recs, vecs, strict=True):
                if rec.id in self.row_of:
                    continue
                self._vectors[self.count] = vec
                self.records.append(rec)
                self.row_of[rec.id] = self.count
                self.count += 1
            # an UPDATE's new record and its predecessor's change share this frame: both or neither
            self._apply_changes(op.get("changes") or {})
        elif kind == "update":
            self._apply_changes(op["changes"])
        elif kind == "delete":
            for rid in op["ids"]:
                row = self.row_of.pop(rid, None)
                if row is not None:
                    self.records[row] = None
                    self._vectors[row] = 0.0
        else:
            raise CorruptStoreError(f"{self.journal_path}: unknown operation {kind!r} at seq {op.get('seq')}")
        self.seq = max(self.seq, int(op["seq"]))

    def _apply_changes(self, changes: dict[str, dict[str, Any]]) -> None:
        for rid, change in changes.items():
            row = self.row_of.get(rid)
            if row is not None:
                rec = self.records[row]
                assert rec is not None
                self.records[row] = rec.evolve(**{k: v for k, v in change.items() if k in MUTABLE_FIELDS})

    def _write(self, op: dict[str, Any], vecs: np.ndarray | None) -> None:
        if self._closed:
            raise MemoryStoreError(f"{self.directory}: the table is closed")
        if self._journal_fd is None:
            self._reset_journal()
            self._journal_fd = os.open(self.journal_path, os.O_WRONLY | os.O_APPEND)
        op["seq"] = self.seq + 1
        frame = _encode_frame(op, vecs)
        # one write() per frame: a killed process leaves a whole frame or a torn tail, nothing between
        os.write(self._journal_fd, frame)
        if self.fsync:
            os.fsync(self._journal_fd)
        self._apply(op, vecs)
        self.journal_ops += 1

    def add(
        self,
        records: Sequence[MemoryRecord],
        vectors: np.ndarray,
        changes: dict[str, dict[str, Any]] | None = None,
    ) -> list[int]:
        """Appends records with their vectors (one journal frame); returns their rows.

        ``changes`` (as for :meth:`update`) are applied to existing records in the same frame, so an
        UPDATE (new record + old one superseded) survives a crash whole or not at all.
        """
        if not records:
            return []
        self._check_changes(changes or {})
        vectors = np.asarray(vectors, dtype=np.float32)
        if vectors.ndim == 1 and len(records) == 1:
            vectors = vectors[None]
        if vectors.shape != (len(records), self.dim):
            raise ValueError(f"expected {len(records)} vectors of dimension {self.dim}, got {vectors.shape}")
        if not np.all(np.isfinite(vectors)):
            raise ValueError("embedding vectors contain NaN or infinity")
        with self.lock:
            dup = [r.id for r in records if r.id in self.row_of]
            if dup:
                raise ValueError(f"memory id {dup[0]!r} already exists")
            start = self.count
            op: dict[str, Any] = {"op": "add", "records": [r.to_dict() for r in records]}
            live = {rid: ch for rid, ch in (changes or {}).items() if rid in self.row_of}
            if live:
                op["changes"] = live
            self._write(op, vectors)
            return list(range(start, start + len(records)))

    @staticmethod
    def _check_changes(changes: dict[str, dict[str, Any]]) -> None:
        for rid, ch in changes.items():
            bad = set(ch) - MUTABLE_FIELDS
            if bad:
                raise ValueError(
                    f"cannot change {sorted(bad)} of memory {rid!r}; mutable: {sorted(MUTABLE_FIELDS)}"
                )

    def update(self, changes: dict[str, dict[str, Any]]) -> None:
        """Changes mutable fields (``last_accessed``, ``status``, ``superseded_by``, ``importance``)."""
        self._check_changes(changes)
        with self.lock:
            live = {rid: ch for rid, ch in changes.items() if rid in self.row_of}
            if live:
                self._write({"op": "update", "changes": live}, None)

    def delete(self, ids: Iterable[str]) -> int:
        """Tombstones records; returns how many existed."""
        with self.lock:
            live = [i for i in ids if i in self.row_of]
            if live:
                self._write({"op": "delete", "ids": live}, None)
            return len(live)

    def get(self, rid: str) -> MemoryRecord | None:
        with self.lock:
            row = self.row_of.get(rid)
            return None if row is None else self.records[row]

    def live_records(self) -> list[tuple[int, MemoryRecord]]:
        with self.lock:
            return [(i, r) for i, r in enumerate(self.records[: self.count]) if r is not None]

    # ------------------------------------------------------------------------------------- snapshot
    def snapshot(self) -> np.ndarray | None:
        """Writes all live rows to a new snapshot and empties the journal.

        Returns None when rows kept their numbers, else the old-row -> new-row map (-1 for dropped
        tombstones) that derived indexes must apply.
        """
        with self.lock:
            keep = [i for i in range(self.count) if self.records[i] is not None]
            renumbered = len(keep) != self.count
            records = [self.records[i] for i in keep]
            vecs = self._vectors[keep] if renumbered else self._vectors[: self.count]
            meta = b"".join(
                json.dumps(r.to_dict(), ensure_ascii=False, separators=(",", ":")).encode() + b"\n"
                for r in records
                if r is not None
            )
            header = json.dumps(
                {
                    "version": FORMAT_VERSION,
                    "model_id": self.model_id,
                    "dim": self.dim,
                    "seq": self.seq,
                    "count": len(records),
                    "meta_bytes": len(meta),
                }
            ).encode()
            tmp = self.snapshot_path.with_suffix(".m2m.tmp")
            digest = hashlib.sha256()
            with _private_open(tmp) as fh:
                for part in (
                    MAGIC,
                    _U64.pack(len(header)),
                    header,
                    meta,
                    np.ascontiguousarray(vecs, "<f4").data,
                ):
                    fh.write(part)
                    digest.update(part)
                fh.write(digest.digest())
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.snapshot_path)
            _fsync_dir(self.directory)
            self.snapshot_seq = self.seq
            self.snapshot_count = len(records)
            self.snapshot_digest = digest.hexdigest()
            if self._journal_fd is not None:
                os.close(self._journal_fd)
            self._reset_journal()
            self._journal_fd = os.open(self.journal_path, os.O_WRONLY | os.O_APPEND)
            if not renumbered:
                return None
            remap = np.full(self.count, -1, dtype=np.int64)
            remap[keep] = np.arange(len(keep))
            self._vectors = np.array(vecs, dtype=np.float32)
            self.records = list(records)
            self.count = len(records)
            self.row_of = {r.id: i for i, r in enumerate(records) if r is not None}
            self.generation += 1
            return remap

    def close(self) -> None:
        with self.lock:
            self._closed = True
            if self._journal_fd is not None:
                os.close(self._journal_fd)
                self._journal_fd = None
