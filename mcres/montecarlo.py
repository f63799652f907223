"""The Monte-Carlo driver (SPEC 5): trial keys, chunks, streaming accumulators, sweeps.

Trial ``t`` uses ``fold_in(key(seed), t)`` at every sweep point, so the points share their
random numbers (smoother curves) and nothing depends on the chunk size. Each chunk is one call
of a function jitted once per packing and model; it returns per-trial integers that the host
folds into fixed-size accumulators, so memory does not grow with the number of trials.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import partial
from typing import Callable, Iterable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .config import ConfigError, KOfN
from .failures import FailureTables, build_failure_tables, sampler
from .recovery import MAPPED_LANES, Tables, recover
from .scenario import Planner
from .transitions import (PHASE_SALT, ClassTables, build_mover_tables, chunk_times,
                          codes_times, distinct_first, level_codes)

#: QoC and coverage histograms have this many bins on [0, 1) plus one for exactly 1, so
#: quantiles are reported to 1e-4, rounded down.
HIST_BINS = 10_000
#: Recovery times are binned in 10 ms steps for their quantiles (reported rounded down).
TIME_BIN_MS = 10
KINDS = ("promote", "lend", "lender-promote")


@dataclass
class Accumulator:
    """Running totals of one sweep point; integers only, so merging is exact."""

    levels: int
    n_leaves: int
    trials: int = 0
    success: int = 0
    failed: int = 0
    level_count: np.ndarray = None  # (L,) sum of UAVs per level
    level_sq: np.ndarray = None  # (L,) sum of squared UAVs per level (for intervals)
    top_level: np.ndarray = None  # (L,) trials whose highest level is l (index l-1)
    moves: np.ndarray = None  # (3,) by KINDS
    covered_weight: int = 0
    quality_weight: int = 0
    quality_sq: int = 0  # sum of squared quality_weight, exact (for intervals on the mean)
    covered_sq: int = 0  # sum of squared covered_weight, exact
    total_weight: int = 0  # the weights' unit: coverage = covered_weight / total_weight
    qoc_hist: np.ndarray = None  # (HIST_BINS + 1,)
    coverage_hist: np.ndarray = None
    leaf_uncovered: np.ndarray = None  # (n,) trials that left each leaf uncovered
    leaf_high: np.ndarray = None  # (n,) trials that served each leaf only from level >= 2
    timed: bool = False  # the trials carry transit times (SPEC 6)
    time_ms: int = 0  # sum of recovery times, milliseconds (each trial's rounded to 1 ms)
    time_sq: int = 0  # sum of their squares, ms^2, exact
    distance_dm: int = 0  # sum of distances flown, decimetres
    time_hist: np.ndarray = None  # recovery times in TIME_BIN_MS bins, grown as needed
    trace: list = field(default_factory=list)  # (trials, successes) after each chunk

    def __post_init__(self):
        L, n = self.levels, self.n_leaves
        zeros = lambda k: np.zeros(k, dtype=np.int64)  # noqa: E731
        for name, size in [("level_count", L), ("level_sq", L), ("top_level", L), ("moves", 3),
                           ("qoc_hist", HIST_BINS + 1), ("coverage_hist", HIST_BINS + 1),
                           ("leaf_uncovered", n), ("leaf_high", n), ("time_hist", 1)]:
            if getattr(self, name) is None:
                setattr(self, name, zeros(size))

    def add(self, rows: dict, leaf_uncovered: np.ndarray, leaf_high: np.ndarray,
            total_weight: int) -> None:
        """Fold one chunk's valid per-trial rows into the totals."""
        L = self.levels
        self.trials += len(rows["success"])
        self.success += int(rows["success"].sum())
        self.failed += int(rows["n_failed"].sum())
        levels = rows["levels"].astype(np.int64)
        self.level_count += levels.sum(axis=0)
        self.level_sq += (levels**2).sum(axis=0)
        self.top_level += np.bincount(rows["top_level"] - 1, minlength=L)[:L]
        self.moves += rows["moves"].sum(axis=0)
        covered = rows["covered_weight"].astype(np.int64)
        quality = rows["quality_weight"].astype(np.int64)
        self.covered_weight += int(covered.sum())
        self.quality_weight += int(quality.sum())
        self.quality_sq += _sum_of_squares(quality)
        self.covered_sq += _sum_of_squares(covered)
        self.total_weight = total_weight
        self.qoc_hist += np.bincount(quality * HIST_BINS // (total_weight << (L - 1)),
                                     minlength=HIST_BINS + 1)
        self.coverage_hist += np.bincount(covered * HIST_BINS // total_weight,
                                          minlength=HIST_BINS + 1)
        self.leaf_uncovered += leaf_uncovered
        self.leaf_high += leaf_high
        if "recovery_ms" in rows:
            self.timed = True
            ms = rows["recovery_ms"].astype(np.int64)
            self.time_ms += int(ms.sum())
            self.time_sq += _sum_of_squares(ms)
            self.distance_dm += int(rows["distance_dm"].astype(np.int64).sum())
            self.time_hist = _add_hist(self.time_hist, np.bincount(ms // TIME_BIN_MS))
        self.trace.append((self.trials, self.success))

    def merge(self, later: "Accumulator") -> None:
        """Add the totals of ``later``, which ran the trial indices right after these."""
        offset = (self.trials, self.success)
        for name, value in vars(later).items():
            if name == "trace":
                self.trace += [(t + offset[0], s + offset[1]) for t, s in value]
            elif name == "time_hist":
                self.time_hist = _add_hist(self.time_hist, value)
            elif name == "timed":
                self.timed = self.timed or value
            elif name not in ("levels", "n_leaves", "total_weight"):
                setattr(self, name, getattr(self, name) + value)
        self.total_weight = self.total_weight or later.total_weight

    @property
    def qoc_sq(self) -> float:
        """Sum over trials of QoC squared."""
        return self.quality_sq / (self.total_weight << (self.levels - 1)) ** 2

    @property
    def coverage_sq(self) -> float:
        """Sum over trials of coverage squared."""
        return self.covered_sq / self.total_weight**2


def _add_hist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The sum of two histograms of the same bins and possibly different lengths."""
    out = np.zeros(max(len(a), len(b)), dtype=np.int64)
    out[: len(a)] += a
    out[: len(b)] += b
    return out


def _sum_of_squares(values: np.ndarray) -> int:
    """Exact sum of squares of values below 2^31, as a Python int (int64 would overflow)."""
    hi, lo = values >> 16, values & 0xFFFF
    return (int((hi * hi).sum()) << 32) + (int((hi * lo).sum()) << 17) + int((lo * lo).sum())


@dataclass
class Point:
    """One failure setting and what its trials gave."""

    params: dict
    acc: Accumulator


@partial(jax.jit, static_argnames=("fail", "phase_grid", "random_phase", "speed", "mesh", "batch"))
def run_chunk(tables: Tables, ftables: FailureTables, params: dict, key: jax.Array,
              index: jax.Array, trials: jax.Array, movers=None, arrivals=None, *, fail: Callable,
              phase_grid: int = 0, random_phase: bool = False, speed: float = 0.0, mesh=None,
              batch: int | None = None):
    """The trials ``index`` (those ``< trials`` count): per-trial rows and per-leaf totals.

    Jitted once per table shapes, failure model and chunk size; every argument but ``fail`` is
    traced, so new seeds, sweep values and configs of the same shape reuse the program.

    With a ``mesh`` (a 1-D :class:`jax.sharding.Mesh` over axis ``"trials"``), each device runs
    its slice of ``index`` as a program of its own (``shard_map``) and only the per-leaf totals
    are summed across devices. Partitioned by plain sharded ``jit`` instead, the lending loops'
    stop test spans the whole chunk, so the devices meet every loop step, and two CPU devices
    ran no faster than one.

    With ``movers`` (:class:`mcres.transitions.MoverTables`), also what the transit times
    need: every mover's class code per level and each trial's failure phase (an index on the
    phase grid). With ``arrivals`` too (the fixed-shape view of
    :meth:`mcres.transitions.ClassTables.device`), also the transit times from those tables
    (``"times"``; where one is ``missing``, tabulate and call
    :func:`mcres.transitions.codes_times` on the whole tables).
    """
    options = dict(fail=fail, phase_grid=phase_grid, random_phase=random_phase, speed=speed,
                   batch=batch)
    args = (tables, ftables, params, key, index, trials, movers, arrivals)
    if mesh is None:
        return _chunk(*args, axis=None, **options)
    P = PartitionSpec
    split = P("trials")
    timing = None
    if movers is not None:
        timing = {"codes": split, "row": split}
        if arrivals is not None:
            timing["times"] = split
    local = jax.shard_map(partial(_chunk, axis="trials", **options), mesh=mesh,
                          in_specs=(P(),) * 4 + (split,) + (P(),) * 3,
                          out_specs=(split, P(), P(), timing), check_vma=False)
    return local(*args)


def _chunk(tables, ftables, params, key, index, trials, movers, arrivals, *, fail, phase_grid,
           random_phase, speed, batch, axis):
    """:func:`run_chunk` on one device's trials; totals are summed over mesh ``axis``.

    The trials go through in batches of :func:`batch_size` (a loop over batches, each batch
    vectorised): a small batch's state stays in cache, and its lending and timing loops run
    only as long as its own busiest trial.
    """
    size = index.shape[0]
    step = math.gcd(size, batch or batch_size(tables, size))

    # The draws, for the whole slice at once: their loops (Floyd's steps) launch many small
    # kernels, which a small batch would not amortise.
    keys = jax.vmap(partial(jax.random.fold_in, key))(index)
    failed = jax.vmap(lambda k: fail(k, ftables, params))(keys)
    phase = (jax.vmap(lambda k: jax.random.randint(jax.random.fold_in(k, PHASE_SALT), (), 0,
                                                   phase_grid))(keys)
             if random_phase else jnp.zeros(size, jnp.int32))

    def movers_of(out):
        """Per level, the batch's mover codes and distinct codes; a level no trial of the
        batch reaches skips the work (at 19 losses on UH, levels 3 and 4: a tenth of a timed
        run)."""
        parts = []
        for k, level in enumerate(range(2, tables.levels + 1)):
            def of_level(occupant, k=k, level=level):
                codes = jax.vmap(partial(level_codes, movers, k))(occupant)
                return (codes, *jax.vmap(partial(distinct_first, level=level))(codes))

            occupant = out.occupant[k]
            # No mover: codes and distinct codes -1, counts 0.
            empty = tuple(jnp.full(part.shape, fill, part.dtype) for part, fill in
                          zip(jax.eval_shape(of_level, occupant), (-1, -1, 0, 0)))
            parts.append(jax.lax.cond((occupant >= 0).any(), of_level, lambda _, e=empty: e,
                                      occupant))
        return tuple(tuple(part) for part in zip(*parts))

    def one_batch(args):
        index, failed, row = args
        out = jax.vmap(lambda f: recover(tables, f, trace=False)[0])(failed)
        moved = None if movers is None else movers_of(out)
        valid = (index < trials)[:, None]
        leaf_level = out.leaf_level.reshape(step, -1)  # (step, level-1 grid positions)
        # Count over the trials first; the leaves are picked out once, at the end.
        counts = (((leaf_level == 0) & valid).sum(axis=0, dtype=jnp.int32),
                  ((leaf_level >= 2) & valid).sum(axis=0, dtype=jnp.int32))
        rows = {name: getattr(out, name) for name in
                ("success", "n_failed", "levels", "top_level", "moves",
                 "covered_weight", "quality_weight")}
        if moved is None:
            return rows, counts, None
        codes, distinct, multiplicity, count = moved
        # Only the codes go out, for the host to tabulate what a chunk misses (the distinct
        # codes and their counts as well cost a twentieth of a timed UH run in output writes).
        timing = {"codes": codes, "row": row}
        if arrivals is not None:
            # In the same program: no second dispatch, no round trip of the codes.
            timing["times"] = chunk_times(*arrivals, distinct, multiplicity, count, row,
                                          phase_grid=phase_grid, random_phase=random_phase,
                                          speed=speed)
        return rows, counts, timing

    batches = lambda x: x.reshape((size // step, step) + x.shape[1:])  # noqa: E731
    rows, counts, timing = jax.lax.map(one_batch, (batches(index), batches(failed), batches(phase)))
    trials_first = lambda x: x.reshape((size,) + x.shape[2:])  # noqa: E731
    rows = jax.tree.map(trials_first, rows)
    total = (lambda x: x) if axis is None else partial(jax.lax.psum, axis_name=axis)
    uncovered, high = (total(c.sum(axis=0))[tables.leaf_pos] for c in counts)
    if timing is None:
        return rows, uncovered, high, None
    return rows, uncovered, high, jax.tree.map(trials_first, timing)


#: Trials per batch are chosen so that a batch's level-1 grids hold about this many positions:
#: 32 UH trials (16 and 32 ran rules-only UH at 481-507k trials/s, 128 at 443-466k, in
#: interleaved runs on the 2-core dev VM).
BATCH_POSITIONS = 8192


def batch_size(tables: Tables, size: int) -> int:
    """Trials per batch in a chunk of ``size``: the largest power of two whose grids hold at
    most ``BATCH_POSITIONS`` positions (at least ``MAPPED_LANES``, see :mod:`mcres.recovery`),
    cut down to a power of two that divides ``size``."""
    want = max(MAPPED_LANES, BATCH_POSITIONS // tables.exists[0].size)
    return math.gcd(size, 1 << (want.bit_length() - 1))


#: Engine memory per trial and level-1 grid position, bytes: about 38 measured on
#: configs/large.yaml (peak RSS over chunk sizes), with a margin.
BYTES_PER_GRID_LEAF = 64


def chunk_for_memory(tables: Tables, memory_mb: int) -> int:
    """The largest power-of-two chunk whose engine state fits in ``memory_mb``."""
    fit = max(1, memory_mb * 2**20 // (BYTES_PER_GRID_LEAF * tables.exists[0].size))
    return 1 << (fit.bit_length() - 1)


class Simulator:
    """Runs the Monte-Carlo trials of one config, every sweep point, chunk by chunk."""

    def __init__(self, planner: Planner, chunk_size: int | None = None, devices: list | None = None):
        self.planner = planner
        config = planner.config
        # A big area must not take a chunk that outgrows the memory it may use.
        self.chunk_size = min(chunk_size or config.run.chunk_size,
                              chunk_for_memory(planner.tables, config.run.memory_mb))
        if chunk_size is None:
            # Even chunks: the fewest that hold the run, each rounded up to a multiple of 256,
            # so 10,000 trials run as two chunks of 5,120, not two of 8,192.
            chunks = -(-config.run.trials // self.chunk_size)
            even = -(-config.run.trials // chunks)
            self.chunk_size = min(self.chunk_size, -(-even // 256) * 256)
        self.sharding = self.mesh = self._replicated = None
        self.batch = None  # trials per batch inside a chunk (None: batch_size's choice)
        if devices is not None and len(devices) > 1:
            # Shard the trial axis over a 1-D mesh; every device gets an equal slice.
            self.mesh = Mesh(np.asarray(devices), ("trials",))
            self.sharding = NamedSharding(self.mesh, PartitionSpec("trials"))
            self.chunk_size = -(-self.chunk_size // len(devices)) * len(devices)
        n = planner.packing.n_leaves
        self.points = config.failure_points()
        for p, where in zip(self.points, ["failures.k"] + ["sweep.values"] * len(self.points)):
            if isinstance(p, KOfN) and p.k > n:
                raise ConfigError(where, f"k = {p.k} is above the fleet size {n}")
        self.fail, self.params = sampler(self.points, n)
        self.ftables = build_failure_tables(planner.packing)
        self.compile_s = None
        self.classes = self.movers = None
        self.timing = {}  # the transit times' static options (see run_chunk)
        if planner.timed:
            self.movers = build_mover_tables(planner.packing, planner.tables)
            self.classes = ClassTables(planner.motion, planner.packing.levels)
            motion = planner.motion
            self.timing = dict(phase_grid=motion.phase_grid,
                               random_phase=motion.failure_phase is None, speed=motion.speed)
        self.tables = planner.tables
        if self.mesh is not None:
            # Every device holds its own copy of the tables, made once: arrays on one device
            # would be copied to the others at every call (a third of UH's run time, measured).
            replicated = NamedSharding(self.mesh, PartitionSpec())
            self.tables, self.ftables, self.params, self.movers = jax.device_put(
                (self.tables, self.ftables, self.params, self.movers), replicated)
            self._replicated = replicated

    def chunk(self, key: jax.Array, start: int, trials: int, index: int = 0):
        """One engine call: trials ``start .. start+chunk_size-1`` of sweep point ``index``."""
        return self._complete(self._launch(key, start, trials, index))

    def _launch(self, key: jax.Array, start: int, trials: int, index: int):
        """:meth:`chunk`'s engine call, dispatched and not waited for."""
        trial_index = jax.device_put(np.arange(start, start + self.chunk_size, dtype=np.int32),
                                     self.sharding)
        arrivals = self.classes.device(self._replicated, view=True) if self.classes else None
        key, limit = jax.device_put((key, np.int32(trials)), self._replicated)
        return run_chunk(self.tables, self.ftables, self.params[index], key, trial_index, limit,
                         self.movers, arrivals, fail=self.fail, mesh=self.mesh, batch=self.batch,
                         **self.timing)

    def _complete(self, launched):
        """The rows of a launched chunk, with its transit times (which may wait for it)."""
        rows, uncovered, high, timing = launched
        if timing is not None:
            times = self.transit_times(timing)
            rows = {**rows, "recovery_ms": times.recovery_ms, "distance_dm": times.distance_dm,
                    "phase_index": timing["row"]}
        return rows, uncovered, high

    def transit_times(self, timing: dict):
        """The chunk's recovery times and distances (the engine's, unless a class or row was
        missing from the tables: then tabulate what the chunk met and look them up again)."""
        times = timing["times"]
        if bool(times.missing.any()):  # not built yet, or past the engine's view of the tables
            codes, row = jax.device_get((timing["codes"], timing["row"]))
            self.classes.fill(np.concatenate(codes, axis=1), row)
            times = codes_times(*self.classes.device(self._replicated), timing["codes"],
                                timing["row"], **self.timing)
        return times

    def run_point(self, index: int, trials: int, seed: int, progress=None,
                  acc: Accumulator | None = None, first: int | None = None) -> Accumulator:
        """Trials ``first .. trials-1`` of sweep point ``index`` (0 = the headline).

        ``first`` defaults to ``acc.trials``: with ``acc``, the run continues it in place.
        Trial ``t`` is ``fold_in(key(seed), t)`` whatever the chunking, so extending n trials
        to 2n gives the totals of one run of 2n.
        """
        tables = self.planner.tables
        acc = acc if acc is not None else Accumulator(tables.levels, tables.n)
        key = jax.random.key(seed)
        first = acc.trials if first is None else first

        def fold(start, out):
            rows, uncovered, high = jax.device_get(self._complete(out))
            valid = min(self.chunk_size, trials - start)
            rows = {k: np.asarray(v)[:valid] for k, v in rows.items()}
            acc.add(rows, np.asarray(uncovered, np.int64), np.asarray(high, np.int64),
                    tables.total_weight)
            if progress is not None:
                progress(valid)

        # Each chunk is dispatched before the previous one is folded on the host, so the
        # devices do not wait for the host's share (a quarter of UH's run time otherwise).
        # A chunk dispatched before the previous one's missing arrival rows were built looks
        # them up again when folded (a row does not depend on when it is built).
        previous = None
        for start in range(first, trials, self.chunk_size):
            t0 = time.perf_counter()
            out = self._launch(key, start, trials, index)
            if self.compile_s is None:
                jax.block_until_ready(out)
                self.compile_s = time.perf_counter() - t0
            if previous is not None:
                fold(*previous)
            previous = start, out
        if previous is not None:
            fold(*previous)
        return acc


def point_params(point) -> dict:
    return point.model_dump()


def sample_failures(simulator: Simulator, trials: Iterable[int], seed: int, index: int = 0) -> np.ndarray:
    """The failed masks of the given trial indices, exactly as the Monte Carlo draws them."""
    fail, params = simulator.fail, simulator.params[index]
    key = jax.random.key(seed)
    draw = jax.jit(jax.vmap(lambda t: fail(jax.random.fold_in(key, t), simulator.ftables, params)))
    return np.asarray(draw(jnp.asarray(list(trials), dtype=jnp.int32)))
