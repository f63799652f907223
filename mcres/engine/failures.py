"""Failure models (SPEC 4): pure JAX functions ``(key, tables, params) -> failed mask``.

``params`` holds the model's numbers as traced scalars, so a sweep over them reuses one
compiled program; only the model itself and the cluster model's largest centre count are
static.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
import shapely
from jax.extend.random import threefry_2x32

from ..config import KOfN
from ..geometry.packing import Packing
from ..util.arrays import device_array


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class FailureTables:
    """What the failure models need to know about the fleet and the area."""

    centers: jax.Array  # (n, 2) float32 loiter centres relative to the grid origin, metres
    triangles: jax.Array  # (T, 3, 2) float32 triangulation of the area, same frame
    cumulative_area: jax.Array  # (T,) float32 running sum of triangle areas, last = 1
    n: int = field(metadata=dict(static=True))


def build_failure_tables(packing: Packing) -> FailureTables:
    """Leaf centres and an area triangulation (for sampling cluster centres by area)."""
    pieces = shapely.get_parts(shapely.constrained_delaunay_triangles(packing.area))
    triangles = np.array([np.asarray(t.exterior.coords)[:3] for t in pieces]) - packing.origin
    areas = shapely.area(pieces)
    return FailureTables(
        centers=device_array((packing.centers(1) - packing.origin).astype(np.float32)),
        triangles=device_array(triangles.astype(np.float32)),
        cumulative_area=device_array((np.cumsum(areas) / areas.sum()).astype(np.float32)),
        n=packing.n_leaves,
    )


#: Fleets up to this size keep Floyd's picks as a bitset (dense word operations, no scatter).
BITSET_MAX_N = 4096


def _words(key: jax.Array, first: jax.Array, size: int) -> jax.Array:
    """Floyd's random words for steps ``first .. first+size-1``: word ``j`` hashes counter (0, j).

    The word is the XOR of the threefry pair for counter (0, j), which is what
    ``jax.random.bits(key, (n,))[j]`` returns, but only the words Floyd uses are hashed:
    k of them instead of n.
    """
    counts = first.astype(jnp.uint32) + jnp.arange(size, dtype=jnp.uint32)
    pair = threefry_2x32(jax.random.key_data(key), jnp.concatenate([jnp.zeros_like(counts), counts]))
    return pair[:size] ^ pair[size:]


def _floyd(key: jax.Array, n: int, k: jax.Array, size: int, put, picks):
    """Floyd's steps ``j = n-k .. n-1``; ``put(picks, t, j, valid)`` adds ``t``, or ``j`` if ``t`` is in.

    The words come ``size`` at a time; steps past ``n`` in the last block are not ``valid``.
    """
    def block(b, picks):
        first = n - k + b * size
        words = _words(key, first, size)

        def step(i, picks):
            j = first + i
            t = (words[i] % (j + 1).astype(jnp.uint32)).astype(jnp.int32)
            return put(picks, t, j, j < n)

        return jax.lax.fori_loop(0, size, step, picks)

    return jax.lax.fori_loop(0, (k + size - 1) // size, block, picks)


def k_of_n(key: jax.Array, tables: FailureTables, params: dict,
           bitset_max_n: int = BITSET_MAX_N) -> jax.Array:
    """Exactly ``k`` distinct UAVs, uniformly over the k-subsets (Floyd's algorithm).

    Floyd's k steps replace a sort of all n UAVs, which dominated the trial cost. Step ``j``
    draws ``t`` in ``0..j`` as a 32-bit random word modulo ``j + 1``: the bias is below
    ``n / 2^32`` (under 4e-8 for n = 153). Small fleets hold the picks in 32-bit words,
    which makes a step a few dense operations instead of a gather and a scatter; the draws,
    and so the failed sets, are the same either way.
    """
    n, k = tables.n, params["k"]
    if n > bitset_max_n:
        def put(failed, t, j, valid):
            # An invalid step writes out of bounds, which "drop" ignores: no copy of the mask.
            u = jnp.where(valid, jnp.where(failed[t], j, t), n)
            return failed.at[u].set(True, mode="drop")

        # A scatter step is cheap: long blocks amortise the hash call.
        return _floyd(key, n, k, 128, put, jnp.zeros(n, bool))

    slots = jnp.arange(-(-n // 32))

    def bit(bits, u):
        return (jnp.where(slots == u >> 5, bits, 0).sum() >> (u & 31)) & 1

    def put(bits, t, j, valid):
        u = jnp.where(bit(bits, t) == 1, j, t)
        one = jnp.uint32(1) << (u & 31).astype(jnp.uint32)
        return bits | jnp.where(valid & (slots == u >> 5), one, 0)

    # A wasted bitset step costs as much as a used one: short blocks.
    bits = _floyd(key, n, k, 8, put, jnp.zeros(slots.shape, jnp.uint32))
    ids = jnp.arange(n)
    return ((bits[ids >> 5] >> (ids & 31).astype(jnp.uint32)) & 1).astype(bool)


def iid(key: jax.Array, tables: FailureTables, params: dict) -> jax.Array:
    """Every UAV fails on its own with probability ``p``."""
    return jax.random.uniform(key, (tables.n,)) < params["p"]


def cluster_points(key: jax.Array, tables: FailureTables, size: int) -> jax.Array:
    """``size`` points uniform over the area (by area): a triangle by area, then a point in it."""
    pick, inside = jax.random.split(key)
    which = jnp.searchsorted(tables.cumulative_area, jax.random.uniform(pick, (size,)))
    tri = tables.triangles[jnp.minimum(which, tables.triangles.shape[0] - 1)]
    u, v = jax.random.uniform(inside, (2, size, 1))
    flip = u + v > 1  # reflect into the triangle instead of rejecting
    u, v = jnp.where(flip, 1 - u, u), jnp.where(flip, 1 - v, v)
    return tri[:, 0] + u * (tri[:, 1] - tri[:, 0]) + v * (tri[:, 2] - tri[:, 0])


def cluster(key: jax.Array, tables: FailureTables, params: dict, max_count: int) -> jax.Array:
    """Blasts: ``count`` centres over the area; UAVs within ``radius`` fail with ``p_inside``."""
    where, fate = jax.random.split(key)
    centres = cluster_points(where, tables, max_count)
    d2 = ((tables.centers[:, None, :] - centres[None, :, :]) ** 2).sum(-1)
    live = jnp.arange(max_count) < params["count"]
    hit = ((d2 <= params["radius"] ** 2) & live).any(axis=1)
    return hit & (jax.random.uniform(fate, (tables.n,)) < params["p_inside"])


def sampler(points: list, n: int) -> tuple[Callable, list[dict]]:
    """The failure function for a list of settings of one model, and each setting's params."""
    model = points[0].model
    if model in ("k_of_n", "fraction"):
        ks = [p.k if isinstance(p, KOfN) else round(p.f * n) for p in points]
        return k_of_n, [{"k": jnp.int32(k)} for k in ks]
    if model == "iid":
        return iid, [{"p": jnp.float32(p.p)} for p in points]
    max_count = max(int(p.count) for p in points)
    params = [
        {"count": jnp.int32(p.count), "radius": jnp.float32(p.radius), "p_inside": jnp.float32(p.p_inside)}
        for p in points
    ]
    return ClusterModel(max_count), params


@dataclass(frozen=True)
class ClusterModel:
    """:func:`cluster` with its static centre capacity; hashable, so jit caches it by value."""

    max_count: int

    def __call__(self, key: jax.Array, tables: FailureTables, params: dict) -> jax.Array:
        return cluster(key, tables, params, self.max_count)


#: ``fold_in`` salt of a trial's random failure phase (the failures use the trial key itself).
PHASE_SALT = 0x7068


def failure_phase_index(key: jax.Array, phase_grid: int) -> jax.Array:
    """Level 1's phase at the failures of the trial with key ``key``, as an index on the
    ``phase_grid`` values (SPEC 6: uniform among them, from the trial's own stream)."""
    return jax.random.randint(jax.random.fold_in(key, PHASE_SALT), (), 0, phase_grid)
