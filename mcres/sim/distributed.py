"""Runs over several processes (``jax.distributed``): each runs a contiguous, chunk-aligned slice
of the trial indices, and the slices' totals are merged in trial order."""

from __future__ import annotations

import io

import jax
import numpy as np

from ..config import Config
from .accumulator import Accumulator, Point, load_accumulators, save_accumulators
from .model import Model
from .simulator import Simulator, point_params


def run_distributed(config: Config, model: Model, simulator: Simulator) -> list[Point]:
    """This process's slice of every point, merged with the others' (every process gets the
    totals of the whole run)."""
    from jax.experimental import multihost_utils

    me, count = jax.process_index(), jax.process_count()
    trials, chunk = config.run.trials, simulator.chunk_size
    chunks = -(-trials // chunk)
    lo, hi = chunks * me // count * chunk, min(trials, chunks * (me + 1) // count * chunk)
    tables = model.tables
    local = []
    for k, p in enumerate(simulator.points):
        acc = Accumulator(tables.levels, tables.n)
        if lo < hi:
            simulator.run_point(k, hi, config.run.seed, acc=acc, first=lo)
        local.append(Point(point_params(p), acc))
    # Every process sends its totals as bytes; the slices are merged in trial order.
    buffer = io.BytesIO()
    save_accumulators(buffer, local)
    mine = np.frombuffer(buffer.getvalue(), dtype=np.uint8)
    sizes = np.asarray(multihost_utils.process_allgather(np.asarray([mine.size], np.int32))).ravel()
    padded = np.zeros(int(sizes.max()), np.uint8)
    padded[: mine.size] = mine
    gathered = np.asarray(multihost_utils.process_allgather(padded))
    points = None
    for size, row in zip(sizes, gathered):
        theirs = load_accumulators(io.BytesIO(row[: int(size)].tobytes()))
        if points is None:
            points = theirs
        else:
            for mine_point, their_point in zip(points, theirs):
                mine_point.acc.merge(their_point.acc)
    return points
