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
