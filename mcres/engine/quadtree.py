"""Block reductions over quadtree-major level arrays, and rule C as one of them.

A level-``l`` array's leading axes are the child positions of its cells' blocks (see
:mod:`mcres.engine.tables`): reducing a block ``d`` levels down is a reduction over the first
``d`` axes, and spreading a value over it a broadcast along new leading axes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .tables import _big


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
