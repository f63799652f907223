"""mcres: Monte-Carlo resilience analysis for fleets of fixed-wing UAVs (see SPEC.md).

The Python API, for notebooks::

    import mcres
    config = mcres.load_config("configs/uh.yaml")
    packing = mcres.plan(config)                   # the square packing (host, shapely)
    frame = mcres.simulate(config, trials=10_000).frame()   # one row per point
    result = mcres.scenario(config, failed=[3, 17, 42])     # one scenario through the rules
"""

__version__ = "0.1.0"

from .config import Config, ConfigError, load_config, parse_config  # noqa: E402
from .packing import Packing, build_packing  # noqa: E402
from .run import RunResult, simulate, write_run  # noqa: E402
from .scenario import Planner, Scenario  # noqa: E402


def plan(config: Config) -> Packing:
    """The level-homogeneous square packing of ``config``'s area (SPEC 1)."""
    return build_packing(config)


def scenario(config: Config, failed) -> Scenario:
    """One failure scenario (UAV ids) through the recovery rules (SPEC 3)."""
    return Planner(config).scenario(failed)


__all__ = [
    "Config", "ConfigError", "Packing", "Planner", "RunResult", "Scenario",
    "load_config", "parse_config", "plan", "scenario", "simulate", "write_run",
]
