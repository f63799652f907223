"""The worked checks of SPEC 3, run through the JAX engine."""

import random
from collections import defaultdict

import shapely

import mcres
from mcres.sim.scenario import scenario_document


def children_by_cell(packing):
    """Level-2 cell -> ids of the leaves under it."""
    cells = defaultdict(list)
    for u, (i, j) in enumerate(packing.cells[0]):
        cells[(int(i) >> 1, int(j) >> 1)].append(u)
    return cells


def test_no_failure_moves_nothing(uh_model):
    result = mcres.scenario(uh_model, [], flights=False)
    assert result.success and result.moves == [] and result.qoc == 1.0


def test_paper_scenario_promotes_fourteen(uh_model):
    # 19 failures over 14 level-2 cells: ten lose 1, three lose 2, one loses 3, all keep a survivor.
    full = [ids for ids in children_by_cell(uh_model.packing).values() if len(ids) == 4]
    rng = random.Random(19)
    cells = rng.sample(full, 14)
    failed = []
    for ids, lose in zip(cells, [1] * 10 + [2] * 3 + [3]):
        failed += rng.sample(ids, lose)
    result = mcres.scenario(uh_model, failed, flights=False)
    assert len(failed) == 19
    assert [m.kind for m in result.moves] == ["promote"] * 14
    assert result.success
    assert result.levels == {1: 120, 2: 14, 3: 0, 4: 0}


def test_interior_orphan_gets_two_uavs(campus_model):
    packing = campus_model.packing
    cells = children_by_cell(packing)
    interior = [
        c for c, ids in cells.items() if len(ids) == 4
        and all(len(cells.get((c[0] + di, c[1] + dj), [])) == 4
                for di in (-1, 0, 1) for dj in (-1, 0, 1))
    ]
    assert interior
    for cell in interior:
        result = mcres.scenario(campus_model, cells[cell], flights=False)
        assert [m.kind for m in result.moves] == ["lend", "lender-promote"]
        assert result.moves[0].to_cell == cell
        lender = result.moves[1].to_cell
        assert max(abs(lender[0] - cell[0]), abs(lender[1] - cell[1])) == 1
        assert result.success and result.levels[2] == 2


def test_single_failure_promotes_one_sibling(uh_model):
    cells = children_by_cell(uh_model.packing)
    for ids in cells.values():
        if len(ids) < 2:
            continue
        result = mcres.scenario(uh_model, [ids[0]], flights=False)
        assert [m.kind for m in result.moves] == ["promote"]
        assert result.moves[0].uav in ids and result.success


def test_single_failure_of_an_only_child_moves_two(campus_model):
    cells = children_by_cell(campus_model.packing)
    only = [(c, ids[0]) for c, ids in cells.items() if len(ids) == 1]
    lendable = [
        (c, u) for c, u in only
        if any(len(cells.get((c[0] + di, c[1] + dj), [])) >= 2 for di in (-1, 0, 1) for dj in (-1, 0, 1))
    ]
    assert lendable, "campus has level-2 cells with a single leaf next to a fuller one"
    for cell, u in lendable:
        result = mcres.scenario(campus_model, [u], flights=False)
        # the lender's UAVs each cover their own leaf once, so losing one uncovers it
        assert [m.kind for m in result.moves] == ["lend", "lender-promote"]
        assert result.moves[0].to_cell == cell and result.success


def test_success_means_the_active_loiter_disks_cover_the_area(campus_model):
    model = campus_model
    rng = random.Random(5)
    n = model.packing.n_leaves
    checked = 0
    for _ in range(40):
        failed = rng.sample(range(n), rng.randint(1, n // 2))
        doc = scenario_document(model, mcres.scenario(model, failed, flights=False))
        if not doc["success"]:
            continue
        disks = [shapely.Point(u["center"]).buffer(u["loiter_radius"], quad_segs=64)
                 for u in doc["uavs"] if u["status"] == "active"]
        missed = model.packing.area.difference(shapely.union_all(disks)).area
        # the buffer is a polygon inscribed in each circle: allow its chord error only
        assert missed < 1e-3 * model.packing.area.area
        checked += 1
    assert checked >= 20
