"""Failure events one after another through the engine (SPEC 8), described like a scenario.

Each event starts from the planned state the one before left (SPEC 8): its failures join
every failure known so far and the rules run on what is left. This is the host's view of a
few events (``mcres scenario --then``, the tests); the Monte Carlo of sorties runs its
events inside one program (:mod:`mcres.engine.mission`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.state import recover_state, state_grids
from .model import Model
from .scenario import Scenario, _describe

_recover = jax.jit(recover_state, static_argnames="trace")


def run_events(model: Model, batches) -> list[Scenario]:
    """``batches``: ``[(time, ids), ...]`` in time order; one :class:`Scenario` per event,
    its moves the event's own, its ``failed`` every failure known after it."""
    n = model.packing.n_leaves
    where = {u: (1, tuple(int(v) for v in ij)) for u, ij in enumerate(model.packing.cells[0])}
    known = np.zeros(n, dtype=bool)
    out = []
    for _, ids in batches:
        known = known.copy()
        known[list(ids)] = True
        event = from_state(model, where, known)
        where = {u: (lv, c) for u, (lv, c) in enumerate(zip(event.level, event.cell)) if lv}
        out.append(event)
    return out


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
