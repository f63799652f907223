"""``simulate``: every point of a config, headline first, then the sweep (SPEC 5)."""

from __future__ import annotations

import datetime as _dt
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import jax

from .. import __version__
from ..config import Config, ConfigError
from ..util.interrupt import deferred_interrupt
from .accumulator import Accumulator, Point
from .checkpoint import Checkpoint
from .design import plan_design
from .distributed import run_distributed
from .model import Model
from .simulator import Simulator, point_params

if TYPE_CHECKING:
    import pandas as pd

#: Runs of at least this many trials (all points) start building likely arrival rows before
#: the first chunk (:meth:`~mcres.transits.classes.ClassTables.prefetch`); a small run meets
#: too few of them to be worth a core while the program compiles.
PREFETCH_TRIALS = 50_000


@dataclass
class RunResult:
    """``point_models`` and ``design`` only for a design sweep (issue 18): each point's model,
    and its ``design`` entry (swept values, fleet size, cells per level, leaf side)."""

    config: Config
    model: Model
    points: list[Point]
    provenance: dict
    point_models: list[Model] | None = None
    design: list[dict] | None = None
    mission: dict | None = None  # the sorties' block (SPEC 8), with a `mission:` config
    comms: dict | None = None  # the radio's block (SPEC 9), with a `comms:` config

    def summary(self) -> dict:
        # Imported here: scipy (the intervals) takes a second to import, which the command
        # line spends in a thread while the engine runs (mcres.cli.args._preload).
        from .summary import point_summary

        models = self.point_models or [self.model] * len(self.points)
        points = [point_summary(p.params, p.acc, m.tables.total_weight)
                  for p, m in zip(self.points, models)]
        for point, design in zip(points, self.design or []):
            point["design"] = design
        out = {"points": points, "provenance": self.provenance}
        if self.mission is not None:
            out["mission"] = self.mission
        if self.comms is not None:
            out["comms"] = self.comms
        return out

    def frame(self) -> pd.DataFrame:
        """A row per point, nested estimates flattened to dotted column names."""
        from .summary import summary_frame

        return summary_frame(self.summary())


def simulate(config: Config | Model, trials: int | None = None, seed: int | None = None,
             chunk_size: int | None = None, progress: bool = False,
             checkpoint: Path | None = None, resume: bool = False,
             checkpoint_every: float = 5.0, devices: list | None = None,
             cache: Path | None = None, on_compiled=None) -> RunResult:
    """Run every point of ``config`` (headline first, then the sweep) and return the totals.

    ``config`` may be a :class:`Model`, whose packing and tables are then reused.

    With ``checkpoint``, the totals are saved there every ``checkpoint_every`` seconds and on
    Ctrl-C; ``resume`` continues from that file. Trials are keyed by index and the chunks
    keep their boundaries, so a resumed run ends with exactly the totals of an uninterrupted
    one. ``devices`` shards each chunk over those local devices. Under
    ``jax.distributed`` (several processes), each process runs a contiguous, chunk-aligned
    slice of the trial indices and every process returns the merged totals. ``cache``: a
    folder to take arrival tables from and leave them in (:mod:`mcres.util.cache`).
    ``on_compiled()`` is called once the first chunk has run (its program compiled), and at
    once when the arrival tables came from the cache.

    ``provenance["timings_s"]`` says where the time went: packing (the model), compile (the
    first chunk), arrival tables (built on the host) and simulation (the rest); with
    ``mission:`` or ``comms:``, the sorties and the radio pass after them.
    """
    t0 = time.perf_counter()
    run = dict(trials=trials, seed=seed, chunk_size=chunk_size)
    if (config.config if isinstance(config, Model) else config).design:
        if resume or jax.process_count() > 1:
            raise ConfigError("--resume" if resume else "--num-processes",
                              "a sweep over the design (any parameter but failures.*, or a "
                              "grid) runs in one process without checkpoints")
        base = config.config if isinstance(config, Model) else config
        return _simulate_design(base.with_run(**run), progress, devices, cache, t0)
    model = config.with_run(**run) if isinstance(config, Model) else Model(config.with_run(**run))
    config = model.config
    packing_s = time.perf_counter() - t0
    simulator = Simulator(model, devices=devices, cache=cache)
    simulator.on_compiled = on_compiled
    if jax.process_count() > 1:
        return _simulate_distributed(model, simulator, checkpoint is not None or resume,
                                     packing_s)
    tables = model.tables
    points = [Point(point_params(p), Accumulator(tables.levels, tables.n)) for p in simulator.points]
    saver = Checkpoint(checkpoint, config, simulator.chunk_size) if checkpoint else None
    if resume and saver is not None:
        points = saver.load() or points
    total = config.run.trials * len(points)
    done = sum(p.acc.trials for p in points)
    _start_tables(simulator, total - done, on_compiled)
    bar = _progress_bar(total, done) if progress else None
    last_save = time.monotonic()

    def after_chunk(valid: int) -> None:
        nonlocal last_save
        if bar is not None:
            bar.update(valid)
        if saver is not None and time.monotonic() - last_save >= checkpoint_every:
            saver.save(points)
            last_save = time.monotonic()
        interrupt.check()

    start = time.perf_counter()
    try:
        with deferred_interrupt() as interrupt:
            for k, point in enumerate(points):
                simulator.run_point(k, config.run.trials, config.run.seed, after_chunk,
                                    acc=point.acc)
    except KeyboardInterrupt:
        if saver is not None:
            saver.save(points)
        raise
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - start
    simulator.save_tables(cache)  # without a cache, only stops a prefetch still running
    provenance = _provenance(config, model, simulator, wall, total - done, done if resume else 0,
                             packing_s)
    return RunResult(config, model, points, provenance,
                     mission=_timed(provenance, "sorties", lambda: _mission(model, cache)),
                     comms=_timed(provenance, "radio", lambda: _comms(model)))


def _timed(provenance: dict, name: str, work):
    """``work()``, with its wall time (compiles and tables included) under ``name`` in
    ``provenance["timings_s"]`` when it ran: a config without its block returns None at once
    and adds nothing."""
    start = time.perf_counter()
    out = work()
    if out is not None:
        provenance["timings_s"][name] = round(time.perf_counter() - start, 3)
    return out


def _start_tables(simulator: Simulator, trials: int, on_compiled) -> None:
    """A cold run's likely arrival rows, built while the program compiles; a rerun (its
    tables from the cache) has no cold compile's peak memory to keep clear of."""
    if simulator.classes is None:
        return
    if trials >= PREFETCH_TRIALS:
        simulator.classes.prefetch()  # a no-op once rows came from the cache
    if on_compiled is not None and simulator.classes.rows_built:
        on_compiled()


def _simulate_distributed(model: Model, simulator: Simulator, checkpointed: bool,
                          packing_s: float) -> RunResult:
    """:func:`simulate` under ``jax.distributed``: each process runs a slice of the trials."""
    config = model.config
    if checkpointed:
        raise ConfigError("--resume", "checkpoints are not kept in multi-process runs")
    for block in ("mission", "comms"):
        if getattr(config, block) is not None:
            raise ConfigError(block, f"the {block}: pass runs in one process (with every "
                                     "local device), not under jax.distributed yet")
    start = time.perf_counter()
    points = run_distributed(config, model, simulator)
    wall = time.perf_counter() - start
    provenance = _provenance(config, model, simulator, wall, config.run.trials * len(points), 0,
                             packing_s)
    return RunResult(config, model, points, provenance)


def _mission(model: Model, cache: Path | None = None) -> dict | None:
    """The sorties of a ``mission:`` config (SPEC 8), summarised; None without one."""
    if model.config.mission is None:
        return None
    from .mission import mission_summary, run_mission

    tables = model.tables
    return mission_summary(model.config, run_mission(model, cache=cache), tables.total_weight,
                           tables.total_weight * 2 ** (tables.levels - 1))


def _design_mission(config: Config, plan, cache: Path | None) -> dict | None:
    """The sorties of every point of a design sweep (a ``sweep:`` over ``mission.*`` among
    them), each on its own config's ``mission:``; None without ``mission:``."""
    if config.mission is None:
        return None
    from .mission import design_missions

    return design_missions(config, plan, cache)


def _comms(model: Model) -> dict | None:
    """The trials over radio links of a ``comms:`` config (SPEC 9); None without one."""
    if model.config.comms is None:
        return None
    from .radio_mc import comms_summary, run_comms

    return comms_summary(model.config, [run_comms(model)], model.tables.total_weight)


def _design_comms(config: Config, plan) -> dict | None:
    """The radio pass of every point of a design sweep (a ``sweep:`` over ``comms.*`` among
    them), each on its own config's ``comms:``; None without ``comms:``."""
    if config.comms is None:
        return None
    from .radio_mc import comms_summary, design_comms

    axes = ", ".join(a.param for a in config.sweep_axes)
    totals = design_comms(plan, config.run.trials, config.run.seed)
    return comms_summary(config, totals, plan.points[0].model.tables.total_weight, axes)


def _simulate_design(config: Config, progress: bool, devices: list | None,
                     cache: Path | None, t0: float) -> RunResult:
    """:func:`simulate` of a design sweep (:mod:`mcres.sim.design`): each distinct geometry
    packed once, each distinct model simulated by one simulator, the points in order."""
    plan = plan_design(config)
    packing_s = time.perf_counter() - t0
    simulators = [Simulator(model, devices=devices, cache=cache, points=settings)
                  for model, settings in plan.groups]
    points = [Point(point_params(d.config.failures),
                    Accumulator(d.model.tables.levels, d.model.tables.n)) for d in plan.points]
    total = config.run.trials * len(points)
    bar = _progress_bar(total) if progress else None
    start = time.perf_counter()
    try:
        for d, point in zip(plan.points, points):
            simulators[d.group].run_point(d.index, config.run.trials, config.run.seed,
                                          bar.update if bar is not None else None, acc=point.acc)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - start
    if cache is not None:
        for simulator in simulators:
            simulator.save_tables(cache)
    provenance = _provenance(config, plan.points[0].model, simulators[0], wall, total, 0,
                             packing_s)
    compile_s = sum(s.compile_s or 0.0 for s in simulators)
    tables_s = sum(s.classes.build_seconds for s in simulators if s.classes is not None)
    load_s = sum(s.classes.load_seconds for s in simulators if s.classes is not None)
    provenance["compile_s"] = round(compile_s, 3)
    provenance["timings_s"].update(compile=round(compile_s, 3),
                                   arrival_tables=round(tables_s + load_s, 3),
                                   simulation=round(max(wall - compile_s - tables_s, 0.0), 3))
    provenance["design"] = {"points": len(points), "packings": plan.packings,
                            "models": len(plan.groups)}
    return RunResult(config, plan.points[0].model, points, provenance,
                     point_models=[d.model for d in plan.points],
                     design=[d.fields() for d in plan.points],
                     mission=_timed(provenance, "sorties",
                                    lambda: _design_mission(config, plan, cache)),
                     comms=_timed(provenance, "radio", lambda: _design_comms(config, plan)))


def _provenance(config: Config, model: Model, simulator: Simulator, wall: float,
                trials_run: int, resumed_from: int, packing_s: float) -> dict:
    compile_s = simulator.compile_s or 0.0
    tables_s = simulator.classes.build_seconds if simulator.classes is not None else 0.0
    # Rows read from the cache were read before the chunks (not inside ``wall``).
    load_s = simulator.classes.load_seconds if simulator.classes is not None else 0.0
    return {
        "mcres": __version__,
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "processes": jax.process_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "seed": config.run.seed,
        "trials": config.run.trials,
        "chunk_size": simulator.chunk_size,
        "leaves": model.packing.n_leaves,
        "resumed_from_trials": resumed_from,
        "wall_s": round(wall, 3),
        "compile_s": round(compile_s, 3),
        "trials_per_s": round(trials_run / wall, 1) if wall > 0 else None,
        "timings_s": {"packing": round(packing_s, 3), "compile": round(compile_s, 3),
                      "arrival_tables": round(tables_s + load_s, 3),
                      "simulation": round(max(wall - compile_s - tables_s, 0.0), 3)},
    }


def _progress_bar(total: int, done: int = 0):
    from tqdm import tqdm

    # disable=None: a bar on a terminal, silence in pipes and CI logs.
    return tqdm(total=total, initial=done, unit="trial", unit_scale=True, disable=None, leave=False)
