"""``mcres guarantee``: statements about every failure set, not a sample (SPEC 10).

For ``k = 1..K`` while ``C(n, k)`` fits the budget, every ``k``-set goes through the engine
(chunks of set indices, each unranked on the device by :mod:`mcres.engine.combinations`) and
the host folds exact counts: successes, the distribution of UAVs per level, of QoC and of
recovery time. Then :mod:`mcres.sim.defeat` searches for the smallest set that defeats
recovery. Failures happen at one fixed phase (``transitions.failure_phase``, else 0), so
every set has one recovery time.
"""

from __future__ import annotations

import copy
import math
import time
from collections import Counter
from dataclasses import dataclass, field

import jax
import numpy as np

from .. import __version__
from ..config import Config, ConfigError
from ..engine.combinations import MAX_SETS, enumeration_params, unrank, unrank_host
from ..geometry.levels import quality_unit
from .defeat import Found, Search, smallest_defeating_set
from .model import Model
from .simulator import Simulator

#: ``mcres guarantee``'s default budget: the most sets of one size it enumerates.
DEFAULT_BUDGET = 50_000_000


@dataclass
class Exact:
    """The exact totals of every failure set of one size ``k``."""

    k: int
    sets: int = 0
    successes: int = 0
    levels: Counter = field(default_factory=Counter)  # tuple of UAVs per level -> sets
    quality: Counter = field(default_factory=Counter)  # quality weight -> sets
    times: Counter = field(default_factory=Counter)  # recovery ms -> sets
    witness: list[int] | None = None  # the first set (colex order) that does not recover
    rows: list = field(default_factory=list)  # per-set rows, kept only when asked (tests)

    def add(self, rows: dict, first: int, n: int, keep: bool) -> None:
        self.sets += len(rows["success"])
        self.successes += int(rows["success"].sum())
        # A level vector as one integer (base n + 1): a 1-D unique is far cheaper than
        # np.unique over rows.
        levels = rows["levels"].astype(np.int64)
        code = (levels * (n + 1) ** np.arange(levels.shape[1])).sum(axis=1)
        values, counts = np.unique(code, return_counts=True)
        for v, c in zip(values.tolist(), counts.tolist()):
            self.levels[tuple(v // (n + 1) ** lv % (n + 1) for lv in range(levels.shape[1]))] += c
        for key, counter in (("quality_weight", self.quality), ("recovery_ms", self.times)):
            if key in rows:
                values, counts = np.unique(rows[key], return_counts=True)
                counter.update(dict(zip(values.tolist(), counts.tolist())))
        failing = np.flatnonzero(~rows["success"])
        if self.witness is None and failing.size:
            self.witness = unrank_host(first + int(failing[0]), n, self.k)
        if keep:
            self.rows.append(rows)

    def document(self, total_weight: int, levels: int) -> dict:
        scale = total_weight * quality_unit(levels)
        out = {
            "k": self.k, "sets": self.sets, "successes": self.successes,
            "failing_sets": self.sets - self.successes,
            "success_fraction": self.successes / self.sets,
            "level_distribution": [{"levels": list(v), "sets": c} for v, c in
                                   sorted(self.levels.items(), key=lambda vc: (-vc[1], vc[0]))],
            "level_mean": [sum(v[lv] * c for v, c in self.levels.items()) / self.sets
                           for lv in range(levels)],
            "qoc": _distribution(self.quality, scale),
            "witness": self.witness,
        }
        if self.times:
            out["recovery_time_s"] = _distribution(self.times, 1000)
        return out


def _distribution(counts: Counter, scale: int) -> dict:
    """Exact mean, extremes and quantiles of integers given as ``{value: sets}``, each
    divided by ``scale`` (the sums stay integers until then)."""
    items = sorted(counts.items())
    values = [v for v, _ in items]
    cumulative = np.cumsum([c for _, c in items])
    total = int(cumulative[-1])

    def quantile(q):  # the smallest value with at least q of the sets at or below it
        return values[int(np.searchsorted(cumulative, max(1, math.ceil(q * total))))] / scale

    return {"min": values[0] / scale, "mean": sum(v * c for v, c in items) / total / scale,
            "p05": quantile(0.05), "p50": quantile(0.5), "p95": quantile(0.95),
            "max": values[-1] / scale, "distinct": len(values)}


def fixed_phase(model: Model) -> Model:
    """``model`` with its failures at one phase: the config's, else 0 (as ``mcres scenario``)."""
    transitions = model.config.transitions
    if transitions.failure_phase is not None:
        return model
    other = copy.copy(model)
    other.__dict__.pop("motion", None)
    other.config = model.config.model_copy(update={"transitions": transitions.model_copy(
        update={"failure_phase": 0.0})})
    return other


def sizes_within(n: int, max_k: int | None, budget: int) -> list[int]:
    """The sizes ``1..`` enumerated: while ``C(n, k) <= budget`` (and ``k <= max_k``)."""
    ks = []
    for k in range(1, n + 1):
        if (max_k is not None and k > max_k) or math.comb(n, k) > budget:
            break
        ks.append(k)
    return ks


def enumerate_sets(model: Model, ks: list[int], devices=None, keep_rows: bool = False,
                   chunk_size: int = 8192) -> list[Exact]:
    """Every set of each size in ``ks`` through the engine; exact totals per size."""
    if not ks:
        return []
    sim = enumeration_simulator(model, ks, devices, chunk_size)
    return [enumerate_size(sim, index, k, keep_rows) for index, k in enumerate(ks)]


def enumeration_simulator(model: Model, ks: list[int], devices=None,
                          chunk_size: int = 8192) -> Simulator:
    """A simulator whose point ``i`` is every set of size ``ks[i]`` (one compiled program)."""
    n = model.packing.n_leaves
    params = [enumeration_params(n, k, max(ks)) for k in ks]
    biggest = max(math.comb(n, k) for k in ks)
    chunk = min(chunk_size, max(256, 1 << (biggest - 1).bit_length()))
    return Simulator(model, chunk_size=chunk, devices=devices, sampling=(unrank, params))


def enumerate_size(sim: Simulator, index: int, k: int, keep_rows: bool = False) -> Exact:
    """Point ``index`` of an :func:`enumeration_simulator`: every set of size ``k``."""
    n = sim.model.packing.n_leaves
    key = jax.random.key(sim.model.config.run.seed)  # unused by the sets; the phase is fixed
    exact, total = Exact(k), math.comb(n, k)
    previous = None
    for start in range(0, total + sim.chunk_size, sim.chunk_size):
        # Launch the next chunk before folding this one: the device does not wait.
        launched = sim._launch(key, start, total, index) if start < total else None
        if previous is not None:
            first, pending = previous
            rows, _, _ = jax.device_get(sim._complete(pending))
            valid = min(sim.chunk_size, total - first)
            exact.add({name: np.asarray(v)[:valid] for name, v in rows.items()}, first, n,
                      keep_rows)
        previous = None if launched is None else (start, launched)
    return exact


def guarantee(model: Model | Config, max_k: int | None = None, budget: int = DEFAULT_BUDGET,
              search: Search | None = None, devices=None, find: bool = True) -> dict:
    """The document of ``mcres guarantee`` (``guarantee.json``); ``find=False`` skips the
    search for the smallest defeating set (an enumeration's witness still counts)."""
    if not 1 <= budget <= MAX_SETS:
        raise ConfigError("--budget", f"must be in 1..{MAX_SETS}, got {budget}")
    model = fixed_phase(model if isinstance(model, Model) else Model(model))
    n, tables = model.packing.n_leaves, model.tables
    t0 = time.perf_counter()
    exact = enumerate_sets(model, sizes_within(n, max_k, budget), devices=devices)
    enum_s = time.perf_counter() - t0
    proved = 0  # every set of at most `proved` failures recovers
    for e in exact:
        if e.successes < e.sets:
            break
        proved = e.k
    witness = next((e.witness for e in exact if e.witness is not None), None)
    t1 = time.perf_counter()
    if find:
        found = smallest_defeating_set(model, search or Search(), known=witness)
    else:
        found = Found(witness, 0, None if witness is None else len(witness))
    search_s = time.perf_counter() - t1
    sets = sum(e.sets for e in exact)
    size = len(found.ids) if found.ids is not None else None
    return {
        "mcres": __version__, "config": model.config.name, "uavs": n,
        "policy": model.config.policy.model_dump(),
        "failure_phase": model.config.transitions.failure_phase,
        "budget": budget, "max_k": max_k,
        "exact": [e.document(tables.total_weight, tables.levels) for e in exact],
        "lower_bound": {"k": proved, "statement": (
            f"every set of at most {proved} failure{'s' if proved > 1 else ''} recovers"
            if proved else "none proved")},
        "min_defeating_set": None if size is None else {
            "size": size, "ids": found.ids, "proved_minimal": size == proved + 1,
            "evaluations": found.evaluations, "start_size": found.start_size},
        "timings_s": {"enumeration": round(enum_s, 3), "search": round(search_s, 3)},
        "sets_checked": sets,
        "sets_per_s": round(sets / enum_s, 1) if enum_s > 0 and sets else None,
    }
