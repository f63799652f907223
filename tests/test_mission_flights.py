"""Transit times inside sorties (SPEC 8): the engine's flights and coverage over time against
the host's event flights (transits/sortie.py) and a plain leaf-by-leaf integral here."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import CONFIGS

#: A coarse phase grid keeps the class tables small (247 classes x 24 x 24 for UH).
GRID = 24


@pytest.fixture(scope="module")
def timed_uh():
    from mcres.config import load_config
    from mcres.engine.flight import build_flight_tables
    from mcres.sim.model import Model
    from mcres.transits.sortie_tables import SortieTables

    config = load_config(CONFIGS / "uh.yaml")
    transitions = config.transitions.model_copy(update={"enabled": True, "phase_grid": GRID})
    model = Model(config.model_copy(update={"transitions": transitions}))
    tables = SortieTables.build(model.motion, model.packing)
    return model, tables, build_flight_tables(model.packing, model.tables, tables)


def host_sortie(model, times: np.ndarray, phase: int, duration: float, grid: np.ndarray):
    """One sortie through the host's events and flights, its coverage and QoC integrated
    leaf by leaf in plain Python: per event the recovery times, then the time averages and
    the values at the grid times."""
    from mcres.sim.events import run_events

    packing = model.packing
    n = packing.n_leaves
    by_time = {}
    for u, t in enumerate(times):
        if t <= duration:
            by_time.setdefault(float(t), []).append(u)
    batches = sorted(by_time.items())
    events = run_events(model, batches, 2 * math.pi * phase / GRID, flights=True)
    leaves = [tuple(int(v) for v in c) for c in packing.cells[0]]
    w = np.asarray(packing.weights, float)
    state = [(1, leaves[u]) for u in range(n)]  # (level, cell), level 0: failed
    arrival = [0.0] * n
    states = [(0.0, list(state), list(arrival))]
    for (time, _), event in zip(batches, events):
        for f in event.flights.flights:
            arrival[f.uav] = time + f.arrival
        state = [(lv, tuple(c) if lv else None) for lv, c in zip(event.level, event.cell)]
        states.append((time, list(state), list(arrival)))

    def at(state, arrival, t):
        """Coverage and QoC at time t of a state."""
        best = np.zeros(n)
        for u, (lv, c) in enumerate(state):
            if lv and arrival[u] <= t:
                for j, (i, k) in enumerate(leaves):
                    if (i >> (lv - 1), k >> (lv - 1)) == c:
                        best[j] = max(best[j], 2.0 ** (1 - lv))
        return float((w * (best > 0)).sum() / w.sum()), float((w * best).sum() / w.sum())

    cov = qoc = 0.0
    ends = [s[0] for s in states[1:]] + [duration]
    for (start, state, arrival), end in zip(states, ends):
        cuts = sorted({start, end} | {a for a in arrival if start < a < end})
        for a, b in zip(cuts[:-1], cuts[1:]):
            c, q = at(state, arrival, a)
            cov, qoc = cov + c * (b - a), qoc + q * (b - a)
    samples = []
    for g in grid:
        start, state, arrival = [s for s in states if s[0] <= g][-1]
        samples.append(at(state, arrival, float(g)))
    recovery = [e.flights.recovery_time for e in events]
    return recovery, cov / duration, qoc / duration, samples


def test_sortie_flights_match_the_host_event_by_event(timed_uh):
    import jax
    import jax.numpy as jnp

    from mcres.engine.mission import sorties

    model, _, flights = timed_uh
    n, duration = model.packing.n_leaves, 3600.0
    rng = np.random.default_rng(16)
    life = rng.exponential(2500.0, size=(6, n)).astype(np.float32)
    life[:, :4] = 0.0  # a t = 0 batch
    # Failures a few seconds apart: UAVs sent again while still flying to their circle.
    life[1, 10:40] = (1000 + 3 * np.arange(30)).astype(np.float32)
    life[2, 5:60] = (200 + 1.5 * np.arange(55)).astype(np.float32)
    times = np.where(life <= duration, life, np.inf).astype(np.float32)
    grid = np.linspace(0.0, duration, 97, dtype=np.float32)
    phase = rng.integers(0, GRID, size=len(times)).astype(np.int32)
    got = jax.device_get(jax.jit(sorties)(model.tables, jnp.asarray(times), jnp.float32(duration),
                                          jnp.asarray(grid), flights, jnp.asarray(phase)))
    total = model.tables.total_weight
    top = total * 2 ** (model.packing.levels - 1)
    waiting = moved = 0
    for t in range(len(times)):
        recovery, cov, qoc, samples = host_sortie(model, times[t], int(phase[t]), duration, grid)
        assert not got.missing[t]
        assert int(got.n_events[t]) == len(recovery)
        np.testing.assert_allclose(got.recovery[t, : len(recovery)], recovery, atol=2e-3)
        assert (got.recovery[t, len(recovery):] == -1).all()
        assert 1 - float(got.coverage_s[t]) / duration == pytest.approx(cov, abs=2e-5)
        assert 1 - float(got.qoc_s[t]) / duration == pytest.approx(qoc, abs=2e-5)
        for g, (c, q) in enumerate(samples):
            assert got.coverage_at[t, g] / total == pytest.approx(c, abs=1e-4), (t, g)
            assert got.quality_at[t, g] / top == pytest.approx(q, abs=1e-4), (t, g)
        waiting += sum(c < 1 for c, _ in samples)
        moved += sum(r > 0 for r in recovery)
    assert moved > 100  # flights take time ...
    assert waiting > 0  # ... and some grid times fall while a cell waits for its mover


def test_the_first_event_is_timed_as_a_fresh_fleet_scenario(timed_uh):
    """At t = 0 from the fresh fleet a sortie's flights are a plain scenario's (SPEC 6),
    timed there by other tables (transits/classes.py): the same recovery times."""
    from mcres.sim.events import run_events
    from mcres.sim.scenario import scenarios

    model, _, _ = timed_uh
    rng = np.random.default_rng(4)
    for k in range(4):
        ids = sorted(rng.choice(model.packing.n_leaves, size=int(rng.integers(1, 30)),
                                replace=False).tolist())
        phase = 2 * math.pi * int(rng.integers(0, GRID)) / GRID
        (event,) = run_events(model, [(0.0, ids)], phase, flights=True)
        (plain,) = scenarios(model, [ids], phase, flights=True)
        assert event.flights.recovery_time == pytest.approx(plain.flights.recovery_time,
                                                            abs=2e-3)
        assert event.flights.phases == pytest.approx(plain.flights.phases)


def test_a_class_table_row_is_the_world_frame_arrival(timed_uh):
    """A quarter-turned class is the world's flight turned: its table row (class frame)
    equals the arrival searched in the world frame with the phases turned back."""
    from mcres.transits.motion import arrivals
    from mcres.transits.sortie_tables import canon, turns

    model, tables, _ = timed_uh
    motion, N = model.motion, GRID
    rng = np.random.default_rng(2)
    for c in rng.choice(len(tables.classes), size=12, replace=False):
        frm, to, cx, cy = (int(v) for v in tables.classes[c])
        for q in range(4):
            dx, dy = cx, cy
            for _ in range(q):
                dx, dy = -dy, dx  # R (x, y) = (-y, x)
            assert tuple(int(v) for v in canon(np.int64(dx), np.int64(dy))) == (q, cx, cy)
            s = int(rng.integers(0, N))
            phi = 2 * math.pi * ((s + q * N // 4) % N) / N
            r = motion.radius[frm - 1]
            start = [r * math.cos(phi), r * math.sin(phi), motion.altitude[frm - 1],
                     phi + math.pi / 2]
            centre = np.array([dx, dy]) * motion.leaf_side / 2
            T, _, _ = arrivals(motion, start, centre, to, turns=turns(motion, frm, to))
            want = np.roll(T[0], -q * N // 4)  # world column m + qN/4 is class column m
            np.testing.assert_allclose(tables.table[c, s], want, rtol=1e-4, atol=2e-3)


SMALL = """
area: {x: [0, 500, 500, 0], y: [0, 0, 400, 400]}
vehicle: {min_loiter_radius: 60, speed: 15}
transitions: {enabled: TIMED, phase_grid: 16}
mission: {duration_s: 3600, mtbf_s: 1200}
run: {trials: 64}
"""


def test_flights_delay_coverage_but_not_the_plan(tmp_path):
    """The same sorties with and without transit times: the rules (hence loss times and
    survival) are the same; flights only make coverage wait, so every time average drops."""
    from mcres.config import parse_config
    from mcres.sim.mission import mission_summary, run_mission
    from mcres.sim.model import Model

    blocks, models = {}, {}
    for timed in ("true", "false"):
        model = models[timed] = Model(parse_config(SMALL.replace("TIMED", timed)))
        total = model.tables.total_weight
        totals = run_mission(model, cache=tmp_path)
        blocks[timed] = mission_summary(model.config, totals, total,
                                        total * 2 ** (model.tables.levels - 1))
    # A second run on the same model calls the sorties' program saved in the cache folder
    # (test_mission_cli holds a saved program to the traced one), with the flight tables
    # already on the model's devices.
    model = models["true"]
    placed = model.__dict__["_sortie_flights"][1]
    assert list((tmp_path / "programs").glob("*.jaxexport"))
    again = mission_summary(model.config, run_mission(model, cache=tmp_path), total,
                            total * 2 ** (model.tables.levels - 1))
    untimed = lambda block: {k: v for k, v in block.items() if k != "trials_per_s"}  # noqa: E731
    assert untimed(again) == untimed(blocks["true"])
    assert model.__dict__["_sortie_flights"][1] is placed
    timed, plain = blocks["true"], blocks["false"]
    assert (timed["transits"], plain["transits"]) == ("timed", "instantaneous")
    assert plain["recovery_time"] is None
    for key in ("loss_time", "survival", "failures_mean", "events_mean", "moves_mean"):
        assert timed[key] == plain[key], key
    assert timed["coverage_mean"]["mean"] < plain["coverage_mean"]["mean"]
    assert timed["qoc_mean"]["mean"] < plain["qoc_mean"]["mean"]
    for key in ("coverage_over_time", "qoc_over_time"):
        assert all(a <= b + 1e-12 for a, b in zip(timed[key]["mean"], plain[key]["mean"]))
    rec = timed["recovery_time"]
    assert rec["events"] == round(timed["events_mean"] * timed["trials"])
    assert 0 < rec["p50"] <= rec["p95"] <= rec["max"] and rec["mean"] > 0


def test_the_report_of_sorties_leads_with_the_sortie():
    from mcres.outputs.report.mission import mission_table, mission_verdict

    mission = {
        "trials": 100, "duration_s": 7200, "mtbf_s": 3600, "failures_mean": 12.5,
        "failures_expected_lifetimes": 12.4, "events_mean": 12.0, "transits": "timed",
        "loss_time": {"lost_fraction": 0.25, "restricted_mean": 6000.0, "p05": 3600.0,
                      "p50": 7200.0},
        "coverage_mean": {"mean": 0.97, "ci": [0.96, 0.98]},
        "qoc_mean": {"mean": 0.8, "ci": [0.79, 0.81]},
        "survival": {"fraction": [1.0, 0.75], "ci_low": [0.96, 0.66], "ci_high": [1.0, 0.82]},
        "recovery_time": {"events": 1200, "mean": 20.0, "p50": 19.5, "p95": 35.25, "max": 60.0},
    }
    text = mission_verdict(mission)
    assert "75.00 % of sorties" in text and "1.00 h in the worst 5 %" in text
    assert "19.50 s later" in text and "35.25 s" in text
    cells = {row[0]: row[1] for row in mission_table(mission).rows}
    assert cells["full coverage kept to the end"] == "0.7500"
    assert cells["recovery time p50 / p95 (s)"] == "19.50 / 35.25"


def test_first_is_nonzero_without_its_scatter():
    import jax.numpy as jnp

    from mcres.engine.flight import first

    rng = np.random.default_rng(3)
    for p in (0.0, 0.02, 0.3, 1.0):
        for n in (1, 7, 153):
            mask = rng.random(n) < p
            for size in (1, 4, 8, 9, n):
                want = np.asarray(jnp.nonzero(mask, size=size, fill_value=n)[0])
                np.testing.assert_array_equal(np.asarray(first(jnp.asarray(mask), size)), want)


def test_the_slot_tiers_change_no_result(timed_uh):
    """Each event's movers, and the trials that search a level reference, are gathered into
    slots in tiers (a slot per cell or the whole batch beyond the last), and levels 3 and up
    run for the trials that need them, a few at a time: any tiers give the same sorties,
    arrivals and references included, as the slots-free program."""
    import functools

    import jax
    import jax.numpy as jnp

    from mcres.engine.mission_timed import timed_sorties

    model, _, flights = timed_uh
    n, duration, trials = model.packing.n_leaves, 3600.0, 40
    rng = np.random.default_rng(5)
    life = rng.exponential(1500.0, size=(trials, n)).astype(np.float32)
    life[:8, :6] = 0.0
    life[8, 10:40] = (1000 + 3 * np.arange(30)).astype(np.float32)  # movers still flying
    times = jnp.asarray(np.where(life <= duration, life, np.inf).astype(np.float32))
    grid = jnp.asarray(np.linspace(0.0, duration, 97, dtype=np.float32))
    phase = jnp.asarray(rng.integers(0, GRID, size=trials).astype(np.int32))

    def run(**tiers):
        program = jax.jit(functools.partial(timed_sorties, **tiers))
        return jax.tree.leaves(jax.device_get(
            program(model.tables, flights, times, jnp.float32(duration), grid, phase)))

    plain = run(slots=(), searches=(), upper=None)
    # The smallest tiers take every branch (each program compiles for seconds); the default
    # tiers' program is held to the host event by event
    # (test_sortie_flights_match_the_host_event_by_event).
    tiny = run(slots=(1,), searches=(1, 4), upper=3)
    for want, got in zip(plain, tiny, strict=True):
        np.testing.assert_array_equal(got, want)


def test_earliest_arrivals_per_cell_are_the_leaves_own(timed_uh):
    """The interval's losses, the samples and the settling time, worked out per level-2 cell
    (flight.earliest), against the same sums leaf by leaf over random planned states and
    arrivals (UAVs in flight, levels without UAVs, leaves without any)."""
    import jax.numpy as jnp

    from mcres.engine import flight as fl

    model, _, _ = timed_uh
    tables, n, L = model.tables, model.packing.n_leaves, model.packing.levels
    pos = np.asarray(tables.leaf_pos)
    w = np.asarray(tables.weight).ravel()[pos].astype(np.float64)
    steps = fl.steps(L)
    rng = np.random.default_rng(8)
    for trial in range(20):
        ids = rng.permutation(n)
        grids = [np.full(np.asarray(e).shape, -1, np.int32) for e in tables.exists]
        leaf = grids[0].reshape(-1)
        keep = rng.random(n) < rng.uniform(0.2, 0.9)
        leaf[pos[keep]] = np.arange(n)[keep]
        free = iter(ids[~keep[ids]])
        for g in grids[1:]:
            flat = g.reshape(-1)
            for c in np.flatnonzero(rng.random(flat.size) < 0.3):
                flat[c] = next(free, -1)
        arrive = np.where(rng.random(n) < 0.5, rng.uniform(0, 900, n), 0.0).astype(np.float32)
        E = np.full((L, n), np.inf)  # E_l over the deployed leaves, leaf by leaf
        for lv, g in enumerate(grids, start=1):
            occ = g.reshape(-1)[pos % g.size]
            here = np.where(occ >= 0, 0.0 if lv == 1 else arrive[np.clip(occ, 0, n - 1)], np.inf)
            E[lv - 1:] = np.minimum(E[lv - 1:], here)
        got = fl.earliest(tables, [jnp.asarray(g) for g in grids], jnp.asarray(arrive))
        t0, t1 = float(rng.uniform(0, 300)), float(rng.uniform(300, 1200))
        late = (w * np.minimum(t1 - t0, np.maximum(0.0, E - t0))).sum(axis=1)
        cov_s, qual_s = fl.interval(tables, got, jnp.float32(t0), jnp.float32(t1))
        assert float(cov_s) == pytest.approx(late[-1], rel=1e-6)
        assert float(qual_s) == pytest.approx(np.dot(steps, late), rel=1e-6)
        for at in (0.0, t0, t1, 2000.0):
            cov = (w * (E <= at)).sum(axis=1)
            want = (int(cov[-1]), int(np.dot(steps, cov)))
            assert tuple(int(x) for x in fl.sample(tables, got, jnp.float32(at))) == want
        assert float(fl.settle(got)) == np.where(np.isfinite(E), E, 0.0).max()


def test_the_movers_are_the_new_occupants_above_level_1(timed_uh):
    """flight.moved (the cells whose occupant changed) names exactly the UAVs whose planned
    level or cell an event changed, over random sorties' events."""
    import jax
    import jax.numpy as jnp

    from mcres.engine import flight as fl
    from mcres.engine.rules import _start
    from mcres.engine.state import advance_batch

    model, _, ft = timed_uh
    tables, n = model.tables, model.packing.n_leaves
    rng = np.random.default_rng(2)
    trials = 64
    grids = jax.vmap(lambda _: _start(tables, jnp.zeros(n, bool)))(jnp.arange(trials))
    known = np.zeros((trials, n), bool)
    step = jax.jit(lambda g, k: advance_batch(tables, g, k)[0])
    where = jax.jit(jax.vmap(lambda g: fl.positions(ft, n, g, tables.leaf_pos)))
    moved = jax.jit(jax.vmap(fl.moved))
    seen = 0
    for event in range(40):
        for t in range(trials):
            alive = np.flatnonzero(~known[t])
            known[t, rng.choice(alive, size=min(len(alive), int(rng.integers(1, 4))),
                                replace=False)] = True
        after = step(grids, jnp.asarray(known))
        (lv0, x0, y0), (lv1, x1, y1) = where(grids), where(after)
        # Who moves, from the planned positions: a new level or cell, and not failed.
        want = np.asarray((lv1 > 0) & ((lv1 != lv0) | (x1 != x0) | (y1 != y0)))
        got = np.asarray(moved(grids, after))
        for t in range(trials):
            ids = sorted(got[t][got[t] >= 0].tolist())
            assert ids == np.flatnonzero(want[t]).tolist(), (event, t)
            seen += len(ids)
        grids = after
    assert seen > 500


@pytest.mark.parametrize("name", ["uh.yaml", "campus.yaml"])
def test_the_sortie_classes_are_every_pair_of_cells_a_move_can_join(name):
    """The classes against their definition, pair of cells by pair of cells: from every
    cell X to every cell S of a level >= 2 within one cell of X's ancestor there, X not S."""
    from mcres.config import load_config
    from mcres.sim.model import Model
    from mcres.transits.sortie_tables import canon, centre_lattice, sortie_classes

    packing = Model(load_config(CONFIGS / name)).packing
    cells = {lv: [tuple(int(v) for v in c) for c in packing.cells[lv - 1]]
             for lv in range(1, packing.levels + 1)}
    found = set()
    for to in range(2, packing.levels + 1):
        for S in cells[to]:
            for lv in range(1, to + 1):
                for X in cells[lv]:
                    A = (X[0] >> (to - lv), X[1] >> (to - lv))
                    if max(abs(A[0] - S[0]), abs(A[1] - S[1])) <= 1 and (lv, X) != (to, S):
                        (sx, sy), (x, y) = centre_lattice(to, S), centre_lattice(lv, X)
                        _, a, b = canon(sx - x, sy - y)
                        found.add((lv, to, int(a), int(b)))
    classes = sortie_classes(packing)
    assert classes.dtype == np.int64 and len(classes) > 200
    assert [tuple(c) for c in classes.tolist()] == sorted(found)
