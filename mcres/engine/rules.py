"""The recovery rules of SPEC section 3 as one pure JAX function of one scenario.

Step A (promote) is done for all level-``l`` cells at once: a promotion in S changes coverage
inside S only, so the cells do not interact. Step B (lend) is sequential in cell order (a loan
changes who may lend next), so it is a ``lax.while_loop`` over the orphans, each iteration
touching only the lender's quadtree block.

The state is one grid of UAV ids per level (:mod:`mcres.engine.tables`); step B lives in
:mod:`mcres.engine.lending`. :func:`recover` is one scenario; :func:`recover_batch` a batch of
them, level by level, skipping the levels nobody in the batch needs.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .lending import _lend, lend_batch
from .quadtree import _block, _choose, _cover_minima, _fold, _row_major, _spread
from .selection import Selection, choose_arrival
from .tables import Tables


class Outcome(NamedTuple):
    """Per-scenario results. Weights are integers; divide by ``Tables.total_weight``."""

    success: jax.Array  # bool, full coverage after level L
    n_failed: jax.Array  # int32
    levels: jax.Array  # (L,) int32 active UAVs per level
    top_level: jax.Array  # int32 highest level holding an active UAV (1 if none is active)
    moves: jax.Array  # (3,) int32 promote, lend, lender-promote
    covered_weight: jax.Array  # int32, sum of covered leaf weights
    quality_weight: jax.Array  # int32, sum of w * q * 2^(L-1) (an integer: q = 2^(1-l))
    leaf_level: jax.Array  # level-1 array: lowest level covering each leaf, 0 if uncovered
    occupant: tuple  # per level l >= 2: final quadtree-major grid of UAV ids, -1 empty (the


    #                  movers: a UAV ends above level 1 only if the rules moved it)


class Trace(NamedTuple):
    """What the rules did, for one scenario: enough to list every move in order."""

    occupant: tuple  # per level: final row-major (H_l, W_l) grid of UAV ids, -1 empty
    promoted: tuple  # per level l >= 2: (H_l, W_l) id promoted to each cell in step A, -1
    lent: tuple  # per level l >= 2: (H_l W_l,) id lent to each orphan (flat index), -1
    lender: tuple  # per level l >= 2: (H_l W_l,) flat index of the lender cell, -1
    lender_promoted: tuple  # per level l >= 2: (H_l W_l,) id moved over the lender, -1


def _pick(tables: Tables, below: list, minima: list, covered: jax.Array, level: int,
          choice=None):
    """Rule C in every level-``level`` cell that is not ``covered`` and has UAVs below it
    (grids ``below``, their cover ``minima``): the id chosen (-1 elsewhere), the grids below
    without it, the number of UAVs inside each cell, and which cells needed one.

    ``choice``: ``(selection, row)`` for SPEC 10's ``arrival`` (:mod:`.selection`), None for
    ``nearest`` (whose program stays as it was)."""
    depths = [level - lv for lv in range(1, level)]
    inside = _fold([(o >= 0).astype(o.dtype) for o in below], depths, jnp.sum, jnp.add)
    need = ~covered & (inside > 0)
    # Rank tables are per slot of a block; the same for every block, so they broadcast.
    ranks = [
        r.reshape(r.shape[:-1] + (1,) * (o.ndim - d))
        for r, o, d in zip(tables.self_rank[level - 2], below, depths)
    ]
    if choice is None:
        chosen = _choose(below, minima, ranks, tables.n_ranks[level - 2], depths, tables.n)
    else:
        sel = choice[0]
        chosen = choose_arrival(tables, choice, level, below, minima, ranks, depths,
                                sel.centre_x[level - 2], sel.centre_y[level - 2])
    chosen = jnp.where(need, chosen, -1)
    moved = [jnp.where((o >= 0) & (o == _spread(chosen, d)), -1, o) for o, d in zip(below, depths)]
    return chosen, moved, inside, need


def _promote(tables: Tables, occupant: list, level: int, choice=None):
    """Step A at ``level``: every uncovered cell with UAVs inside takes one of them (rule C).

    Returns the new state, the id promoted over each cell (-1), the orphans left for step B
    and the number of UAVs inside every cell.
    """
    below = occupant[: level - 1]
    minima = _cover_minima(below, tables.exists, level - 1)
    covered = _block(minima[-1], 1, jnp.min) >= 1  # nothing sits on `level` yet
    chosen, moved, inside, _ = _pick(tables, below, minima, covered, level, choice)
    occupant = moved + [chosen] + occupant[level:]
    # A promotion stays inside its cell, so the counts hold after step A, and the cells left
    # uncovered are exactly those with nobody inside: the orphans of step B.
    orphan = tables.exists[level - 1] & ~covered & (inside == 0)
    return occupant, chosen, orphan, inside


def recover(tables: Tables, failed: jax.Array, trace: bool = True, lending: bool = True,
            selection: Selection | None = None, row=0) -> tuple[Outcome, Trace | None]:
    """Apply SPEC 3 to one scenario; ``failed`` is a bool mask over UAV ids, shape (n,).

    ``trace=False`` skips the per-move records and returns no Trace. The Monte Carlo runs
    batches through :func:`recover_batch` instead (same results, levels skipped per batch).
    ``lending=False`` (static) skips step B: SPEC 10's ablation. ``selection`` (SPEC 10's
    ``arrival``, :mod:`.selection`): rule C by arrival at failure-phase index ``row``.
    """
    choice = None if selection is None else (selection, row)
    return _recover(tables, failed, trace, lending, choice=choice)


def _recover(tables: Tables, failed: jax.Array, trace: bool, lending: bool = True,
             occupant: list | None = None, promote=None,
             choice=None) -> tuple[Outcome, Trace | None]:
    """:func:`recover` itself; from the grids ``occupant`` (failed UAVs removed) and with
    step A ``promote`` instead when given (:func:`mcres.engine.state.recover_state`)."""
    if occupant is None:
        occupant = _start(tables, failed)
    records = []
    for level in range(2, tables.levels + 1):
        occupant, record = _level(tables, occupant, level, trace, lending, promote, choice)
        records.append(record)
    if not trace:
        return _finish(tables, failed, occupant, jnp.stack([sum(r) for r in zip(*records)])
                       if records else jnp.zeros(3, jnp.int32)), None
    promoted, lent, lender, second = (list(r) for r in zip(*records)) if records else ([],) * 4
    total = lambda grids: sum((g >= 0).sum() for g in grids) if grids else 0  # noqa: E731
    moves = jnp.stack([total(promoted), total(lent), total(second)]).astype(jnp.int32)
    outcome = _finish(tables, failed, occupant, moves)
    L = tables.levels

    def grid(x, level):
        scale = 2 ** (L + 1 - level)
        shape = (tables.roots[0] * scale, tables.roots[1] * scale)
        return _row_major(x, tables.to_quad[level - 1]).reshape(shape)

    record = Trace(
        occupant=tuple(grid(o, lv) for lv, o in enumerate(occupant, start=1)),
        promoted=tuple(grid(p, lv) for lv, p in enumerate(promoted, start=2)),
        lent=tuple(lent),
        lender=tuple(lender),
        lender_promoted=tuple(second),
    )
    return outcome, record


class _Batch(NamedTuple):
    """A batch's state between levels: grids per level, moves so far (B, 3), and each
    trial's leaf levels (None until a level has computed them)."""

    grids: list
    moves: jax.Array
    leaf_levels: jax.Array | None = None


def recover_batch(tables: Tables, failed: jax.Array, lending: bool = True,
                  selection: Selection | None = None, rows=None) -> Outcome:
    """:func:`recover` untraced over a batch ``failed`` (B, n), a level at a time; with
    ``selection``, rule C by arrival at each trial's failure-phase index ``rows`` (B,).

    Once every deployed leaf of every trial in the batch is covered, the levels above have
    nothing to do (no cell needs a promotion, none is an orphan), so the batch skips them: at
    the paper's 19 losses no trial goes above level 2.

    The leaf levels go through the levels' conditionals with the grids, computed again by
    each level that runs: computed once after them instead, XLA recomputes them inside every
    fused use (the outcome has six).
    """
    leaf_levels = jax.vmap(functools.partial(_leaf_levels, tables))

    def with_leaf_levels(state: _Batch) -> _Batch:
        return state._replace(leaf_levels=leaf_levels(state.grids))

    def from_level(level: int, state: _Batch) -> _Batch:
        """Levels ``level..L`` of ``state``, each run only if a leaf is still uncovered: a
        level that has nothing to do leaves the state as it is, so the levels above it have
        nothing to do either."""
        if level > tables.levels:
            return state if state.leaf_levels is not None else with_leaf_levels(state)

        def run(state: _Batch) -> _Batch:
            grids, counts = level_batch(tables, state.grids, level, lending,
                                        selection=selection, rows=rows)
            return from_level(level + 1, with_leaf_levels(
                _Batch(grids, state.moves + jnp.stack(counts, axis=-1))))

        if level == 2:
            # Before recovery a leaf is uncovered exactly where its UAV failed. The starting
            # grids then have one use, this conditional, and are built once.
            pending, skip = failed.any(), with_leaf_levels
        else:
            uncovered = jax.vmap(functools.partial(_uncovered, tables, level))(state.grids)
            pending, skip = uncovered.any(), (lambda state: state)
        return jax.lax.cond(pending, run, skip, state)

    state = _Batch(jax.vmap(functools.partial(_start, tables))(failed),
                   jnp.zeros((failed.shape[0], 3), jnp.int32))
    final = from_level(2, state)
    return jax.vmap(functools.partial(_finish, tables, fresh=True))(
        failed, final.grids, final.moves, final.leaf_levels)


def _start(tables: Tables, failed: jax.Array) -> list:
    """The grids before recovery: every surviving UAV over its leaf, nobody higher."""
    alive = (tables.leaf_id >= 0) & ~failed[jnp.clip(tables.leaf_id, 0, tables.n - 1)]
    occupant = [jnp.where(alive, tables.leaf_id, -1)]
    for level in range(2, tables.levels + 1):
        occupant.append(jnp.full(tables.exists[level - 1].shape, -1, tables.leaf_id.dtype))
    return occupant


def _uncovered(tables: Tables, level: int, occupant: list) -> jax.Array:
    """Whether a deployed leaf has no UAV over it on levels below ``level``."""
    covered = occupant[level - 2] >= 0
    for lv in range(level - 2, 0, -1):
        covered = (occupant[lv - 1] >= 0) | _spread(covered, 1)
    return (tables.exists[0] & ~covered).any()


def _level(tables: Tables, occupant: list, level: int, trace: bool, lending: bool = True,
           promote=None, choice=None):
    """Steps A and B at ``level``: the new grids and what they did (records with ``trace``,
    else the numbers of promotes, lends and lender-promotes). Without ``lending``, step B
    does nothing: no loans, the records empty.

    ``promote`` replaces step A (:func:`mcres.engine.state._promote_planned`, for a planned
    state with UAVs above level 1); it also returns the counts of UAVs above each cell.
    ``choice``: rule C by arrival (see :func:`_pick`)."""
    occupant, chosen, orphan, inside, above = _step_a(tables, occupant, level, promote, choice)
    if lending:
        occupant, x1, lender_cell, x2 = _lend(tables, occupant, level, orphan, inside, trace,
                                              above, choice)
    elif trace:
        x1 = x2 = jnp.full((orphan.size,), -1, occupant[0].dtype)
        lender_cell = jnp.full((orphan.size,), -1, jnp.int32)
    else:
        x1 = x2 = jnp.int32(0)
    if trace:
        return occupant, (chosen, x1, lender_cell, x2)
    return occupant, ((chosen >= 0).sum(dtype=jnp.int32), x1, x2)


def _step_a(tables: Tables, occupant: list, level: int, promote=None, choice=None):
    """Step A at ``level``: :func:`_promote`, or ``promote`` for a planned state (which also
    counts the UAVs above each cell; ``None`` here otherwise). Returns the grids, the id
    promoted over each cell, the orphans, the UAVs inside each cell and those above."""
    if promote is not None:
        return promote(tables, occupant, level)
    return *_promote(tables, occupant, level, choice), None


def level_batch(tables: Tables, grids: list, level: int, lending: bool = True, promote=None,
                selection: Selection | None = None, rows=None):
    """:func:`_level` untraced over a batch (grids with a leading trial axis; ``rows``: each
    trial's failure-phase index under ``selection``): step A vmapped, step B's loop batched
    directly (:func:`mcres.engine.lending.lend_batch`). The same results as vmapping
    :func:`_level`, for less tracing."""
    def step_a(grids, row):
        return _step_a(tables, grids, level, promote,
                       None if selection is None else (selection, row))

    occupant, chosen, orphan, inside, above = jax.vmap(
        step_a, in_axes=(0, None if rows is None else 0))(grids, rows)
    size = chosen.shape[0]
    if lending:
        occupant, x1, _, x2 = lend_batch(tables, occupant, level, orphan, inside, above,
                                         selection, rows)
    else:
        x1 = x2 = jnp.zeros(size, jnp.int32)
    promoted = (chosen >= 0).sum(axis=tuple(range(1, chosen.ndim)), dtype=jnp.int32)
    return occupant, (promoted, x1, x2)


def _leaf_levels(tables: Tables, occupant: list) -> jax.Array:
    """Level-1 array: the lowest level covering each deployed leaf, 0 if none (int32)."""
    L = tables.levels
    leaf_level = jnp.where(occupant[L - 1] >= 0, L, 0)
    for lv in range(L - 1, 0, -1):
        leaf_level = jnp.where(occupant[lv - 1] >= 0, lv, _spread(leaf_level, 1))
    return jnp.where(tables.exists[0], leaf_level, 0).astype(jnp.int32)


def _finish(tables: Tables, failed: jax.Array, occupant: list, moves: jax.Array,
            leaf_level: jax.Array | None = None, fresh: bool = False) -> Outcome:
    """The outcome of the final grids (whose :func:`_leaf_levels` may come computed).

    ``fresh``: the grids are a fresh fleet's after the rules, where every survivor sits over
    exactly one cell; level 1 then holds the survivors the levels above do not, which spares
    a count over the whole level-1 grid. Success is the covered weight reaching the total
    (every deployed leaf weighs at least 1): a pass over the leaves' booleans costs more.
    """
    L = tables.levels
    if leaf_level is None:
        leaf_level = _leaf_levels(tables, occupant)
    covered = leaf_level > 0
    quality = jnp.where(covered, jnp.left_shift(1, jnp.maximum(L - leaf_level, 0)), 0)
    n_failed = failed.sum().astype(jnp.int32)
    higher = [(o >= 0).sum() for o in occupant[1:]]
    first = tables.n - n_failed - sum(higher) if fresh else (occupant[0] >= 0).sum()
    counts = jnp.stack([first] + higher).astype(jnp.int32)
    used = jnp.where(counts > 0, jnp.arange(1, L + 1), 0).max()
    covered_weight = (tables.weight * covered).sum()
    return Outcome(
        success=covered_weight == tables.total_weight,
        n_failed=n_failed,
        levels=counts,
        top_level=jnp.maximum(used, 1).astype(jnp.int32),
        moves=moves.astype(jnp.int32),
        covered_weight=covered_weight,
        quality_weight=(tables.weight * quality).sum(),
        leaf_level=leaf_level,
        occupant=tuple(occupant[1:]),
    )
