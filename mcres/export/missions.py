"""The missions of one fleet state, in local metres: what every exporter writes (SPEC 11).

A state is the plan (every UAV on its leaf's level-1 circle) or a scenario's state after
recovery (``failed``): the movers on their new circles, the failed UAVs without a mission.
Each mission is: take off from the base, fly to the break-in point (where the UAV joins its
circle), loiter there without end. The break-in point is where the Dubins airplane path of
SPEC 6 joins the circle (the deployment's for a UAV that stays on its leaf, the recovery's for
a mover); without transitions it is the point of the circle nearest to where the UAV comes
from (the base, or the centre it left).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Base
from ..config.geography import GeoFrame, require_frame
from ..geometry.levels import altitude, loiter_radius
from ..geometry.packing import Packing
from ..sim.model import Model
from ..sim.scenario import scenarios
from ..transits.flights import default_base


@dataclass(frozen=True)
class Mission:
    """One UAV's mission; local metres, altitudes above the base (home)."""

    uav: int
    level: int
    center: tuple[float, float]
    radius: float  # r_l; the UAV circles counter-clockwise (SPEC 6)
    altitude: float  # h_l
    break_in: tuple[float, float]  # on the circle
    moved_from: tuple[float, float] | None = None  # the level-1 centre a mover left


@dataclass(frozen=True)
class Fleet:
    """The missions of one state, with what the exporters need to put them on the map."""

    packing: Packing
    frame: GeoFrame
    base: Base
    levels: int
    base_altitude: float  # h_1, where a mover's flight starts
    missions: list  # of Mission, by UAV id (failed UAVs have none)
    failed: list  # UAV ids
    occupant: dict  # (level, (i, j)) -> the UAV over that cell

    def lonlat(self, xy) -> np.ndarray:
        """Local metres (..., 2) to (..., 2) longitude, latitude in degrees."""
        xy = np.asarray(xy, dtype=float)
        lon, lat = self.frame.to_lonlat(xy[..., 0], xy[..., 1])
        return np.stack([np.asarray(lon), np.asarray(lat)], axis=-1)


def _nearest_on_circle(center: np.ndarray, radius: float, start: np.ndarray) -> tuple:
    away = np.asarray(start, float) - center
    norm = float(np.hypot(*away))
    direction = away / norm if norm > 0 else np.array([1.0, 0.0])
    return tuple(float(v) for v in center + radius * direction)


def fleet(model: Model, failed: list[int] | None = None, phase: float | None = None) -> Fleet:
    """The missions of the plan, or with ``failed`` of the state after recovery (level 1's
    phase at the failures ``phase``, radians; default as ``mcres scenario``)."""
    config, packing = model.config, model.packing
    frame, base = require_frame(config.area), default_base(config)
    n, vehicle = packing.n_leaves, config.vehicle
    leaf = packing.centers(1)
    level = [1] * n
    cell = [tuple(int(v) for v in ij) for ij in packing.cells[0]]
    joins: dict[int, tuple] = {}
    if model.timed:
        joins = {f.uav: f.join_in[:2] for f in model.deployment().flights}
    if failed is not None:
        model.failed_mask(failed)  # ConfigError (--fail) for an unknown or repeated id
        result = scenarios(model, [failed], phase, flights=True)[0]
        level, cell = result.level, result.cell
        if result.flights is not None:
            joins.update({f.uav: f.join_in[:2] for f in result.flights.flights})
    missions, occupant = [], {}
    for u in range(n):
        if level[u] == 0:
            continue
        lv = level[u]
        center = packing.origin + (np.asarray(cell[u]) + 0.5) * packing.side(lv)
        radius = loiter_radius(vehicle, lv)
        moved = tuple(float(v) for v in leaf[u]) if lv != 1 else None
        came_from = leaf[u] if moved is not None else np.array([base.x, base.y])
        # A mover's flight (from its leaf's circle) replaced its deployment's in ``joins``.
        break_in = joins.get(u) or _nearest_on_circle(center, radius, came_from)
        missions.append(Mission(u, lv, (float(center[0]), float(center[1])), radius,
                                altitude(vehicle, lv), tuple(float(v) for v in break_in), moved))
        occupant[(lv, tuple(cell[u]))] = u
    return Fleet(packing, frame, base, packing.levels, vehicle.base_altitude, missions,
                 [u for u in range(n) if level[u] == 0], occupant)
