"""Writer process of the kill test: writes to a memory table until it is killed.

Usage: python kill_writer.py DIRECTORY SEED. After each operation has returned it prints one
acknowledgement line ("A id...", "D id", "U id value", "S"), so the test knows what was written before
the kill and which single operation may have been in flight. Imports only numpy and the persistence
layer, so a trial starts fast.
"""

from __future__ import annotations

import hashlib
import random
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from m2hri_edge.memory.persist import Table  # noqa: E402
from m2hri_edge.memory.records import MemoryRecord  # noqa: E402

DIM = 16


def vector_for(text: str) -> np.ndarray:
    """The one vector that belongs to ``text`` (so any mis-pairing is visible)."""
    raw = (
        np.frombuffer(hashlib.sha512(text.encode()).digest(), dtype=np.uint8)[:DIM].astype(np.float32) - 127.5
    )
    return raw / np.linalg.norm(raw)


def main() -> None:
    directory, seed = sys.argv[1], int(sys.argv[2])
    rng = random.Random(seed)
    table = Table(directory, model_id="kill-test", dim=DIM, fsync=False)
    print("open", len(table), flush=True)
    i = 0
    while True:
        live = [r.id for _, r in table.live_records()]
        roll = rng.random()
        # bounded, so a fast machine's 100 trials do not grow the table (and each reopen) without end
        if (roll < 0.7 or not live) and len(live) < 2000:
            n = rng.randint(1, 3)
            recs = [
                MemoryRecord(id=f"s{seed}-{i}-{j}", kind="episodic", user_id=f"user{rng.randint(0, 2)}",
                             text=f"memory {seed} {i} {j} " + "x" * rng.randint(0, 300))
                for j in range(n)
            ]
            table.add(recs, np.stack([vector_for(r.text) for r in recs]))
            print("A", *[r.id for r in recs], flush=True)
        elif roll < 0.82 or len(live) >= 2000 and roll < 0.9:
            rid = rng.choice(live)
            table.delete([rid])
            print("D", rid, flush=True)
        elif roll < 0.94:
            rid, value = rng.choice(live), round(rng.random(), 3)
            table.update({rid: {"importance": value}})
            print("U", rid, value, flush=True)
        else:
            table.snapshot()
            print("S", flush=True)
        i += 1


if __name__ == "__main__":
    main()
