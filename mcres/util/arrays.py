"""Fixed shapes for jitted programs: pad a batch to a size, round sizes to powers of two; host
arrays onto the device without a program.

A jitted function compiles once per input shape, so callers with batches of any length pad
them to a few fixed sizes; the padding repeats the last row, which keeps every value valid.
"""

from __future__ import annotations

import numpy as np


def power_of_two(count: int) -> int:
    """The smallest power of two ``>= count`` (1 for ``count <= 1``): few sizes, few compiles."""
    return 1 << (max(count, 1) - 1).bit_length()


def pad_rows(x: np.ndarray, size: int) -> np.ndarray:
    """``x`` (at least one row) padded to ``size`` rows by repeating its last row."""
    x = np.asarray(x)
    return np.concatenate([x, np.repeat(x[-1:], size - len(x), axis=0)])


def device_array(x, where=None):
    """The host array ``x`` on JAX's default device, as ``jnp.asarray`` makes it (the same
    dtype, uncommitted) but without a program: in JAX 0.10 ``jnp.asarray`` of a NumPy array
    compiles a small one per shape and dtype, 28 of them (1 s of XLA) in a cold UH run's
    set-up, on its main thread. ``where``: a device or sharding to put it on instead."""
    import jax  # not at import: the command line's start-up stays without JAX

    return jax.device_put(np.asarray(x), where)
