"""The Monte-Carlo program: one jitted call runs a chunk of trials (SPEC 5).

Trial ``t`` draws its failures from ``fold_in(key(seed), t)``; the chunk returns per-trial
integers and per-leaf totals for the host to fold (:mod:`mcres.sim.accumulator`).
"""

from __future__ import annotations

from functools import partial
from typing import Callable

import jax
import jax.numpy as jnp
from jax.sharding import PartitionSpec

from ..transits.classes import distinct_first, level_codes
from ..transits.times import chunk_times
from .failures import FailureTables, failure_phase_index
from .strategy import Strategy
from .tables import Tables


# ``speed`` is traced (a sweep over vehicle.speed reuses the program); the rest are static.
@partial(jax.jit, static_argnames=("fail", "phase_grid", "random_phase", "mesh", "strategy",
                                   "lending", "by_index"))
def run_chunk(tables: Tables, ftables: FailureTables, params: dict, key: jax.Array,
              index: jax.Array, trials: jax.Array, movers=None, arrivals=None, *, fail: Callable,
              phase_grid: int = 0, random_phase: bool = False, speed: float = 0.0, mesh=None,
              strategy: Strategy = Strategy(), lending: bool = True, by_index: bool = False,
              selection=None):
    """The trials ``index`` (those ``< trials`` count): per-trial rows and per-leaf totals.

    Jitted once per table shapes, failure model and chunk size; every argument but ``fail`` is
    traced, so new seeds, sweep values and configs of the same shape reuse the program.

    With a ``mesh`` (a 1-D :class:`jax.sharding.Mesh` over axis ``"trials"``), each device runs
    its slice of ``index`` as a program of its own (``shard_map``) and only the per-leaf totals
    are summed across devices. Partitioned by plain sharded ``jit`` instead, the lending loops'
    stop test spans the whole chunk, so the devices would wait for one another at every loop
    step.

    With ``movers`` (:class:`mcres.transits.classes.MoverTables`), also what the transit times
    need: every mover's class code per level and each trial's failure phase (an index on the
    phase grid). With ``arrivals`` too (the fixed-shape view of
    :meth:`mcres.transits.classes.ClassTables.device`), also the transit times from those tables
    (``"times"``; where one is ``missing``, tabulate and call
    :func:`mcres.transits.times.codes_times` on the whole tables).

    ``lending`` (the config's ``policy.lending``, SPEC 10) says whether step B runs.
    ``by_index``: ``fail`` takes the trial index instead of its key (``fail(t, ftables,
    params)``): the guarantee's enumeration of failure sets, which unranks set ``t``.
    ``selection`` (:class:`mcres.engine.selection.Selection`, SPEC 10's ``arrival``): rule C
    by arrival at each trial's failure phase (needs ``movers``, the transit times' options).
    """
    options = dict(fail=fail, phase_grid=phase_grid, random_phase=random_phase, strategy=strategy,
                   lending=lending, by_index=by_index)
    args = (tables, ftables, params, key, index, trials, movers, arrivals, speed, selection)
    if mesh is None:
        return _chunk(*args, axis=None, **options)
    P = PartitionSpec
    split = P("trials")
    timing = None
    if movers is not None:
        timing = {"codes": split, "row": split}
        if arrivals is not None:
            timing["times"] = split
    local = jax.shard_map(partial(_chunk, axis="trials", **options), mesh=mesh,
                          in_specs=(P(),) * 4 + (split,) + (P(),) * 5,
                          out_specs=(split, P(), P(), timing), check_vma=False)
    return local(*args)


def _chunk(tables, ftables, params, key, index, trials, movers, arrivals, speed, selection,
           *, fail, phase_grid, random_phase, strategy, axis, lending=True, by_index=False):
    """:func:`run_chunk` on one device's trials; totals are summed over mesh ``axis``.

    The trials go through in batches laid out by ``strategy`` (a loop over batches, each batch
    vectorised): a small batch's state stays in cache, and its lending and timing loops run
    only as long as its own busiest trial.
    """
    size = index.shape[0]
    step = strategy.batch_size(tables, size)

    # The draws, for the whole slice at once: their loops (Floyd's steps) launch many small
    # kernels, which a small batch would not amortise.
    keys = jax.vmap(partial(jax.random.fold_in, key))(index)
    failed = jax.vmap(lambda k: fail(k, ftables, params))(index if by_index else keys)
    phase = (jax.vmap(partial(failure_phase_index, phase_grid=phase_grid))(keys)
             if random_phase else jnp.zeros(size, jnp.int32))

    def movers_of(out):
        """Per level, the batch's mover codes and distinct codes; a level no trial of the
        batch reaches skips the work (at the paper's 19 losses, levels 3 and 4)."""
        parts = []
        for k, level in enumerate(range(2, tables.levels + 1)):
            def of_level(occupant, k=k, level=level):
                codes = jax.vmap(partial(level_codes, movers, k))(occupant)
                return (codes, *jax.vmap(partial(distinct_first, level=level))(codes))

            occupant = out.occupant[k]
            # No mover: codes and distinct codes -1, counts 0.
            empty = tuple(jnp.full(part.shape, fill, part.dtype) for part, fill in
                          zip(jax.eval_shape(of_level, occupant), (-1, -1, 0, 0)))
            parts.append(jax.lax.cond((occupant >= 0).any(), of_level, lambda _, e=empty: e,
                                      occupant))
        return tuple(tuple(part) for part in zip(*parts))

    def one_batch(args):
        index, failed, row = args
        if selection is None:
            out = strategy.recover(tables, failed, lending)
        else:  # rule C by arrival needs each trial's failure phase (its row)
            out = strategy.recover(tables, failed, lending, selection, row)
        moved = None if movers is None else movers_of(out)
        valid = (index < trials)[:, None]
        leaf_level = out.leaf_level.reshape(step, -1)  # (step, level-1 grid positions)
        # Count over the trials first; the leaves are picked out once, at the end.
        counts = (((leaf_level == 0) & valid).sum(axis=0, dtype=jnp.int32),
                  ((leaf_level >= 2) & valid).sum(axis=0, dtype=jnp.int32))
        rows = {name: getattr(out, name) for name in
                ("success", "n_failed", "levels", "top_level", "moves",
                 "covered_weight", "quality_weight")}
        if moved is None:
            return rows, counts, None
        codes, distinct, multiplicity, count = moved
        # Only the codes go out, for the host to tabulate what a chunk misses: the distinct
        # codes and their counts can be derived from them, and writing them out costs time.
        timing = {"codes": codes, "row": row}
        if arrivals is not None:
            # In the same program: no second dispatch, no round trip of the codes.
            timing["times"] = chunk_times(*arrivals, distinct, multiplicity, count, row,
                                          phase_grid=phase_grid, random_phase=random_phase,
                                          speed=speed)
        return rows, counts, timing

    batches = lambda x: x.reshape((size // step, step) + x.shape[1:])  # noqa: E731
    rows, counts, timing = jax.lax.map(one_batch, (batches(index), batches(failed), batches(phase)))
    trials_first = lambda x: x.reshape((size,) + x.shape[2:])  # noqa: E731
    rows = jax.tree.map(trials_first, rows)
    total = (lambda x: x) if axis is None else partial(jax.lax.psum, axis_name=axis)
    uncovered, high = (total(c.sum(axis=0))[tables.leaf_pos] for c in counts)
    if timing is None:
        return rows, uncovered, high, None
    return rows, uncovered, high, jax.tree.map(trials_first, timing)


#: Engine memory per trial and level-1 grid position, bytes: what configs/large.yaml peaks
#: at over chunk sizes, with a margin (CHANGELOG.md has the measurement).
BYTES_PER_GRID_LEAF = 64


def chunk_for_memory(tables: Tables, memory_mb: int) -> int:
    """The largest power-of-two chunk whose engine state fits in ``memory_mb``."""
    fit = max(1, memory_mb * 2**20 // (BYTES_PER_GRID_LEAF * tables.exists[0].size))
    return 1 << (fit.bit_length() - 1)
