"""What each altitude level means for a UAV over one of its cells (SPEC 2), in one place.

A UAV at level ``l`` loiters at ``h_l = 2^(l-1) h_1`` on a circle of radius
``r_l = 2^(l-1) r_min``; its quality is ``q_l = h_1 / h_l = 2^(1-l)`` and its sensor footprint
has radius ``r_c = h_l tan(theta)``. Metres; the vehicle is the config's.
"""

from __future__ import annotations

import math


def scale(level: int) -> float:
    """``2^(l-1)``: how much larger every length of level ``level`` is than level 1's."""
    return 2.0 ** (level - 1)


def loiter_radius(vehicle, level: int) -> float:
    """``r_l``, metres."""
    return vehicle.min_loiter_radius * scale(level)


def altitude(vehicle, level: int) -> float:
    """``h_l``, metres."""
    return vehicle.base_altitude * scale(level)


def quality(level: int) -> float:
    """``q_l = 2^(1-l)``."""
    return 2.0 ** (1 - level)


def quality_unit(levels: int) -> int:
    """The integer that stands for quality 1 when level ``levels`` counts 1: ``2^(L-1)``, so
    that ``q_l * quality_unit`` is the whole number ``2^(L-l)`` (the engine sums those)."""
    return 2 ** (levels - 1)


def footprint_radius(vehicle, level: int) -> float:
    """``r_c = h_l tan(theta)``, metres."""
    return altitude(vehicle, level) * math.tan(math.radians(vehicle.fov_deg))


#: Relative tolerance of the footprint comparisons: tan(45°) is 0.9999999999999999 in floating
#: point, and the paper's vehicle (r_min = h_1, 45°) sits exactly on the boundary.
FOOTPRINT_RTOL = 1e-9


def footprint(vehicle, leaf_side: float, level: int) -> dict:
    """What the sensor sees of a level-``level`` cell over one loiter (issue 18), metres.

    The footprint of radius ``r_c = h_l tan(theta)`` rides the circle of radius ``r_l`` around
    the cell centre, so it sweeps the annulus between ``max(0, r_l - r_c)`` (the blind hole)
    and ``r_l + r_c``. The cell is **seen** iff that annulus holds the whole cell: no blind
    hole, and an outer radius of at least the cell's circumradius ``a_l / sqrt(2)``.
    """
    r, rc = loiter_radius(vehicle, level), footprint_radius(vehicle, level)
    circumradius = leaf_side * scale(level) / math.sqrt(2.0)
    hole = r - rc if r - rc > FOOTPRINT_RTOL * r else 0.0
    outer = r + rc
    return {"level": level, "loiter_radius": r, "altitude": altitude(vehicle, level),
            "footprint_radius": rc, "blind_hole_radius": hole, "outer_radius": outer,
            "cell_circumradius": circumradius,
            "seen": hole == 0.0 and outer >= circumradius * (1 - FOOTPRINT_RTOL)}


def smallest_fov_deg(vehicle, leaf_side: float, level: int = 1) -> float:
    """The smallest field of view (degrees) for which a level-``level`` cell is seen:
    ``atan(max(r_l, R_l - r_l) / h_l)`` with ``R_l`` the cell's circumradius."""
    r, h = loiter_radius(vehicle, level), altitude(vehicle, level)
    circumradius = leaf_side * scale(level) / math.sqrt(2.0)
    return math.degrees(math.atan(max(r, circumradius - r) / h))
