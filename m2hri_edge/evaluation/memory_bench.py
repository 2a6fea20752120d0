"""``m2hri memory bench``: retrieval latency, recall and ingest throughput of one store, with
ChromaDB beside it.

The corpus is synthetic so large sizes need no embedding time: unit vectors drawn around 2,000 random
cluster centres (like sentence embeddings, they are not uniform on the sphere) and short texts of
Zipf-distributed words for BM25. Every entry belongs to one user (the worst case for a scoped search).
Queries are noisy copies of stored vectors with a few of their words. Latency is one query at a time
through :meth:`MemoryStore.search` plus fusion (what recall does after embedding the query); recall@10
compares the dense index's top 10 with exact search. ChromaDB (``--backend chroma|both``) runs in a process of
its own (this Python when it has chromadb, else ``--chroma-python``) on the same vectors and queries, with the
vectors passed in and no embedding function, so it never loads or downloads a model.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from m2hri_edge.memory.index import IndexKind, IndexParams, faiss_module
from m2hri_edge.memory.records import MemoryRecord
from m2hri_edge.memory.retrieval import RankWeights, fuse
from m2hri_edge.memory.store import MemoryStore

_USER = "bench-user"
_WEIGHTS = RankWeights()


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
    qv = vecs[pick] + 0.5 * rng.standard_normal((q, vecs.shape[1])).astype(np.float32) / np.sqrt(
        vecs.shape[1]
    )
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


def _recall_at_10(found: Sequence[np.ndarray], exact: np.ndarray) -> float:
    return float(
        np.mean([len(set(f.tolist()) & set(e.tolist())) / 10 for f, e in zip(found, exact, strict=True)])
    )


def _dense_query(store: MemoryStore, q: np.ndarray, now: float) -> tuple[float, np.ndarray]:
    """One dense search + fusion: (milliseconds, the top-10 entry numbers)."""
    t = time.perf_counter()
    cands = store.search(q, None, [_USER], 50)
    fuse([cands], k=10, weights=_WEIGHTS, mode="dense", now=now)
    ms = (time.perf_counter() - t) * 1000
    return ms, np.array([int(rec.id[1:]) for rec, _ in cands.dense[:10]])


def _ingest(store: MemoryStore, vecs: np.ndarray, texts: list[str], batch: int, now: float) -> None:
    n = len(texts)
    for start in range(0, n, batch):
        recs = [MemoryRecord(id=f"m{i}", kind="episodic", user_id=_USER, text=texts[i], created_at=now)
                for i in range(start, min(n, start + batch))]
        store.add(recs, vecs[start : start + len(recs)])


def _p50_p95(ms: list[float]) -> dict[str, float]:
    return {"p50": round(_pct(ms, 0.5), 3), "p95": round(_pct(ms, 0.95), 3)}


def _ef_sweep(
    store: MemoryStore, qv: np.ndarray, exact: np.ndarray, ef_search: Sequence[int], now: float
) -> list[dict[str, Any]]:
    """The dense query at each HNSW search depth, on the same index (restored to its own depth after)."""
    dense = store.scopes[_USER].dense
    default = dense.params
    sweep = []
    for ef in ef_search:
        dense.params = replace(default, hnsw_ef_search=ef)
        stats = faiss_module().cvar.hnsw_stats
        stats.reset()
        runs = [_dense_query(store, q, now) for q in qv]
        sweep.append(
            {
                "ef_search": ef,
                "dense_ms": _p50_p95([r[0] for r in runs]),
                "dense_recall_at_10": round(_recall_at_10([r[1] for r in runs], exact), 4),
                "distances_per_query": round(stats.ndis / max(1, len(qv))),
            }
        )
    dense.params = default
    return sweep


def bench_store(
    vecs: np.ndarray,
    texts: list[str],
    qv: np.ndarray,
    qt: list[str],
    exact: np.ndarray,
    *,
    index: IndexKind,
    workdir: Path,
    batch: int = 1000,
    ef_search: Sequence[int] = (),
) -> dict[str, Any]:
    """Our store's figures on one corpus (entries are added ``batch`` at a time, one journal write each).

    ``ef_search``: HNSW search depths to measure the dense query at as well, on the same index (the
    latency/recall trade of ``memory.hnsw_ef_search``); ignored when the index is not HNSW.
    """
    n, dim = vecs.shape
    queries = qv.shape[0]
    directory = workdir / f"store-{n}"
    store = MemoryStore(
        directory,
        kind="episodic",
        model_id="bench",
        dim=dim,
        index=IndexParams(kind=index),
        fsync=True,
        snapshot_every=10**9,
    )
    now = time.time()
    t0 = time.perf_counter()
    _ingest(store, vecs, texts, batch, now)
    ingest_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    store.snapshot()
    snapshot_s = time.perf_counter() - t0
    kind = store.scopes[_USER].dense.kind
    dense_ms: list[float] = []
    hybrid_ms: list[float] = []
    found: list[np.ndarray] = []
    for i in range(queries):
        ms, top = _dense_query(store, qv[i], now)
        dense_ms.append(ms)
        found.append(top)
        t = time.perf_counter()
        cands = store.search(qv[i], qt[i], [_USER], 50)
        fuse([cands], k=10, weights=_WEIGHTS, mode="hybrid", now=now)
        hybrid_ms.append((time.perf_counter() - t) * 1000)
    recall = _recall_at_10(found, exact)
    sweep = _ef_sweep(store, qv, exact, ef_search, now) if kind == "hnsw" else []
    store.close()
    t0 = time.perf_counter()
    reopened = MemoryStore(
        directory, kind="episodic", model_id="bench", dim=dim, index=IndexParams(kind=index)
    )
    reopen_s = time.perf_counter() - t0
    assert len(reopened) == n, f"reopened store has {len(reopened)} of {n} entries"
    reopened.close()
    size_mb = sum(f.stat().st_size for f in directory.rglob("*") if f.is_file()) / 1e6
    shutil.rmtree(directory)
    return {
        "batch": batch,
        "index": kind,
        "ingest_per_s": round(n / ingest_s),
        "snapshot_s": round(snapshot_s, 2),
        "reopen_s": round(reopen_s, 2),
        "disk_mb": round(size_mb, 1),
        "dense_ms": _p50_p95(dense_ms),
        "hybrid_ms": _p50_p95(hybrid_ms),
        "dense_recall_at_10": round(recall, 4),
        **({"ef_sweep": sweep} if sweep else {}),
    }


_CHROMA = textwrap.dedent(
    """
    import json, sys, time, tempfile
    import numpy as np
    import chromadb
    from chromadb.config import Settings
    vecs = np.load(sys.argv[1], mmap_mode="r"); qv = np.load(sys.argv[2]); exact = np.load(sys.argv[3])
    budget = float(sys.argv[4])
    client = chromadb.PersistentClient(path=tempfile.mkdtemp(prefix="chroma-bench-"),
                                       settings=Settings(anonymized_telemetry=False))
    # embedding_function=None: Chroma must never load (or download) its default embedding model
    col = client.create_collection("bench", metadata={"hnsw:space": "ip"}, embedding_function=None)
    step = min(5000, client.get_max_batch_size())
    t0 = time.perf_counter()
    added = 0
    while added < len(vecs) and time.perf_counter() - t0 < budget:
        chunk = np.ascontiguousarray(vecs[added:added + step])
        col.add(ids=[str(i) for i in range(added, added + len(chunk))], embeddings=chunk,
                metadatas=[{"user_id": "bench-user"}] * len(chunk))
        added += len(chunk)
    add_s = time.perf_counter() - t0
    if added < len(vecs):
        # stopped by the time budget: exact search over what was stored is the ground truth
        sims = qv @ np.asarray(vecs[:added]).T
        exact = np.argsort(-sims, axis=1)[:, :10]
    out = {"entries": added, "complete": added == len(vecs), "ingest_s": round(add_s, 1),
           "ingest_per_s": round(added / add_s), "version": chromadb.__version__}
    # scoped as recall is (a metadata filter on the user), and unscoped (the index alone)
    for name, where in (("scoped", {"user_id": "bench-user"}), ("unscoped", None)):
        lat = []; rec = []
        for i in range(len(qv)):
            t = time.perf_counter()
            res = col.query(query_embeddings=qv[i:i + 1], n_results=10, where=where, include=["distances"])
            lat.append((time.perf_counter() - t) * 1000)
            got = {int(x) for x in res["ids"][0]}
            rec.append(len(got & set(exact[i].tolist())) / 10)
        lat.sort()
        p95 = lat[min(len(lat) - 1, int(0.95 * len(lat)))]
        out[name] = {"p50": round(lat[len(lat) // 2], 3), "p95": round(p95, 3),
                     "recall_at_10": round(float(np.mean(rec)), 4)}
    print(json.dumps(out))
    """
)


def chroma_python() -> str | None:
    """This Python when it has chromadb (``pip install 'm2hri-edge[chroma]'``), else None."""
    try:
        import chromadb  # noqa: F401
    except ImportError:
        return None
    return sys.executable


def bench_chroma(python: str, workdir: Path, vecs: np.ndarray, qv: np.ndarray, exact: np.ndarray, *,
                 budget_s: float) -> dict[str, Any]:
    """ChromaDB on the same vectors and queries, in its own process (its memory is not ours).

    Ingest stops after ``budget_s`` seconds; then the figures are for the entries stored by then.
    """
    paths = [workdir / name for name in ("vecs.npy", "queries.npy", "exact.npy")]
    for path, array in zip(paths, (vecs, qv, exact), strict=True):
        np.save(path, array)
    script = workdir / "chroma_bench.py"
    script.write_text(_CHROMA, encoding="utf-8")
    # offline: no telemetry, and no model download can happen (no embedding function is ever built)
    env = dict(os.environ, ANONYMIZED_TELEMETRY="False", HF_HUB_OFFLINE="1")
    try:
        out = subprocess.run([python, str(script), *map(str, paths), str(budget_s)],
                             capture_output=True, text=True, env=env, check=False)
    finally:
        for path in paths:
            path.unlink(missing_ok=True)
    if out.returncode:
        return {
            "error": out.stderr.strip().splitlines()[-1] if out.stderr.strip() else f"exit {out.returncode}"
        }
    return json.loads(out.stdout.strip().splitlines()[-1])


BACKENDS = ("ours", "chroma", "both")


def run_bench(sizes: list[int], *, queries: int = 200, dim: int = 384, index: IndexKind = "auto",
              backend: str = "ours", chroma: str | None = None, chroma_budget_s: float = 900.0,
              batch: int = 1000, ef_search: Sequence[int] = ()) -> dict[str, Any]:
    """Figures for each size, of our store and/or ChromaDB on the same vectors and queries.

    ``chroma`` is a Python with chromadb (this one when None and it has chromadb); ``ef_search`` adds
    dense figures at other HNSW search depths (see :func:`bench_store`).
    """
    if any(ef < 1 for ef in ef_search):
        raise ValueError(f"--ef-search values must be positive integers, got {list(ef_search)}")
    if backend not in BACKENDS:
        raise ValueError(f"--backend {backend!r}: use one of {', '.join(BACKENDS)}")
    python = (chroma or chroma_python()) if backend != "ours" else None
    if backend != "ours" and python is None:
        raise ValueError(
            "--backend chroma needs chromadb: pip install 'm2hri-edge[chroma]' (or --chroma-python)"
        )
    results = []
    with tempfile.TemporaryDirectory(prefix="m2hri-membench-") as tmp:
        work = Path(tmp)
        for n in sizes:
            vecs, texts = synthetic_corpus(n, dim)
            qv, qt = _queries(vecs, texts, queries)
            exact = _exact_top(vecs, qv, 10)
            row: dict[str, Any] = {"entries": n}
            if backend in ("ours", "both"):
                row.update(bench_store(vecs, texts, qv, qt, exact, index=index, workdir=work, batch=batch,
                                       ef_search=ef_search))
            if python is not None:
                row["chromadb"] = bench_chroma(python, work, vecs, qv, exact, budget_s=chroma_budget_s)
            print(json.dumps(row), file=sys.stderr, flush=True)
            results.append(row)
    return {"queries": queries, "dim": dim, "index": index, "cpu_count": os.cpu_count(), "sizes": results}
