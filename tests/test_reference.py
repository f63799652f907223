"""Claims about the plain-Python reference of the recovery rules (SPEC section 3).

The scenarios are found from the packing (cells with four deployed leaves, interior cells,
only children), not hard-coded, and the random ones use fixed seeds.
"""

from __future__ import annotations

import random
from types import SimpleNamespace

import numpy as np
import pytest

from mcres.config import load_config, parse_config
from mcres.geometry.packing import build_packing
from mcres.reference import recover

MOVE_KINDS = {"promote", "lend", "lender-promote"}


# --- Helpers (independent of the reference's own code) -------------------------------------


@pytest.fixture(scope="module")
def uh():
    """The paper's UH area: 153 leaves, 48 level-2, 12 level-3, 4 level-4 cells."""
    return build_packing(load_config("configs/uh.yaml"))


def leaves_of(packing) -> list[tuple[int, int]]:
    return [tuple(ij) for ij in packing.cells[0].tolist()]


def children(packing, level: int = 2) -> dict[tuple[int, int], list[int]]:
    """Every level-``level`` cell in cell order -> the ids of its deployed leaves."""
    shift = level - 1
    out: dict[tuple[int, int], list[int]] = {}
    for u, (i, j) in enumerate(leaves_of(packing)):
        out.setdefault((i >> shift, j >> shift), []).append(u)
    return dict(sorted(out.items(), key=lambda kv: (kv[0][1], kv[0][0])))


def around(cell, cells, offsets=None):
    """The cells of ``cells`` adjacent to ``cell`` (8-neighbourhood)."""
    i, j = cell
    return [
        (i + di, j + dj)
        for dj in (-1, 0, 1)
        for di in (-1, 0, 1)
        if (di, dj) != (0, 0) and (i + di, j + dj) in cells
    ]


def toy(leaves, levels, weights=None):
    """A packing-like object from leaf indices (sorted into UAV-id order) and L."""
    leaves = sorted(leaves, key=lambda ij: (ij[1], ij[0]))
    w = np.ones(len(leaves)) if weights is None else np.asarray(weights, dtype=float)
    return SimpleNamespace(cells=[np.array(leaves)], levels=levels, weights=w)


def block(i0, j0, side):
    """The leaves (i, j) of a side x side block whose lower-left leaf is (i0, j0)."""
    return [(i0 + di, j0 + dj) for dj in range(side) for di in range(side)]


def uid(packing, leaf):
    return leaves_of(packing).index(leaf)


def covered_leaves(packing, out) -> set[int]:
    """Leaves covered by the outcome's final state, recomputed from level and cell."""
    covered = set()
    for level, cell in zip(out.level, out.cell):
        if level == 0:
            continue
        for x, (i, j) in enumerate(leaves_of(packing)):
            if (i >> (level - 1), j >> (level - 1)) == cell:
                covered.add(x)
    return covered


# --- No failure, one failure ----------------------------------------------------------------


def test_no_failure_moves_nothing(uh):
    out = recover(uh, [])
    assert out.moves == []
    assert out.success and out.uncovered == []
    assert out.coverage == 1.0 and out.qoc == 1.0
    assert out.levels == {1: 153, 2: 0, 3: 0, 4: 0}
    assert out.top_level == 1
    assert out.cell == leaves_of(uh)


def test_single_failure_promotes_one_sibling(uh):
    full = [(cell, ids) for cell, ids in children(uh).items() if len(ids) == 4]
    assert full
    for cell, ids in full:
        for lost in ids:
            out = recover(uh, [lost])
            assert len(out.moves) == 1, (cell, lost)
            move = out.moves[0]
            assert move.kind == "promote"
            assert move.uav in ids and move.uav != lost
            assert (move.from_level, move.to_level, move.to_cell) == (1, 2, cell)
            assert out.success and out.levels == {1: 151, 2: 1, 3: 0, 4: 0}
            assert out.qoc < 1.0 == out.coverage


def test_single_failure_promotes_the_sibling_with_the_lowest_id_on_a_tie(uh):
    # Every leaf centre is equally far from its level-2 cell's centre, so rule C's last
    # tie-break, the lowest id, decides.
    cell, ids = next((c, ids) for c, ids in children(uh).items() if len(ids) == 4)
    assert recover(uh, [ids[0]]).moves[0].uav == ids[1]
    assert recover(uh, [ids[1]]).moves[0].uav == ids[0]


NOTCH = """
area: {x: [0, 400, 400, 320, 320, 0], y: [0, 0, 80, 80, 160, 160]}
vehicle: {min_loiter_radius: 80}
failures: {model: k_of_n, k: 1}
"""


def test_single_failure_of_only_child_lends_two(uh):
    # Every UH level-2 cell holds 2 to 4 leaves, so this case needs another area: a 4 x 2
    # block of leaves with one more leaf, (4, 0), alone in level-2 cell (2, 0).
    assert all(len(ids) >= 2 for ids in children(uh).values())
    notch = build_packing(parse_config(NOTCH))
    groups = children(notch)
    only = [
        (cell, ids[0])
        for cell, ids in groups.items()
        if len(ids) == 1 and any(len(groups[n]) >= 2 for n in around(cell, groups))
    ]
    assert only == [((2, 0), uid(notch, (4, 0)))]
    orphan, lost = only[0]
    out = recover(notch, [lost])
    lend, lender_promote = out.moves
    # The lender is the edge neighbour (1, 0); its leaves (3, 0) and (3, 1) are equally near
    # the orphan's centre, and the lower id goes.
    assert (lend.kind, lend.uav, lend.to_level, lend.to_cell) == (
        "lend", uid(notch, (3, 0)), 2, orphan)
    # Leaves (2, 0), (2, 1), (3, 1) are equally near the lender's centre: the lowest id.
    assert (lender_promote.kind, lender_promote.uav, lender_promote.to_cell) == (
        "lender-promote", uid(notch, (2, 0)), (1, 0))
    assert out.success and out.levels == {1: 6, 2: 2, 3: 0, 4: 0}


# --- Orphans and lenders ---------------------------------------------------------------------


def test_orphan_interior_cell_gets_two_uavs(uh):
    groups = children(uh)
    interior = [c for c in groups if len(groups[c]) == 4 and len(around(c, groups)) == 8]
    assert interior
    for cell in interior:
        out = recover(uh, groups[cell])
        assert out.success
        assert out.levels == {1: 153 - 4 - 2, 2: 2, 3: 0, 4: 0}
        lend, lender_promote = out.moves
        assert (lend.kind, lend.to_cell) == ("lend", cell)
        # The nearest lender is an edge neighbour; the first in cell order is the one below.
        i, j = cell
        assert (lender_promote.kind, lender_promote.to_cell) == ("lender-promote", (i, j - 1))
        assert lend.uav in groups[(i, j - 1)] and lender_promote.uav in groups[(i, j - 1)]


def test_lender_on_an_edge_beats_one_on_a_corner_even_earlier_in_cell_order():
    # Level-2 cells (0, 0) (a corner neighbour, first in cell order), the orphan (1, 1), and
    # (2, 1) (an edge neighbour).
    packing = toy(block(0, 0, 2) + block(2, 2, 2) + block(4, 2, 2), levels=2)
    out = recover(packing, [uid(packing, leaf) for leaf in block(2, 2, 2)])
    assert [(m.kind, m.to_cell) for m in out.moves] == [("lend", (1, 1)), ("lender-promote", (2, 1))]
    assert out.success


def test_earlier_loans_count_when_choosing_a_lender():
    # Cells (0, 0), (1, 0), (2, 0) in a row, two leaves each; the outer two lose both. The
    # middle one lends to the first orphan and is left with one UAV, too few for the second.
    packing = toy([(i, 0) for i in range(6)], levels=2)
    out = recover(packing, [0, 1, 4, 5])
    assert [(m.kind, m.uav, m.to_cell) for m in out.moves] == [
        ("lend", 2, (0, 0)), ("lender-promote", 3, (1, 0))]
    assert not out.success and out.uncovered == [4, 5]
    assert out.levels == {1: 0, 2: 2}
    assert out.coverage == pytest.approx(4 / 6) and out.qoc == pytest.approx(4 * 0.5 / 6)


def test_rule_c_takes_a_free_uav_before_a_nearer_one():
    # One level-3 cell of 4 x 4 leaves; level-2 cell (0, 0) keeps leaves (0, 0) and (0, 1),
    # every other leaf fails.
    packing = toy(block(0, 0, 4), levels=3)
    keep = [uid(packing, (0, 0)), uid(packing, (0, 1))]
    out = recover(packing, [u for u in range(16) if u not in keep])
    low, high = keep
    assert [(m.kind, m.uav, m.to_level, m.to_cell) for m in out.moves] == [
        # Level 2: the tie between the two survivors goes to the lower id.
        ("promote", low, 2, (0, 0)),
        # Orphan (1, 0) borrows from (0, 0). The UAV promoted over (0, 0) is nearer to it,
        # but the one still at level 1 is free (its leaf is covered from above), so it goes;
        # (0, 0) stays covered and needs no lender-promote. The orphans (0, 1) and (1, 1)
        # then find no cell with two UAVs.
        ("lend", high, 2, (1, 0)),
        # Level 3: neither UAV is free and both are equally near: the lower id.
        ("promote", low, 3, (0, 0)),
    ]
    assert out.success and out.levels == {1: 0, 2: 1, 3: 1} and out.top_level == 3


# --- The paper's scenario, total loss ---------------------------------------------------------


def paper_failures(packing, rng):
    """19 failures over 14 level-2 cells of 4 leaves: ten lose 1, three lose 2, one loses 3."""
    full = [cell for cell, ids in children(packing).items() if len(ids) == 4]
    cells = rng.sample(full, 14)
    losses = [1] * 10 + [2] * 3 + [3]
    failed = []
    for cell, k in zip(cells, losses):
        failed += rng.sample(children(packing)[cell], k)
    return cells, failed


def test_paper_scenario_promotes_fourteen_and_nothing_else(uh):
    rng = random.Random(0)
    for _ in range(20):
        cells, failed = paper_failures(uh, rng)
        assert len(failed) == 19
        out = recover(uh, failed)
        assert [m.kind for m in out.moves] == ["promote"] * 14
        assert sorted(m.to_cell for m in out.moves) == sorted(cells)
        assert all(m.to_level == 2 for m in out.moves)
        assert out.success and out.levels == {1: 120, 2: 14, 3: 0, 4: 0}
        assert out.failed == sorted(failed)


def test_all_failed_covers_nothing(uh):
    out = recover(uh, range(153))
    assert not out.success
    assert out.coverage == 0.0 and out.qoc == 0.0
    assert out.uncovered == list(range(153))
    assert out.moves == [] and out.levels == {1: 0, 2: 0, 3: 0, 4: 0} and out.top_level == 1
    assert out.level == [0] * 153 and out.cell == [None] * 153


def test_numpy_ids_are_accepted_and_bad_ids_refused(uh):
    assert recover(uh, np.array([3, 17, 42])) == recover(uh, [42, 17, 3, 3])
    with pytest.raises(ValueError):
        recover(uh, [153])
    with pytest.raises(ValueError):
        recover(uh, [-1])


# --- Invariants on random scenarios -----------------------------------------------------------


def check_invariants(packing, out, failed):
    n, top = len(packing.cells[0]), packing.levels
    survivors = n - len(set(failed))
    assert out.failed == sorted(set(failed))
    assert sum(out.levels.values()) == survivors
    assert sorted(out.levels) == list(range(1, top + 1))
    assert 0.0 <= out.qoc <= out.coverage <= 1.0
    assert out.success == (out.uncovered == [])
    assert set(out.uncovered) == set(range(n)) - covered_leaves(packing, out)
    active_levels = [lv for lv in out.level if lv > 0]
    assert out.top_level == max(active_levels, default=1)

    # Replay the moves from the start state: each one leaves from where the UAV is.
    level = [1] * n
    cell = leaves_of(packing)
    existing = {lv: set(children(packing, lv)) for lv in range(1, top + 1)}
    for m in out.moves:
        assert m.kind in MOVE_KINDS
        assert m.uav not in failed
        assert (m.from_level, m.from_cell) == (level[m.uav], cell[m.uav])
        assert 2 <= m.to_level <= top and m.from_level <= m.to_level
        assert m.to_cell in existing[m.to_level]
        shift = m.to_level - m.from_level
        source = (m.from_cell[0] >> shift, m.from_cell[1] >> shift)  # its cell at to_level
        if m.kind == "lend":
            # Lent to a cell adjacent to the lender (the cell it was in) at that level.
            assert source != m.to_cell
            assert max(abs(source[0] - m.to_cell[0]), abs(source[1] - m.to_cell[1])) == 1
        else:
            assert source == m.to_cell  # promoted over an ancestor of where it was
        level[m.uav], cell[m.uav] = m.to_level, m.to_cell
    for u in range(n):
        if u in failed:
            assert (out.level[u], out.cell[u]) == (0, None)
        else:
            assert (out.level[u], out.cell[u]) == (level[u], cell[u])


def test_invariants_on_random_scenarios(uh):
    rng = random.Random(0)
    notch = build_packing(parse_config(NOTCH))
    for packing in (uh, notch, toy(block(0, 0, 8), levels=3)):
        n = len(packing.cells[0])
        for _ in range(120):
            failed = rng.sample(range(n), rng.randint(0, n))
            check_invariants(packing, recover(packing, failed), set(failed))


def test_recovery_is_deterministic(uh):
    rng = random.Random(1)
    for _ in range(10):
        failed = rng.sample(range(153), rng.randint(0, 153))
        assert recover(uh, failed) == recover(uh, list(reversed(failed)))
