"""Sweeps over any parameter and two-axis grids (issue 18): each point re-packs when its
geometry changes, and the engine compiles once per table shape, never per point otherwise."""

from pathlib import Path

import jax
import numpy as np
import pytest

from mcres.config import ConfigError, parse_config
from mcres.config.metrics import point_index
from mcres.geometry.packing import build_packing
from mcres.outputs.gate import check
from mcres.sim.design import plan_design
from mcres.sim.simulate import simulate

#: A chunk size no other test uses, so the programs here are traced afresh.
CHUNK = 224

#: A 400 m square; with h_1 = 200 m a 45-degree camera sees every leaf up to r_min = 200 m.
SQUARE = f"""
area: {{x: [0, 400, 400, 0], y: [0, 0, 400, 400]}}
vehicle: {{min_loiter_radius: 100, base_altitude: 200, speed: 16}}
packing: {{levels: 2}}
failures: {{model: k_of_n, k: 1}}
run: {{trials: {CHUNK}, chunk_size: {CHUNK}, seed: 3}}
"""




def _config(extra: str):
    return parse_config(SQUARE + extra)


def _shape_key(model):
    leaves = jax.tree.leaves(model.tables)
    return tuple((np.shape(x), np.asarray(x).dtype.str) for x in leaves)


RADIUS_GRID = """
transitions: {enabled: false}
sweep:
  - {param: vehicle.min_loiter_radius, values: [80, 100, 200]}
  - {param: failures.k, values: [0, 1, 2]}
"""


@pytest.fixture(scope="module")
def radius_grid():
    return _config(RADIUS_GRID)


def test_each_loiter_radius_gets_exactly_the_leaves_of_its_own_packing(radius_grid):
    # By hand (SPEC 1, rule paper: a = r_min; origin (0, 0)): 400 / 80 = 5 -> 5 x 5 leaves and
    # 3 x 3 level-2 cells of 160 m; 400 / 100 -> 4 x 4 and 2 x 2; 400 / 200 -> 2 x 2 and 1.
    by_hand = {80.0: (25, 9), 100.0: (16, 4), 200.0: (4, 1)}
    plan = plan_design(radius_grid)
    assert len(plan.points) == 1 + 9 and plan.packings == 3 and len(plan.groups) == 3
    for point in plan.points[1:]:
        r = point.values["vehicle.min_loiter_radius"]
        packing = point.model.packing
        assert (packing.n_leaves, len(packing.cells[1])) == by_hand[r]
        alone = build_packing(_config(SQUARE.replace("min_loiter_radius: 100",
                                                     f"min_loiter_radius: {r:g}")))
        assert np.array_equal(packing.cells[0], alone.cells[0])
        assert np.array_equal(packing.weights, alone.weights)
        assert packing.leaf_side == alone.leaf_side == r


def test_a_3_by_3_grid_compiles_once_per_distinct_table_shape(radius_grid, traces):
    result = simulate(radius_grid)
    shapes = {_shape_key(p.model) for p in plan_design(radius_grid).points}
    assert len(shapes) == 3
    assert traces.names.count("run_chunk") == len(shapes), traces.names
    summary = result.summary()
    assert len(summary["points"]) == 10
    for point in summary["points"][1:]:
        d = point["design"]
        n = {80.0: 25, 100.0: 16, 200.0: 4}[d["values"]["vehicle.min_loiter_radius"]]
        assert d["uavs"] == n and d["cells"]["1"] == n and d["leaf_side"] == d["values"][
            "vehicle.min_loiter_radius"]
        assert point["params"]["k"] == d["values"]["failures.k"]
        assert point["failed_mean"] == d["values"]["failures.k"]
        # one UAV per leaf: the mean level-1 count is the fleet less the failures promoted
        levels = sum(point["levels_mean"].values())
        assert levels == pytest.approx(n - d["values"]["failures.k"])
    frame = result.frame()
    assert len(frame) == 10 and "design.values.vehicle.min_loiter_radius" in frame


def test_a_speed_sweep_reuses_the_program_and_matches_a_run_of_that_speed_alone(traces):
    grid = _config("""
sweep:
  - {param: vehicle.speed, values: [12, 16, 20]}
  - {param: failures.k, values: [0, 2, 3]}
""")
    result = simulate(grid).summary()["points"]
    assert traces.names.count("run_chunk") == 1, traces.names  # one shape, speed is traced
    by = {(p["design"]["values"]["vehicle.speed"], p["params"]["k"]): p for p in result[1:]}
    assert by[(12.0, 3)]["recovery_time"]["mean"] > by[(20.0, 3)]["recovery_time"]["mean"]
    alone = simulate(_config("").model_copy(update={"failures": grid.failures.model_copy(
        update={"k": 3})})).summary()["points"][0]
    assert {k: v for k, v in by[(16.0, 3)].items() if k != "design"} == alone


def test_a_failures_sweep_keeps_its_single_packing_and_outputs(uh_config):
    assert not uh_config.design
    assert len(uh_config.failure_points()) == 1 + len(uh_config.sweep.values)


def test_a_grid_point_is_addressed_by_every_swept_parameter(radius_grid):
    at = {"vehicle.min_loiter_radius": 100, "failures.k": 2}
    index = point_index(radius_grid, at)
    assert radius_grid.design_points()[index][0] == {"vehicle.min_loiter_radius": 100.0,
                                                     "failures.k": 2}
    with pytest.raises(ConfigError, match="mapping of every swept parameter"):
        point_index(radius_grid, 100)
    with pytest.raises(ConfigError, match="not one of the sweep values"):
        point_index(radius_grid, {"vehicle.min_loiter_radius": 90, "failures.k": 2})


def test_the_gate_judges_a_claim_at_a_grid_point(radius_grid):
    config = radius_grid.model_copy(update={"expect": [
        e for e in parse_config(SQUARE + RADIUS_GRID + """
expect:
  - {metric: success_rate, op: ">=", value: 0.9, at: {vehicle.min_loiter_radius: 100, failures.k: 0}}
  - {metric: level_mean.1, op: "<=", value: 23, at: {vehicle.min_loiter_radius: 80, failures.k: 1}}
""").expect]})
    result = check(config)
    assert [v.verdict for v in result.verdicts] == ["PASS", "PASS"]
    # 25 UAVs less the one lost and the one promoted, less one more (a loan) when the lost
    # leaf is the corner one, alone in its level-2 cell: 23 - 1/25 = 22.96 on average.
    p, n = 1 / 25, result.trials
    assert abs(result.verdicts[1].estimate - 22.96) <= 4 * (p * (1 - p) / n) ** 0.5


def test_a_sweep_point_that_cannot_be_packed_is_refused_before_any_trial():
    # fov 10 at r_min = 200: the level-1 cell has a blind hole (the footprint rule).
    config = _config("""
sweep: {param: vehicle.fov_deg, values: [45, 10]}
""")
    with pytest.raises(ConfigError) as err:
        plan_design(config)
    assert err.value.field == "vehicle.fov_deg"


def test_size_finds_the_values_that_meet_the_target_and_the_smallest_fleet():
    from mcres.outputs.sizing import format_size, size

    config = _config("transitions: {enabled: false}\n")
    # 40 m: turn radius 45.2 m > r_min, not feasible. With 3 losses, the mean level-1 count is
    # about 25 - 3 - 3 = 19 at 80 m, 16 - 6 = 10 at 100 m and 4 - 3 - 1 = 0 at 200 m.
    result = size(config, ("level_mean.1", ">=", 12.0), "vehicle.min_loiter_radius",
                  [40.0, 80.0, 100.0, 200.0], at={"failures.k": 3})
    rows = {r.value: r for r in result.rows}
    assert rows[40.0].verdict is None and "turn radius" in rows[40.0].problem
    assert [(rows[v].uavs, rows[v].verdict) for v in (80.0, 100.0, 200.0)] == [
        (25, "PASS"), (16, "FAIL"), (4, "FAIL")]
    assert result.best.uavs == 25 and result.exit_code == 0
    assert "smallest fleet that meets it: 25 UAVs at vehicle.min_loiter_radius = 80" in \
        format_size(result)


def test_size_arguments_parse_ranges_and_reject_nonsense():
    from mcres.cli import main
    from mcres.config.sizing import parse_assignments, parse_over, parse_target

    assert parse_over("vehicle.min_loiter_radius=60:120:5") == (
        "vehicle.min_loiter_radius", [60.0 + 5 * k for k in range(13)])
    assert parse_over("packing.levels=2,3") == ("packing.levels", [2.0, 3.0])
    assert parse_target("success_rate>=0.999") == ("success_rate", ">=", 0.999)
    assert parse_assignments(["failures.k=19"]) == {"failures.k": 19.0}
    for bad in ("success_rate=0.9", "luck>=1"):
        with pytest.raises(ConfigError, match="--target"):
            parse_target(bad)
    with pytest.raises(ConfigError, match="--over"):
        parse_over("vehicle.speed=20:10:1")
    uh = str(Path(__file__).resolve().parent.parent / "configs" / "uh.yaml")
    assert main(["size", uh, "--target", "success_rate>=0.9",
                 "--over", "vehicle.colour=1,2"]) == 2


def test_a_design_run_folder_has_a_row_per_point_and_a_report_with_its_table(radius_grid,
                                                                               tmp_path):
    import json

    import pandas as pd

    from mcres.outputs.runs import write_run

    out = write_run(simulate(radius_grid), tmp_path / "grid")
    csv = pd.read_csv(out / "summary.csv")
    assert len(csv) == 10
    assert list(csv["design.uavs"]) == [16] + [25] * 3 + [16] * 3 + [4] * 3
    points = json.loads((out / "summary.json").read_text())["points"]
    assert [p["design"]["values"]["failures.k"] for p in points[1:]] == [0, 1, 2] * 3
    html = (out / "report.html").read_text()
    for anchor in ('id="table-design"', 'id="fig-design"', 'id="fig-effective-coverage"'):
        assert anchor in html
