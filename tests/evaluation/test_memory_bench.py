"""``m2hri memory bench``: our store and ChromaDB on the same synthetic vectors, and the HNSW depth sweep."""

from __future__ import annotations

import pytest


def test_bench_measures_our_store_and_chromadb_on_the_same_vectors() -> None:
    pytest.importorskip("chromadb", reason="ChromaDB comparison needs the [chroma] extra")
    from m2hri_edge.evaluation.memory_bench import run_bench

    result = run_bench([600], queries=20, dim=32, backend="both", batch=200)
    row = result["sizes"][0]
    assert row["entries"] == 600 and row["index"] == "flat" and row["dense_recall_at_10"] == 1.0
    chroma = row["chromadb"]
    assert "error" not in chroma, chroma
    assert chroma["entries"] == 600 and chroma["complete"]
    assert chroma["unscoped"]["recall_at_10"] > 0.9, "Chroma's HNSW should find nearly all exact neighbours"
    with pytest.raises(ValueError, match="--backend"):
        run_bench([10], backend="faiss")


def test_bench_sweeps_hnsw_search_depth_on_one_index() -> None:
    from m2hri_edge.evaluation.memory_bench import run_bench

    row = run_bench([2000], queries=30, dim=32, index="hnsw", ef_search=[50, 2000], batch=500)["sizes"][0]
    assert row["index"] == "hnsw"
    sweep = {r["ef_search"]: r for r in row["ef_sweep"]}
    assert set(sweep) == {50, 2000}
    # searching as deep as the store is large visits every entry: exact
    assert sweep[2000]["dense_recall_at_10"] == 1.0
    assert sweep[2000]["dense_recall_at_10"] >= sweep[50]["dense_recall_at_10"]
    assert sweep[2000]["distances_per_query"] > 2 * sweep[50]["distances_per_query"], (
        "the depth was not applied"
    )
    assert "ef_sweep" not in run_bench([300], queries=5, dim=32, index="flat", ef_search=[64])["sizes"][0]
    with pytest.raises(ValueError, match="--ef-search"):
        run_bench([10], ef_search=[0])
