"""How a chunk's trials are laid out for the hardware: a speed choice that never changes a result.

The simulator picks a :class:`Strategy` for its tables and passes it to the chunk program; the
rules (:mod:`mcres.engine.rules`) know nothing of it. Tests pick one explicitly to hold every
layout to the same results.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import jax

from .rules import Outcome, recover_batch
from .tables import Tables

#: Level-1 grids from this many positions on run one trial per lane on CPU (mapped).
MAPPED_GRID_MIN = 4096


@dataclass(frozen=True)
class Strategy:
    """How a chunk's trials go through the rules on the hardware.

    A chunk runs as a loop over batches of trials, each batch vectorised over its trials
    (:func:`~mcres.engine.rules.recover_batch`): a small batch's grids stay in cache and its
    loops end with its own busiest trial. ``batch`` fixes the trials per batch; None takes
    the largest power of two whose level-1 grids hold at most ``batch_positions`` positions
    (at least ``lanes``). ``mapped`` runs a batch instead as a ``lax.map`` over steps of
    ``lanes`` trials side by side, the lanes taken ``batch / lanes`` apart, so that a trial
    axis sharded over devices stays sharded.

    Mapped suits big grids on CPU: a vmapped lending loop runs as long as the batch's busiest
    trial and turns its block slices into gathers and scatters over every trial's grids,
    which on a big grid streams the whole batch's state through memory per loan; mapped, each
    trial loops only over its own orphans and its state stays in cache. Hashable, so a jitted
    program is compiled once per strategy.
    """

    mapped: bool = False
    lanes: int = 2  # one per core of the 2-core development machine
    batch: int | None = None
    batch_positions: int = 8192  # about 32 UH trials: their grids stay in cache
    #: (classes, pool rows) of the arrival tables' fixed-shape view that the chunk program
    #: reads (:class:`~mcres.transits.classes.ClassTables`); what lies past it is looked up
    #: in the whole tables on the host's side. None: sized from the config
    #: (:func:`~mcres.transits.classes.view_for`).
    arrival_view: tuple[int, int] | None = None

    @classmethod
    def choose(cls, tables: Tables, backend: str | None = None) -> "Strategy":
        """The layout for ``tables`` on ``backend`` (default: JAX's)."""
        backend = backend or jax.default_backend()
        return cls(mapped=backend == "cpu" and tables.exists[0].size >= MAPPED_GRID_MIN)

    def batch_size(self, tables: Tables, size: int) -> int:
        """Trials per batch in a slice of ``size`` trials: a power of two that divides it."""
        if self.batch is not None:
            return math.gcd(size, self.batch)
        want = max(self.lanes, self.batch_positions // tables.exists[0].size)
        return math.gcd(size, 1 << (want.bit_length() - 1))

    def recover(self, tables: Tables, failed: jax.Array, lending: bool = True,
                selection=None, rows=None) -> Outcome:
        """The rules over a batch ``failed`` (B, n), laid out as this strategy says;
        ``lending``: whether step B runs (the policy's, SPEC 10); ``selection``: rule C by
        arrival at the trials' failure-phase indices ``rows`` (B,) (SPEC 10)."""
        if not self.mapped:
            return recover_batch(tables, failed, lending, selection, rows)
        size = failed.shape[0]
        lanes = math.gcd(size, self.lanes)

        def split(x):
            return x.reshape((lanes, size // lanes) + x.shape[1:]).swapaxes(0, 1)

        if selection is None:
            out = jax.lax.map(functools.partial(recover_batch, tables, lending=lending),
                              split(failed))
        else:
            out = jax.lax.map(lambda a: recover_batch(tables, a[0], lending, selection, a[1]),
                              (split(failed), split(rows)))
        return jax.tree.map(lambda x: x.swapaxes(0, 1).reshape((size,) + x.shape[2:]), out)
