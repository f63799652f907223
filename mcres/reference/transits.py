"""The plain reference of SPEC 6's transits: mover by mover, phase by phase, world frame.

The borrowed pieces are the Dubins airplane length, from :mod:`mcres.geometry.airplane` (held
to independent constructions by its own tests), and the arrival rule's two constants from
:mod:`mcres.transits.motion` (``OVERSAMPLE``, ``FIT_TOLERANCE``). Everything else is written
out directly: no tables, no symmetry, no classes.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

from .rules import Outcome, centre, packing_leaf


@dataclass
class Transit:
    """One mover's flight."""

    uav: int
    level: int  # destination level
    arrival: float  # T, seconds
    join_phase: float  # radians (unwrapped: psi + v T / r)
    length: float  # the path's length at that join pose, metres (<= v T)


@dataclass
class Transits:
    phases: dict[int, int]  # destination level -> chosen psi index on the grid
    transits: list[Transit]
    recovery_time: float  # latest arrival, seconds (0 without movers)
    distance: float  # sum of v T over movers, metres


@functools.cache
def path_length():
    """The borrowed airplane-path length, compiled once per shape of poses. Run eagerly it is
    a few thousand small XLA calls, about 30 ms per call, and the reference calls it twice
    per mover (the same function either way)."""
    import jax

    from ..geometry.airplane import airplane_path_length

    return jax.jit(airplane_path_length)


def earliest_arrivals(start, centre_xy, radius, altitude, speed, turn_radius, climb,
                      phase_grid, oversample):
    """For every psi of the grid: (T, join phase, length) of one mover, as SPEC 6 defines them.

    ``start`` is the break-off pose (x, y, z, heading); the destination circle has centre
    ``centre_xy``, radius ``radius`` and altitude ``altitude``. Join phases are tried at
    ``phase_grid * oversample`` samples per turn; see :mod:`mcres.transits.motion` for the rule.
    """
    import numpy as np

    from ..transits.motion import FIT_TOLERANCE

    def length(theta):
        theta = np.asarray(theta, dtype=np.float64)
        join = np.stack([centre_xy[0] + radius * np.cos(theta), centre_xy[1] + radius * np.sin(theta),
                         np.full_like(theta, altitude), theta + np.pi / 2], axis=-1)
        pose = np.broadcast_to(np.asarray(start, dtype=np.float64), join.shape)
        return np.asarray(path_length()(pose.astype(np.float32), join.astype(np.float32),
                                        turn_radius, climb), dtype=np.float64)

    samples = phase_grid * oversample
    one_turn = length(2 * np.pi * np.arange(samples) / samples)
    turns = 2 + int(np.ceil(one_turn.max() / (2 * np.pi * radius)))
    theta = 2 * np.pi * np.arange(samples * turns) / samples
    d = np.tile(one_turn, turns)
    found = []
    for m in range(phase_grid):
        psi = 2 * np.pi * m / phase_grid
        fits = radius * (theta - psi) >= d
        fits[: m * oversample + 1] = False  # only samples after psi
        j = int(np.argmax(fits))  # the first sample where the path fits
        h0 = radius * (theta[j - 1] - psi) - d[j - 1]
        h1 = radius * (theta[j] - psi) - d[j]
        found.append((psi, j, theta[j - 1] + (theta[j] - theta[j - 1]) * (-h0) / (h1 - h0)))
    d_mid = length([mid for _, _, mid in found])
    out = []
    for (psi, j, mid), dm in zip(found, d_mid):
        if dm <= radius * (mid - psi) + FIT_TOLERANCE * dm + 1e-3:
            out.append((radius * (mid - psi) / speed, mid, float(dm)))
        else:
            out.append((radius * (theta[j] - psi) / speed, theta[j], float(d[j])))
    return out


def transits(packing, motion, outcome: Outcome, phi0: float) -> Transits:
    """Arrivals of every mover of ``outcome`` (the rules' result) for failure phase ``phi0``."""
    import math

    from ..transits.motion import OVERSAMPLE

    a = packing.leaf_side
    by_level: dict[int, list[int]] = {}
    for u, level in enumerate(outcome.level):
        if level >= 2:
            by_level.setdefault(level, []).append(u)
    r1, h1 = motion.radius[0], motion.altitude[0]
    start = (r1 * math.cos(phi0), r1 * math.sin(phi0), h1, phi0 + math.pi / 2)
    phases, flights, latest = {}, [], 0.0
    for level, uavs in sorted(by_level.items()):
        options = {}
        for u in uavs:
            # Relative to the mover's own leaf centre (half-leaf units times a/2: metres).
            cx, cy = centre(level, outcome.cell[u])
            lx, ly = centre(1, packing_leaf(packing, u))
            options[u] = earliest_arrivals(
                start, ((cx - lx) * a / 2, (cy - ly) * a / 2), motion.radius[level - 1],
                motion.altitude[level - 1], motion.speed, motion.turn_radius, motion.climb,
                motion.phase_grid, OVERSAMPLE)
        worst = [max(options[u][m][0] for u in uavs) for m in range(motion.phase_grid)]
        best = min(range(motion.phase_grid), key=lambda m: (worst[m], m))
        phases[level] = best
        latest = max(latest, worst[best])
        for u in uavs:
            t, phase, length = options[u][best]
            flights.append(Transit(u, level, t, phase, length))
    return Transits(phases, sorted(flights, key=lambda f: f.uav), latest,
                    sum(motion.speed * f.arrival for f in flights))
