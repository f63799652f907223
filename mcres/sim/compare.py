"""``mcres compare``: several policies or configs on the same trials, paired (SPEC 10).

Common random numbers: trial ``t`` of a point draws its failures (and its failure phase) from
``fold_in(key(seed), t)`` with the point's parameters, which no policy changes, so every
variant meets exactly the same failures. Per-trial values are kept for the run (a few numbers
per trial and variant) so that each variant's difference from the first is taken trial by
trial: a paired interval is much narrower than two separate ones, and identical variants
differ by exactly 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import numpy as np
import pandas as pd

from ..config import Config, ConfigError
from ..geometry.levels import quality_unit
from .model import Model
from .simulator import Simulator
from .stats import mean_interval, paired_quantile_difference, proportion_ci

#: The metrics a comparison reports, in order.
METRICS = ("success_rate", "qoc_mean", "recovery_time_mean", "recovery_time_p95")


@dataclass
class Variant:
    name: str
    model: Model


def parse_policy(text: str) -> dict:
    """``selection=arrival,lending=false`` as policy fields (ConfigError ``--policy``)."""
    fields = {}
    for part in (p.strip() for p in text.split(",")):
        key, eq, value = part.partition("=")
        if not eq or not key.strip() or not value.strip():
            raise ConfigError("--policy", f"expected KEY=VALUE (e.g. lending=false), got {part!r}")
        value = value.strip()
        fields[key.strip()] = {"true": True, "false": False}.get(value.lower(), value)
    return fields


def policy_variants(config: Config, policies: list[str]) -> list[Variant]:
    """The config as it is, then one variant per ``--policy`` (its policy changed)."""
    base = Model(config)
    out = [Variant("config", base)]
    for text in policies:
        out.append(Variant(text, base.with_policy(**parse_policy(text))))
    return out


def config_variants(configs: list[Config], names: list[str]) -> list[Variant]:
    """Two or more configs over the same area, packing and failures."""
    models = [Model(c) for c in configs]
    first = models[0]
    for name, model in zip(names[1:], models[1:]):
        same = (model.packing.levels == first.packing.levels
                and model.packing.n_leaves == first.packing.n_leaves
                and all(np.array_equal(a, b) for a, b in zip(model.packing.cells,
                                                             first.packing.cells)))
        if not same:
            raise ConfigError(name, "plans a different packing from the first config; a "
                                    "comparison needs the same area, vehicle radius and packing")
        if (model.config.failures != first.config.failures
                or model.config.sweep != first.config.sweep):
            raise ConfigError(name, "has other failures or another sweep than the first config; "
                                    "common random numbers need the same ones")
        if model.config.timed != first.config.timed:
            raise ConfigError(name, "times transitions where the first config does not (or the "
                                    "other way round)")
    return [Variant(n, m) for n, m in zip(names, models)]


def _per_trial(sim: Simulator, point: int, trials: int, seed: int) -> dict:
    """Every trial's success, QoC and recovery time (s) at one point."""
    tables = sim.model.tables
    scale = tables.total_weight * quality_unit(tables.levels)
    key = jax.random.key(seed)
    parts = []
    for start in range(0, trials, sim.chunk_size):
        rows, _, _ = jax.device_get(sim.chunk(key, start, trials, point))
        valid = min(sim.chunk_size, trials - start)
        part = {"success": np.asarray(rows["success"][:valid]),
                "qoc": np.asarray(rows["quality_weight"][:valid], dtype=float) / scale,
                "failed": np.asarray(rows["n_failed"][:valid])}
        if "recovery_ms" in rows:
            part["time"] = np.asarray(rows["recovery_ms"][:valid], dtype=float) / 1000
        parts.append(part)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _estimates(x: dict, confidence: float) -> dict:
    count, n = int(x["success"].sum()), len(x["success"])
    lo, hi = proportion_ci(count, n, confidence)
    out = {"success_rate": {"estimate": count / n, "ci_low": lo, "ci_high": hi}}
    mean, lo, hi = mean_interval(x["qoc"], confidence)
    out["qoc_mean"] = {"estimate": mean, "ci_low": lo, "ci_high": hi}
    if "time" in x:
        mean, lo, hi = mean_interval(x["time"], confidence)
        out["recovery_time_mean"] = {"estimate": mean, "ci_low": lo, "ci_high": hi}
        p95 = float(np.quantile(x["time"], 0.95, method="inverted_cdf"))
        out["recovery_time_p95"] = {"estimate": p95}
    return out


def _differences(a: dict, b: dict, confidence: float, seed: int) -> dict:
    """``b - a``, trial by trial, with paired intervals."""
    out = {}
    pairs = [("success_rate", "success"), ("qoc_mean", "qoc"), ("recovery_time_mean", "time")]
    for metric, key in pairs:
        if key in a:
            d, lo, hi = mean_interval(b[key].astype(float) - a[key].astype(float), confidence)
            out[metric] = {"difference": d, "ci_low": lo, "ci_high": hi}
    if "time" in a:
        d, lo, hi = paired_quantile_difference(a["time"], b["time"], 0.95, confidence, seed=seed)
        out["recovery_time_p95"] = {"difference": d, "ci_low": lo, "ci_high": hi}
    return out


def compare(variants: list[Variant], trials: int | None = None, seed: int | None = None,
            confidence: float = 0.95, devices=None, cache=None) -> dict:
    """The document of ``mcres compare`` (``compare.json``); ``cache``: a folder to take
    arrival tables and keys from, or leave them in (:mod:`mcres.util.cache`)."""
    first = variants[0].model.config.with_run(trials=trials, seed=seed)
    trials, seed = first.run.trials, first.run.seed
    sims = [Simulator(v.model.with_run(trials=trials, seed=seed), devices=devices, cache=cache)
            for v in variants]
    points = []
    for index, point in enumerate(first.failure_points()):
        per = [_per_trial(sim, index, trials, seed) for sim in sims]
        for v, x in zip(variants[1:], per[1:]):
            # Common random numbers hold by construction; the failure counts confirm it.
            if not np.array_equal(per[0]["failed"], x["failed"]):
                raise RuntimeError(f"variant {v.name} met other failures than the first")
        points.append({
            "params": point.model_dump(),
            "variants": [{"name": v.name, **_estimates(x, confidence)}
                         for v, x in zip(variants, per)],
            "differences": [{"name": v.name, "against": variants[0].name,
                             **_differences(per[0], x, confidence, seed)}
                            for v, x in zip(variants[1:], per[1:])],
        })
    if cache is not None:
        for sim in sims:
            sim.save_tables(cache)
    return {
        "config": first.name, "trials": trials, "seed": seed, "confidence": confidence,
        "variants": [{"name": v.name, "config": v.model.config.name,
                      "policy": v.model.config.policy.model_dump()} for v in variants],
        "points": points,
    }


def compare_frame(doc: dict) -> pd.DataFrame:
    """A row per point, variant and metric: estimate and interval, and the paired difference."""
    rows = []
    for k, point in enumerate(doc["points"]):
        setting = {key: v for key, v in point["params"].items() if key != "model"}
        diffs = {d["name"]: d for d in point["differences"]}
        for var in point["variants"]:
            for metric in METRICS:
                if metric not in var:
                    continue
                est, diff = var[metric], diffs.get(var["name"], {}).get(metric, {})
                rows.append({"point": k, **setting, "variant": var["name"], "metric": metric,
                             "estimate": est["estimate"], "ci_low": est.get("ci_low"),
                             "ci_high": est.get("ci_high"),
                             "difference": diff.get("difference"),
                             "diff_low": diff.get("ci_low"), "diff_high": diff.get("ci_high")})
    return pd.DataFrame(rows)
