"""The report's example sortie (SPEC 8): one of the run's own sorties at its first loss.

A run of sorties asks when the plan first fails to cover the area; the figure shows one
such moment: the plan just before the event, the failure, the event's moves and the plan
after it. The sortie is one the Monte Carlo ran (the engine's own failure times for that
trial, :func:`mcres.engine.mission.trial_times`), replayed through the plain reference
(:func:`mcres.reference.mission.sortie`), which the tests hold the engine to: a planned
state is the same with or without transit times, so the example needs no flights.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import jax
import numpy as np

from ... import reference
from ...engine.failures import build_failure_tables, sampler
from ...reference.mission import sortie
from ...sim.mission import failure_times
from ...sim.model import Model
from ...sim.scenario import Scenario
from ...util.saved_arrays import saved_arrays

#: Sorties searched for the example (trials 0..SORTIE_TRIALS-1 of the run).
SORTIE_TRIALS = 32


@dataclass(frozen=True)
class SortieExample:
    trial: int
    event: int  # the event's number in its sortie, from 1
    time: float  # the event's time into the sortie, s
    new: list[int]  # the UAVs that fail at it
    before: Scenario  # the plan before the event (its moves: none)
    after: Scenario  # the plan after it (its moves: the event's own)
    lost: bool  # the event is the sortie's first loss of full coverage (else its last event)
    why: str


def example_sortie(model: Model) -> SortieExample | None:
    """Among sorties 0..31 of the run, the first that loses full coverage, at that event;
    when none does, sortie 0 at its last event. None without ``mission:``, over radio links
    (SPEC 9: the plan then follows what the fleet has heard, which the reference does not
    replay) or when sortie 0 has no event."""
    config = model.config
    mission = config.mission
    if mission is None or config.comms is not None:
        return None
    packing = model.packing
    times = _failure_times(model)
    chosen = None
    for trial, row in enumerate(times):
        run = sortie(packing, row.tolist(), mission.duration_s)
        if run.lost:
            k = next(k for k, e in enumerate(run.events) if not e.outcome.success)
            chosen = trial, run.events, k, True
            break
        if trial == 0 and run.events:
            chosen = trial, run.events, len(run.events) - 1, False
    if chosen is None:
        return None
    trial, events, k, lost = chosen
    before = Scenario.from_reference(events[k - 1].outcome if k
                                     else reference.recover(packing, []))
    before = replace(before, moves=[])
    event = events[k]
    why = (f"sortie {trial}, the first of the run's sorties 0-{SORTIE_TRIALS - 1} to lose "
           f"full coverage" if lost else f"sortie 0; none of the run's sorties 0-"
           f"{SORTIE_TRIALS - 1} loses full coverage")
    return SortieExample(trial, k + 1, event.time, list(event.failed), before,
                         Scenario.from_reference(event.outcome), lost, why)


def _failure_times(model: Model) -> np.ndarray:
    """Every UAV's failure time in sorties 0..SORTIE_TRIALS-1, kept in the cache folder (a
    new jitted program otherwise)."""
    config = model.config
    ftables = build_failure_tables(model.packing)
    _, params = sampler([config.failures], model.packing.n_leaves)
    arrays = [np.asarray(x) for x in jax.tree.leaves((ftables, params[0]))]
    draw = lambda *_: {"times": failure_times(model, np.arange(SORTIE_TRIALS))}  # noqa: E731
    return saved_arrays("example_sortie_times", draw, repr(config.failures),
                        model.packing.n_leaves, config.run.seed, config.mission.duration_s,
                        config.mission.mtbf_s, SORTIE_TRIALS, *arrays)["times"]
