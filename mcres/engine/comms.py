"""Failure detection and relay over radio links, in the engine (SPEC 9).

A failure is detected by the alive UAVs linked to it (3-D distance between circle centres
within the range); the rules run on the detected failures only; the news spreads from the
detectors hop by hop, and a mover it never reaches stays where it was.

For a batch of failures at ``t = 0`` every node sits on its level-1 circle, so the link
graph is static: a **neighbour table** (n, K) of the UAVs within range of each one, built
once on the host (:func:`comms_tables`). Hops are a fixed-bound loop of frontier
expansions over it (a ``while_loop`` that stops when no hop count changes, at most ``n``
steps), vmapped over trials: each step is one gather of the table and a minimum. The table
is padded to a power of two of columns, so a sweep over the range compiles once per width.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..util.arrays import power_of_two
from .rules import Outcome, _finish
from .tables import Tables

#: Hop count of a UAV the news never reaches (above any real count: at most n - 1).
UNREACHED = np.iinfo(np.int32).max // 2


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class CommsTables:
    neighbours: jax.Array  # (n, K) int32 ids linked to each UAV on the level-1 circles, -1 pad


def neighbour_table(packing, vehicle, range_m: float, width: int | None = None) -> np.ndarray:
    """Host: ``(n, K)`` ids of the UAVs linked to each one on the fresh fleet's circles,
    ascending, padded with -1 to ``width`` columns (default: a power of two that fits)."""
    side, origin = packing.leaf_side, packing.origin
    ij = np.asarray(packing.cells[0], dtype=np.float64)
    x, y = origin + (ij[:, 0] + 0.5) * side, origin + (ij[:, 1] + 0.5) * side
    z = np.full_like(x, vehicle.base_altitude)
    # The reference's operations, elementwise: squares compared in float64.
    dx, dy, dz = x[:, None] - x[None, :], y[:, None] - y[None, :], z[:, None] - z[None, :]
    near = dx * dx + dy * dy + dz * dz <= range_m * range_m
    np.fill_diagonal(near, False)
    count = int(near.sum(axis=1).max(initial=0))
    width = power_of_two(max(count, 1)) if width is None else width
    if count > width:
        raise ValueError(f"{count} neighbours do not fit a table of {width} columns")
    table = np.full((len(x), width), -1, np.int32)
    for u in range(len(x)):  # host, once per range
        ids = np.nonzero(near[u])[0]
        table[u, : len(ids)] = ids
    return table


def comms_tables(packing, vehicle, range_m: float, width: int | None = None) -> CommsTables:
    return CommsTables(jnp.asarray(neighbour_table(packing, vehicle, range_m, width)))


class Heard(NamedTuple):
    """Per trial."""

    detected: jax.Array  # (n,) bool failures some alive UAV is linked to
    detector: jax.Array  # (n,) bool alive UAVs linked to a failure
    hops: jax.Array  # (n,) int32 hops from the nearest detector, UNREACHED if none
    n_undetected: jax.Array  # int32
    n_movers: jax.Array  # int32 movers the rules planned
    n_unreached: jax.Array  # int32 of them the news never reaches
    max_hops: jax.Array  # int32 largest hop count of a reached mover, -1 without one


def relay(ct: CommsTables, failed: jax.Array):
    """One trial: detected failures, detectors and hop counts over the static links."""
    nb = ct.neighbours
    valid = nb >= 0
    safe = jnp.maximum(nb, 0)
    alive = ~failed
    detected = failed & (valid & alive[safe]).any(axis=1)
    detector = alive & (valid & failed[safe]).any(axis=1)
    big = jnp.int32(UNREACHED)
    hops = jnp.where(detector, 0, big)

    def expand(carry):
        hops, _, steps = carry
        near = jnp.where(valid & alive[safe], hops[safe], big).min(axis=1)
        new = jnp.where(alive, jnp.minimum(hops, jnp.minimum(near, big - 1) + 1), big)
        new = jnp.where(new >= big, big, new)
        return new, (new != hops).any(), steps + 1

    hops, _, _ = jax.lax.while_loop(lambda c: c[1] & (c[2] < failed.shape[0]), expand,
                                    (hops, jnp.bool_(True), jnp.int32(0)))
    return detected, detector, hops


def _movers(tables: Tables, occupant: tuple) -> jax.Array:
    """(n,) bool: the UAVs above level 1 (from the fresh fleet, exactly the movers)."""
    ids = jnp.concatenate([o.ravel() for o in occupant])
    return jnp.zeros(tables.n, bool).at[jnp.maximum(ids, 0)].max(ids >= 0)


def heard_outcome(tables: Tables, failed: jax.Array, planned: Outcome, detected, hops):
    """One trial's outcome in truth: planned by the rules on the ``detected`` failures, the
    unreached movers back over their leaves, every failed UAV gone."""
    moved = _movers(tables, planned.occupant)
    reached = hops < UNREACHED
    keep = lambda o: jnp.where((o >= 0) & reached[jnp.maximum(o, 0)]  # noqa: E731
                               & ~failed[jnp.maximum(o, 0)], o, -1)
    leaf = tables.leaf_id
    stays = (leaf >= 0) & ~failed[jnp.maximum(leaf, 0)] & ~(moved & reached)[jnp.maximum(leaf, 0)]
    grids = [jnp.where(stays, leaf, -1)] + [keep(o) for o in planned.occupant]
    out = _finish(tables, failed, grids, planned.moves)
    n_movers = moved.sum(dtype=jnp.int32)
    n_unreached = (moved & ~reached).sum(dtype=jnp.int32)
    max_hops = jnp.where(moved & reached, hops, -1).max()
    undetected = (failed & ~detected).sum(dtype=jnp.int32)
    return out, (undetected, n_movers, n_unreached, max_hops)


def recover_heard(tables: Tables, ct: CommsTables, failed: jax.Array, recover) -> tuple:
    """A batch ``failed`` (B, n) through detection, the rules (``recover``: the strategy's, on
    the detected failures) and relay: the outcomes in truth and the radio's :class:`Heard`."""
    detected, detector, hops = jax.vmap(partial(relay, ct))(failed)
    planned = recover(tables, detected)
    out, counts = jax.vmap(partial(heard_outcome, tables))(failed, planned, detected, hops)
    return out, Heard(detected, detector, hops, *counts)


@partial(jax.jit, static_argnames=("fail", "recover", "batch"))
def run_heard(tables: Tables, ct: CommsTables, ftables, params: dict, key: jax.Array,
              index: jax.Array, *, fail, recover, batch: int = 32) -> dict:
    """The trials ``index`` (one chunk) over the radio: per trial the outcome in truth and
    the radio's counts. Trial ``t`` draws the failures a plain run draws
    (``fold_in(key, t)``). Traced tables: a sweep over the range compiles once per table
    width (:func:`neighbour_table` takes a fixed one)."""
    keys = jax.vmap(partial(jax.random.fold_in, key))(index)
    failed = jax.vmap(lambda k: fail(k, ftables, params))(keys)
    size = index.shape[0]
    step = min(batch, size)
    while size % step:
        step //= 2

    def one_batch(failed):
        out, heard = recover_heard(tables, ct, failed, recover)
        return {"success": out.success, "covered_weight": out.covered_weight,
                "n_failed": out.n_failed, "n_undetected": heard.n_undetected,
                "n_movers": heard.n_movers, "n_unreached": heard.n_unreached,
                "max_hops": heard.max_hops}

    rows = jax.lax.map(one_batch, failed.reshape((size // step, step) + failed.shape[1:]))
    return jax.tree.map(lambda x: x.reshape((size,) + x.shape[2:]), rows)
