"""Claims about the plain-Python reference of a sortie (SPEC 8): the rules event by event."""

from __future__ import annotations

import collections
import random

import numpy as np
import pytest

from mcres.config import load_config
from mcres.geometry.packing import build_packing
from mcres.reference import recover
from mcres.reference.mission import recover_from, run_events, sortie


@pytest.fixture(scope="module")
def uh():
    return build_packing(load_config("configs/uh.yaml"))


def fresh(packing):
    n = len(packing.cells[0])
    return [1] * n, [tuple(int(v) for v in ij) for ij in packing.cells[0]]


def siblings(packing, u):
    """The ids of the leaves that share UAV ``u``'s level-2 cell, ``u`` included."""
    leaves = [tuple(ij) for ij in packing.cells[0].tolist()]
    i, j = leaves[u]
    return [v for v, (a, b) in enumerate(leaves) if (a >> 1, b >> 1) == (i >> 1, j >> 1)]


def test_rules_from_the_fresh_state_are_the_batch_rules(uh):
    rng = random.Random(16)
    level, cell = fresh(uh)
    for _ in range(20):
        failed = rng.sample(range(len(level)), rng.randint(1, 60))
        a, b = recover_from(uh, level, cell, failed), recover(uh, failed)
        assert (a.level, a.cell, a.moves, a.success) == (b.level, b.cell, b.moves, b.success)


def test_one_event_is_the_batch_rules(uh):
    failed = [3, 17, 42, 90]
    (event,) = run_events(uh, [(0.0, failed)])
    assert event.outcome.level == recover(uh, failed).level


def test_failure_of_a_promoted_uav_promotes_another_sibling(uh):
    u = next(v for v in range(len(uh.cells[0])) if len(siblings(uh, v)) == 4)
    first, second = run_events(uh, [(0.0, [u]), (60.0, [])])
    (move,) = first.outcome.moves
    assert move.kind == "promote" and move.to_level == 2
    promoted = move.uav
    _, again = run_events(uh, [(0.0, [u]), (60.0, [promoted])])
    (move2,) = again.outcome.moves
    assert move2.kind == "promote" and (move2.to_level, move2.to_cell) == (2, move.to_cell)
    assert move2.uav not in (u, promoted) and again.outcome.success
    assert second.outcome.moves == []  # an event with no failure changes nothing


def test_failure_under_a_promoted_uav_moves_nothing(uh):
    # Once a sibling covers the whole level-2 cell, its other members are free: losing one
    # leaves every leaf covered, so the rules have nothing to do.
    u = next(v for v in range(len(uh.cells[0])) if len(siblings(uh, v)) == 4)
    first = run_events(uh, [(0.0, [u])])[0]
    promoted = first.outcome.moves[0].uav
    other = next(v for v in siblings(uh, u) if v not in (u, promoted))
    events = run_events(uh, [(0.0, [u]), (10.0, [other])])
    assert events[1].outcome.moves == [] and events[1].outcome.success
    assert events[1].outcome.level[other] == 0


def test_one_failure_at_level_1_or_2_of_a_covered_fleet_acts_in_its_level_2_cell(uh):
    # The claim an event-local engine starts from (benchmarks/sortie_events.py): then only
    # the failed UAV's level-2 cell S can need a UAV, and if nobody above level 1 covers S
    # and some leaf of S lost its own, the lowest id left on S's leaves moves up over S.
    rng = np.random.default_rng(4)
    n = len(uh.cells[0])
    leaves = [tuple(ij) for ij in uh.cells[0].tolist()]
    parent = lambda cell, lv: (cell[0] >> (2 - lv), cell[1] >> (2 - lv))  # noqa: E731
    seen = collections.Counter()
    for _ in range(6):
        run = sortie(uh, rng.exponential(4000.0, n).tolist(), 14400.0)
        level, cell, full = [1] * n, list(leaves), True
        for event in run.events:
            (u,) = event.failed
            if full and level[u] <= 2:
                S = parent(cell[u], level[u])
                kids = [v for v in range(n) if parent(leaves[v], 1) == S]
                left = [v for v in kids if v != u and level[v] == 1]
                over = [v for v in range(n) if v != u and level[v] >= 2
                        and (S[0] >> (level[v] - 2), S[1] >> (level[v] - 2)) == cell[v]]
                moves = [(m.uav, m.kind, m.from_level, m.to_level, m.to_cell)
                         for m in event.outcome.moves]
                if over or len(left) == len(kids):
                    assert moves == [], event
                    seen["none"] += 1
                elif left:
                    assert moves == [(min(left), "promote", 1, 2, S)], event
                    seen["promote"] += 1
                else:  # an orphan: lending or the levels above
                    assert all(m[1:4] != ("promote", 1, 2) for m in moves), event
                    seen["orphan"] += 1
            level = event.outcome.level
            cell = [c if lv else None for c, lv in zip(event.outcome.cell, level)]
            full = event.outcome.success
    assert min(seen.values()) > 10 and len(seen) == 3, seen


def test_planned_state_keeps_one_uav_per_cell_and_level(uh):
    rng = random.Random(7)
    n = len(uh.cells[0])
    for _ in range(5):
        order = rng.sample(range(n), 50)
        batches = [(10.0 * k, order[5 * k:5 * k + 5]) for k in range(10)]
        for event in run_events(uh, batches):
            seats = [(lv, c) for lv, c in zip(event.outcome.level, event.outcome.cell) if lv]
            assert len(seats) == len(set(seats))
            assert all(m.uav not in event.failed for m in event.outcome.moves)


def test_sortie_averages_piecewise_constant_coverage(uh):
    n = len(uh.cells[0])
    # Every UAV of one level-2 cell fails, one at a time; the last failure uncovers it when
    # no neighbour can lend at level 2 (then level 3 may recover it): the averages are the
    # sums of each state's value over the time it holds.
    lifetimes = [1e9] * n
    u = next(v for v in range(n) if len(siblings(uh, v)) == 4)
    for k, v in enumerate(siblings(uh, u)):
        lifetimes[v] = 100.0 * (k + 1)
    run = sortie(uh, lifetimes, 1000.0)
    assert run.n_failures == 4 and [e.time for e in run.events] == [100, 200, 300, 400]
    values = [(1.0, 1.0)] + [(e.outcome.coverage, e.outcome.qoc) for e in run.events]
    spans = [100, 100, 100, 100, 600]
    assert run.coverage_mean == pytest.approx(sum(c * s for (c, _), s in zip(values, spans)) / 1000)
    assert run.qoc_mean == pytest.approx(sum(q * s for (_, q), s in zip(values, spans)) / 1000)
    assert run.qoc_mean < 1.0  # promoted UAVs fly higher: quality is lost over the sortie
    lost = [e.time for e in run.events if not e.outcome.success]
    assert run.loss_time == (lost[0] if lost else 1000.0) and run.lost == bool(lost)


def test_sortie_without_failures_is_fully_covered(uh):
    run = sortie(uh, [2e4] * len(uh.cells[0]), 1e4)
    assert (run.coverage_mean, run.qoc_mean, run.loss_time, run.lost) == (1.0, 1.0, 1e4, False)


def test_events_out_of_order_or_repeated_are_refused(uh):
    with pytest.raises(ValueError, match="comes before"):
        run_events(uh, [(10.0, [1]), (5.0, [2])])
    with pytest.raises(ValueError, match="already failed"):
        run_events(uh, [(0.0, [1]), (5.0, [1])])
