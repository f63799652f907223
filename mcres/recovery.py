"""The recovery rules of SPEC section 3 as one pure JAX function of one scenario.

Layout. Every level ``l`` is a dense grid over all root squares, ``(H_l, W_l)`` with
``H_l = rows_of_roots * 2^(L+1-l)``; a level-``l`` cell ``(i, j)`` is grid entry ``[j, i]``, so
row-major order is the SPEC's cell order. The state is one int32 grid per level holding the id
of the active UAV that sits over that cell at that level, or -1. At most one UAV ever sits over
a cell at a level (a UAV only moves onto an uncovered cell), so this is the whole state, and
"the UAVs in cell S" are the occupied entries of S's quadtree block on the levels below. Cover
counts run down the levels by repetition, "is every leaf covered" runs up by 2x2 block minima:
dense array work with no gathers, which XLA vectorises well on CPU.

Rule C needs exact distance comparisons: every centre lies on the lattice of half leaf sides,
so squared distances are integers, precomputed on the host into rank tables per relative slot.

Step A (promote) is done for all level-``l`` cells at once: a promotion in S changes coverage
inside S only, so the cells do not interact. Step B (lend) is sequential in cell order (a loan
changes who may lend next), so it is a ``lax.while_loop`` over the orphans, each iteration
touching only the lender's quadtree block.

Leaf weights enter as integers (``weight_unit`` per leaf side squared), so coverage and QoC are
exact integer sums: results do not depend on how trials are batched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .packing import NEIGHBOUR_OFFSETS, Packing

BIG = 1 << 30  # larger than any key, count or id


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Tables:
    """Static arrays of one packing, as the engine sees them (index ``l-1`` is level ``l``)."""

    exists: tuple  # per level: bool (H_l, W_l), the cell holds a deployed leaf
    leaf_id: jax.Array  # (H_1, W_1) int32 UAV id over each leaf, -1 where no leaf
    leaf_pos: jax.Array  # (n,) int32 flat level-1 grid index of every UAV's leaf
    weight: jax.Array  # (H_1, W_1) int32 leaf weight in units of leaf_side^2 / weight_unit
    promote_rank: tuple  # per level l >= 2, per level lv <= l: (H_lv, W_lv) distance rank to
    #                      the centre of the level-l cell above (tiled over the grid)
    lend_rank: tuple  # per level l >= 2, per level lv <= l: (8, b, b) distance rank of each slot
    #                   of a lender's block to the orphan, for each of the 8 neighbour offsets
    self_rank: tuple  # per level l >= 2, per level lv <= l: (b, b) rank to the block's own centre
    centers: jax.Array  # (n, 2) float32 leaf centres relative to the grid origin, metres
    levels: int = field(metadata=dict(static=True))
    n: int = field(metadata=dict(static=True))
    n_ranks: tuple = field(metadata=dict(static=True))  # per level l >= 2: ranks are < n_ranks
    weight_unit: int = field(metadata=dict(static=True))
    total_weight: int = field(metadata=dict(static=True))


class Outcome(NamedTuple):
    """Per-scenario results. Weights are integers; divide by ``Tables.total_weight``."""

    success: jax.Array  # bool, full coverage after level L
    n_failed: jax.Array  # int32
    levels: jax.Array  # (L,) int32 active UAVs per level
    top_level: jax.Array  # int32 highest level holding an active UAV (1 if none is active)
    moves: jax.Array  # (3,) int32 promote, lend, lender-promote
    covered_weight: jax.Array  # int32, sum of covered leaf weights
    quality_weight: jax.Array  # int32, sum of w * q * 2^(L-1) (an integer: q = 2^(1-l))
    leaf_level: jax.Array  # (H_1, W_1) int32 lowest level covering each leaf, 0 if uncovered


class Trace(NamedTuple):
    """What the rules did, for one scenario: enough to list every move in order."""

    occupant: tuple  # per level: final (H_l, W_l) grid of UAV ids, -1 empty
    promoted: tuple  # per level l >= 2: (H_l, W_l) id promoted to each cell in step A, -1
    lent: tuple  # per level l >= 2: (H_l W_l,) id lent to each orphan (flat index), -1
    lender: tuple  # per level l >= 2: (H_l W_l,) flat index of the lender cell, -1
    lender_promoted: tuple  # per level l >= 2: (H_l W_l,) id moved over the lender, -1


# --- host side: tables -------------------------------------------------------------------


def _slot_centres(level: int, lv: int) -> tuple[np.ndarray, np.ndarray]:
    """Centres of the level-lv slots of a level-`level` block, in half leaf sides from its corner."""
    b = 2 ** (level - lv)
    k = (2 * np.arange(b) + 1) * 2 ** (lv - 1)
    return np.meshgrid(k, k, indexing="xy")  # x varies along columns, y along rows


def _rank_tables(level: int):
    """Integer distance ranks of every slot of a block to its own centre and to its 8 neighbours."""
    half = 2 ** (level - 1)  # the block's centre, in half leaf sides
    step = 2**level  # one block side
    dests = [(half, half)] + [(half - di * step, half - dj * step) for di, dj in NEIGHBOUR_OFFSETS]
    d2 = {}
    for lv in range(1, level + 1):
        x, y = _slot_centres(level, lv)
        d2[lv] = np.stack([(x - cx) ** 2 + (y - cy) ** 2 for cx, cy in dests])
    values = np.unique(np.concatenate([v.ravel() for v in d2.values()]))
    ranks = {lv: np.searchsorted(values, v).astype(np.int32) for lv, v in d2.items()}
    return ranks, len(values)


def build_tables(packing: Packing) -> Tables:
    """The engine's static arrays for ``packing`` (host, numpy)."""
    levels, n = packing.levels, packing.n_leaves
    leaf_index = packing.cell_index(1)
    exists = [leaf_index >= 0]
    for _ in range(2, levels + 1):
        e = exists[-1]
        exists.append(e.reshape(e.shape[0] // 2, 2, e.shape[1] // 2, 2).any(axis=(1, 3)))

    # Integer weights: the largest power-of-two unit for which no sum can overflow int32,
    # even after the factor 2^(L-1) of the quality sum.
    unit = 2 ** min(20, int(math.floor(math.log2((2**31 - 1) / (n * 2 ** (levels - 1))))))
    w = np.rint(packing.weights / packing.leaf_side**2 * unit).astype(np.int64)
    w = np.maximum(w, 1)  # a deployed leaf always counts
    weight = np.zeros(leaf_index.shape, dtype=np.int32)
    ij = packing.cells[0]
    weight[ij[:, 1], ij[:, 0]] = w

    promote_rank, lend_rank, self_rank, n_ranks = [], [], [], []
    for level in range(2, levels + 1):
        ranks, count = _rank_tables(level)
        rows, cols = packing.grid_shape(level)
        promote_rank.append(tuple(jnp.asarray(np.tile(ranks[lv][0], (rows, cols))) for lv in range(1, level + 1)))
        lend_rank.append(tuple(jnp.asarray(ranks[lv][1:]) for lv in range(1, level + 1)))
        self_rank.append(tuple(jnp.asarray(ranks[lv][0]) for lv in range(1, level + 1)))
        n_ranks.append(count)

    centers = packing.centers(1) - packing.origin
    return Tables(
        exists=tuple(jnp.asarray(e) for e in exists),
        leaf_id=jnp.asarray(leaf_index.astype(np.int32)),
        leaf_pos=jnp.asarray((ij[:, 1] * leaf_index.shape[1] + ij[:, 0]).astype(np.int32)),
        weight=jnp.asarray(weight),
        promote_rank=tuple(promote_rank),
        lend_rank=tuple(lend_rank),
        self_rank=tuple(self_rank),
        centers=jnp.asarray(centers.astype(np.float32)),
        levels=levels,
        n=n,
        n_ranks=tuple(n_ranks),
        weight_unit=unit,
        total_weight=int(w.sum()),
    )


# --- grid helpers ------------------------------------------------------------------------


def _block(x: jax.Array, b: int, reduce) -> jax.Array:
    """Reduce every b x b block of a 2-D grid."""
    if b == 1:
        return x
    h, w = x.shape
    return reduce(x.reshape(h // b, b, w // b, b), axis=(1, 3))


def _spread(x: jax.Array, b: int) -> jax.Array:
    """Repeat every entry of a 2-D grid over a b x b block."""
    if b == 1:
        return x
    h, w = x.shape
    return jnp.broadcast_to(x[:, None, :, None], (h, b, w, b)).reshape(h * b, w * b)


def _cover_minima(occupant: list, exists: list, top: int) -> list:
    """For levels 1..top: per cell, the least cover count over its deployed leaves (BIG if none).

    Cover counts come from the UAVs on levels 1..top; nothing sits higher while level ``top``
    is being processed.
    """
    count = (occupant[top - 1] >= 0).astype(jnp.int32)
    for lv in range(top - 1, 0, -1):
        count = (occupant[lv - 1] >= 0) + _spread(count, 2)
    minima = [jnp.where(exists[0], count, BIG)]
    for lv in range(2, top + 1):
        minima.append(_block(minima[-1], 2, jnp.min))
    return minima


def _choose(occupant: list, minima: list, ranks: list, n_ranks: int, sizes: list, cells_shape=None):
    """Rule C over blocks: per block, the id of the free-first, nearest, lowest-id UAV (BIG if none).

    ``occupant[k]``, ``minima[k]``, ``ranks[k]`` are grids of one level each; ``sizes[k]`` is the
    block side on that level. A UAV is free when every leaf under it is covered twice.
    """
    keys = [
        jnp.where(occ >= 0, jnp.where(m >= 2, 0, n_ranks) + r, BIG)
        for occ, m, r in zip(occupant, minima, ranks)
    ]
    best = _reduce_blocks(keys, sizes, jnp.min)
    ids = [jnp.where(k == _spread(best, b), occ, BIG) for k, occ, b in zip(keys, occupant, sizes)]
    return _reduce_blocks(ids, sizes, jnp.min)


def _reduce_blocks(grids: list, sizes: list, reduce) -> jax.Array:
    out = _block(grids[0], sizes[0], reduce)
    for g, b in zip(grids[1:], sizes[1:]):
        out = reduce(jnp.stack([out, _block(g, b, reduce)]), axis=0)
    return out


# --- the rules ---------------------------------------------------------------------------


def _promote(tables: Tables, occupant: list, level: int):
    """Step A at ``level``: every uncovered cell with UAVs inside takes one of them (rule C).

    Returns the new state, the id promoted over each cell (-1), the orphans left for step B
    and the number of UAVs inside every cell.
    """
    below = occupant[: level - 1]
    minima = _cover_minima(below, tables.exists, level - 1)
    covered = _block(minima[-1], 2, jnp.min) >= 1  # nothing sits on `level` yet
    sizes = [2 ** (level - lv) for lv in range(1, level)]
    inside = _reduce_blocks([(o >= 0).astype(jnp.int32) for o in below], sizes, jnp.sum)
    need = ~covered & (inside > 0)
    ranks = tables.promote_rank[level - 2][: level - 1]
    chosen = _choose(below, minima, list(ranks), tables.n_ranks[level - 2], sizes)
    chosen = jnp.where(need, chosen, -1)
    moved = [
        jnp.where((o >= 0) & (o == _spread(chosen, b)), -1, o) for o, b in zip(below, sizes)
    ]
    occupant = moved + [chosen] + occupant[level:]
    # A promotion stays inside its cell, so the counts hold after step A, and the cells left
    # uncovered are exactly those with nobody inside: the orphans of step B.
    orphan = tables.exists[level - 1] & ~covered & (inside == 0)
    return occupant, chosen, orphan, inside


def _lend(tables: Tables, occupant: list, level: int, orphan: jax.Array, inside: jax.Array):
    """Step B at ``level``: orphans in cell order borrow from the nearest neighbour with >= 2 UAVs."""
    exists = tables.exists
    orphan = orphan.ravel()
    rows, cols = exists[level - 1].shape
    sizes = [2 ** (level - lv) for lv in range(1, level + 1)]
    cells = rows * cols
    index = jnp.arange(cells)
    offsets = jnp.asarray(NEIGHBOUR_OFFSETS, dtype=jnp.int32)
    n_ranks = tables.n_ranks[level - 2]
    lend_rank = tables.lend_rank[level - 2]
    self_rank = list(tables.self_rank[level - 2])
    none = jnp.full((cells,), -1, jnp.int32)

    def body(carry):
        grids, inside, start, lent, lender, second = carry
        remaining = orphan & (index >= start)
        active = remaining.any()
        s = jnp.argmax(remaining)
        sj, si = s // cols, s % cols
        ni, nj = si + offsets[:, 0], sj + offsets[:, 1]
        ok = (ni >= 0) & (ni < cols) & (nj >= 0) & (nj < rows)
        ok &= inside.ravel()[jnp.clip(nj, 0, rows - 1) * cols + jnp.clip(ni, 0, cols - 1)] >= 2
        has = active & ok.any()
        k = jnp.argmax(ok)
        li, lj = ni[k], nj[k]
        starts = [(lj * b, li * b) for b in sizes]
        blocks = [jax.lax.dynamic_slice(g, st, (b, b)) for g, st, b in zip(grids, starts, sizes)]
        local = [jax.lax.dynamic_slice(e, st, (b, b)) for e, st, b in zip(exists, starts, sizes)]

        # x1: rule C with the orphan as destination.
        # Inside the lender's block nothing covers from above (levels > `level` are empty).
        ranks = [r[k] for r in lend_rank]
        x1 = _choose(blocks, _cover_minima(blocks, local, level), ranks, n_ranks, sizes)[0, 0]
        x1 = jnp.where(has, x1, -1)
        blocks = [jnp.where((blk >= 0) & (blk == x1), -1, blk) for blk in blocks]
        # x2: if the lender is no longer covered, rule C with the lender as destination.
        minima = _cover_minima(blocks, local, level)
        need2 = has & (minima[-1][0, 0] < 1)
        x2 = _choose(blocks, minima, self_rank, n_ranks, sizes)[0, 0]
        x2 = jnp.where(need2, x2, -1)
        blocks = [jnp.where((blk >= 0) & (blk == x2), -1, blk) for blk in blocks]
        blocks[-1] = jnp.where(need2, x2, blocks[-1])

        grids = [jax.lax.dynamic_update_slice(g, blk, st) for g, blk, st in zip(grids, blocks, starts)]
        top = grids[-1].ravel()
        grids[-1] = top.at[s].set(jnp.where(has, x1, top[s])).reshape(rows, cols)
        flat = inside.ravel()
        flat = flat.at[lj * cols + li].add(-has.astype(jnp.int32))
        flat = flat.at[s].set(jnp.where(has, 1, flat[s]))
        lent = lent.at[s].set(jnp.where(has, x1, lent[s]))
        lender = lender.at[s].set(jnp.where(has, lj * cols + li, lender[s]))
        second = second.at[s].set(jnp.where(need2, x2, second[s]))
        return grids, flat.reshape(rows, cols), jnp.where(active, s + 1, cells), lent, lender, second

    def cond(carry):
        return (orphan & (index >= carry[2])).any()

    carry = (occupant[:level], inside, jnp.int32(0), none, none, none)
    grids, _, _, lent, lender, second = jax.lax.while_loop(cond, body, carry)
    return list(grids) + occupant[level:], lent, lender, second


def recover(tables: Tables, failed: jax.Array) -> tuple[Outcome, Trace]:
    """Apply SPEC 3 to one scenario; ``failed`` is a bool mask over UAV ids, shape (n,)."""
    L = tables.levels
    alive = (tables.leaf_id >= 0) & ~failed[jnp.clip(tables.leaf_id, 0, tables.n - 1)]
    occupant = [jnp.where(alive, tables.leaf_id, -1)]
    for level in range(2, L + 1):
        occupant.append(jnp.full(tables.exists[level - 1].shape, -1, jnp.int32))

    promoted, lent, lender, second = [], [], [], []
    for level in range(2, L + 1):
        occupant, chosen, orphan, inside = _promote(tables, occupant, level)
        occupant, x1, lender_cell, x2 = _lend(tables, occupant, level, orphan, inside)
        promoted.append(chosen)
        lent.append(x1)
        lender.append(lender_cell)
        second.append(x2)

    # Lowest covering level per leaf, top-down.
    leaf_level = jnp.where(occupant[L - 1] >= 0, L, 0)
    for lv in range(L - 1, 0, -1):
        leaf_level = jnp.where(occupant[lv - 1] >= 0, lv, _spread(leaf_level, 2))
    deployed = tables.exists[0]
    leaf_level = jnp.where(deployed, leaf_level, 0)
    covered = leaf_level > 0
    quality = jnp.where(covered, jnp.left_shift(1, jnp.maximum(L - leaf_level, 0)), 0)
    counts = jnp.stack([(o >= 0).sum() for o in occupant]).astype(jnp.int32)
    used = jnp.where(counts > 0, jnp.arange(1, L + 1), 0).max()
    moves = jnp.stack(
        [
            sum((p >= 0).sum() for p in promoted) if promoted else 0,
            sum((x >= 0).sum() for x in lent) if lent else 0,
            sum((x >= 0).sum() for x in second) if second else 0,
        ]
    ).astype(jnp.int32)
    outcome = Outcome(
        success=~(deployed & ~covered).any(),
        n_failed=failed.sum().astype(jnp.int32),
        levels=counts,
        top_level=jnp.maximum(used, 1).astype(jnp.int32),
        moves=moves,
        covered_weight=(tables.weight * covered).sum(),
        quality_weight=(tables.weight * quality).sum(),
        leaf_level=leaf_level.astype(jnp.int32),
    )
    trace = Trace(tuple(occupant), tuple(promoted), tuple(lent), tuple(lender), tuple(second))
    return outcome, trace
