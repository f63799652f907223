"""The arrival keys of SPEC 10's ``selection: arrival``, tabulated once on the host.

Rule C under ``arrival`` prefers the candidate that would reach the destination first, in
phase (SPEC 6), flying from its break-off pose: its leaf's level-1 circle at level 1's phase
at the failures, whatever level the rules promoted it to earlier in the same run (SPEC 6: a
UAV moved more than once flies once, from its circle at t = 0). The destination level's
phase reference is not known yet when the rules run (the movers choose it afterwards), so
the key is the earliest arrival over every reference: with ``psi`` free a mover joins at any
phase ``theta`` as soon as its path there fits, so the key is ``min_theta D(theta) / v`` over
the join phases the arrival search samples (``phase_grid * OVERSAMPLE`` per turn), rounded to
:data:`RESOLUTION_S`. Keys closer than that are ties (broken by distance, then id): the
arrival search itself resolves times to about one sample, and float32 round-off must not
pick the mover.

A key depends on the destination level, the offset from the candidate's leaf centre to the
destination's centre (odd lattice vectors of half leaf sides) and the failure phase. As for
the arrival classes (:mod:`mcres.transits.classes`), only positive offsets are computed; a
quarter turn of the offset is a quarter turn of the failure phase. Tables are dense over the
offsets a candidate can have (:func:`offset_bound`), one row per failure phase the trials can
have (the ``phase_grid`` values, or the fixed phase alone).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ..util.arrays import pad_rows
from ..util.cache import used
from ..util.files import write_npz
from .motion import OVERSAMPLE, Motion, _lengths, break_off

#: Arrival keys are compared at this resolution, seconds (see the module docstring).
RESOLUTION_S = 0.1

#: Rows of path lengths per device call: one compiled shape for every table.
_BATCH = 2048


def offset_bound(level: int, grid: tuple[int, int]) -> int:
    """The largest ``|offset|`` per axis (half leaf sides, odd) between a candidate's leaf and
    a level-``level`` destination.

    A candidate of rule C at level ``l`` is in the destination (step A, x2) or in the lender
    next to it (x1). A UAV's container at level ``l`` lies within ``5 * 2^(l-1) - 1`` half
    leaf sides of its leaf (:func:`mcres.transits.classes.offset_width`); the lender's centre
    is ``2^l`` from the orphan's. Both centres lie on the level-1 grid (``grid`` leaves), so
    no offset exceeds its extent either.
    """
    return min(7 * 2 ** (level - 1) - 1, 2 * max(grid) - 1)


def class_keys(motion: Motion, level: int, bound: int, phases: np.ndarray) -> np.ndarray:
    """``keys[row, (cx - 1) // 2, (cy - 1) // 2]``: the arrival key (in units of
    :data:`RESOLUTION_S`) of the positive offset ``(cx, cy)`` for failure phase ``phases[row]``."""
    c = np.arange(1, bound + 1, 2)
    cx, cy, phi = np.meshgrid(c, c, phases, indexing="ij")
    items = cx.size
    start = break_off(motion, phi.ravel())
    centre = np.stack([cx.ravel(), cy.ravel()], axis=1) * motion.leaf_side / 2
    radius = np.full(items, motion.radius[level - 1])
    height = np.full(items, motion.altitude[level - 1])
    fixed = (jnp.float32(motion.turn_radius), jnp.float32(motion.climb))
    shortest = np.empty(items, np.float32)
    for lo in range(0, items, _BATCH):
        hi = min(items, lo + _BATCH)
        args = tuple(jnp.asarray(pad_rows(x[lo:hi], _BATCH), jnp.float32)
                     for x in (start, centre, radius, height))
        D = _lengths(*args, *fixed, samples=motion.phase_grid * OVERSAMPLE)
        shortest[lo:hi] = np.asarray(D.min(axis=1))[: hi - lo]
    keys = np.rint(shortest.astype(np.float64) / motion.speed / RESOLUTION_S).astype(np.int64)
    return keys.reshape(cx.shape).transpose(2, 0, 1)


def level_keys(motion: Motion, level: int, grid: tuple[int, int]) -> np.ndarray:
    """``keys[row, (dx + W) // 2, (dy + W) // 2]`` over every odd offset ``|dx|, |dy| <= W``
    (``W`` = :func:`offset_bound`), one row per failure phase a trial can have."""
    W = offset_bound(level, grid)
    N = motion.phase_grid
    random = motion.failure_phase is None
    # Rows of the positive offsets: every grid phase (random), else the fixed phase's four
    # quarter turns (Motion.row_phases), as for the arrival classes.
    positive = class_keys(motion, level, W, motion.row_phases)
    size = W + 1
    dense = np.zeros((N if random else 1, size, size), np.int64)
    c = np.arange(1, W + 1, 2)
    cx, cy = np.meshgrid(c, c, indexing="ij")
    rows = np.arange(N)
    for q in range(4):
        # (dx, dy) = R^q (cx, cy), R the counter-clockwise quarter turn (x, y) -> (-y, x).
        dx, dy = cx, cy
        for _ in range(q):
            dx, dy = -dy, dx
        ix, iy = (dx + W) // 2, (dy + W) // 2
        if random:
            # A quarter turn q of the offset at phase index m is the positive offset at m - qN/4.
            dense[:, ix, iy] = positive[(rows - q * (N // 4)) % N][:, (cx - 1) // 2, (cy - 1) // 2]
        else:
            dense[0, ix, iy] = positive[q][(cx - 1) // 2, (cy - 1) // 2]
    return dense


def selection_keys(motion: Motion, levels: int, grid: tuple[int, int]) -> list[np.ndarray]:
    """:func:`level_keys` of levels ``2..levels`` (index ``l - 2``)."""
    return [level_keys(motion, level, grid) for level in range(2, levels + 1)]


def cached_selection_keys(motion: Motion, levels: int, grid: tuple[int, int],
                          folder: Path | None) -> list[np.ndarray]:
    """:func:`selection_keys`, taken from the cache ``folder`` when an earlier run left them
    there (keyed by everything they depend on, the code included), else built and left."""
    if folder is None:
        return selection_keys(motion, levels, grid)
    made_from = {"motion": dataclasses.asdict(motion), "levels": levels, "grid": list(grid),
                 "resolution": RESOLUTION_S, "code": _code(), "format": 1}
    digest = hashlib.sha256(json.dumps(made_from, sort_keys=True).encode()).hexdigest()[:24]
    path = Path(folder) / "selection" / f"{digest}.npz"
    names = [f"level{level}" for level in range(2, levels + 1)]
    try:
        with np.load(path) as saved:
            keys = [saved[name] for name in names]
        used(path)
        return keys
    except (OSError, ValueError, KeyError):
        pass  # none yet, or unreadable: built again
    keys = selection_keys(motion, levels, grid)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_npz(path, dict(zip(names, keys)))
    return keys


@functools.cache
def _code() -> str:
    """A digest of the modules a key's value comes from: a change makes old keys unread."""
    from ..geometry import airplane, dubins
    from . import motion

    digest = hashlib.sha256()
    for module in (motion, airplane, dubins, sys.modules[__name__]):
        digest.update(Path(module.__file__).read_bytes())
    return digest.hexdigest()[:16]
