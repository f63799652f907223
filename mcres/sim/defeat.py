"""The smallest failure set found that defeats recovery (SPEC 10), with the set as a witness.

A constructive start from the packing's structure: a top-level cell ``S`` loses every UAV and
each adjacent top-level cell keeps exactly one. No cell inside or next to ``S`` then holds two
UAVs at any level, so nobody can be lent into ``S`` and, at the top level, ``S`` stays
uncovered: the set defeats recovery under either policy. The cheapest such ``S`` starts the
search, which then alternates two moves, each judged by the engine on a vmapped batch of
candidate sets:

- **shrink**: drop one member at a time while the set still defeats recovery (every member is
  tried in one batch; one of those that still defeat is taken at random), down to a set from
  which no single member can be spared;
- **exchange**: a batch of random "drop two, add one" candidates (one smaller) and "drop one,
  add one" swaps (same size, a step on the plateau); a smaller defeating set restarts the
  shrink, else a defeating swap is taken to move on.

Everything is drawn from one seeded generator, so a search is repeatable.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.strategy import Strategy
from .model import Model


@dataclass(frozen=True)
class Search:
    """How long and how widely the search looks; ``batch`` candidate sets per engine call."""

    rounds: int = 200  # exchange rounds
    patience: int = 60  # rounds without a smaller set before stopping
    batch: int = 256
    seed: int = 0


@dataclass
class Found:
    ids: list[int] | None  # ascending, None if nothing defeats recovery (no UAV at all)
    evaluations: int
    start_size: int | None


class Judge:
    """Whether recovery fails, for batches of failed masks, padded to one compiled shape."""

    def __init__(self, model: Model, batch: int):
        self.model, self.batch, self.evaluations = model, batch, 0

    @cached_property
    def _program(self):
        tables, lending = self.model.tables, self.model.config.policy.lending
        strategy = Strategy.choose(tables)
        selection = self.model.selection
        if selection is None:
            return jax.jit(lambda masks: ~strategy.recover(tables, masks, lending).success)
        # selection: arrival at the guarantee's one failure phase, row 0 of the tables (the
        # fixed phase, or phase 0 of the grid: see mcres.sim.guarantee.fixed_phase).
        rows = jnp.zeros(self.batch, jnp.int32)
        return jax.jit(lambda masks: ~strategy.recover(tables, masks, lending, selection,
                                                       rows).success)

    def defeats(self, masks: np.ndarray) -> np.ndarray:
        out = []
        for start in range(0, len(masks), self.batch):
            part = masks[start:start + self.batch]
            padded = np.zeros((self.batch, masks.shape[1]), bool)
            padded[:len(part)] = part
            out.append(np.asarray(self._program(jnp.asarray(padded)))[:len(part)])
            self.evaluations += len(part)
        return np.concatenate(out) if out else np.zeros(0, bool)


def constructive_starts(model: Model) -> np.ndarray:
    """One defeating mask per top-level cell (see the module's text), cheapest first."""
    packing = model.packing
    top = packing.levels
    owner = packing.ancestors[:, top - 1]  # each leaf's top-level cell
    members = [np.flatnonzero(owner == c) for c in range(len(packing.cells[top - 1]))]
    starts = []
    for c, neighbours in enumerate(packing.neighbours(top)):
        mask = np.zeros(packing.n_leaves, bool)
        mask[members[c]] = True
        for other in neighbours[neighbours >= 0]:
            mask[members[other][1:]] = True  # keep one: its lowest id
        starts.append(mask)
    starts = np.array(starts)
    return starts[np.argsort(starts.sum(axis=1), kind="stable")]


def _shrink(judge: Judge, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Drop members while the set still defeats recovery, until none can be dropped."""
    while True:
        members = np.flatnonzero(mask)
        candidates = np.repeat(mask[None], len(members), axis=0)
        candidates[np.arange(len(members)), members] = False
        ok = np.flatnonzero(judge.defeats(candidates))
        if not ok.size:
            return mask
        mask = candidates[rng.choice(ok)]


def _exchanges(mask: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` random neighbours of ``mask``: half drop two and add one, half swap one."""
    members, others = np.flatnonzero(mask), np.flatnonzero(~mask)
    out = np.repeat(mask[None], count, axis=0)
    if not others.size or not members.size:
        return out[:0]
    for t in range(count):
        drop = rng.choice(members, size=min(len(members), 2 if t % 2 == 0 else 1), replace=False)
        out[t, drop] = False
        out[t, rng.choice(others)] = True
    return out


def smallest_defeating_set(model: Model, search: Search = Search(),
                           known: list[int] | None = None) -> Found:
    """Search for the smallest failed set after which recovery fails (module text).

    ``known``: a defeating set found already (the enumeration's witness), also a start.
    """
    n = model.packing.n_leaves
    if n == 0:
        return Found(None, 0, None)
    judge, rng = Judge(model, search.batch), np.random.default_rng(search.seed)
    starts = constructive_starts(model) if model.packing.levels >= 2 else np.ones((1, n), bool)
    if known is not None:
        extra = np.zeros((1, n), bool)
        extra[0, known] = True
        starts = np.concatenate([extra, starts])
    good = starts[judge.defeats(starts)]
    if not good.size:
        everyone = np.ones((1, n), bool)  # with nobody left, nothing is covered
        good = everyone[judge.defeats(everyone)]
        if not good.size:
            return Found(None, judge.evaluations, None)
    start_size = int(good[0].sum())
    best = current = _shrink(judge, good[np.argmin(good.sum(axis=1))], rng)
    idle = 0
    for _ in range(search.rounds):
        if idle >= search.patience:
            break
        candidates = _exchanges(current, search.batch, rng)
        if not len(candidates):
            break
        wins = candidates[judge.defeats(candidates)]
        smaller = wins[wins.sum(axis=1) < current.sum()] if len(wins) else wins
        if len(smaller):
            current = _shrink(judge, smaller[rng.integers(len(smaller))], rng)
        elif len(wins):
            current = wins[rng.integers(len(wins))]
        if current.sum() < best.sum():
            best, idle = current, 0
        else:
            idle += 1
    return Found(np.flatnonzero(best).tolist(), judge.evaluations, start_size)
