"""The public API functions that are more than a re-export (``mcres.plan``, ``mcres.scenario``):
they take a config or a :class:`~mcres.sim.model.Model`, and reuse the model when given one."""

from __future__ import annotations

from .config import Config
from .geometry.packing import Packing, build_packing
from .sim.model import Model
from .sim.radio import any_scenarios as scenarios
from .sim.scenario import Scenario


def plan(config: Config | Model) -> Packing:
    """The level-homogeneous square packing of the config's area (SPEC 1): leaves, cells per
    level, centres (metres) and leaf weights (m^2)."""
    return config.packing if isinstance(config, Model) else build_packing(config)


def scenario(config: Config | Model, failed, phase: float | None = None,
             flights: bool = True) -> Scenario:
    """One failed set (UAV ids) through the recovery rules (SPEC 3), with the movers' flights
    (SPEC 6) at level 1's phase ``phase`` (radians; default the config's
    ``transitions.failure_phase``, else 0). Pass a :class:`Model` to reuse its packing and
    compiled rules across calls."""
    model = config if isinstance(config, Model) else Model(config)
    return scenarios(model, [failed], phase, flights)[0]
