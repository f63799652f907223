"""Every failure set of size ``k``, one per trial index: combinations unranked on the device.

The guarantee (SPEC 10) runs all ``C(n, k)`` sets through the engine in chunks; set ``r`` is
the ``r``-th ``k``-subset in colexicographic order, by the combinatorial number system:
``r = C(c_k, k) + ... + C(c_1, 1)`` with ``c_k > ... > c_1 >= 0``. Each set is computed
from its index on the device, so no host list of sets is built or shipped, and the chunk
program sees it as one more failure model (``fail(t, tables, params)``, see
:func:`mcres.engine.chunk.run_chunk`'s ``by_index``).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

#: Set indices are int32 trial indices: enumeration stops short of this many sets.
MAX_SETS = 2**31 - 2**22


def binomial_table(n: int, max_k: int) -> np.ndarray:
    """``C(c, p)`` for ``c = 0..n-1`` and ``p = 0..max_k``, int32, capped below int32's top.

    A capped entry exceeds every index it is compared with (indices stay below MAX_SETS).
    """
    cap = 2**31 - 1
    return np.array([[min(math.comb(c, p), cap) for p in range(max_k + 1)] for c in range(n)],
                    dtype=np.int32)


def enumeration_params(n: int, k: int, max_k: int) -> dict:
    """The traced parameters of size ``k``'s enumeration; one program serves every ``k <= max_k``."""
    return {"k": jnp.int32(k), "binom": jnp.asarray(binomial_table(n, max_k)),
            "last": jnp.int32(math.comb(n, k) - 1)}


def unrank(index: jax.Array, tables, params: dict) -> jax.Array:
    """The failed mask (n,) of set ``index`` (clipped to the last one) of size ``params["k"]``.

    ``tables`` is anything with the fleet size ``n`` (the failure tables). Position ``p``'s
    element is the largest ``c`` with ``C(c, p) <= r``: a count over a column of the table
    (``C(c, p)`` grows with ``c``), cheaper on a vector unit than a search.
    """
    binom, k = params["binom"], params["k"]
    r = jnp.minimum(index, params["last"]).astype(jnp.int32)
    ids = jnp.arange(tables.n)
    failed = jnp.zeros(tables.n, bool)
    for p in range(binom.shape[1] - 1, 0, -1):  # static: positions above k do nothing
        on = p <= k
        c = (binom[:, p] <= r).sum(dtype=jnp.int32) - 1
        r = jnp.where(on, r - binom[jnp.maximum(c, 0), p], r)
        failed = failed | (on & (ids == c))
    return failed


def unrank_host(index: int, n: int, k: int) -> list[int]:
    """:func:`unrank` on the host, as ascending ids (for witnesses and tests)."""
    out, r = [], int(index)
    for p in range(k, 0, -1):
        c = p - 1
        while c + 1 < n and math.comb(c + 1, p) <= r:
            c += 1
        out.append(c)
        r -= math.comb(c, p)
    return sorted(out)
