"""The crash-safe table: reopen after every kind of ending, and clear errors for every kind of damage."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from m2hri_edge.memory.persist import (
    JOURNAL_NAME,
    SNAPSHOT_NAME,
    CorruptStoreError,
    EmbeddingMismatchError,
    Table,
    stored_model,
)
from m2hri_edge.memory.records import MemoryRecord

DIM = 8


def _rec(i: int, user: str = "alice") -> MemoryRecord:
    return MemoryRecord(
        id=f"m{i}", kind="semantic", user_id=user, text=f"fact number {i}", created_at=1000.0 + i
    )


def _vec(i: int) -> np.ndarray:
    v = np.random.default_rng(i).standard_normal(DIM).astype(np.float32)
    return v / np.linalg.norm(v)


def _fill(table: Table, n: int, start: int = 0) -> None:
    for i in range(start, start + n):
        table.add([_rec(i)], _vec(i)[None])


def _check_pairing(table: Table) -> None:
    for row, rec in table.live_records():
        i = int(rec.id[1:])
        np.testing.assert_array_equal(table.vectors[row], _vec(i), err_msg=f"row {row} holds another vector")
        assert rec.text == f"fact number {i}"


def test_reopens_from_journal_alone_without_close(tmp_path: Path) -> None:
    t = Table(tmp_path, model_id="m", dim=DIM)
    _fill(t, 5)
    # no close(): the process could have died here
    t2 = Table(tmp_path, model_id="m", dim=DIM)
    assert len(t2) == 5
    _check_pairing(t2)


def test_snapshot_plus_journal_updates_and_deletes(tmp_path: Path) -> None:
    t = Table(tmp_path, model_id="m", dim=DIM)
    _fill(t, 6)
    t.delete(["m1"])
    remap = t.snapshot()
    assert remap is not None and remap[1] == -1 and remap[2] == 1
    _fill(t, 3, start=6)
    t.update({"m4": {"importance": 0.9, "last_accessed": 5.0}})
    t.delete(["m7"])
    t.close()
    t2 = Table(tmp_path, model_id="m", dim=DIM)
    assert sorted(r.id for _, r in t2.live_records()) == ["m0", "m2", "m3", "m4", "m5", "m6", "m8"]
    assert t2.get("m4").importance == 0.9 and t2.get("m4").last_accessed == 5.0
    _check_pairing(t2)


def test_immutable_fields_cannot_be_updated(tmp_path: Path) -> None:
    t = Table(tmp_path, model_id="m", dim=DIM)
    _fill(t, 1)
    with pytest.raises(ValueError, match="cannot change \\['text'\\]"):
        t.update({"m0": {"text": "rewritten"}})


def test_rejects_duplicate_ids_nan_and_wrong_shapes(tmp_path: Path) -> None:
    t = Table(tmp_path, model_id="m", dim=DIM)
    _fill(t, 1)
    with pytest.raises(ValueError, match="already exists"):
        t.add([_rec(0)], _vec(0)[None])
    with pytest.raises(ValueError, match="NaN"):
        t.add([_rec(1)], np.full((1, DIM), np.nan, np.float32))
    with pytest.raises(ValueError, match="dimension 8"):
        t.add([_rec(1)], np.zeros((1, 4), np.float32))


def test_torn_journal_tail_is_dropped_and_truncated(tmp_path: Path) -> None:
    t = Table(tmp_path, model_id="m", dim=DIM)
    _fill(t, 4)
    t.close()
    journal = tmp_path / JOURNAL_NAME
    data = journal.read_bytes()
    journal.write_bytes(data[:-7])  # the last frame was being written when the process died
    t2 = Table(tmp_path, model_id="m", dim=DIM)
    assert len(t2) == 3
    _check_pairing(t2)
    _fill(t2, 1, start=10)
    t2.close()
    assert len(Table(tmp_path, model_id="m", dim=DIM)) == 4


def test_damage_inside_the_journal_names_the_file(tmp_path: Path) -> None:
    t = Table(tmp_path, model_id="m", dim=DIM)
    _fill(t, 4)
    t.close()
    journal = tmp_path / JOURNAL_NAME
    data = bytearray(journal.read_bytes())
    data[len(data) // 2] ^= 0xFF  # a flipped byte with intact frames after it is not a torn write
    journal.write_bytes(bytes(data))
    with pytest.raises(CorruptStoreError, match=str(journal)):
        Table(tmp_path, model_id="m", dim=DIM)


def test_corrupt_snapshot_names_the_file(tmp_path: Path) -> None:
    t = Table(tmp_path, model_id="m", dim=DIM)
    _fill(t, 3)
    t.snapshot()
    t.close()
    snap = tmp_path / SNAPSHOT_NAME
    data = bytearray(snap.read_bytes())
    data[-40] ^= 0x01
    snap.write_bytes(bytes(data))
    with pytest.raises(CorruptStoreError, match=f"{snap}: checksum mismatch"):
        Table(tmp_path, model_id="m", dim=DIM)
    snap.write_bytes(b"garbage")
    with pytest.raises(CorruptStoreError, match="not a memory snapshot"):
        Table(tmp_path, model_id="m", dim=DIM)


@pytest.mark.parametrize("snapshot", [False, True])
def test_other_model_or_dimension_is_refused_with_the_reembed_command(tmp_path: Path, snapshot: bool) -> None:
    t = Table(tmp_path / "a" / "semantic", model_id="all-MiniLM-L6-v2", dim=DIM)
    _fill(t, 2)
    if snapshot:
        t.snapshot()
    t.close()
    where = SNAPSHOT_NAME if snapshot else JOURNAL_NAME
    with pytest.raises(
        EmbeddingMismatchError, match=f"{where}.*built with embedding model 'all-MiniLM-L6-v2'.*reembed"
    ):
        Table(tmp_path / "a" / "semantic", model_id="other-model", dim=DIM)
    with pytest.raises(EmbeddingMismatchError, match="dimension 8 .*gives 16"):
        Table(tmp_path / "a" / "semantic", model_id="all-MiniLM-L6-v2", dim=16)
    assert stored_model(tmp_path / "a" / "semantic") == ("all-MiniLM-L6-v2", DIM)


def test_crash_between_snapshot_rename_and_journal_reset_replays_nothing_twice(tmp_path: Path) -> None:
    t = Table(tmp_path, model_id="m", dim=DIM)
    _fill(t, 3)
    t.update({"m0": {"importance": 0.1}})
    old_journal = (tmp_path / JOURNAL_NAME).read_bytes()
    t.snapshot()
    t.close()
    # put the pre-snapshot journal back, as if the process died before it was replaced
    (tmp_path / JOURNAL_NAME).write_bytes(old_journal)
    t2 = Table(tmp_path, model_id="m", dim=DIM)
    assert len(t2) == 3 and t2.journal_ops == 0
    _check_pairing(t2)


def test_opening_an_empty_store_writes_nothing(tmp_path: Path) -> None:
    Table(tmp_path / "x", model_id="m", dim=DIM).close()
    assert list((tmp_path / "x").iterdir()) == []
    assert stored_model(tmp_path / "x") is None


def test_stale_temporary_files_are_removed(tmp_path: Path) -> None:
    t = Table(tmp_path, model_id="m", dim=DIM)
    _fill(t, 2)
    t.snapshot()
    t.close()
    shutil.copy(tmp_path / SNAPSHOT_NAME, tmp_path / (SNAPSHOT_NAME + ".tmp"))
    t2 = Table(tmp_path, model_id="m", dim=DIM)
    assert len(t2) == 2 and not (tmp_path / (SNAPSHOT_NAME + ".tmp")).exists()


def test_files_are_private(tmp_path: Path) -> None:
    t = Table(tmp_path / "t", model_id="m", dim=DIM)
    _fill(t, 1)
    t.snapshot()
    for f in (tmp_path / "t").iterdir():
        assert f.stat().st_mode & 0o077 == 0, f"{f} is readable by others"
