"""The Monte Carlo of sorties (SPEC 8): chunks of the engine's sortie program, folded into
fixed-size totals, and the ``mission`` block of ``summary.json``.

Trial ``t`` is ``fold_in(key(seed), t)`` as in a plain run (its t = 0 batch is the plain
run's failures, its lifetimes a stream of their own), so results do not depend on the chunk
size. Memory does not grow with the trials: per grid time a histogram of coverage and of
QoC, and loss times in one-second bins.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from ..engine.comms_sorties import heard_sorties_on
from ..engine.failures import build_failure_tables, sampler
from ..engine.mission import sorties_on
from ..engine.tables import Tables
from ..util.programs import saved_programs
from .model import Model
from .radio_mc import fold_sortie_radio, sortie_links, sortie_radio_summary
from .stats import mean_bounds, quantile_bounds, wilson_interval

#: Sample times over a sortie (both ends included) for the survival and coverage curves.
GRID_POINTS = 97

#: Coverage and QoC histograms per grid time: this many bins on [0, 1) plus one for exactly 1.
CURVE_BINS = 1000

#: Trials per engine call.
MISSION_CHUNK = 4096

#: Recovery times per event are histogrammed in bins of this many seconds (the last bin
#: holds everything from RECOVERY_BINS * RECOVERY_BIN_S on).
RECOVERY_BIN_S = 0.01
RECOVERY_BINS = 100_000


@dataclass
class MissionTotals:
    """Running totals of a run's sorties (integers, but for the float time integrals)."""

    duration: float
    n: int
    at: tuple = ()  # times (s) at which `surviving_at` counts the sorties that keep coverage
    grid: np.ndarray = None  # (G,) sample times, s
    trials: int = 0
    failures: int = 0
    failures_sq: int = 0
    events: int = 0
    lost: int = 0
    loss_s: float = 0.0  # sum of the (censored) loss times, s
    moves: np.ndarray = None  # (3,) promote, lend, lender-promote
    coverage_s: float = 0.0  # sums over trials of the time averages and of their squares
    coverage_sq: float = 0.0
    qoc_s: float = 0.0
    qoc_sq: float = 0.0
    surviving: np.ndarray = None  # (G,) trials whose plan still has full coverage at grid[g]
    loss_hist: np.ndarray = None  # loss times (censored at the duration) in 1 s bins
    coverage_hist: np.ndarray = None  # (G, CURVE_BINS + 1)
    qoc_hist: np.ndarray = None
    coverage_at: np.ndarray = None  # (G,) sums over trials of the covered weight at grid[g]
    quality_at: np.ndarray = None  # (G,) the same of the quality weight
    surviving_at: np.ndarray = None  # (len(at),)
    timed: bool = False  # movers fly (transit times), else instantaneous
    recovery_hist: np.ndarray = None  # per event, in RECOVERY_BIN_S bins (timed only)
    recovery_s: float = 0.0  # sum over events of the recovery times
    recovery_max: float = 0.0
    wall_s: float = 0.0
    timings: dict = field(default_factory=dict)
    radio: dict | None = None  # with comms: (SPEC 9), the radio's sums (sim/radio_mc.py)

    def __post_init__(self):
        G = GRID_POINTS
        self.grid = np.linspace(0.0, self.duration, G).astype(np.float32)
        self.moves = np.zeros(3, np.int64)
        self.surviving = np.zeros(G, np.int64)
        self.loss_hist = np.zeros(int(math.floor(self.duration)) + 1, np.int64)
        self.coverage_hist = np.zeros((G, CURVE_BINS + 1), np.int64)
        self.qoc_hist = np.zeros((G, CURVE_BINS + 1), np.int64)
        self.coverage_at = np.zeros(G, np.int64)
        self.quality_at = np.zeros(G, np.int64)
        self.surviving_at = np.zeros(len(self.at), np.int64)
        self.recovery_hist = np.zeros(RECOVERY_BINS + 1, np.int64)

    def add(self, rows: dict, total: int, top: int) -> None:
        """Fold one chunk's valid rows (numpy, per trial) in."""
        count = rows["n_failures"].astype(np.int64)
        self.trials += len(count)
        self.failures += int(count.sum())
        self.failures_sq += int((count**2).sum())
        self.events += int(rows["n_events"].sum())
        lost, loss = rows["lost"].astype(bool), rows["loss_time"].astype(np.float64)
        self.lost += int(lost.sum())
        self.loss_s += float(loss.sum())
        self.coverage_at += rows["coverage_at"].astype(np.int64).sum(axis=0)
        self.quality_at += rows["quality_at"].astype(np.int64).sum(axis=0)
        self.moves += rows["moves"].sum(axis=0)
        # The engine integrates losses: the averages are one minus them.
        cov, qoc = (1.0 - rows[k].astype(np.float64) / self.duration
                    for k in ("coverage_s", "qoc_s"))
        self.coverage_s += float(cov.sum())
        self.coverage_sq += float((cov**2).sum())
        self.qoc_s += float(qoc.sum())
        self.qoc_sq += float((qoc**2).sum())
        # A plan lost at `loss` lacks full coverage from then on (the grid includes t = loss).
        alive = ~lost[:, None] | (loss[:, None] > self.grid[None, :])
        self.surviving += alive.sum(axis=0)
        for k, when in enumerate(self.at):
            self.surviving_at[k] += int((~lost | (loss > when)).sum())
        if self.timed:
            self._add_recovery(rows["recovery"])
        seconds = np.minimum(np.floor(loss).astype(np.int64), len(self.loss_hist) - 1)
        self.loss_hist += np.bincount(seconds, minlength=len(self.loss_hist))
        for hist, key, scale in ((self.coverage_hist, "coverage_at", total),
                                 (self.qoc_hist, "quality_at", top)):
            # Exact integers: bin = floor(value * CURVE_BINS / scale), exactly 1 in the last.
            bins = (rows[key].astype(np.int64) * CURVE_BINS) // scale
            for g in range(bins.shape[1]):
                hist[g] += np.bincount(bins[:, g], minlength=CURVE_BINS + 1)


    def _add_recovery(self, recovery: np.ndarray) -> None:
        values = recovery[recovery >= 0].astype(np.float64)  # -1: past a sortie's last event
        if values.size:
            self.recovery_s += float(values.sum())
            self.recovery_max = max(self.recovery_max, float(values.max()))
            bins = np.minimum(np.floor(values / RECOVERY_BIN_S).astype(np.int64), RECOVERY_BINS)
            self.recovery_hist += np.bincount(bins, minlength=RECOVERY_BINS + 1)


def failure_inputs(model: Model) -> tuple:
    """What a sortie's failure times are drawn from: the sampler of the config's
    ``failures:`` batch, the packing's failure tables and the sampler's parameters."""
    fail, params = sampler([model.config.failures], model.packing.n_leaves)
    return fail, build_failure_tables(model.packing), params[0]


def failure_times(model: Model, trials, seed: int | None = None,
                  inputs: tuple | None = None) -> np.ndarray:
    """Each UAV's failure time (s; 0 for the t = 0 batch, +inf when it survives) in the
    sorties ``trials`` (indices) of ``model``'s config, drawn as the Monte Carlo draws them:
    a host's view of a few sorties (the report's example, ``mcres scenario --sortie``).
    ``inputs``: :func:`failure_inputs`, if made already."""
    from ..engine.mission import trial_times

    config = model.config
    seed = config.run.seed if seed is None else seed
    fail, ftables, params = failure_inputs(model) if inputs is None else inputs
    program = jax.jit(partial(trial_times, fail=fail))
    _, times = program(jax.random.key(seed), jnp.asarray(trials, jnp.int32), ftables, params,
                       duration=jnp.float32(config.mission.duration_s),
                       mtbf=jnp.float32(config.mission.mtbf_s))
    return np.asarray(jax.device_get(times))


def _flights(model: Model, cache, where=None):
    """The sortie's flight tables and level 1's phase (fixed: its grid index) when movers
    fly; ``(None, 0)`` without transit times. ``where``: the sharding the tables go on
    (None: the default device)."""
    if not model.timed:
        return None, 0
    from ..engine.flight import build_flight_tables
    from ..transits.sortie import phase_index
    from ..transits.sortie_tables import SortieTables

    motion = model.motion
    # Kept on the model: repeated runs (the bench, a notebook) build them once.
    tables = model.__dict__.get("_sortie_tables")
    if tables is None:
        tables = model.__dict__["_sortie_tables"] = SortieTables.build(motion, model.packing,
                                                                       cache)
    fixed = motion.failure_phase
    # The devices' copies too: the class table is 128 MB for UH, and putting it on two
    # devices took 0.2 s a run, a quarter of a bench pass of 2,048 sorties. One placement
    # is kept, as (where, tables): a second would double the memory.
    placed = model.__dict__.get("_sortie_flights")
    if placed is None or placed[0] != where:
        placed = model.__dict__["_sortie_flights"] = (
            where, build_flight_tables(model.packing, model.tables, tables, where))
    return placed[1], 0 if fixed is None else phase_index(motion, fixed)


def _sorties(tables, ftables, params, key, index, duration, mtbf, grid, flights, phase, *,
             fail, mesh, random_phase):
    """:func:`~mcres.engine.mission.sorties_on`'s rows as a dict: the form of a function
    of its arrays that :class:`~mcres.util.programs.SavedPrograms` saves."""
    return sorties_on(mesh, fail, random_phase)(tables, ftables, params, key, index, duration,
                                                mtbf, grid, flights, phase)._asdict()


def run_mission(model: Model, trials: int | None = None, seed: int | None = None,
                chunk_size: int = MISSION_CHUNK, progress=None, at: tuple = (),
                cache=None, config=None) -> MissionTotals:
    """Every sortie of ``model``'s config (``mission:`` set): totals for the summary (and
    the sorties still fully covered at the times ``at``, for the gate). With transitions,
    movers fly: their class tables are built first (or read from the cache folder
    ``cache``, :mod:`mcres.util.cache`, and left there; None: no cache). ``config``: a
    design point's own config run on ``model`` (its mission:, failures: and comms: may
    differ from the model's; :func:`design_missions`)."""
    config = model.config if config is None else config
    mission = config.mission
    trials = config.run.trials if trials is None else trials
    seed = config.run.seed if seed is None else seed
    tables: Tables = model.tables
    n = model.packing.n_leaves
    fail, params = sampler([config.failures], n)
    ftables = build_failure_tables(model.packing)
    # Over radio links (SPEC 9) the sorties' transits are instantaneous (not timed yet).
    radio = config.comms is not None
    totals = MissionTotals(mission.duration_s, n, tuple(at), timed=model.timed and not radio)
    top = tables.total_weight * 2 ** (tables.levels - 1)
    size = min(chunk_size, 1 << max(0, (trials - 1).bit_length()))
    # Each local device (one per core on CPU) runs its own slice of a chunk: one program
    # over the devices (shard_map). A slice's trials keep their indices, so the device
    # count changes no result.
    devices = jax.local_devices()
    parts = math.gcd(size, len(devices))
    mesh = Mesh(np.asarray(devices[:parts]), ("trials",))
    t_tables = time.perf_counter()
    flights, phase = (None, 0) if radio else _flights(model, cache, NamedSharding(mesh, P()))
    if flights is not None:
        totals.timings["flight_tables"] = round(time.perf_counter() - t_tables, 3)
    random_phase = flights is not None and model.motion.failure_phase is None
    first = (tables, ftables, params[0], jax.random.key(seed))
    rest = (jnp.float32(mission.duration_s), jnp.float32(mission.mtbf_s),
            jnp.asarray(totals.grid))
    if radio:
        radio_program = heard_sorties_on(mesh, fail)
        program = lambda *args: radio_program(*args)._asdict()  # noqa: E731
        first = (tables, *sortie_links(model, config.comms)) + first[1:]
    else:
        # With a cache folder the program is traced and lowered once per machine
        # (mcres.util.programs): 2.2 and 1.0 s of a warm uh_sortie_flights run.
        static = dict(fail=fail, mesh=mesh, random_phase=random_phase)
        saved = saved_programs(cache)
        program = ((lambda *args: _sorties(*args, **static)) if saved is None
                   else (lambda *args: saved.call(_sorties, args, static)))
        rest += (flights, jnp.int32(phase))
    first, rest = jax.device_put((first, rest), NamedSharding(mesh, P()))
    split = NamedSharding(mesh, P("trials"))
    t0 = time.perf_counter()
    for start in range(0, trials, size):
        index = jax.device_put(np.arange(start, start + size, dtype=np.int32), split)
        rows = jax.device_get(program(*first, index, *rest))
        if "compile" not in totals.timings:
            totals.timings["compile"] = round(time.perf_counter() - t0, 3)
        valid = min(size, trials - start)
        if "missing" in rows and rows["missing"][:valid].any():  # the classes are enumerated from the packing
            raise RuntimeError("a sortie's mover has no arrival table (a bug in mcres)")
        totals.add({k: v[:valid] for k, v in rows.items()}, tables.total_weight, top)
        if config.comms is not None:
            fold_sortie_radio(totals, {k: v[:valid] for k, v in rows.items()})
        if progress is not None:
            progress(valid)
    totals.wall_s = time.perf_counter() - t0
    return totals


def _loss_quantile(hist: np.ndarray, q: float) -> float:
    """The ``q`` quantile of the censored loss times, seconds (rounded down to 1 s)."""
    cum = np.cumsum(hist)
    return float(np.searchsorted(cum, q * cum[-1], side="left"))


def _curve_quantile(hist: np.ndarray, q: float) -> float:
    cum = np.cumsum(hist)
    return float(np.searchsorted(cum, q * cum[-1], side="left")) / CURVE_BINS


def mission_summary(config, totals: MissionTotals, total: int, top: int) -> dict:
    """The ``mission`` block of ``summary.json`` (SPEC 8)."""
    m, t = config.mission, totals.trials
    p = 1 - math.exp(-m.duration_s / m.mtbf_s)
    low, high = wilson_interval(totals.surviving / t, t)
    times = [float(g) for g in totals.grid]

    def curve(sums, hist, scale):
        """Mean (exact) with the 5 % and 95 % quantiles (to 1e-3, rounded down)."""
        return {"time_s": times, "mean": [float(v / (scale * t)) for v in sums],
                "p05": [_curve_quantile(h, 0.05) for h in hist],
                "p95": [_curve_quantile(h, 0.95) for h in hist]}

    def mean(value, sq):
        # Two-sided 95 %: each one-sided bound at 97.5 %.
        lo, hi = mean_bounds(value, sq, t, 0.975, 0.0, 1.0)
        return {"mean": value / t, "ci": [float(lo), float(hi)]}

    return {
        "duration_s": m.duration_s,
        "mtbf_s": m.mtbf_s,
        "trials": t,
        "transits": "timed" if totals.timed else "instantaneous",
        "failures_mean": totals.failures / t,
        "failures_expected_lifetimes": totals.n * p,
        "events_mean": totals.events / t,
        "moves_mean": {k: float(v / t) for k, v in
                       zip(("promote", "lend", "lender-promote"), totals.moves)},
        "coverage_mean": mean(totals.coverage_s, totals.coverage_sq),
        "qoc_mean": mean(totals.qoc_s, totals.qoc_sq),
        "loss_time": {
            "lost_fraction": totals.lost / t,
            "restricted_mean": totals.loss_s / t,
            "p05": _loss_quantile(totals.loss_hist, 0.05),
            "p05_ci": _loss_p05_interval(totals),
            "p50": _loss_quantile(totals.loss_hist, 0.50),
        },
        "survival": {"time_s": times, "fraction": [float(s / t) for s in totals.surviving],
                     "ci_low": [float(v) for v in low], "ci_high": [float(v) for v in high]},
        "coverage_over_time": curve(totals.coverage_at, totals.coverage_hist, total),
        "qoc_over_time": curve(totals.quality_at, totals.qoc_hist, top),
        "recovery_time": _recovery(totals) if totals.timed else None,
        "trials_per_s": round(t / totals.wall_s, 1) if totals.wall_s > 0 else None,
        **({} if totals.radio is None else {"comms": sortie_radio_summary(totals.radio, t)}),
    }


def _loss_p05_interval(totals: MissionTotals) -> list[float]:
    """Two-sided 95 % interval of the loss time's 5 % quantile (seconds): the gate's
    order-statistic bounds (``loss_time_p05``), each side at 97.5 %."""
    j = np.arange(len(totals.loss_hist), dtype=float)
    _, low, high = quantile_bounds(totals.loss_hist, 0.05, 0.975, j,
                                   np.minimum(j + 1, totals.duration))
    return [float(low), float(high)]


def _recovery(totals: MissionTotals) -> dict:
    """Recovery time over the sorties' events (the latest arrival minus the event's time, 0
    where nobody moved), seconds; quantiles to RECOVERY_BIN_S, rounded down."""
    events = int(totals.recovery_hist.sum())
    if not events:
        return {"events": 0, "mean": None, "p50": None, "p95": None, "max": None}
    q = lambda p: _loss_quantile(totals.recovery_hist, p) * RECOVERY_BIN_S  # noqa: E731
    return {"events": events, "mean": totals.recovery_s / events, "p50": round(q(0.5), 6),
            "p95": round(q(0.95), 6), "max": totals.recovery_max}


def design_missions(config, plan, cache=None) -> dict:
    """The ``mission`` block of a design sweep (:class:`mcres.sim.design.DesignPlan`): the
    headline's sorties, then under ``sweep`` one block per point, each with its swept
    ``values``, every point's sorties on its own config (its ``mission.mtbf_s``, say).

    Points that differ only in ``mission:`` share one model (:func:`mcres.sim.design.model_key`)
    and so its sortie class tables, and they share one compiled program: the duration and
    the MTBF are traced arguments and the time grid has GRID_POINTS times whatever the
    duration, so no shape changes between them.
    """
    blocks, done = [], {}
    for d in plan.points:
        # The headline repeated as a sweep value (uh_sortie_mtbf.yaml's 4,000 s) runs once:
        # the same model and settings give the same sorties.
        key = (id(d.model), d.config.model_dump_json(exclude={"name", "sweep", "expect"}))
        if key not in done:
            tables = d.model.tables
            done[key] = mission_summary(
                d.config, run_mission(d.model, cache=cache, config=d.config),
                tables.total_weight, tables.total_weight * 2 ** (tables.levels - 1))
        blocks.append(done[key])
    axes = ", ".join(a.param for a in config.sweep_axes)
    points = [{"values": dict(d.values), **b} for d, b in zip(plan.points[1:], blocks[1:])]
    return {**blocks[0], "sweep": {"param": axes, "points": points}}
