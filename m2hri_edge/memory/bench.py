"""``m2hri memory bench``: retrieval latency, recall and ingest throughput of one store, with ChromaDB beside it.

The corpus is synthetic so large sizes need no embedding time: unit vectors drawn around 2,000 random
cluster centres (like sentence embeddings, they are not uniform on the sphere) and short texts of
Zipf-distributed words for BM25. Every entry belongs to one user (the worst case for a scoped search).
Queries are noisy copies of stored vectors with a few of their words. Latency is one query at a time
through :meth:`MemoryStore.search` plus fusion (what recall does after embedding the query); recall@10
compares the dense index's top 10 with exact search. ChromaDB runs in its own Python (``--chroma-python``)
on the same vectors and queries, with the vectors passed in (no embedding function).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np

from m2hri_edge.memory.index import IndexParams
from m2hri_edge.memory.records import MemoryRecord
from m2hri_edge.memory.retrieval import RankWeights, fuse
from m2hri_edge.memory.store import MemoryStore

_USER = "bench-user"


def synthetic_corpus(n: int, dim: int, *, seed: int = 0) -> tuple[np.ndarray, list[str]]:
    """``n`` clustered unit vectors and ``n`` short texts."""
    rng = np.random.default_rng(seed)
    centres = rng.standard_normal((2000, dim)).astype(np.float32)
    vecs = centres[rng.integers(0, 2000, n)] + 0.6 * rng.standard_normal((n, dim)).astype(np.float32)
    vecs /= np.linalg.norm(vecs, axis=1, keepdims=True)
    vocab = np.array([f"w{i}" for i in range(20_000)])
    ranks = np.minimum(rng.zipf(1.3, size=(n, 10)), 20_000) - 1
    texts = [" ".join(vocab[r]) for r in ranks]
    return vecs, texts


def _queries(vecs: np.ndarray, texts: list[str], q: int, seed: int = 1) -> tuple[np.ndarray, list[str]]:
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, vecs.shape[0], q)
    # noise of norm ~0.5 around a stored unit vector: a paraphrase, not the same sentence
    qv = vecs[pick] + 0.5 * rng.standard_normal((q, vecs.shape[1])).astype(np.float32) / np.sqrt(vecs.shape[1])
    qv /= np.linalg.norm(qv, axis=1, keepdims=True)
    qt = [" ".join(texts[i].split()[:3]) for i in pick]
    return qv.astype(np.float32), qt


def _exact_top(vecs: np.ndarray, qv: np.ndarray, k: int) -> np.ndarray:
    out = np.zeros((qv.shape[0], k), dtype=np.int64)
    for start in range(0, qv.shape[0], 64):
        sims = qv[start : start + 64] @ vecs.T
        top = np.argpartition(-sims, k - 1, axis=1)[:, :k]
        out[start : start + 64] = np.take_along_axis(top, np.argsort(-np.take_along_axis(sims, top, 1), 1), 1)
    return out


def _pct(values: list[float], p: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(p * len(values)))] if values else 0.0


def bench_store(n: int, *, queries: int, dim: int, index: str, workdir: Path, batch: int = 1000) -> dict[str, Any]:
    """Figures for one store size (entries are added ``batch`` at a time, one journal write each)."""
    vecs, texts = synthetic_corpus(n, dim)
    qv, qt = _queries(vecs, texts, queries)
    directory = workdir / f"store-{n}"
    store = MemoryStore(directory, kind="episodic", model_id="bench", dim=dim,
                        index=IndexParams(kind=index), fsync=True, snapshot_every=10**9)  # type: ignore[arg-type]
    now = time.time()
    t0 = time.perf_counter()
    for start in range(0, n, batch):
        recs = [MemoryRecord(id=f"m{i}", kind="episodic", user_id=_USER, text=texts[i], created_at=now)
                for i in range(start, min(n, start + batch))]
        store.add(recs, vecs[start : start + len(recs)])
    ingest_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    store.snapshot()
    snapshot_s = time.perf_counter() - t0
    kind = store.scopes[_USER].dense.kind
    weights = RankWeights()
    dense_ms: list[float] = []
    hybrid_ms: list[float] = []
    found: list[np.ndarray] = []
    for i in range(queries):
        t = time.perf_counter()
        cands = store.search(qv[i], None, [_USER], 50)
        fuse([cands], k=10, weights=weights, mode="dense", now=now)
        dense_ms.append((time.perf_counter() - t) * 1000)
        found.append(np.array([int(rec.id[1:]) for rec, _ in cands.dense[:10]]))
        t = time.perf_counter()
        cands = store.search(qv[i], qt[i], [_USER], 50)
        fuse([cands], k=10, weights=weights, mode="hybrid", now=now)
        hybrid_ms.append((time.perf_counter() - t) * 1000)
    exact = _exact_top(vecs, qv, 10)
    recall = float(np.mean([len(set(f.tolist()) & set(e.tolist())) / 10 for f, e in zip(found, exact, strict=True)]))
    store.close()
    t0 = time.perf_counter()
    reopened = MemoryStore(directory, kind="episodic", model_id="bench", dim=dim, index=IndexParams(kind=index))  # type: ignore[arg-type]
    reopen_s = time.perf_counter() - t0
    assert len(reopened) == n, f"reopened store has {len(reopened)} of {n} entries"
    reopened.close()
    size_mb = sum(f.stat().st_size for f in directory.iterdir()) / 1e6
    np.save(workdir / f"vecs-{n}.npy", vecs)
    np.save(workdir / f"queries-{n}.npy", qv)
    np.save(workdir / f"exact-{n}.npy", exact)
    return {
        "entries": n,
        "batch": batch,
        "index": kind,
        "ingest_per_s": round(n / ingest_s),
        "snapshot_s": round(snapshot_s, 2),
        "reopen_s": round(reopen_s, 2),
        "disk_mb": round(size_mb, 1),
        "dense_ms": {"p50": round(_pct(dense_ms, 0.5), 3), "p95": round(_pct(dense_ms, 0.95), 3)},
        "hybrid_ms": {"p50": round(_pct(hybrid_ms, 0.5), 3), "p95": round(_pct(hybrid_ms, 0.95), 3)},
        "dense_recall_at_10": round(recall, 4),
    }


_CHROMA = textwrap.dedent(
    """
    import json, sys, time, tempfile
    import numpy as np
    import chromadb
    vecs = np.load(sys.argv[1]); qv = np.load(sys.argv[2]); exact = np.load(sys.argv[3])
    client = chromadb.PersistentClient(path=tempfile.mkdtemp(prefix="chroma-bench-"))
    col = client.create_collection("bench", metadata={"hnsw:space": "ip"})
    t0 = time.perf_counter()
    step = 5000
    for s in range(0, len(vecs), step):
        col.add(ids=[str(i) for i in range(s, min(len(vecs), s + step))], embeddings=vecs[s:s + step].tolist(),
                metadatas=[{"user_id": "bench-user"}] * len(vecs[s:s + step]))
    add_s = time.perf_counter() - t0
    out = {"ingest_per_s": round(len(vecs) / add_s), "version": chromadb.__version__}
    # scoped as recall is (a metadata filter on the user), and unscoped (the index alone)
    for name, where in (("scoped", {"user_id": "bench-user"}), ("unscoped", None)):
        lat = []; rec = []
        for i in range(len(qv)):
            t = time.perf_counter()
            res = col.query(query_embeddings=[qv[i].tolist()], n_results=10, where=where)
            lat.append((time.perf_counter() - t) * 1000)
            got = {int(x) for x in res["ids"][0]}
            rec.append(len(got & set(exact[i].tolist())) / 10)
        lat.sort()
        out[name] = {"p50": round(lat[len(lat) // 2], 3), "p95": round(lat[min(len(lat) - 1, int(0.95 * len(lat)))], 3),
                     "recall_at_10": round(float(np.mean(rec)), 4)}
    print(json.dumps(out))
    """
)


def bench_chroma(python: str, workdir: Path, n: int) -> dict[str, Any]:
    """ChromaDB on the vectors and queries :func:`bench_store` saved for size ``n``."""
    script = workdir / "chroma_bench.py"
    script.write_text(_CHROMA, encoding="utf-8")
    env = dict(os.environ, ANONYMIZED_TELEMETRY="False")
    out = subprocess.run(
        [python, str(script), str(workdir / f"vecs-{n}.npy"), str(workdir / f"queries-{n}.npy"),
         str(workdir / f"exact-{n}.npy")],
        capture_output=True, text=True, env=env, check=False,
    )
    if out.returncode:
        return {"error": out.stderr.strip().splitlines()[-1] if out.stderr.strip() else f"exit {out.returncode}"}
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_bench(sizes: list[int], *, queries: int = 200, dim: int = 384, index: str = "auto",
              chroma_python: str | None = None, chroma_max: int = 100_000, batch: int = 1000) -> dict[str, Any]:
    """Figures for each size (and ChromaDB's up to ``chroma_max``, when a Python with chromadb is given)."""
    results = []
    with tempfile.TemporaryDirectory(prefix="m2hri-membench-") as tmp:
        work = Path(tmp)
        for n in sizes:
            row = bench_store(n, queries=queries, dim=dim, index=index, workdir=work, batch=batch)
            if chroma_python and n <= chroma_max:
                row["chromadb"] = bench_chroma(chroma_python, work, n)
            print(json.dumps(row), file=sys.stderr, flush=True)
            results.append(row)
            for f in work.glob(f"*-{n}.npy"):
                f.unlink()
    return {"queries": queries, "dim": dim, "index": index, "cpu_count": os.cpu_count(), "sizes": results}
