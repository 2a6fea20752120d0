"""Kill a writing process at random points, 100 times: the store always reopens, loses at most the write
in flight, and never pairs a vector with another memory's metadata."""

from __future__ import annotations

import importlib.util
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from m2hri_edge.memory.persist import Table
from m2hri_edge.memory.store import MemoryStore

WRITER = Path(__file__).with_name("kill_writer.py")
TRIALS = 100
_spec = importlib.util.spec_from_file_location("kill_writer", WRITER)
assert _spec and _spec.loader
kill_writer = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(kill_writer)


def _run_and_kill(directory: Path, seed: int, delay_s: float) -> list[list[str]]:
    proc = subprocess.Popen(
        [sys.executable, str(WRITER), str(directory), str(seed)], stdout=subprocess.PIPE, text=True, bufsize=1
    )
    assert proc.stdout is not None
    first = proc.stdout.readline()
    assert first.startswith("open"), f"writer did not start: {first!r}"
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)  # type: ignore[arg-type]
    reader.start()
    time.sleep(delay_s)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    reader.join(5)
    # a line cut by the kill (no newline) is an acknowledgement that never fully happened
    return [line.split() for line in lines if line.endswith("\n") and line.strip()]


def _state(table: Table) -> dict[str, float]:
    return {r.id: r.importance for _, r in table.live_records()}


def test_store_survives_100_random_kills(tmp_path: Path) -> None:
    rng = random.Random(1234)
    directory = tmp_path / "table"
    expected: dict[str, float] = {}
    acked_ops = 0
    for trial in range(TRIALS):
        acks = _run_and_kill(directory, seed=trial, delay_s=rng.uniform(0.0, 0.08))
        for ack in acks:
            acked_ops += 1
            if ack[0] == "A":
                for rid in ack[1:]:
                    expected[rid] = 0.5
            elif ack[0] == "D":
                expected.pop(ack[1], None)
            elif ack[0] == "U":
                expected[ack[1]] = float(ack[2])
        table = Table(directory, model_id="kill-test", dim=kill_writer.DIM, fsync=False)
        try:
            actual = _state(table)
            # never a vector paired with another memory's text
            for row, rec in table.live_records():
                np.testing.assert_array_equal(
                    table.vectors[row],
                    kill_writer.vector_for(rec.text),
                    err_msg=f"trial {trial}: {rec.id} mis-paired",
                )
            # everything acknowledged is there; only the one operation in flight may differ
            extra = set(actual) - set(expected)
            missing = set(expected) - set(actual)
            changed = {i for i in set(actual) & set(expected) if actual[i] != expected[i]}
            in_flight_batch = {i.rsplit("-", 1)[0] for i in extra}
            assert len(in_flight_batch) <= 1 and all(i.startswith(f"s{trial}-") for i in extra), (
                trial,
                extra,
            )
            assert len(missing) + len(changed) + (1 if extra else 0) <= 1, (trial, missing, changed, extra)
        finally:
            table.close()
        expected = actual  # the next writer continues from what is really on disk
    assert acked_ops > 2 * TRIALS, (
        f"only {acked_ops} acknowledged writes: the kills landed too early to test much"
    )
    # the dense indexes built from the reopened table return each memory for its own vector
    store = MemoryStore(directory, kind="episodic", model_id="kill-test", dim=kill_writer.DIM)
    for _, rec in store.table.live_records()[:200]:
        cands = store.search(kill_writer.vector_for(rec.text), None, [rec.user_id], 1)
        assert cands.dense[0][0].id == rec.id
    store.close()
