"""The recovery rules of SPEC section 3 as one pure JAX function of one scenario.

Layout. The state is one integer array per level holding the id of the active UAV that sits
over each cell at that level, or -1. At most one UAV ever sits over a cell at a level (a UAV
only moves onto an uncovered cell), so this is the whole state, and "the UAVs in cell S" are
the occupied entries of S's quadtree block on the levels below.

The arrays are quadtree-major: a level-``lv`` array has shape ``(4,) * (L+1-lv) + (Ry, Rx)``,
axis 0 being a cell's position among its parent's four children (``2 * (j & 1) + (i & 1)``),
axis 1 the parent's position among its parent's children, and so on up to the root squares
``(Ry, Rx)``. Going up a level is a reduction over axis 0 and going down a broadcast along a
new axis 0, both over contiguous memory, which XLA vectorises well. Row-major order (the
SPEC's cell order) appears only where order matters: the lending loop (through a table of each
cell's row-major index) and the trace.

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

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .packing import NEIGHBOUR_OFFSETS, Packing

def _big(dtype) -> int:
    """A sentinel above any key, count or id that fits ``dtype``."""
    return int(jnp.iinfo(dtype).max) // 2


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Tables:
    """Static arrays of one packing, as the engine sees them (index ``l-1`` is level ``l``)."""

    exists: tuple  # per level: bool quadtree-major array, the cell holds a deployed leaf
    leaf_id: jax.Array  # level-1 array: UAV id over each leaf, -1 where no leaf (``dtype``)
    leaf_pos: jax.Array  # (n,) int32 flat level-1 index of every UAV's leaf
    weight: jax.Array  # level-1 array: int32 leaf weight in units of leaf_side^2 / weight_unit
    self_rank: tuple  # per level l >= 2, per level lv <= l: (4,)*(l-lv) + (1,) distance rank of
    #                   each slot of a level-l block to the block's own centre
    lend_rank: tuple  # per level l >= 2, per level lv <= l: (8,) + the same, rank to the
    #                   centre of the orphan at each of the 8 neighbour offsets of the lender
    to_quad: tuple  # per level: (H_l W_l,) int32 flat quadtree index of each row-major cell
    address: tuple  # per level l >= 2: (H_l W_l, L+3-l) int32 quadtree address of each cell
    from_quad: tuple  # per level l >= 2: (H_l W_l,) int32 row-major index of each flat
    #                   quadtree-major cell (the inverse of to_quad)
    levels: int = field(metadata=dict(static=True))
    roots: tuple = field(metadata=dict(static=True))  # (Ry, Rx) root squares
    n: int = field(metadata=dict(static=True))
    n_ranks: tuple = field(metadata=dict(static=True))  # per level l >= 2: ranks are < n_ranks
    weight_unit: int = field(metadata=dict(static=True))
    dtype: str = field(metadata=dict(static=True))  # of ids, counts and keys: int16 when they fit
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


# --- host side: tables -------------------------------------------------------------------


def quad_order(grid: np.ndarray, levels: int, level: int, roots: tuple) -> np.ndarray:
    """A row-major (H_l, W_l) grid of level ``level`` in quadtree-major layout (see above)."""
    k = levels + 1 - level
    ry, rx = roots[1], roots[0]
    g = grid.reshape((ry,) + (2,) * k + (rx,) + (2,) * k)
    # axis 1 + m holds bit k-1-m of j; axis k + 2 + m holds bit k-1-m of i
    axes = []
    for t in range(k):  # t = 0 is the finest bit: the child index at this level
        axes += [k - t, 2 * k + 1 - t]
    g = g.transpose(axes + [0, k + 1])
    return g.reshape((4,) * k + (ry, rx) + grid.shape[2:])


def _slot_offsets(depth: int) -> tuple[np.ndarray, np.ndarray]:
    """(di, dj) of every slot (c_0, ..., c_depth-1) of a block, in cells of the slot's level."""
    if depth == 0:
        return np.zeros(()), np.zeros(())
    c = np.indices((4,) * depth)
    di = sum((c[t] & 1) << t for t in range(depth))
    dj = sum((c[t] >> 1) << t for t in range(depth))
    return di, dj


def _rank_tables(level: int):
    """Integer distance ranks of every slot of a block to its own centre and to its 8 neighbours."""
    half = 2 ** (level - 1)  # the block's centre, in half leaf sides from its corner
    step = 2**level  # one block side
    dests = [(half, half)] + [(half - di * step, half - dj * step) for di, dj in NEIGHBOUR_OFFSETS]
    d2 = {}
    for lv in range(1, level + 1):
        di, dj = _slot_offsets(level - lv)
        x, y = (2 * di + 1) * 2 ** (lv - 1), (2 * dj + 1) * 2 ** (lv - 1)
        d2[lv] = np.stack([(x - cx) ** 2 + (y - cy) ** 2 for cx, cy in dests])[..., None]
    values = np.unique(np.concatenate([v.ravel() for v in d2.values()]))
    ranks = {lv: np.searchsorted(values, v).astype(np.int32) for lv, v in d2.items()}
    return ranks, len(values)


def build_tables(packing: Packing) -> Tables:
    """The engine's static arrays for ``packing`` (host, numpy)."""
    levels, n, roots = packing.levels, packing.n_leaves, packing.roots
    quad = lambda grid, level: quad_order(grid, levels, level, roots)  # noqa: E731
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

    to_quad, address, from_quad = [], [], []
    for level in range(1, levels + 1):
        rows, cols = packing.grid_shape(level)
        q = quad(np.arange(rows * cols).reshape(rows, cols), level)
        inverse = np.empty(rows * cols, dtype=np.int64)
        inverse[q.ravel()] = np.arange(rows * cols)
        to_quad.append(inverse)
        if level >= 2:
            address.append(np.stack(np.unravel_index(inverse, q.shape), axis=1).astype(np.int32))
            from_quad.append(q.ravel().astype(np.int32))

    lend_rank, self_rank, n_ranks = [], [], []
    for level in range(2, levels + 1):
        ranks, count = _rank_tables(level)
        lend_rank.append(tuple(ranks[lv][1:] for lv in range(1, level + 1)))
        self_rank.append(tuple(ranks[lv][0] for lv in range(1, level + 1)))
        n_ranks.append(count)

    # 16-bit ids, counts and keys halve the memory the engine streams through, when they fit.
    dtype = np.int16 if max(n, 2 * max(n_ranks, default=0)) < _big(np.int16) else np.int32
    lend_rank = [tuple(jnp.asarray(r.astype(dtype)) for r in level) for level in lend_rank]
    self_rank = [tuple(jnp.asarray(r.astype(dtype)) for r in level) for level in self_rank]
    leaf_rm = ij[:, 1] * leaf_index.shape[1] + ij[:, 0]
    return Tables(
        exists=tuple(jnp.asarray(quad(e, lv)) for lv, e in enumerate(exists, start=1)),
        leaf_id=jnp.asarray(quad(leaf_index.astype(dtype), 1)),
        leaf_pos=jnp.asarray(to_quad[0][leaf_rm].astype(np.int32)),
        weight=jnp.asarray(quad(weight, 1)),
        self_rank=tuple(self_rank),
        lend_rank=tuple(lend_rank),
        to_quad=tuple(jnp.asarray(t.astype(np.int32)) for t in to_quad),
        address=tuple(jnp.asarray(a) for a in address),
        from_quad=tuple(jnp.asarray(q) for q in from_quad),
        levels=levels,
        roots=(roots[1], roots[0]),
        n=n,
        n_ranks=tuple(n_ranks),
        weight_unit=unit,
        total_weight=int(w.sum()),
        dtype=np.dtype(dtype).name,
    )


# --- quadtree helpers --------------------------------------------------------------------


def _block(x: jax.Array, depth: int, reduce) -> jax.Array:
    """Reduce each cell's block ``depth`` levels down (quadtree-major: the leading axes)."""
    return reduce(x, axis=tuple(range(depth))) if depth else x


def _spread(x: jax.Array, depth: int) -> jax.Array:
    """Repeat each cell's value over its block ``depth`` levels down."""
    return jnp.broadcast_to(x, (4,) * depth + x.shape) if depth else x


def _fold(grids: list, depths: list, reduce, combine) -> jax.Array:
    """Reduce blocks of several levels (``depths[k]`` levels down each) onto one level."""
    out = _block(grids[0], depths[0], reduce)
    for g, d in zip(grids[1:], depths[1:]):
        out = combine(out, _block(g, d, reduce))
    return out


def _cover_minima(occupant: list, exists: list, top: int) -> list:
    """For levels 1..top: per cell, the least cover count over its deployed leaves (the sentinel if none).

    Cover counts come from the UAVs on levels 1..top; nothing sits higher while level ``top``
    is being processed.
    """
    dtype = occupant[0].dtype
    count = (occupant[top - 1] >= 0).astype(dtype)
    for lv in range(top - 1, 0, -1):
        count = (occupant[lv - 1] >= 0).astype(dtype) + _spread(count, 1)
    minima = [jnp.where(exists[0], count, _big(dtype))]
    for _ in range(2, top + 1):
        minima.append(_block(minima[-1], 1, jnp.min))
    return minima


def _choose(occupant: list, minima: list, ranks: list, n_ranks: int, depths: list,
            n: int) -> jax.Array:
    """Rule C over blocks: per block, the id of the free-first, nearest, lowest-id UAV.

    ``occupant[k]``, ``minima[k]`` and ``ranks[k]`` (broadcastable) are arrays of one level each,
    ``depths[k]`` levels below the blocks' level; ``n`` bounds the ids. A UAV is free when every
    leaf under it is covered twice. Blocks with nobody inside get a sentinel above every id.
    """
    if 2 * n_ranks * n < _big(np.int32):
        # (free first, distance rank, id) fits one int32 key: a single reduction decides.
        big = _big(np.int32)
        keys = [
            jnp.where(occ >= 0,
                      (jnp.where(m >= 2, 0, n_ranks) + r).astype(jnp.int32) * n + occ, big)
            for occ, m, r in zip(occupant, minima, ranks)
        ]
        best = _fold(keys, depths, jnp.min, jnp.minimum)
        return jnp.where(best < big, best % n, big).astype(occupant[0].dtype)
    big = _big(occupant[0].dtype)
    keys = [
        jnp.where(occ >= 0, jnp.where(m >= 2, 0, n_ranks) + r, big)
        for occ, m, r in zip(occupant, minima, ranks)
    ]
    best = _fold(keys, depths, jnp.min, jnp.minimum)
    ids = [jnp.where(k == _spread(best, d), occ, big) for k, occ, d in zip(keys, occupant, depths)]
    return _fold(ids, depths, jnp.min, jnp.minimum)


def _row_major(x: jax.Array, to_quad: jax.Array) -> jax.Array:
    """A quadtree-major level array as a flat row-major vector (the SPEC's cell order)."""
    return x.ravel()[to_quad]


# --- the rules ---------------------------------------------------------------------------


def _promote(tables: Tables, occupant: list, level: int):
    """Step A at ``level``: every uncovered cell with UAVs inside takes one of them (rule C).

    Returns the new state, the id promoted over each cell (-1), the orphans left for step B
    and the number of UAVs inside every cell.
    """
    below = occupant[: level - 1]
    minima = _cover_minima(below, tables.exists, level - 1)
    covered = _block(minima[-1], 1, jnp.min) >= 1  # nothing sits on `level` yet
    depths = [level - lv for lv in range(1, level)]
    inside = _fold([(o >= 0).astype(o.dtype) for o in below], depths, jnp.sum, jnp.add)
    need = ~covered & (inside > 0)
    # Rank tables are per slot of a block; the same for every block, so they broadcast.
    ranks = [
        r.reshape(r.shape[:-1] + (1,) * (o.ndim - d))
        for r, o, d in zip(tables.self_rank[level - 2], below, depths)
    ]
    chosen = _choose(below, minima, ranks, tables.n_ranks[level - 2], depths, tables.n)
    chosen = jnp.where(need, chosen, -1)
    moved = [jnp.where((o >= 0) & (o == _spread(chosen, d)), -1, o) for o, d in zip(below, depths)]
    occupant = moved + [chosen] + occupant[level:]
    # A promotion stays inside its cell, so the counts hold after step A, and the cells left
    # uncovered are exactly those with nobody inside: the orphans of step B.
    orphan = tables.exists[level - 1] & ~covered & (inside == 0)
    return occupant, chosen, orphan, inside


def _lend(tables: Tables, occupant: list, level: int, orphan: jax.Array, inside: jax.Array,
          record: bool):
    """Step B at ``level``: orphans in cell order borrow from the nearest neighbour with >= 2 UAVs.

    With ``record``, returns who was lent to each orphan, by whom, and who replaced the
    lender (flat row-major arrays); without, only the numbers of lends and lender-promotes,
    which keeps the loop's state small.
    """
    # Orphans and counts stay in quadtree-major order: the loop finds the next orphan in cell
    # order through each cell's row-major index (a table). Reordering them to row-major first
    # costs a gather per call, and filtering out the orphans with no possible lender a pass
    # over the neighbours; both cost more than the loop steps they save (measured on UH).
    cells = orphan.size
    orphan, inside = orphan.ravel(), inside.ravel()
    dtype = occupant[0].dtype
    none = jnp.full((cells,), -1, dtype)
    if record:
        records = (none, jnp.full((cells,), -1, jnp.int32), none)
    else:
        records = (jnp.int32(0), jnp.int32(0), jnp.int32(0))
    first = jnp.where(orphan, tables.from_quad[level - 2], cells).min()
    carry = (occupant[:level], inside, orphan, first) + records
    grids, _, _, _, lent, lender, second = _lend_loop(level, record)(tables, carry)
    return list(grids) + occupant[level:], lent, lender, second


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
            cond, body = _lend_step(tables, level, record)
            out = jax.lax.while_loop(lambda c: jax.vmap(cond)(c).any(), jax.vmap(body), carry)
        return out, jax.tree.map(lambda _: True, out)

    return batchable


def _lend_step(tables: Tables, level: int, record: bool):
    """``(cond, body)`` of the lending loop; the carry is (grids of levels 1..``level``,
    flat quadtree-major ``inside`` and ``orphan``, the row-major index of the next cell to
    visit, then the records or counts)."""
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
    n_ranks = tables.n_ranks[level - 2]
    lend_rank = tables.lend_rank[level - 2]
    self_rank = list(tables.self_rank[level - 2])
    dtype = tables.leaf_id.dtype

    def body(carry):
        grids, inside, orphan, s, lent, lender, second = carry
        active = s < cells  # s: this orphan's row-major index
        s = jnp.minimum(s, cells - 1)
        sj, si = s // cols, s % cols
        ni, nj = si + offsets[:, 0], sj + offsets[:, 1]
        ok = (ni >= 0) & (ni < cols) & (nj >= 0) & (nj < rows)
        ok &= inside[to_quad[jnp.clip(nj, 0, rows - 1) * cols + jnp.clip(ni, 0, cols - 1)]] >= 2
        # The lender's direction as a plain minimum (XLA's CPU argmax, a reduction over
        # value-index pairs, costs more).
        k = jnp.where(ok, jnp.arange(len(NEIGHBOUR_OFFSETS)), len(NEIGHBOUR_OFFSETS)).min()
        has = active & (k < len(NEIGHBOUR_OFFSETS))
        k = jnp.minimum(k, len(NEIGHBOUR_OFFSETS) - 1)
        lf = nj[k] * cols + ni[k]
        a = tuple(address[lf])
        starts = [(0,) * d + a for d in depths]
        sizes = [(4,) * d + tail for d in depths]
        local = [(4,) * d + (1,) for d in depths]
        blocks = [jax.lax.dynamic_slice(g, st, sz).reshape(sh)
                  for g, st, sz, sh in zip(grids, starts, sizes, local)]
        present = [jax.lax.dynamic_slice(e, st, sz).reshape(sh)
                   for e, st, sz, sh in zip(tables.exists, starts, sizes, local)]

        # x1: rule C with the orphan as destination. Inside the lender's block nothing covers
        # from above (levels > `level` are empty).
        ranks = [r[k] for r in lend_rank]
        x1 = _choose(blocks, _cover_minima(blocks, present, level), ranks, n_ranks, depths,
                     tables.n)[0]
        x1 = jnp.where(has, x1, -1)
        blocks = [jnp.where((blk >= 0) & (blk == x1), -1, blk) for blk in blocks]
        # x2: if the lender is no longer covered, rule C with the lender as destination.
        minima = _cover_minima(blocks, present, level)
        need2 = has & (minima[-1][0] < 1)
        x2 = _choose(blocks, minima, self_rank, n_ranks, depths, tables.n)[0]
        x2 = jnp.where(need2, x2, -1)
        blocks = [jnp.where((blk >= 0) & (blk == x2), -1, blk) for blk in blocks]
        blocks[-1] = jnp.where(need2, x2, blocks[-1])

        grids = [jax.lax.dynamic_update_slice(g, blk.reshape(sz), st)
                 for g, blk, sz, st in zip(grids, blocks, sizes, starts)]
        # The orphan's cell by its quadtree address: a flat index would reshape the grid,
        # which makes XLA copy it between layouts every step.
        o = tuple(address[s])
        grids[-1] = grids[-1].at[o].set(jnp.where(has, x1, grids[-1][o]))
        inside = inside.at[to_quad[lf]].add(-has.astype(dtype))
        inside = inside.at[to_quad[s]].set(jnp.where(has, 1, inside[to_quad[s]]))
        if record:
            lent = lent.at[s].set(jnp.where(has, x1, lent[s]))
            lender = lender.at[s].set(jnp.where(has, lf, lender[s]))
            second = second.at[s].set(jnp.where(need2, x2, second[s]))
        else:
            lent, second = lent + has, second + need2
        # The next orphan, found here rather than in the loop's test (one reduction a step).
        after = jnp.where(orphan & (index > s), index, cells).min()
        return grids, inside, orphan, jnp.where(active, after, cells), lent, lender, second

    def cond(carry):
        return carry[3] < cells

    return cond, body


#: Level-1 grids from this many positions on run one trial at a time under vmap, on CPU.
MAPPED_GRID_MIN = 4096
#: Trials side by side in each mapped step: one per core of the 2-core target.
MAPPED_LANES = 2


def recover(tables: Tables, failed: jax.Array, trace: bool = True) -> tuple[Outcome, Trace | None]:
    """Apply SPEC 3 to one scenario; ``failed`` is a bool mask over UAV ids, shape (n,).

    ``trace=False`` (the Monte Carlo) skips the per-move records and returns no Trace.
    """
    if trace:
        return _recover(tables, failed, True)
    return _untraced(tables, failed), None


@jax.custom_batching.custom_vmap
def _untraced(tables: Tables, failed: jax.Array) -> Outcome:
    return _recover(tables, failed, False)[0]


@_untraced.def_vmap
def _untraced_vmap(axis_size: int, in_batched, tables: Tables, failed: jax.Array):
    """Vmap of :func:`_untraced`: dense over the batch, or one trial at a time for big grids.

    A vmapped lending loop runs as long as the busiest trial of the batch and turns its block
    slices into gathers and scatters over every trial's grids; on a big grid that streams the
    whole batch's state through memory per loan. Mapped, each trial loops only over its own
    orphans and its state stays in cache. ``MAPPED_LANES`` trials go side by side per step,
    taken ``axis_size / lanes`` apart, so a trial axis sharded over devices stays sharded (every
    device runs its own lanes) instead of being gathered onto each device.
    """
    tables_batched, failed_batched = in_batched
    lanes = math.gcd(axis_size, MAPPED_LANES)
    if any(jax.tree.leaves(tables_batched)) or not failed_batched:
        axes = (jax.tree.map(lambda b: 0 if b else None, tables_batched), 0 if failed_batched else None)
        out = jax.vmap(lambda t, f: _recover(t, f, False)[0], in_axes=axes)(tables, failed)
    elif jax.default_backend() != "cpu" or tables.exists[0].size < MAPPED_GRID_MIN:
        out = _recover_batch(tables, failed)
    else:
        steps = failed.reshape((lanes, axis_size // lanes) + failed.shape[1:]).swapaxes(0, 1)
        out = jax.lax.map(functools.partial(_recover_batch, tables), steps)
        out = jax.tree.map(lambda x: x.swapaxes(0, 1).reshape((axis_size,) + x.shape[2:]), out)
    return out, jax.tree.map(lambda _: True, out)


def _recover(tables: Tables, failed: jax.Array, trace: bool) -> tuple[Outcome, Trace | None]:
    """:func:`recover` itself."""
    occupant = _start(tables, failed)
    records = []
    for level in range(2, tables.levels + 1):
        occupant, record = _level(tables, occupant, level, trace)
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


def _recover_batch(tables: Tables, failed: jax.Array) -> Outcome:
    """:func:`_recover` untraced over a batch ``failed`` (B, n), a level at a time.

    Once every deployed leaf of every trial in the batch is covered, the levels above have
    nothing to do (no cell needs a promotion, none is an orphan), so the batch skips them: at
    the paper's 19 losses no trial goes above level 2.

    The leaf levels go through the levels' conditionals with the grids, computed again by
    each level that runs: computed once after them instead, XLA recomputes them inside every
    fused use (the outcome has six).
    """
    leaf_levels = jax.vmap(functools.partial(_leaf_levels, tables))

    def from_level(level, state):
        """Levels ``level..L`` of ``state`` (grids, moves[, leaf levels]), each run only if a
        leaf is still uncovered: a level that has nothing to do leaves the state as it is,
        so the levels above it have nothing to do either."""
        if level > tables.levels:
            return state if len(state) == 3 else state + (leaf_levels(state[0]),)

        def run(state):
            grids, moves = state[:2]
            grids, counts = jax.vmap(lambda g: _level(tables, g, level, False))(grids)
            return from_level(level + 1, (grids, moves + jnp.stack(counts, axis=-1),
                                          leaf_levels(grids)))

        if level == 2:
            # Before recovery a leaf is uncovered exactly where its UAV failed. The starting
            # grids then have one use, this conditional, and are built once.
            pending = failed.any()
            skip = lambda state: state + (leaf_levels(state[0]),)  # noqa: E731
        else:
            pending = jax.vmap(functools.partial(_uncovered, tables, level))(state[0]).any()
            skip = lambda state: state  # noqa: E731
        return jax.lax.cond(pending, run, skip, state)

    state = (jax.vmap(functools.partial(_start, tables))(failed),
             jnp.zeros((failed.shape[0], 3), jnp.int32))
    return jax.vmap(functools.partial(_finish, tables))(failed, *from_level(2, state))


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


def _level(tables: Tables, occupant: list, level: int, trace: bool):
    """Steps A and B at ``level``: the new grids and what they did (records with ``trace``,
    else the numbers of promotes, lends and lender-promotes)."""
    occupant, chosen, orphan, inside = _promote(tables, occupant, level)
    occupant, x1, lender_cell, x2 = _lend(tables, occupant, level, orphan, inside, trace)
    if trace:
        return occupant, (chosen, x1, lender_cell, x2)
    return occupant, ((chosen >= 0).sum(dtype=jnp.int32), x1, x2)


def _leaf_levels(tables: Tables, occupant: list) -> jax.Array:
    """Level-1 array: the lowest level covering each deployed leaf, 0 if none (int32)."""
    L = tables.levels
    leaf_level = jnp.where(occupant[L - 1] >= 0, L, 0)
    for lv in range(L - 1, 0, -1):
        leaf_level = jnp.where(occupant[lv - 1] >= 0, lv, _spread(leaf_level, 1))
    return jnp.where(tables.exists[0], leaf_level, 0).astype(jnp.int32)


def _finish(tables: Tables, failed: jax.Array, occupant: list, moves: jax.Array,
            leaf_level: jax.Array | None = None) -> Outcome:
    """The outcome of the final grids (whose :func:`_leaf_levels` may come computed)."""
    L = tables.levels
    if leaf_level is None:
        leaf_level = _leaf_levels(tables, occupant)
    covered = leaf_level > 0
    quality = jnp.where(covered, jnp.left_shift(1, jnp.maximum(L - leaf_level, 0)), 0)
    counts = jnp.stack([(o >= 0).sum() for o in occupant]).astype(jnp.int32)
    used = jnp.where(counts > 0, jnp.arange(1, L + 1), 0).max()
    return Outcome(
        success=~(tables.exists[0] & ~covered).any(),
        n_failed=failed.sum().astype(jnp.int32),
        levels=counts,
        top_level=jnp.maximum(used, 1).astype(jnp.int32),
        moves=moves.astype(jnp.int32),
        covered_weight=(tables.weight * covered).sum(),
        quality_weight=(tables.weight * quality).sum(),
        leaf_level=leaf_level,
        occupant=tuple(occupant[1:]),
    )
