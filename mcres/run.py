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
from .config import Config
from .montecarlo import Accumulator, Point, Simulator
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
             chunk_size: int | None = None, progress: bool = False) -> RunResult:
    """Run every point of ``config`` (headline first, then the sweep) and return the totals."""
    config = config.with_run(trials=trials, seed=seed, chunk_size=chunk_size)
    planner = Planner(config)
    simulator = Simulator(planner)
    total = config.run.trials * len(simulator.points)
    bar = _progress_bar(total) if progress else None
    start = time.perf_counter()
    try:
        points = simulator.run(config.run.trials, config.run.seed, bar.update if bar else None)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - start
    provenance = {
        "mcres": __version__,
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "python": platform.python_version(),
        "platform": platform.platform(),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "seed": config.run.seed,
        "trials": config.run.trials,
        "chunk_size": config.run.chunk_size,
        "leaves": planner.packing.n_leaves,
        "wall_s": round(wall, 3),
        "compile_s": round(simulator.compile_s or 0.0, 3),
        "trials_per_s": round(total / wall, 1) if wall > 0 else None,
    }
    return RunResult(config, planner, points, provenance)


def _progress_bar(total: int):
    from tqdm import tqdm

    # disable=None: a bar on a terminal, silence in pipes and CI logs.
    return tqdm(total=total, unit="trial", unit_scale=True, disable=None, leave=False)


def save_accumulators(path: Path, points: list[Point]) -> None:
    arrays = {}
    for k, p in enumerate(points):
        for name, value in vars(p.acc).items():
            arrays[f"{k}.{name}"] = np.asarray(value)
        arrays[f"{k}.params"] = np.asarray(json.dumps(p.params))
    arrays["count"] = np.asarray(len(points))
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def load_accumulators(path: Path) -> list[Point]:
    with np.load(path) as data:
        points = []
        for k in range(int(data["count"])):
            fields = {name.split(".", 1)[1]: data[name] for name in data.files
                      if name.startswith(f"{k}.") and not name.endswith(".params")}
            scalars = {f: v.item() if v.ndim == 0 else v for f, v in fields.items()}
            scalars["trace"] = [tuple(map(int, row)) for row in fields["trace"]]
            points.append(Point(json.loads(str(data[f"{k}.params"])), Accumulator(**scalars)))
    return points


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
