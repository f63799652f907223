"""``mcres bench``: engine throughput against the reference, a scaling table, Dubins speed.

Timings are medians of repeated runs after a warm-up pass that compiles and builds the
arrival rows its trials need; with transit times, the repeats alternate with the same trials
run without them. Memory is the process's peak resident set size so far (:func:`mcres.util.memory.peak_rss_mb`), so a
flat column means the trial count does not grow memory.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from .. import reference
from ..config import Config
from ..geometry.dubins import path_length
from ..util.files import write_text
from ..util.memory import peak_rss_mb
from .model import Model
from .simulator import Simulator, sample_failures


def _seconds(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _median_seconds(fn, repeats: int) -> float:
    return statistics.median(_seconds(fn) for _ in range(repeats))


def dubins_seconds(pairs: int = 1_000_000, repeats: int = 3) -> float:
    """Median seconds of one jitted call of ``path_length`` on ``pairs`` random pose pairs."""
    rng = np.random.default_rng(0)
    q0 = jnp.asarray(rng.uniform([-500, -500, -np.pi], [500, 500, np.pi], (pairs, 3)), jnp.float32)
    q1 = jnp.asarray(rng.uniform([-500, -500, -np.pi], [500, 500, np.pi], (pairs, 3)), jnp.float32)
    fn = jax.jit(path_length)
    jax.block_until_ready(fn(q0, q1, 70.0))
    return _median_seconds(lambda: jax.block_until_ready(fn(q0, q1, 70.0)), repeats)


def enumeration_rate(model: Model, k: int, repeats: int = 3, devices: list | None = None) -> dict:
    """``mcres guarantee``'s enumeration: sets per second through every set of size ``k``
    (median of ``repeats`` passes after a pass that compiles and builds the arrival rows)."""
    from .guarantee import enumerate_size, enumeration_simulator, fixed_phase

    sim = enumeration_simulator(fixed_phase(model), [k], devices)
    first_s = _seconds(lambda: enumerate_size(sim, 0, k))
    seconds = _median_seconds(lambda: enumerate_size(sim, 0, k), repeats)
    sets = math.comb(model.packing.n_leaves, k)
    return {"enumeration_k": k, "enumeration_sets": sets,
            "enumeration_sets_per_s": round(sets / seconds, 1),
            "enumeration_first_pass_s": round(first_s, 3)}


def bench(config: Config, trials: int, repeats: int = 3, chunk_size: int | None = None,
          reference_sample: int = 200, scaling: tuple[int, ...] = (), dubins_pairs: int = 0,
          devices: list | None = None, enumeration_k: int = 0, arrival: bool = False) -> dict:
    """Measure; returns the JSON line of ``mcres bench`` plus the scaling rows."""
    config = config.with_run(trials=trials)  # the chunk a run of this many trials gets
    model = Model(config)
    simulator = Simulator(model, chunk_size=chunk_size, devices=devices)
    seed = config.run.seed
    key = jax.random.key(seed)
    t0 = time.perf_counter()
    jax.block_until_ready(simulator.chunk(key, 0, trials))
    compile_s = time.perf_counter() - t0
    # Warm-up: one whole pass, so the arrival rows its trials need are built (once per
    # config, like the compile) before anything is timed.
    first_pass_s = _seconds(lambda: simulator.run_point(0, trials, seed))
    runs = {"engine": lambda: simulator.run_point(0, trials, seed)}
    transit = {}
    if simulator.classes is not None:
        # The same trials without transit times: what the transitions cost.
        rules = Simulator(Model(_rules_only(config)), chunk_size=chunk_size, devices=devices)
        rules.run_point(0, trials, seed)
        runs["rules"] = lambda: rules.run_point(0, trials, seed)
    with_arrival = _arrival_run(model, trials, seed, chunk_size, devices, runs) if arrival else None
    # Interleaved repeats: a machine whose speed drifts affects both alike.
    seconds = {name: [] for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            seconds[name].append(_seconds(run))
    engine = trials / statistics.median(seconds["engine"])
    if "rules" in runs:
        transit = {"rules_only_trials_per_s": round(trials / statistics.median(seconds["rules"]), 1),
                   "transit_classes": simulator.classes.count,
                   "transit_rows": simulator.classes.rows_built,
                   "transit_tables_s": round(simulator.classes.build_seconds, 3)}

    ref = None
    if reference_sample:
        masks = sample_failures(simulator, range(reference_sample), seed)
        t0 = time.perf_counter()
        for mask in masks:
            reference.recover(model.packing, mask.nonzero()[0].tolist())
        ref = len(masks) / (time.perf_counter() - t0)

    rows = []
    for count in scaling:
        seconds = _median_seconds(lambda n=count: simulator.run_point(0, n, seed),
                                  1 if count > trials else repeats)
        rows.append({"leaves": model.packing.n_leaves, "trials": count, "seconds": round(seconds, 3),
                     "trials_per_s": round(count / seconds, 1),
                     "leaf_trials_per_s": round(count * model.packing.n_leaves / seconds),
                     "peak_rss_mb": round(peak_rss_mb(), 1)})
    line = {
        "engine_trials_per_s": round(engine, 1),
        "reference_trials_per_s": float(f"{ref:.4g}") if ref else None,
        "speedup": round(engine / ref, 1) if ref else None,
        "compile_s": round(compile_s, 3),
        "first_pass_s": round(first_pass_s, 3),
        **transit,
        **(with_arrival(seconds["arrival"]) if arrival else {}),
        "leaves": model.packing.n_leaves,
        "trials": trials,
        "repeats": repeats,
        "chunk_size": simulator.chunk_size,
        "leaf_trials_per_s": round(engine * model.packing.n_leaves),
        "peak_rss_mb": round(peak_rss_mb(), 1),
        "backend": jax.default_backend(),
        "devices": len(devices) if devices else 1,
        "cpus": os.cpu_count(),
    }
    if enumeration_k:
        line.update(enumeration_rate(model, enumeration_k, repeats, devices))
    if config.mission is not None:
        line.update(mission_bench(model, min(trials, MISSION_BENCH_TRIALS), repeats))
    if dubins_pairs:
        seconds = dubins_seconds(dubins_pairs)
        line["dubins_pairs"] = dubins_pairs
        line["dubins_s"] = round(seconds, 4)
        line["dubins_pairs_per_s"] = round(dubins_pairs / seconds)
    return {"line": line, "scaling": rows}


def _rules_only(config: Config) -> Config:
    """``config`` without transit times (and so under ``nearest``: arrival ranks by them)."""
    return config.model_copy(update={
        "transitions": config.transitions.model_copy(update={"enabled": False}),
        "policy": config.policy.model_copy(update={"selection": "nearest"})})


def _arrival_run(model: Model, trials: int, seed: int, chunk_size, devices, runs: dict):
    """``mcres bench --arrival``: adds to ``runs`` the same trials under ``selection:
    arrival`` (SPEC 10, warmed up); returns ``seconds -> figures``, with what its arrival
    tables cost to build (once per config and motion)."""
    other = model.with_policy(selection="arrival")
    t0 = time.perf_counter()
    other.selection  # noqa: B018 (built here, so that the build is timed on its own)
    tables_s = time.perf_counter() - t0
    sim = Simulator(other, chunk_size=chunk_size, devices=devices)
    sim.run_point(0, trials, seed)
    runs["arrival"] = lambda: sim.run_point(0, trials, seed)
    return lambda seconds: {"arrival_trials_per_s": round(trials / statistics.median(seconds), 1),
                            "arrival_tables_s": round(tables_s, 3)}


#: Sorties timed by ``mcres bench`` on a ``mission:`` config (fewer than trials: each sortie
#: runs the rules once per failure).
MISSION_BENCH_TRIALS = 8192


def mission_bench(model: Model, trials: int, repeats: int) -> dict:
    """Sortie trials per second (SPEC 8): median of ``repeats`` runs of ``trials`` sorties
    after a compiling pass, with the events per sortie that set the cost."""
    from .mission import run_mission

    seed = model.config.run.seed
    t0 = time.perf_counter()
    first = run_mission(model, trials, seed)
    compile_s = time.perf_counter() - t0
    seconds = _median_seconds(lambda: run_mission(model, trials, seed), repeats)
    events = first.events / first.trials
    # run_mission splits every chunk over all local devices, so what one event costs one of
    # them compares across machines and device counts, where sorties per second do not.
    devices = len(jax.local_devices())
    return {"mission_trials_per_s": round(trials / seconds, 1), "mission_trials": trials,
            "mission_events_mean": round(events, 2),
            "mission_event_us": round(1e6 * seconds * devices / (trials * events), 2),
            "mission_devices": devices,
            "mission_first_pass_s": round(compile_s, 3),
            "mission_transits": "timed" if first.timed else "instantaneous"}


def main_job_seconds(config_path: Path, trials: int) -> dict:
    """The main job end to end, ``mcres run CONFIG --trials N`` in a fresh process, twice:
    cold (an empty cache folder) and warm (the cache the first run left). Wall seconds, peak
    memory and the run's own ``timings_s`` for each, and what those phases leave out of the
    wall time (``outside_phases_s``: the interpreter's start before the run's clock, and the
    exit). ``peak_rss_mb`` is the run process's own peak (``VmHWM``: not this bench
    process's, which Linux's ``ru_maxrss`` would pass on to it through ``execve``)."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="mcres-bench-") as folder:
        env = {**os.environ, "MCRES_CACHE_DIR": str(Path(folder) / "cache")}
        for name in ("cold", "warm"):
            run_dir = Path(folder) / name
            command = [sys.executable, "-m", "mcres.cli", "run", str(config_path),
                       "--trials", str(trials), "--quiet", "--out", str(run_dir)]
            t0 = time.perf_counter()
            subprocess.run(command, env=env, check=True)
            wall = time.perf_counter() - t0
            provenance = json.loads((run_dir / "summary.json").read_text())["provenance"]
            out[f"main_job_{name}_s"] = round(wall, 2)
            out[f"main_job_{name}_peak_rss_mb"] = provenance["peak_rss_mb"]
            out[f"main_job_{name}_timings_s"] = provenance["timings_s"]
            out[f"main_job_{name}_outside_phases_s"] = round(
                wall - sum(provenance["timings_s"].values()), 2)
    return out


def write_bench(result: dict, name: str, folder: Path = Path("reports/bench")) -> list[Path]:
    """``<name>.json`` (the line and the rows) and ``<name>_scaling.csv``, written atomically."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for path, text in [(folder / f"{name}.json", json.dumps(result, indent=2) + "\n"),
                       (folder / f"{name}_scaling.csv",
                        pd.DataFrame(result["scaling"]).to_csv(index=False))]:
        paths.append(write_text(path, text))
    return paths
