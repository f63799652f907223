"""The Monte Carlo of failures learnt over radio links (SPEC 9), and the ``comms`` block of
``summary.json``.

A pass of its own beside the plain points (as the sorties of SPEC 8 are): the same trials
(trial ``t`` draws its failures from ``fold_in(key(seed), t)``, so the plain headline and
every comms point see the same failed sets), run through detection, the rules on the
detected failures and relay (:func:`mcres.engine.comms.run_heard`). A ``comms.sweep`` gives
one point per value; every point's neighbour table has the width of the widest, so the
program compiles once for the sweep.

Transits are not timed in this pass: a mover's break-off time depends on its hop count, and
the engine's arrival tables are per break-off phase at ``t = 0``. ``mcres scenario`` times
them exactly from each break-off (:mod:`mcres.sim.radio`).
"""

from __future__ import annotations

import time

import jax
import numpy as np

from ..engine.comms import CommsTables, neighbour_table, run_heard
from ..engine.failures import build_failure_tables, sampler
from ..engine.rules import recover_batch
from .model import Model
from .radio import paper_bound
from .stats import wilson_interval

#: Trials per engine call of the comms pass.
COMMS_CHUNK = 1024


def comms_points(comms) -> list:
    """The headline comms setting, then one per sweep value."""
    if comms.sweep is None:
        return [comms]
    return [comms] + [comms.at(v) for v in comms.sweep.values]


def run_comms(model: Model, trials: int | None = None, seed: int | None = None,
              chunk_size: int = COMMS_CHUNK, headline_only: bool = False) -> list[dict]:
    """Totals per comms point (headline first): sums over the trials (integers, and the
    per-trial undetected and unreached shares with their squares)."""
    config = model.config
    trials = config.run.trials if trials is None else trials
    seed = config.run.seed if seed is None else seed
    packing, vehicle, n = model.packing, config.vehicle, model.packing.n_leaves
    fail, params = sampler([config.failures], n)
    ftables = build_failure_tables(packing)
    points = comms_points(config.comms)[: 1 if headline_only else None]
    width = max(neighbour_table(packing, vehicle, p.range_m).shape[1] for p in points)
    size = min(chunk_size, 1 << max(0, (trials - 1).bit_length()))
    key = jax.random.key(seed)
    out = []
    for point in points:
        ct = CommsTables(jax.numpy.asarray(neighbour_table(packing, vehicle, point.range_m,
                                                           width)))
        sums = {"trials": 0, "success": 0, "covered_weight": 0, "n_failed": 0,
                "n_undetected": 0, "trials_undetected": 0, "n_movers": 0, "n_unreached": 0,
                "trials_unreached": 0, "max_hops": 0, "hops_sum": 0, "hops_trials": 0,
                "undetected_share": 0.0, "undetected_share_sq": 0.0,
                "unreached_share": 0.0, "unreached_share_sq": 0.0}
        t0 = time.perf_counter()
        for start in range(0, trials, size):
            index = jax.numpy.arange(start, start + size, dtype=jax.numpy.int32)
            rows = jax.device_get(run_heard(model.tables, ct, ftables, params[0], key, index,
                                            fail=fail, recover=recover_batch))
            valid = min(size, trials - start)
            rows = {k: np.asarray(v[:valid]).astype(np.int64) for k, v in rows.items()}
            sums["trials"] += valid
            for name in ("success", "covered_weight", "n_failed", "n_undetected", "n_movers",
                         "n_unreached"):
                sums[name] += int(rows[name].sum())
            sums["trials_undetected"] += int((rows["n_undetected"] > 0).sum())
            sums["trials_unreached"] += int((rows["n_unreached"] > 0).sum())
            # Per-trial shares, for the gate's bounds on their mean (values in [0, 1]).
            for name, of in (("undetected", "n_failed"), ("unreached", "n_movers")):
                share = rows[f"n_{name}"] / np.maximum(rows[of], 1)
                sums[f"{name}_share"] += float(share.sum())
                sums[f"{name}_share_sq"] += float((share * share).sum())
            reached = rows["max_hops"] >= 0
            sums["max_hops"] = max(sums["max_hops"], int(rows["max_hops"].max(initial=-1)))
            sums["hops_sum"] += int(rows["max_hops"][reached].sum())
            sums["hops_trials"] += int(reached.sum())
        sums["wall_s"] = time.perf_counter() - t0
        out.append({"comms": point, **sums})
    return out


def comms_summary(config, totals: list[dict], total_weight: int) -> dict:
    """The ``comms`` block of ``summary.json`` (SPEC 9)."""
    bound = paper_bound(config)

    def point(p: dict) -> dict:
        c, t = p["comms"], p["trials"]
        low, high = wilson_interval(p["success"] / t, t)
        mean_hops = p["hops_sum"] / p["hops_trials"] if p["hops_trials"] else None
        return {
            "range_m": c.range_m, "heartbeat_s": c.heartbeat_s,
            "timeout_beats": c.timeout_beats, "hop_latency_s": c.hop_latency_s,
            "meets_paper_bound": c.range_m >= bound,
            "detection_delay_s": c.detection_delay,
            "trials": t,
            "success_rate": {"mean": p["success"] / t, "ci": [low, high]},
            "coverage_mean": p["covered_weight"] / (total_weight * t),
            "failures": p["n_failed"],
            "undetected": p["n_undetected"],
            # Rates: means over trials of each trial's share (what the gate bounds).
            "undetected_rate": p["undetected_share"] / t,
            "trials_with_undetected": p["trials_undetected"] / t,
            "movers": p["n_movers"],
            "unreached": p["n_unreached"],
            "unreached_rate": p["unreached_share"] / t,
            "trials_with_unreached": p["trials_unreached"] / t,
            # The radio's share of the recovery time: the last reached mover breaks off at
            # the detection delay plus its hops times the hop latency.
            "max_hops": p["max_hops"],
            "news_latency_mean_s": None if mean_hops is None
            else c.detection_delay + mean_hops * c.hop_latency_s,
            "trials_per_s": round(t / p["wall_s"], 1) if p["wall_s"] > 0 else None,
        }

    points = [point(p) for p in totals]
    sweep = config.comms.sweep
    return {
        "paper_bound_m": bound,
        "meets_paper_bound": config.comms.range_m >= bound,
        "transits": "not timed in the Monte Carlo (mcres scenario times them)",
        **points[0],
        "sweep": None if sweep is None else {"param": sweep.param, "points": points[1:]},
    }
