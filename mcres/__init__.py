"""mcres: Monte-Carlo resilience analysis for fleets of fixed-wing UAVs (see SPEC.md).

The Python API, for notebooks::

    import mcres
    config = mcres.load_config("configs/uh.yaml")
    model = mcres.Model(config)                    # packing and engine tables, built once
    packing = mcres.plan(config)                   # the square packing (host, shapely)
    result = mcres.simulate(model, trials=10_000)  # every point of the config
    result.frame()                                 # pandas: one row per point
    mcres.scenario(model, failed=[3, 17, 42]).moves        # one scenario through the rules
    mcres.check(config).outcome                    # the config's expect: list, judged
    mcres.compare(mcres.policy_variants(config, ["lending=false"]))  # paired, same trials
    mcres.guarantee(model, max_k=2)["exact"]       # every failure set of size 1 and 2
    mcres.run_events(model, [(0, [17]), (300, [18])])  # failures over time (SPEC 8)
    mcres.run_mission(mcres.Model(mcres.load_config("configs/uh_sortie.yaml")))  # sorties
    mcres.write_report("reports/uh")               # report.html and report.pdf of a run folder
    mcres.write_export(model, "qgc", "missions/")  # missions per UAV (an area on the map)

The pipeline, one package per step: :mod:`mcres.config` -> :mod:`mcres.geometry` (packing,
Dubins paths) -> :mod:`mcres.engine` (tables, failures, rules, the chunk program) ->
:mod:`mcres.transits` (arrival times) -> :mod:`mcres.sim` (model, simulator, accumulators,
statistics) -> :mod:`mcres.outputs` (run folder, report, figures, gate); the plain oracle is
:mod:`mcres.reference`; exports for autopilots and GIS tools are :mod:`mcres.export`. The
names below are imported on first use, so ``import mcres`` (and ``mcres --help``) does not
start JAX.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

#: Public name -> the module that defines it.
_API = {
    "load_config": "mcres.config.loading",
    "parse_config": "mcres.config.loading",
    "Config": "mcres.config.schema",
    "ConfigError": "mcres.config.errors",
    "Model": "mcres.sim.model",
    "Packing": "mcres.geometry.packing",
    "Scenario": "mcres.sim.scenario",
    "RunResult": "mcres.sim.simulate",
    "CheckResult": "mcres.outputs.gate",
    "plan": "mcres.api",
    "scenario": "mcres.api",
    "simulate": "mcres.sim.simulate",
    "check": "mcres.outputs.gate",
    "compare": "mcres.sim.compare",
    "policy_variants": "mcres.sim.compare",
    "guarantee": "mcres.sim.guarantee",
    "write_report": "mcres.outputs.report.build",
    "write_run": "mcres.outputs.runs",
    "write_export": "mcres.export.folder",
    "run_events": "mcres.sim.events",
    "run_mission": "mcres.sim.mission",
    "mission_summary": "mcres.sim.mission",
}

__all__ = sorted(_API)


def __getattr__(name: str):
    if name not in _API:
        raise AttributeError(f"module 'mcres' has no attribute {name!r}")
    value = getattr(importlib.import_module(_API[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
