"""SPEC 10's ``selection: arrival`` in the engine: rule C's distance rank behind an arrival rank.

Under ``nearest`` a candidate's key is its slot's distance rank, the same for every block (the
rank tables of :mod:`mcres.engine.tables`). Under ``arrival`` it comes first from the
candidate's own leaf: the arrival key of the offset from its leaf's centre to the
destination's centre at the trial's failure phase (:mod:`mcres.transits.selection`), then the
distance rank, then the id. The keys enter as ranks among every value the tables hold, so
``arrival rank * distance ranks + distance rank`` is one dense integer rank and rule C's
block minimum (:func:`mcres.engine.quadtree._choose`) decides in one pass, as it does for
``nearest``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from ..util.arrays import device_array
from .quadtree import _choose, _spread
from .tables import Tables


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Selection:
    """The arrival ranks of one packing and motion (index ``l - 2`` is level ``l``)."""

    rank: tuple  # per level: (rows, W_l + 1, W_l + 1) int32 arrival rank of the offset
    #              (dx, dy) = destination centre - leaf centre (half leaf sides, odd) at
    #              [row, (dx + W_l) // 2, (dy + W_l) // 2]; a row per failure-phase index
    leaf_x: jax.Array  # (n,) int32 leaf centres, half leaf sides
    leaf_y: jax.Array
    centre_x: tuple  # per level: quadtree-major int32 cell centres, half leaf sides
    centre_y: tuple
    width: tuple = field(metadata=dict(static=True))  # W_l
    n_arrival: int = field(metadata=dict(static=True))  # ranks are < n_arrival


def build_selection(packing, tables: Tables, keys: list) -> Selection:
    """The engine's :class:`Selection` from the host's arrival keys (numpy, one array per
    level ``l >= 2`` as :func:`mcres.transits.selection.selection_keys` makes them)."""
    from .tables import quad_order

    values = np.unique(np.concatenate([k.ravel() for k in keys])) if keys else np.zeros(1)
    rank = tuple(device_array(np.searchsorted(values, k).astype(np.int32)) for k in keys)
    centre_x, centre_y = [], []
    for level in range(2, packing.levels + 1):
        rows, cols = packing.grid_shape(level)
        j, i = np.indices((rows, cols))
        scale = 2 ** (level - 1)
        for out, v in ((centre_x, i), (centre_y, j)):
            out.append(device_array(quad_order((2 * v + 1) * scale, packing.levels, level,
                                               packing.roots).astype(np.int32)))
    leaves = packing.cells[0]
    return Selection(rank, device_array((2 * leaves[:, 0] + 1).astype(np.int32)),
                     device_array((2 * leaves[:, 1] + 1).astype(np.int32)), tuple(centre_x),
                     tuple(centre_y), tuple((k.shape[1] - 1) for k in keys), len(values))


def _arrival_rank(sel: Selection, level: int, row, uav, dest_x, dest_y) -> jax.Array:
    """The arrival rank of the UAVs ``uav`` (any shape, -1 none: rank 0) to destinations
    with centres ``dest_x``, ``dest_y`` (broadcastable), at failure-phase index ``row``."""
    W = sel.width[level - 2]
    u = jnp.maximum(uav, 0).astype(jnp.int32)
    ix = jnp.clip((dest_x - sel.leaf_x[u] + W) // 2, 0, W)
    iy = jnp.clip((dest_y - sel.leaf_y[u] + W) // 2, 0, W)
    return jnp.where(uav >= 0, sel.rank[level - 2][row, ix, iy], 0)


def choose_arrival(tables: Tables, choice, level: int, occupant: list, minima: list,
                   ranks: list, depths: list, dest_x, dest_y) -> jax.Array:
    """Rule C under ``arrival`` over blocks (as :func:`mcres.engine.quadtree._choose`):
    ``choice`` is ``(selection, row)``; ``ranks`` the slots' distance ranks; the destinations'
    centres ``dest_x``, ``dest_y`` broadcast against the blocks' level (``depths`` below)."""
    sel, row = choice
    n_ranks = tables.n_ranks[level - 2]
    keys = []
    for occ, r, d in zip(occupant, ranks, depths):
        # Centre grids spread over the blocks below them; a lender's scalars broadcast.
        spread = lambda c, d=d: _spread(c, d) if jnp.ndim(c) else c  # noqa: E731
        arrival = _arrival_rank(sel, level, row, occ, spread(dest_x), spread(dest_y))
        keys.append(arrival * n_ranks + r.astype(jnp.int32))
    # int32 ids: the combined ranks outgrow a 16-bit key (the sentinel follows the dtype).
    grids = [o.astype(jnp.int32) for o in occupant]
    chosen = _choose(grids, minima, keys, sel.n_arrival * n_ranks, depths, tables.n)
    return chosen.astype(occupant[0].dtype)
