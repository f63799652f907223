"""The level-homogeneous square packing (SPEC section 1), computed once on the host.

The area is a shapely polygon; the packing is a quadtree of squares anchored at the grid
origin ``(m, m)``. A level-``l`` cell ``(i, j)`` is the square
``[m + i a_l, m + (i+1) a_l] x [m + j a_l, m + (j+1) a_l]`` with ``a_l = 2^(l-1) a``. Leaves are
level 1; the root squares (level ``L+1``) tile the area's bounding box. Everything here is
numpy and shapely; the engine receives the arrays, never the geometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.validation import explain_validity

from ..config import Area, Config, ConfigError
from .levels import footprint, smallest_fov_deg

#: Hard cap on the number of leaf positions the packing grid may hold; beyond it the tables
#: would not fit in memory on an ordinary machine.
MAX_GRID_LEAVES = 4_000_000


#: Neighbour offsets (di, dj) in the order the lending rule tries them: the four edge
#: neighbours before the four corner neighbours, each group in cell order (bottom row first,
#: left to right).
NEIGHBOUR_OFFSETS = ((0, -1), (-1, 0), (1, 0), (0, 1), (-1, -1), (1, -1), (-1, 1), (1, 1))


def area_polygon(area: Area) -> Polygon:
    """The area as a valid shapely polygon with holes, or ConfigError naming what is wrong."""
    outer = Polygon(area.points())
    if not outer.is_valid:
        raise ConfigError("area", f"the outer polygon is not valid: {explain_validity(outer)}")
    if outer.area <= 0:
        raise ConfigError("area", "the outer polygon has zero area")
    holes = []
    for k, ring in enumerate(area.holes):
        hole = Polygon(ring.points())
        field = f"area.holes.{k}"
        if not hole.is_valid:
            raise ConfigError(field, f"the hole is not a valid polygon: {explain_validity(hole)}")
        if hole.area <= 0:
            raise ConfigError(field, "the hole has zero area")
        if not outer.contains(hole):
            raise ConfigError(field, "the hole is not inside the outer polygon")
        for m, other in enumerate(holes):
            if hole.intersection(other).area > 0:
                raise ConfigError(field, f"the hole overlaps area.holes.{m}")
        holes.append(hole)
    polygon = Polygon(outer.exterior.coords, [h.exterior.coords for h in holes])
    if not polygon.is_valid:
        raise ConfigError("area", f"the area with its holes is not valid: {explain_validity(polygon)}")
    return polygon


def check_footprints(vehicle, side: float, levels: int) -> list[dict]:
    """Every level's :func:`~mcres.geometry.levels.footprint`; ConfigError unless each level's
    cells are seen (``vehicle.fov_deg`` when level 1's are not, else ``packing.levels``)."""
    rows = [footprint(vehicle, side, level) for level in range(1, levels + 1)]
    if not rows[0]["seen"]:
        first = rows[0]
        # Rounded up, so that the angle printed is one that passes.
        need = math.ceil(smallest_fov_deg(vehicle, side) * 1e4 - 1e-6) / 1e4
        raise ConfigError(
            "vehicle.fov_deg",
            f"{vehicle.fov_deg:g} degrees cannot see the whole level-1 cell: the footprint "
            f"r_c = h_1 tan(fov) = {first['footprint_radius']:.1f} m on the loiter circle of "
            f"{first['loiter_radius']:g} m leaves a blind hole of radius "
            f"{first['blind_hole_radius']:.1f} m around the cell centre; the smallest angle "
            f"that sees it is {need:g} degrees (atan(max(r_1, a / sqrt(2) - r_1) / h_1))")
    unseen = [row["level"] for row in rows if not row["seen"]]
    if unseen:
        raise ConfigError(
            "packing.levels",
            f"the cells of level {unseen[0]} are not seen by the sensor (blind hole "
            f"{rows[unseen[0] - 1]['blind_hole_radius']:.1f} m), so levels {unseen[0]}.."
            f"{levels} are unusable; use packing.levels <= {unseen[0] - 1}")
    return rows


def leaf_side(r_min: float, levels: int, rule: str) -> float:
    """Side ``a`` of a level-1 cell, metres (SPEC 1)."""
    if rule == "inscribed":
        return math.sqrt(2.0) * r_min
    side = 2.0**levels * r_min
    while side > math.sqrt(2.0) * r_min:
        side /= 2.0
    return side


def config_leaf_side(config: Config) -> float:
    """The leaf side ``a`` of ``config``'s packing (:func:`leaf_side`), known before packing."""
    return leaf_side(config.vehicle.min_loiter_radius, config.packing.levels,
                     config.packing.leaf_side)


@dataclass(frozen=True, eq=False)
class Packing:
    """Deployed leaves and the cells above them.

    ``cells[l-1]`` holds the ``(i, j)`` indices of the level-``l`` cells in SPEC order
    (ascending ``(j, i)``); ``cells[0]`` are the leaves, one UAV each, whose position in that
    array is the UAV id. ``ancestors[u, l-1]`` is the index in ``cells[l-1]`` of leaf ``u``'s
    level-``l`` ancestor.
    """

    area: Polygon
    origin: float  # m: the grid origin is (origin, origin)
    leaf_side: float  # a, metres
    levels: int  # L
    roots: tuple[int, int]  # number of root squares along x and y
    cells: tuple[np.ndarray, ...]
    weights: np.ndarray  # area(leaf ∩ A), m^2, per leaf
    footprints: tuple[dict, ...] = ()  # per level: what the sensor sees (check_footprints)

    @property
    def n_leaves(self) -> int:
        return len(self.cells[0])

    def side(self, level: int) -> float:
        """Side of a level-``level`` cell, metres."""
        return self.leaf_side * 2.0 ** (level - 1)

    def centers(self, level: int) -> np.ndarray:
        """Centres of the level-``level`` cells, metres, shape (C_l, 2)."""
        return self.origin + (self.cells[level - 1] + 0.5) * self.side(level)

    def counts(self) -> dict[int, int]:
        return {level: len(c) for level, c in enumerate(self.cells, start=1)}

    def grid_shape(self, level: int) -> tuple[int, int]:
        """(rows, columns) of the level-``level`` grid over all root squares."""
        scale = 2 ** (self.levels + 1 - level)
        return self.roots[1] * scale, self.roots[0] * scale

    @cached_property
    def ancestors(self) -> np.ndarray:
        """Index of every leaf's level-``l`` ancestor in ``cells[l-1]``, shape (n, L)."""
        out = np.empty((self.n_leaves, self.levels), dtype=np.int64)
        for level in range(1, self.levels + 1):
            lookup = self.cell_index(level)
            ij = self.cells[0] >> (level - 1)
            out[:, level - 1] = lookup[ij[:, 1], ij[:, 0]]
        return out

    def cell_index(self, level: int) -> np.ndarray:
        """A (rows, columns) grid holding each level-``level`` cell's index, -1 where none."""
        grid = np.full(self.grid_shape(level), -1, dtype=np.int64)
        ij = self.cells[level - 1]
        grid[ij[:, 1], ij[:, 0]] = np.arange(len(ij))
        return grid

    def neighbours(self, level: int) -> np.ndarray:
        """Adjacent level-``level`` cells of every cell in lending order, -1 padded, (C_l, 8)."""
        lookup = self.cell_index(level)
        rows, cols = lookup.shape
        ij = self.cells[level - 1]
        out = np.full((len(ij), len(NEIGHBOUR_OFFSETS)), -1, dtype=np.int64)
        for k, (di, dj) in enumerate(NEIGHBOUR_OFFSETS):
            i, j = ij[:, 0] + di, ij[:, 1] + dj
            inside = (i >= 0) & (i < cols) & (j >= 0) & (j < rows)
            out[inside, k] = lookup[j[inside], i[inside]]
        return out

    def document(self, frame=None) -> dict:
        """The packing as ``mcres plan --json`` prints it: leaves (id, cell, centre, side,
        weight), cells per level, grid origin and leaf side (metres, m^2); with a
        :class:`~mcres.config.geography.GeoFrame`, every leaf's centre also as ``lonlat``
        (degrees) and the frame as ``geo`` (SPEC 11)."""
        centers = self.centers(1)
        doc = {
            "leaves": [
                {"id": u, "i": int(i), "j": int(j), "center": [float(x), float(y)],
                 "side": self.leaf_side, "weight": float(w)}
                for u, ((i, j), (x, y), w) in enumerate(zip(self.cells[0], centers, self.weights))
            ],
            "cells": {str(level): count for level, count in self.counts().items()},
            "origin": [self.origin, self.origin],
            "leaf_side": self.leaf_side,
            "footprints": [dict(row) for row in self.footprints],
        }
        if frame is not None:
            lon, lat = frame.to_lonlat(centers[:, 0], centers[:, 1])
            for leaf, a, b in zip(doc["leaves"], lon, lat):
                leaf["lonlat"] = [float(a), float(b)]
            doc["geo"] = frame.document()
        return doc

    def effective_coverage(self, vehicle) -> dict:
        """Each UAV's effective coverage ``E_k`` and the total overlap, m^2
        (:func:`mcres.geometry.coverage.effective_coverage`)."""
        from .coverage import effective_coverage

        return effective_coverage(self, vehicle)

    def leaf_boxes(self) -> np.ndarray:
        """Shapely boxes of the deployed leaves."""
        lo = self.origin + self.cells[0] * self.leaf_side
        return shapely.box(lo[:, 0], lo[:, 1], lo[:, 0] + self.leaf_side, lo[:, 1] + self.leaf_side)


def _sorted_cells(ij: np.ndarray) -> np.ndarray:
    ij = np.unique(ij, axis=0)
    return ij[np.lexsort((ij[:, 0], ij[:, 1]))]


def build_packing(config: Config) -> Packing:
    """Pack ``config.area`` with squares (SPEC 1); raises ConfigError for unusable input."""
    area = config.area.local  # a map area runs in local metres (SPEC 11)
    polygon = area_polygon(area)
    levels = config.packing.levels
    r_min = config.vehicle.min_loiter_radius
    a = config_leaf_side(config)
    footprints = check_footprints(config.vehicle, a, levels)
    xs, ys = np.asarray(area.x), np.asarray(area.y)
    m = float(min(xs.min(), ys.min()))
    root_side = a * 2**levels
    roots = (
        max(1, math.ceil((xs.max() - m) / root_side - 1e-12)),
        max(1, math.ceil((ys.max() - m) / root_side - 1e-12)),
    )
    nx, ny = roots[0] * 2**levels, roots[1] * 2**levels
    if nx * ny > MAX_GRID_LEAVES:
        fit = r_min * math.sqrt(nx * ny / MAX_GRID_LEAVES)
        raise ConfigError(
            "vehicle.min_loiter_radius",
            f"the area would need a grid of {nx * ny:,} leaf cells (at most {MAX_GRID_LEAVES:,} "
            f"fit in memory); use min_loiter_radius >= {math.ceil(fit)} m or a smaller area",
        )

    # Only grid positions near the area are candidates; shapely then decides each one.
    minx, miny, maxx, maxy = polygon.bounds
    i0, j0 = max(0, int((minx - m) // a) - 1), max(0, int((miny - m) // a) - 1)
    i1, j1 = min(nx, int((maxx - m) // a) + 2), min(ny, int((maxy - m) // a) + 2)
    jj, ii = np.mgrid[j0:j1, i0:i1]
    ii, jj = ii.ravel(), jj.ravel()
    lo_x, lo_y = m + ii * a, m + jj * a
    shapely.prepare(polygon)
    if config.packing.keep == "overlap":
        boxes = shapely.box(lo_x, lo_y, lo_x + a, lo_y + a)
        weight = np.where(
            shapely.contains_properly(polygon, boxes),
            a * a,
            shapely.area(shapely.intersection(polygon, boxes)),
        )
        keep = weight > 1e-9 * a * a
    else:
        corners = [(lo_x, lo_y), (lo_x + a, lo_y), (lo_x, lo_y + a), (lo_x + a, lo_y + a)]
        keep = np.zeros(ii.shape, dtype=bool)
        for cx, cy in corners:
            keep |= shapely.contains_xy(polygon, cx, cy)
        boxes = shapely.box(lo_x[keep], lo_y[keep], lo_x[keep] + a, lo_y[keep] + a)
        weight = np.zeros(ii.shape)
        weight[keep] = shapely.area(shapely.intersection(polygon, boxes))
    if not keep.any():
        raise ConfigError("area", "no packing square overlaps the area")

    leaves = np.stack([ii[keep], jj[keep]], axis=1)
    order = np.lexsort((leaves[:, 0], leaves[:, 1]))
    leaves, leaf_weight = leaves[order], weight[keep][order]
    cells = [leaves]
    for level in range(2, levels + 1):
        cells.append(_sorted_cells(leaves >> (level - 1)))
    return Packing(
        area=polygon,
        origin=m,
        leaf_side=a,
        levels=levels,
        roots=roots,
        cells=tuple(cells),
        weights=leaf_weight,
        footprints=tuple(footprints),
    )
