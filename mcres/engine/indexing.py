"""Indexing by positions that are never negative.

jnp's indexing wraps a negative index as NumPy does, which costs a compare and a select per
traced index. In the loops of small steps (the lending loop, the transit-time lookups) those
were a large share of what is traced, compiled and run. Where an index is a table's value, a
clamped position or a loop counter, these skip the wrapping; an index past the end is
clamped (reads) or dropped (writes), as jnp does.
"""

from __future__ import annotations

import jax


def take(x: jax.Array, index) -> jax.Array:
    """``x[index]`` for an index that is never negative."""
    return x.at[index].get(wrap_negative_indices=False)


def put(x: jax.Array, index, value) -> jax.Array:
    """``x.at[index].set(value)`` for an index that is never negative."""
    return x.at[index].set(value, wrap_negative_indices=False)


def add(x: jax.Array, index, value) -> jax.Array:
    """``x.at[index].add(value)`` for an index that is never negative."""
    return x.at[index].add(value, wrap_negative_indices=False)
