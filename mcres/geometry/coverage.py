"""Effective coverage per UAV (the paper's ``E_k``, issue 18), on the host with shapely.

At deployment UAV ``k`` loiters at level 1 around its leaf's centre; over one loiter its
footprint sweeps the annulus between ``max(0, r_1 - r_c)`` and ``r_1 + r_c``
(:func:`mcres.geometry.levels.footprint`). ``E_k`` is the part of the area inside that
annulus, m^2. Annuli of neighbours overlap (the outer radius ``r_1 + r_c`` is about twice the
leaf's circumradius), so the total overlap ``sum E_k - area(A ∩ union of annuli)`` says how
much of the swept area is seen twice or more.
"""

from __future__ import annotations

import numpy as np
import shapely

from .levels import footprint

#: Segments per quarter circle of the buffered disks: the polygon's area is short of the
#: circle's by a relative 2e-4 (at 32), small beside the leaf weights' integer rounding.
QUAD_SEGS = 32


def effective_coverage(packing, vehicle) -> dict:
    """``{"per_uav": [E_k, ...], "total": sum, "union": area covered at all, "overlap":
    total - union, "area": area(A)}``, m^2, for the level-1 deployment."""
    row = footprint(vehicle, packing.leaf_side, 1)
    centres = shapely.points(packing.centers(1))
    outer = shapely.buffer(centres, row["outer_radius"], quad_segs=QUAD_SEGS)
    swept = outer
    if row["blind_hole_radius"] > 0:
        holes = shapely.buffer(centres, row["blind_hole_radius"], quad_segs=QUAD_SEGS)
        swept = shapely.difference(outer, holes)
    shapely.prepare(packing.area)
    seen = shapely.intersection(packing.area, swept)
    per_uav = shapely.area(seen)
    union = float(shapely.union_all(seen).area)
    total = float(np.sum(per_uav))
    return {"per_uav": [float(e) for e in per_uav], "total": total, "union": union,
            "overlap": total - union, "area": float(packing.area.area)}
