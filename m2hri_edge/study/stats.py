"""The statistics the paper reports, on scipy: recognition rates with Wilson intervals and binomial
tests, paired t / Wilcoxon tests with Cohen's d, and the AUC / Spearman agreement figures that
validate the judges.

Conventions for degenerate samples (so a study block with identical outcomes reports, not crashes):
paired tests whose differences are all zero return (0.0, 1.0), no evidence of a difference; Cohen's
d of all-zero differences is 0.0 and of constant non-zero differences +-inf. Inputs that cannot be
tested at all (mismatched lengths, fewer than two pairs, n = 0) raise ValueError naming the problem.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np


def _scipy_stats() -> Any:
    try:
        from scipy import stats
    except ImportError as exc:
        raise ImportError("the study statistics need scipy: pip install 'm2hri-edge[study]'") from exc
    return stats


def _check_count(successes: int, n: int) -> None:
    if n <= 0:
        raise ValueError(f"n must be positive, got {n}")
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in 0..n={n}, got {successes}")


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a proportion; unlike the normal interval it stays inside [0, 1]
    and is not degenerate at 0% or 100%, which small study blocks often reach."""
    _check_count(successes, n)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    z = float(_scipy_stats().norm.ppf(0.5 + confidence / 2.0))
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # at 0 and n the bounds are exactly 0 and 1; rounding would leave 1e-16 off
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def binomial_test(successes: int, n: int, p: float = 0.5) -> float:
    """Exact two-sided binomial test p value of ``successes`` out of ``n`` against chance ``p``."""
    _check_count(successes, n)
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"p must be in [0, 1], got {p}")
    return float(_scipy_stats().binomtest(successes, n, p, alternative="two-sided").pvalue)


def _paired(x: Sequence[float], y: Sequence[float]) -> np.ndarray:
    a, b = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if a.ndim != 1 or a.shape != b.shape:
        raise ValueError(
            f"paired samples must be two 1-D sequences of equal length, got {a.shape} and {b.shape}"
        )
    if len(a) < 2:
        raise ValueError(f"a paired test needs at least 2 pairs, got {len(a)}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("paired samples must be finite numbers (found NaN or inf)")
    return a - b


def paired_t(x: Sequence[float], y: Sequence[float]) -> tuple[float, float]:
    """Paired t-test of x against y: (t statistic, two-sided p value)."""
    diff = _paired(x, y)
    if np.all(diff == diff[0]):
        return (0.0, 1.0) if diff[0] == 0 else (math.copysign(math.inf, diff[0]), 0.0)
    result = _scipy_stats().ttest_1samp(diff, 0.0)
    return float(result.statistic), float(result.pvalue)


def wilcoxon(x: Sequence[float], y: Sequence[float]) -> tuple[float, float]:
    """Wilcoxon signed-rank test of x against y: (W statistic, two-sided p value); zero differences
    are dropped (Wilcoxon's original method)."""
    diff = _paired(x, y)
    if np.all(diff == 0):
        return 0.0, 1.0
    result = _scipy_stats().wilcoxon(diff, zero_method="wilcox", alternative="two-sided")
    return float(result.statistic), float(result.pvalue)


def cohens_d_paired(x: Sequence[float], y: Sequence[float]) -> float:
    """Cohen's d for paired samples (d_z): mean difference over the differences' standard deviation."""
    diff = _paired(x, y)
    sd = float(np.std(diff, ddof=1))
    mean = float(np.mean(diff))
    if sd == 0.0:
        return 0.0 if mean == 0.0 else math.copysign(math.inf, mean)
    return mean / sd


def auc(high: Sequence[float], low: Sequence[float]) -> float:
    """Probability that a random high-group score beats a random low-group one (ties count half):
    the Mann-Whitney U over n_high * n_low."""
    h, lo = np.asarray(high, dtype=float), np.asarray(low, dtype=float)
    if len(h) == 0 or len(lo) == 0:
        raise ValueError(f"AUC needs both groups non-empty, got {len(h)} high and {len(lo)} low")
    greater = (h[:, None] > lo[None, :]).sum()
    ties = (h[:, None] == lo[None, :]).sum()
    return float((greater + 0.5 * ties) / (len(h) * len(lo)))


def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman rank correlation; NaN when either side is constant (no ranking to compare)."""
    a, b = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if a.shape != b.shape or len(a) < 3:
        raise ValueError(
            f"Spearman needs two equal-length samples of at least 3, got {a.shape} and {b.shape}"
        )
    if np.all(a == a[0]) or np.all(b == b[0]):
        return math.nan
    return float(_scipy_stats().spearmanr(a, b).statistic)
