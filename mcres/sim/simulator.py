"""The Monte-Carlo driver (SPEC 5): trial keys, chunks, streaming accumulators, sweeps.

Trial ``t`` uses ``fold_in(key(seed), t)`` at every sweep point, so the points share their
random numbers (smoother curves) and nothing depends on the chunk size. Each chunk is one call
of a function jitted once per packing and model; it returns per-trial integers that the host
folds into fixed-size accumulators, so memory does not grow with the number of trials.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Iterable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ..config import ConfigError, KOfN
from ..engine.chunk import chunk_for_memory, run_chunk
from ..engine.failures import build_failure_tables, sampler
from ..engine.strategy import Strategy
from ..transits.classes import ClassTables, build_mover_tables
from ..transits.times import codes_times
from ..util.memory import release_free_memory
from ..util.programs import saved_programs
from .accumulator import Accumulator
from .model import Model

#: A run is split into up to this many chunks (see :class:`Simulator`) ...
PIPELINE_CHUNKS = 4
#: ... of at least this many trials each, so that a chunk's fixed costs (its launch, the
#: devices waiting for one another at its end, the host's fold) stay small beside it.
MIN_CHUNK = 8192


class Simulator:
    """Runs the Monte-Carlo trials of one config, every sweep point, chunk by chunk."""

    def __init__(self, model: Model, chunk_size: int | None = None, devices: list | None = None,
                 strategy: Strategy | None = None, cache: Path | None = None,
                 sampling: tuple | None = None, points: list | None = None):
        """``devices``: local devices to shard each chunk over; ``strategy``: how trials are
        laid out (default :meth:`Strategy.choose` for the tables); ``cache``: a folder whose
        arrival tables an earlier run left (:meth:`save_tables` adds to them); ``sampling``:
        ``(fail, params per point)`` that take the trial index instead of a key (the
        guarantee's enumeration, :mod:`mcres.sim.guarantee`) in place of the config's
        failure model; ``points``: the failure settings to run (default the config's
        :meth:`~Config.failure_points`; a design sweep gives those of the points that share
        this model)."""
        self.model = model
        config = model.config
        # A big area must not take a chunk that outgrows the memory it may use.
        self.chunk_size = min(chunk_size or config.run.chunk_size,
                              chunk_for_memory(model.tables, config.run.memory_mb))
        if chunk_size is None:
            # Even chunks, each rounded up to a multiple of 256: as few as the cap allows,
            # but up to PIPELINE_CHUNKS of them per process while each keeps MIN_CHUNK
            # trials, so that the host folds one chunk while the devices run the next (and
            # the processes of a jax.distributed run get equal shares). 10,000 trials run
            # as two chunks of 5,120; 200,000 as four of 50,176.
            trials = config.run.trials
            chunks = max(-(-trials // self.chunk_size),
                         min(PIPELINE_CHUNKS * jax.process_count(), -(-trials // MIN_CHUNK)))
            even = -(-trials // chunks)
            self.chunk_size = min(self.chunk_size, -(-even // 256) * 256)
        self.sharding = self.mesh = self._replicated = None
        self.strategy = strategy or Strategy.choose(model.tables)
        if devices is not None and len(devices) > 1:
            # Shard the trial axis over a 1-D mesh; every device gets an equal slice.
            self.mesh = Mesh(np.asarray(devices), ("trials",))
            self.sharding = NamedSharding(self.mesh, PartitionSpec("trials"))
            self.chunk_size = -(-self.chunk_size // len(devices)) * len(devices)
        n = model.packing.n_leaves
        self.points = list(points) if points is not None else config.failure_points()
        for p, where in zip(self.points, ["failures.k"] + ["sweep.values"] * len(self.points)):
            if isinstance(p, KOfN) and p.k > n:
                raise ConfigError(where, f"k = {p.k} is above the fleet size {n}")
        self.fail, self.params = sampler(self.points, n) if sampling is None else sampling
        self.by_index = sampling is not None
        self.ftables = build_failure_tables(model.packing)
        self.compile_s = None
        self._growing = False  # the last chunk folded needed arrival rows built
        self.on_compiled = None  # called once the first chunk has run (see simulate)
        self.classes = self.movers = None
        self.timing = {}  # the transit times' static options (see run_chunk)
        if model.timed:
            self.movers = build_mover_tables(model.packing, model.tables)
            self.classes = ClassTables(model.motion, model.packing.levels,
                                       view=self.strategy.arrival_view)
            if cache is not None:
                self.classes.load(cache)
            motion = model.motion
            self.timing = dict(phase_grid=motion.phase_grid,
                               random_phase=motion.failure_phase is None, speed=motion.speed)
        self.tables = model.tables
        # With a cache folder, the chunk program is traced once per machine (see
        # mcres.util.programs); without one, or across processes, in every process.
        self.programs = saved_programs(cache)
        self.selection = model.arrival_ranks(cache)  # SPEC 10's arrival; None: nearest
        if self.mesh is not None:
            # Every device holds its own copy of the tables, made once: arrays on one device
            # would be copied to the others at every call.
            replicated = NamedSharding(self.mesh, PartitionSpec())
            self.tables, self.ftables, self.params, self.movers = jax.device_put(
                (self.tables, self.ftables, self.params, self.movers), replicated)
            if self.selection is not None:
                self.selection = jax.device_put(self.selection, replicated)
            self._replicated = replicated

    def save_tables(self, cache: Path | None) -> None:
        """Keep the arrival rows built so far in the cache folder, for later runs (None:
        none; a :meth:`ClassTables.prefetch` still running is stopped either way)."""
        if self.classes is not None:
            self.classes.take_prefetched()
            if cache is not None:
                self.classes.save(cache)

    def chunk(self, key: jax.Array, start: int, trials: int, index: int = 0):
        """One engine call: trials ``start .. start+chunk_size-1`` of sweep point ``index``."""
        return self._complete(self._launch(key, start, trials, index),
                              lambda: self._launch(key, start, trials, index))

    def _launch(self, key: jax.Array, start: int, trials: int, index: int):
        """:meth:`chunk`'s engine call, dispatched and not waited for."""
        trial_index = jax.device_put(np.arange(start, start + self.chunk_size, dtype=np.int32),
                                     self.sharding)
        arrivals = self.classes.device(self._replicated, view=True) if self.classes else None
        key, limit = jax.device_put((key, np.int32(trials)), self._replicated)
        timing = dict(self.timing)
        static = dict(fail=self.fail, mesh=self.mesh, strategy=self.strategy,
                      lending=self.model.config.policy.lending, by_index=self.by_index,
                      phase_grid=timing.pop("phase_grid", 0),
                      random_phase=timing.pop("random_phase", False))
        if "speed" in timing:  # traced: a sweep over vehicle.speed reuses the program
            timing["speed"] = jax.device_put(timing["speed"], self._replicated)
        traced = dict(selection=self.selection, **timing)
        args = (self.tables, self.ftables, self.params[index], key, trial_index, limit,
                self.movers, arrivals, traced)
        if self.programs is not None:
            return self.programs.call(_run_chunk, args, static)
        return _run_chunk(*args, **static)

    def _complete(self, launched, again=None):
        """The rows of a launched chunk, with its transit times (which may wait for it);
        ``again()`` launches the same chunk anew (see :meth:`transit_times`)."""
        rows, uncovered, high, timing = launched
        if timing is not None:
            times = self.transit_times(timing, again)
            rows = {**rows, "recovery_ms": times.recovery_ms, "distance_dm": times.distance_dm,
                    "phase_index": timing["row"]}
        return rows, uncovered, high

    def transit_times(self, timing: dict, again=None):
        """The chunk's recovery times and distances (the engine's, unless a class or row was
        missing from the tables: then tabulate what the chunk met and look them up again).

        The lookup again is the chunk program itself (``again()``, the same trials) while the
        tables still fit its view: it is compiled already, where the lookup in the whole
        tables (:func:`codes_times`) is a program of its own, 1.9 s of a cold UH run's
        compile. A row has one value wherever it is read from, so the times are the same."""
        times = timing["times"]
        self._growing = _any(times.missing)
        if self._growing:  # not built yet, or past the engine's view of the tables
            codes, row = jax.device_get((timing["codes"], timing["row"]))
            self.classes.fill(np.concatenate(codes, axis=1), row)
            release_free_memory()
            view = self.classes.view
            if again is not None and self.classes.count <= view[0] and \
                    self.classes.rows_built <= view[1]:
                times = again()[3]["times"]
                if not _any(times.missing):
                    return times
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
        tables = self.model.tables
        acc = acc if acc is not None else Accumulator(tables.levels, tables.n)
        key = jax.random.key(seed)
        first = acc.trials if first is None else first

        def fold(start, out):
            again = lambda: self._launch(key, start, trials, index)  # noqa: E731
            rows, uncovered, high = jax.device_get(self._complete(out, again))
            valid = min(self.chunk_size, trials - start)
            rows = {k: np.asarray(v)[:valid] for k, v in rows.items()}
            acc.add(rows, np.asarray(uncovered, np.int64), np.asarray(high, np.int64),
                    tables.total_weight)
            if progress is not None:
                progress(valid)

        # Each chunk is dispatched before the previous one is folded on the host, so the
        # devices do not wait while the host folds.
        # A chunk dispatched before the previous one's missing arrival rows were built looks
        # them up again when folded (a row does not depend on when it is built).
        previous = None
        for start in range(first, trials, self.chunk_size):
            if previous is not None and self._growing:
                # The last fold built arrival rows, so this one likely will too: fold first,
                # so that this chunk reads the rows just built (not a rerun for them) and the
                # tables' superseded device copy is freed before the next is made.
                fold(*previous)
                previous = None
            t0 = time.perf_counter()
            out = self._launch(key, start, trials, index)
            if self.compile_s is None:
                jax.block_until_ready(out)
                self.compile_s = time.perf_counter() - t0
                release_free_memory()  # what the compiler freed (see release_free_memory)
                if self.on_compiled is not None:
                    self.on_compiled()
            if previous is not None:
                fold(*previous)
            previous = start, out
        if previous is not None:
            fold(*previous)
        return acc


def _run_chunk(tables, ftables, params, key, index, trials, movers, arrivals, traced, **static):
    """:func:`run_chunk` with its traced keyword arguments (``traced``) in one positional
    dict, the form :class:`~mcres.util.programs.SavedPrograms` saves programs of."""
    return run_chunk(tables, ftables, params, key, index, trials, movers, arrivals, **traced,
                     **static)


def _any(flags: jax.Array) -> bool:
    """Whether any of a chunk's flags is set, read on the host: ``flags.any()`` is a program
    of its own, compiled in every cold run (0.1-0.2 s) for a few thousand booleans."""
    return bool(np.asarray(flags).any())


def point_params(point) -> dict:
    return point.model_dump()


def sample_failures(simulator: Simulator, trials: Iterable[int], seed: int, index: int = 0) -> np.ndarray:
    """The failed masks of the given trial indices, exactly as the Monte Carlo draws them."""
    fail, params = simulator.fail, simulator.params[index]
    key = jax.random.key(seed)
    draw = jax.jit(jax.vmap(lambda t: fail(jax.random.fold_in(key, t), simulator.ftables, params)))
    return np.asarray(draw(jnp.asarray(list(trials), dtype=jnp.int32)))
