"""Flights described in the world frame: one scenario's movers, and the deployment (SPEC 6).

Host code for people and figures (``mcres scenario``, the report), from the same arrival
search as the engine's tables (:func:`mcres.transits.motion.arrivals`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import jax
import numpy as np

from ..config import Base
from ..engine.failures import failure_phase_index
from ..geometry.airplane import CASES, airplane_path, sample_airplane_path
from ..geometry.dubins import WORDS
from ..util.arrays import pad_rows
from ..util.programs import RUN_FEW_TIMES
from ..util.saved_arrays import saved_arrays
from .motion import Motion, arrivals, break_off


@dataclass(frozen=True)
class Flight:
    """One UAV's transit, world frame (metres, seconds, radians)."""

    uav: int
    level: int  # destination level
    arrival: float  # T
    length: float  # flown: v T
    min_length: float  # the Dubins airplane length to the join-in pose (<= v T)
    break_off: tuple  # (x, y, z, heading)
    join_in: tuple
    word: str  # the 2-D Dubins word of the path
    case: str  # low | medium | high


@dataclass(frozen=True)
class Flights:
    failure_phase: float  # phase of level 1 at t = 0 (deployment: the base heading)
    phases: dict  # destination level -> its phase reference psi_l, radians
    flights: list  # of Flight, by uav
    recovery_time: float  # the latest arrival, 0 without flights
    distance: float  # sum of v T


#: The airplane path of each flight, jitted (eager, its many small ops compile one by one).
_airplane_path = jax.jit(airplane_path)


#: Poses sampled along every drawn path, evenly spaced in horizontal distance.
PATH_SAMPLES = 400


@functools.partial(jax.jit, static_argnames="n", compiler_options=RUN_FEW_TIMES)
def sample_paths(q0, q1, radius, climb, *, n):
    """The airplane paths from poses ``q0`` to ``q1`` (B, 4) and ``n`` poses along each.

    The flights' words and the figures' drawn paths both come from this one program (at one
    batch size): a cold report compiles it once instead of it and :data:`_airplane_path`.
    Compiled for its size (:data:`~mcres.util.programs.RUN_FEW_TIMES`), its float32 lengths
    and poses round differently from the default level's, by about 2e-7 of a length; the
    words and altitude cases are the same (``tests/test_report_cache.py``)."""
    path = airplane_path(q0, q1, radius, climb)
    return path, sample_airplane_path(q0, path, n)


#: Flights per call of :data:`_airplane_path` (the last batch padded).
PATH_ROWS = 64


def _fly(motion: Motion, starts: np.ndarray, ends_centre: np.ndarray, levels: np.ndarray,
         uavs: list, origin_offset: np.ndarray, failure_phase: float) -> Flights:
    """Choose each level's phase reference and describe every flight (host, world frame).

    ``starts`` (B, 4) world break-off poses; ``ends_centre`` (B, 2) world destination centres;
    the arrival search runs relative to ``origin_offset`` (B, 2), which keeps float32 exact
    enough far from the grid origin.
    """
    if not uavs:
        return Flights(failure_phase, {}, [], 0.0, 0.0)
    local = starts.copy()
    local[:, :2] -= origin_offset
    found = saved_arrays("arrivals", _arrivals, motion, local, ends_centre - origin_offset,
                         np.asarray(levels))
    T, length, join = found["T"], found["length"], found["join"]
    N = motion.phase_grid
    phases, pick = {}, np.zeros(len(uavs), np.int64)
    for level in np.unique(levels):
        at = levels == level
        best = int(np.argmin(T[at].max(axis=0)))  # the first of the smallest latest arrivals
        phases[int(level)] = 2 * np.pi * best / N
        pick[at] = best
    rows = np.arange(len(uavs))
    t, d, theta = T[rows, pick], length[rows, pick], join[rows, pick]
    radius = np.asarray(motion.radius)[levels - 1]
    join_in = np.stack([ends_centre[:, 0] + radius * np.cos(theta),
                        ends_centre[:, 1] + radius * np.sin(theta),
                        np.asarray(motion.altitude)[levels - 1],
                        np.mod(theta + np.pi / 2, 2 * np.pi)], axis=1)
    local_join = join_in.copy()
    local_join[:, :2] -= origin_offset
    words = saved_arrays("airplane_words", _words, motion, local, local_join)
    word, case = words["word"], words["case"]
    flights = [Flight(int(u), int(levels[b]), float(t[b]), float(motion.speed * t[b]), float(d[b]),
                      tuple(float(v) for v in starts[b]), tuple(float(v) for v in join_in[b]),
                      WORDS[int(word[b])], CASES[int(case[b])]) for b, u in enumerate(uavs)]
    return Flights(failure_phase, phases, flights, float(t.max()), float(motion.speed * t.sum()))


def _arrivals(motion: Motion, start, centres, levels) -> dict:
    """:func:`mcres.transits.motion.arrivals`, as a dict of arrays (:func:`saved_arrays`)."""
    T, length, join = arrivals(motion, start, centres, levels)
    return {"T": T, "length": length, "join": join}


def _words(motion: Motion, start, join_in) -> dict:
    """The Dubins word and altitude case of the shortest airplane path from each ``start``
    pose to its ``join_in`` pose (B, 4 each, one local frame)."""
    # The program that samples the figures' paths, at their sample count: one program for a
    # scenario's movers, the deployment and the figures (its poses are not needed here).
    paths = sampled_paths(start, join_in, motion.turn_radius, motion.climb)
    return {"word": paths["word"], "case": paths["case"]}


def sampled_paths(q0: np.ndarray, q1: np.ndarray, radius: float, climb: float,
                  samples: int = PATH_SAMPLES) -> dict:
    """The airplane paths from poses ``q0`` to ``q1`` (F >= 1, 4) and ``samples`` poses along
    each, by :func:`sample_paths` in batches of :data:`PATH_ROWS` (one size: a size per call
    traced and loaded the big path program twice per report): the path's fields and
    ``poses``."""
    parts, poses = [], []
    for lo in range(0, len(q0), PATH_ROWS):
        hi = min(len(q0), lo + PATH_ROWS)
        # float32 on the host: a conversion on the device is a program of its own (a
        # compile in every cold report); the rounding is the same.
        a, b = (pad_rows(x[lo:hi], PATH_ROWS).astype(np.float32) for x in (q0, q1))
        path, pose = jax.device_get(sample_paths(a, b, np.float32(radius), np.float32(climb),
                                                 n=samples))
        parts.append({name: np.asarray(v)[: hi - lo] for name, v in path._asdict().items()})
        poses.append(np.asarray(pose)[: hi - lo])
    fields = {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
    return {**fields, "poses": np.concatenate(poses)}


def trial_phase(motion: Motion, seed: int, trial: int) -> float:
    """Level 1's phase at the failures of Monte-Carlo trial ``trial`` (as the engine draws it)."""
    if motion.failure_phase is not None:
        return motion.failure_phase
    index = int(saved_arrays("trial_phase", _phase_index, seed, trial, motion.phase_grid)["index"])
    return 2 * math.pi * index / motion.phase_grid


def _phase_index(seed: int, trial: int, phase_grid: int) -> dict:
    # The key made as the Monte Carlo makes it (any seed), the trial an int32 as its index.
    return {"index": _drawn_phase(jax.random.key(seed), np.int32(trial), phase_grid=phase_grid)}


@functools.partial(jax.jit, static_argnames="phase_grid", compiler_options=RUN_FEW_TIMES)
def _drawn_phase(key, trial, *, phase_grid):
    # One small program, where the key's fold and the draw ran as two (two compiles in a
    # cold report); integer arithmetic only, so the same index at any optimisation level.
    return failure_phase_index(jax.random.fold_in(key, trial), phase_grid)


def scenario_flights(motion: Motion, packing, level: list, cell: list, phi0: float) -> Flights:
    """The transits of one scenario's movers (final ``level`` and ``cell`` per UAV, SPEC 6)."""
    movers = [u for u, lv in enumerate(level) if lv >= 2]
    leaf = packing.centers(1)
    lv = np.asarray([level[u] for u in movers], dtype=np.int64)
    dest = np.asarray([packing.origin + (np.asarray(cell[u]) + 0.5) * packing.side(level[u])
                       for u in movers]).reshape(-1, 2)
    starts = np.tile(break_off(motion, phi0), (len(movers), 1))
    starts[:, :2] += leaf[movers]
    return _fly(motion, starts, dest, lv, movers, leaf[movers], phi0)


def deployment(motion: Motion, packing, base) -> Flights:
    """Every UAV from the base pose (ground level) to its leaf's level-1 circle, in phase."""
    n = packing.n_leaves
    start = np.tile([base.x, base.y, 0.0, base.heading], (n, 1))
    origin = np.tile([base.x, base.y], (n, 1))
    return _fly(motion, start, packing.centers(1), np.ones(n, np.int64), list(range(n)), origin,
                base.heading)


def default_base(config):
    """The config's base in local metres, or the area's south-west corner heading east."""
    base = config.base
    if base is not None and base.lat is not None:  # SPEC 11: a base on the map
        x, y = config.area.frame.from_lonlat(base.lon, base.lat)
        return Base(x=float(x), y=float(y), heading=base.heading)
    if base is not None:
        return base
    area = config.area.local  # metres, also for an area given on the map
    return Base(x=min(area.x), y=min(area.y), heading=0.0)
