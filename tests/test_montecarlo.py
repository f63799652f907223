"""Failure models and the Monte-Carlo driver: determinism, chunking, the models' laws."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from mcres.engine.failures import (
    BITSET_MAX_N,
    build_failure_tables,
    cluster,
    cluster_points,
    iid,
    k_of_n,
)
from mcres.engine.strategy import Strategy
from mcres.sim.model import Model
from mcres.sim.simulate import simulate
from mcres.sim.simulator import Simulator


def keys(count, seed=0):
    return jax.vmap(lambda t: jax.random.fold_in(jax.random.key(seed), t))(jnp.arange(count))


def test_k_of_n_fails_exactly_k_distinct(uh_model):
    tables = build_failure_tables(uh_model.packing)
    for k in (0, 1, 19, 152, 153):
        masks = jax.vmap(lambda key: k_of_n(key, tables, {"k": jnp.int32(k)}))(keys(2000))
        assert (np.asarray(masks).sum(axis=1) == k).all()


def test_k_of_n_is_uniform_over_uavs(uh_model):
    tables = build_failure_tables(uh_model.packing)
    trials, k, n = 20_000, 19, tables.n
    masks = np.asarray(jax.vmap(lambda key: k_of_n(key, tables, {"k": jnp.int32(k)}))(keys(trials)))
    # each UAV fails with probability k/n; all n per-UAV counts inside a 99.9% Bonferroni band
    lo, hi = stats.binom.interval(1 - 0.001 / n, trials, k / n)
    counts = masks.sum(axis=0)
    assert ((counts >= lo) & (counts <= hi)).all()


def test_iid_mean_within_a_999_interval(uh_model):
    tables = build_failure_tables(uh_model.packing)
    trials, p = 4000, 0.13
    masks = np.asarray(jax.vmap(lambda key: iid(key, tables, {"p": jnp.float32(p)}))(keys(trials)))
    total = trials * tables.n
    lo, hi = stats.binom.interval(0.999, total, p)
    assert lo <= masks.sum() <= hi


def test_cluster_fails_only_uavs_within_the_radius(uh_model):
    tables = build_failure_tables(uh_model.packing)
    params = {"count": jnp.int32(2), "radius": jnp.float32(150.0), "p_inside": jnp.float32(1.0)}
    ks = keys(500, seed=3)
    masks = np.asarray(jax.vmap(lambda key: cluster(key, tables, params, 3))(ks))
    # the same key split the same way gives the centres the model used
    centres = np.asarray(jax.vmap(lambda key: cluster_points(jax.random.split(key)[0], tables, 3))(ks))
    d = np.linalg.norm(np.asarray(tables.centers)[None, :, None, :] - centres[:, None, :2, :], axis=-1)
    within = (d <= 150.0 + 1e-3).any(axis=2)
    assert not (masks & ~within).any()
    assert masks.any()
    clearly_inside = (d <= 150.0 - 1e-3).any(axis=2)
    assert (masks | ~clearly_inside).all()  # p_inside = 1: everyone inside fails


def test_cluster_centres_fall_inside_the_area(campus_model):
    import shapely

    tables = build_failure_tables(campus_model.packing)
    pts = np.asarray(cluster_points(jax.random.key(0), tables, 2000)) + campus_model.packing.origin
    inside = shapely.contains_xy(campus_model.packing.area.buffer(1e-3), pts[:, 0], pts[:, 1])
    assert inside.all()


def acc_totals(a):
    return (a.trials, a.success, a.failed, a.level_count.tolist(), a.top_level.tolist(),
            a.moves.tolist(), a.covered_weight, a.quality_weight, a.qoc_hist.tolist(),
            a.leaf_uncovered.tolist(), a.leaf_high.tolist(),
            a.time_ms, a.time_sq, a.distance_dm, a.time_hist.tolist())


def integer_totals(result):
    return [acc_totals(p.acc) for p in result.points]


@pytest.fixture(scope="module")
def short_uh(uh_config):
    sweep = uh_config.sweep.model_copy(update={"values": [60.0, 150.0]})
    # A coarse phase grid: cheaper arrival rows, the same code.
    transitions = uh_config.transitions.model_copy(update={"phase_grid": 72})
    return uh_config.model_copy(update={"sweep": sweep, "transitions": transitions})


# The chunk sizes of this module's runs are few (each compiles its own program): 256 and 512.


def test_same_seed_same_summary(short_uh):
    a = simulate(short_uh, trials=3000, seed=11, chunk_size=512).summary()["points"]
    b = simulate(short_uh, trials=3000, seed=11, chunk_size=512).summary()["points"]
    c = simulate(short_uh, trials=3000, seed=12, chunk_size=512).summary()["points"]
    assert a == b
    assert a != c


def test_chunk_size_does_not_change_integer_results(short_uh):
    small = simulate(short_uh, trials=5000, seed=2, chunk_size=256)  # the last chunks short
    large = simulate(short_uh, trials=5000, seed=2, chunk_size=512)
    assert integer_totals(small) == integer_totals(large)


def test_batches_inside_a_chunk_do_not_change_results(short_uh):
    # A chunk runs as a loop over batches; their size must not show in any total, times too.
    model = Model(short_uh)
    accs = []
    for batch in (None, 2):
        simulator = Simulator(model, chunk_size=512, strategy=Strategy(batch=batch))
        accs.append(simulator.run_point(1, 1000, seed=5))
    assert acc_totals(accs[0]) == acc_totals(accs[1])
    assert accs[0].time_ms > 0 and accs[0].moves[1] > 0  # timed, and lends happened


def test_summary_points_follow_the_contract(short_uh):
    summary = simulate(short_uh, trials=500, seed=0).summary()
    points = summary["points"]
    assert [p["params"]["k"] for p in points] == [19, 60, 150]
    first = points[0]
    assert set(first) == {"params", "trials", "success", "levels_mean", "top_level_hist", "qoc",
                          "coverage_mean", "moves_mean", "failed_mean", "recovery_time",
                          "distance_mean"}
    times = first["recovery_time"]
    assert set(times) == {"mean", "p05", "p50", "p95"}
    assert 0 < times["p05"] <= times["p50"] <= times["p95"] and first["distance_mean"] > 0
    assert first["trials"] == 500 and first["failed_mean"] == 19
    lo, hi = first["success"]["ci"]
    assert lo <= first["success"]["rate"] <= hi
    assert sum(first["top_level_hist"].values()) == 500
    assert sum(first["levels_mean"].values()) == pytest.approx(153 - 19)
    assert 0 <= first["qoc"]["p05"] <= first["qoc"]["p50"] <= first["qoc"]["p95"] <= 1
    assert set(first["moves_mean"]) == {"promote", "lend", "lender-promote"}
    assert "wall_s" in summary["provenance"]


def test_k_above_the_fleet_is_refused(uh_config, uh_model):
    from mcres.config import ConfigError, KOfN

    config = uh_config.model_copy(update={"failures": KOfN(model="k_of_n", k=154), "sweep": None})
    uh_planner_copy = type(uh_model)(config)
    with pytest.raises(ConfigError, match="failures.k"):
        Simulator(uh_planner_copy)


def test_chunk_size_is_capped_by_the_memory_budget(uh_config):
    from mcres.engine.chunk import BYTES_PER_GRID_LEAF
    from mcres.sim.model import Model

    config = uh_config.with_run(memory_mb=16, chunk_size=1 << 20, trials=10**6)
    simulator = Simulator(Model(config))
    per_trial = BYTES_PER_GRID_LEAF * simulator.model.tables.exists[0].size
    assert simulator.chunk_size * per_trial <= 16 * 2**20 < 2 * simulator.chunk_size * per_trial


def test_k_of_n_bitset_and_mask_paths_draw_the_same_sets(uh_model):
    tables = build_failure_tables(uh_model.packing)
    draw = lambda limit: np.asarray(jax.vmap(  # noqa: E731
        lambda key: k_of_n(key, tables, {"k": jnp.int32(40)}, bitset_max_n=limit))(keys(500)))
    assert (draw(0) == draw(BITSET_MAX_N)).all()


@pytest.mark.parametrize("trials, cap, chunk", [
    (2000, None, 2048),  # one chunk
    (10_000, None, 5120),  # two: fewer would not let the host fold while the devices run
    (200_000, None, 50_176),  # four, each far above MIN_CHUNK
    (1_000_000, None, 62_720),  # as many as the default cap of 65,536 needs
    (200_000, 8192, 8192),  # a config's own chunk_size still caps the chunk
])
def test_a_run_is_split_into_even_chunks(uh_config, trials, cap, chunk):
    run = {"trials": trials} if cap is None else {"trials": trials, "chunk_size": cap}
    simulator = Simulator(Model(uh_config.with_run(**run)))
    assert simulator.chunk_size == chunk
    chunks = -(-trials // chunk)
    assert (chunks - 1) * chunk < trials <= chunks * chunk


def test_each_process_of_a_distributed_run_gets_up_to_four_chunks(uh_config, monkeypatch):
    monkeypatch.setattr(jax, "process_count", lambda: 3)
    simulator = Simulator(Model(uh_config.with_run(trials=200_000)))
    assert simulator.chunk_size == 16_896  # 12 chunks, four for each of the 3 processes
    assert 11 * 16_896 < 200_000 <= 12 * 16_896


def test_the_trace_has_a_point_every_trace_step_whatever_the_chunk():
    from mcres.sim.accumulator import TRACE_STEP, Accumulator

    success = np.random.default_rng(0).random(3 * TRACE_STEP + 100) < 0.9
    rows = lambda part: {"success": part, "n_failed": np.zeros(len(part), np.int32),  # noqa: E731
                         "levels": np.ones((len(part), 2), np.int32),
                         "top_level": np.ones(len(part), np.int32),
                         "moves": np.zeros((len(part), 3), np.int32),
                         "covered_weight": np.full(len(part), 4, np.int32),
                         "quality_weight": np.full(len(part), 4, np.int32)}
    leaves = np.zeros(3, np.int64)
    one, many = Accumulator(2, 3), Accumulator(2, 3)
    one.add(rows(success), leaves, leaves, 4)
    for part in np.split(success, [1000, TRACE_STEP + 1000]):  # chunks shorter and longer
        many.add(rows(part), leaves, leaves, 4)
    running = np.cumsum(success)
    for acc in (one, many):
        for trials, successes in acc.trace:
            assert successes == running[trials - 1]
        steps = np.diff([0] + [t for t, _ in acc.trace])
        assert steps.max() <= TRACE_STEP and acc.trace[-1] == (len(success), running[-1])
    assert [t for t, _ in one.trace] == [TRACE_STEP, 2 * TRACE_STEP, 3 * TRACE_STEP,
                                         len(success)]
    assert [t for t, _ in many.trace] == [1000, TRACE_STEP + 1000, 2 * TRACE_STEP + 1000,
                                          len(success)]
    assert one.level_count.tolist() == [len(success)] * 2 and one.success == running[-1]


def test_sums_of_squares_are_exact_at_the_largest_values():
    from mcres.sim.accumulator import _sum_of_squares

    top = 2**31 - 1
    for count in (1, 1000, 1 << 20, (1 << 20) + 3):
        assert _sum_of_squares(np.full(count, top, np.int64)) == count * top**2
    values = np.random.default_rng(1).integers(0, 2**31, 5000)
    assert _sum_of_squares(values) == sum(int(v) ** 2 for v in values)
