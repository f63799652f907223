"""The functions of the public API (re-exported as ``mcres.<name>``), each a thin, documented
door into the pipeline; a config or a :class:`~mcres.sim.model.Model` goes in."""

from __future__ import annotations

from pathlib import Path

from .config import Config
from .geometry.packing import Packing
from .outputs import gate
from .outputs.report import write_report as _write_report
from .outputs.runs import write_run as _write_run
from .sim import simulate as _simulate
from .sim.model import Model
from .sim.scenario import Scenario, scenarios


def _model(config: Config | Model) -> Model:
    return config if isinstance(config, Model) else Model(config)


def plan(config: Config | Model) -> Packing:
    """The level-homogeneous square packing of the config's area (SPEC 1): leaves, cells per
    level, centres (metres) and leaf weights (m^2)."""
    return config.packing if isinstance(config, Model) else Model.pack(config)


def simulate(config: Config | Model, trials: int | None = None, seed: int | None = None,
             **options) -> _simulate.RunResult:
    """Every point of the config (headline first, then the sweep), ``trials`` each (default
    ``run.trials``), seeded by ``seed`` (default ``run.seed``); ``options`` as
    :func:`mcres.sim.simulate.simulate` (chunk size, progress, checkpoint, devices)."""
    return _simulate.simulate(config, trials=trials, seed=seed, **options)


def scenario(config: Config | Model, failed, phase: float | None = None,
             flights: bool = True) -> Scenario:
    """One failed set (UAV ids) through the recovery rules (SPEC 3), with the movers' flights
    (SPEC 6) at level 1's phase ``phase`` (radians; default the config's
    ``transitions.failure_phase``, else 0). Pass a :class:`Model` to reuse its packing and
    compiled rules across calls."""
    return scenarios(_model(config), [failed], phase, flights)[0]


def check(config: Config, trials: int | None = None, seed: int | None = None,
          until_decided: bool = False, max_trials: int | None = None) -> gate.CheckResult:
    """Judge the config's ``expect:`` list (the CI gate, :mod:`mcres.outputs.gate`)."""
    return gate.check(config, trials=trials, seed=seed, until_decided=until_decided,
                      max_trials=max_trials)


def write_report(run_dir: str | Path) -> list[Path]:
    """Write ``report.html`` and ``report.pdf`` into a run folder from its saved files."""
    return _write_report(Path(run_dir))


def write_run(result: _simulate.RunResult, out_dir: str | Path, report: bool = True) -> Path:
    """Write a simulated run's folder (summary, totals, resolved config, report) atomically."""
    return _write_run(result, Path(out_dir), report=report)
