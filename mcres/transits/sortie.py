"""Flights of a later event of a sortie (SPEC 8): break-off from any circle, at any time.

A mover breaks off the circle it is on at the event time ``t`` (a mover still in flight
finishes its flight and breaks off when it joins, at its arrival time ``b > t``), at the
phase its level has then, ``psi_l + (v / r_l) b``, and flies to its new circle, joining in
phase. A level keeps its phase reference once set; a level without one gets it from its
first movers, who choose it on the phase grid to minimise their latest arrival, relative to
``t = 0`` (SPEC 8).

Arrival tables are searched per phase reference on the grid of ``transitions.phase_grid``
values (:func:`mcres.transits.motion.arrivals`). Seen from its break-off time ``b``, the
destination's reference is ``psi_d + (v / r_d) b``, which is in general not a grid value:
it is **quantised to the nearest grid value**, so a mover joins up to half a grid step
(0.5 degrees at 360 values) off its level's exact phase. Host code, for ``mcres scenario
--then``; the Monte Carlo of sorties takes transits as instantaneous.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from ..geometry.airplane import CASES
from ..geometry.dubins import WORDS
from ..util.arrays import pad_rows, power_of_two
from .flights import Flight, Flights, _airplane_path
from .motion import Motion, arrivals


def _pose(motion: Motion, centre, level: int, phase: float) -> np.ndarray:
    """The pose (x, y, z, heading) on a level's circle around ``centre`` at ``phase``."""
    r, h = motion.radius[level - 1], motion.altitude[level - 1]
    phase = math.fmod(phase, 2 * math.pi)
    return np.array([centre[0] + r * math.cos(phase), centre[1] + r * math.sin(phase), h,
                     math.fmod(phase + math.pi / 2, 2 * math.pi)])


def event_flights(motion: Motion, movers: list, refs: dict, event_time: float) -> Flights:
    """The flights of one event's ``movers``: ``(uav, from_level, from_centre, to_level,
    to_centre, break_time)`` each (world metres, seconds). ``refs`` (level -> psi, level 1
    the failure phase) is updated in place with the references the movers choose.

    A flight's ``arrival`` is counted from the event: the event's recovery time is the
    latest one.
    """
    # Level 1's reference is the failure phase, reported apart (as in a plain scenario).
    above = lambda: {lv: p for lv, p in refs.items() if lv >= 2}  # noqa: E731
    if not movers:
        return Flights(refs[1], above(), [], 0.0, 0.0)
    N, v = motion.phase_grid, motion.speed
    omega = lambda level: v / motion.radius[level - 1]  # noqa: E731 (rad/s on a level)
    starts = np.stack([_pose(motion, c, lv, refs[lv] + omega(lv) * b)
                       for _, lv, c, _, _, b in movers])
    origin = np.array([c for _, _, c, _, _, _ in movers], dtype=np.float64)
    ends = np.array([c for *_, c, _ in movers], dtype=np.float64)
    to = np.array([m[3] for m in movers])
    breaks = np.array([m[5] for m in movers], dtype=np.float64)
    local = starts.copy()
    local[:, :2] -= origin
    T, length, join = arrivals(motion, local, ends - origin, to)
    pick = np.zeros(len(movers), np.int64)
    for level in np.unique(to):
        at = np.nonzero(to == level)[0]
        # Grid steps the destination's phase advances by each mover's break-off time.
        shift = np.rint(omega(level) * breaks[at] * N / (2 * math.pi)).astype(np.int64)
        if int(level) not in refs:
            rows = (np.arange(N)[:, None] + shift[None, :]) % N  # (candidate, mover)
            latest = (breaks[at][None, :] + T[at[None, :], rows]).max(axis=1)
            refs[int(level)] = 2 * math.pi * int(np.argmin(latest)) / N
        k = int(np.rint(refs[int(level)] * N / (2 * math.pi)))
        pick[at] = (k + shift) % N
    rows = np.arange(len(movers))
    tau, theta = T[rows, pick], join[rows, pick]
    radius = np.asarray(motion.radius)[to - 1]
    join_in = np.stack([ends[:, 0] + radius * np.cos(theta), ends[:, 1] + radius * np.sin(theta),
                        np.asarray(motion.altitude)[to - 1],
                        np.mod(theta + np.pi / 2, 2 * np.pi)], axis=1)
    local_join = join_in.copy()
    local_join[:, :2] -= origin
    size = power_of_two(max(len(movers), 8))
    path = _airplane_path(jnp.asarray(pad_rows(local, size), jnp.float32),
                          jnp.asarray(pad_rows(local_join, size), jnp.float32),
                          motion.turn_radius, motion.climb)
    word, case = np.asarray(path.word)[: len(movers)], np.asarray(path.case)[: len(movers)]
    arrival = breaks + tau - event_time
    flights = [Flight(int(m[0]), int(to[b]), float(arrival[b]), float(v * tau[b]),
                      float(length[b, pick[b]]), tuple(float(x) for x in starts[b]),
                      tuple(float(x) for x in join_in[b]), WORDS[int(word[b])],
                      CASES[int(case[b])]) for b, m in enumerate(movers)]
    return Flights(refs[1], above(), flights, float(arrival.max()), float(v * tau.sum()))
