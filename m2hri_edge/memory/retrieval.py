"""m_t = R_mem(o_t, M_i): hybrid dense + BM25 retrieval with reciprocal rank fusion, then re-ranking.

Each signal ranks candidates on its own; reciprocal rank fusion (RRF, Cormack et al. 2009) sums
``w / (rrf_k + rank)`` so neither raw score scale has to be calibrated against the other. The fused
relevance (scaled to 0..1) is then combined with recency and importance, Park et al.'s "generative
agents" ranking, with weights from :class:`m2hri_edge.config.MemoryConfig`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from m2hri_edge.memory.records import MemoryHit, MemoryRecord
from m2hri_edge.memory.store import Candidates

Mode = Literal["hybrid", "dense", "lexical"]
MODES: tuple[Mode, ...] = ("hybrid", "dense", "lexical")


@dataclass(frozen=True)
class RankWeights:
    """How candidates are fused and ranked."""

    relevance: float = 1.0
    recency: float = 0.2
    importance: float = 0.2
    recency_half_life_h: float = 72.0
    rrf_k: float = 10.0
    dense: float = 0.7
    lexical: float = 1.0


@dataclass
class _Fused:
    record: MemoryRecord
    rrf: float = 0.0
    dense_rank: int | None = None
    lexical_rank: int | None = None
    similarity: float | None = None
    bm25: float | None = None


def fuse(
    per_store: Sequence[Candidates],
    *,
    k: int,
    weights: RankWeights,
    mode: Mode = "hybrid",
    now: float,
) -> list[MemoryHit]:
    """Fuses candidates of several stores into the top ``k`` hits.

    Args:
        per_store: each store's candidates.
        k: how many hits to return.
        weights: fusion and ranking weights.
        mode: "hybrid" (both signals), "dense" or "lexical" only (for evaluation).
        now: unix time recency is measured from.
    """
    if mode not in MODES:
        raise ValueError(f"retrieval mode {mode!r} is not allowed; use one of {', '.join(MODES)}")
    dense = [(sim, rec) for cands in per_store for rec, sim in cands.dense]
    lexical = [(score, rec) for cands in per_store for rec, score in cands.lexical]
    # the dense similarity is comparable across stores (same embedder), and so roughly is BM25
    dense.sort(key=lambda x: -x[0])
    lexical.sort(key=lambda x: -x[0])
    fused: dict[str, _Fused] = {}
    signals = []
    if mode in ("hybrid", "dense"):
        signals.append(("dense", dense, weights.dense))
    if mode in ("hybrid", "lexical"):
        signals.append(("lexical", lexical, weights.lexical))
    for name, ranked, w in signals:
        for rank, (score, rec) in enumerate(ranked, start=1):
            f = fused.get(rec.id)
            if f is None:
                f = fused[rec.id] = _Fused(rec)
            f.rrf += w / (weights.rrf_k + rank)
            if name == "dense":
                f.dense_rank, f.similarity = rank, score
            else:
                f.lexical_rank, f.bm25 = rank, score
    if not fused:
        return []
    best = sum(w for _, _, w in signals) / (weights.rrf_k + 1.0)
    scored = []
    for f in fused.values():
        rec = f.record
        relevance = f.rrf / best
        age_h = max(0.0, now - rec.last_accessed) / 3600.0
        recency = math.pow(0.5, age_h / weights.recency_half_life_h)
        score = (
            weights.relevance * relevance + weights.recency * recency + weights.importance * rec.importance
        )
        scored.append((score, relevance, recency, f))
    # hits (and their provenance) are built for the top k only: fusion sees up to 2 x candidates per store
    scored.sort(key=lambda x: -x[0])
    return [_hit(score, relevance, recency, f) for score, relevance, recency, f in scored[:k]]


def _hit(score: float, relevance: float, recency: float, f: _Fused) -> MemoryHit:
    rec = f.record
    return MemoryHit(
        text=rec.text,
        kind=rec.kind,
        score=score,
        provenance={
            "id": rec.id,
            "user_id": rec.user_id,
            "session_id": rec.session_id,
            "turn": rec.turn,
            "created_at": rec.created_at,
            "importance": rec.importance,
            "evidence": list(rec.evidence),
            "relevance": relevance,
            "recency": recency,
            "dense_rank": f.dense_rank,
            "lexical_rank": f.lexical_rank,
            "similarity": f.similarity,
            "bm25": f.bm25,
        },
    )
