"""Intervals and quantiles from the accumulators' counts and sums: the one home of them.

The summary, the report, the figures and the gate all take their intervals from here:
Wilson or Clopper-Pearson for proportions, a normal (CLT) bound for means, the
order-statistic bound for quantiles of binned samples.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import special

from .accumulator import HIST_BINS, TIME_BIN_MS


def _stats():
    """scipy.stats, imported on first use: it takes about half a second, and the report and
    a plain run's summary need none of it (their intervals take scipy.special alone)."""
    from scipy import stats

    return stats


def wilson_interval(rate, trials, confidence: float = 0.95):
    """Two-sided Wilson interval ``(low, high)`` of a proportion observed at ``rate`` in
    ``trials`` (elementwise on arrays); Newcombe's formulas, as scipy's ``binomtest`` uses."""
    p, n = np.asarray(rate, dtype=float), np.asarray(trials, dtype=float)
    z = special.ndtri(0.5 + 0.5 * confidence)
    denom = 2 * (n + z**2)
    center = (2 * n * p + z**2) / denom
    delta = z / denom * np.sqrt(4 * n * p * (1 - p) + z**2)
    low = np.where(p <= 0, 0.0, center - delta)
    high = np.where(p >= 1, 1.0, center + delta)
    return (float(low), float(high)) if low.ndim == 0 else (low, high)


def proportion_ci(count: int, trials: int, confidence: float = 0.95,
                  method: str = "wilson") -> tuple[float, float]:
    """Two-sided interval for a binomial proportion (Wilson or Clopper-Pearson 'exact')."""
    if trials == 0:
        return (0.0, 1.0)
    if method == "wilson":
        return wilson_interval(count / trials, trials, confidence)
    test = _stats().binomtest(count, trials)
    ci = test.proportion_ci(confidence_level=confidence, method=method)
    return (float(ci.low), float(ci.high))


def proportion_bounds(count, trials, confidence: float):
    """One-sided Clopper-Pearson bounds ``(low, high)`` on a binomial proportion.

    Each bound alone holds with probability at least ``confidence``; together they are the
    two-sided exact interval at ``2 * confidence - 1``. Works elementwise on arrays.
    """
    k, n = np.asarray(count, dtype=float), np.asarray(trials, dtype=float)
    alpha = 1.0 - confidence
    with np.errstate(invalid="ignore", divide="ignore"):
        beta = _stats().beta
        low = np.where(k > 0, beta.ppf(alpha, k, n - k + 1), 0.0)
        high = np.where(k < n, beta.ppf(1.0 - alpha, k + 1, n - k), 1.0)
    return low, high


def mean_bounds(total: float, total_sq: float, trials: int, confidence: float,
                lowest: float, highest: float) -> tuple[float, float]:
    """One-sided normal (CLT) bounds on a mean from the sum and sum of squares of its samples.

    ``mean -/+ z_c * s / sqrt(n)`` with the sample variance ``s^2``, clipped to the values the
    quantity can take, ``[lowest, highest]`` (a single trial gives the whole range).
    """
    mean = total / trials
    if trials < 2:
        return lowest, highest
    variance = max(0.0, (total_sq - trials * mean**2) / (trials - 1))  # rounding can go below 0
    half = special.ndtri(confidence) * math.sqrt(variance / trials)
    return max(lowest, mean - half), min(highest, mean + half)


def quantile_bounds(hist: np.ndarray, q: float, confidence: float, lower_edges: np.ndarray,
                    upper_edges: np.ndarray) -> tuple[float, float, float]:
    """Estimate and one-sided order-statistic bounds on the ``q``-quantile of binned samples.

    With ``n`` samples, the ``r``-th smallest is at most the true quantile with probability
    ``P(Binomial(n, q) >= r)`` and the ``s``-th smallest at least it with probability
    ``P(Binomial(n, q) <= s - 1)``, for any distribution; ``r`` is the largest and ``s`` the
    smallest rank that reach ``confidence``. An order statistic is known only to its bin, so the
    low bound is the lower edge of its bin and the high bound the upper edge; where no rank
    reaches ``confidence``, the bound is the first lower or last upper edge. The estimate is the
    upper edge of the bin of rank ``ceil(q n)``.
    """
    n = int(hist.sum())
    cumulative = np.cumsum(hist)
    bin_of = lambda rank: int(np.searchsorted(cumulative, rank))  # noqa: E731 (1-based rank)
    estimate = float(upper_edges[bin_of(max(1, math.ceil(q * n)))])
    # r: largest rank with P(X >= r) >= c; s: smallest rank with P(X <= s - 1) >= c.
    binom = _stats().binom
    r = int(binom.ppf(1.0 - confidence, n, q))
    while r > 0 and binom.sf(r - 1, n, q) < confidence:
        r -= 1
    while r < n and binom.sf(r, n, q) >= confidence:
        r += 1
    s = max(1, int(binom.ppf(confidence, n, q)))
    while s > 1 and binom.cdf(s - 2, n, q) >= confidence:
        s -= 1
    while s <= n and binom.cdf(s - 1, n, q) < confidence:
        s += 1
    low = float(lower_edges[bin_of(r)]) if r >= 1 else float(lower_edges[0])
    high = float(upper_edges[bin_of(s)]) if s <= n else float(upper_edges[-1])
    return estimate, low, high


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


def mean_interval(values, confidence: float = 0.95) -> tuple[float, float, float]:
    """Mean and two-sided Student-t interval of per-trial ``values`` (zero width where every
    value is the same: paired differences of identical variants are exactly 0)."""
    x = np.asarray(values, dtype=float)
    mean = float(x.mean())
    if len(x) < 2 or np.all(x == x[0]):
        return mean, mean, mean
    t = _stats().t.ppf(0.5 + 0.5 * confidence, len(x) - 1)
    half = t * x.std(ddof=1) / math.sqrt(len(x))
    return mean, mean - half, mean + half


def paired_quantile_difference(a, b, q: float, confidence: float = 0.95, resamples: int = 1000,
                               seed: int = 0) -> tuple[float, float, float]:
    """``quantile(b) - quantile(a)`` of paired per-trial samples, with a paired percentile
    bootstrap interval (trials resampled together, so the pairing is kept). Quantiles are the
    samples' own values (``inverted_cdf``), so identical samples differ by exactly 0."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    quantile = lambda x, axis=None: np.quantile(x, q, axis=axis, method="inverted_cdf")  # noqa: E731
    estimate = float(quantile(b) - quantile(a))
    if np.array_equal(a, b):
        return estimate, estimate, estimate
    rng = np.random.default_rng(seed)
    diffs = np.empty(resamples)
    for start in range(0, resamples, 100):  # blocks of 100 resamples bound the memory
        take = rng.integers(0, len(a), size=(min(100, resamples - start), len(a)))
        diffs[start:start + len(take)] = quantile(b[take], axis=1) - quantile(a[take], axis=1)
    alpha = 1.0 - confidence
    low, high = np.quantile(diffs, [alpha / 2, 1 - alpha / 2])
    return estimate, float(low), float(high)
