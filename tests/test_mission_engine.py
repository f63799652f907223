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


def test_engine_sortie_matches_reference_sortie(uh_model):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from mcres.engine.mission import sorties
    from mcres.reference.mission import sortie as reference_sortie

    packing, tables = uh_model.packing, uh_model.tables
    n, duration = packing.n_leaves, 3600.0
    grid = np.linspace(0.0, duration, 13, dtype=np.float32)
    run = jax.jit(sorties)
    rng = np.random.default_rng(16)
    # Whole seconds (exact in float32), a tenth of them within the sortie, some equal.
    life = rng.integers(1, int(duration * 10), size=(24, n)).astype(np.float32)
    life[:, :5] = rng.integers(1, 60, size=(24, 5))  # ties: simultaneous failures
    life[:4, :] = np.minimum(life[:4, :], 3000)  # whole fleets lost: coverage runs out
    times = np.where(life <= duration, life, np.inf).astype(np.float32)
    got = jax.device_get(run(tables, jnp.asarray(times), jnp.float32(duration), jnp.asarray(grid)))
    total, top = tables.total_weight, tables.total_weight * 2 ** (packing.levels - 1)
    losses = 0
    for t in range(len(life)):
        want = reference_sortie(packing, life[t].tolist(), duration)
        assert int(got.n_failures[t]) == want.n_failures
        assert int(got.n_events[t]) == len(want.events)
        assert bool(got.lost[t]) == want.lost and float(got.loss_time[t]) == want.loss_time
        assert 1 - float(got.coverage_s[t]) / duration == pytest.approx(want.coverage_mean, abs=1e-5)
        assert 1 - float(got.qoc_s[t]) / duration == pytest.approx(want.qoc_mean, abs=1e-5)
        kinds = [m.kind for e in want.events for m in e.outcome.moves]
        assert list(got.moves[t]) == [kinds.count(k) for k in ("promote", "lend", "lender-promote")]
        for g, at in enumerate(grid):
            before = [e for e in want.events if e.time <= at]
            cov = before[-1].outcome.coverage if before else 1.0
            assert got.coverage_at[t, g] / total == pytest.approx(cov, abs=1e-4)
            qoc = before[-1].outcome.qoc if before else 1.0
            assert got.quality_at[t, g] / top == pytest.approx(qoc, abs=1e-4)
        losses += want.lost
    assert 0 < losses < len(life)  # both kinds of sortie are checked


def test_failures_per_sortie_match_their_expectation(uh_model):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from mcres.config import KOfN
    from mcres.engine.failures import build_failure_tables, sampler
    from mcres.engine.mission import run_sorties

    n, duration, mtbf, trials = uh_model.packing.n_leaves, 3600.0, 20_000.0, 512
    fail, params = sampler([KOfN(model="k_of_n", k=0)], n)
    out = run_sorties(uh_model.tables, build_failure_tables(uh_model.packing), params[0],
                      jax.random.key(3), jnp.arange(trials, dtype=jnp.int32),
                      jnp.float32(duration), jnp.float32(mtbf), jnp.zeros(1, jnp.float32),
                      fail=fail)
    count = np.asarray(out.n_failures, dtype=float)
    # Each UAV fails within the sortie with p = 1 - exp(-T / mtbf), independently: the count
    # is Binomial(n, p). The tolerance is the normal interval of the mean at 1 - 1e-6.
    p = 1 - np.exp(-duration / mtbf)
    expected, sd = n * p, np.sqrt(n * p * (1 - p) / trials)
    assert abs(count.mean() - expected) < 4.9 * sd
    assert abs(count.var(ddof=1) / (n * p * (1 - p)) - 1) < 0.25  # binomial spread, not more
    assert (np.asarray(out.n_events) == count).all()  # continuous times: no two coincide
    # Trial t is fold_in(key, t) whatever the chunk and batch: a smaller call, other batches,
    # gives the same sorties.
    part = run_sorties(uh_model.tables, build_failure_tables(uh_model.packing), params[0],
                       jax.random.key(3), jnp.arange(40, 56, dtype=jnp.int32),
                       jnp.float32(duration), jnp.float32(mtbf), jnp.zeros(1, jnp.float32),
                       fail=fail, batch=4)
    for got, whole in zip(jax.device_get(part), jax.device_get(out)):
        assert (np.asarray(got) == np.asarray(whole)[40:56]).all()


def test_a_mover_still_in_flight_breaks_off_where_it_joins(uh_model):
    import math

    from mcres.sim.events import run_events

    # Events a second apart: a UAV sent again before it has joined finishes its flight and
    # breaks off from its join-in pose (SPEC 8), up to the phase grid's quantisation of the
    # destination's reference (half a grid step on the circle, see transits/sortie.py).
    motion = uh_model.motion
    step = math.pi / motion.phase_grid
    batches = [(1.0 * k, ids) for k, (_, ids) in enumerate(random_batches(uh_model.packing, 9, 8))]
    last, checked = {}, 0
    for (t, _), event in zip(batches, run_events(uh_model, batches, 0.0, flights=True)):
        for f in event.flights.flights:
            if f.uav in last and last[f.uav][0] + last[f.uav][1].arrival > t:
                joined = last[f.uav][1].join_in
                radius = motion.radius[last[f.uav][1].level - 1]
                assert math.dist(joined[:3], f.break_off[:3]) <= radius * step + 1e-3
                turn = (f.break_off[3] - joined[3] + math.pi) % (2 * math.pi) - math.pi
                assert abs(turn) <= step + 1e-4
                checked += 1
            last[f.uav] = (t, f)
    assert checked >= 2


@pytest.mark.parametrize("name", ["uh_model", "campus_model"])
def test_an_orphan_may_borrow_only_beside_two_uavs(name, request):
    """From a planned state the lending loop visits only the orphans that have a neighbour
    (edge or corner) with two UAVs or more (engine.lending.may_borrow): against a plain
    scan of the row-major grid, over random counts at every level."""
    import jax.numpy as jnp
    import numpy as np

    from mcres.engine.lending import may_borrow
    from mcres.engine.tables import quad_order
    from mcres.geometry.packing import NEIGHBOUR_OFFSETS

    model = request.getfixturevalue(name)
    packing, tables = model.packing, model.tables
    rng = np.random.default_rng(4)
    for level in range(2, packing.levels + 1):
        rows, cols = packing.grid_shape(level)
        for _ in range(4):
            counts = rng.integers(0, 3, size=(rows, cols))
            want = np.zeros((rows, cols), bool)
            for j in range(rows):
                for i in range(cols):
                    want[j, i] = any(0 <= j + dj < rows and 0 <= i + di < cols
                                     and counts[j + dj, i + di] >= 2
                                     for di, dj in NEIGHBOUR_OFFSETS)
            quad = lambda g: quad_order(g, packing.levels, level, packing.roots).ravel()  # noqa: E731
            got = may_borrow(tables, level, jnp.asarray(quad(counts).astype(tables.dtype)))
            assert np.array_equal(np.asarray(got), quad(want)), level
