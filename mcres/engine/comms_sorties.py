"""Sorties whose failures are learnt over radio links (SPEC 8 + 9), in the engine.

A sortie's time points are its failure times and its detection times ``t_f + delay``
(``delay = timeout_beats * heartbeat_s``), in order. A loop step over a batch of trials (a
``lax.while_loop``, a finished trial's steps masked out) first passes each trial's failures
that come before its next detection, then takes that detection; every trial has at most
``2 n`` points. At a point:

- every UAV whose failure time has come is gone **in truth** (coverage over time is judged
  on the truth, so a failure is a hole from ``t_f`` until its event covers it);
- the failures detected now (their detection time is now) are checked against the links of
  the planned state before the event: nodes are the UAVs still alive in truth, at their
  planned circle centres (x, y and the level's altitude; the graph changes as UAVs climb,
  so it is a dense ``(n, n)`` mask per event, from the seats: float32 distances where they
  decide every link as the reference does, the host's float64 table of links between seats
  where not, :func:`radio_links`). A failure with no alive UAV linked to it is
  **undetected**: the rules never learn of it and its leaf stays a hole;
- the rules run on the planned state minus every detected failure so far
  (:func:`mcres.engine.state.advance_batch`); the news spreads over the links from the
  detectors (frontier expansions, as :func:`mcres.engine.comms.relay`); a mover it never
  reaches is **unreached** and stays where it was, and so does its place in the planned
  state. A reached mover sent onto the seat an unreached one keeps is held back too (the seat
  is not empty after all), and so on down such a chain (:func:`_hold_back`).

Transits are instantaneous, as in :mod:`mcres.engine.mission`: a reached mover is over its
new cell at the event (hop latency does not enter coverage). Loss time: the first event after
which the planned state minus every failure whose detection time has come lacks full
coverage (what the rules could have known then).
"""

from __future__ import annotations

from functools import cache, partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh

from ..geometry.levels import altitude
from .comms import squares
from .mission import batch_step, split_trials, trial_times
from .rules import _finish, _start
from .state import advance_batch, masked_step, remove_failed
from .tables import Tables


class RadioLinks(NamedTuple):
    """How a sortie program links two UAVs by their seats (:func:`radio_links`)."""

    geometry: tuple  # per level: (P_l, 3) float32 circle centre of every grid position
    table: jax.Array  # (S + 1, S + 1) bool: the links between seats (flat; S: no seat)
    exact: jax.Array  # bool: distances from ``geometry`` in float32 decide every link as
    #                   ``table`` does (then the program computes them; it gathers otherwise)


def _centres(packing, vehicle, tables: Tables) -> list:
    """Host: per level, the circle centre (x, y, z) of every quadtree-major grid position,
    float64 as the reference computes them (zeros where no cell is)."""
    out = []
    for level in range(1, packing.levels + 1):
        ij = np.asarray(packing.cells[level - 1])
        cols = packing.grid_shape(level)[1]
        pos = np.asarray(tables.to_quad[level - 1])[ij[:, 1] * cols + ij[:, 0]]
        xyz = np.zeros((tables.exists[level - 1].size, 3))
        xyz[pos, :2] = packing.centers(level)
        xyz[pos, 2] = altitude(vehicle, level)
        out.append(xyz)
    return out


def radio_links(packing, vehicle, tables: Tables, range_m: float) -> RadioLinks:
    """Host: the links between seats at ``range_m``, decided as the reference decides them
    (squares in float64, ``dx*dx + dy*dy + dz*dz <= range*range``), and whether the
    program's float32 distances decide every one the same way. They do not where centres
    sit off float32's grid (an origin like 0.29 m) at a range a distance between centres
    equals (a leaf side), nor within a few roundings of the range."""
    centres = _centres(packing, vehicle, tables)
    xyz = np.concatenate(centres)
    there = np.concatenate([np.asarray(e).ravel() for e in tables.exists])
    pairs = there[:, None] & there[None, :] & ~np.eye(len(xyz), dtype=bool)
    square, r2 = squares(xyz), range_m * range_m
    linked = pairs & (square <= r2)
    near = squares(xyz.astype(np.float32)) <= np.float32(range_m) * np.float32(range_m)
    close = np.abs(square - r2) <= 1e-6 * r2
    table = np.zeros((len(xyz) + 1,) * 2, bool)
    table[:-1, :-1] = linked
    exact = not ((near != linked) | close)[pairs].any()
    return RadioLinks(tuple(jnp.asarray(c.astype(np.float32)) for c in centres),
                      jnp.asarray(table), jnp.bool_(exact))


def seats(grids: list, n: int) -> jax.Array:
    """One trial: per UAV its seat ``level * 2^24 + grid position`` (-1: in no grid)."""
    seat = jnp.full(n, -1, jnp.int32)
    for level, g in enumerate(grids, start=1):
        ids = g.ravel()
        at = jnp.arange(ids.shape[0], dtype=jnp.int32) + (level << 24)
        seat = seat.at[jnp.where(ids >= 0, ids, n)].set(at, mode="drop")
    return seat


def node_positions(geometry: tuple, seat: jax.Array) -> jax.Array:
    """(n, 3) planned circle centres from the seats (garbage where a UAV has none)."""
    level, pos = seat >> 24, seat & ((1 << 24) - 1)
    xyz = jnp.zeros((seat.shape[0], 3), jnp.float32)
    for lv, table in enumerate(geometry, start=1):
        xyz = jnp.where((level == lv)[:, None], table[jnp.clip(pos, 0, table.shape[0] - 1)], xyz)
    return xyz


def _links(xyz: jax.Array, range_m) -> jax.Array:
    """(n, n) whether two planned circle centres are within ``range_m`` of each other.

    A coordinate at a time, ``dx*dx + dy*dy + dz*dz`` in the reference's order: summed over
    a trailing axis of 3, XLA:CPU reduces the (n, n, 3) differences one pair at a time."""
    x, y, z = (xyz[:, k] for k in range(3))
    d2 = [(c[:, None] - c[None, :]) ** 2 for c in (x, y, z)]
    near = d2[0] + d2[1] + d2[2] <= range_m * range_m
    return near & ~jnp.eye(xyz.shape[0], dtype=bool)


def _reach(link: jax.Array, alive: jax.Array, detector: jax.Array,
           target: jax.Array) -> jax.Array:
    """Whether the news reaches each ``target`` from the ``detector``s over links between
    alive UAVs (exact on the targets; of the others, some it reaches may be left out).

    Only whether a mover is reached matters, not in how many hops: the frontier stops
    growing once every target is reached, most often one hop out, where a flood of the
    whole component would take as many expansions as its diameter."""
    usable = link & alive[None, :]

    def expand(carry):
        reach, _ = carry
        more = reach | (alive & (usable & reach[None, :]).any(axis=1))
        return more, (more != reach).any()

    def going(carry):
        reach, changed = carry
        return changed & (target & ~reach).any()

    reach, _ = jax.lax.while_loop(going, expand, (detector, jnp.bool_(True)))
    return reach


def _hold_back(old: jax.Array, new: jax.Array, mover: jax.Array, held: jax.Array) -> jax.Array:
    """Movers that stay put: the unreached ``held``, then every mover sent onto a seat a
    held one keeps, until none is added."""
    def grow(carry):
        held, _ = carry
        taken = (held[None, :] & (new[:, None] == old[None, :])).any(axis=1)
        more = held | (mover & taken)
        return more, (more != held).any()

    # Nobody unreached (nearly every step): no pass at all over the (n, n) seats.
    held, _ = jax.lax.while_loop(lambda c: c[1], grow, (held, held.any()))
    return held


def _rebuild(tables: Tables, seat: jax.Array) -> list:
    """The grids of a trial whose UAVs sit on ``seat``."""
    level, pos = seat >> 24, seat & ((1 << 24) - 1)
    ids = jnp.arange(seat.shape[0], dtype=tables.leaf_id.dtype)
    grids = []
    for lv in range(1, tables.levels + 1):
        shape = tables.exists[lv - 1].shape
        flat = jnp.full(int(np.prod(shape)), -1, ids.dtype)
        flat = flat.at[jnp.where(level == lv, pos, flat.shape[0])].set(ids, mode="drop")
        grids.append(flat.reshape(shape))
    return grids


class HeardSortie(NamedTuple):
    """Per trial: :class:`mcres.engine.mission.Sortie`'s fields and the radio's counts."""

    n_failures: jax.Array
    n_events: jax.Array
    lost: jax.Array
    loss_time: jax.Array
    coverage_s: jax.Array
    qoc_s: jax.Array
    coverage_at: jax.Array
    quality_at: jax.Array
    moves: jax.Array
    n_undetected: jax.Array  # int32 failures nobody was linked to at their detection time
    n_movers: jax.Array  # int32 movers the rules sent, over the sortie
    n_unreached: jax.Array  # int32 of them the news never reached


class _Carry(NamedTuple):
    """One batch of sorties between time points (a leading trial axis on every field)."""

    grids: list
    happened: jax.Array  # (n,) failed in truth by now
    seen: jax.Array  # (n,) failures whose detection time has come (detected or not)
    known: jax.Array  # (n,) failures detected so far: what the rules know
    t: jax.Array
    cov: jax.Array  # covered and quality weight in truth since the last point
    qual: jax.Array
    cov_s: jax.Array
    qual_s: jax.Array
    lost: jax.Array
    loss_time: jax.Array
    cov_at: jax.Array
    qual_at: jax.Array
    steps: jax.Array
    events: jax.Array
    moves: jax.Array
    undetected: jax.Array
    movers: jax.Array
    unreached: jax.Array


def _fresh(tables: Tables, size: int, grid: jax.Array, duration) -> _Carry:
    """A batch of sorties at ``t = 0``: the fresh fleet, nothing failed."""
    n, total = tables.n, tables.total_weight
    top = total * 2 ** (tables.levels - 1)
    f32, i32 = jnp.float32, jnp.int32
    zeros = jnp.zeros((size, n), bool)
    count = jnp.zeros(size, i32)
    return _Carry(
        grids=jax.vmap(lambda _: _start(tables, jnp.zeros(n, bool)))(jnp.arange(size)),
        happened=zeros, seen=zeros, known=zeros, t=jnp.zeros(size, f32),
        cov=jnp.full(size, total, i32), qual=jnp.full(size, top, i32),
        cov_s=jnp.zeros(size, f32), qual_s=jnp.zeros(size, f32), lost=jnp.zeros(size, bool),
        loss_time=jnp.full(size, duration, f32),
        cov_at=jnp.full((size,) + grid.shape, total, i32),
        qual_at=jnp.full((size,) + grid.shape, top, i32), steps=count, events=count,
        moves=jnp.zeros((size, 3), i32), undetected=count, movers=count, unreached=count)


def _link(links: RadioLinks, range_m, seat: jax.Array) -> jax.Array:
    """One trial's (n, n) links from its seats: float32 distances where they decide every
    link as the reference does (``links.exact``, the same for every trial: a branch taken,
    not both), else the host's table, gathered."""
    def by_table(seat):
        offset = np.cumsum([0] + [g.shape[0] for g in links.geometry])
        level, pos = seat >> 24, seat & ((1 << 24) - 1)
        start = jnp.asarray(offset[:-1], jnp.int32)[jnp.clip(level - 1, 0, len(offset) - 2)]
        flat = jnp.where(seat >= 0, start + pos, int(offset[-1]))
        return links.table[flat[:, None], flat[None, :]]

    return jax.lax.cond(links.exact, lambda seat: _links(node_positions(links.geometry, seat),
                                                         range_m), by_table, seat)


def _detect(links: RadioLinks, range_m, n: int, grids: list, alive, now_detected):
    """One trial at a time point: the seats, the links, the failures detected now (those an
    alive UAV is linked to) and their detectors."""
    seat = seats(grids, n)
    link = _link(links, range_m, seat)
    detected = now_detected & (link & alive[None, :]).any(axis=1)
    detector = alive & (link & detected[None, :]).any(axis=1)
    return seat, link, detected, detector


def _settle(tables: Tables, old, grids, new_grids, known, link, alive, detector, ran):
    """One trial after the rules: the grids with every unreached mover (and any held back
    behind one) where it was; the movers and the unreached among them."""
    new = seats(new_grids, tables.n)
    mover = ran & ~known & (new != old)
    # A mover that has failed (undetected) is never reached: no reason to flood for it.
    unreached = mover & ~_reach(link, alive, detector, mover & alive)
    final = jnp.where(_hold_back(old, new, mover, unreached), old, new)
    kept = [jnp.where(ran, g, h) for g, h in zip(_rebuild(tables, final), grids)]
    return kept, mover.sum(dtype=jnp.int32), unreached.sum(dtype=jnp.int32)


def _judge(tables: Tables, grids: list, gone):
    """One trial's outcome with the UAVs ``gone`` taken out of its grids."""
    return _finish(tables, gone, remove_failed(tables, grids, gone), jnp.zeros(3, jnp.int32))


def _truth_after(tables: Tables, grid, c: _Carry, now, truth) -> dict:
    """The fields a time point at ``now`` sets from the truth after it (a batch): the
    interval since the last point integrated, the grid times from ``now`` on sampled."""
    total = tables.total_weight
    top = total * 2 ** (tables.levels - 1)
    span = (now - c.t).astype(jnp.float32)
    later = grid[None, :] >= now[:, None]
    return dict(
        t=now, cov=truth.covered_weight, qual=truth.quality_weight,
        cov_s=c.cov_s + (total - c.cov).astype(jnp.float32) * span,
        qual_s=c.qual_s + (top - c.qual).astype(jnp.float32) * span,
        cov_at=jnp.where(later, truth.covered_weight[:, None], c.cov_at),
        qual_at=jnp.where(later, truth.quality_weight[:, None], c.qual_at))


def _upcoming(c: _Carry, times, det):
    """Each trial's next failure time and next detection time (inf: none left)."""
    inf = jnp.float32(jnp.inf)
    return jnp.where(c.happened, inf, times).min(axis=1), jnp.where(c.seen, inf, det).min(axis=1)


def heard_sorties(tables: Tables, links: RadioLinks, range_m, delay, times: jax.Array,
                  duration, grid: jax.Array) -> HeardSortie:
    """A batch of sorties whose UAVs fail at ``times`` (B, n) (+inf: never), their failures
    learnt over radio links of ``range_m`` after ``delay`` seconds (module docstring)."""
    n, total = tables.n, tables.total_weight
    top = total * 2 ** (tables.levels - 1)
    f32, i32 = jnp.float32, jnp.int32
    size = times.shape[0]
    inf = jnp.float32(jnp.inf)
    times = jnp.where(times <= duration, times, inf)
    det = jnp.where(times + delay <= duration, times + delay, inf)

    judge = partial(_judge, tables)

    upcoming = partial(_upcoming, times=times, det=det)

    def pending(c: _Carry) -> jax.Array:
        return jnp.minimum(*upcoming(c)) < inf

    def failing(c: _Carry):
        """Trials whose next time point is a failure before any detection, and its time."""
        failure_at, detection_at = upcoming(c)
        return failure_at < detection_at, failure_at

    def failure(c: _Carry) -> _Carry:
        """A time point without a detection: the failure is a hole in truth, no rule runs
        (what :func:`step` does there, without its links, rules and settling)."""
        go, now = failing(c)
        happened = c.happened | (times <= now[:, None])
        truth = jax.vmap(judge)(c.grids, happened)
        return masked_step(go, c._replace(happened=happened, steps=c.steps + 1,
                                          **_truth_after(tables, grid, c, now, truth)), c)

    def step(c: _Carry) -> _Carry:
        # Half of a sortie's time points are failures whose detection comes later: the batch
        # passes them first, by themselves, so that the links and the rules below run where
        # a detection is due in nearly every sortie of the batch.
        c = jax.lax.while_loop(lambda c: failing(c)[0].any(), failure, c)
        go = pending(c)
        now = jnp.minimum(*upcoming(c))
        happened = c.happened | (times <= now[:, None])
        now_detected = ~c.seen & (det == now[:, None]) & go[:, None]
        seen = c.seen | now_detected
        seat, link, detected, detector = jax.vmap(partial(_detect, links, range_m, n))(
            c.grids, ~happened, now_detected)
        known = c.known | detected
        ran = detected.any(axis=1)
        new_grids, out = advance_batch(tables, c.grids, known)
        grids, movers, unreached = jax.vmap(partial(_settle, tables))(
            seat, c.grids, new_grids, known, link, ~happened, detector, ran)
        truth = jax.vmap(judge)(grids, happened)
        settled = jax.vmap(judge)(grids, seen)
        event = now_detected.any(axis=1)
        lost_now = event & ~settled.success
        new = _Carry(
            grids=grids, happened=happened, seen=seen, known=known,
            lost=c.lost | lost_now, loss_time=jnp.where(lost_now & ~c.lost, now, c.loss_time),
            steps=c.steps + 1, events=c.events + event,
            moves=c.moves + jnp.where(ran[:, None], out.moves, 0),
            undetected=c.undetected + (now_detected & ~detected).sum(axis=1, dtype=i32),
            movers=c.movers + movers, unreached=c.unreached + unreached,
            **_truth_after(tables, grid, c, now, truth))
        return masked_step(go, new, c)

    start = _fresh(tables, size, grid, duration)
    # At most two time points per UAV (its failure, its detection): the loop's fixed bound.
    # It never cuts a trial short: a loop step takes one detection time of every trial, so a
    # trial with D of them ends within D + 1 steps (the last passes failures detected past
    # the end), and one that reaches 2 n points has n detections and no such failure: it
    # ends at step n, when every other trial has ended too.
    end = jax.lax.while_loop(lambda c: pending(c).any() & (c.steps.max() < 2 * n), step, start)
    tail = (duration - end.t).astype(f32)
    return HeardSortie(
        n_failures=(times <= duration).sum(axis=1, dtype=i32), n_events=end.events,
        lost=end.lost, loss_time=end.loss_time,
        coverage_s=(end.cov_s + (total - end.cov).astype(f32) * tail) / total,
        qoc_s=(end.qual_s + (top - end.qual).astype(f32) * tail) / top,
        coverage_at=end.cov_at, quality_at=end.qual_at, moves=end.moves,
        n_undetected=end.undetected, n_movers=end.movers, n_unreached=end.unreached)


#: Sorties per event loop over radio links: each step holds a batch's (n, n) link masks and
#: distances, which outgrow the caches at 128 or 256 sorties of UH (CHANGELOG).
RADIO_BATCH = 64


@partial(jax.jit, static_argnames=("fail", "batch"))
def run_heard_sorties(tables: Tables, links: RadioLinks, range_m, delay, ftables, params: dict,
                      key: jax.Array, index: jax.Array, duration, mtbf, grid: jax.Array, *,
                      fail, batch: int = RADIO_BATCH) -> HeardSortie:
    """:func:`mcres.engine.mission.run_sorties` over radio links: the same trials (the same
    lifetimes and ``t = 0`` batch), in batches of ``batch`` trials."""
    _, times = trial_times(key, index, ftables, params, fail, duration, mtbf)
    size = index.shape[0]
    step = batch_step(size, batch)
    out = jax.lax.map(lambda t: heard_sorties(tables, links, range_m, delay, t, duration, grid),
                      times.reshape((size // step, step) + times.shape[1:]))
    return jax.tree.map(lambda x: x.reshape((size,) + x.shape[2:]), out)


@cache
def heard_sorties_on(mesh: Mesh, fail):
    """:func:`run_heard_sorties` over the devices of ``mesh``, with the same arguments
    (:func:`mcres.engine.mission.split_trials`)."""
    return split_trials(mesh, partial(run_heard_sorties, fail=fail), 11, 7)
