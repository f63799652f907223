"""Mover classes and their arrival tables: what the engine needs to time a trial (SPEC 6).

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

import dataclasses
import functools
import hashlib
import json
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..util.arrays import device_array
from ..util.cache import used
from ..util.files import write_npz
from ..util.memory import release_free_memory
from .motion import BATCH, Motion, arrivals, break_off

#: Bits of one offset coordinate in a class code (offsets stay below 5 * 2^(L-1) <= 640).
_COORD_BITS = 12

#: The most pool rows and classes of the view sized from a config (:func:`view_for`): 32,768
#: rows hold every row the UH main job (10,000 trials at each of 20 points) meets, at 94 MB.
VIEW_ROWS = 32768
VIEW_CLASSES = 4096

#: Rows per call of :meth:`ClassTables.prefetch`'s thread (a multiple of every batch size).
PREFETCH_PIECE = 1024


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
        pos.append(device_array(to_quad[ij[:, 1] * cols + ij[:, 0]].astype(np.int32)))
        scale = 2 ** (level - 1)
        cx.append(device_array(((2 * ij[:, 0] + 1) * scale).astype(np.int32)))
        cy.append(device_array(((2 * ij[:, 1] + 1) * scale).astype(np.int32)))
    leaves = packing.cells[0]
    return MoverTables(tuple(pos), tuple(cx), tuple(cy),
                       device_array((2 * leaves[:, 0] + 1).astype(np.int32)),
                       device_array((2 * leaves[:, 1] + 1).astype(np.int32)), packing.levels)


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


def view_for(motion: Motion, levels: int) -> tuple[int, int]:
    """The (classes, pool rows) of the fixed-shape view the Monte-Carlo program reads, sized
    once from what the config can need: every class its levels can hold (see
    :func:`offset_width`) and all their rows, up to :data:`VIEW_CLASSES` and
    :data:`VIEW_ROWS`. A view that the tables outgrow mid-run would leave the movers past it
    to a lookup in the whole tables, one program compiled per size they grow through (13 s
    of a cold UH run did that); sized once, a run compiles the chunk program and that lookup
    once each, and a rerun finds both in the compilation cache."""
    classes = sum(offset_width(level) ** 2 for level in range(2, max(levels, 2) + 1))
    return min(classes, VIEW_CLASSES), min(classes * len(motion.row_phases), VIEW_ROWS)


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

    def __init__(self, motion: Motion, levels: int, view: tuple[int, int] | None = None):
        # (classes, pool rows) of the view the Monte-Carlo program reads (default: sized from
        # the config, :func:`view_for`): the tables start at this size and only grow, so the
        # view keeps its shape and the program compiles once.
        self.view = view_for(motion, levels) if view is None else tuple(view)
        self.motion = motion
        self.width = offset_width(max(levels, 2))  # the widest level's (see offset_width)
        self.lookup = np.full((max(levels - 1, 1), self.width, self.width), -1, np.int32)
        self.rows = len(motion.row_phases)
        self.index = np.full((self.view[0], self.rows), -1, np.int32)
        self.pool = np.zeros((self.view[1], 2 * motion.phase_grid), np.float32)
        self.codes: list[int] = []  # a class code (quarter turn 0) per class index
        self.rows_built = 0
        self.saved_rows = 0  # rows already in the disk cache (see save)
        self.build_seconds = 0.0
        self.load_seconds = 0.0  # reading the cache (see load)
        self._device = {}
        self._prefetch = None

    @property
    def count(self) -> int:
        return len(self.codes)

    def _classes(self, codes: np.ndarray) -> np.ndarray:
        """The class index of every code (any quarter turn), new classes numbered in the
        order the codes first name them: array operations, where a Python loop over the UH
        main job's 320,000 (code, row) pairs took 1.9 s."""
        level, _, cx, cy = decode(codes)
        at = np.ravel_multi_index((level - 2, (cx - 1) // 2, (cy - 1) // 2), self.lookup.shape)
        unseen = self.lookup.flat[at] < 0
        new, first = np.unique(at[unseen], return_index=True)
        if len(new):
            order = np.argsort(first)
            while self.count + len(new) > len(self.index):
                self.index = np.concatenate([self.index, np.full_like(self.index, -1)])
            self.lookup.flat[new[order]] = self.count + np.arange(len(new))
            self.codes.extend((codes[unseen][first[order]] & ~3).tolist())
        return self.lookup.flat[at]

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
        self.take_prefetched()
        codes = np.asarray(codes).reshape(len(row_base), -1)
        rows = self.row_of(codes, np.asarray(row_base)[:, None])
        pairs = np.unique((codes.astype(np.int64) << 16 | rows)[codes >= 0])
        c, row = self._missing(self._classes(pairs >> 16), pairs & 0xFFFF)
        if len(c):
            spare_c, spare_row = self._spare(c, row)
            c_all, row_all = np.concatenate([c, spare_c]), np.concatenate([row, spare_row])
            self._store(c_all, row_all, self._compute(c_all, row_all))
        self.build_seconds += time.perf_counter() - t0
        return len(c)

    def _spare(self, c: np.ndarray, row: np.ndarray):
        """Rows to build in the padding of the last batch (computed anyway): the rows not
        built yet of the classes this fill needs most, which later chunks are likely to
        meet (a late chunk of the UH main job needs a few hundred rows, padded to 512)."""
        devices = len(jax.local_devices())
        # Only in the first three quarters of the view: the rows a run needs must stay in it.
        spare = min(-len(c) % (BATCH * devices),
                    self.view[1] * 3 // 4 - self.rows_built - len(c))
        if spare <= 0 or self.motion.failure_phase is not None:
            return c[:0], row[:0]
        classes, inverse, count = np.unique(c, return_inverse=True, return_counts=True)
        order = np.argsort(-count, kind="stable")  # the classes, most rows needed first
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        unbuilt = self.index[classes[order]] < 0
        unbuilt[rank[inverse], row] = False  # built by this fill already
        k, r = np.nonzero(unbuilt)  # class by class, in rank order
        return classes[order][k][:spare], r[:spare]

    def _missing(self, c: np.ndarray, row: np.ndarray):
        """The (class, row) pairs not built yet, each once, in the order first named: codes
        of one class with different quarter turns can need the same row (built twice over
        before, 15 % of the rows of the UH main job)."""
        missing = self.index[c, row] < 0
        _, first = np.unique((c * self.rows + row)[missing], return_index=True)
        first = np.sort(first)
        return c[missing][first], row[missing][first]

    def _compute(self, c, row, stop=None) -> np.ndarray:
        """The arrivals ``(len(c), phase_grid)`` of classes ``c`` at start rows ``row``."""
        level, _, cx, cy = decode(np.asarray(self.codes, np.int64)[c])
        offset = np.stack([cx, cy], axis=1) * self.motion.leaf_side / 2
        start = break_off(self.motion, self.motion.row_phases[row])
        # One call per number of turns searched, not per level: the items of a call go in
        # batches of one fixed size, so each level's own call padded its last batch (on UH
        # every level searches 4 turns: one call, a third fewer padded rows). An item's
        # values do not depend on the other items of its batch.
        turns = np.asarray([self.motion.turns(lv) for lv in range(max(level.max(), 2) + 1)]
                           if len(level) else [0])[level]
        T = np.zeros((len(c), self.motion.phase_grid), np.float32)
        for n_turns in np.unique(turns):
            at = np.flatnonzero(turns == n_turns)
            T[at] = arrivals(self.motion, start[at], offset[at], level[at], turns=int(n_turns),
                             stop=stop, times_only=True)[0]
        return T

    def _store(self, c, row, T) -> None:
        while self.rows_built + len(c) > len(self.pool):
            self.pool = np.concatenate([self.pool, np.zeros_like(self.pool)])
        slots = self.rows_built + np.arange(len(c))
        self.pool[slots] = np.concatenate([T, T], axis=1)
        self.index[c, row] = slots
        self.rows_built += len(c)
        self._device = {}

    def prefetch(self) -> None:
        """Start building, in a thread, the rows nearly every trial set of a random failure
        phase needs (see :func:`likely_classes`), while the main thread compiles the
        Monte-Carlo program: XLA compiles on one thread, so a second core is free then.
        :meth:`fill` (or :meth:`save`) stops the thread and keeps what it built; a row
        depends only on its class and phase, so results are the same with or without."""
        if self.rows_built or self.motion.failure_phase is not None or self._prefetch:
            return
        stop = threading.Event()
        done: list = []
        classes = self._classes(likely_classes(self.lookup.shape[0] + 1, self.view[1] // 2,
                                               self.rows))
        c = np.repeat(classes, self.rows)
        row = np.tile(np.arange(self.rows), len(classes))

        def work() -> None:
            try:
                # In pieces, the C heap trimmed after each: the compiler on the other core
                # frees and allocates hundreds of MB, and the cold run's peak memory is then.
                T = []
                for lo in range(0, len(c), PREFETCH_PIECE):
                    T.append(self._compute(c[lo:lo + PREFETCH_PIECE],
                                           row[lo:lo + PREFETCH_PIECE], stop))
                    release_free_memory()
                done.append((c, row, np.concatenate(T)))
            except Exception:  # noqa: BLE001 -- a guess only: fill builds what is missing
                pass

        thread = threading.Thread(target=work, name="mcres-arrivals", daemon=True)
        thread.start()
        self._prefetch = (thread, stop, done)

    def take_prefetched(self) -> None:
        """Stop the :meth:`prefetch` thread and keep the rows it finished."""
        if not self._prefetch:
            return
        thread, stop, done = self._prefetch
        stop.set()
        thread.join()
        self._prefetch = None
        if done:
            c, row, T = done[0]
            finished = ~np.isnan(T[:, 0])
            keep = finished & (self.index[c, row] < 0)
            self._store(c[keep], row[keep], T[keep])

    def cache_file(self, folder: Path) -> Path:
        """Where these tables live in the cache ``folder``: keyed by everything a row depends
        on (the motion, the levels, the view, the JAX and the mcres code that computed them)."""
        made_from = {"motion": dataclasses.asdict(self.motion), "width": self.width,
                     "rows": self.rows, "view": list(self.view), "jax": jax.__version__,
                     "code": _arrival_code(), "format": 2}
        key = hashlib.sha256(json.dumps(made_from, sort_keys=True).encode()).hexdigest()[:24]
        return Path(folder) / "arrivals" / f"{key}.npz"

    def load(self, folder: Path) -> bool:
        """Take the rows saved in the cache ``folder`` by an earlier run, if any: a row
        depends only on its class and failure phase, so results are the same either way."""
        t0 = time.perf_counter()
        try:
            return self._load(self.cache_file(folder))
        finally:  # the arrival tables' time too (0.3-0.9 s for UH's rows), before any chunk
            self.load_seconds += time.perf_counter() - t0

    def _load(self, path: Path) -> bool:
        try:
            with np.load(path) as saved:
                arrays = {name: saved[name] for name in ("pool", "index", "lookup", "codes")}
        except (OSError, ValueError, KeyError):
            return False  # none yet, or unreadable: the rows are built again
        if arrays["lookup"].shape != self.lookup.shape:
            return False
        self.index, self.lookup = arrays["index"], arrays["lookup"]
        self.codes = [int(c) for c in arrays["codes"]]
        self.rows_built = len(arrays["pool"])
        # The pool keeps the shape it grows to when built (the view's rows, doubled as needed).
        size = len(self.pool)
        while size < self.rows_built:
            size *= 2
        # Each half written in place: no doubled temporary, and only the unused rows zeroed.
        half = arrays["pool"].shape[1]
        self.pool = np.empty((size, 2 * half), np.float32)
        self.pool[: self.rows_built, :half] = arrays["pool"]
        self.pool[: self.rows_built, half:] = arrays["pool"]
        self.pool[self.rows_built:] = 0.0
        self.saved_rows = self.rows_built
        self._device = {}
        used(path)
        return True

    def save(self, folder: Path) -> None:
        """Keep the rows in the cache ``folder`` for later runs (atomically), if any are new."""
        self.take_prefetched()
        if self.rows_built == self.saved_rows:
            return
        path = self.cache_file(folder)
        path.parent.mkdir(parents=True, exist_ok=True)
        half = self.motion.phase_grid  # a row holds its values twice over (see the class)
        arrays = dict(pool=self.pool[: self.rows_built, :half], index=self.index,
                      lookup=self.lookup,
                      codes=np.asarray(self.codes, np.int64))
        write_npz(path, arrays)
        self.saved_rows = self.rows_built

    def device(self, where=None, view: bool = False):
        """``(pool, index, lookup)`` as device arrays, put with sharding ``where`` (a replicated
        one over the trial mesh: a copy on each device, else every call would ship them there
        again). ``view``: only the first :attr:`view` classes and rows; a class or row past
        them reads as missing."""
        if view not in self._device:
            arrays = (self.pool, self.index, self.lookup)
            if view:
                arrays = (self.pool[: self.view[1]], self.index[: self.view[0]], self.lookup)
            self._device[view] = tuple(jax.device_put(x, where) for x in arrays)
        return self._device[view]


def likely_classes(levels: int, most: int, rows: int) -> np.ndarray:
    """Class codes (quarter turn 0) that nearly every main job with random failure phases
    meets at every phase, at most ``most // rows`` of them, likeliest first: per destination
    level ``l``, offsets within the leaf's own level-``l`` ancestor (``2^(l-1) - 1`` half
    leaf sides), then at levels 2 and 3 one and two leaf sides past it (their lends: a lend
    moves a container by one cell of its level, and the upper levels seldom lend). UH's main
    job meets 14,611 of these 14,760 rows (half the rows it needs), against 35-60 % of
    level 4's next ring."""
    out = []
    for excess in (0, 2, 4):
        for level in range(2, levels + 1):
            if excess and level > 3:
                continue
            reach = min(2 ** (level - 1) - 1 + excess, 2 * offset_width(level) - 1)
            ring = [(cx, cy) for cx in range(1, reach + 1, 2) for cy in range(1, reach + 1, 2)
                    if max(cx, cy) > (reach - 2 if excess else 0)]
            out += [encode(level, 0, cx, cy) for cx, cy in ring]
    return np.asarray(out[: max(most // rows, 0)], np.int64)


@functools.cache
def _arrival_code() -> str:
    """A digest of the modules a row's values come from: a change to the arrival search or
    the paths makes earlier cached rows unreadable rather than wrong."""
    from ..geometry import airplane, dubins
    from . import motion

    digest = hashlib.sha256()
    for module in (motion, airplane, dubins):
        digest.update(Path(module.__file__).read_bytes())
    return digest.hexdigest()[:16]
