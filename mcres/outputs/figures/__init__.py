"""The report's figures, one function per figure, each returning a matplotlib Figure.

Every function takes objects of the Python API (a :class:`~mcres.geometry.packing.Packing`,
the config's :class:`~mcres.config.schema.Vehicle`, a :class:`~mcres.sim.scenario.Scenario`,
Monte-Carlo :class:`~mcres.sim.accumulator.Point` objects or their ``summary.json`` dicts,
the transitions' :class:`~mcres.transits.motion.Motion` and
:class:`~mcres.transits.flights.Flights`), never file paths, so a notebook draws them from a
fresh ``simulate`` exactly as the report draws them from a saved run::

    result = mcres.simulate(config, trials=2000)
    fig = figures.resilience_curves(result.summary()["points"][1:], "failures.k",
                                    result.model.packing.n_leaves)

Figures are bare :class:`matplotlib.figure.Figure` objects (no pyplot): drawing neither
needs nor changes a global backend or figure registry, and nothing has to be closed.
Lengths are metres. Each level keeps one colour (:data:`LEVEL_COLOURS`) in every figure.

Maps of the area are in :mod:`.maps`, estimates in :mod:`.curves`, flights in :mod:`.paths`.
"""

from .curves import (
                     convergence,
                     level_distribution,
                     qoc_distribution,
                     recovery_time_distribution,
                     resilience_curves,
)
from .maps import criticality_map, deployment_map, scenario_panels, sortie_panels
from .mission import coverage_over_time, mission_sweep, survival_curve
from .paths import (
                     MAX_PATHS,
                     FlightPaths,
                     deployment_paths,
                     flight_paths,
                     flight_paths_of,
                     longest_flight,
                     subset,
                     transition_detail,
                     transition_paths,
)
from .radio import comms_range
from .style import (
                     LEVEL_COLOURS,
                     MAIN_PARAM,
                     PARAM_LABELS,
                     SIZE_ONLY,
                     STYLE,
                     figure_size,
                     level_colour,
                     setting_label,
)

__all__ = ["LEVEL_COLOURS", "MAIN_PARAM", "MAX_PATHS", "PARAM_LABELS", "SIZE_ONLY", "STYLE", "FlightPaths",
           "comms_range", "convergence", "coverage_over_time", "criticality_map", "deployment_map", "deployment_paths", "figure_size", "flight_paths", "flight_paths_of",
           "level_colour", "level_distribution", "longest_flight", "mission_sweep", "qoc_distribution",
           "recovery_time_distribution", "resilience_curves", "scenario_panels", "setting_label",
           "sortie_panels",
           "subset", "survival_curve", "transition_detail", "transition_paths"]


