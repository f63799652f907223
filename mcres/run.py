"""The main job: simulate a config and write its run folder atomically.

A run folder holds ``summary.json`` (estimates per point plus provenance), ``summary.csv`` (a
row per point), ``config.yaml`` (the resolved config), ``accumulators.npz`` (the bounded-size
totals the report draws from) and, unless asked not to, ``report.html`` and ``report.pdf``.
Everything is written into a hidden sibling folder first and swapped in at the end, so an
interrupted run never leaves a folder that looks complete, and an existing run folder is
replaced only when the new one is finished.
"""

from __future__ import annotations

import datetime as _dt
import io
import json
import os
import platform
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np
import pandas as pd
import yaml

from . import __version__
from .config import Config, ConfigError
from .montecarlo import Accumulator, Point, Simulator, point_params
from .scenario import Planner
from .stats import point_summary


@dataclass
class RunResult:
    config: Config
    planner: Planner
    points: list[Point]
    provenance: dict

    def summary(self) -> dict:
        total = self.planner.tables.total_weight
        return {
            "points": [point_summary(p.params, p.acc, total) for p in self.points],
            "provenance": self.provenance,
        }

    def frame(self) -> pd.DataFrame:
        """A row per point, nested estimates flattened to dotted column names."""
        return summary_frame(self.summary())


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


def simulate(config: Config, trials: int | None = None, seed: int | None = None,
             chunk_size: int | None = None, progress: bool = False,
             checkpoint: Path | None = None, resume: bool = False,
             checkpoint_every: float = 5.0, devices: list | None = None) -> RunResult:
    """Run every point of ``config`` (headline first, then the sweep) and return the totals.

    With ``checkpoint``, the totals are saved there every ``checkpoint_every`` seconds and on
    Ctrl-C; ``resume`` continues from that file. Trials are keyed by index and the chunks
    keep their boundaries, so a resumed run ends with exactly the totals of an uninterrupted
    one. ``devices`` shards each chunk over those local devices. Under
    ``jax.distributed`` (several processes), each process runs a contiguous, chunk-aligned
    slice of the trial indices and every process returns the merged totals.
    """
    config = config.with_run(trials=trials, seed=seed, chunk_size=chunk_size)
    planner = Planner(config)
    simulator = Simulator(planner, devices=devices)
    if jax.process_count() > 1:
        if checkpoint is not None or resume:
            raise ConfigError("--resume", "checkpoints are not kept in multi-process runs")
        return _simulate_distributed(config, planner, simulator)
    tables = planner.tables
    points = [Point(point_params(p), Accumulator(tables.levels, tables.n)) for p in simulator.points]
    saver = Checkpoint(checkpoint, config, simulator.chunk_size) if checkpoint else None
    if resume and saver is not None:
        points = saver.load() or points
    total = config.run.trials * len(points)
    done = sum(p.acc.trials for p in points)
    bar = _progress_bar(total, done) if progress else None
    last_save = time.monotonic()

    def after_chunk(valid: int) -> None:
        nonlocal last_save
        if bar is not None:
            bar.update(valid)
        if saver is not None and time.monotonic() - last_save >= checkpoint_every:
            saver.save(points)
            last_save = time.monotonic()

    start = time.perf_counter()
    try:
        for k, point in enumerate(points):
            simulator.run_point(k, config.run.trials, config.run.seed, after_chunk, acc=point.acc)
    except KeyboardInterrupt:
        if saver is not None:
            saver.save(points)
        raise
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - start
    provenance = _provenance(config, planner, simulator, wall, total - done, done if resume else 0)
    return RunResult(config, planner, points, provenance)


def _provenance(config: Config, planner: Planner, simulator: Simulator, wall: float,
                trials_run: int, resumed_from: int) -> dict:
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
        "leaves": planner.packing.n_leaves,
        "resumed_from_trials": resumed_from,
        "wall_s": round(wall, 3),
        "compile_s": round(simulator.compile_s or 0.0, 3),
        "trials_per_s": round(trials_run / wall, 1) if wall > 0 else None,
    }


def _simulate_distributed(config: Config, planner: Planner, simulator: Simulator) -> RunResult:
    from jax.experimental import multihost_utils

    me, count = jax.process_index(), jax.process_count()
    trials, chunk = config.run.trials, simulator.chunk_size
    chunks = -(-trials // chunk)
    lo, hi = chunks * me // count * chunk, min(trials, chunks * (me + 1) // count * chunk)
    tables = planner.tables
    start = time.perf_counter()
    local = []
    for k, p in enumerate(simulator.points):
        acc = Accumulator(tables.levels, tables.n)
        if lo < hi:
            simulator.run_point(k, hi, config.run.seed, acc=acc, first=lo)
        local.append(Point(point_params(p), acc))
    # Every process sends its totals as bytes; the slices are merged in trial order.
    buffer = io.BytesIO()
    save_accumulators(buffer, local)
    mine = np.frombuffer(buffer.getvalue(), dtype=np.uint8)
    sizes = np.asarray(multihost_utils.process_allgather(np.asarray([mine.size], np.int32))).ravel()
    padded = np.zeros(int(sizes.max()), np.uint8)
    padded[: mine.size] = mine
    gathered = np.asarray(multihost_utils.process_allgather(padded))
    points = None
    for size, row in zip(sizes, gathered):
        theirs = load_accumulators(io.BytesIO(row[: int(size)].tobytes()))
        if points is None:
            points = theirs
        else:
            for mine_point, their_point in zip(points, theirs):
                mine_point.acc.merge(their_point.acc)
    wall = time.perf_counter() - start
    provenance = _provenance(config, planner, simulator, wall, trials * len(points), 0)
    return RunResult(config, planner, points, provenance)


class Checkpoint:
    """The totals of an unfinished run, saved atomically, with what they were made from."""

    def __init__(self, path: Path, config: Config, chunk_size: int):
        self.path = Path(path)
        made_from = {"config": config.model_dump(mode="json"), "chunk_size": chunk_size}
        self.fingerprint = json.dumps(made_from, sort_keys=True)

    def save(self, points: list[Point]) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        partial = self.path.with_name(self.path.name + f".partial-{os.getpid()}")
        save_accumulators(partial, points, fingerprint=self.fingerprint)
        os.replace(partial, self.path)

    def load(self) -> list[Point] | None:
        """The saved totals, or None when there is no checkpoint to resume."""
        if not self.path.is_file():
            return None
        try:
            points, fingerprint = load_accumulators(self.path, with_fingerprint=True)
        except (OSError, ValueError, KeyError) as err:
            raise ConfigError("--resume", f"cannot read the checkpoint {self.path}: {err}") from None
        if fingerprint != self.fingerprint:
            raise ConfigError("--resume", f"the checkpoint {self.path} was made with another "
                              "config, seed, trial count or chunk size")
        return points


def checkpoint_path(out_dir: Path) -> Path:
    """Where ``mcres run`` keeps the checkpoint of the run folder ``out_dir``."""
    out_dir = Path(out_dir)
    return out_dir.parent / f".{out_dir.name}.checkpoint.npz"


def _progress_bar(total: int, done: int = 0):
    from tqdm import tqdm

    # disable=None: a bar on a terminal, silence in pipes and CI logs.
    return tqdm(total=total, initial=done, unit="trial", unit_scale=True, disable=None, leave=False)


def save_accumulators(path: Path, points: list[Point], fingerprint: str = "") -> None:
    """Accumulators as arrays plus one JSON document of the scalars (ints stay exact)."""
    arrays, scalars = {}, []
    for k, p in enumerate(points):
        fields = vars(p.acc)
        for name, value in fields.items():
            if isinstance(value, np.ndarray):
                arrays[f"{k}.{name}"] = value
        scalars.append({
            "params": p.params,
            "trace": [list(map(int, row)) for row in p.acc.trace],
            **{n: v for n, v in fields.items() if n != "trace" and not isinstance(v, np.ndarray)},
        })
    arrays["points"] = np.asarray(json.dumps({"points": scalars, "fingerprint": fingerprint}))
    if hasattr(path, "write"):
        np.savez_compressed(path, **arrays)
        return
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def load_accumulators(path: Path, with_fingerprint: bool = False):
    with np.load(path) as data:
        doc = json.loads(str(data["points"]))
        points = []
        for k, scalars in enumerate(doc["points"]):
            arrays = {name.split(".", 1)[1]: data[name] for name in data.files
                      if name.startswith(f"{k}.")}
            params = scalars.pop("params")
            scalars["trace"] = [tuple(row) for row in scalars["trace"]]
            points.append(Point(params, Accumulator(**scalars, **arrays)))
    return (points, doc["fingerprint"]) if with_fingerprint else points


def write_run(result: RunResult, out_dir: Path, report: bool = True) -> Path:
    """Write the run folder atomically (see module docstring); returns its path."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = out_dir.parent / f".{out_dir.name}.partial-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        summary = result.summary()
        (staging / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        result.frame().to_csv(staging / "summary.csv", index=False)
        resolved = result.config.model_dump(mode="json", exclude_none=True)
        (staging / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))
        save_accumulators(staging / "accumulators.npz", result.points)
        if report:
            from .report import write_report

            write_report(staging)
        _swap_in(staging, out_dir)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return out_dir


def _swap_in(staging: Path, out_dir: Path) -> None:
    old = None
    if out_dir.exists():
        old = out_dir.parent / f".{out_dir.name}.old-{os.getpid()}"
        os.replace(out_dir, old)
    os.replace(staging, out_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
