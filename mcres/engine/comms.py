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

from ..transits.classes import MoverTables, decode, level_codes
from ..util.arrays import power_of_two
from .failures import failure_phase_index
from .rules import Outcome, _finish
from .tables import Tables

#: Hop count of a UAV the news never reaches (above any real count: at most n - 1).
UNREACHED = np.iinfo(np.int32).max // 2


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class CommsTables:
    neighbours: jax.Array  # (n, K) int32 ids linked to each UAV on the level-1 circles, -1 pad


def squares(xyz: np.ndarray) -> np.ndarray:
    """Host: ``(m, m)`` squared distances between points ``(m, 3)``, by the reference's
    operations elementwise (``dx*dx + dy*dy + dz*dz``), in the points' dtype."""
    d = [xyz[:, None, k] - xyz[None, :, k] for k in range(3)]
    return d[0] * d[0] + d[1] * d[1] + d[2] * d[2]


def neighbour_table(packing, vehicle, range_m: float, width: int | None = None) -> np.ndarray:
    """Host: ``(n, K)`` ids of the UAVs linked to each one on the fresh fleet's circles,
    ascending, padded with -1 to ``width`` columns (default: a power of two that fits)."""
    x, y = packing.centers(1).T
    z = np.full_like(x, vehicle.base_altitude)
    # Squares compared in float64, as the reference compares them.
    near = squares(np.column_stack([x, y, z])) <= range_m * range_m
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


def recover_heard(tables: Tables, ct: CommsTables, failed: jax.Array, recover,
                  planned_too: bool = False) -> tuple:
    """A batch ``failed`` (B, n) through detection, the rules (``recover``: the strategy's, on
    the detected failures) and relay: the outcomes in truth and the radio's :class:`Heard`
    (and with ``planned_too`` the rules' planned outcomes)."""
    detected, detector, hops = jax.vmap(partial(relay, ct))(failed)
    planned = recover(tables, detected)
    out, counts = jax.vmap(partial(heard_outcome, tables))(failed, planned, detected, hops)
    heard = Heard(detected, detector, hops, *counts)
    return (out, heard, planned) if planned_too else (out, heard)


def reached_codes(movers: MoverTables, planned: Outcome, failed, hops) -> tuple:
    """One trial: per level ``l >= 2`` the class code of the mover over each cell that the
    news reaches (-1 elsewhere: no mover, an unreached one or one that failed unnoticed),
    and its hop count (0 elsewhere)."""
    codes, at = [], []
    for k, occupant in enumerate(planned.occupant):
        uav = occupant.ravel()[movers.pos[k]].astype(jnp.int32)
        safe = jnp.maximum(uav, 0)
        heard = (uav >= 0) & (hops[safe] < UNREACHED) & ~failed[safe]
        codes.append(jnp.where(heard, level_codes(movers, k, occupant), -1))
        at.append(jnp.where(heard, hops[safe], 0))
    return tuple(codes), tuple(at)


@partial(jax.jit, static_argnames=("fail", "recover", "batch", "phase_grid", "random_phase"))
def run_heard(tables: Tables, ct: CommsTables, ftables, params: dict, key: jax.Array,
              index: jax.Array, movers: MoverTables | None = None, row0=0, *, fail, recover,
              batch: int = 32, phase_grid: int = 0, random_phase: bool = False) -> dict:
    """The trials ``index`` (one chunk) over the radio: per trial the outcome in truth and
    the radio's counts. Trial ``t`` draws the failures a plain run draws
    (``fold_in(key, t)``). Traced tables: a sweep over the range compiles once per table
    width (:func:`neighbour_table` takes a fixed one).

    With ``movers``, also what the transit times need (:func:`heard_times`): per level the
    reached movers' class codes and hop counts (``"codes"``, ``"hops"``) and each trial's
    failure phase index (``"row"``: the plain run's draw with ``random_phase``, else
    ``row0``)."""
    keys = jax.vmap(partial(jax.random.fold_in, key))(index)
    failed = jax.vmap(lambda k: fail(k, ftables, params))(keys)
    size = index.shape[0]
    step = min(batch, size)
    while size % step:
        step //= 2

    def one_batch(failed):
        out, heard, planned = recover_heard(tables, ct, failed, recover, planned_too=True)
        rows = {"success": out.success, "covered_weight": out.covered_weight,
                "n_failed": out.n_failed, "n_undetected": heard.n_undetected,
                "n_movers": heard.n_movers, "n_unreached": heard.n_unreached,
                "max_hops": heard.max_hops}
        if movers is not None:
            rows["codes"], rows["hops"] = jax.vmap(partial(reached_codes, movers))(
                planned, failed, heard.hops)
        return rows

    rows = jax.lax.map(one_batch, failed.reshape((size // step, step) + failed.shape[1:]))
    rows = jax.tree.map(lambda x: x.reshape((size,) + x.shape[2:]), rows)
    if movers is not None:
        rows["row"] = (jax.vmap(partial(failure_phase_index, phase_grid=phase_grid))(keys)
                       if random_phase else jnp.full(size, row0, jnp.int32))
    return rows


def hop_schedule(motion, delay: float, hop_latency: float, size: int):
    """Host: per hop count ``h < size`` the break-off time ``b = delay + h * hop_latency``
    (s, float64) and the phase steps on the grid by then, ``rint(omega_l b N / 2 pi) mod N``,
    per level (row ``l - 1``; ``omega_l = v / r_l``). Level 1's steps move a mover's break-off
    row of the arrival tables, a destination level's steps its phase reference seen from the
    break-off, each **quantised to the grid** as :mod:`mcres.transits.sortie` quantises the
    reference (the engine's tables exist only at grid phases)."""
    N = motion.phase_grid
    breaks = delay + np.arange(size, dtype=np.float64) * hop_latency
    omega = motion.speed / np.asarray(motion.radius, dtype=np.float64)
    steps = np.rint(omega[:, None] * breaks[None, :] * N / (2 * np.pi)).astype(np.int64) % N
    return breaks, steps.astype(np.int32)


def trial_heard_times(pool, index, lookup, codes: tuple, hops: tuple, row, breaks, steps, *,
                      phase_grid: int, speed: float):
    """One trial's recovery time (ms, from the failure) and distance (dm) over the radio.

    A mover ``h`` hops from the detectors breaks off at ``breaks[h]``, level 1's phase then
    ``steps[0, h]`` grid steps past the failure phase ``row``; its flight time for a
    destination reference ``p`` (relative to ``t = 0``) is its class row's value at column
    ``p + steps[l - 1, h]``. Per level: the reference that minimises the latest arrival
    ``b + T`` (the first on ties), as SPEC 6 has the movers choose it.
    """
    N = phase_grid
    grid = jnp.arange(N)
    latest, distance, missing = jnp.float32(0), jnp.int32(0), jnp.bool_(False)
    for k, (code, h) in enumerate(zip(codes, hops)):
        valid = code >= 0
        _, q, cx, cy = decode(jnp.maximum(code, 0))
        c = lookup[k, jnp.clip((cx - 1) // 2, 0, lookup.shape[1] - 1),
                   jnp.clip((cy - 1) // 2, 0, lookup.shape[2] - 1)]
        quarter = q * (N // 4)  # a quarter-turned class turns both phases by pi / 2
        r = (row + steps[0, h] - quarter) % N
        slot = jnp.where(c >= 0, index[jnp.maximum(c, 0), r], -1)
        off = (steps[k + 1, h] - quarter) % N
        # The pool holds each row twice along psi: columns off .. off + N - 1 are one slice.
        flight = pool[jnp.maximum(slot, 0)[:, None], off[:, None] + grid[None, :]]
        worst = jnp.where(valid[:, None], breaks[h][:, None] + flight, 0).max(axis=0)
        least = worst.min()
        best = jnp.where(worst == least, grid, N).min() % N
        metres = speed * flight[jnp.arange(code.shape[0]), best]
        distance += jnp.where(valid, jnp.round(metres * 10).astype(jnp.int32), 0).sum()
        latest = jnp.maximum(latest, jnp.where(valid.any(), least, 0))
        missing |= (valid & (slot < 0)).any()
    return jnp.round(latest * 1000).astype(jnp.int32), distance, missing


@partial(jax.jit, static_argnames=("phase_grid", "batch"))
def heard_times(pool, index, lookup, codes: tuple, hops: tuple, row, breaks, steps, *,
                phase_grid: int, speed: float, batch: int = 32) -> dict:
    """:func:`trial_heard_times` over a chunk (the rows of :func:`run_heard` with movers),
    a batch of trials at a time (each mover reads a whole row of the phase grid)."""
    size = row.shape[0]
    step = min(batch, size)
    while size % step:
        step //= 2
    one = partial(trial_heard_times, pool, index, lookup, breaks=breaks.astype(jnp.float32),
                  steps=steps, phase_grid=phase_grid, speed=speed)
    split = lambda x: x.reshape((size // step, step) + x.shape[1:])  # noqa: E731
    out = jax.lax.map(lambda a: jax.vmap(one)(*a), (jax.tree.map(split, codes),
                                                    jax.tree.map(split, hops), split(row)))
    ms, dm, missing = (x.reshape(size) for x in out)
    return {"recovery_ms": ms, "distance_dm": dm, "missing": missing}
