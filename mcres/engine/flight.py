"""Transit times inside a sortie (SPEC 8 "Flights" and "Coverage at time t"), in the engine.

Per trial the sortie keeps, per UAV, its planned level and cell centre (half leaf sides)
and when it is (or will be) over that circle, and per level its phase reference as an index
on the phase grid (-1: none yet; level 1's is the failure phase). At an event, the movers
are the active UAVs whose planned level or cell changed; each breaks off at ``b = max(event
time + delay, its arrival)`` from the circle it is planned on (``delay``: a per-UAV
break-off delay, 0 here, for the relay latency of SPEC 9), at its level's phase then, and
its arrival is a gather from the class tables of :mod:`mcres.transits.sortie_tables`. A
level without a reference gets the one that minimises its movers' latest arrival (first on
ties) -- an ``(n, N)`` gather, run only when some trial of the batch needs it.

The host's flights (:func:`mcres.transits.sortie.event_flights`) follow the same steps in
numpy with the same float32 quantisation, and the tests hold the two together.

Coverage between events: leaf ``j`` has quality at least ``q_l`` from ``E_l(j)``, the
earliest arrival of a UAV planned over it at a level ``<= l``, so over ``[t0, t1)`` the lost
coverage and quality are sums of ``w_j * min(t1 - t0, max(0, E_l(j) - t0))``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..util.arrays import device_array
from .tables import Tables, quad_order


class FlightTables(NamedTuple):
    """The static arrays of sortie flights (a pytree)."""

    table: jax.Array  # (C, N, N) float32 arrival per class, break-off row, destination phase
    lookup: jax.Array  # (L, L, W, W) int32 class of (from, to, cx, cy), -1 none
    rate: jax.Array  # (L,) float32 phase grid steps per second of each level
    cell_x: tuple  # per level: quadtree-major grid of the cells' centres, half leaf sides
    cell_y: tuple


def build_flight_tables(packing, tables: Tables, sortie_tables, where=None) -> FlightTables:
    """Device arrays of :class:`~mcres.transits.sortie_tables.SortieTables`, on the default
    device or on ``where`` (a device or sharding)."""
    from ..transits.sortie_tables import rates

    L = packing.levels
    xs, ys = [], []
    for lv in range(1, L + 1):
        rows, cols = packing.grid_shape(lv)
        s = 2 ** (lv - 1)
        jj, ii = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
        for out, centre in ((xs, (2 * ii + 1) * s), (ys, (2 * jj + 1) * s)):
            out.append(device_array(quad_order(centre, L, lv, packing.roots).astype(np.int32),
                                    where))
    return FlightTables(device_array(sortie_tables.table, where),
                        device_array(sortie_tables.lookup, where),
                        device_array(rates(sortie_tables.motion), where), tuple(xs), tuple(ys))


def positions(ft: FlightTables, n: int, grids: list, leaf_pos: jax.Array):
    """Per UAV its planned level (0: failed), cell centre x and y (half leaf sides).

    Nobody moves down to level 1, so a UAV still on the leaf grid sits over its own leaf
    (``leaf_pos``: its flat index there): a gather, not a scatter, for most of the fleet.
    """
    at_leaf = grids[0].ravel()[leaf_pos] >= 0
    lvl = jnp.where(at_leaf, 1, 0).astype(jnp.int32)
    x = ft.cell_x[0].ravel()[leaf_pos]
    y = ft.cell_y[0].ravel()[leaf_pos]
    for lv, (g, gx, gy) in enumerate(zip(grids[1:], ft.cell_x[1:], ft.cell_y[1:]), start=2):
        ids = g.ravel().astype(jnp.int32)
        at = jnp.where(ids >= 0, ids, n)  # no UAV: dropped
        lvl = lvl.at[at].set(lv, mode="drop")
        x = x.at[at].set(gx.ravel(), mode="drop")
        y = y.at[at].set(gy.ravel(), mode="drop")
    return lvl, x, y


def first(mask: jax.Array, size: int) -> jax.Array:
    """``jnp.nonzero(mask, size=size, fill_value=len(mask))[0]`` for a 1-D mask, without its
    scatter (slow on CPU inside a vmap). A few slots are taken one minimum at a time; more,
    as the number of positions whose running count is at most the slot's index."""
    n = mask.shape[0]
    if size <= 8:
        idx = jnp.where(mask, jnp.arange(n, dtype=jnp.int32), n)
        out = []
        for _ in range(size):
            out.append(idx.min())
            idx = jnp.where(idx == out[-1], n, idx)
        return jnp.stack(out)
    count = jnp.cumsum(mask.astype(jnp.int32))
    return (count[None, :] <= jnp.arange(size, dtype=jnp.int32)[:, None]).sum(
        axis=1, dtype=jnp.int32)


def cells_above(ft: FlightTables):
    """Per cell of levels 2..L (their flat quad-order grids, concatenated): its level and
    centre (half leaf sides)."""
    sizes = [g.size for g in ft.cell_x[1:]]
    level = jnp.concatenate([jnp.full(size, lv, jnp.int32) for lv, size in enumerate(sizes, 2)])
    return (level, jnp.concatenate([g.ravel() for g in ft.cell_x[1:]]),
            jnp.concatenate([g.ravel() for g in ft.cell_y[1:]]))


def moved(before: list, after: list) -> jax.Array:
    """Per cell of levels 2..L (as :func:`cells_above`): the UAV the rules sent there
    between the grids ``before`` and ``after``, -1 where none.

    The rules move a UAV only up, onto a cell (level 1's UAVs never change cell), so the
    movers are exactly the new occupants of the cells above level 1 whose occupant changed:
    a comparison over those cells, with no scatter of every UAV's planned position.
    """
    # Compared level by level, then joined: the comparison of the joined grids fused into the
    # join, which XLA ran about six times slower per cell.
    sent = [jnp.where((a >= 0) & (a != b), a, -1).ravel() for b, a in zip(before[1:], after[1:])]
    return jnp.concatenate(sent).astype(jnp.int32)


class Legs(NamedTuple):
    """One trial's movers at one event (per UAV; non-movers masked)."""

    mover: jax.Array  # (n,) bool
    to: jax.Array  # (n,) int32 destination level
    cls: jax.Array  # (n,) int32 class (-1: none, only if the tables lack one)
    row: jax.Array  # (n,) int32 break-off row in the class frame
    base: jax.Array  # (n,) int32 destination column offset (add the level's reference)
    brk: jax.Array  # (n,) float32 break-off time


def legs(ft: FlightTables, N: int, mover, before, after, arrive, refs, now, delay) -> Legs:
    """The legs of the UAVs ``mover`` (a mask; the others' legs are never read) from planned
    positions ``before`` to ``after`` ((level, x, y) each, per UAV or for a few UAVs
    gathered): the movers come from the rules' grids (:func:`moved`)."""
    (lv0, x0, y0), (lv1, x1, y1) = before, after
    dx, dy = x1 - x0, y1 - y0
    q = jnp.where((dx > 0) & (dy >= 0), 0,
                  jnp.where((dx <= 0) & (dy > 0), 1, jnp.where((dx < 0) & (dy <= 0), 2, 3)))
    cx = jnp.where(q == 0, dx, jnp.where(q == 1, dy, jnp.where(q == 2, -dx, -dy)))
    cy = jnp.where(q == 0, dy, jnp.where(q == 1, -dx, jnp.where(q == 2, -dy, dx)))
    L, W = ft.lookup.shape[0], ft.lookup.shape[2]
    fr, to = jnp.clip(lv0 - 1, 0, L - 1), jnp.clip(lv1 - 1, 0, L - 1)
    cls = ft.lookup[fr, to, jnp.clip(cx, 0, W - 1), jnp.clip(cy, 0, W - 1)]
    cls = jnp.where(mover & (cx < W) & (cy < W), cls, -1)
    brk = jnp.maximum(now + delay, arrive)
    quarter = q * (N // 4)
    step = lambda level: jnp.rint(brk * ft.rate[level]).astype(jnp.int32)  # noqa: E731
    row = (refs[fr] + step(fr) - quarter) % N
    return Legs(mover, lv1, cls, row, step(to) - quarter, brk)


def choose_refs(ft: FlightTables, N: int, g: Legs, refs):
    """Level references for the levels without one that this event's movers reach."""
    # A candidate reference c puts a mover's destination column at (c + base) mod N: its
    # whole break-off row rotated by base. One row read per mover and a slice of it twice
    # over cost less than a gather of every (mover, candidate) element.
    rows = ft.table[jnp.maximum(g.cls, 0), g.row]  # (n, N)
    turn = lambda r, b: jax.lax.dynamic_slice(jnp.concatenate([r, r]), (b % N,), (N,))  # noqa: E731
    times = g.brk[:, None] + jax.vmap(turn)(rows, g.base)  # (n, candidate)
    for level in range(2, refs.shape[0] + 1):
        mine = g.mover & (g.to == level)
        latest = jnp.where(mine[:, None], times, -jnp.inf).max(axis=0)
        least = latest.min()
        best = jnp.where(latest == least, jnp.arange(N), N).min()
        refs = refs.at[level - 1].set(jnp.where((refs[level - 1] < 0) & mine.any(), best,
                                                refs[level - 1]))
    return refs


def arrivals(ft: FlightTables, N: int, g: Legs, refs, arrive):
    """Every mover's arrival (the others keep theirs) and whether a class was missing."""
    col = (refs[jnp.clip(g.to - 1, 0, refs.shape[0] - 1)] + g.base) % N
    tau = ft.table[jnp.maximum(g.cls, 0), g.row, col]
    return jnp.where(g.mover, g.brk + tau, arrive), (g.mover & (g.cls < 0)).any()


class Earliest(NamedTuple):
    """When a state's leaves are covered, per level-2 cell (flat quad order): see
    :func:`earliest`."""

    base: jax.Array  # int32 weight of the leaves with a level-1 UAV (covered from t = 0)
    holes: jax.Array  # (C2,) int32 weight of each cell's other deployed leaves
    some: jax.Array  # (C2,) bool, the cell has such a leaf
    best: list  # per level l: (C2,) float32 E_l of the cell's holes (+inf: none)


def earliest(tables: Tables, grids: list, arrive) -> Earliest:
    """``E_l(j)``, the earliest arrival of a UAV planned over leaf ``j`` at a level ``<= l``
    (+inf: none), for every level and leaf, as few numbers as it takes.

    A leaf with a level-1 UAV is covered from t = 0 (nobody moves to level 1). The others
    of a level-2 cell (its holes) have the same UAVs above them, so one ``E_l`` per level-2
    cell serves them all, with their weight: a level's arrivals reach the level-2 cells as
    a broadcast (over flat grids in quad order a cell's descendants are the indices equal
    to its own modulo its level's grid size: the finer quadrants are the leading axes), with
    one lookup per cell above level 1 and none per leaf.
    """
    n = tables.n
    leaf = grids[0].ravel() >= 0
    w = jnp.where(tables.exists[0].ravel(), tables.weight.ravel(), 0)
    cells = grids[1].size
    hole = tables.exists[0].ravel() & ~leaf
    best = [jnp.full(cells, jnp.inf, jnp.float32)]
    for g in grids[1:]:
        ids = g.ravel().astype(jnp.int32)
        a = jnp.where(ids >= 0, arrive[jnp.clip(ids, 0, n - 1)], jnp.inf)
        best.append(jnp.minimum(best[-1], jnp.broadcast_to(a, (cells // a.shape[0],) + a.shape)
                                .ravel()))
    by_cell = lambda x: x.reshape(-1, cells).sum(axis=0, dtype=jnp.int32)  # noqa: E731
    return Earliest(jnp.where(leaf, w, 0).sum(dtype=jnp.int32), by_cell(jnp.where(hole, w, 0)),
                    by_cell(hole) > 0, best)


def steps(levels: int) -> list[int]:
    """Quality weight (x 2^(L-1)) gained at each level ``l``: ``q_l - q_{l+1}``."""
    return [2 ** (levels - lv - 1) if lv < levels else 1 for lv in range(1, levels + 1)]


def interval(tables: Tables, E: Earliest, t0, t1):
    """Lost coverage and quality weight integrated over ``[t0, t1)`` (weight x s)."""
    span = (t1 - t0).astype(jnp.float32)
    w = E.holes.astype(jnp.float32)
    late = [(w * jnp.minimum(span, jnp.maximum(0.0, e - t0))).sum() for e in E.best]
    quality = sum(d * x for d, x in zip(steps(tables.levels), late))
    return late[-1], quality


def sample(tables: Tables, E: Earliest, at):
    """Covered and quality weight (int32) at time ``at`` (>= 0)."""
    cov = [E.base + jnp.where(e <= at, E.holes, 0).sum(dtype=jnp.int32) for e in E.best]
    return cov[-1], sum(d * c for d, c in zip(steps(tables.levels), cov))


def settle(E: Earliest):
    """From when the state is the planned one: the latest finite ``E``."""
    return jnp.stack([jnp.where(E.some & jnp.isfinite(e), e, 0.0).max() for e in E.best]).max()
