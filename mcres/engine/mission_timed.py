"""A batch of sorties with transit times (SPEC 8): the event loop of
:func:`mcres.engine.mission.sorties` plus every mover's flight (:mod:`mcres.engine.flight`).

At an event the interval since the last one is closed first, from the state the last event
left and its arrivals: its lost coverage and quality integrated (per level-2 cell,
:func:`mcres.engine.flight.earliest`), and the coverage and quality at the grid times inside
it (the planned values from the moment every mover has arrived, sampled before that --
usually no grid time). Then the rules run and the movers fly: the UAVs the rules sent to a
cell above level 1 (:func:`mcres.engine.flight.moved`). The last interval is closed at the
sortie's end.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import flight as fl
from .rules import _start
from .state import UPPER_SLOTS, advance_batch, masked_step
from .tables import Tables


class _Carry(NamedTuple):
    grids: list
    known: jax.Array  # (n,)
    t: jax.Array  # the last event's time
    cov: jax.Array  # the planned state's covered and quality weight (int32)
    qual: jax.Array
    cov_s: jax.Array  # lost coverage and quality weight integrated so far, weight x s
    qual_s: jax.Array
    lost: jax.Array
    loss_time: jax.Array
    cov_at: jax.Array  # (G,)
    qual_at: jax.Array
    events: jax.Array
    moves: jax.Array
    where: tuple  # (level, x, y) per UAV, planned (a failed UAV keeps its last: never read)
    arrive: jax.Array  # (n,) float32 when each UAV is over its planned circle
    refs: jax.Array  # (L,) int32 phase reference per level, grid index (-1: none)
    recovery: jax.Array  # (n,) per event, -1 past the last
    missing: jax.Array


def _close(tables: Tables, grid, c: _Carry, t1, grid_end) -> _Carry:
    """Close ``[c.t, t1)`` for a batch: its integrals, and the grid times in
    ``[c.t, grid_end)``: the planned values once every mover has arrived, and before that
    the values sampled from the arrivals -- one grid time at most in a flight's span but rarely
    (flights take seconds, grid times are minutes apart), so a loop over more runs only when
    some trial of the batch needs it."""

    def integrals(c, t1, grid_end):
        E = fl.earliest(tables, c.grids, c.arrive)
        late, lost_q = fl.interval(tables, E, c.t, t1)
        inside = (grid >= c.t) & (grid < grid_end)
        # First grid index at or after a time, as a count (a binary search is a loop).
        lo = (grid < c.t).sum()
        hi = (grid < jnp.minimum(grid_end, fl.settle(E))).sum()
        k = jnp.minimum(lo, grid.shape[0] - 1)
        cov, qual = fl.sample(tables, E, grid[k])
        first = (jnp.arange(grid.shape[0]) == k) & (hi > lo)
        cov_at = jnp.where(first, cov, jnp.where(inside, c.cov, c.cov_at))
        qual_at = jnp.where(first, qual, jnp.where(inside, c.qual, c.qual_at))
        return c._replace(cov_s=c.cov_s + late, qual_s=c.qual_s + lost_q, cov_at=cov_at,
                          qual_at=qual_at), E, lo + 1, hi

    c, E, lo, hi = jax.vmap(integrals)(c, t1, grid_end)

    def more(c, E, lo, hi):
        def exact(k, acc):
            cov, qual = fl.sample(tables, E, grid[k])
            return acc[0].at[k].set(cov), acc[1].at[k].set(qual)

        cov_at, qual_at = jax.lax.fori_loop(lo, jnp.maximum(lo, hi), exact,
                                            (c.cov_at, c.qual_at))
        return c._replace(cov_at=cov_at, qual_at=qual_at)

    return jax.lax.cond((hi > lo).any(), jax.vmap(more), lambda c, *_: c, c, E, lo, hi)


def _record(c: _Carry, now, grids, out, where, arrive, refs, missing, latest) -> _Carry:
    """One trial's state after its event at ``now`` (``latest``: its recovery time)."""
    return c._replace(
        grids=grids, t=now, cov=out.covered_weight, qual=out.quality_weight,
        lost=c.lost | ~out.success,
        loss_time=jnp.where(~out.success & ~c.lost, now, c.loss_time),
        events=c.events + 1, moves=c.moves + out.moves, where=where, arrive=arrive,
        refs=refs, recovery=jnp.where(jnp.arange(c.recovery.shape[0]) == c.events, latest,
                                      c.recovery),
        missing=c.missing | missing)


#: Mover slots of an event's flights, in tiers (see ``event`` in :func:`timed_sorties`):
#: a batch's busiest trial moves 2 to 4 UAVs at most events.
FEW = (4, 8)
#: Trial slots of an event's reference search, in tiers (see ``_fly``): in uh_sortie_flights,
#: half of the events that need one needed it for at most 10 of a batch's 512 trials, 95 %
#: for at most 94.
REFS = (16, 128)


def _tier(count, sizes: tuple):
    """Which of the ascending slot ``sizes`` holds ``count`` (``len(sizes)``: none does)."""
    return sum((count > size).astype(jnp.int32) for size in sizes)


def _fly(ft: fl.FlightTables, N: int, above, where, moved, arrive, refs, now, delay,
         slots: int, searches: tuple = REFS):
    """A batch's flights: ``moved`` (:func:`mcres.engine.flight.moved`) the UAV sent to each
    cell above level 1 (``above``: those cells' :func:`mcres.engine.flight.cells_above`),
    ``where`` the planned positions before the event; each trial's movers gathered into
    ``slots`` slots first. The new references, arrivals and planned positions, whether a
    class was missing, and each trial's latest arrival after ``now``. ``searches``: the
    tiers of trial slots for the reference search."""
    n, cells = arrive.shape[1], moved.shape[1]
    level, cell_x, cell_y = above

    def gather(where, moved, arrive, refs, now, delay):
        at = fl.first(moved >= 0, slots)  # cells, in cell order; past the movers: cells
        c = jnp.minimum(at, cells - 1)
        uav = jnp.where(at < cells, moved[c], n)  # the fill slots' ids: dropped
        few = lambda x: x[jnp.minimum(uav, n - 1)]  # noqa: E731
        to = (level[c], cell_x[c], cell_y[c])
        g = fl.legs(ft, N, at < cells, jax.tree.map(few, where), to, few(arrive), refs, now,
                    few(delay))
        need = (g.mover & (refs[jnp.clip(g.to - 1, 0, refs.shape[0] - 1)] < 0)).any()
        where = tuple(w.at[uav].set(t, mode="drop") for w, t in zip(where, to))
        return uav, g, need, where

    at, few, need, where = jax.vmap(gather)(where, moved, arrive, refs, now, delay)
    choose = jax.vmap(lambda g, r: fl.choose_refs(ft, N, g, r))
    B = need.shape[0]

    def some(size):
        # Only the trials whose movers reach a level without a reference choose one: a few
        # per event, gathered so that the (movers, N) search runs for them alone.
        def run(few, refs):
            pick = fl.first(need, size)
            k = jnp.minimum(pick, B - 1)
            new = choose(jax.tree.map(lambda x: x[k], few), refs[k])
            return refs.at[pick].set(new, mode="drop")
        return run

    # With a slot per cell (rare) the search runs for the whole batch: fewer programs.
    tiers = [size for size in searches if size < B and slots < cells]
    branches = [some(size) for size in tiers] + [choose]
    refs = jax.lax.cond(need.any(),
                        lambda g, r: jax.lax.switch(_tier(need.sum(), tiers), branches, g, r),
                        lambda g, r: r, few, refs)

    def land(at, few, refs, arrive, now):
        got, missing = fl.arrivals(ft, N, few, refs, arrive[jnp.minimum(at, n - 1)])
        latest = jnp.where(few.mover, got - now, 0.0).max(initial=0.0)
        return arrive.at[at].set(got, mode="drop"), missing, latest

    arrive, missing, latest = jax.vmap(land)(at, few, refs, arrive, now)
    return refs, arrive, where, missing, latest


def timed_sorties(tables: Tables, ft: fl.FlightTables, times, duration, grid, phase,
                  delay=None, *, slots: tuple = FEW, searches: tuple = REFS,
                  upper: int | None = UPPER_SLOTS):
    """:func:`mcres.engine.mission.sorties` with flights; ``phase`` (B,) level 1's phase
    index at ``t = 0`` per trial, ``delay`` (B, n) an optional break-off delay (s) per UAV
    added to every event time (0: none). ``slots`` and ``searches``: the tiers of mover and
    trial slots (:data:`FEW`, :data:`REFS`), ``upper`` the trials per pass of levels 3 and
    up (:func:`mcres.engine.state.advance_batch`); they change no result."""
    n, total, L = tables.n, tables.total_weight, tables.levels
    top = total * 2 ** (L - 1)
    N = ft.table.shape[1]
    f32 = jnp.float32
    size = times.shape[0]
    if delay is None:
        delay = jnp.zeros(times.shape, f32)
    above = fl.cells_above(ft)  # once, outside the event loop

    def pending(c):
        return (~c.known & (times <= duration)).any(axis=1)

    def event(c: _Carry) -> _Carry:
        go = pending(c)
        now = jnp.where(c.known, jnp.inf, times).min(axis=1)
        known = c.known | ((times == now[:, None]) & go[:, None])
        closed = _close(tables, grid, c, now, now)
        grids, out = advance_batch(tables, c.grids, known, upper, new=known & ~c.known)
        moved = jax.vmap(fl.moved)(c.grids, grids)
        # Most events move one or two UAVs: they are gathered into a few slots (a slot per
        # cell only when some trial of the batch moves more) before their legs are worked out.
        most = (moved >= 0).sum(axis=1).max()
        refs, arrive, where, missing, latest = jax.lax.switch(
            _tier(most, slots),
            [lambda size=size: _fly(ft, N, above, c.where, moved, c.arrive, c.refs, now,
                                    delay, size, searches) for size in slots + (moved.shape[1],)])
        new = jax.vmap(_record)(closed._replace(known=known), now, grids, out, where, arrive,
                                refs, missing, latest)
        return masked_step(go, new, c)

    def fresh(p):
        grids = _start(tables, jnp.zeros(n, bool))
        return _Carry(
            grids=grids, known=jnp.zeros(n, bool), t=f32(0), cov=jnp.int32(total),
            qual=jnp.int32(top), cov_s=f32(0), qual_s=f32(0), lost=jnp.bool_(False),
            loss_time=jnp.asarray(duration, f32),
            cov_at=jnp.full(grid.shape, total, jnp.int32),
            qual_at=jnp.full(grid.shape, top, jnp.int32), events=jnp.int32(0),
            moves=jnp.zeros(3, jnp.int32), where=fl.positions(ft, n, grids, tables.leaf_pos),
            arrive=jnp.zeros(n, f32),
            refs=jnp.full(L, -1, jnp.int32).at[0].set(p.astype(jnp.int32)),
            recovery=jnp.full(n, -1.0, f32), missing=jnp.bool_(False))

    start = jax.vmap(fresh)(phase)
    end = jax.lax.while_loop(lambda c: pending(c).any() & (c.events.max() < n), event, start)
    end = _close(tables, grid, end, jnp.full(size, duration, f32), jnp.full(size, jnp.inf, f32))
    return end
