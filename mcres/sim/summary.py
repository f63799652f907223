"""``summary.json``'s estimates of one point, and the same as a table (``summary.csv``)."""

from __future__ import annotations

import pandas as pd

from .accumulator import KINDS, Accumulator
from .stats import hist_quantile, proportion_ci, time_quantile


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


def summary_frame(summary: dict) -> pd.DataFrame:
    rows = []
    for point in summary["points"]:
        row = {f"params.{k}": v for k, v in point["params"].items()}
        rest = {k: v for k, v in point.items() if k != "params"}
        row.update(pd.json_normalize(rest, sep=".").iloc[0].to_dict())
        lo, hi = row.pop("success.ci")
        row["success.ci_low"], row["success.ci_high"] = lo, hi
        rows.append(row)
    return pd.DataFrame(rows)
