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
    with pytest.raises(ConfigError, match=r"policy\.selection.*not implemented"):
        with_policy(uh_config, selection="arrival")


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
