"""The report's example sortie (SPEC 8): one of the run's own sorties at its first loss.

A run of sorties asks when the plan first fails to cover the area; the figure shows one
such moment: the plan just before the event, the failure, the event's moves and the plan
after it. The sortie is one the Monte Carlo ran (the engine's own failure times for that
trial, :func:`mcres.sim.mission.failure_times`), replayed through the plain reference
(:func:`mcres.reference.mission.replay`), which the tests hold the engine to: a planned
state is the same with or without transit times, so the example needs no flights.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace

import jax
import numpy as np

from ... import reference
from ...reference.mission import replay
from ...sim.events import sortie_batches
from ...sim.mission import failure_inputs, failure_times
from ...sim.model import Model
from ...sim.scenario import Scenario
from ...util.saved_arrays import saved_arrays

#: Sorties searched for the example (trials 0..SORTIE_TRIALS-1 of the run, or as many as
#: it ran). In uh_sortie.yaml 40 % of sorties lose full coverage, so 8 nearly always find one.
SORTIE_TRIALS = 8

#: Above this fleet size the report has no example sortie: a sortie through the plain
#: reference took 0.15 s for UH's 153 UAVs, 0.57 s for 247 and 2.0 s for 455 (2-core VM),
#: and 8 of them may be replayed.
SORTIE_MAX_UAVS = 300


@dataclass(frozen=True)
class SortieExample:
    trial: int
    event: int  # the event's number in its sortie, from 1
    time: float  # the event's time into the sortie, s
    new: list[int]  # the UAVs that fail at it
    before: Scenario  # the plan before the event (its moves: none)
    after: Scenario  # the plan after it (its moves: the event's own)
    lost: bool  # the event is the sortie's first loss of full coverage (else its last event)
    why: str  # why this sortie, as a clause about the run ("the first of its sorties ...")


def example_sortie(model: Model) -> SortieExample | None:
    """Among the run's first sorties (:data:`SORTIE_TRIALS`), the first that loses full
    coverage, at that event; when none does, sortie 0 at its last event. None without
    ``mission:``, over radio links (SPEC 9: the plan then follows what the fleet has heard,
    which the reference does not replay), above :data:`SORTIE_MAX_UAVS` UAVs, or when
    sortie 0 has no event."""
    config = model.config
    packing = model.packing
    if (config.mission is None or config.comms is not None
            or packing.n_leaves > SORTIE_MAX_UAVS):
        return None
    searched = min(SORTIE_TRIALS, config.run.trials)
    last = None
    for trial, row in enumerate(_failure_times(model, searched)):
        recent = deque(maxlen=2)  # the event shown and the one before it
        for k, event in enumerate(replay(packing, sortie_batches(row)), start=1):
            recent.append(event)
            if not event.outcome.success:  # the first loss: the rest is not replayed
                why = f"the first of its sorties 0-{searched - 1} to lose full coverage"
                return _example(packing, trial, k, recent, True, why)
        if trial == 0 and recent:
            last = (k, recent)
    if last is None:
        return None
    why = f"none of its sorties 0-{searched - 1} loses full coverage"
    return _example(packing, 0, *last, False, why)


def _example(packing, trial: int, k: int, recent, lost: bool, why: str) -> SortieExample:
    """Event ``k`` (from 1) of sortie ``trial``: ``recent`` holds it, last, and the event
    before it (if any)."""
    event = recent[-1]
    before = recent[-2].outcome if len(recent) == 2 else reference.recover(packing, [])
    return SortieExample(trial, k, event.time, list(event.failed),
                         replace(Scenario.from_reference(before), moves=[]),
                         Scenario.from_reference(event.outcome), lost, why)


def _failure_times(model: Model, trials: int) -> np.ndarray:
    """Every UAV's failure time in sorties ``0..trials-1``, kept in the cache folder (a new
    jitted program otherwise)."""
    config = model.config
    inputs = failure_inputs(model)
    arrays = [np.asarray(x) for x in jax.tree.leaves(inputs[1:])]

    def draw(*_) -> dict:
        return {"times": failure_times(model, np.arange(trials), inputs=inputs)}

    return saved_arrays("example_sortie_times", draw, repr(config.failures),
                        model.packing.n_leaves, config.run.seed, config.mission.duration_s,
                        config.mission.mtbf_s, trials, *arrays)["times"]
