"""Estimates with intervals from the Monte-Carlo accumulators."""

from __future__ import annotations

import numpy as np
from scipy import stats

from .montecarlo import HIST_BINS, KINDS, TIME_BIN_MS, Accumulator


def proportion_ci(count: int, trials: int, confidence: float = 0.95,
                  method: str = "wilson") -> tuple[float, float]:
    """Two-sided interval for a binomial proportion (Wilson or Clopper-Pearson 'exact')."""
    if trials == 0:
        return (0.0, 1.0)
    ci = stats.binomtest(count, trials).proportion_ci(confidence_level=confidence, method=method)
    return (float(ci.low), float(ci.high))


def hist_quantile(hist: np.ndarray, q: float, bins_per_unit: int = HIST_BINS) -> float:
    """The q-quantile of binned values, the lower edge of its bin; bin ``b`` starts at
    ``b / bins_per_unit`` (default: QoC and coverage, binned by :data:`HIST_BINS`)."""
    total = hist.sum()
    if total == 0:
        return float("nan")
    rank = max(1, int(np.ceil(q * total)))
    return float(np.searchsorted(np.cumsum(hist), rank) / bins_per_unit)


def time_quantile(hist: np.ndarray, q: float) -> float:
    """The q-quantile of recovery times binned by :data:`TIME_BIN_MS`, seconds: its bin's lower edge."""
    return hist_quantile(hist, q, 1000 // TIME_BIN_MS)


def point_summary(params: dict, acc: Accumulator, total_weight: int) -> dict:
    """One point of ``summary.json`` (the contract of issue 2): estimates only."""
    n, L = acc.trials, acc.levels
    lo, hi = proportion_ci(acc.success, n)
    qoc_scale = total_weight * 2 ** (L - 1) * n
    return {
        "params": params,
        "trials": n,
        "success": {"count": acc.success, "rate": acc.success / n, "ci": [lo, hi]},
        "levels_mean": {str(l): float(acc.level_count[l - 1] / n) for l in range(1, L + 1)},
        "top_level_hist": {str(l): int(acc.top_level[l - 1]) for l in range(1, L + 1)},
        "qoc": {
            "mean": acc.quality_weight / qoc_scale,
            "p05": hist_quantile(acc.qoc_hist, 0.05),
            "p50": hist_quantile(acc.qoc_hist, 0.50),
            "p95": hist_quantile(acc.qoc_hist, 0.95),
        },
        "coverage_mean": acc.covered_weight / (total_weight * n),
        "moves_mean": {k: float(acc.moves[i] / n) for i, k in enumerate(KINDS)},
        "failed_mean": acc.failed / n,
        **(_transit_summary(acc) if acc.timed else {}),
    }


def _transit_summary(acc: Accumulator) -> dict:
    """SPEC 6 estimates: recovery time (s; quantiles to 10 ms, rounded down) and distance (m)."""
    n = acc.trials
    return {
        "recovery_time": {
            "mean": acc.time_ms / n / 1000,
            **{f"p{round(q * 100):02d}": time_quantile(acc.time_hist, q) for q in (0.05, 0.5, 0.95)},
        },
        "distance_mean": acc.distance_dm / n / 10,
    }
