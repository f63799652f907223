"""The rules of SPEC 3 from a planned state (SPEC 8): UAVs may already sit above level 1.

The state is the engine's own (:mod:`mcres.engine.tables`): one grid of UAV ids per level.
Rules only ever move a UAV onto an uncovered cell, so a planned state that they made keeps
at most one UAV per cell and level, and the grids hold it whole. A mover counts at its
destination from the moment it is sent, so who is still in flight does not enter the rules.

Two things differ from a fresh fleet, where nothing sits on a level before its step A: cover
counts (and with them coverage and rule C's "free") take every level into account, and a
lender's block may be covered by UAVs above it. The fresh fleet's path
(:func:`mcres.engine.rules.recover_batch`) keeps its own step A, so its speed is untouched.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..geometry.packing import Packing
from .flight import first
from .quadtree import _cover_minima, _spread
from .rules import Outcome, Trace, _finish, _leaf_levels, _pick, _recover, level_batch
from .tables import Tables, quad_order


def _promote_planned(tables: Tables, occupant: list, level: int):
    """Step A at ``level`` from a planned state; also returns, per level-``level`` cell, the
    number of UAVs above it (for step B)."""
    minima = _cover_minima(occupant, tables.exists, tables.levels)  # every level covers
    covered = minima[level - 1] >= 1
    below = occupant[: level - 1]
    chosen, moved, inside, need = _pick(tables, below, minima[: level - 1], covered, level)
    # An uncovered cell has nobody over it at this level: the promoted UAV takes the seat.
    here = occupant[level - 1]
    occupant = moved + [jnp.where(need, chosen, here)] + occupant[level:]
    orphan = tables.exists[level - 1] & ~covered & (inside == 0)
    # U(S) counts the UAV already over S at this level (a lender needs two).
    inside = inside + (here >= 0).astype(inside.dtype)
    return occupant, chosen, orphan, inside, _above(occupant, level)


def _above(occupant: list, level: int) -> jax.Array:
    """Per level-``level`` cell: the UAVs over its ancestors (levels ``level+1..L``)."""
    L = len(occupant)
    shape, dtype = occupant[level - 1].shape, occupant[0].dtype
    if level == L:
        return jnp.zeros(shape, dtype)
    count = (occupant[L - 1] >= 0).astype(dtype)
    for lv in range(L - 1, level, -1):
        count = (occupant[lv - 1] >= 0).astype(dtype) + _spread(count, 1)
    return _spread(count, 1)


def remove_failed(tables: Tables, occupant: list, failed: jax.Array) -> list:
    """The grids without the UAVs of the mask ``failed`` (n,)."""
    hit = lambda o: (o >= 0) & failed[jnp.clip(o, 0, tables.n - 1)]  # noqa: E731
    return [jnp.where(hit(o), -1, o) for o in occupant]


def recover_state(tables: Tables, occupant: list, failed: jax.Array,
                  trace: bool = True) -> tuple[Outcome, Trace | None]:
    """SPEC 3 on the planned state ``occupant`` (quadtree-major grids of ids per level) minus
    every UAV of the mask ``failed`` (n,): all failures known so far. The outcome's moves and
    the trace are this call's only; ``outcome.occupant`` holds levels 2..L of the new state."""
    grids = remove_failed(tables, list(occupant), failed)
    return _recover(tables, failed, trace, occupant=grids, promote=_promote_planned)


def _remove_new(tables: Tables, occupant: list, new: jax.Array) -> list:
    """A batch's grids without the UAVs ``new`` (B, n). Most events fail one UAV per trial:
    then a comparison with its id, else a lookup per cell (:func:`remove_failed`)."""
    def one(grids):
        uid = jnp.where(new, jnp.arange(tables.n), -2).max(axis=1).astype(grids[0].dtype)
        return [jnp.where(g == uid.reshape((-1,) + (1,) * (g.ndim - 1)), -1, g) for g in grids]

    many = jax.vmap(functools.partial(remove_failed, tables))
    return jax.lax.cond((new.sum(axis=1) <= 1).all(), one, lambda g: many(g, new),
                        list(occupant))


#: Trials gathered per pass of levels 3 and up in a sortie's event (:func:`advance_batch`'s
#: ``upper``): few of a batch need them at an event, and a pass costs the same for every
#: trial in it; 32 was the fastest measured (CHANGELOG).
UPPER_SLOTS = 32


def masked_step(go: jax.Array, new, old):
    """A batch's state after an event loop's step: ``new`` for the trials that ``go``,
    ``old`` for the rest (pytrees with a leading trial axis on every leaf)."""
    return jax.tree.map(
        lambda a, b: jnp.where(go.reshape(go.shape + (1,) * (a.ndim - 1)), a, b), new, old)


def advance_batch(tables: Tables, occupant: list, failed: jax.Array,
                  upper: int | None = None, new: jax.Array | None = None
                  ) -> tuple[list, Outcome]:
    """:func:`recover_state` untraced over a batch (grids and ``failed`` with a leading trial
    axis), returning the whole new state (level 1 included) and the outcomes.

    A level runs only while a deployed leaf of some trial of the batch is uncovered: the
    rules move UAVs only onto uncovered cells, so once every leaf is covered the levels
    above have nothing to do (as in :func:`mcres.engine.rules.recover_batch`).

    ``upper``: with it, level 2 runs for the whole batch, and levels 3 and up only for the
    trials that still have an uncovered leaf after it, gathered ``upper`` at a time: in a
    sortie's event most trials are covered again at level 2, and a level costs the same for
    every trial it runs for. ``new``: the failures of ``failed`` still in ``occupant`` (at a
    sortie's event, its own: the planned state lacks the earlier ones); None: all of them.
    """
    L = tables.levels
    remove = jax.vmap(functools.partial(remove_failed, tables))
    leaf_levels = jax.vmap(functools.partial(_leaf_levels, tables))
    def uncovered(deepest):  # per trial: a deployed leaf with no level over it
        # A maximum of int8 over the flat leaves: XLA:CPU's `any` over booleans took 3.5
        # times as long per leaf (a batch of 256 UH grids: 23 against 6.6 us).
        hole = (tables.exists[0] & (deepest == 0)).astype(jnp.int8)
        return hole.reshape(hole.shape[0], -1).max(axis=1) > 0

    open_leaf = lambda grids: uncovered(leaf_levels(grids))  # noqa: E731

    def from_level(level: int, grids: list, moves: jax.Array, last: int = L):
        if level > last:
            return grids, moves

        def run(args):
            grids, moves = args
            grids, counts = level_batch(tables, grids, level, promote=_promote_planned)
            return from_level(level + 1, grids, moves + jnp.stack(counts, axis=-1), last)

        return jax.lax.cond(open_leaf(grids).any(), run, lambda args: args, (grids, moves))

    grids = remove(list(occupant), failed) if new is None else _remove_new(tables, occupant, new)
    size = failed.shape[0]
    moves = jnp.zeros((size, 3), jnp.int32)
    finish = jax.vmap(functools.partial(_finish, tables))
    if upper is None or L < 3 or upper >= size:
        grids, moves = from_level(2, grids, moves)
        return grids, finish(failed, grids, moves)
    # Level 2 without a test: at an event some trial of the batch nearly always needs it,
    # and on a covered state it moves nobody. Its leaf levels serve the test for the levels
    # above and the outcome, and are worked out again only for the trials those levels ran.
    grids, counts = level_batch(tables, grids, 2, promote=_promote_planned)
    moves = moves + jnp.stack(counts, axis=-1)
    deepest = leaf_levels(grids)
    need = uncovered(deepest)

    def levels(grids, moves):
        grids, moves = from_level(3, grids, moves)
        return grids, moves, leaf_levels(grids)

    grids, moves, deepest = _upper(grids, moves, deepest, need, upper, levels)
    return grids, finish(failed, grids, moves, deepest)


def _upper(grids: list, moves, deepest, need, upper: int, levels):
    """``levels`` (the rules from level 3 on over a batch, returning its grids, moves and
    leaf levels) for the trials ``need`` only, ``upper`` of them at a time: gathered, run,
    put back."""
    size = need.shape[0]

    def step(carry):
        grids, moves, deepest, done = carry
        take = first(need & ~done, upper)  # past the trials left: size, dropped
        k = jnp.minimum(take, size - 1)
        sub, more, ll = levels([g[k] for g in grids], jnp.zeros((upper, 3), jnp.int32))
        grids = [g.at[take].set(x, mode="drop") for g, x in zip(grids, sub)]
        return (grids, moves.at[take].add(more, mode="drop"),
                deepest.at[take].set(ll, mode="drop"), done.at[take].set(True, mode="drop"))

    grids, moves, deepest, _ = jax.lax.while_loop(
        lambda c: (need & ~c[3]).any(), step, (grids, moves, deepest, jnp.zeros(size, bool)))
    return grids, moves, deepest


def state_grids(packing: Packing, tables: Tables, level, cell) -> list[np.ndarray]:
    """Host: the quadtree-major grids of a planned state given per UAV (level, (i, j));
    level 0 (or None) marks a failed UAV."""
    L = packing.levels
    grids = [np.full(packing.grid_shape(lv), -1, np.int32) for lv in range(1, L + 1)]
    for u, (lv, c) in enumerate(zip(level, cell)):
        if lv:
            grids[lv - 1][int(c[1]), int(c[0])] = u
    return [quad_order(g, L, lv, packing.roots).astype(tables.dtype)
            for lv, g in enumerate(grids, start=1)]
