"""In-phase transitions (SPEC 6): when every moving UAV arrives, and how far it flies.

The model
---------
The UAVs of level ``l`` circle counter-clockwise at speed ``v`` in phase: a UAV over a cell
with centre ``c`` is at ``c + r_l (cos phi, sin phi)`` with heading ``phi + pi/2`` and
``phi = phi_l(t) = psi_l + (v / r_l) t``. Failures happen at ``t = 0``, when level 1 is at
phase ``phi_0``. The rules (SPEC 3) say where each UAV ends; a UAV that ends above level 1
(a *mover*; moves always go up, so nobody else moves) flies once, from its break-off pose on
its level-1 circle at ``t = 0`` along one Dubins airplane path
(:func:`mcres.dubins.airplane_path_length`) to a join-in pose tangent to its destination
circle, and joins at the phase the destination level has when it gets there.

Arrival. Joining at phase ``theta`` means arriving at ``T = r_l (theta - psi_l) / v``; the path
of length ``D(theta)`` fits when ``D(theta) <= v T``. The arrival is the earliest fitting
``T > 0``, found on a grid: ``theta`` is sampled at ``phase_grid * OVERSAMPLE`` points per turn,
unrolled over as many turns as it takes; at the first sample where the path fits, the
crossing of ``r_l (theta - psi_l) - D(theta)`` is refined by linear interpolation from the
sample before, and kept if the exact length fits there (to within ``FIT_TOLERANCE``, 10 ppm,
and 1 mm: float32 round-off), else the sample is used. So every
arrival is feasible and in phase by construction, and it is at most one grid step (``2 pi /
(phase_grid * OVERSAMPLE)`` of the destination's phase) later than the exact earliest
crossing, unless the path fits only inside a window narrower than one grid step.

Slack. At an exact crossing ``D = v T``. Otherwise (the refinement's residual, or where
``D`` jumps) the excess ``v T - D`` is flown off by stretching the path's climb over the same
ground track: a shallower climb with a level stretch in the low-altitude case, a wider
helix in the high-altitude case, a longer extra arc in the medium case (the three knobs
Owen, Beard & McLain use to fit a required length). The distance flown is ``v T``.

Phase reference. Everyone starts at level 1, so every destination level is empty at ``t = 0``:
its movers choose ``psi_l`` among the ``phase_grid`` values ``2 pi m / phase_grid`` to minimise
their latest arrival (ties: the smallest ``m``). Recovery time is the latest arrival over all
levels (0 without movers); distance is the sum of ``v T`` over the movers.

The engine
----------
A mover's arrival depends only on its destination level, the offset from its leaf's centre
to its destination's centre (a lattice vector of half leaf sides, odd in both coordinates),
``phi_0`` and ``psi``. Turning the offset by a quarter turn and both phases by ``pi/2`` turns
the whole picture, so every offset maps to one *class* with both coordinates positive. For
each class a trial needs, the host tabulates ``T`` once over (``phi_0``, ``psi``): rows are the
``phase_grid`` failure phases (random phase) or the four quarter turns of the fixed one, and
columns the ``psi`` grid. Classes are tabulated lazily, the first time a chunk meets them, and
a trial then costs only gathers: per level, the maximum of its movers' rows (duplicates of a
class share a row and are dropped first), its argmin over ``psi``, and the movers' times there.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .dubins import airplane_path, airplane_path_length, CASES, WORDS

#: Join phases sampled per turn, per value of the phase grid (see the module docstring).
OVERSAMPLE = 2
#: A path fits the time available to within this relative shortfall (and 1 mm): float32
#: round-off at an exact crossing must not decide between the crossing and the next sample.
FIT_TOLERANCE = 1e-5
#: ``fold_in`` salt of a trial's random failure phase (the failures use the trial key itself).
PHASE_SALT = 0x7068
#: Bits of one offset coordinate in a class code (offsets stay below 5 * 2^(L-1) <= 640).
_COORD_BITS = 12


@dataclass(frozen=True)
class Motion:
    """The numbers a transition depends on (metres, seconds, radians; index ``l-1`` is level ``l``)."""

    speed: float
    turn_radius: float
    climb: float
    leaf_side: float
    radius: tuple[float, ...]
    altitude: tuple[float, ...]
    phase_grid: int
    failure_phase: float | None  # None: random per trial among the grid values

    @classmethod
    def of(cls, config, leaf_side: float) -> "Motion":
        v, t, L = config.vehicle, config.transitions, config.packing.levels
        return cls(
            speed=v.speed, turn_radius=v.min_turn_radius, climb=math.radians(v.max_climb_deg),
            leaf_side=leaf_side,
            radius=tuple(v.min_loiter_radius * 2.0**k for k in range(L)),
            altitude=tuple(v.base_altitude * 2.0**k for k in range(L)),
            phase_grid=t.phase_grid, failure_phase=t.failure_phase)

    def turns(self, level: int) -> int:
        """Turns of join phase that reach a fit for every class of destination ``level``.

        Offsets stay below ``5 * 2^(l-1)`` half leaf sides per axis (see ClassTables); a
        shortest Dubins path is at most the distance plus ``4 pi R``.
        """
        reach = math.hypot(1, 1) * 5 * 2 ** (level - 1) * self.leaf_side / 2
        flat = reach + self.radius[0] + self.radius[level - 1] + 4 * math.pi * self.turn_radius
        dz = self.altitude[level - 1] - self.altitude[0]
        longest = max(math.hypot(flat, dz), dz / math.sin(self.climb))
        return _bucket(2 + math.ceil(longest / (2 * math.pi * self.radius[level - 1])))

    @property
    def phases(self) -> np.ndarray:
        """The ``psi`` grid (and the random failure phases), radians."""
        return 2 * np.pi * np.arange(self.phase_grid) / self.phase_grid

    @property
    def row_phases(self) -> np.ndarray:
        """The failure phases of a class table's rows (see the module docstring)."""
        if self.failure_phase is None:
            return self.phases
        return self.failure_phase - np.pi / 2 * np.arange(4)


# --- arrivals on the host: a batch of (start pose, destination circle) items ---------------


def _join_poses(centre, radius, altitude, theta):
    """Poses ``[..., 4]`` tangent to circles (counter-clockwise) at phases ``theta``."""
    x = centre[..., 0] + radius * jnp.cos(theta)
    y = centre[..., 1] + radius * jnp.sin(theta)
    zero = jnp.zeros_like(x)
    return jnp.stack([x, y, zero + altitude, zero + theta + jnp.pi / 2], axis=-1)


@partial(jax.jit, static_argnames=("samples",))
def _lengths(start, centre, radius, altitude, turn_radius, climb, *, samples):
    """``D[b, j]``: path length of item ``b`` to its circle at phase ``2 pi j / samples``."""
    theta = 2 * jnp.pi * jnp.arange(samples, dtype=jnp.float32) / samples
    col = lambda x: x[:, None]  # noqa: E731
    join = _join_poses(centre[:, None, :], col(radius), col(altitude), theta[None, :])
    return airplane_path_length(start[:, None, :], join, turn_radius, climb)


@partial(jax.jit, static_argnames=("n_phase", "turns"))
def _arrivals(start, centre, radius, altitude, D, turn_radius, climb, speed, *, n_phase, turns):
    """Arrival ``T[b, m]`` (s), path length (m) and join phase for ``psi = 2 pi m / n_phase``.

    ``D`` from :func:`_lengths`; ``turns`` must cover ``2 pi`` plus the longest path (in
    phase) plus one sample, so that every ``psi`` meets a fitting sample.
    """
    S = D.shape[1]
    col = lambda x: x[:, None]  # noqa: E731
    theta = 2 * jnp.pi * jnp.arange(S * turns, dtype=jnp.float32) / S
    # Fitting at theta means g(theta) = r theta - D(theta) >= r psi. Samples before psi never
    # fit (D > 0), so the first fitting sample is where the running maximum of g reaches r psi.
    g = col(radius) * theta - jnp.tile(D, (1, turns))
    reach = jax.lax.cummax(g, axis=1)
    psi = 2 * jnp.pi * jnp.arange(n_phase, dtype=jnp.float32) / n_phase
    target = col(radius) * psi
    j1 = jax.vmap(jnp.searchsorted)(reach, target)
    j0 = j1 - 1
    h0 = jnp.take_along_axis(g, j0, axis=1) - target
    h1 = jnp.take_along_axis(g, j1, axis=1) - target
    t0, t1 = theta[j0], theta[j1]
    mid = t0 + (t1 - t0) * (-h0) / (h1 - h0)
    join = _join_poses(centre[:, None, :], col(radius), col(altitude), mid)
    d_mid = airplane_path_length(start[:, None, :], join, turn_radius, climb)
    fits = d_mid <= col(radius) * (mid - psi) + FIT_TOLERANCE * d_mid + 1e-3
    join_phase = jnp.where(fits, mid, t1)
    length = jnp.where(fits, d_mid, jnp.take_along_axis(D, j1 % S, axis=1))
    return col(radius) * (join_phase - psi) / speed, length, join_phase


def _bucket(turns: int) -> int:
    """Turns rounded up to a power of two: programs compiled for one search serve the next."""
    return 1 << (turns - 1).bit_length()


#: The airplane path of each flight, jitted (eager, its many small ops compile one by one).
_airplane_path = jax.jit(airplane_path)


def arrivals(motion: Motion, start, centres, levels, turns: int | None = None,
             batch: int = 256):
    """Arrival times ``(B, N)`` (s), path lengths (m) and join phases of ``B`` items, per
    ``psi`` of the grid: item ``b`` flies from pose ``start[b]`` (x, y, z, heading) to the
    level-``levels[b]`` circle around ``centres[b]`` (x, y), in any common frame.

    Items go in batches of one fixed size, and ``turns`` (join phases are searched over that
    many turns; None: enough for the batch at hand) is static, so an item's result does not
    depend on the other items of its batch: float programs of one shape are the same program.
    """
    start = np.atleast_2d(np.asarray(start, np.float64))
    centres = np.atleast_2d(np.asarray(centres, np.float64))
    levels = np.broadcast_to(np.asarray(levels), (len(centres),))
    start = np.broadcast_to(start, (len(centres), 4))
    radius = np.asarray(motion.radius)[levels - 1]
    altitude = np.asarray(motion.altitude)[levels - 1]
    N = motion.phase_grid
    out = [], [], []
    for lo in range(0, len(centres), batch):
        hi = min(len(centres), lo + batch)
        pad = lambda x: np.concatenate([x[lo:hi], np.repeat(x[hi - 1:hi], batch - (hi - lo), 0)])  # noqa: E731
        args = tuple(jnp.asarray(pad(x), jnp.float32) for x in (start, centres, radius, altitude))
        fixed = (jnp.float32(motion.turn_radius), jnp.float32(motion.climb))
        D = _lengths(*args, *fixed, samples=N * OVERSAMPLE)
        need = turns
        if need is None:
            need = _bucket(2 + math.ceil(float(jnp.max(jnp.max(D, axis=1) / args[2])) / (2 * math.pi)))
        T, length, phase = _arrivals(*args, D, *fixed, jnp.float32(motion.speed), n_phase=N,
                                     turns=need)
        for acc, x in zip(out, (T, length, phase)):
            acc.append(np.asarray(x)[: hi - lo])
    return tuple(np.concatenate(x) if x else np.zeros((0, N), np.float32) for x in out)


def break_off(motion: Motion, phi0) -> np.ndarray:
    """Break-off poses ``[..., 4]`` on a level-1 circle around the origin at phases ``phi0``."""
    phi0 = np.asarray(phi0, dtype=np.float64)
    r, h = motion.radius[0], motion.altitude[0]
    return np.stack([r * np.cos(phi0), r * np.sin(phi0), np.full_like(phi0, h),
                     phi0 + np.pi / 2], axis=-1)


# --- class codes: what the engine computes per mover ---------------------------------------


def quarter_turn(dx, dy):
    """The quarter turn ``q`` and positive offset ``(cx, cy)`` with ``(dx, dy) = R^q (cx, cy)``.

    ``R`` is the counter-clockwise quarter turn ``(x, y) -> (-y, x)``; ``dx, dy`` are odd, so
    never zero, and exactly one ``q`` puts the offset in the positive quadrant. Works on numpy
    and JAX integer arrays alike.
    """
    xp = jnp if isinstance(dx, jax.Array) else np
    q = xp.where(dx > 0, xp.where(dy > 0, 0, 3), xp.where(dy > 0, 1, 2))
    cx = xp.where(q == 0, dx, xp.where(q == 1, dy, xp.where(q == 2, -dx, -dy)))
    cy = xp.where(q == 0, dy, xp.where(q == 1, -dx, xp.where(q == 2, -dy, dx)))
    return q, cx, cy


def encode(level, q, cx, cy):
    """One int32 per mover: level, positive offset (half leaf sides) and quarter turn."""
    return (((level << _COORD_BITS) + cx) << _COORD_BITS | cy) << 2 | q


def decode(code):
    """The inverse of :func:`encode`: ``(level, q, cx, cy)``."""
    mask = (1 << _COORD_BITS) - 1
    return code >> (2 + 2 * _COORD_BITS), code & 3, (code >> (2 + _COORD_BITS)) & mask, (code >> 2) & mask


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class MoverTables:
    """Static arrays to find the movers in the engine's final occupant grids."""

    pos: tuple  # per level l >= 2: (C_l,) flat quadtree-major index of every existing cell
    cx: tuple  # per level l >= 2: (C_l,) int32 cell centres, half leaf sides from the origin
    cy: tuple
    leaf_x: jax.Array  # (n,) int32 leaf centres, half leaf sides
    leaf_y: jax.Array
    levels: int = field(metadata=dict(static=True))


def build_mover_tables(packing, tables) -> MoverTables:
    """Where every level-``l`` cell sits in the engine's grids, and its lattice centre."""
    pos, cx, cy = [], [], []
    for level in range(2, packing.levels + 1):
        ij = packing.cells[level - 1]
        cols = packing.grid_shape(level)[1]
        to_quad = np.asarray(tables.to_quad[level - 1])
        pos.append(jnp.asarray(to_quad[ij[:, 1] * cols + ij[:, 0]].astype(np.int32)))
        scale = 2 ** (level - 1)
        cx.append(jnp.asarray(((2 * ij[:, 0] + 1) * scale).astype(np.int32)))
        cy.append(jnp.asarray(((2 * ij[:, 1] + 1) * scale).astype(np.int32)))
    leaves = packing.cells[0]
    return MoverTables(tuple(pos), tuple(cx), tuple(cy),
                       jnp.asarray((2 * leaves[:, 0] + 1).astype(np.int32)),
                       jnp.asarray((2 * leaves[:, 1] + 1).astype(np.int32)), packing.levels)


def level_codes(mt: MoverTables, k: int, occupant: jax.Array) -> jax.Array:
    """Level ``k + 2``: the class code of the UAV over each cell, -1 where none (one trial,
    from that level's occupant grid)."""
    uav = occupant.ravel()[mt.pos[k]].astype(jnp.int32)
    safe = jnp.maximum(uav, 0)
    q, cx, cy = quarter_turn(mt.cx[k] - mt.leaf_x[safe], mt.cy[k] - mt.leaf_y[safe])
    return jnp.where(uav >= 0, encode(k + 2, q, cx, cy), -1)


def offset_width(level: int) -> int:
    """Values of ``(c - 1) // 2`` a positive offset coordinate ``c`` can take at ``level``.

    A UAV's container at level ``l`` (the level-``l`` cell it is in) is its leaf's ancestor
    shifted by at most 2 cells per axis: a lend shifts it by one cell at most once per level (a
    cell that borrowed holds one UAV, so it cannot lend), and the shift of the level below
    halves to at most one cell going up. The leaf centre lies within ``2^(l-1) - 1`` half leaf
    sides of its ancestor's centre, so ``|offset| <= 5 * 2^(l-1) - 1`` half leaf sides.
    """
    return 5 * 2 ** (level - 2)


def distinct_first(codes: jax.Array, level: int) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The distinct valid codes first (then -1), how many movers share each, and how many
    distinct codes there are.

    A level's codes come from a small key space (quarter turn and positive offset, see
    :func:`offset_width`): where it is smaller than a sort of the level's cells would cost, a
    histogram over it does the job (big areas); otherwise one sort and a scatter.
    """
    size = codes.shape[0]
    width = offset_width(level)
    keys = width * width * 4
    if keys < size * max(1, size.bit_length()):
        _, q, cx, cy = decode(jnp.maximum(codes, 0))
        key = (((cx - 1) // 2) * width + (cy - 1) // 2) * 4 + q
        many = jnp.zeros(keys, jnp.int32).at[jnp.where(codes >= 0, key, keys)].add(1, mode="drop")
        k = np.arange(keys)
        every = encode(level, k % 4, 2 * (k // 4 // width) + 1, 2 * (k // 4 % width) + 1)
        present = many > 0
        slot = jnp.where(present, jnp.cumsum(present) - 1, keys)
        distinct = jnp.full(keys, -1, codes.dtype).at[slot].set(jnp.asarray(every, codes.dtype),
                                                                 mode="drop")
        return distinct, jnp.zeros(keys, jnp.int32).at[slot].set(many, mode="drop"), present.sum()
    s = jnp.sort(codes)[::-1]  # valid codes (>= 0) first, equal codes adjacent
    at = jnp.arange(size)
    first = (s >= 0) & jnp.concatenate([jnp.ones(1, bool), s[1:] != s[:-1]])
    # A run ends where the next one starts (or where the valid codes end).
    end = jnp.where(first, at, jnp.where(s >= 0, size, (s >= 0).sum()))
    next_start = jax.lax.cummin(jnp.concatenate([end[1:], jnp.full(1, (s >= 0).sum())]), reverse=True)
    slot = jnp.where(first, jnp.cumsum(first) - 1, size)
    distinct = jnp.full(size, -1, codes.dtype).at[slot].set(s, mode="drop")
    count = jnp.zeros(size, jnp.int32).at[slot].set(next_start - at, mode="drop")
    return distinct, count, first.sum()


# --- the class tables --------------------------------------------------------------------


class ClassTables:
    """Arrival rows of the (class, failure phase) pairs met so far, filled on demand (host),
    with a device copy.

    ``lookup[l - 2, (cx - 1) // 2, (cy - 1) // 2]`` is a class's index or -1; ``index[c, row]``
    is the pool row holding class ``c``'s arrivals for start row ``row`` (see
    :attr:`Motion.row_phases`), or -1; ``pool[k, m]`` is the arrival (s) for ``psi = 2 pi m /
    N``, stored twice over along ``psi`` so that a quarter-turned row is one slice. Rows are
    computed the first time a trial needs them, so a rare class costs only the rows its trials
    use, and memory follows the rows used. A row depends on nothing but its class and failure
    phase, so results do not depend on the order rows are met in.
    """

    def __init__(self, motion: Motion, levels: int):
        self.motion = motion
        self.width = offset_width(max(levels, 2))  # the widest level's (see offset_width)
        self.lookup = np.full((max(levels - 1, 1), self.width, self.width), -1, np.int32)
        self.rows = len(motion.row_phases)
        self.index = np.full((self.VIEW[0], self.rows), -1, np.int32)
        self.pool = np.zeros((self.VIEW[1], 2 * motion.phase_grid), np.float32)
        self.codes: list[int] = []  # a class code (quarter turn 0) per class index
        self.rows_built = 0
        self.build_seconds = 0.0
        self._device = {}

    #: (classes, pool rows) of the fixed-shape view the Monte-Carlo program reads (the
    #: tables start at this size and only grow, so the view never changes shape and the
    #: program is compiled once).
    VIEW = (64, 4096)

    @property
    def count(self) -> int:
        return len(self.codes)

    def _class(self, code: int) -> int:
        level, _, cx, cy = (int(v) for v in decode(code))
        at = (level - 2, (cx - 1) // 2, (cy - 1) // 2)
        if self.lookup[at] < 0:
            if self.count == len(self.index):
                self.index = np.concatenate([self.index, np.full_like(self.index, -1)])
            self.lookup[at] = self.count
            self.codes.append(code & ~3)
        return int(self.lookup[at])

    def row_of(self, code, row_base):
        """The table row a mover with ``code`` reads in a trial whose phase index is ``row_base``."""
        q = np.asarray(code) & 3
        if self.motion.failure_phase is None:
            return (np.asarray(row_base) - q * (self.motion.phase_grid // 4)) % self.motion.phase_grid
        return q

    def fill(self, codes: np.ndarray, row_base: np.ndarray) -> int:
        """Compute the rows that movers ``codes`` (trials x movers, -1 none) need in trials
        with phase indices ``row_base``; returns how many rows were new."""
        t0 = time.perf_counter()
        codes = np.asarray(codes).reshape(len(row_base), -1)
        rows = self.row_of(codes, np.asarray(row_base)[:, None])
        pairs = np.unique((codes.astype(np.int64) << 16 | rows)[codes >= 0])
        todo = []
        for pair in pairs.tolist():
            c, row = self._class(pair >> 16), pair & 0xFFFF
            if self.index[c, row] < 0:
                todo.append((c, row))
        if todo:
            c, row = np.asarray(todo).T
            level, _, cx, cy = decode(np.asarray(self.codes)[c])
            offset = np.stack([cx, cy], axis=1) * self.motion.leaf_side / 2
            start = break_off(self.motion, self.motion.row_phases[row])
            first = self.rows_built
            while first + len(todo) > len(self.pool):
                self.pool = np.concatenate([self.pool, np.zeros_like(self.pool)])
            slots = first + np.arange(len(todo))
            for lv in np.unique(level):
                at = level == lv
                T, _, _ = arrivals(self.motion, start[at], offset[at], lv,
                                   turns=self.motion.turns(int(lv)))
                self.pool[slots[at]] = np.concatenate([T, T], axis=1)
            self.index[c, row] = slots
            self.rows_built += len(todo)
            self._device = {}
        self.build_seconds += time.perf_counter() - t0
        return len(todo)

    def device(self, where=None, view: bool = False):
        """``(pool, index, lookup)`` as device arrays, put with sharding ``where`` (a replicated
        one over the trial mesh: a copy on each device, else every call would ship them there
        again). ``view``: only the first :attr:`VIEW` classes and rows; a class or row past
        them reads as missing."""
        if view not in self._device:
            arrays = (self.pool, self.index, self.lookup)
            if view:
                arrays = (self.pool[: self.VIEW[1]], self.index[: self.VIEW[0]], self.lookup)
            self._device[view] = tuple(jax.device_put(x, where) for x in arrays)
        return self._device[view]


class Times(NamedTuple):
    recovery_ms: jax.Array  # (trials,) int32 latest arrival, milliseconds
    distance_dm: jax.Array  # (trials,) int32 distance flown by all movers, decimetres
    missing: jax.Array  # (trials,) bool: a class without a table (tabulate and redo)


def trial_times(pool, index, lookup, distinct: tuple, multiplicity: tuple, counts: tuple,
                row_base, *, phase_grid: int, random_phase: bool, speed: float) -> Times:
    """One trial's recovery time and distance from its movers' class codes.

    ``distinct[k]``: level ``k + 2``'s distinct codes first, of which the first ``counts[k]``
    are read (the most any trial of the chunk has: a loop bound, not a shape, so nothing is
    compiled again); ``multiplicity[k]``: how many movers share each; ``row_base``: the
    failure phase's index on the grid (random phase) or 0.
    """
    N = phase_grid

    def locate(code):
        level, q, cx, cy = decode(jnp.maximum(code, 0))
        c = lookup[jnp.clip(level - 2, 0, lookup.shape[0] - 1),
                   jnp.clip((cx - 1) // 2, 0, lookup.shape[1] - 1),
                   jnp.clip((cy - 1) // 2, 0, lookup.shape[2] - 1)]
        shift = q * (N // 4)
        row = (row_base - shift) % N if random_phase else q
        # A class or row past the end of a view of the tables reads as missing.
        known = (c >= 0) & (c < index.shape[0])
        k = jnp.where(known, index[jnp.clip(c, 0, index.shape[0] - 1), row], -1)
        return jnp.where(k < pool.shape[0], k, -1), shift

    def worse(s, carry):
        worst, missing, dist = carry
        code = dist[s]
        k, shift = locate(code)
        # The pool holds each row twice along psi, so a quarter-turned row is one slice.
        values = jax.lax.dynamic_slice(pool, (jnp.maximum(k, 0), N - shift), (1, N)).reshape(N)
        return (jnp.maximum(worst, jnp.where(code >= 0, values, 0)),
                missing | ((code >= 0) & (k < 0)), dist)

    def level(dist, many, count):
        worst, missing, _ = jax.lax.fori_loop(0, count, worse,
                                              (jnp.zeros(N, jnp.float32), jnp.bool_(False), dist))
        # The first of the smallest latest arrivals, as two plain minima: XLA's CPU argmin
        # (a reduction over value and index pairs) took as long as the rest of the times.
        least = worst.min()
        best = jnp.where(worst == least, jnp.arange(N), N).min() % N

        def flown(s, total):  # every mover of a class flies the same time
            k, shift = locate(dist[s])
            metres = speed * pool[jnp.maximum(k, 0), (best - shift) % N]
            return total + jnp.round(metres * 10).astype(jnp.int32) * many[s]

        return least, jax.lax.fori_loop(0, count, flown, jnp.int32(0)), missing

    nobody = lambda *_: (jnp.float32(0), jnp.int32(0), jnp.bool_(False))  # noqa: E731
    latest, distance, missing = jnp.float32(0), jnp.int32(0), jnp.bool_(False)
    for dist, many, count in zip(distinct, multiplicity, counts):
        # ``count`` is shared by the chunk, so a level nobody reaches costs nothing.
        t, d, m = jax.lax.cond(count > 0, level, nobody, dist, many, count)
        latest, distance, missing = jnp.maximum(latest, t), distance + d, missing | m
    return Times(jnp.round(latest * 1000).astype(jnp.int32), distance, missing)


@partial(jax.jit, static_argnames=("phase_grid", "random_phase", "speed"))
def chunk_times(pool, index, lookup, distinct: tuple, multiplicity: tuple, counts: tuple,
                row_base, *, phase_grid: int, random_phase: bool, speed: float) -> Times:
    """:func:`trial_times` over a chunk; ``counts[k]``: each trial's number of distinct codes
    at level ``k + 2``, whose largest bounds every trial's loop."""
    bounds = tuple(c.max(initial=0) for c in counts)

    def one(dist, many, base):
        return trial_times(pool, index, lookup, dist, many, bounds, base, phase_grid=phase_grid,
                           random_phase=random_phase, speed=speed)
    return jax.vmap(one)(distinct, multiplicity, row_base)


@partial(jax.jit, static_argnames=("phase_grid", "random_phase", "speed"))
def codes_times(pool, index, lookup, codes: tuple, row_base, *, phase_grid: int,
                random_phase: bool, speed: float) -> Times:
    """:func:`chunk_times` from a chunk's mover class codes (per level, trials x cells)."""
    per_level = [jax.vmap(partial(distinct_first, level=level))(c)
                 for level, c in enumerate(codes, start=2)]
    distinct, multiplicity, counts = (tuple(part) for part in zip(*per_level))
    return chunk_times(pool, index, lookup, distinct, multiplicity, counts, row_base,
                       phase_grid=phase_grid, random_phase=random_phase, speed=speed)


# --- one scenario, described (mcres scenario) and the initial deployment -----------------


@dataclass(frozen=True)
class Flight:
    """One UAV's transit, world frame (metres, seconds, radians)."""

    uav: int
    level: int  # destination level
    arrival: float  # T
    length: float  # flown: v T
    min_length: float  # the Dubins airplane length to the join-in pose (<= v T)
    break_off: tuple  # (x, y, z, heading)
    join_in: tuple
    word: str  # the 2-D Dubins word of the path
    case: str  # low | medium | high


@dataclass(frozen=True)
class Flights:
    failure_phase: float  # phase of level 1 at t = 0 (deployment: the base heading)
    phases: dict  # destination level -> its phase reference psi_l, radians
    flights: list  # of Flight, by uav
    recovery_time: float  # the latest arrival, 0 without flights
    distance: float  # sum of v T


def _fly(motion: Motion, starts: np.ndarray, ends_centre: np.ndarray, levels: np.ndarray,
         uavs: list, origin_offset: np.ndarray, failure_phase: float) -> Flights:
    """Choose each level's phase reference and describe every flight (host, world frame).

    ``starts`` (B, 4) world break-off poses; ``ends_centre`` (B, 2) world destination centres;
    the arrival search runs relative to ``origin_offset`` (B, 2), which keeps float32 exact
    enough far from the grid origin.
    """
    if not uavs:
        return Flights(failure_phase, {}, [], 0.0, 0.0)
    local = starts.copy()
    local[:, :2] -= origin_offset
    T, length, join = arrivals(motion, local, ends_centre - origin_offset, levels)
    N = motion.phase_grid
    phases, pick = {}, np.zeros(len(uavs), np.int64)
    for level in np.unique(levels):
        at = levels == level
        best = int(np.argmin(T[at].max(axis=0)))  # the first of the smallest latest arrivals
        phases[int(level)] = 2 * np.pi * best / N
        pick[at] = best
    rows = np.arange(len(uavs))
    t, d, theta = T[rows, pick], length[rows, pick], join[rows, pick]
    radius = np.asarray(motion.radius)[levels - 1]
    join_in = np.stack([ends_centre[:, 0] + radius * np.cos(theta),
                        ends_centre[:, 1] + radius * np.sin(theta),
                        np.asarray(motion.altitude)[levels - 1],
                        np.mod(theta + np.pi / 2, 2 * np.pi)], axis=1)
    local_join = join_in.copy()
    local_join[:, :2] -= origin_offset
    size = _bucket(max(len(uavs), 8))  # few shapes, few compiles
    pad = lambda x: np.concatenate([x, np.repeat(x[-1:], size - len(x), 0)])  # noqa: E731
    path = _airplane_path(jnp.asarray(pad(local), jnp.float32), jnp.asarray(pad(local_join), jnp.float32),
                          motion.turn_radius, motion.climb)
    word, case = np.asarray(path.word)[: len(uavs)], np.asarray(path.case)[: len(uavs)]
    flights = [Flight(int(u), int(levels[b]), float(t[b]), float(motion.speed * t[b]), float(d[b]),
                      tuple(float(v) for v in starts[b]), tuple(float(v) for v in join_in[b]),
                      WORDS[int(word[b])], CASES[int(case[b])]) for b, u in enumerate(uavs)]
    return Flights(failure_phase, phases, flights, float(t.max()), float(motion.speed * t.sum()))


def trial_phase(motion: Motion, seed: int, trial: int) -> float:
    """Level 1's phase at the failures of Monte-Carlo trial ``trial`` (as the engine draws it)."""
    if motion.failure_phase is not None:
        return motion.failure_phase
    key = jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), trial), PHASE_SALT)
    return 2 * math.pi * int(jax.random.randint(key, (), 0, motion.phase_grid)) / motion.phase_grid


def scenario_flights(motion: Motion, packing, level: list, cell: list, phi0: float) -> Flights:
    """The transits of one scenario's movers (final ``level`` and ``cell`` per UAV, SPEC 6)."""
    movers = [u for u, lv in enumerate(level) if lv >= 2]
    leaf = packing.centers(1)
    lv = np.asarray([level[u] for u in movers], dtype=np.int64)
    dest = np.asarray([packing.origin + (np.asarray(cell[u]) + 0.5) * packing.side(level[u])
                       for u in movers]).reshape(-1, 2)
    starts = np.tile(break_off(motion, phi0), (len(movers), 1))
    starts[:, :2] += leaf[movers]
    return _fly(motion, starts, dest, lv, movers, leaf[movers], phi0)


def deployment(motion: Motion, packing, base) -> Flights:
    """Every UAV from the base pose (ground level) to its leaf's level-1 circle, in phase."""
    n = packing.n_leaves
    start = np.tile([base.x, base.y, 0.0, base.heading], (n, 1))
    origin = np.tile([base.x, base.y], (n, 1))
    return _fly(motion, start, packing.centers(1), np.ones(n, np.int64), list(range(n)), origin,
                base.heading)


def default_base(config):
    """The config's base, or the area's south-west corner heading east."""
    from .config import Base

    if config.base is not None:
        return config.base
    return Base(x=min(config.area.x), y=min(config.area.y), heading=0.0)
