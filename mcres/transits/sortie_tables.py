"""Arrival tables for the flights of a sortie (SPEC 8), built once per config.

In a sortie a mover may start from any level's circle, at any phase, and fly to a cell of
its own level or one above. Its arrival depends only on (from level, to level, the offset
between the two cells' centres, the phase it breaks off at, the destination's phase at that
moment). Both phases are taken on the ``phase_grid`` values (see :func:`grid_step`), and a
quarter turn of the offset turns both phases by ``N / 4`` grid steps, so every offset maps
to one *class* ``(from, to, cx, cy)`` with ``cx > 0, cy >= 0`` (:func:`canon`: a same-level
lend can have a zero coordinate, which the fresh fleet's classes never meet).

The classes a sortie can need are those of the packing: a move to a level-``l`` cell ``S``
comes from a UAV in ``S`` or in one of its eight neighbours, at level ``<= l`` (SPEC 3), so
they are enumerated once from the packing's cells, and each gets a table ``T[s, m]`` over
break-off phase ``s`` and destination phase ``m`` (``N x N`` arrivals from
:func:`mcres.transits.motion.arrivals`, one item per break-off phase, in the class's own
frame). The engine (:mod:`mcres.engine.flight`) then only gathers.

Every item is computed by :func:`class_arrivals` with a fixed batch size and a fixed number
of turns per (from, to) pair, so an item's value does not depend on what else was computed
with it: the host's flights of one event (:mod:`mcres.transits.sortie`) compute their few
items with the same function and get the tables' values bit for bit.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..util.arrays import power_of_two
from ..util.cache import used
from ..util.files import write_npy
from .classes import _arrival_code
from .motion import Motion, arrivals

#: Items per call of the arrival search (fixed: see the module docstring).
ITEM_BATCH = 256


def canon(dx, dy):
    """The quarter turn ``q`` and offset ``(cx, cy)``, ``cx > 0, cy >= 0``, with
    ``(dx, dy) = R^q (cx, cy)`` (``R`` the counter-clockwise quarter turn); ``(dx, dy)``
    must not be zero. numpy and JAX integer arrays alike."""
    xp = jnp if isinstance(dx, jax.Array) else np
    q = xp.where((dx > 0) & (dy >= 0), 0,
                 xp.where((dx <= 0) & (dy > 0), 1, xp.where((dx < 0) & (dy <= 0), 2, 3)))
    cx = xp.where(q == 0, dx, xp.where(q == 1, dy, xp.where(q == 2, -dx, -dy)))
    cy = xp.where(q == 0, dy, xp.where(q == 1, -dx, xp.where(q == 2, -dy, dx)))
    return q, cx, cy


def width(levels: int) -> int:
    """Offsets stay below this many half leaf sides per axis: a cell in the 3 x 3 block of
    level-``l`` cells around the destination is within ``3 * 2^(l-1)`` of its centre."""
    return 3 * 2 ** (levels - 1) + 1


def rates(motion: Motion) -> np.ndarray:
    """Per level, the phase grid steps its circle turns by per second, float32: the engine
    and the host both quantise ``rint(float32(t) * rate)`` so that they agree exactly."""
    N = motion.phase_grid
    return np.asarray([N * motion.speed / (2 * math.pi * r) for r in motion.radius], np.float32)


def grid_step(motion: Motion, level, t) -> np.ndarray:
    """Grid steps (int64) a level's phase has advanced by at time ``t`` (float32 seconds)."""
    rate = rates(motion)[np.asarray(level) - 1]
    return np.rint(np.asarray(t, np.float32) * rate).astype(np.int64)


def centre_lattice(level: int, cell) -> tuple:
    """A level-``level`` cell's centre ``(x, y)`` in half leaf sides from the grid origin;
    ``cell`` one ``(i, j)`` or an array of them ``(..., 2)``."""
    s = 2 ** (level - 1)
    c = np.asarray(cell, np.int64)
    return (2 * c[..., 0] + 1) * s, (2 * c[..., 1] + 1) * s


#: The 3 x 3 block of cells around a cell, as offsets.
_NEAR = np.array([(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1)], np.int64)


def sortie_classes(packing) -> np.ndarray:
    """Every class ``(from, to, cx, cy)`` a move of a sortie can need, sorted (C, 4): from
    every cell ``X`` to every cell ``S`` of a level ``to >= 2`` that is ``X``'s level-``to``
    ancestor or one of the eight around it (lenders are neighbours), ``X`` not ``S``.

    Arrays over each level's cells and the nine offsets, not a loop over pairs of cells:
    every sortie run with transit times works the classes out for the class table's cache
    key, and pairs of cells grow as the square of the fleet (UH 0.06 s as such a loop, 50,472
    leaves over a minute; as arrays 2 ms and 0.25 s)."""
    L, W = packing.levels, width(packing.levels)
    found = []
    for to in range(2, L + 1):
        here = np.asarray(packing.cells[to - 1], np.int64).reshape(-1, 2)
        # Which level-`to` cells exist, on a grid shifted by one so that the cells around
        # the border's are inside it.
        deployed = np.zeros(tuple(here.max(axis=0, initial=0) + 3), bool)
        deployed[here[:, 0] + 1, here[:, 1] + 1] = True
        for lv in range(1, to + 1):
            X = np.repeat(np.asarray(packing.cells[lv - 1], np.int64).reshape(-1, 2), 9, axis=0)
            S = (X >> (to - lv)) + np.tile(_NEAR, (len(X) // 9, 1))
            at = np.minimum(S + 1, np.asarray(deployed.shape) - 1)  # past the grid: not a cell
            keep = (deployed[at[:, 0], at[:, 1]] & (S + 1 == at).all(axis=1)
                    & ~((lv == to) & (S == X).all(axis=1)))
            (sx, sy), (x, y) = centre_lattice(to, S[keep]), centre_lattice(lv, X[keep])
            _, a, b = canon(sx - x, sy - y)
            # One number per class: np.unique over (from, to, cx, cy) rows took 4.3 s for
            # large.yaml, against 0.36 s over these codes.
            found.append(((lv * (L + 1) + to) * W + a) * W + b)
    code = np.unique(np.concatenate(found or [np.zeros(0, np.int64)]).astype(np.int64))
    return np.stack([code // W // W // (L + 1), code // W // W % (L + 1), code // W % W,
                     code % W], axis=1)


def turns(motion: Motion, start: int, to: int) -> int:
    """Turns of join phase that reach a fit for every class from level ``start`` to ``to``
    (as :meth:`Motion.turns`, from any level's circle)."""
    reach = math.hypot(1, 1) * width(to) * motion.leaf_side / 2
    flat = reach + motion.radius[start - 1] + motion.radius[to - 1] + 4 * math.pi * motion.turn_radius
    dz = abs(motion.altitude[to - 1] - motion.altitude[start - 1])
    longest = max(math.hypot(flat, dz), dz / math.sin(motion.climb))
    return power_of_two(2 + math.ceil(longest / (2 * math.pi * motion.radius[to - 1])))


def class_items(motion: Motion, classes: np.ndarray, rows: np.ndarray):
    """Start poses (B, 4) and destination centres (B, 2) of items ``(class, break-off row)``
    in the class's frame: the start circle around the origin."""
    N = motion.phase_grid
    start = classes[:, 0]
    phi = 2 * np.pi * np.asarray(rows) / N
    r = np.asarray(motion.radius)[start - 1]
    pose = np.stack([r * np.cos(phi), r * np.sin(phi), np.asarray(motion.altitude)[start - 1],
                     np.mod(phi + np.pi / 2, 2 * np.pi)], axis=1)
    return pose, classes[:, 2:4] * motion.leaf_side / 2


def class_arrivals(motion: Motion, classes: np.ndarray, rows: np.ndarray):
    """Arrivals ``(B, N)`` (s), path lengths and join phases (class frame) of the items
    ``(classes[b], rows[b])``, one (from, to) pair at a time."""
    classes = np.asarray(classes, np.int64).reshape(-1, 4)
    rows = np.asarray(rows, np.int64).reshape(-1)
    N = motion.phase_grid
    out = [np.zeros((len(rows), N), np.float32) for _ in range(3)]
    pose, centre = class_items(motion, classes, rows)
    for pair in {(int(a), int(b)) for a, b in classes[:, :2]}:
        at = np.nonzero((classes[:, 0] == pair[0]) & (classes[:, 1] == pair[1]))[0]
        got = arrivals(motion, pose[at], centre[at], pair[1], turns=turns(motion, *pair),
                       batch=ITEM_BATCH)
        for acc, x in zip(out, got):
            acc[at] = x
    return tuple(out)


@dataclass
class SortieTables:
    """The classes of a packing and their arrival tables (host)."""

    motion: Motion
    levels: int
    classes: np.ndarray  # (C, 4) from, to, cx, cy
    lookup: np.ndarray  # (L, L, W, W) int32 class index of (from, to, cx, cy), -1 none
    table: np.ndarray  # (C, N, N) float32 arrival (s) per break-off row and destination phase
    build_seconds: float = 0.0

    @classmethod
    def build(cls, motion: Motion, packing, cache: Path | None = None) -> "SortieTables":
        """Every class of ``packing`` tabulated (or read from the cache folder ``cache``,
        keyed by what the values depend on)."""
        t0 = time.perf_counter()
        classes = sortie_classes(packing)
        L, W, N = packing.levels, width(packing.levels), motion.phase_grid
        lookup = np.full((L, L, W, W), -1, np.int32)
        lookup[classes[:, 0] - 1, classes[:, 1] - 1, classes[:, 2], classes[:, 3]] = np.arange(
            len(classes))
        path = None
        if cache is not None:
            made_from = {"motion": dataclasses.asdict(motion), "classes": classes.tolist(),
                         "jax": jax.__version__, "code": _arrival_code(), "batch": ITEM_BATCH,
                         "format": 2}
            key = hashlib.sha256(json.dumps(made_from, sort_keys=True).encode()).hexdigest()[:24]
            # A plain .npy: NumPy reads it in one call, where it reads an archive's member in
            # 256 KB pieces that each wait for the GIL, which the report's thread holds while
            # the sorties set up (128 MB for UH: 1.3 s, against 0.1 s alone).
            path = Path(cache) / "sortie-arrivals" / f"{key}.npy"
            _drop_archives(path.parent)
            try:
                table = np.load(path)
                if table.shape == (len(classes), N, N):
                    used(path)
                    return cls(motion, L, classes, lookup, table, time.perf_counter() - t0)
            except (OSError, ValueError, EOFError):
                pass  # none yet, or unreadable (truncated: EOFError): built again
        rows = np.tile(np.arange(N), len(classes))
        T, _, _ = class_arrivals(motion, np.repeat(classes, N, axis=0), rows)
        table = T.reshape(len(classes), N, N)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            write_npy(path, table)
        return cls(motion, L, classes, lookup, table, time.perf_counter() - t0)


def _drop_archives(folder: Path) -> None:
    """Delete the tables of format 1 (``.npz`` archives) in ``folder``: no version of this
    code reads them, and each one weighs as much as a table of today (128 MB for UH)."""
    for old in folder.glob("*.npz"):
        old.unlink(missing_ok=True)
