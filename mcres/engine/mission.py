"""Sorties (SPEC 8): failures that keep coming, each an event that runs the rules again.

One trial is one sortie. UAV ``u`` fails at its exponential lifetime (mean ``mtbf``, from
the trial's own stream ``fold_in(fold_in(key, t), LIFETIME_SALT)``) if that is within the
sortie, and at ``t = 0`` if the config's ``failures:`` batch takes it (drawn from
``fold_in(key, t)`` as in a plain run). The events are a ``lax.while_loop`` over the
trial's failures in time order, at most one step per UAV (the fixed bound), over a batch
of trials: a finished trial's steps are masked out. Each step takes every failure at the
earliest pending time (simultaneous failures are one event) and runs the rules on the
planned state (:func:`mcres.engine.state.advance_batch`).

Time integrals are kept as losses (uncovered weight, lost quality): a sortie that keeps its
coverage then integrates exactly to zero in float32, where the covered weight times
seconds would round.

Without flight tables transits are instantaneous: a mover is over its new cell at the
event, so coverage and QoC over time are the planned state's, piecewise constant between
events. With them (transitions on), every mover's arrival is kept (:mod:`mcres.engine.flight`)
and the interval between two events is integrated from the arrivals (per level-2 cell); each
event's recovery time (its latest arrival minus its time) is recorded.
"""

from __future__ import annotations

from functools import cache, partial
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from jax.sharding import Mesh, PartitionSpec

from . import flight as fl
from .failures import FailureTables, failure_phase_index
from .mission_timed import timed_sorties
from .rules import _start
from .state import UPPER_SLOTS, advance_batch, masked_step
from .tables import Tables

#: Salt of the lifetimes' stream inside a trial's key (the t = 0 batch uses the key itself).
LIFETIME_SALT = 0x5EC7


class Sortie(NamedTuple):
    """Per trial. Weights as in :class:`mcres.engine.rules.Outcome` (integers over
    ``Tables.total_weight``); times in seconds."""

    n_failures: jax.Array  # int32 UAVs failed within the sortie (t = 0 batch included)
    n_events: jax.Array  # int32
    lost: jax.Array  # bool, an event left the planned state without full coverage
    loss_time: jax.Array  # float32 that event's time; the duration when none (censored)
    coverage_s: jax.Array  # float32 integral of the uncovered fraction over the sortie, s
    qoc_s: jax.Array  # float32 integral of the QoC loss (1 - QoC) over the sortie, s
    coverage_at: jax.Array  # (G,) int32 covered weight at each grid time
    quality_at: jax.Array  # (G,) int32 quality weight (x 2^(L-1)) at each grid time
    moves: jax.Array  # (3,) int32 promote, lend, lender-promote over the sortie
    recovery: jax.Array  # (n,) float32 each event's recovery time, s, -1 past the last
    #: event; (0,) without transit times
    missing: jax.Array  # bool, a mover's class had no table (a bug: the host raises)


def failure_times(key: jax.Array, batch: jax.Array, duration: jax.Array,
                  mtbf: jax.Array) -> jax.Array:
    """Each UAV's failure time within the sortie (s): 0 for the t = 0 batch, its lifetime
    when that is ``<= duration``, else +inf (it survives the sortie)."""
    life = jax.random.exponential(jax.random.fold_in(key, LIFETIME_SALT), batch.shape) * mtbf
    return jnp.where(batch, 0.0, jnp.where(life <= duration, life, jnp.inf))


class _Carry(NamedTuple):
    """One sortie's state between events (batched: a leading trial axis on every field)."""

    grids: list
    known: jax.Array  # (n,) failures known so far
    t: jax.Array  # the last event's time
    cov: jax.Array  # its covered weight (int32)
    qual: jax.Array
    cov_s: jax.Array  # integrals of the uncovered and the lost quality weight, weight x s
    qual_s: jax.Array
    lost: jax.Array
    loss_time: jax.Array
    cov_at: jax.Array
    qual_at: jax.Array
    events: jax.Array
    moves: jax.Array


def sorties(tables: Tables, times: jax.Array, duration: jax.Array, grid: jax.Array,
            flights: fl.FlightTables | None = None, phase: jax.Array | None = None,
            delay: jax.Array | None = None, upper: int | None = UPPER_SLOTS) -> Sortie:
    """A batch of sorties whose UAVs fail at ``times`` (B, n) (s, +inf: never); ``grid``
    (G,) the times at which coverage and quality are sampled. With ``flights``, movers fly
    (:mod:`mcres.engine.mission_timed`): ``phase`` (B,) is level 1's phase index at
    ``t = 0``, ``delay`` (B, n) an optional break-off delay per UAV (s).

    The event loop is one loop for the batch, as long as its busiest sortie, and a finished
    sortie's steps are masked out. Its rules run a level at a time for the whole batch,
    skipping the levels no sortie of the batch needs (:func:`advance_batch`): most events
    are one promotion at level 2, and levels 3 and up run only for the sorties that need
    them, ``upper`` at a time (None: for the whole batch; the same results).
    """
    n, total = tables.n, tables.total_weight
    top = total * 2 ** (tables.levels - 1)  # quality weight of the fresh fleet
    f32 = jnp.float32
    size = times.shape[0]
    if flights is not None:
        end = timed_sorties(tables, flights, times, duration, grid, phase, delay, upper=upper)
        return Sortie(
            n_failures=(times <= duration).sum(axis=1, dtype=jnp.int32), n_events=end.events,
            lost=end.lost, loss_time=end.loss_time, coverage_s=end.cov_s / total,
            qoc_s=end.qual_s / top, coverage_at=end.cov_at, quality_at=end.qual_at,
            moves=end.moves, recovery=end.recovery, missing=end.missing)

    def pending(c: _Carry) -> jax.Array:
        return (~c.known & (times <= duration)).any(axis=1)

    def record(c: _Carry, now, grids, out) -> _Carry:
        """One sortie's state after its event at ``now`` (per trial, vmapped)."""
        span = (now - c.t).astype(f32)
        later = grid >= now
        return _Carry(
            grids=grids, known=c.known, t=now, cov=out.covered_weight, qual=out.quality_weight,
            cov_s=c.cov_s + (total - c.cov).astype(f32) * span,
            qual_s=c.qual_s + (top - c.qual).astype(f32) * span,
            lost=c.lost | ~out.success,
            loss_time=jnp.where(~out.success & ~c.lost, now, c.loss_time),
            cov_at=jnp.where(later, out.covered_weight, c.cov_at),
            qual_at=jnp.where(later, out.quality_weight, c.qual_at),
            events=c.events + 1, moves=c.moves + out.moves)

    def event(c: _Carry) -> _Carry:
        go = pending(c)
        now = jnp.where(c.known, jnp.inf, times).min(axis=1)
        known = c.known | ((times == now[:, None]) & go[:, None])
        grids, out = advance_batch(tables, c.grids, known, upper, new=known & ~c.known)
        new = jax.vmap(record)(c._replace(known=known), now, grids, out)
        return masked_step(go, new, c)

    def fresh(_):
        return _Carry(
            grids=_start(tables, jnp.zeros(n, bool)), known=jnp.zeros(n, bool), t=f32(0),
            cov=jnp.int32(total), qual=jnp.int32(top), cov_s=f32(0), qual_s=f32(0),
            lost=jnp.bool_(False), loss_time=jnp.asarray(duration, f32),
            cov_at=jnp.full(grid.shape, total, jnp.int32),
            qual_at=jnp.full(grid.shape, top, jnp.int32),
            events=jnp.int32(0), moves=jnp.zeros(3, jnp.int32))

    start = jax.vmap(fresh)(jnp.arange(size))
    # At most one event per UAV: the loop's fixed bound, which `pending` reaches first.
    end = jax.lax.while_loop(lambda c: pending(c).any() & (c.events.max() < n), event, start)
    tail = (duration - end.t).astype(f32)
    return Sortie(
        n_failures=(times <= duration).sum(axis=1, dtype=jnp.int32), n_events=end.events,
        lost=end.lost, loss_time=end.loss_time,
        coverage_s=(end.cov_s + (total - end.cov).astype(f32) * tail) / total,
        qoc_s=(end.qual_s + (top - end.qual).astype(f32) * tail) / top,
        coverage_at=end.cov_at, quality_at=end.qual_at, moves=end.moves,
        recovery=jnp.zeros((size, 0), f32), missing=jnp.zeros(size, bool))


def trial_times(key, index, ftables, params, fail, duration, mtbf):
    """Trials ``index``'s keys and their UAVs' failure times: the ``failures:`` batch at
    ``t = 0`` and the lifetimes (:func:`failure_times`), as every sortie program draws them."""
    keys = jax.vmap(partial(jax.random.fold_in, key))(index)
    first = jax.vmap(lambda k: fail(k, ftables, params))(keys)
    return keys, jax.vmap(failure_times, in_axes=(0, 0, None, None))(keys, first, duration, mtbf)


#: Sorties per event loop (:func:`run_sorties`): a loop runs as long as its busiest sortie,
#: each step over every level some sortie of it needs; of 128, 256, 512 and 1,024, 128 and
#: 256 measured fastest (CHANGELOG).
SORTIE_BATCH = 256


def batch_step(size: int, batch: int) -> int:
    """The largest trial batch of at most ``batch`` (halving) that divides a chunk of ``size``."""
    step = min(batch, size)
    while size % step:
        step //= 2
    return step


@partial(jax.jit, static_argnames=("fail", "batch", "random_phase"))
def run_sorties(tables: Tables, ftables: FailureTables, params: dict, key: jax.Array,
                index: jax.Array, duration: jax.Array, mtbf: jax.Array, grid: jax.Array,
                flights: fl.FlightTables | None = None, phase: jax.Array | None = None, *,
                fail: Callable, batch: int = SORTIE_BATCH, random_phase: bool = False) -> Sortie:
    """The sorties of trials ``index`` (one chunk), in batches of ``batch`` trials: a batch's
    event loop runs only as long as its own busiest sortie. With ``flights``, level 1's
    phase at ``t = 0`` is drawn per trial as in a plain run (``random_phase``) or is the
    grid index ``phase``."""
    keys, times = trial_times(key, index, ftables, params, fail, duration, mtbf)
    size = index.shape[0]
    step = batch_step(size, batch)
    if flights is None:
        phases = jnp.zeros(size, jnp.int32)
    elif random_phase:
        N = flights.table.shape[1]
        phases = jax.vmap(lambda k: failure_phase_index(k, N))(keys).astype(jnp.int32)
    else:
        phases = jnp.broadcast_to(jnp.asarray(phase, jnp.int32), (size,))

    def one_batch(args):
        times, phases = args
        return sorties(tables, times, duration, grid, flights, phases)

    split = lambda x: x.reshape((size // step, step) + x.shape[1:])  # noqa: E731
    out = jax.lax.map(one_batch, (split(times), split(phases)))
    return jax.tree.map(lambda x: x.reshape((size,) + x.shape[2:]), out)


def split_trials(mesh: Mesh, body: Callable, arity: int, index: int):
    """``body`` of ``arity`` arguments jitted over the devices of a 1-D ``mesh`` (axis
    ``"trials"``): argument ``index`` (the trial indices) and the outputs split across them,
    the rest on every one. Each device runs ``body`` as written on its slice (``shard_map``),
    so the values are one device's; one program for all, compiled once, where a call per
    device compiled it once per device (7 s each for uh_sortie_flights on the 2-core VM)."""
    P = PartitionSpec
    specs = tuple(P("trials") if k == index else P() for k in range(arity))
    return jax.jit(jax.shard_map(body, mesh=mesh, in_specs=specs, out_specs=P("trials"),
                                 check_vma=False))


@cache
def sorties_on(mesh: Mesh, fail: Callable, random_phase: bool = False):
    """:func:`run_sorties` over the devices of ``mesh``, with the same arguments
    (:func:`split_trials`)."""
    return split_trials(mesh, partial(run_sorties, fail=fail, random_phase=random_phase), 10, 4)
