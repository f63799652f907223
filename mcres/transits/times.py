"""A trial's recovery time and distance from its movers' classes, in the engine (SPEC 6).

Per level: the maximum of the movers' arrival rows, the phase reference that minimises it,
and the movers' times there; all gathers from :class:`~mcres.transits.classes.ClassTables`.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..engine.indexing import take
from .classes import decode, distinct_first


class Times(NamedTuple):
    recovery_ms: jax.Array  # (trials,) int32 latest arrival, milliseconds
    distance_dm: jax.Array  # (trials,) int32 distance flown by all movers, decimetres
    missing: jax.Array  # (trials,) bool: a class without a table (tabulate and redo)


# The chunk program returns Times: a program saved by mcres.util.programs names it so.
jax.export.register_namedtuple_serialization(Times, serialized_name="mcres.transits.times.Times")


def trial_times(pool, index, lookup, distinct: tuple, multiplicity: tuple, counts: tuple,
                row_base, *, phase_grid: int, random_phase: bool, speed: float) -> Times:
    """One trial's recovery time and distance from its movers' class codes.

    ``distinct[k]``: level ``k + 2``'s distinct codes first, of which the first ``counts[k]``
    are read (the most any trial of the chunk has: a loop bound, not a shape, so nothing is
    compiled again); ``multiplicity[k]``: how many movers share each; ``row_base``: the
    failure phase's index on the grid (random phase) or 0.
    """
    N = phase_grid

    # Every index here is clipped, a loop counter or a floor modulo: never negative
    # (mcres.engine.indexing), and a truncating division of a coordinate clips as a floor one.
    def locate(code):
        level, q, cx, cy = decode(jnp.maximum(code, 0))
        half = lambda c: jax.lax.div(c - 1, jnp.int32(2))  # noqa: E731
        c = take(lookup, (jnp.clip(level - 2, 0, lookup.shape[0] - 1),
                          jnp.clip(half(cx), 0, lookup.shape[1] - 1),
                          jnp.clip(half(cy), 0, lookup.shape[2] - 1)))
        shift = q * (N // 4)
        row = (row_base - shift) % N if random_phase else q
        # A class or row past the end of a view of the tables reads as missing.
        known = (c >= 0) & (c < index.shape[0])
        k = jnp.where(known, take(index, (jnp.clip(c, 0, index.shape[0] - 1), row)), -1)
        return jnp.where(k < pool.shape[0], k, -1), shift

    def worse(s, carry):
        worst, missing, dist = carry
        code = take(dist, s)
        k, shift = locate(code)
        # The pool holds each row twice along psi, so a quarter-turned row is one slice.
        values = jax.lax.dynamic_slice(pool, (jnp.maximum(k, 0), N - shift), (1, N),
                                       allow_negative_indices=False).reshape(N)
        return (jnp.maximum(worst, jnp.where(code >= 0, values, 0)),
                missing | ((code >= 0) & (k < 0)), dist)

    def level(dist, many, count):
        worst, missing, _ = jax.lax.fori_loop(0, count, worse,
                                              (jnp.zeros(N, jnp.float32), jnp.bool_(False), dist))
        # The first of the smallest latest arrivals, as two plain minima: XLA's CPU argmin is
        # a reduction over value and index pairs, as dear as the rest of the times together.
        least = worst.min()
        best = jax.lax.rem(jnp.where(worst == least, jnp.arange(N), N).min(), jnp.int32(N))

        def flown(s, total):  # every mover of a class flies the same time
            k, shift = locate(take(dist, s))
            metres = speed * take(pool, (jnp.maximum(k, 0), (best - shift) % N))
            return total + jnp.round(metres * 10).astype(jnp.int32) * take(many, s)

        return least, jax.lax.fori_loop(0, count, flown, jnp.int32(0)), missing

    nobody = lambda *_: (jnp.float32(0), jnp.int32(0), jnp.bool_(False))  # noqa: E731
    latest, distance, missing = jnp.float32(0), jnp.int32(0), jnp.bool_(False)
    for dist, many, count in zip(distinct, multiplicity, counts):
        # ``count`` is shared by the chunk, so a level nobody reaches costs nothing.
        t, d, m = jax.lax.cond(count > 0, level, nobody, dist, many, count)
        latest, distance, missing = jnp.maximum(latest, t), distance + d, missing | m
    return Times(jnp.round(latest * 1000).astype(jnp.int32), distance, missing)


@partial(jax.jit, static_argnames=("phase_grid", "random_phase"))
def chunk_times(pool, index, lookup, distinct: tuple, multiplicity: tuple, counts: tuple,
                row_base, *, phase_grid: int, random_phase: bool, speed: float) -> Times:
    """:func:`trial_times` over a chunk; ``counts[k]``: each trial's number of distinct codes
    at level ``k + 2``, whose largest bounds every trial's loop."""
    bounds = tuple(c.max(initial=0) for c in counts)

    def one(dist, many, base):
        return trial_times(pool, index, lookup, dist, many, bounds, base, phase_grid=phase_grid,
                           random_phase=random_phase, speed=speed)
    return jax.vmap(one)(distinct, multiplicity, row_base)


@partial(jax.jit, static_argnames=("phase_grid", "random_phase"))
def codes_times(pool, index, lookup, codes: tuple, row_base, *, phase_grid: int,
                random_phase: bool, speed: float) -> Times:
    """:func:`chunk_times` from a chunk's mover class codes (per level, trials x cells)."""
    per_level = [jax.vmap(partial(distinct_first, level=level))(c)
                 for level, c in enumerate(codes, start=2)]
    distinct, multiplicity, counts = (tuple(part) for part in zip(*per_level))
    return chunk_times(pool, index, lookup, distinct, multiplicity, counts, row_base,
                       phase_grid=phase_grid, random_phase=random_phase, speed=speed)
