"""Flights of a later event of a sortie (SPEC 8): break-off from any circle, at any time.

A mover breaks off the circle it is on at the event time ``t`` (a mover still in flight
finishes its flight and breaks off when it joins, at its arrival time ``b > t``), at the
phase its level has then, and flies to its new circle, joining in phase. A level keeps its
phase reference once set; a level without one gets it from its first movers, who choose it
on the phase grid to minimise their latest arrival, relative to ``t = 0`` (SPEC 8).

**Quantisation.** Both phases a flight depends on are taken on the grid of
``transitions.phase_grid`` values: a level's phase at time ``b`` is its reference (a grid
index; level 1's is the failure phase, rounded to the grid) plus ``rint(float32(b) *
rate_l)`` grid steps (:func:`mcres.transits.sortie_tables.grid_step`), for the break-off
phase and for the destination's reference seen from ``b`` alike. So a mover breaks off and
joins up to half a grid step (0.5 degrees at 360 values) off its level's exact phase, and
every flight is an item of the class tables of :mod:`mcres.transits.sortie_tables`,
computed here by the same function: the engine's sortie flights (:mod:`mcres.engine.flight`)
gather the same numbers, and times are kept in float32 as there. Host code, for ``mcres
scenario --then`` and the tests.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from ..geometry.airplane import CASES
from ..geometry.dubins import WORDS
from ..util.arrays import pad_rows, power_of_two
from .flights import Flight, Flights, _airplane_path
from .motion import Motion
from .sortie_tables import canon, centre_lattice, class_arrivals, grid_step


def phase_index(motion: Motion, phase: float) -> int:
    """The grid index nearest to a phase (radians)."""
    N = motion.phase_grid
    return int(np.rint(phase * N / (2 * math.pi))) % N


def event_flights(motion: Motion, origin, movers: list, refs: dict, event_time: float,
                  arrived: dict) -> Flights:
    """The flights of one event's ``movers``: ``(uav, from_level, from_cell, to_level,
    to_cell, break_time)`` each (cells ``(i, j)``, seconds, ``break_time`` float32).
    ``origin``: the packing's grid origin (world metres). ``refs`` (level -> grid index,
    level 1 the failure phase's) is updated in place with the references the movers choose;
    ``arrived[uav]`` gets each mover's arrival (float32 seconds from ``t = 0``).

    A flight's ``arrival`` is counted from the event: the event's recovery time is the
    latest one.
    """
    N = motion.phase_grid
    above = lambda: {lv: 2 * math.pi * p / N for lv, p in refs.items() if lv >= 2}  # noqa: E731
    failure_phase = 2 * math.pi * refs[1] / N
    if not movers:
        return Flights(failure_phase, above(), [], 0.0, 0.0)
    half = motion.leaf_side / 2
    start_at = np.array([centre_lattice(lv, c) for _, lv, c, _, _, _ in movers], np.int64)
    end_at = np.array([centre_lattice(tl, tc) for *_, tl, tc, _ in movers], np.int64)
    q, cx, cy = canon(end_at[:, 0] - start_at[:, 0], end_at[:, 1] - start_at[:, 1])
    frm = np.array([m[1] for m in movers])
    to = np.array([m[3] for m in movers])
    breaks = np.array([m[5] for m in movers], np.float32)
    quarter = q * (N // 4)
    start_row = (np.array([refs[int(lv)] for lv in frm]) + grid_step(motion, frm, breaks)) % N
    T, length, join = class_arrivals(motion, np.stack([frm, to, cx, cy], axis=1),
                                     (start_row - quarter) % N)
    base = grid_step(motion, to, breaks) - quarter
    for level in np.unique(to):
        at = np.nonzero(to == level)[0]
        if int(level) not in refs:
            cols = (np.arange(N)[:, None] + base[None, at]) % N  # (candidate, mover)
            latest = (breaks[at][None, :] + T[at[None, :], cols]).max(axis=1)
            refs[int(level)] = int(np.argmin(latest))
    col = (np.array([refs[int(lv)] for lv in to]) + base) % N
    rows = np.arange(len(movers))
    tau = T[rows, col]
    done = breaks + tau  # float32, as in the engine
    theta = join[rows, col].astype(np.float64) + quarter * (2 * math.pi / N)
    phi = 2 * math.pi * start_row / N
    origin = np.asarray(origin, np.float64)
    world = lambda at: origin + at * half  # noqa: E731
    r0, r1 = np.asarray(motion.radius)[frm - 1], np.asarray(motion.radius)[to - 1]
    alt = np.asarray(motion.altitude)
    starts = np.stack([world(start_at)[:, 0] + r0 * np.cos(phi),
                       world(start_at)[:, 1] + r0 * np.sin(phi), alt[frm - 1],
                       np.mod(phi + np.pi / 2, 2 * np.pi)], axis=1)
    join_in = np.stack([world(end_at)[:, 0] + r1 * np.cos(theta),
                        world(end_at)[:, 1] + r1 * np.sin(theta), alt[to - 1],
                        np.mod(theta + np.pi / 2, 2 * np.pi)], axis=1)
    return _described(motion, movers, starts, join_in, world(start_at), to, done, tau,
                      length[rows, col], event_time, arrived, failure_phase, above())


def _described(motion, movers, starts, join_in, local_origin, to, done, tau, length,
               event_time, arrived, failure_phase, phases) -> Flights:
    """The flights with their paths (world frame)."""
    v = motion.speed
    local, local_join = starts.copy(), join_in.copy()
    local[:, :2] -= local_origin
    local_join[:, :2] -= local_origin
    size = power_of_two(max(len(movers), 8))
    path = _airplane_path(jnp.asarray(pad_rows(local, size), jnp.float32),
                          jnp.asarray(pad_rows(local_join, size), jnp.float32),
                          motion.turn_radius, motion.climb)
    word, case = np.asarray(path.word)[: len(movers)], np.asarray(path.case)[: len(movers)]
    arrival = done.astype(np.float64) - event_time
    flights = []
    for b, m in enumerate(movers):
        arrived[int(m[0])] = done[b]
        flights.append(Flight(int(m[0]), int(to[b]), float(arrival[b]), float(v * tau[b]),
                              float(length[b]), tuple(float(x) for x in starts[b]),
                              tuple(float(x) for x in join_in[b]), WORDS[int(word[b])],
                              CASES[int(case[b])]))
    return Flights(failure_phase, phases, flights, float(arrival.max()),
                   float(v * tau.astype(np.float64).sum()))
