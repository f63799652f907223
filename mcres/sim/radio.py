"""Scenarios whose failures are learnt over radio links (SPEC 9), described for people.

The engine decides (:mod:`mcres.engine.comms`): who detects each failure, which failures
nobody hears, the rules on the detected ones, each mover's hop count. This module turns
that into the ``comms`` part of ``mcres scenario --json`` and flies the reached movers from
their break-off times (:func:`mcres.transits.sortie.event_flights`), so that the recovery
time is counted from the failure and holds detection and relay.
"""

from __future__ import annotations

import math
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.comms import UNREACHED, comms_tables, heard_outcome, relay
from ..geometry.levels import quality_unit
from ..transits.sortie import event_flights, phase_index
from .model import Model
from .scenario import Scenario, _describe, scenarios


@jax.jit
def _engine(ct, masks):
    return jax.vmap(lambda f: relay(ct, f))(masks)


def paper_bound(config) -> float:
    """The paper's least radio range, ``sqrt(2) r_L`` (metres)."""
    return math.sqrt(2) * config.vehicle.min_loiter_radius * 2.0 ** (config.packing.levels - 1)


def any_scenarios(model: Model, failed_sets, phase: float | None = None,
                  flights: bool = False) -> list[Scenario]:
    """:func:`mcres.sim.scenario.scenarios`, over the radio when the config has ``comms:``."""
    if model.config.comms is None:
        return scenarios(model, failed_sets, phase, flights)
    return heard_scenarios(model, failed_sets, phase, flights)


def heard_scenarios(model: Model, failed_sets, phase: float | None = None,
                    flights: bool = False) -> list[Scenario]:
    """Failed sets at ``t = 0`` through detection, the rules and relay (``comms:`` set)."""
    comms, packing, tables = model.config.comms, model.packing, model.tables
    ct = comms_tables(packing, model.config.vehicle, comms.range_m)
    masks = np.stack([model.failed_mask(s) for s in failed_sets])
    detected, detector, hops = jax.device_get(_engine(ct, jnp.asarray(masks)))
    planned, trace = jax.device_get(model.recover_traced(tables, jnp.asarray(detected)))
    truth, _ = jax.device_get(jax.vmap(lambda f, p, d, h: heard_outcome(tables, f, p, d, h))(
        jnp.asarray(masks), planned, jnp.asarray(detected), jnp.asarray(hops)))
    pick = lambda tree, t: jax.tree_util.tree_map(lambda a: a[t], tree)  # noqa: E731
    if phase is None:
        phase = model.config.transitions.failure_phase or 0.0
    out = []
    for t in range(len(masks)):
        plan = _describe(packing, tables, detected[t], pick(planned, t), pick(trace, t))
        scenario, radio = _in_truth(model, plan, masks[t], pick(truth, t), hops[t],
                                    np.asarray(ct.neighbours))
        if flights and model.timed:
            scenario = replace(scenario, flights=_fly(model, scenario, radio, phase))
        out.append(replace(scenario, radio=radio))
    return out


def _in_truth(model: Model, plan: Scenario, mask, truth, hops, neighbours):
    """The planned scenario with the unreached movers back over their leaves and every failed
    UAV gone; and the radio's part of the document."""
    comms, packing, tables = model.config.comms, model.packing, model.tables
    n, L = packing.n_leaves, packing.levels
    delay = comms.timeout_beats * comms.heartbeat_s
    leaves = [tuple(int(v) for v in ij) for ij in packing.cells[0]]
    # From the fresh fleet the movers are exactly the UAVs the plan has above level 1 (an
    # unnoticed failed one among them: it never flies, and counts as unreached).
    movers = [u for u in range(n) if plan.level[u] >= 2]
    reached = {u: int(hops[u]) for u in movers if hops[u] < UNREACHED}
    level, cell = list(plan.level), list(plan.cell)
    for u in range(n):
        if mask[u]:
            level[u], cell[u] = 0, None
        elif u in movers and u not in reached:
            level[u], cell[u] = 1, leaves[u]
    failures = []
    for f in np.nonzero(mask)[0]:
        near = [int(v) for v in neighbours[f] if v >= 0 and not mask[v]]
        failures.append({"uav": int(f), "detected": bool(near), "detectors": near,
                         "detection_time": delay if near else None})
    radio = {
        "range_m": comms.range_m, "paper_bound_m": paper_bound(model.config),
        "detection_delay_s": delay, "hop_latency_s": comms.hop_latency_s,
        "failures": failures,
        "undetected": [f["uav"] for f in failures if not f["detected"]],
        "movers": [{"uav": u, "hops": reached.get(u),
                    "break_off": delay + reached[u] * comms.hop_latency_s if u in reached
                    else None} for u in movers],
        "unreached": [u for u in movers if u not in reached],
    }
    leaf_level = np.asarray(truth.leaf_level).ravel()[np.asarray(tables.leaf_pos)]
    total = tables.total_weight
    scenario = replace(
        plan, failed=[int(u) for u in np.nonzero(mask)[0]], level=level, cell=cell,
        success=bool(truth.success), coverage=int(truth.covered_weight) / total,
        qoc=int(truth.quality_weight) / (total * quality_unit(L)),
        uncovered=[u for u in range(n) if leaf_level[u] == 0],
        levels={lv: int(c) for lv, c in enumerate(truth.levels, start=1)})
    return scenario, radio


def _fly(model: Model, scenario: Scenario, radio: dict, phase: float):
    """The reached movers' flights, each from its break-off time; arrivals from ``t = 0``.
    Level 1's phase is taken on the phase grid, as for the events of a sortie."""
    leaves = model.packing.cells[0]
    legs = [(m["uav"], 1, tuple(leaves[m["uav"]]), scenario.level[m["uav"]],
             tuple(scenario.cell[m["uav"]]), np.float32(m["break_off"]))
            for m in radio["movers"] if m["hops"] is not None and scenario.level[m["uav"]] >= 2]
    refs = {1: phase_index(model.motion, float(phase))}
    return event_flights(model.motion, model.packing.origin, legs, refs, 0.0, {})
