"""The engine's fast paths give exactly what the plain paths give."""

import random

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mcres.engine.failures as failures
from mcres import reference
from mcres.engine.failures import build_failure_tables
from mcres.engine.rules import recover
from mcres.engine.strategy import Strategy


def masks_of(model, count, seed):
    """Random failed sets, a third of them runs of neighbouring ids (they make orphans)."""
    rng, n = random.Random(seed), model.packing.n_leaves
    scenarios = []
    for t in range(count):
        if t % 3 == 2:
            start = rng.randrange(n)
            scenarios.append(sorted({(start + d) % n for d in range(rng.randint(1, n // 4))}))
        else:
            scenarios.append(sorted(rng.sample(range(n), rng.randint(1, n))))
    return scenarios, jnp.asarray(np.stack([model.failed_mask(s) for s in scenarios]))


def untraced(tables, masks, strategy=Strategy()):
    """A batch through the rules as the Monte Carlo runs it, laid out by ``strategy``."""
    return jax.jit(lambda m: strategy.recover(tables, m))(masks)


def assert_same_outcomes(a, b):
    for name, x, y in zip(a._fields, a, b):
        for u, v in zip(jax.tree.leaves(x), jax.tree.leaves(y)):
            assert u.dtype == v.dtype and u.shape == v.shape, name
            assert (np.asarray(u) == np.asarray(v)).all(), name


@pytest.mark.parametrize("count", [64, 63])  # two lanes, and one lane for an odd batch
def test_mapped_path_gives_the_dense_results(campus_model, count):
    tables = campus_model.tables
    scenarios, masks = masks_of(campus_model, count, seed=11)
    dense = untraced(tables, masks)
    mapped = untraced(tables, masks, Strategy(mapped=True))
    assert_same_outcomes(mapped, dense)
    for t, failed in enumerate(scenarios[:20]):
        want = reference.recover(campus_model.packing, failed)
        assert bool(mapped.success[t]) == want.success
        assert [int(v) for v in mapped.levels[t]] == [want.levels[lv] for lv in range(1, 5)]


def test_batched_lending_loop_matches_one_scenario_at_a_time(uh_model):
    tables = uh_model.tables
    _, masks = masks_of(uh_model, 48, seed=5)
    batched = untraced(tables, masks)
    one = jax.jit(lambda m: recover(tables, m, trace=False)[0])
    singles = [one(m) for m in masks]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *singles)
    assert int(batched.moves[:, 1].sum()) > 0  # the scenarios do lend
    assert_same_outcomes(batched, stacked)


@pytest.mark.parametrize("heavy", [False, True])
def test_levels_a_covered_batch_skips_give_the_same_outcomes(uh_model, heavy):
    # At most 3 losses leave every level-2 cell a survivor: after level 2 the whole batch is
    # covered and skips levels 3 and 4 (no losses: level 2 too). One heavy trial makes the
    # batch run every level for all of its trials.
    tables, n = uh_model.tables, uh_model.packing.n_leaves
    rng = random.Random(9)
    scenarios = [sorted(rng.sample(range(n), t % 4)) for t in range(32)]
    if heavy:
        scenarios[5] = list(range(n // 2))
    masks = jnp.asarray(np.stack([uh_model.failed_mask(s) for s in scenarios]))
    batched = untraced(tables, masks)
    one = jax.jit(lambda m: recover(tables, m, trace=False)[0])
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *[one(m) for m in masks])
    assert_same_outcomes(batched, stacked)
    assert (int(batched.top_level.max()) > 2) == heavy
    for t in (0, 3, 5, 7):
        want = reference.recover(uh_model.packing, scenarios[t])
        assert [int(v) for v in batched.levels[t]] == [want.levels[lv] for lv in range(1, 5)]


def test_floyd_words_are_the_trial_keys_bits(uh_model):
    n = uh_model.packing.n_leaves
    key = jax.random.fold_in(jax.random.key(3), 17)
    words = failures._words(key, jnp.int32(n - 40), 40)
    assert (np.asarray(words) == np.asarray(jax.random.bits(key, (n,), jnp.uint32))[n - 40:]).all()


def test_k_of_n_paths_agree_across_block_boundaries(uh_model):
    tables = build_failure_tables(uh_model.packing)
    keys = jax.vmap(lambda t: jax.random.fold_in(jax.random.key(9), t))(jnp.arange(300))

    def draw(k, limit=failures.BITSET_MAX_N):
        return np.asarray(jax.jit(jax.vmap(
            lambda key: failures.k_of_n(key, tables, {"k": jnp.int32(k)}, limit)))(keys))

    ks = (0, 1, 7, 8, 9, 127, 128, 129, 153)
    bitset = {k: draw(k) for k in ks}
    for k in ks:
        mask = draw(k, limit=0)
        assert (mask.sum(axis=1) == k).all(), k
        assert (mask == bitset[k]).all(), k
