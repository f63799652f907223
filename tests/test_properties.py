"""Property-based tests (issue 7): random areas, radii, level counts and failure sets.

Every test draws a random simple polygon (convex, star-shaped, or either with a hole), a
minimum loiter radius that keeps the fleet small, a level count 1..5 and the two packing
rules, and for the engine properties a batch of failure sets that always holds the empty set
and the whole fleet. Each claim of SPEC sections 1-3 is its own test function.

Speed. JAX compiles the engine once per packing (the tables' shapes and totals are static),
which costs seconds on a CPU. So every engine test draws from the same strategy under the
same fixed seed: Hypothesis then generates the same examples for each of them, and the
engine's results are cached per example, so each packing is compiled once for the module and
each batch of failure sets is one vmapped call.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

from mcres import reference
from mcres.config import ConfigError, parse_config
from mcres.geometry.packing import build_packing
from mcres.sim.model import Model
from mcres.sim.scenario import scenario_document
from mcres.sim.scenario import scenarios as run_scenarios

SEED = 20240607
MIN_LEAVES, MAX_LEAVES = 5, 400
N_DRAWN_SETS = 14  # failure sets per packing, besides the empty set and the whole fleet

#: No shrinking for the engine tests: every shrink step that changes the area recompiles the
#: engine (seconds each). A failure still prints the whole example (config text and specs).
ENGINE_SETTINGS = settings(
    max_examples=6,
    deadline=None,
    database=None,
    phases=(Phase.explicit, Phase.generate),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
PACKING_SETTINGS = settings(
    max_examples=40,
    deadline=None,
    database=None,
    phases=(Phase.explicit, Phase.generate, Phase.shrink),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


# --- strategies -----------------------------------------------------------------------------


@st.composite
def rings(draw, cx: float, cy: float, sx: float, sy: float, star: bool) -> list[tuple[float, float]]:
    """A simple ring around (cx, cy): points on an ellipse at sorted angles (convex), or at
    sorted angles with random radii (star-shaped, usually concave)."""
    k = draw(st.integers(3, 10))
    gaps = np.array(draw(st.lists(st.floats(0.2, 1.0), min_size=k, max_size=k)))
    turn = draw(st.floats(0.0, 2 * math.pi))
    angles = turn + 2 * math.pi * np.cumsum(gaps) / gaps.sum()
    if star:
        radii = np.array(draw(st.lists(st.floats(0.35, 1.0), min_size=k, max_size=k)))
    else:
        radii = np.ones(k)
    return [(float(cx + sx * r * math.cos(t)), float(cy + sy * r * math.sin(t)))
            for r, t in zip(radii, angles)]


@st.composite
def areas(draw) -> dict:
    """The ``area`` block of a config: a valid simple polygon 100..1500 m across, maybe holed."""
    shape = draw(st.sampled_from(["convex", "star", "convex+hole", "star+hole"]))
    cx, cy = draw(st.floats(-400, 400)), draw(st.floats(-400, 400))
    sx, sy = draw(st.floats(50, 750)), draw(st.floats(50, 750))
    outer = draw(rings(cx, cy, sx, sy, star=shape.startswith("star")))
    area = {"x": [p[0] for p in outer], "y": [p[1] for p in outer]}
    outer_polygon = Polygon(outer)
    if not outer_polygon.is_valid or outer_polygon.area <= 0:
        draw(st.nothing())  # reject: not a simple polygon
    if shape.endswith("+hole"):
        size = draw(st.floats(0.05, 0.3))
        hx, hy = draw(st.floats(-0.2, 0.2)), draw(st.floats(-0.2, 0.2))
        hole = draw(rings(cx + hx * sx, cy + hy * sy, size * sx, size * sy,
                          star=draw(st.booleans())))
        # "well inside": the hole with a margin must still lie in the outer polygon
        margin = 0.02 * min(sx, sy)
        if not outer_polygon.contains(Polygon(hole).buffer(margin)):
            draw(st.nothing())
        area["holes"] = [{"x": [p[0] for p in hole], "y": [p[1] for p in hole]}]
    return area


@st.composite
def configs(draw) -> str:
    """A config (as JSON text, which parse_config reads as YAML) with a small fleet."""
    area = draw(areas())
    holes = [Polygon(list(zip(h["x"], h["y"]))) for h in area.get("holes", [])]
    polygon = Polygon(list(zip(area["x"], area["y"])), [h.exterior.coords for h in holes])
    levels = draw(st.integers(1, 5))
    leaf_side = draw(st.sampled_from(["paper", "inscribed"]))
    keep = draw(st.sampled_from(["overlap", "vertex"]))
    # the leaf side is r_min (paper) or sqrt(2) r_min (inscribed): choose r_min so that
    # roughly MIN_LEAVES..300 leaves fit, within 20..120 m
    unit = 1.0 if leaf_side == "paper" else math.sqrt(2.0)
    lo = max(20.0, math.sqrt(polygon.area / 300) / unit)
    hi = min(120.0, math.sqrt(polygon.area / 6) / unit)
    if lo >= hi:
        draw(st.nothing())
    r_min = draw(st.floats(lo, hi))
    text = json.dumps({
        "area": area,
        # base_altitude = r_min: a 45-degree camera just sees the whole cell (issue 18)
        "vehicle": {"min_loiter_radius": r_min, "base_altitude": r_min,
                    "speed": 0.5 * math.sqrt(r_min)},
        "packing": {"levels": levels, "leaf_side": leaf_side, "keep": keep},
        "failures": {"model": "k_of_n", "k": 0},
    })
    try:
        packing = build_packing(parse_config(text))
    except ConfigError:
        draw(st.nothing())  # e.g. an area shapely finds invalid: filtered, not an error
    if not MIN_LEAVES <= packing.n_leaves <= MAX_LEAVES:
        draw(st.nothing())
    return text


#: How a failure set is drawn: (kind, a fraction, a seed); made concrete per packing.
failure_specs = st.tuples(
    st.sampled_from(["iid", "count", "run", "disk", "one", "block"]),
    st.floats(0.0, 1.0),
    st.integers(0, 2**32 - 1),
)


@st.composite
def fleets(draw):
    """A config and a batch of failure sets: the empty set, the whole fleet and 14 drawn."""
    text = draw(configs())
    specs = tuple(draw(st.lists(failure_specs, min_size=N_DRAWN_SETS, max_size=N_DRAWN_SETS)))
    return text, specs


def failure_sets(model: Model, specs) -> list[list[int]]:
    """Concrete failed sets for ``model``'s fleet, from the drawn specs."""
    packing = model.packing
    n = packing.n_leaves
    centres = packing.centers(1)
    out = [[], list(range(n))]
    for kind, f, s in specs:
        rng = np.random.default_rng(s)
        if kind == "iid":  # every UAV fails with probability f
            mask = rng.random(n) < f
        elif kind == "count":  # exactly round(f n) UAVs
            mask = np.zeros(n, bool)
            mask[rng.choice(n, round(f * n), replace=False)] = True
        elif kind == "run":  # consecutive ids: a strip of a row of leaves
            start, k = rng.integers(n), 1 + round(f * n / 3)
            mask = np.zeros(n, bool)
            mask[(start + np.arange(k)) % n] = True
        elif kind == "disk":  # every UAV near one leaf: orphans at higher levels
            here = centres[rng.integers(n)]
            radius = f * 4 * packing.side(packing.levels)
            mask = np.hypot(*(centres - here).T) <= radius
        elif kind == "block":  # all leaves of one random cell at a random level
            level = 1 + rng.integers(packing.levels)
            cell = packing.cells[level - 1][rng.integers(len(packing.cells[level - 1]))]
            mask = np.all((packing.cells[0] >> (level - 1)) == cell, axis=1)
        else:  # one failure
            mask = np.zeros(n, bool)
            mask[rng.integers(n)] = True
        out.append([int(u) for u in np.nonzero(mask)[0]])
    return out


# --- running the engine, once per example ----------------------------------------------------

_planners: dict[str, Model] = {}
_runs: dict = {}


def planner_for(text: str) -> Model:
    if text not in _planners:
        _planners[text] = Model(parse_config(text))
    return _planners[text]


def run(fleet):
    """(model, failed sets, engine Scenarios) for a drawn fleet, cached per example."""
    if fleet not in _runs:
        text, specs = fleet
        model = planner_for(text)
        sets = failure_sets(model, specs)
        _runs[fleet] = model, sets, run_scenarios(model, sets)
    return _runs[fleet]


def engine_property(test):
    """Same strategy, same seed, same settings: the engine tests share their examples."""
    return seed(SEED)(ENGINE_SETTINGS(given(fleet=fleets())(test)))


def moves_of(result):
    return [(m.uav, m.kind, m.from_level, tuple(m.from_cell), m.to_level, tuple(m.to_cell))
            for m in result.moves]


# --- the engine's claims ------------------------------------------------------------------------


@engine_property
def test_engine_equals_the_reference_on_random_areas_and_failures(fleet):
    model, sets, results = run(fleet)
    for failed, got in zip(sets, results):
        want = reference.recover(model.packing, failed)
        assert got.failed == want.failed
        assert got.level == want.level, failed
        assert [None if c is None else tuple(c) for c in got.cell] == [
            None if c is None else tuple(c) for c in want.cell], failed
        assert moves_of(got) == moves_of(want), failed
        assert got.success == want.success, failed
        assert got.uncovered == want.uncovered, failed
        assert got.levels == want.levels, failed
        assert got.qoc == pytest.approx(want.qoc, abs=1e-6), failed
        assert got.coverage == pytest.approx(want.coverage, abs=1e-6), failed


@engine_property
def test_success_means_the_active_loiter_disks_cover_the_area(fleet):
    model, sets, results = run(fleet)
    packing = model.packing
    area = packing.area
    if model.config.packing.keep == "vertex":  # the vertex rule may leave slivers out
        area = area.intersection(shapely.union_all(packing.leaf_boxes()))
    for failed, result in zip(sets, results):
        if not result.success:
            continue
        document = scenario_document(model, result)
        disks = [Point(u["center"]).buffer(u["loiter_radius"], quad_segs=64)
                 for u in document["uavs"] if u["status"] == "active"]
        assert len(disks) == packing.n_leaves - len(failed)
        for u in document["uavs"]:  # the radius is r_l = 2^(l-1) r_min
            assert u["loiter_radius"] == pytest.approx(
                model.config.vehicle.min_loiter_radius * 2 ** (u["level"] - 1))
        missed = area.difference(shapely.union_all(disks)).area
        assert missed < 1e-3 * area.area, (failed, missed)


@engine_property
def test_qoc_and_coverage_are_fractions_and_success_is_full_coverage(fleet):
    model, sets, results = run(fleet)
    L = model.packing.levels
    for failed, result in zip(sets, results):
        assert 0.0 <= result.qoc <= result.coverage <= 1.0, failed
        # every covered leaf has quality at least that of level L
        assert result.qoc >= result.coverage * 2.0 ** (1 - L) - 1e-9, failed
        assert result.success == (result.coverage == 1.0) == (not result.uncovered), failed
    none, everyone = results[0], results[1]
    assert none.success and none.moves == [] and none.qoc == 1.0 and none.levels[1] == model.packing.n_leaves
    assert not everyone.success and everyone.coverage == 0.0 and everyone.qoc == 0.0
    assert everyone.uncovered == list(range(model.packing.n_leaves))


@engine_property
def test_uavs_per_level_sum_to_the_survivors(fleet):
    model, sets, results = run(fleet)
    n, L = model.packing.n_leaves, model.packing.levels
    for failed, result in zip(sets, results):
        assert sorted(result.levels) == list(range(1, L + 1))
        assert sum(result.levels.values()) == n - len(failed), failed
        for lv in range(1, L + 1):
            assert result.levels[lv] == result.level.count(lv), failed
        assert [u for u in range(n) if result.level[u] == 0] == sorted(failed)


def _chebyshev(a, b) -> int:
    return max(abs(a[0] - b[0]), abs(a[1] - b[1]))


@engine_property
def test_every_move_climbs_to_an_ancestor_or_a_neighbour_of_the_lender(fleet):
    model, sets, results = run(fleet)
    packing = model.packing
    cells = [{tuple(int(v) for v in ij) for ij in packing.cells[lv]} for lv in range(packing.levels)]
    for failed, result in zip(sets, results):
        previous = None
        last_level = 2
        for m in result.moves:
            assert m.uav not in failed
            assert 1 <= m.from_level < m.to_level <= packing.levels, m
            assert m.to_level >= last_level, "moves are made level by level"
            last_level = m.to_level
            assert tuple(m.to_cell) in cells[m.to_level - 1], m  # an existing cell
            shift = m.to_level - m.from_level
            own = (m.from_cell[0] >> shift, m.from_cell[1] >> shift)
            if m.kind in ("promote", "lender-promote"):
                assert tuple(m.to_cell) == own, m
            else:
                assert m.kind == "lend", m
                assert _chebyshev(own, m.to_cell) == 1, m  # the lender is adjacent
            if m.kind == "lender-promote":  # right after a loan, over that loan's lender
                assert previous is not None and previous.kind == "lend", m
                assert previous.to_level == m.to_level
                p_shift = previous.to_level - previous.from_level
                lender = (previous.from_cell[0] >> p_shift, previous.from_cell[1] >> p_shift)
                assert tuple(m.to_cell) == lender, m
            previous = m


# --- the packing's claims -------------------------------------------------------------------------


@seed(SEED)
@PACKING_SETTINGS
@given(text=configs())
def test_packing_covers_the_area_and_every_cell_holds_a_leaf(text):
    config = parse_config(text)
    packing = build_packing(config)
    polygon, a, L = packing.area, packing.leaf_side, packing.levels
    r_min = config.vehicle.min_loiter_radius
    assert a == pytest.approx(r_min if config.packing.leaf_side == "paper" else math.sqrt(2) * r_min)
    leaves = packing.cells[0]
    boxes = packing.leaf_boxes()
    # one UAV per leaf, distinct leaves, ids in cell order (ascending (j, i))
    assert len({tuple(ij) for ij in leaves.tolist()}) == len(leaves)
    assert leaves.tolist() == sorted(leaves.tolist(), key=lambda ij: (ij[1], ij[0]))
    np.testing.assert_allclose(packing.weights, shapely.area(shapely.intersection(polygon, boxes)),
                               rtol=1e-9, atol=1e-9 * a * a)
    if config.packing.keep == "overlap":
        missed = polygon.difference(shapely.union_all(boxes)).area
        assert missed <= 1e-6 * polygon.area
        assert packing.weights.sum() == pytest.approx(polygon.area, rel=1e-9)
        assert (packing.weights > 1e-9 * a * a).all()
    else:
        lo = packing.origin + leaves * a
        corners = [(lo[:, 0] + dx, lo[:, 1] + dy) for dx in (0, a) for dy in (0, a)]
        assert np.any([shapely.contains_xy(polygon, x, y) for x, y in corners], axis=0).all()
        assert packing.weights.sum() <= polygon.area * (1 + 1e-9)
    # every level-l cell (l >= 2) holds a deployed leaf, and every leaf has its ancestors
    for level in range(2, L + 1):
        got = packing.cells[level - 1].tolist()
        assert got == sorted(got, key=lambda ij: (ij[1], ij[0]))
        assert {tuple(c) for c in got} == {tuple(c) for c in (leaves >> (level - 1)).tolist()}
    # the cells lie in the forest of root squares and the loiter circle covers its cell
    rows, cols = packing.grid_shape(1)
    assert (leaves[:, 0] < cols).all() and (leaves[:, 1] < rows).all() and (leaves >= 0).all()
    assert a / math.sqrt(2) <= r_min * (1 + 1e-12)
