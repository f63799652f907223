"""The Monte Carlo of failures learnt over radio links (SPEC 9), and the ``comms`` block of
``summary.json``.

A pass of its own beside the plain points (as the sorties of SPEC 8 are): the same trials
(trial ``t`` draws its failures from ``fold_in(key(seed), t)``, so a plain point and its
comms point see the same failed sets), run through detection, the rules on the detected
failures and relay (:func:`mcres.engine.comms.run_heard`). A ``sweep:`` over any parameter
(``comms.range_m`` among them) gives every point its own config and so its own radio
estimates; every point's neighbour table has the width of the widest, so the program
compiles once for a sweep whose packing does not change.

With transitions, every reached mover breaks off when the news reaches it, at level 1's
phase then, and joins its destination in phase: its flight time is read from arrival tables
of every grid phase (:class:`~mcres.transits.classes.ClassTables` of a random failure
phase, shared by the points of one motion), the phase steps quantised to the grid
(:func:`mcres.engine.comms.hop_schedule`). Recovery time is counted from the failure.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.comms import (
    CommsTables,
    heard_times,
    hop_schedule,
    neighbour_table,
    run_heard,
)
from ..engine.comms_sorties import radio_links
from ..engine.failures import build_failure_tables, sampler
from ..engine.rules import recover_batch
from ..transits.classes import ClassTables, build_mover_tables
from .accumulator import TIME_BIN_MS, _add_hist
from .model import Model
from .radio import paper_bound
from .stats import time_quantile, wilson_interval

#: Trials per engine call of the comms pass.
COMMS_CHUNK = 1024


class RadioTables:
    """What the comms pass reuses across the points of a sweep: one arrival table per motion
    (every grid phase a row), so a sweep over the radio tabulates each class once."""

    def __init__(self):
        self._classes: dict = {}

    def classes(self, model: Model) -> ClassTables:
        motion = dataclasses.replace(model.motion, failure_phase=None)
        key = (motion, model.packing.levels)
        if key not in self._classes:
            self._classes[key] = ClassTables(motion, model.packing.levels)
        return self._classes[key]


def _empty_totals() -> dict:
    return {"trials": 0, "success": 0, "covered_weight": 0, "n_failed": 0,
            "n_undetected": 0, "trials_undetected": 0, "n_movers": 0, "n_unreached": 0,
            "trials_unreached": 0, "max_hops": 0, "hops_sum": 0, "hops_trials": 0,
            "undetected_share": 0.0, "undetected_share_sq": 0.0,
            "unreached_share": 0.0, "unreached_share_sq": 0.0,
            "timed": False, "time_ms": 0, "time_sq": 0, "distance_dm": 0,
            "time_hist": np.zeros(1, np.int64)}


def run_comms(model: Model, trials: int | None = None, seed: int | None = None,
              chunk_size: int = COMMS_CHUNK, comms=None, width: int | None = None,
              radio: RadioTables | None = None, failures=None, times: bool = True) -> dict:
    """Totals of one comms setting (default the model's ``comms:``) over ``trials``: sums over
    the trials (integers, the per-trial undetected and unreached shares with their squares,
    and with transitions the recovery times from the failure and their histogram).
    ``width``: the neighbour table's (a sweep passes its widest, for one compile);
    ``failures``: a failure setting other than the model's (a design point's); ``times``:
    whether to time the transits (a timed config's, unless the caller needs none)."""
    config = model.config
    comms = config.comms if comms is None else comms
    failures = config.failures if failures is None else failures
    trials = config.run.trials if trials is None else trials
    seed = config.run.seed if seed is None else seed
    packing, n = model.packing, model.packing.n_leaves
    fail, params = sampler([failures], n)
    ftables = build_failure_tables(packing)
    ct = CommsTables(jnp.asarray(neighbour_table(packing, config.vehicle, comms.range_m, width)))
    timing = _Timing(model, comms, radio or RadioTables()) if times and model.timed else None
    size = min(chunk_size, 1 << max(0, (trials - 1).bit_length()))
    key = jax.random.key(seed)
    sums = _empty_totals()
    t0 = time.perf_counter()
    for start in range(0, trials, size):
        index = jnp.arange(start, start + size, dtype=jnp.int32)
        extra = {} if timing is None else timing.engine_args()
        rows = jax.device_get(run_heard(model.tables, ct, ftables, params[0], key, index,
                                        fail=fail, recover=recover_batch, **extra))
        if timing is not None:
            rows.update(timing.times(rows))
        valid = min(size, trials - start)
        rows = {k: np.asarray(v[:valid]).astype(np.int64) for k, v in rows.items()
                if k not in ("codes", "hops", "row")}
        _fold(sums, rows)
    sums["wall_s"] = time.perf_counter() - t0
    return {"comms": comms, **sums}


class _Timing:
    """The transit times of one comms setting: the engine's arguments and the host's part
    (tabulate the rows the chunk's movers need, then read them)."""

    def __init__(self, model: Model, comms, radio: RadioTables):
        self.classes = radio.classes(model)
        self.movers = build_mover_tables(model.packing, model.tables)
        motion = model.motion
        self.N = motion.phase_grid
        breaks, steps = hop_schedule(motion, comms.detection_delay, comms.hop_latency_s,
                                     model.packing.n_leaves)
        self.breaks, self.steps = jnp.asarray(breaks, jnp.float32), jnp.asarray(steps)
        self.host_steps = steps
        self.speed = motion.speed
        phi0 = motion.failure_phase
        self.random = phi0 is None
        # A fixed failure phase is taken to the grid, where the tables' rows are.
        self.row0 = 0 if self.random else int(np.rint(phi0 * self.N / (2 * np.pi))) % self.N

    def engine_args(self) -> dict:
        return dict(movers=self.movers, row0=self.row0, phase_grid=self.N,
                    random_phase=self.random)

    def times(self, rows: dict) -> dict:
        codes, hops, row = rows["codes"], rows["hops"], np.asarray(rows["row"])
        flat_codes, flat_rows = [], []
        for c, h in zip(codes, hops):
            c, h = np.asarray(c), np.asarray(h)
            at = c >= 0
            flat_codes.append(c[at])
            flat_rows.append(((row[:, None] + self.host_steps[0][h]) % self.N)[at])
        flat_codes = np.concatenate(flat_codes)
        if len(flat_codes):
            self.classes.fill(flat_codes[:, None], np.concatenate(flat_rows))
        pool, index, lookup = self.classes.device()
        out = jax.device_get(heard_times(pool, index, lookup, tuple(codes), tuple(hops),
                                         jnp.asarray(row), self.breaks, self.steps,
                                         phase_grid=self.N, speed=self.speed))
        assert not out.pop("missing").any()  # every row was tabulated just above
        return out


def _fold(sums: dict, rows: dict) -> None:
    """Add one chunk's valid per-trial rows to the totals."""
    sums["trials"] += len(rows["success"])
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
    if "recovery_ms" in rows:  # as the plain points' accumulator folds them
        ms = rows["recovery_ms"]
        sums["timed"] = True
        sums["time_ms"] += int(ms.sum())
        sums["time_sq"] += int((ms * ms).sum())
        sums["distance_dm"] += int(rows["distance_dm"].sum())
        sums["time_hist"] = _add_hist(sums["time_hist"], np.bincount(ms // TIME_BIN_MS))


def design_comms(plan, trials: int, seed: int) -> list[dict]:
    """Totals of every point of a design sweep (:class:`mcres.sim.design.DesignPlan`), headline
    first, each on its own config's ``comms:``; one table width per packing."""
    radio = RadioTables()
    widths: dict[int, int] = {}
    for d in plan.points:
        w = neighbour_table(d.model.packing, d.config.vehicle, d.config.comms.range_m).shape[1]
        widths[id(d.model.packing)] = max(widths.get(id(d.model.packing), 1), w)
    out = []
    for d in plan.points:
        # A group's model differs from its points' configs in failures and comms at most
        # (sim.design.model_key): both are passed as the point has them.
        totals = run_comms(d.model, trials, seed, comms=d.config.comms,
                           width=widths[id(d.model.packing)], radio=radio,
                           failures=d.config.failures)
        out.append({**totals, "values": dict(d.values)})
    return out


def comms_summary(config, totals: list[dict], total_weight: int, param: str | None = None) -> dict:
    """The ``comms`` block of ``summary.json`` (SPEC 9): the headline point's estimates, and
    with a sweep (``param``: its axis, e.g. ``comms.range_m``) one entry per sweep point."""
    bound = paper_bound(config)
    points = [_point(p, bound, total_weight) for p in totals]
    return {
        "paper_bound_m": bound,
        "meets_paper_bound": config.comms.range_m >= bound,
        "transits": "timed from each mover's break-off" if points[0]["timed"]
        else "none (transitions off)",
        **points[0],
        "sweep": None if len(points) == 1 else {"param": param, "points": points[1:]},
    }


def _point(p: dict, bound: float, total_weight: int) -> dict:
    c, t = p["comms"], p["trials"]
    low, high = wilson_interval(p["success"] / t, t)
    mean_hops = p["hops_sum"] / p["hops_trials"] if p["hops_trials"] else None
    out = {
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
        "timed": p["timed"],
        "trials_per_s": round(t / p["wall_s"], 1) if p["wall_s"] > 0 else None,
    }
    if "values" in p:
        out["values"] = p["values"]
    if p["timed"]:  # SPEC 9: from the failure, so detection and relay are in it
        out["recovery_time"] = {
            "mean": p["time_ms"] / t / 1000,
            **{f"p{round(q * 100):02d}": time_quantile(p["time_hist"], q)
               for q in (0.05, 0.5, 0.95)}}
        out["distance_mean"] = p["distance_dm"] / t / 10
    return out


def sortie_links(model: Model, comms=None) -> tuple:
    """What :func:`mcres.engine.comms_sorties.run_heard_sorties` adds to a sortie program's
    arguments (after ``tables``): the links between seats, the radio range and the detection
    delay; ``comms``: a design point's own radio (default the model's)."""
    comms = model.config.comms if comms is None else comms
    links = radio_links(model.packing, model.config.vehicle, model.tables, comms.range_m)
    return links, jnp.float32(comms.range_m), jnp.float32(comms.detection_delay)


def fold_sortie_radio(totals, rows: dict) -> None:
    """Add one chunk's radio counts of sorties to ``totals.radio``."""
    sums = totals.radio or {"failures": 0, "undetected": 0, "movers": 0, "unreached": 0,
                            "trials_undetected": 0, "trials_unreached": 0}
    for name in ("undetected", "movers", "unreached"):
        sums[name] += int(np.asarray(rows[f"n_{name}"]).astype(np.int64).sum())
    sums["failures"] += int(np.asarray(rows["n_failures"]).astype(np.int64).sum())
    sums["trials_undetected"] += int((np.asarray(rows["n_undetected"]) > 0).sum())
    sums["trials_unreached"] += int((np.asarray(rows["n_unreached"]) > 0).sum())
    totals.radio = sums


def sortie_radio_summary(sums: dict, trials: int) -> dict:
    """The ``mission.comms`` block: what the radio missed over the sorties."""
    return {
        "undetected": sums["undetected"], "unreached": sums["unreached"],
        "movers": sums["movers"],
        "undetected_share": sums["undetected"] / max(sums["failures"], 1),
        "unreached_share": sums["unreached"] / max(sums["movers"], 1),
        "trials_with_undetected": sums["trials_undetected"] / trials,
        "trials_with_unreached": sums["trials_unreached"] / trials,
        "transits": "instantaneous (hop latency does not enter coverage)",
    }
