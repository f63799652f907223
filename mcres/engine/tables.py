"""The engine's static arrays of one packing, built once on the host (numpy).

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

Leaf weights enter as integers (``weight_unit`` per leaf side squared), so coverage and QoC are
exact integer sums: results do not depend on how trials are batched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from ..geometry.packing import NEIGHBOUR_OFFSETS, Packing
from ..util.arrays import device_array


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
    lend_rank = [tuple(device_array(r.astype(dtype)) for r in level) for level in lend_rank]
    self_rank = [tuple(device_array(r.astype(dtype)) for r in level) for level in self_rank]
    leaf_rm = ij[:, 1] * leaf_index.shape[1] + ij[:, 0]
    return Tables(
        exists=tuple(device_array(quad(e, lv)) for lv, e in enumerate(exists, start=1)),
        leaf_id=device_array(quad(leaf_index.astype(dtype), 1)),
        leaf_pos=device_array(to_quad[0][leaf_rm].astype(np.int32)),
        weight=device_array(quad(weight, 1)),
        self_rank=tuple(self_rank),
        lend_rank=tuple(lend_rank),
        to_quad=tuple(device_array(t.astype(np.int32)) for t in to_quad),
        address=tuple(device_array(a) for a in address),
        from_quad=tuple(device_array(q) for q in from_quad),
        levels=levels,
        roots=(roots[1], roots[0]),
        n=n,
        n_ranks=tuple(n_ranks),
        weight_unit=unit,
        total_weight=int(w.sum()),
        dtype=np.dtype(dtype).name,
    )
