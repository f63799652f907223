"""Step B of SPEC 3 (lend): orphans in cell order borrow from a neighbour with two UAVs or more.

A loan changes who may lend next, so the step is a ``lax.while_loop`` over the orphans in
cell order, each iteration touching only the lender's quadtree block.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..geometry.packing import NEIGHBOUR_OFFSETS
from .indexing import add, put, take
from .quadtree import _choose, _cover_minima
from .selection import choose_arrival
from .tables import Tables


class LendCarry(NamedTuple):
    """The lending loop's state. ``grids``: levels 1..``level``; ``inside``, ``orphan``: flat
    quadtree-major counts and orphan flags; ``next``: the row-major index of the next orphan
    to visit (the cell count when none is left). With records, ``lent`` / ``lender`` /
    ``second`` are flat row-major arrays (who was lent to each orphan, from which cell, who
    replaced the lender); without, the numbers of lends and lender-promotes (``lender`` 0)."""

    grids: tuple
    inside: jax.Array
    orphan: jax.Array
    next: jax.Array
    lent: jax.Array
    lender: jax.Array
    second: jax.Array
    above: jax.Array | None = None  # from a planned state: flat quadtree-major count of the
    #                                 UAVs above each cell (None: nobody flies higher)
    row: jax.Array | None = None  # SPEC 10's arrival: the trial's failure-phase index (None:
    #                               nearest, whose loop is unchanged)


def _lend(tables: Tables, occupant: list, level: int, orphan: jax.Array, inside: jax.Array,
          record: bool, above: jax.Array | None = None, choice=None):
    """Step B at ``level``: orphans in cell order borrow from the nearest neighbour with >= 2 UAVs.

    With ``record``, returns who was lent to each orphan, by whom, and who replaced the
    lender (flat row-major arrays); without, only the numbers of lends and lender-promotes,
    which keeps the loop's state small. ``above`` (a planned state's rules, SPEC 8): per
    level-``level`` cell, how many UAVs sit over its ancestors; they cover the lender's whole
    block, which makes its UAVs free and can keep it covered after the loan. ``choice``:
    ``(selection, row)``, rule C by arrival (:mod:`mcres.engine.selection`).
    """
    selection, row = (None, None) if choice is None else choice
    carry = _carry(tables, occupant, level, orphan, inside, record, above, row)
    out = _lend_loop(level, record)(_statics(tables, selection), carry)
    return list(out.grids) + occupant[level:], out.lent, out.lender, out.second


def lend_batch(tables: Tables, occupant: list, level: int, orphan: jax.Array,
               inside: jax.Array, above: jax.Array | None = None, selection=None, rows=None):
    """:func:`_lend` without records over a batch (a leading trial axis on ``occupant``,
    ``orphan``, ``inside``, ``above`` and the arrival ``rows``), as the loop's batching rule
    runs it: the batch paths call it directly, which spares tracing the one-trial loop that
    :func:`_lend_loop` needs beside its rule (a fifth of the chunk program's tracing)."""
    def prepare(occupant, orphan, inside, above, row):
        return _carry(tables, occupant, level, orphan, inside, False, above, row)

    carry = jax.vmap(prepare, in_axes=(0, 0, 0, None if above is None else 0,
                                       None if rows is None else 0))(
        occupant[:level], orphan, inside, above, rows)
    out = _batched_loop(_statics(tables, selection), level, False, carry)
    return list(out.grids) + occupant[level:], out.lent, out.lender, out.second


def _carry(tables: Tables, occupant: list, level: int, orphan: jax.Array, inside: jax.Array,
           record: bool, above: jax.Array | None, row) -> "LendCarry":
    """One trial's :class:`LendCarry` before its first orphan."""
    # Orphans and counts stay in quadtree-major order: the loop finds the next orphan in cell
    # order through each cell's row-major index (a table). Reordering them to row-major first
    # costs a gather per call, more than the loop steps it saves. A fresh fleet's orphans are
    # few and mostly can borrow, so it visits them all; a sortie's rules visit again, at
    # every event, every orphan that found no lender before, so there the orphans without a
    # possible lender are left out first (:func:`may_borrow`).
    cells = orphan.size
    orphan, inside = orphan.ravel(), inside.ravel()
    dtype = occupant[0].dtype
    none = jnp.full((cells,), -1, dtype)
    if record:
        records = (none, jnp.full((cells,), -1, jnp.int32), none)
    else:
        records = (jnp.int32(0), jnp.int32(0), jnp.int32(0))
    if above is not None:
        above = above.ravel()
        orphan = orphan & may_borrow(tables, level, inside)
    first = jnp.where(orphan, tables.from_quad[level - 2], cells).min()
    return LendCarry(tuple(occupant[:level]), inside, orphan, first, *records, above, row)


def may_borrow(tables: Tables, level: int, inside: jax.Array) -> jax.Array:
    """Per flat quadtree-major cell: whether a neighbour holds two UAVs or more (``inside``,
    the counts at the loop's start). Loans only lower a lender's count and give an orphan
    one, so an orphan without such a neighbour now gets none in this step: its visit would
    change nothing."""
    scale = 2 ** (tables.levels + 1 - level)
    rows, cols = tables.roots[0] * scale, tables.roots[1] * scale
    rich = jnp.pad(take(inside, tables.to_quad[level - 1]).reshape(rows, cols) >= 2, 1)
    near = functools.reduce(jnp.logical_or, [
        rich[1 + dj:1 + dj + rows, 1 + di:1 + di + cols] for di, dj in NEIGHBOUR_OFFSETS])
    return take(near.ravel(), tables.from_quad[level - 2])


def _statics(tables: Tables, selection):
    # The selection's tables travel beside the packing's: unbatched, never in the carry.
    return tables if selection is None else (tables, selection)


@functools.cache
def _lend_loop(level: int, record: bool):
    """The loop of step B at ``level``: ``loop(tables, carry) -> carry``, one orphan per step.

    Vmapped, a while loop with a per-trial condition runs until the last trial is done and,
    every step, selects each trial's whole carry (all its grids) between the old and the new
    value, which costs more than the step itself. A step of a finished trial changes nothing
    (its orphans are used up), so the batched loop here runs the vmapped step on every trial,
    with one condition for the batch and no selects.
    """
    def loop(tables, carry):
        return jax.lax.while_loop(*_lend_step(tables, level, record), carry)

    batchable = jax.custom_batching.custom_vmap(loop)

    @batchable.def_vmap
    def _(axis_size, in_batched, tables, carry):
        tables_batched, carry_batched = in_batched
        if any(jax.tree.leaves(tables_batched)):
            axes = jax.tree.map(lambda b: 0 if b else None, (tables_batched, carry_batched))
            out = jax.vmap(loop, in_axes=axes)(tables, carry)
        else:
            carry = jax.tree.map(lambda x, b: x if b else jnp.broadcast_to(x, (axis_size,) + x.shape),
                                 carry, carry_batched)
            out = _batched_loop(tables, level, record, carry)
        return out, jax.tree.map(lambda _: True, out)

    return batchable


def _batched_loop(statics, level: int, record: bool, carry: "LendCarry") -> "LendCarry":
    """The lending loop over a batch (every carry field with a leading trial axis): one
    condition for the batch, the vmapped step on every trial (see :func:`_lend_loop`)."""
    cond, body = _lend_step(statics, level, record)
    return jax.lax.while_loop(lambda c: jax.vmap(cond)(c).any(), jax.vmap(body), carry)


def _with_above(minima: list, above: jax.Array | None, lender) -> list:
    """Cover minima of a lender's block plus the UAVs over the ``lender``'s ancestors (its
    flat quadtree index), which cover every leaf of it. Without ``above`` (a fresh fleet) the
    minima as they are, and no index is looked up: the fresh path's program is unchanged."""
    return minima if above is None else [m + take(above, lender) for m in minima]


def _rule_c(tables: Tables, selection, row, level: int, blocks: list, minima: list,
            ranks: list, depths: list, i, j) -> jax.Array:
    """Rule C over the lender's block for the level-``level`` cell ``(i, j)``: by the slots'
    distance ``ranks``, or with ``selection`` by arrival first (SPEC 10), at phase ``row``."""
    if selection is None:
        return _choose(blocks, minima, ranks, tables.n_ranks[level - 2], depths, tables.n)[0]
    half = 2 ** (level - 1)  # cell (i, j)'s centre: ((2i + 1) half, (2j + 1) half) half sides
    return choose_arrival(tables, (selection, row), level, blocks, minima, ranks, depths,
                          (2 * i + 1) * half, (2 * j + 1) * half)[0]


def _read_blocks(grids, starts: list, depths: list, tail: tuple) -> list:
    """A lender's block in each level's grid (``starts``: its slices' starts, ``depths[k]``
    leading axes each), shaped ``(4,) * depth + (1,)``. The starts are zeros and a quadtree
    address, never negative (:mod:`mcres.engine.indexing`)."""
    return [jax.lax.dynamic_slice(g, st, (4,) * d + tail, allow_negative_indices=False)
            .reshape((4,) * d + (1,)) for g, st, d in zip(grids, starts, depths)]


def _lend_step(tables: Tables, level: int, record: bool):
    """``(cond, body)`` of the lending loop over a :class:`LendCarry`; ``tables`` may be a
    pair ``(tables, selection)``: rule C by arrival."""
    tables, selection = tables if isinstance(tables, tuple) else (tables, None)
    L = tables.levels
    scale = 2 ** (L + 1 - level)
    rows, cols = tables.roots[0] * scale, tables.roots[1] * scale
    cells = rows * cols
    address = tables.address[level - 2]
    depths = [level - lv for lv in range(1, level + 1)]
    tail = (1,) * (L + 3 - level)  # the address axes: fixed to the lender
    index = tables.from_quad[level - 2]  # cell order of the flat quadtree-major cells
    to_quad = tables.to_quad[level - 1]
    offsets = jnp.asarray(NEIGHBOUR_OFFSETS, dtype=jnp.int32)
    lend_rank = tables.lend_rank[level - 2]
    self_rank = list(tables.self_rank[level - 2])
    dtype = tables.leaf_id.dtype

    def body(carry):
        grids, inside, orphan, s, lent, lender, second = carry[:7]
        active = s < cells  # s: this orphan's row-major index
        s = jnp.minimum(s, cells - 1)
        sj, si = jax.lax.div(s, jnp.int32(cols)), jax.lax.rem(s, jnp.int32(cols))  # s >= 0
        ni, nj = si + offsets[:, 0], sj + offsets[:, 1]
        ok = (ni >= 0) & (ni < cols) & (nj >= 0) & (nj < rows)
        near = take(to_quad, jnp.clip(nj, 0, rows - 1) * cols + jnp.clip(ni, 0, cols - 1))
        ok &= take(inside, near) >= 2
        # The lender's direction as a plain minimum (XLA's CPU argmax, a reduction over
        # value-index pairs, costs more).
        k = jnp.where(ok, jnp.arange(len(NEIGHBOUR_OFFSETS)), len(NEIGHBOUR_OFFSETS)).min()
        has = active & (k < len(NEIGHBOUR_OFFSETS))
        k = jnp.minimum(k, len(NEIGHBOUR_OFFSETS) - 1)
        ik, jk = take(ni, k), take(nj, k)
        lf = jk * cols + ik  # off the grid when there is no lender: then nothing changes
        a, lender_q = tuple(address[lf]), take(to_quad, lf)
        starts = [(0,) * d + a for d in depths]
        blocks, present = (_read_blocks(x, starts, depths, tail) for x in (grids, tables.exists))

        # x1: rule C with the orphan as destination. On a fresh fleet nothing covers the
        # lender's block from above (levels > `level` are empty); a planned state says who does.
        ranks = [take(r, k) for r in lend_rank]
        minima = _with_above(_cover_minima(blocks, present, level), carry.above, lender_q)
        x1 = _rule_c(tables, selection, carry.row, level, blocks, minima, ranks, depths, si, sj)
        x1 = jnp.where(has, x1, -1)
        blocks = [jnp.where((blk >= 0) & (blk == x1), -1, blk) for blk in blocks]
        # x2: if the lender is no longer covered, rule C with the lender as destination.
        minima = _with_above(_cover_minima(blocks, present, level), carry.above, lender_q)
        need2 = has & (minima[-1][0] < 1)
        x2 = _rule_c(tables, selection, carry.row, level, blocks, minima, self_rank, depths,
                     ik, jk)
        x2 = jnp.where(need2, x2, -1)
        blocks = [jnp.where((blk >= 0) & (blk == x2), -1, blk) for blk in blocks]
        blocks[-1] = jnp.where(need2, x2, blocks[-1])

        grids = [jax.lax.dynamic_update_slice(g, blk.reshape(blk.shape[:-1] + tail), st,
                                              allow_negative_indices=False)
                 for g, blk, st in zip(grids, blocks, starts)]
        # The orphan's cell by its quadtree address: a flat index would reshape the grid,
        # which makes XLA copy it between layouts every step.
        o = tuple(take(address, s))
        grids[-1] = put(grids[-1], o, jnp.where(has, x1, take(grids[-1], o)))
        orphan_q = take(to_quad, s)
        inside = add(inside, lender_q, -has.astype(dtype))
        inside = put(inside, orphan_q, jnp.where(has, 1, take(inside, orphan_q)))
        if record:
            lent = put(lent, s, jnp.where(has, x1, take(lent, s)))
            lender = put(lender, s, jnp.where(has, lf, take(lender, s)))
            second = put(second, s, jnp.where(need2, x2, take(second, s)))
        else:
            lent, second = lent + has, second + need2
        # The next orphan, found here rather than in the loop's test (one reduction a step).
        after = jnp.where(orphan & (index > s), index, cells).min()
        return LendCarry(tuple(grids), inside, orphan, jnp.where(active, after, cells), lent,
                         lender, second, carry.above, carry.row)

    def cond(carry):
        return carry.next < cells

    return cond, body
