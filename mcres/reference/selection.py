"""The plain reference of SPEC 10's arrival key: one candidate, one destination, written out.

The key of a candidate for a level-``l`` destination is its earliest in-phase arrival with
the destination level's phase reference still free (nothing flies there at ``t = 0``): it
joins at any phase ``theta`` once its path there fits, so the key is the shortest path to a
join pose, ``min_theta D(theta)``, over the join phases the arrival search samples, divided
by the speed and rounded to ``RESOLUTION_S``. The path is flown from the candidate's
break-off pose on its own leaf's level-1 circle at level 1's phase ``phi0``.

Borrowed, as in :mod:`mcres.reference.transits`: the Dubins airplane length and the arrival
rule's constants (``OVERSAMPLE``, ``RESOLUTION_S``). No tables, no symmetry: the offset is
used as it is, in a frame centred on the candidate's leaf.
"""

from __future__ import annotations


def arrival_key(motion, phi0: float):
    """``key(level, dx, dy) -> int``: the arrival key (units of ``RESOLUTION_S``) of a
    candidate to a level-``level`` destination whose centre lies ``(dx, dy)`` half leaf sides
    from the candidate's leaf centre; memoised (the rules ask for the same ones again)."""
    import math

    import numpy as np

    from ..transits.motion import OVERSAMPLE
    from ..transits.selection import RESOLUTION_S
    from .transits import path_length

    r1, h1 = motion.radius[0], motion.altitude[0]
    start = (r1 * math.cos(phi0), r1 * math.sin(phi0), h1, phi0 + math.pi / 2)
    samples = motion.phase_grid * OVERSAMPLE
    theta = 2 * np.pi * np.arange(samples) / samples
    known: dict[tuple[int, int, int], int] = {}

    def key(level: int, dx: int, dy: int) -> int:
        if (level, dx, dy) not in known:
            a, r, h = motion.leaf_side, motion.radius[level - 1], motion.altitude[level - 1]
            join = np.stack([dx * a / 2 + r * np.cos(theta), dy * a / 2 + r * np.sin(theta),
                             np.full_like(theta, h), theta + np.pi / 2], axis=-1)
            pose = np.broadcast_to(np.asarray(start, dtype=np.float64), join.shape)
            lengths = path_length()(pose.astype(np.float32), join.astype(np.float32),
                                    motion.turn_radius, motion.climb)
            shortest = float(np.min(np.asarray(lengths)))
            known[(level, dx, dy)] = int(np.rint(shortest / motion.speed / RESOLUTION_S))
        return known[(level, dx, dy)]

    return key
