"""Failure events one after another through the engine (SPEC 8), described like a scenario.

Each event starts from the planned state the one before left (SPEC 8): its failures join
every failure known so far and the rules run on what is left. This is the host's view of a
few events (``mcres scenario --then``, the tests); the Monte Carlo of sorties runs its
events inside one program (:mod:`mcres.engine.mission`).
"""

from __future__ import annotations

import math
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np

from ..config import ConfigError
from ..config.errors import parse_ids
from ..engine.state import recover_state, state_grids
from ..transits.sortie import event_flights, phase_index
from .model import Model
from .scenario import Scenario, _describe, scenario_document

_recover = jax.jit(recover_state, static_argnames="trace")


def run_events(model: Model, batches, phase: float | None = None,
               flights: bool = False) -> list[Scenario]:
    """``batches``: ``[(time, ids), ...]`` in time order; one :class:`Scenario` per event,
    its moves the event's own, its ``failed`` every failure known after it. With
    transitions and ``flights``, each event's movers are flown (:mod:`mcres.transits.sortie`)
    with level 1's phase ``phase`` at ``t = 0`` (default: the config's
    ``transitions.failure_phase``, else 0), rounded to the phase grid."""
    # The planned-state rules (engine/state.py) always run step B and know no radio: refuse
    # what they would silently ignore, for the API as for `mcres scenario --then`.
    if not model.config.policy.lending:
        raise ConfigError("policy.lending", "false is not implemented for events over time "
                                            "yet; they run step B")
    if model.config.comms is not None:
        raise ConfigError("comms", "events over time with comms: are not supported yet "
                                   "(SPEC 9 is simulated for a batch at t = 0)")
    n = model.packing.n_leaves
    where = _fresh(model)
    known = np.zeros(n, dtype=bool)
    timed = flights and model.timed
    if phase is None:
        phase = model.config.transitions.failure_phase or 0.0
    # Phase references as grid indices (level 1's: the failure phase, rounded to the grid)
    # and when each UAV is over its planned circle, float32 as in the engine.
    refs, arrived = {1: phase_index(model.motion, float(phase))}, {}
    out = []
    for time, ids in batches:
        known = known.copy()
        known[list(ids)] = True
        event = from_state(model, where, known)
        after = {u: (lv, c) for u, (lv, c) in enumerate(zip(event.level, event.cell)) if lv}
        if timed:
            movers = [(u, *where[u], *after[u]) for u in sorted(after) if after[u] != where[u]]
            event = replace(event, flights=_fly_event(model, movers, refs, arrived, time))
        where = after
        out.append(event)
    return out


def _fresh(model: Model) -> dict:
    """The fresh fleet as a planned state: every UAV at level 1 over its leaf."""
    return {u: (1, tuple(int(v) for v in ij)) for u, ij in enumerate(model.packing.cells[0])}


def _fly_event(model: Model, movers: list, refs: dict, arrived: dict, time: float):
    """The flights of one event's ``movers`` ``(uav, from_level, from_cell, to_level,
    to_cell)``; ``arrived`` (when each UAV is over its planned circle) is updated."""
    now = np.float32(time)
    # A mover still flying breaks off when it joins its circle, else at the event.
    legs = [(u, lv, c, tl, tc, max(now, arrived.get(u, np.float32(0))))
            for u, lv, c, tl, tc in movers]
    return event_flights(model.motion, model.packing.origin, legs, refs, float(now), arrived)


def from_state(model: Model, where: dict, failed) -> Scenario:
    """The rules on a planned state: ``where`` maps each UAV id to ``(level, (i, j))``,
    ``failed`` is the mask (n,) of every failure known so far."""
    packing, tables = model.packing, model.tables
    n = packing.n_leaves
    level = [where[u][0] if u in where else 0 for u in range(n)]
    cell = [where[u][1] if u in where else None for u in range(n)]
    grids = [jnp.asarray(g) for g in state_grids(packing, tables, level, cell)]
    failed = np.asarray(failed, dtype=bool)
    outcome, trace = jax.device_get(_recover(tables, grids, jnp.asarray(failed), trace=True))
    return _describe(packing, tables, failed, outcome, trace, start=where)


def then_batches(first: list[int], then: list[str], n: int) -> list[tuple[float, list[int]]]:
    """The events of ``mcres scenario --fail IDS --then T:IDS ...``: the first batch at
    ``t = 0``, then each ``T:IDS`` (seconds, strictly increasing, > 0; ids in range and not
    failed before). ConfigError naming ``--then`` (or ``--fail``) otherwise."""
    batches, seen, last = [(0.0, list(first))], set(first), 0.0
    for text in then:
        when, colon, ids = text.partition(":")
        try:
            time = float(when)
        except ValueError:
            time = math.nan
        if not colon or not math.isfinite(time):
            raise ConfigError("--then", f"{text!r} is not TIME:IDS (seconds, then UAV ids), "
                                        f"as in 300:18,19")
        if time <= last:
            raise ConfigError("--then", f"{text!r}: times must increase (after {last:g} s)")
        batch = []
        for u in parse_ids(ids, "--then"):
            if not 0 <= u < n:
                raise ConfigError("--then", f"UAV id {u} in {text!r} is out of range 0..{n - 1}")
            if u in seen:
                raise ConfigError("--then", f"UAV {u} in {text!r} has already failed")
            seen.add(u)
            batch.append(u)
        batches.append((time, batch))
        last = time
    return batches


def sortie_batches(times) -> list[tuple[float, list[int]]]:
    """One sortie's events from its UAVs' failure times (+inf: survives; as
    :func:`mcres.sim.mission.failure_times` draws them): equal times are one event."""
    events: dict[float, list[int]] = {}
    for u, t in enumerate(np.asarray(times, np.float32).tolist()):
        if math.isfinite(t):
            events.setdefault(t, []).append(u)
    return sorted(events.items())


def events_document(model: Model, batches, events: list[Scenario]) -> dict:
    """The JSON of ``mcres scenario --then``: every event's document (its own moves, with
    paths when timed, and the state after it) and the final state."""
    docs = []
    for (time, ids), event in zip(batches, events):
        doc = scenario_document(model, event)
        docs.append({"time": time, "new_failures": sorted(ids), **doc})
    # No event: the fresh fleet is the final state.
    last = docs[-1] if docs else scenario_document(
        model, from_state(model, _fresh(model), np.zeros(model.packing.n_leaves, bool)))
    final = {k: last[k] for k in ("failed", "success", "qoc", "coverage", "levels", "uavs",
                                  "uncovered")}
    return {"events": docs, "final": final}
