"""The plain-Python reference of failure detection and relay over radio links (SPEC 9).

Like the rest of :mod:`mcres.reference` it shares no code with the engine and uses loops,
lists, dicts and sets; the engine (:mod:`mcres.engine.comms`) is held to it exactly.

Words, as in the SPEC: the **nodes** of an event are the UAVs still alive, at the centres
of the circles the planned state has them on (x, y and the level's altitude); two are
**linked** when the 3-D distance between those centres is at most the radio range. The
links are those of the planned state *before* the event's rules run: that is where the
fleet is when the news spreads. A failure is **detected** by the alive nodes linked to it;
with none it is **undetected** and the rules never learn of it. The news spreads hop by hop
from all of the event's detectors (a breadth-first search); a mover ``h`` hops from the
nearest detector breaks off at ``t_d + h * hop_latency``. A mover no detector reaches (one
in another component of the graph, or a UAV that has in truth failed unnoticed) is
**unreached**: it stays where it was, and so does its place in the planned state.

Distances are compared as squares in float64, ``dx*dx + dy*dy + dz*dz <= range*range``,
the same operations the engine's host tables do, so a link exactly at the range is decided
the same way by both.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from .rules import Cell, Fleet, Outcome, centre, outcome, recover


@dataclass
class Heard:
    """What the radio did at one event."""

    detection_time: float  # t_f + timeout_beats * heartbeat_s
    detectors: dict[int, list[int]]  # failed UAV -> the alive UAVs linked to it, ascending
    undetected: list[int]  # failed UAVs nobody is linked to, ascending
    hops: dict[int, int | None]  # mover -> hops from the nearest detector, None: unreached
    break_off: dict[int, float | None]  # mover -> when it hears and breaks off, None: never
    unreached: list[int]  # movers the news never reaches, ascending


def node_position(packing, vehicle, level: int, cell: Cell) -> tuple[float, float, float]:
    """The centre of a UAV's circle, metres: cell centre and the level's altitude."""
    side = packing.leaf_side * 2.0 ** (level - 1)
    return (packing.origin + (cell[0] + 0.5) * side, packing.origin + (cell[1] + 0.5) * side,
            vehicle.base_altitude * 2.0 ** (level - 1))


def linked(p, q, range_m: float) -> bool:
    """Whether two circle centres are within radio range of each other (3-D)."""
    dx, dy, dz = p[0] - q[0], p[1] - q[1], p[2] - q[2]
    return dx * dx + dy * dy + dz * dz <= range_m * range_m


def hear(packing, vehicle, comms, level: list[int], cell: list, alive: set[int],
         failed_now: list[int], movers: list[int], failure_time: float = 0.0) -> Heard:
    """Detection and relay of one event. ``level``/``cell``: the planned state before it (per
    UAV); ``alive``: the UAVs that have not failed (in truth, noticed or not); ``failed_now``:
    the failures of this event; ``movers``: the UAVs its rules send."""
    where = {u: node_position(packing, vehicle, level[u], cell[u]) for u in range(len(level))
             if u in alive or u in failed_now}
    t_d = failure_time + comms.timeout_beats * comms.heartbeat_s
    detectors, undetected = {}, []
    for f in sorted(failed_now):
        near = [u for u in sorted(alive) if linked(where[f], where[u], comms.range_m)]
        if near:
            detectors[f] = near
        else:
            undetected.append(f)
    # Breadth-first from every detector of the event at once: hops to the nearest one.
    hops: dict[int, int] = {}
    queue = deque()
    for u in sorted({d for near in detectors.values() for d in near}):
        hops[u] = 0
        queue.append(u)
    while queue:
        u = queue.popleft()
        for v in sorted(alive):
            if v not in hops and linked(where[u], where[v], comms.range_m):
                hops[v] = hops[u] + 1
                queue.append(v)
    mover_hops = {m: hops.get(m) for m in sorted(movers)}
    return Heard(
        detection_time=t_d, detectors=detectors, undetected=undetected, hops=mover_hops,
        break_off={m: None if h is None else t_d + h * comms.hop_latency_s
                   for m, h in mover_hops.items()},
        unreached=[m for m, h in mover_hops.items() if h is None])


def recover_heard(packing, vehicle, comms, failed) -> tuple[Outcome, Heard]:
    """One batch of failures at ``t = 0`` from the fresh fleet, learnt over the radio.

    The rules run on the detected failures only; the movers the news does not reach stay
    over their leaves; what is covered is judged on the truth (every failed UAV gone). The
    outcome's moves are those the rules planned, unreached ones included.
    """
    leaves = [tuple(int(v) for v in ij) for ij in packing.cells[0]]
    n = len(leaves)
    failed = sorted({int(u) for u in failed})
    alive = set(range(n)) - set(failed)
    level0 = [1] * n
    # Who could detect: computed before the rules, on the fresh fleet's circles.
    probe = hear(packing, vehicle, comms, level0, leaves, alive, failed, [])
    planned = recover(packing, sorted(probe.detectors))
    movers = [u for u in range(n) if planned.level[u] >= 2]
    heard = hear(packing, vehicle, comms, level0, leaves, alive, failed, movers)
    fleet = Fleet(packing, failed)
    for u in alive:
        if planned.level[u] and heard.hops.get(u, 0) is not None:
            fleet.level[u], fleet.cell[u] = planned.level[u], planned.cell[u]
    result = outcome(fleet)
    result.moves = list(planned.moves)
    return result, heard


def heard_transits(packing, motion, outcome: Outcome, heard: Heard, row0: int) -> dict:
    """Transit times of a batch at ``t = 0`` over the radio, mover by mover (SPEC 6 and 9).

    ``outcome``: the rules' plan (:func:`recover_heard`'s result: failed UAVs off, unreached
    movers back on their leaves); ``heard``: its radio; ``row0``: level 1's phase at the
    failures, as an index on the phase grid. A reached mover breaks off at its
    ``heard.break_off`` time ``b``, at level 1's phase then, and its destination level's
    reference ``psi`` (chosen on the grid relative to ``t = 0``) is ``psi + omega_l b`` seen
    from ``b``. Both phase advances are rounded to the grid, as the engine's tables need.
    Returns ``{"recovery_time", "distance", "phases"}`` (seconds from the failure, metres,
    level -> the chosen psi index).
    """
    import math

    from ..transits.motion import OVERSAMPLE
    from .transits import earliest_arrivals

    N, a, v = motion.phase_grid, packing.leaf_side, motion.speed

    def steps(level: int, b: float) -> int:
        return int(round(v / motion.radius[level - 1] * b * N / (2 * math.pi))) % N

    by_level: dict[int, list[int]] = {}
    for u, level in enumerate(outcome.level):
        if level >= 2 and heard.break_off.get(u) is not None:
            by_level.setdefault(level, []).append(u)
    r1, h1 = motion.radius[0], motion.altitude[0]
    latest, distance, phases = 0.0, 0.0, {}
    for level, uavs in sorted(by_level.items()):
        options = {}
        for u in uavs:
            b = heard.break_off[u]
            phi = 2 * math.pi * ((row0 + steps(1, b)) % N) / N
            cx, cy = centre(level, outcome.cell[u])
            lx, ly = centre(1, tuple(int(x) for x in packing.cells[0][u]))
            arrivals = earliest_arrivals(
                (r1 * math.cos(phi), r1 * math.sin(phi), h1, phi + math.pi / 2),
                ((cx - lx) * a / 2, (cy - ly) * a / 2), motion.radius[level - 1],
                motion.altitude[level - 1], v, motion.turn_radius, motion.climb, N, OVERSAMPLE)
            options[u] = (b, steps(level, b), [t for t, _, _ in arrivals])
        worst = [max(b + T[(p + s) % N] for b, s, T in options.values()) for p in range(N)]
        best = min(range(N), key=lambda p: (worst[p], p))
        phases[level] = best
        latest = max(latest, worst[best])
        distance += sum(v * T[(best + s) % N] for _, s, T in options.values())
    return {"recovery_time": latest, "distance": distance, "phases": phases}


@dataclass
class HeardSortie:
    """A sortie over radio links (SPEC 8 + 9), transits instantaneous."""

    points: list[tuple[float, float, float]]  # (time, coverage, qoc) in truth after each point
    events: int  # time points with detections
    coverage_mean: float  # time averages over [0, duration], in truth
    qoc_mean: float
    loss_time: float
    lost: bool
    n_failures: int
    undetected: int
    movers: int
    unreached: int
    moves: list  # every event's planned moves (unreached ones included)


def _judge(packing, level, cell, gone: set[int]) -> Outcome:
    fleet = Fleet(packing, sorted(gone))
    for u in fleet.active():
        fleet.level[u], fleet.cell[u] = level[u], cell[u]
    return outcome(fleet)


def heard_sortie(packing, vehicle, comms, lifetimes, duration: float) -> HeardSortie:
    """A sortie whose UAV ``u`` fails at ``lifetimes[u]`` s, its failures learnt over the
    radio (the module docstring of :mod:`mcres.engine.comms_sorties` has the rules): time
    points are the failure times and the detection times, in order; an event runs the rules
    on the detected failures, from the planned state; unreached movers stay where they were,
    and so does a mover sent onto the seat of one that stays (and so on)."""
    from .mission import recover_from

    n = len(packing.cells[0])
    delay = comms.timeout_beats * comms.heartbeat_s
    life = {u: float(t) for u, t in enumerate(lifetimes) if t <= duration}
    detect_at = {u: t + delay for u, t in life.items() if t + delay <= duration}
    level = [1] * n
    cell = [tuple(int(v) for v in ij) for ij in packing.cells[0]]
    happened, seen, known = set(), set(), set()
    points, moves, last = [], [], (0.0, 1.0, 1.0)
    events = undetected = movers = unreached = 0
    lost, loss_time = False, float(duration)
    coverage = qoc = 0.0
    for now in sorted(set(life.values()) | set(detect_at.values())):
        happened |= {u for u, t in life.items() if t <= now}
        now_detected = sorted(u for u, t in detect_at.items() if t == now and u not in seen)
        seen |= set(now_detected)
        if now_detected:
            events += 1
            alive = set(range(n)) - happened
            heard = hear(packing, vehicle, comms, level, cell, alive, now_detected, [])
            undetected += len(heard.undetected)
            if heard.detectors:
                known |= set(heard.detectors)
                plan = recover_from(packing, level, cell, known)
                moves += plan.moves
                sent = [u for u in range(n) if u not in known
                        and (plan.level[u], plan.cell[u]) != (level[u], cell[u])]
                heard = hear(packing, vehicle, comms, level, cell, alive, now_detected, sent)
                stay = set(heard.unreached)
                while True:  # a mover sent onto a seat that stays taken stays put too
                    taken = {(level[u], cell[u]) for u in stay}
                    more = {u for u in sent if (plan.level[u], plan.cell[u]) in taken} - stay
                    if not more:
                        break
                    stay |= more
                movers += len(sent)
                unreached += len(heard.unreached)
                for u in sent:
                    if u not in stay:
                        level[u], cell[u] = plan.level[u], plan.cell[u]
            settled = _judge(packing, level, cell, seen)
            if not settled.success and not lost:
                lost, loss_time = True, now
        truth = _judge(packing, level, cell, happened)
        coverage += last[1] * (now - last[0])
        qoc += last[2] * (now - last[0])
        last = (now, truth.coverage, truth.qoc)
        points.append(last)
    coverage += last[1] * (duration - last[0])
    qoc += last[2] * (duration - last[0])
    return HeardSortie(points, events, coverage / duration, qoc / duration, loss_time, lost,
                       len(life), undetected, movers, unreached, moves)
