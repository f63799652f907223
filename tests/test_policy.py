"""SPEC 10's policies: the schema, and the engine held to the reference under each of them."""

import jax
import numpy as np
import pytest
import yaml
from test_engine import random_scenarios
from test_rules import children_by_cell

from mcres import reference
from mcres.config import ConfigError, parse_config
from mcres.sim.scenario import scenarios as run_scenarios
from mcres.sim.simulator import Simulator


def with_policy(config, **policy):
    """``config`` parsed again from YAML with a ``policy:`` block."""
    return parse_config(yaml.safe_dump({**config.model_dump(), "policy": policy}))


def _moves(moves):
    return [(m.uav, m.kind, m.from_level, m.from_cell, m.to_level, m.to_cell) for m in moves]


def test_policy_defaults_and_errors(uh_config):
    assert uh_config.policy.selection == "nearest" and uh_config.policy.lending is True
    with pytest.raises(ConfigError, match=r"policy\.lending"):
        with_policy(uh_config, lending="sometimes")
    with pytest.raises(ConfigError, match=r"policy\.order.*unknown key"):
        with_policy(uh_config, order=1)
    assert with_policy(uh_config, selection="arrival").policy.selection == "arrival"
    off = uh_config.model_dump()
    off["transitions"]["enabled"] = False
    with pytest.raises(ConfigError, match=r"policy\.selection.*transitions\.enabled"):
        parse_config(yaml.safe_dump({**off, "policy": {"selection": "arrival"}}))


@pytest.mark.parametrize("name", ["uh_model", "campus_model"])
def test_engine_without_lending_matches_reference(name, request):
    model = request.getfixturevalue(name).with_policy(lending=False)
    failed_sets = random_scenarios(model.packing.n_leaves, 200, seed=11)
    lends = 0
    for failed, got in zip(failed_sets, run_scenarios(model, failed_sets)):
        want = reference.recover(model.packing, failed, lending=False)
        assert got.level == want.level and got.cell == want.cell, failed
        assert _moves(got.moves) == _moves(want.moves), failed
        assert got.success == want.success and got.uncovered == want.uncovered
        with_loans = reference.recover(model.packing, failed)
        lends += any(m.kind == "lend" for m in with_loans.moves)
    assert lends > 0, "the scenarios must include some that lending changes"


def test_orphan_without_lending_waits_for_its_parent(campus_model):
    # SPEC 3's worked check: an interior level-2 cell loses all four children. With lending
    # a neighbour lends (2 moves at level 2); without, the level-3 parent promotes one.
    cells = children_by_cell(campus_model.packing)
    interior = [c for c, ids in cells.items() if len(ids) == 4 and all(
        len(cells.get((c[0] + di, c[1] + dj), [])) == 4 for di in (-1, 0, 1) for dj in (-1, 0, 1))]
    assert interior
    failed = cells[interior[0]]
    lent, = run_scenarios(campus_model, [failed])
    alone, = run_scenarios(campus_model.with_policy(lending=False), [failed])
    assert [m.kind for m in lent.moves] == ["lend", "lender-promote"] and lent.success
    assert "lend" not in [m.kind for m in alone.moves] and alone.success
    assert max(m.to_level for m in alone.moves) == 3


def test_explicit_default_policy_is_bit_identical(uh_config):
    explicit = with_policy(uh_config, selection="nearest", lending=True)
    rows = []
    for config in (uh_config, explicit):
        from mcres.sim.model import Model

        sim = Simulator(Model(config.with_run(trials=512)), chunk_size=512)
        out, _, _ = jax.device_get(sim.chunk(jax.random.key(3), 0, 512, index=5))
        rows.append(out)
    for key in rows[0]:
        np.testing.assert_array_equal(rows[0][key], rows[1][key])


# --- selection: arrival (SPEC 10) -------------------------------------------------------------

GRID = 16  # a coarse phase grid keeps the tables and the reference quick; the rule is the same


def arrival_config(config, climb: float | None = None, failure_phase=None):
    """``config`` under ``selection: arrival`` on a coarse phase grid; a steep ``climb`` lifts
    the climb-limited floor under which every level-2 arrival ties (then distance decides)."""
    doc = config.model_dump()
    doc["policy"] = {"selection": "arrival"}
    doc["transitions"] = {**doc["transitions"], "phase_grid": GRID, "failure_phase": failure_phase}
    if climb is not None:
        doc["vehicle"]["max_climb_deg"] = climb
    return parse_config(yaml.safe_dump(doc))


@pytest.fixture(scope="module")
def steep_campus(campus_config):
    from mcres.sim.model import Model

    return Model(arrival_config(campus_config, climb=40.0))


@pytest.fixture(scope="module")
def uh_arrival(uh_config):
    from mcres.sim.model import Model

    return Model(arrival_config(uh_config, climb=40.0))


def test_engine_arrival_keys_equal_the_references(steep_campus):
    # The engine's dense tables (positive offsets, quarter turns by symmetry) against the
    # reference's key, computed offset by offset in the world's orientation.
    from mcres.transits.selection import selection_keys

    model = steep_campus
    keys = selection_keys(model.motion, model.packing.levels, model.packing.grid_shape(1))
    rng = np.random.default_rng(4)
    spread = set()
    for row in (0, 3, 9):
        key = reference.arrival_key(model.motion, 2 * np.pi * row / GRID)
        for level in range(2, model.packing.levels + 1):
            table = keys[level - 2]
            W = table.shape[1] - 1
            for dx, dy in 2 * rng.integers(-(W + 1) // 2, (W + 1) // 2, (12, 2)) + 1:
                got = int(table[row, (dx + W) // 2, (dy + W) // 2])
                assert got == key(level, int(dx), int(dy)), (row, level, dx, dy)
                spread.add(got)
    assert len(spread) > 20  # the keys tell offsets apart


def _check_against_reference(model, failed_sets, phase):
    key = reference.arrival_key(model.motion, phase)
    changed = 0
    for failed, got in zip(failed_sets, run_scenarios(model, failed_sets, phase=phase)):
        want = reference.recover(model.packing, failed, arrival=key)
        assert got.level == want.level and got.cell == want.cell, failed
        assert _moves(got.moves) == _moves(want.moves), failed
        assert got.success == want.success and got.uncovered == want.uncovered
        changed += reference.recover(model.packing, failed).cell != want.cell
    return changed


def test_engine_arrival_matches_reference_fixed_phase(campus_config):
    from mcres.sim.model import Model

    model = Model(arrival_config(campus_config, climb=40.0, failure_phase=1.0))
    changed = _check_against_reference(model, random_scenarios(model.packing.n_leaves, 60, 21),
                                       1.0)
    assert changed > 10, "arrival must pick other movers than nearest in these scenarios"


def test_engine_arrival_matches_reference_on_the_phase_grid(uh_arrival):
    # A random failure phase: the scenario's phase picks its row of the tables.
    sets = random_scenarios(uh_arrival.packing.n_leaves, 40, seed=8)
    assert _check_against_reference(uh_arrival, sets, 2 * np.pi * 5 / GRID) > 10


def test_arrival_monte_carlo_matches_reference_per_trial(uh_arrival):
    # The Monte-Carlo program (batched, levels skipped, each trial its own failure phase)
    # against the reference at each trial's phase.
    from mcres.sim.simulator import sample_failures

    point, trials = 9, 48  # k = 50
    sim = Simulator(uh_arrival, chunk_size=48)
    rows, _, _ = jax.device_get(sim.chunk(jax.random.key(0), 0, trials, point))
    masks = sample_failures(sim, range(trials), 0, point)
    phases = set()
    for t in range(trials):
        row = int(rows["phase_index"][t])
        phases.add(row)
        key = reference.arrival_key(uh_arrival.motion, 2 * np.pi * row / GRID)
        want = reference.recover(uh_arrival.packing, masks[t].nonzero()[0].tolist(), arrival=key)
        assert [want.levels[lv] for lv in sorted(want.levels)] == rows["levels"][t].tolist(), t
        assert bool(rows["success"][t]) == want.success
        kinds = [sum(m.kind == k for m in want.moves) for k in ("promote", "lend",
                                                                 "lender-promote")]
        assert kinds == rows["moves"][t].tolist(), t
    assert len(phases) > 8
    # The layout big areas get on CPU (lanes mapped over the batch) gives the same rows.
    from mcres.engine.strategy import Strategy

    mapped = Simulator(uh_arrival, chunk_size=48, strategy=Strategy(mapped=True))
    other, _, _ = jax.device_get(mapped.chunk(jax.random.key(0), 0, trials, point))
    for name in ("levels", "moves", "success", "quality_weight", "recovery_ms"):
        np.testing.assert_array_equal(np.asarray(other[name]), np.asarray(rows[name]), name)


def test_arrival_changes_the_movers_and_their_times(uh_arrival):
    # Same trials, both rules: arrival moves other UAVs, so the per-trial times differ
    # somewhere. (Not which is sooner: arrival is greedy per mover, README, policies.)
    # The Monte-Carlo test's chunk of 48: its arrival program serves here too.
    near = uh_arrival.with_policy(selection="nearest")
    out = []
    for model in (near, uh_arrival):
        sim = Simulator(model, chunk_size=48)
        rows, _, _ = jax.device_get(sim.chunk(jax.random.key(1), 0, 48, 4))  # k = 19
        out.append({k: np.asarray(v) for k, v in rows.items()})
    assert (out[0]["phase_index"] == out[1]["phase_index"]).all()  # common random numbers
    assert (out[0]["recovery_ms"] != out[1]["recovery_ms"]).any()
    assert (out[0]["n_failed"] == out[1]["n_failed"]).all()


def test_arrival_needs_transit_times(uh_model):
    off = uh_model.config.model_copy(update={"transitions": uh_model.config.transitions.model_copy(
        update={"enabled": False})})
    from mcres.sim.model import Model

    with pytest.raises(ConfigError, match=r"policy\.selection"):
        Model(off).with_policy(selection="arrival")


def test_guarantee_under_arrival_matches_the_reference():
    # The enumeration and the defeating-set search run at one phase (here the grid's 0):
    # every set of size 1 and 2 against the reference under arrival at that phase.
    from test_guarantee import small_config_text

    from mcres.engine.combinations import unrank_host
    from mcres.sim.defeat import Search, smallest_defeating_set
    from mcres.sim.guarantee import enumerate_sets, fixed_phase
    from mcres.sim.model import Model

    text = small_config_text("plus").replace("transitions: {enabled: false}\n", "")
    model = fixed_phase(Model(arrival_config(parse_config(text), climb=40.0)))
    key = reference.arrival_key(model.motion, 0.0)
    for e in enumerate_sets(model, [1, 2], keep_rows=True):
        rows = {name: np.concatenate([r[name] for r in e.rows]) for name in e.rows[0]}
        for index in range(e.sets):
            failed = unrank_host(index, model.packing.n_leaves, e.k)
            want = reference.recover(model.packing, failed, arrival=key)
            assert list(rows["levels"][index]) == [want.levels[1], want.levels[2]], failed
            assert bool(rows["success"][index]) == want.success
    found = smallest_defeating_set(model, Search(rounds=10, patience=5, seed=1))
    assert reference.recover(model.packing, found.ids, arrival=key).success is False


def test_cli_refuses_arrival_without_transitions(tmp_path, uh_config):
    import subprocess
    import sys

    doc = uh_config.model_dump()
    doc["transitions"]["enabled"] = False
    doc["policy"] = {"selection": "arrival"}
    path = tmp_path / "off.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "mcres.cli", "run", str(path), "--out", str(out)],
                          capture_output=True, text=True)
    assert done.returncode == 2, done.stderr
    assert "policy.selection" in done.stderr and "Traceback" not in done.stderr
    assert not out.exists()


def test_arrival_keys_are_cached_on_disk(tmp_path, campus_config, monkeypatch):
    from mcres.sim.model import Model
    from mcres.transits import selection

    model = Model(arrival_config(campus_config, failure_phase=0.5))
    args = (model.motion, model.packing.levels, model.packing.grid_shape(1))
    built = selection.cached_selection_keys(*args, tmp_path)
    assert list((tmp_path / "selection").glob("*.npz"))

    def rebuilt(*_):
        raise AssertionError("the keys were built again")

    monkeypatch.setattr(selection, "selection_keys", rebuilt)
    again = selection.cached_selection_keys(*args, tmp_path)
    assert all(np.array_equal(a, b) for a, b in zip(built, again)) and len(again) == len(built)
    other = Model(arrival_config(campus_config, failure_phase=0.7))  # another phase: other keys
    with pytest.raises(AssertionError, match="built again"):
        selection.cached_selection_keys(other.motion, *args[1:], tmp_path)
