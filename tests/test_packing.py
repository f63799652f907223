"""The square packing of SPEC 1."""

import numpy as np
import pytest
import shapely

from mcres.config import parse_config
from mcres.geometry.packing import build_packing


def with_packing(config, **fields):
    return config.model_copy(update={"packing": config.packing.model_copy(update=fields)})


@pytest.mark.parametrize("keep", ["overlap", "vertex"])
def test_uh_packing_has_the_spec_cell_counts(uh_config, keep):
    packing = build_packing(with_packing(uh_config, keep=keep))
    assert packing.counts() == {1: 153, 2: 48, 3: 12, 4: 4}
    assert packing.roots == (1, 1)
    assert packing.leaf_side == 80.0


def test_inscribed_leaf_side_gives_87_leaves(uh_config):
    packing = build_packing(with_packing(uh_config, leaf_side="inscribed"))
    assert packing.n_leaves == 87
    assert packing.leaf_side == pytest.approx(np.sqrt(2) * 80)


def test_leaf_ids_follow_cell_order(uh_config):
    ij = build_packing(uh_config).cells[0]
    keys = [(j, i) for i, j in ij]
    assert keys == sorted(keys)


def test_overlap_leaves_cover_the_area_and_weights_add_up(campus_config):
    packing = build_packing(campus_config)
    union = shapely.union_all(packing.leaf_boxes())
    assert packing.area.difference(union).area < 1e-6
    assert packing.weights.sum() == pytest.approx(packing.area.area)


def test_campus_is_a_forest_with_a_hole(campus_config):
    packing = build_packing(campus_config)
    assert packing.roots == (2, 2)
    assert len(packing.area.interiors) == 1
    # no leaf lies wholly inside the pond
    hole = shapely.Polygon(packing.area.interiors[0])
    assert not any(hole.contains(box) for box in packing.leaf_boxes())


def test_every_cell_above_level_one_holds_a_leaf(campus_config):
    packing = build_packing(campus_config)
    for level in range(2, packing.levels + 1):
        from_leaves = {(i >> (level - 1), j >> (level - 1)) for i, j in packing.cells[0]}
        assert {tuple(c) for c in packing.cells[level - 1]} == from_leaves


def test_vertex_rule_can_miss_a_sliver():
    # A thin strip along a leaf edge: no leaf corner lies strictly inside it.
    text = """
area: {x: [0, 400, 400, 0], y: [0, 0, 10, 10]}
vehicle: {min_loiter_radius: 100, base_altitude: 100}
packing: {levels: 2, keep: vertex}
failures: {model: k_of_n, k: 0}
"""
    config = parse_config(text)
    from mcres.config import ConfigError

    with pytest.raises(ConfigError, match="no packing square"):
        build_packing(config)
    assert build_packing(with_packing(config, keep="overlap")).n_leaves == 4
