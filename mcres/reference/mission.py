"""The plain-Python reference of a sortie (SPEC 8): the rules of SPEC 3 event by event.

Like :mod:`mcres.reference.rules` (whose :class:`Fleet` and steps it reuses), it shares no
code with the engine and favours being obviously right over being fast.

A **planned state** is, per UAV, its status, level and cell; a mover counts at its
destination from the moment it is sent, so the rules never look at who is still flying.
An **event** removes the failures it reveals from the planned state and runs the rules,
levels ``2..L`` as written, on what is left. Without transit times, a mover is over its new
cell at once, so coverage over time is the planned state's coverage, piecewise constant
between events.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from .rules import Cell, Fleet, Outcome, lend, outcome, promote


@dataclass
class Event:
    """One event of a sortie: its time, the failures it reveals, what the rules did."""

    time: float  # seconds from the start of the sortie
    failed: list[int]  # ids of the UAVs that fail at this event, ascending
    outcome: Outcome  # the planned state after the rules (its moves: this event's only)


@dataclass
class Sortie:
    """A whole sortie of ``duration`` seconds without transit times."""

    events: list[Event]
    duration: float
    coverage_mean: float  # time average over [0, duration] of the coverage fraction
    qoc_mean: float  # time average over [0, duration] of the QoC
    loss_time: float  # first event whose planned state lacks full coverage; else duration
    lost: bool  # whether such an event happened (False: loss_time is censored)
    n_failures: int


def recover_from(packing, level: list[int], cell: list[Cell], failed) -> Outcome:
    """The rules of SPEC 3 from a planned state.

    ``level[u]`` and ``cell[u]`` give where UAV ``u`` sits (its destination if it is still
    flying); ``failed`` are the ids of every UAV known to have failed so far (earlier
    events' included). The outcome's moves are this call's only.
    """
    fleet = Fleet(packing, failed)
    n = len(fleet.leaves)
    if len(level) != n or len(cell) != n:
        raise ValueError(f"a planned state needs a level and a cell for each of the {n} UAVs")
    for u in fleet.active():
        lv, c = int(level[u]), tuple(int(v) for v in cell[u])
        if not 1 <= lv <= fleet.top or (lv, c) not in fleet.under:
            raise ValueError(f"UAV {u}: level {lv} cell {c} is not a cell of the packing")
        fleet.level[u], fleet.cell[u] = lv, c
    for lv in range(2, fleet.top + 1):
        promote(fleet, lv)
        lend(fleet, lv)
    return outcome(fleet)


def run_events(packing, batches) -> list[Event]:
    """Apply the rules event by event; ``batches`` is ``[(time, ids), ...]`` in time order.

    The first event starts from the fresh fleet (every UAV at level 1 over its leaf); each
    later one from the planned state the one before left.
    """
    return list(replay(packing, batches))


def replay(packing, batches) -> Iterator[Event]:
    """:func:`run_events` one event at a time, for a reader that stops early."""
    n = len(packing.cells[0])
    level: list[int] = [1] * n
    cell: list[Cell] = [tuple(int(v) for v in ij) for ij in packing.cells[0]]
    known: set[int] = set()
    last = None
    for time, ids in batches:
        if last is not None and time < last:
            raise ValueError(f"event at t = {time} s comes before the one at t = {last} s")
        new = sorted({int(u) for u in ids})
        if known & set(new):
            raise ValueError(f"UAVs {sorted(known & set(new))} have already failed")
        known |= set(new)
        result = recover_from(packing, level, cell, known)
        for u in range(n):
            if result.level[u]:
                level[u], cell[u] = result.level[u], result.cell[u]
        yield Event(float(time), new, result)
        last = time


def sortie(packing, lifetimes, duration: float) -> Sortie:
    """A sortie of ``duration`` seconds whose UAV ``u`` fails at ``lifetimes[u]`` seconds.

    Lifetimes past ``duration`` never fail; equal times form one event. Transits are taken
    as instantaneous (coverage follows the planned state at once).
    """
    times: dict[float, list[int]] = {}
    for u, t in enumerate(lifetimes):
        if t <= duration:
            times.setdefault(float(t), []).append(u)
    events = run_events(packing, sorted(times.items()))
    # Coverage and QoC are piecewise constant: the fresh fleet's (full, 1) until the first
    # event, then each event's planned state until the next.
    edges = [0.0] + [e.time for e in events] + [duration]
    values = [(1.0, 1.0)] + [(e.outcome.coverage, e.outcome.qoc) for e in events]
    coverage = qoc = 0.0
    for (c, q), start, end in zip(values, edges[:-1], edges[1:]):
        coverage += c * (end - start)
        qoc += q * (end - start)
    lost = [e.time for e in events if not e.outcome.success]
    return Sortie(
        events=events,
        duration=float(duration),
        coverage_mean=coverage / duration,
        qoc_mean=qoc / duration,
        loss_time=lost[0] if lost else float(duration),
        lost=bool(lost),
        n_failures=sum(len(e.failed) for e in events),
    )
