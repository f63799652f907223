"""One failure scenario through the engine, described for people and for other tools.

The engine returns dense grids (:class:`mcres.engine.rules.Trace`); this module turns them into
the per-UAV state and the ordered list of moves of ``mcres scenario --json`` (SPEC 7).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.tables import Tables
from ..geometry.levels import altitude, loiter_radius, quality_unit
from ..geometry.packing import Packing
from ..transits.flights import Flights, scenario_flights
from .model import Model


def scenarios(model: Model, failed_sets, phase: float | None = None,
              flights: bool = False) -> list[Scenario]:
    """Failed sets (lists of UAV ids) through the engine in one vmapped call; with transitions
    and ``flights``, each scenario's movers are timed for level 1's phase ``phase`` at the
    failures (default: the config's ``transitions.failure_phase``, else 0). Under ``policy.
    selection: arrival`` the rules rank movers at that phase too (the nearest grid phase
    under a random-phase config, :meth:`Model.selection_row`)."""
    masks = np.stack([model.failed_mask(s) for s in failed_sets])
    if phase is None:
        phase = model.config.transitions.failure_phase or 0.0
    if model.selection is None:
        traced = model.recover_traced(model.tables, jnp.asarray(masks))
    else:  # rule C by arrival from level 1's phase at the failures
        rows = np.full(len(masks), model.selection_row(phase), np.int32)
        traced = model.recover_traced(model.tables, jnp.asarray(masks), rows)
    outcome, trace = jax.device_get(traced)
    pick = lambda tree, t: jax.tree_util.tree_map(lambda a: a[t], tree)  # noqa: E731
    out = [_describe(model.packing, model.tables, masks[t], pick(outcome, t), pick(trace, t))
           for t in range(len(masks))]
    if flights and model.timed:
        out = [replace(s, flights=scenario_flights(model.motion, model.packing, s.level, s.cell,
                                                   phase)) for s in out]
    return out


@dataclass(frozen=True)
class Move:
    uav: int
    kind: str  # promote | lend | lender-promote
    from_level: int
    from_cell: tuple[int, int]  # (i, j) at from_level
    to_level: int
    to_cell: tuple[int, int]


@dataclass(frozen=True)
class Scenario:
    """The rules' result for one failed set, UAV by UAV."""

    failed: list[int]
    level: list[int]  # per UAV: final level, 0 if failed
    cell: list[tuple[int, int] | None]  # per UAV: (i, j) at that level, None if failed
    moves: list[Move]
    success: bool
    coverage: float
    qoc: float
    uncovered: list[int]  # leaf ids
    levels: dict[int, int]  # active UAVs per level
    flights: Flights | None = None  # with transitions enabled (SPEC 6)
    radio: dict | None = None  # with `comms:` (SPEC 9): detectors, hops, break-off times

    @classmethod
    def from_reference(cls, outcome) -> Scenario:
        """The plain reference's :class:`mcres.reference.Outcome`, described the same way."""
        return cls(
            failed=list(outcome.failed),
            level=list(outcome.level),
            cell=[None if c is None else tuple(c) for c in outcome.cell],
            moves=[Move(m.uav, m.kind, m.from_level, tuple(m.from_cell), m.to_level,
                        tuple(m.to_cell)) for m in outcome.moves],
            success=bool(outcome.success),
            coverage=float(outcome.coverage),
            qoc=float(outcome.qoc),
            uncovered=list(outcome.uncovered),
            levels=dict(outcome.levels),
        )


def _describe(packing: Packing, tables: Tables, mask, outcome, trace, start=None) -> Scenario:
    """The rules' result for the failed ``mask``, from the fresh fleet or from ``start``
    (per active UAV ``(level, cell)``: a planned state, SPEC 8)."""
    L, n = packing.levels, packing.n_leaves
    leaf_ij = [tuple(int(v) for v in ij) for ij in packing.cells[0]]
    if start is None:
        where = {u: (1, leaf_ij[u]) for u in range(n) if not mask[u]}
    else:
        where = {u: start[u] for u in range(n) if not mask[u]}
    moves: list[Move] = []

    def move(uav: int, kind: str, level: int, cell: tuple[int, int]) -> None:
        from_level, from_cell = where[uav]
        moves.append(Move(uav, kind, from_level, from_cell, level, cell))
        where[uav] = (level, cell)

    for k, level in enumerate(range(2, L + 1)):
        cols = trace.occupant[level - 1].shape[1]
        promoted = trace.promoted[k]
        for j, i in zip(*np.nonzero(promoted >= 0)):  # row-major: the SPEC's cell order
            move(int(promoted[j, i]), "promote", level, (int(i), int(j)))
        for s in np.nonzero(trace.lent[k] >= 0)[0]:
            move(int(trace.lent[k][s]), "lend", level, (int(s % cols), int(s // cols)))
            if trace.lender_promoted[k][s] >= 0:
                t = int(trace.lender[k][s])
                move(int(trace.lender_promoted[k][s]), "lender-promote", level, (t % cols, t // cols))

    level = [0] * n
    cell: list[tuple[int, int] | None] = [None] * n
    for lv, grid in enumerate(trace.occupant, start=1):
        for j, i in zip(*np.nonzero(grid >= 0)):
            level[int(grid[j, i])] = lv
            cell[int(grid[j, i])] = (int(i), int(j))
    for u, (lv, c) in where.items():  # the replayed moves must land where the engine says
        if (level[u], cell[u]) != (lv, c):
            raise RuntimeError(f"the engine's trace of UAV {u} is inconsistent")

    leaf_level = np.asarray(outcome.leaf_level).ravel()[np.asarray(tables.leaf_pos)]
    uncovered = [u for u in range(n) if leaf_level[u] == 0]
    total = tables.total_weight
    return Scenario(
        failed=[int(u) for u in np.nonzero(mask)[0]],
        level=level,
        cell=cell,
        moves=moves,
        success=bool(outcome.success),
        coverage=int(outcome.covered_weight) / total,
        qoc=int(outcome.quality_weight) / (total * quality_unit(L)),
        uncovered=uncovered,
        levels={lv: int(c) for lv, c in enumerate(outcome.levels, start=1)},
    )


def scenario_document(model, result) -> dict:
    """The JSON of ``mcres scenario`` (issue 2's contract)."""
    packing, vehicle = model.packing, model.config.vehicle

    def center(level, cell):
        side = packing.side(level)
        return [packing.origin + (cell[0] + 0.5) * side, packing.origin + (cell[1] + 0.5) * side]

    leaves = packing.cells[0]
    uavs = []
    for u in range(packing.n_leaves):
        failed = result.level[u] == 0
        level = 1 if failed else result.level[u]
        cell = tuple(int(v) for v in leaves[u]) if failed else result.cell[u]
        uavs.append({
            "id": u, "status": "failed" if failed else "active", "level": level,
            "center": center(level, cell),
            "loiter_radius": loiter_radius(vehicle, level),
            "altitude": altitude(vehicle, level),
        })
    moves = [{
        "uav": m.uav, "kind": m.kind, "from_level": m.from_level, "to_level": m.to_level,
        "from_center": center(m.from_level, m.from_cell), "to_center": center(m.to_level, m.to_cell),
    } for m in result.moves]
    doc = {
        "failed": result.failed, "success": result.success, "qoc": result.qoc,
        "coverage": result.coverage,
        "levels": {str(l): c for l, c in result.levels.items()},
        "uavs": uavs, "moves": moves, "uncovered": result.uncovered,
    }
    if result.radio is not None:
        doc["comms"] = result.radio
    flights = result.flights
    if flights is not None:
        # A UAV moved more than once flies once, from its level-1 circle to its final one: the
        # path goes with its last move, and its earlier moves carry none.
        by_uav = {f.uav: f for f in flights.flights}
        last = {m["uav"]: k for k, m in enumerate(moves)}
        for k, m in enumerate(moves):
            f = by_uav.get(m["uav"]) if last[m["uav"]] == k else None
            m["path"] = None if f is None else {
                "word": f.word, "length": f.length, "min_length": f.min_length,
                "transit_time": f.arrival, "break_off": list(f.break_off),
                "join_in": list(f.join_in), "case": f.case}
        doc.update({"failure_phase": flights.failure_phase,
                    "phase_reference": {str(l): p for l, p in flights.phases.items()},
                    "recovery_time": flights.recovery_time, "distance": flights.distance})
    return doc
