"""An UPDATE survives a crash at any byte whole or not at all: exactly one of the two facts stays recalled."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from m2hri_edge.memory.persist import JOURNAL_NAME
from m2hri_edge.memory.records import MemoryRecord
from m2hri_edge.memory.store import MemoryStore

DIM = 8


def _rec(rid: str, text: str) -> MemoryRecord:
    return MemoryRecord(id=rid, kind="semantic", user_id="alice", text=text, created_at=1000.0)


def _vec(seed: int) -> np.ndarray:
    v = np.random.default_rng(seed).standard_normal(DIM).astype(np.float32)
    return v / np.linalg.norm(v)


def _open(path: Path) -> MemoryStore:
    return MemoryStore(path, kind="semantic", model_id="m", dim=DIM, fsync=False)


def _active_ids(store: MemoryStore) -> set[str]:
    return {r.id for r in store.records("alice")}


def _recalled_ids(store: MemoryStore) -> set[str]:
    found = store.search(_vec(1), "likes", ["alice"], n=10)
    return {r.id for r, _ in found.dense} | {r.id for r, _ in found.lexical}


def test_a_crash_anywhere_in_an_update_leaves_exactly_one_fact_active(tmp_path: Path) -> None:
    src = tmp_path / "src"
    store = _open(src)
    store.add([_rec("old", "alice likes tea")], _vec(1)[None])
    before = (src / JOURNAL_NAME).stat().st_size
    store.supersede("old", _rec("new", "alice likes coffee"), _vec(2))
    store.close()
    journal = (src / JOURNAL_NAME).read_bytes()
    assert len(journal) > before
    outcomes = set()
    # every length the journal could have had when the process died during the UPDATE
    for cut in range(before, len(journal) + 1):
        crashed = tmp_path / f"cut{cut}"
        crashed.mkdir()
        (crashed / JOURNAL_NAME).write_bytes(journal[:cut])
        reopened = _open(crashed)
        active = _active_ids(reopened)
        assert len(active) == 1, f"journal cut at byte {cut} of {len(journal)}: active {sorted(active)}"
        assert _recalled_ids(reopened) == active
        outcomes.add(active.pop())
        reopened.close()
    assert outcomes == {"old", "new"}


def test_a_store_left_half_updated_by_the_two_frame_format_is_repaired_on_reopen(tmp_path: Path) -> None:
    store = _open(tmp_path)
    store.add([_rec("old", "alice likes tea")], _vec(1)[None])
    # what the former two-frame UPDATE left when it died after its first frame
    store.table.add([_rec("new", "alice likes coffee").evolve(supersedes="old")], _vec(2)[None])
    store.close()
    reopened = _open(tmp_path)
    assert _active_ids(reopened) == {"new"}
    assert _recalled_ids(reopened) == {"new"}
    old = reopened.table.get("old")
    assert old is not None and old.status == "superseded" and old.superseded_by == "new"
    reopened.close()
    # the repair was written down: a second reopen agrees without repairing again
    again = _open(tmp_path)
    assert _active_ids(again) == {"new"}
    again.close()


def test_an_update_of_a_missing_memory_writes_nothing(tmp_path: Path) -> None:
    store = _open(tmp_path)
    store.add([_rec("old", "alice likes tea")], _vec(1)[None])
    ops = store.table.journal_ops
    with pytest.raises(KeyError):
        store.supersede("nope", _rec("new", "alice likes coffee"), _vec(2))
    assert store.table.journal_ops == ops and _active_ids(store) == {"old"}
    store.close()
