"""The engine's rules from a planned state (SPEC 8) against the plain-Python reference."""

from __future__ import annotations

import random

import pytest

from mcres.reference.mission import recover_from
from mcres.reference.mission import run_events as reference_events
from mcres.sim.events import from_state, run_events


def random_batches(packing, seed: int, events: int = 8):
    """A random sortie's events: a first batch, then batches of 1-8 new failures, half of
    them UAVs the rules have already moved above level 1 (found by replaying the events so
    far); odd seeds start with a run of consecutive ids (neighbouring leaves), which makes
    orphans and loans."""
    n = packing.n_leaves
    rng = random.Random(seed)
    alive = list(range(n))
    if seed % 2:
        start = rng.randrange(n)
        first = [(start + d) % n for d in range(rng.randint(4, n // 5))]
    else:
        first = rng.sample(alive, rng.randint(1, n // 4))
    batches = [(0.0, first)]
    for k in range(1, events):
        (last,) = reference_events(packing, batches)[-1:]
        alive = [u for u, lv in enumerate(last.outcome.level) if lv]
        high = [u for u in alive if last.outcome.level[u] >= 2]
        ids = set()
        for _ in range(rng.randint(1, 8)):
            pool = high if high and rng.random() < 0.5 else alive
            ids.add(rng.choice(pool))
        batches.append((60.0 * k, sorted(ids)))
    return batches


def as_tuples(moves):
    return [(m.uav, m.kind, m.from_level, m.from_cell, m.to_level, m.to_cell) for m in moves]


@pytest.mark.parametrize("name", ["uh_model", "campus_model"])
def test_engine_matches_reference_event_by_event(name, request):
    model = request.getfixturevalue(name)
    moved_twice = 0
    for seed in range(12):
        batches = random_batches(model.packing, seed, events=10)
        want = reference_events(model.packing, batches)
        got = run_events(model, batches)
        for k, (g, w) in enumerate(zip(got, want)):
            where = (seed, k)
            assert g.level == w.outcome.level, where
            assert g.cell == w.outcome.cell, where
            assert as_tuples(g.moves) == as_tuples(w.outcome.moves), where
            assert (g.success, g.uncovered, g.levels) == (w.outcome.success, w.outcome.uncovered,
                                                         w.outcome.levels), where
            assert g.qoc == pytest.approx(w.outcome.qoc, abs=1e-6)
            moved_twice += sum(m.from_level >= 2 for m in g.moves)
    # The sequences reach the planned-state cases: UAVs already above level 1 move again.
    assert moved_twice > 0


def random_state(packing, rng: random.Random):
    """Any planned state, not only one the rules made: random failures, then random UAVs
    moved to random free seats at random levels (one UAV per cell and level)."""
    n, L = packing.n_leaves, packing.levels
    leaves = [tuple(int(v) for v in ij) for ij in packing.cells[0]]
    cells = {lv: sorted({(i >> (lv - 1), j >> (lv - 1)) for i, j in leaves}) for lv in range(1, L + 1)}
    failed = set(rng.sample(range(n), rng.randint(1, n // 3)))
    where = {u: (1, leaves[u]) for u in range(n)}
    taken = set(where.values())
    for u in rng.sample(range(n), rng.randint(1, n // 6)):
        lv = rng.randint(2, L)
        seat = (lv, rng.choice(cells[lv]))
        if seat not in taken:
            taken.discard(where[u])
            taken.add(seat)
            where[u] = seat
    return where, sorted(failed)


@pytest.mark.parametrize("name", ["uh_model", "campus_model"])
def test_engine_matches_reference_from_any_planned_state(name, request):
    model = request.getfixturevalue(name)
    rng = random.Random(16)
    n = model.packing.n_leaves
    for t in range(40):
        where, failed = random_state(model.packing, rng)
        level = [where[u][0] for u in range(n)]
        cell = [where[u][1] for u in range(n)]
        want = recover_from(model.packing, level, cell, failed)
        got = from_state(model, where, [u in failed for u in range(n)])
        assert (got.level, got.cell) == (want.level, want.cell), t
        assert as_tuples(got.moves) == as_tuples(want.moves), t
        assert (got.success, got.uncovered) == (want.success, want.uncovered), t
