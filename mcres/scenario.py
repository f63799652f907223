"""One failure scenario through the engine, described for people and for other tools.

The engine returns dense grids (:class:`mcres.recovery.Trace`); this module turns them into
the per-UAV state and the ordered list of moves of ``mcres scenario --json`` (SPEC 7).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import jax
import jax.numpy as jnp
import numpy as np

from .config import Config, ConfigError
from .packing import Packing, build_packing
from .recovery import Tables, build_tables, recover


@dataclass(frozen=True)
class Move:
    uav: int
    kind: str  # promote | lend | lender-promote
    from_level: int
    from_cell: tuple[int, int]  # (i, j) at from_level
    to_level: int
    to_cell: tuple[int, int]


@dataclass(frozen=True)
class Scenario:
    """The rules' result for one failed set, UAV by UAV."""

    failed: list[int]
    level: list[int]  # per UAV: final level, 0 if failed
    cell: list[tuple[int, int] | None]  # per UAV: (i, j) at that level, None if failed
    moves: list[Move]
    success: bool
    coverage: float
    qoc: float
    uncovered: list[int]  # leaf ids
    levels: dict[int, int]  # active UAVs per level
    flights: object = None  # mcres.transitions.Flights with transitions enabled (SPEC 6)


class Planner:
    """A config with its packing and engine tables, built once; the API's working object."""

    def __init__(self, config: Config):
        self.config = config
        self.packing: Packing = build_packing(config)
        self.tables: Tables = build_tables(self.packing)

    @cached_property
    def _recover(self):
        return jax.jit(recover)

    def failed_mask(self, failed) -> np.ndarray:
        n = self.packing.n_leaves
        ids = [int(u) for u in failed]
        for u in ids:
            if not 0 <= u < n:
                raise ConfigError("--fail", f"UAV id {u} is out of range 0..{n - 1}")
        if len(set(ids)) != len(ids):
            raise ConfigError("--fail", "a UAV id is listed twice")
        mask = np.zeros(n, dtype=bool)
        mask[ids] = True
        return mask

    @cached_property
    def _recover_batch(self):
        return jax.jit(jax.vmap(recover, in_axes=(None, 0)))

    @cached_property
    def motion(self):
        """What the transitions depend on (:class:`mcres.transitions.Motion`)."""
        from .transitions import Motion

        return Motion.of(self.config, self.packing.leaf_side)

    @property
    def timed(self) -> bool:
        return self.config.timed

    def scenario(self, failed, phase: float | None = None, flights: bool = True) -> Scenario:
        """Apply the recovery rules to the UAVs ``failed`` (ids) with the JAX engine; with
        transitions (and ``flights``), time the movers' flights for level 1's phase ``phase``
        at the failures (default: the config's ``transitions.failure_phase``, else 0)."""
        return self.scenarios([failed], phase, flights)[0]

    def scenarios(self, failed_sets, phase: float | None = None,
                  flights: bool = False) -> list[Scenario]:
        """Several failed sets through the engine in one vmapped call; ``flights`` as in
        :meth:`scenario` (off by default: timing costs about a second per scenario)."""
        masks = np.stack([self.failed_mask(s) for s in failed_sets])
        outcome, trace = jax.device_get(self._recover_batch(self.tables, jnp.asarray(masks)))
        pick = lambda tree, t: jax.tree_util.tree_map(lambda a: a[t], tree)  # noqa: E731
        out = [_describe(self.packing, self.tables, masks[t], pick(outcome, t), pick(trace, t))
               for t in range(len(masks))]
        if flights and self.timed:
            from .transitions import scenario_flights

            if phase is None:
                phase = self.config.transitions.failure_phase or 0.0
            out = [replace(s, flights=scenario_flights(self.motion, self.packing, s.level, s.cell,
                                                       phase)) for s in out]
        return out

    def deployment(self):
        """The initial deployment from the base (:func:`mcres.transitions.deployment`)."""
        from .transitions import default_base, deployment

        return deployment(self.motion, self.packing, default_base(self.config))


def _describe(packing: Packing, tables: Tables, mask, outcome, trace) -> Scenario:
    L, n = packing.levels, packing.n_leaves
    leaf_ij = [tuple(int(v) for v in ij) for ij in packing.cells[0]]
    where = {u: (1, leaf_ij[u]) for u in range(n) if not mask[u]}
    moves: list[Move] = []

    def move(uav: int, kind: str, level: int, cell: tuple[int, int]) -> None:
        from_level, from_cell = where[uav]
        moves.append(Move(uav, kind, from_level, from_cell, level, cell))
        where[uav] = (level, cell)

    for k, level in enumerate(range(2, L + 1)):
        cols = trace.occupant[level - 1].shape[1]
        promoted = trace.promoted[k]
        for j, i in zip(*np.nonzero(promoted >= 0)):  # row-major: the SPEC's cell order
            move(int(promoted[j, i]), "promote", level, (int(i), int(j)))
        for s in np.nonzero(trace.lent[k] >= 0)[0]:
            move(int(trace.lent[k][s]), "lend", level, (int(s % cols), int(s // cols)))
            if trace.lender_promoted[k][s] >= 0:
                t = int(trace.lender[k][s])
                move(int(trace.lender_promoted[k][s]), "lender-promote", level, (t % cols, t // cols))

    level = [0] * n
    cell: list[tuple[int, int] | None] = [None] * n
    for lv, grid in enumerate(trace.occupant, start=1):
        for j, i in zip(*np.nonzero(grid >= 0)):
            level[int(grid[j, i])] = lv
            cell[int(grid[j, i])] = (int(i), int(j))
    for u, (lv, c) in where.items():  # the replayed moves must land where the engine says
        if (level[u], cell[u]) != (lv, c):
            raise RuntimeError(f"the engine's trace of UAV {u} is inconsistent")

    leaf_level = np.asarray(outcome.leaf_level).ravel()[np.asarray(tables.leaf_pos)]
    uncovered = [u for u in range(n) if leaf_level[u] == 0]
    total = tables.total_weight
    return Scenario(
        failed=[int(u) for u in np.nonzero(mask)[0]],
        level=level,
        cell=cell,
        moves=moves,
        success=bool(outcome.success),
        coverage=int(outcome.covered_weight) / total,
        qoc=int(outcome.quality_weight) / (total * 2 ** (L - 1)),
        uncovered=uncovered,
        levels={lv: int(c) for lv, c in enumerate(outcome.levels, start=1)},
    )
