"""The report's example: one scenario of the run's own trials, and its flights (SPEC 6)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import jax
import numpy as np

from ... import reference
from ...config import Base, Config
from ...sim.accumulator import KINDS
from ...sim.model import Model
from ...sim.scenario import Scenario
from ...sim.simulator import Simulator, sample_failures
from ...transits.flights import Flights, default_base, scenario_flights, trial_phase
from ...transits.motion import Motion
from ...util.saved_arrays import saved_arrays
from .. import figures
from ..figures import FlightPaths, setting_label
from ..folder import SavedRun
from .sortie_example import SortieExample, example_sortie

#: Trials of a setting searched for the example scenario (see :func:`example_scenario`).
EXAMPLE_TRIALS = 32


#: Above this fleet size the report leaves the deployment paths out: the arrival search from
#: the base for every UAV takes minutes for the 50,000 UAVs of configs/large.yaml.
DEPLOYMENT_MAX_UAVS = 5000


@dataclass(frozen=True)
class Example:
    scenario: Scenario
    params: dict
    trial: int
    why: str


@dataclass(frozen=True)
class Transits:
    """SPEC 6 as the report shows it: the example's flights and the initial deployment."""

    motion: Motion
    trial: int  # the example's Monte-Carlo trial
    example: Flights  # the example scenario's movers, at that trial's failure phase
    example_paths: FlightPaths  # the ones drawn (at most figures.MAX_PATHS)
    base: Base
    deployment: Flights | None  # None above DEPLOYMENT_MAX_UAVS
    deployment_paths: FlightPaths | None
    detail_path: FlightPaths | None = None  # the example's last arrival (None: no movers)
    deployment_last_path: FlightPaths | None = None  # the deployment's last arrival


def example_scenario(model: Model) -> Example:
    """A deterministic, informative scenario: among trials 0..31 of the headline setting (the
    failures the Monte Carlo drew; as many as the run has, if fewer), the first whose
    recovery uses the most kinds of move.

    When none of those trials loses a UAV (k = 0, p = 0), the sweep settings are tried in
    order. The rules are applied by the plain-Python reference implementation, which the
    tests hold equal to the engine: for a few dozen scenarios it is much quicker than
    compiling the engine.
    """
    config = model.config
    simulator = Simulator(model)
    searched = min(EXAMPLE_TRIALS, config.run.trials)
    candidates = [(0, "headline")] + [(k, "sweep") for k in range(1, len(simulator.points))]
    chosen = None
    for index, role in candidates:
        masks = _failed_masks(simulator, index, config.run.seed, searched)
        trial, outcome = _most_kinds(model.packing, masks)
        if outcome is not None:
            chosen = (index, role, trial, outcome)
            break
    if chosen is None:
        params = simulator.points[0].model_dump()
        why = (f"trial 0 of the headline setting ({setting_label(params)}); no setting of this "
               f"run loses a UAV in its trials 0-{searched - 1}")
        fresh = Scenario.from_reference(reference.recover(model.packing, []))
        return Example(fresh, params, 0, why)
    index, role, trial, outcome = chosen
    params = simulator.points[index].model_dump()
    if role == "headline":
        why = (f"trial {trial} of the headline setting ({setting_label(params)}), the first "
               f"of its trials 0-{searched - 1} whose recovery uses the most kinds of move")
    else:
        why = (f"trial {trial} of the sweep setting {setting_label(params)} (the headline "
               f"setting loses no UAV in its trials 0-{searched - 1})")
    return Example(Scenario.from_reference(outcome), params, trial, why)


def _failed_masks(simulator: Simulator, index: int, seed: int, trials: int) -> np.ndarray:
    """The failed masks of trials ``0..trials-1`` of sweep point ``index``
    (:func:`sample_failures`), kept in the cache folder (:mod:`mcres.util.saved_arrays`):
    ``sample_failures`` jits a new program at every call, traced again in every process.
    Keyed by the point's failure model, the fleet size and every array the draw reads."""
    arrays = [np.asarray(x) for x in
              jax.tree.leaves((simulator.ftables, simulator.params[index]))]

    def draw(*_) -> dict:
        return {"masks": sample_failures(simulator, range(trials), seed, index=index)}

    return saved_arrays("example_failures", draw, repr(simulator.points[index]),
                        simulator.model.packing.n_leaves, seed, trials, *arrays)["masks"]


def _most_kinds(packing, masks) -> tuple[int, object]:
    """The first trial whose recovery uses the most kinds of move, and its outcome; (0, None)
    when no trial loses a UAV.

    The rules run trial by trial and stop at the first trial that uses every kind: no later
    one can use more, so the choice is the one all the trials would give (the plain-Python
    rules took about 0.6 s for the 32 trials of UH at k = 19, most of it after that trial).
    """
    best, best_kinds, any_failed = None, -1, False
    for trial, mask in enumerate(masks):
        outcome = reference.recover(packing, np.nonzero(mask)[0].tolist())
        any_failed = any_failed or bool(outcome.failed)
        kinds = len({m.kind for m in outcome.moves})
        if kinds > best_kinds:
            best, best_kinds = (trial, outcome), kinds
        if kinds == len(KINDS):
            break
    return best if any_failed else (0, None)


def transits(run: SavedRun, example: Example) -> Transits | None:
    """The example's flights (at the failure phase its Monte-Carlo trial drew) and the
    deployment from the base; None when the run has no transitions (disabled, or one level)."""
    model = run.model
    if not (model.timed and "recovery_time" in run.headline):
        return None
    motion = model.motion
    with ThreadPoolExecutor(1) as pool:
        # The deployment in a second thread: a cold report compiles its arrival search (more
        # turns than the tables') while this one compiles the path program, each compile
        # mostly on one core. The same programs either way, so the same flights.
        planned = (pool.submit(model.deployment)
                   if model.packing.n_leaves <= DEPLOYMENT_MAX_UAVS else None)
        phase = trial_phase(motion, run.config.run.seed, example.trial)
        s = example.scenario
        flights = scenario_flights(motion, model.packing, s.level, s.cell, phase)
        deployment = planned.result() if planned is not None else None
    base = default_base(run.config)
    # Every path a figure draws, sampled in one call (the figures get slices of it, and
    # draw from arrays alone): the example's drawn movers and its last, the deployment's.
    parts = [[flights.flights[i] for i in figures.subset(len(flights.flights))],
             [figures.longest_flight(flights)] if flights.flights else []]
    if deployment is not None:
        parts += [[deployment.flights[i] for i in figures.subset(len(deployment.flights))],
                  [figures.longest_flight(deployment)]]
    paths = figures.flight_paths_of(motion, parts) + [None, None]
    return Transits(motion, example.trial, flights,
                    paths[0] or figures.flight_paths(motion, []), base, deployment, paths[2],
                    detail_path=paths[1], deployment_last_path=paths[3])


@dataclass(frozen=True)
class Prepared:
    """What the report of a run of ``config`` takes from the config alone, made before the
    run's results exist: the model, the example scenario and (with ``mission:``) the
    example sortie."""

    config: Config
    model: Model
    example: Example
    sortie: SortieExample | None = None


def prepare(config: Config | Model) -> Prepared:
    """The report's config-only parts: ``mcres run`` calls it in a thread while the
    simulation waits on XLA, with the run's own model (one packing for both). The same
    functions of the config as the report's own path (:func:`example_scenario`,
    :func:`example_sortie`), so the report's bytes do not change.

    The flights (:func:`transits`) are left to the report: their programs, compiled in a
    cold run at the same time as the simulation's, made that run's compile phase 2.7 times
    longer and its peak memory 1.53 GB instead of 1.16 GB (UH, 10,000 trials, shared 2-core
    machine); warm, they are read from the cache folder in about 0.1 s anyway."""
    model = config if isinstance(config, Model) else Model(config)
    return Prepared(model.config, model, example_scenario(model), example_sortie(model))
