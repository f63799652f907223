"""Design sweeps (issue 18): a sweep over any parameter of the config, or a grid of two.

Every point of such a sweep has a config of its own (:meth:`Config.design_points`). The
points are grouped so that nothing is built twice: one packing per distinct geometry (area,
loiter radius, what the sensor must see, packing rules), one :class:`Model` and one
:class:`Simulator` per distinct config apart from its failures, whose failure settings become
that simulator's points. The engine's program is jitted on table shapes and traced arguments
(failure parameters, the speed), so points whose tables have the same shapes share one
compile.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from ..config import Config
from ..geometry.packing import Packing, build_packing
from .model import Model


@dataclass(frozen=True)
class DesignPoint:
    """One point of a design sweep: its swept values, its config and model, and where it runs
    (``group``: its simulator among :attr:`DesignPlan.groups`; ``index``: its failure setting
    among that simulator's points)."""

    values: dict[str, Any]
    config: Config
    model: Model
    group: int
    index: int

    def fields(self) -> dict:
        """``summary.json``'s ``design`` entry of the point: the swept values, the fleet size,
        the cells per level and the leaf side (metres)."""
        packing = self.model.packing
        return {"values": dict(self.values), "uavs": packing.n_leaves,
                "cells": {str(level): count for level, count in packing.counts().items()},
                "leaf_side": packing.leaf_side}


@dataclass(frozen=True)
class DesignPlan:
    """The points of a design sweep, headline first, and the (model, failure settings) pairs
    they run on; ``packings``: how many distinct geometries were packed."""

    points: list[DesignPoint]
    groups: list[tuple[Model, list]]
    packings: int


def geometry_key(config: Config) -> str:
    """What the packing depends on (SPEC 1, and the sensor check of SPEC 2): two points with
    the same key share their packing."""
    v = config.vehicle
    return json.dumps([config.area.model_dump(), v.min_loiter_radius, v.base_altitude,
                       v.fov_deg, config.packing.model_dump()], sort_keys=True)


def model_key(config: Config) -> str:
    """Everything but the failure setting, the radio (SPEC 9: only the comms pass reads it,
    with each point's own ``comms:``), the sortie (SPEC 8: only the sorties read it, with
    each point's own ``mission:``) and the run's name: two points with the same key run on
    one model and one simulator, as two of its failure settings."""
    rest = config.model_dump(mode="json", exclude={"name", "failures", "sweep", "expect",
                                                   "comms", "mission"})
    return json.dumps([rest, config.failures.model], sort_keys=True)


def plan_design(config: Config) -> DesignPlan:
    """Pack each distinct geometry once and group the points by model (ConfigError for a point
    that cannot be packed, before any trial runs)."""
    packings: dict[str, Packing] = {}
    models: dict[str, int] = {}
    groups: list[tuple[Model, list]] = []
    points = []
    for values, point in config.design_points():
        geometry = geometry_key(point)
        if geometry not in packings:
            packings[geometry] = build_packing(point)
        key = model_key(point)
        if key not in models:
            models[key] = len(groups)
            groups.append((Model(point, packing=packings[geometry]), []))
        group = models[key]
        model, settings = groups[group]
        settings.append(point.failures)
        points.append(DesignPoint(values, point, model, group, len(settings) - 1))
    return DesignPlan(points, groups, len(packings))
