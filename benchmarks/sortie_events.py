"""What the rules do at a sortie's events (SPEC 8), counted with the plain reference.

Not part of the suite or of mcres. Run it as::

    python benchmarks/sortie_events.py configs/uh_sortie.yaml --sorties 24

It replays sorties of a config with ``mission:`` through :mod:`mcres.reference.mission`
(lifetimes drawn with numpy, exponential with the config's MTBF; a ``failures:`` batch at
t = 0 is left out) and sorts the events by the level the failed UAV sat at and the moves the
rules made. It prints the share of each kind, and by event index the share of events that
an engine working near the failure would not settle (issue 16, item 9), in two scopes:

- ``cell``: a single failure at level 1 or 2 of a fully covered fleet that moves nobody or
  promotes one UAV to level 2, settled inside the failed UAV's level-2 cell;
- ``near``: the same failure (or one at level 3) whose rules also lend at level 2 (with
  the lender's own promotion) or promote one UAV to level 3: settled inside the level-2
  cell's neighbours and its level-3 parent.

A batch of sorties runs its events in step, so the events late in every sortie (when the
fleet is thin) set how often a step needs the grids at all.
"""

from __future__ import annotations

import argparse
import collections

import numpy as np

from mcres.config import load_config
from mcres.reference.mission import sortie
from mcres.sim.model import Model

#: The moves of an event settled inside the failed UAV's level-2 cell, and those settled
#: near it (its neighbours at level 2, its level-3 parent).
CELL = {(), (("promote", 1, 2),)}
NEAR = CELL | {(("lend", 1, 2),), (("lend", 1, 2), ("lender-promote", 1, 2)),
                (("promote", 1, 3),), (("promote", 2, 3),)}


def kinds(packing, duration: float, mtbf: float, sorties: int, seed: int = 0):
    """Per event of ``sorties`` sorties: (its index in its sortie, the failed UAVs' highest
    level before it, the moves as ``(kind, from level, to level)``, whether it is settled in
    the failed UAV's level-2 cell, whether it is settled near it)."""
    rng = np.random.default_rng(seed)
    n = packing.n_leaves
    rows = []
    for _ in range(sorties):
        run = sortie(packing, rng.exponential(mtbf, n).tolist(), duration)
        level, full = [1] * n, True
        for k, event in enumerate(run.events):
            top = max(level[u] for u in event.failed)
            moves = tuple((m.kind, m.from_level, m.to_level) for m in event.outcome.moves)
            single = full and len(event.failed) == 1
            rows.append((k, top, moves, single and top <= 2 and moves in CELL,
                         single and top <= 3 and moves in NEAR))
            level, full = event.outcome.level, event.outcome.success
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--sorties", type=int, default=24)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--band", type=int, default=20, help="events per row of the profile")
    args = parser.parse_args(argv)
    config = load_config(args.config)
    if config.mission is None:
        parser.error(f"{args.config} has no mission: block")
    rows = kinds(Model(config).packing, config.mission.duration_s, config.mission.mtbf_s,
                 args.sorties, args.seed)
    total = len(rows)
    print(f"{total} events in {args.sorties} sorties; settled in the level-2 cell: "
          f"{sum(r[3] for r in rows) / total:.1%}, near it: {sum(r[4] for r in rows) / total:.1%}")
    count = collections.Counter((top, moves) for _, top, moves, *_ in rows)
    for (top, moves), c in count.most_common():
        said = ", ".join(f"{kind} {a}->{b}" for kind, a, b in moves) or "no move"
        print(f"  {c / total:6.1%}  failed at level {top}: {said}")
    print(f"not settled, by event index (bands of {args.band}): in the cell, near it")
    last = max(r[0] for r in rows)
    for start in range(0, last + 1, args.band):
        band = [r for r in rows if start <= r[0] < start + args.band]
        cell, near = (sum(not r[i] for r in band) / len(band) for i in (3, 4))
        print(f"  {start:4d}-{start + args.band - 1:<4d} {cell:6.1%} {near:6.1%}  of {len(band)}")


if __name__ == "__main__":
    main()
