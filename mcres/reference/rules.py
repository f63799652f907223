"""The plain-Python reference implementation of the recovery rules (SPEC section 3).

This is the test oracle: the JAX engine is held to it exactly on random scenarios, so it is
written from the SPEC alone, shares no code with the engine and uses nothing but loops,
lists, dicts, sets and tuples. It favours being obviously right over being fast.

Words used here, as in the SPEC:

- a *leaf* is a deployed level-1 cell; UAV ``u`` starts over leaf ``u``;
- a *cell* is a pair ``(i, j)`` of grid indices at some *level*; the level-``l`` cell holding
  leaf ``(i, j)`` is ``(i >> (l-1), j >> (l-1))`` and exists iff it holds a deployed leaf;
- *cell order* is ascending ``(j, i)``, bottom row first, left to right;
- two cells of a level are *adjacent* if they share an edge or a corner;
- a UAV is *in* level-``l`` cell ``S`` if its level is ``<= l`` and its cell's level-``l``
  ancestor is ``S``; ``U(S)`` is the set of active UAVs in ``S``;
- a leaf is *covered* iff an active UAV sits over it or over one of its ancestors;
- a UAV is *free* if removing it leaves every currently covered leaf covered.

Distances are compared exactly: every centre is given in integer half-leaf units and only
squared distances are compared, so that ties are broken by id or cell order, never by
floating-point round-off.
"""

from __future__ import annotations

from dataclasses import dataclass

Cell = tuple[int, int]


@dataclass
class Move:
    """One move, in the order the rules make it."""

    uav: int
    kind: str  # "promote" | "lend" | "lender-promote"
    from_level: int
    from_cell: Cell  # the cell it sat over, at from_level
    to_level: int
    to_cell: Cell


@dataclass
class Outcome:
    """The state after the rules have run for every level, and what it covers."""

    failed: list[int]  # sorted ids
    level: list[int]  # per UAV id: final level, 0 for a failed UAV
    cell: list[Cell | None]  # per UAV id: the cell it sits over at that level, None if failed
    moves: list[Move]
    success: bool  # full coverage after level L
    uncovered: list[int]  # ids of the leaves not covered at the end
    coverage: float  # covered weight / total weight
    qoc: float  # sum(w * best quality) / sum(w)
    levels: dict[int, int]  # level -> number of active UAVs there, every level 1..L
    top_level: int  # highest level holding an active UAV, 1 if none is active


def ancestor(cell: Cell, from_level: int, to_level: int) -> Cell:
    """The level-``to_level`` cell holding level-``from_level`` cell ``cell``."""
    shift = to_level - from_level
    return (cell[0] >> shift, cell[1] >> shift)


def cell_order(cell: Cell) -> tuple[int, int]:
    """Sort key of the SPEC's cell order: ascending (j, i)."""
    return (cell[1], cell[0])


def centre(level: int, cell: Cell) -> tuple[int, int]:
    """Centre of a level-``level`` cell in half-leaf units (integers, so exact)."""
    # In leaf units the centre is ((i + 0.5) * 2^(l-1), (j + 0.5) * 2^(l-1)); doubling it
    # makes it an integer.
    scale = 2 ** (level - 1)
    return ((2 * cell[0] + 1) * scale, (2 * cell[1] + 1) * scale)


def squared_distance(p: tuple[int, int], q: tuple[int, int]) -> int:
    """Squared Euclidean distance between two points (integers stay exact)."""
    return (p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2


def adjacent(a: Cell, b: Cell) -> bool:
    """True if two distinct cells of one level share an edge or a corner."""
    return a != b and abs(a[0] - b[0]) <= 1 and abs(a[1] - b[1]) <= 1


def quality(level: int) -> float:
    """Quality of coverage from level ``level``: q_l = h_1 / h_l = 2^(1-l)."""
    return 2.0 ** (1 - level)


class Fleet:
    """Every UAV's status, level and cell, with the questions the rules ask of them."""

    def __init__(self, packing, failed):
        self.leaves: list[Cell] = [tuple(ij) for ij in _as_list(packing.cells[0])]
        self.weights: list[float] = [float(w) for w in _as_list(packing.weights)]
        self.top: int = int(packing.levels)  # L
        n = len(self.leaves)
        self.failed: set[int] = set()
        for u in failed:
            if int(u) != u or not 0 <= u < n:
                raise ValueError(f"failed UAV id {u!r} is not one of 0..{n - 1}")
            self.failed.add(int(u))
        # Start: every UAV at level 1 over its own leaf; the failed ones are removed.
        self.level: list[int] = [1] * n
        self.cell: list[Cell] = list(self.leaves)
        self.moves: list[Move] = []
        self._counts: tuple = (None, None)  # (state, its cover counts): see cover_counts
        # The deployed leaves inside every cell of every level, looked up by (level, cell);
        # a cell exists iff it holds a deployed leaf.
        self.under: dict[tuple[int, Cell], list[int]] = {}
        for level in range(1, self.top + 1):
            for x, leaf in enumerate(self.leaves):
                self.under.setdefault((level, ancestor(leaf, 1, level)), []).append(x)
        # The cells of every level, in cell order.
        self.cells: dict[int, list[Cell]] = {
            level: sorted((c for lv, c in self.under if lv == level), key=cell_order)
            for level in range(1, self.top + 1)
        }

    def active(self) -> list[int]:
        """Ids of the UAVs that have not failed, ascending."""
        return [u for u in range(len(self.leaves)) if u not in self.failed]

    def leaves_under(self, level: int, cell: Cell) -> list[int]:
        """Ids of the deployed leaves inside a level-``level`` cell."""
        return self.under[(level, cell)]

    def cover_counts(self) -> list[int]:
        """For every leaf, how many active UAVs cover it (sit over it or an ancestor).

        The rules ask this before every choice, mostly of a state they have not changed
        since; the counts depend only on who is active and where, so the last answer is kept
        with that state as its key (callers read it, never change it)."""
        key = (tuple(self.level), tuple(self.cell), frozenset(self.failed))
        if key != self._counts[0]:
            counts = [0] * len(self.leaves)
            for u in self.active():
                for x in self.leaves_under(self.level[u], self.cell[u]):
                    counts[x] += 1
            self._counts = (key, counts)
        return self._counts[1]

    def is_covered(self, level: int, cell: Cell) -> bool:
        """A cell is covered if all its deployed leaves are covered."""
        counts = self.cover_counts()
        return all(counts[x] > 0 for x in self.leaves_under(level, cell))

    def members(self, level: int, cell: Cell) -> list[int]:
        """U(S): the active UAVs in level-``level`` cell S, ascending id."""
        return [
            u
            for u in self.active()
            if self.level[u] <= level and ancestor(self.cell[u], self.level[u], level) == cell
        ]

    def is_free(self, u: int) -> bool:
        """True if removing UAV ``u`` leaves every currently covered leaf covered."""
        # Only the leaves u covers can lose coverage; each must have another coverer.
        counts = self.cover_counts()
        return all(counts[x] >= 2 for x in self.leaves_under(self.level[u], self.cell[u]))

    def loiter_centre(self, u: int) -> tuple[int, int]:
        """Centre of the cell UAV ``u`` sits over, at its level (half-leaf units)."""
        return centre(self.level[u], self.cell[u])

    def move(self, u: int, kind: str, level: int, cell: Cell) -> None:
        """Send UAV ``u`` to ``level`` over ``cell`` and record the move."""
        self.moves.append(Move(u, kind, self.level[u], self.cell[u], level, cell))
        self.level[u] = level
        self.cell[u] = cell


def rule_c(fleet: Fleet, candidates: list[int], level: int, destination: Cell,
           arrival=None) -> int:
    """Rule C: which of ``candidates`` moves to ``destination`` (a level-``level`` cell).

    Free UAVs first; then the smallest distance from the UAV's loiter centre to the
    destination's centre; then the lowest id. With ``arrival`` (SPEC 10's ``selection:
    arrival``, a key as :func:`mcres.reference.selection.arrival_key` makes), the earliest
    arrival comes before the distance: flown from the UAV's own leaf (its break-off pose at
    t = 0, wherever the rules have put it since).
    """
    target = centre(level, destination)

    def preference(u: int) -> tuple[bool, int, int, int]:
        # False sorts before True, so "not free" puts the free UAVs first.
        first = 0
        if arrival is not None:
            leaf = centre(1, fleet.leaves[u])
            first = arrival(level, target[0] - leaf[0], target[1] - leaf[1])
        return (not fleet.is_free(u), first, squared_distance(fleet.loiter_centre(u), target), u)

    return min(candidates, key=preference)


def promote(fleet: Fleet, level: int, arrival=None) -> None:
    """Step A: every uncovered level-``level`` cell with a UAV in it promotes one over it."""
    for cell in fleet.cells[level]:
        if fleet.is_covered(level, cell):
            continue
        inside = fleet.members(level, cell)
        if inside:
            fleet.move(rule_c(fleet, inside, level, cell, arrival), "promote", level, cell)


def lender(fleet: Fleet, level: int, orphan: Cell) -> Cell | None:
    """The cell that lends to ``orphan``, or None when no adjacent cell can spare a UAV.

    Candidates are the adjacent level-``level`` cells holding at least two active UAVs right
    now; the nearest one wins (edge neighbours are nearer than corner ones), ties going to
    the first in cell order.
    """
    target = centre(level, orphan)
    candidates = [
        cell
        for cell in fleet.cells[level]
        if adjacent(cell, orphan) and len(fleet.members(level, cell)) >= 2
    ]
    if not candidates:
        return None
    return min(
        candidates,
        key=lambda cell: (squared_distance(centre(level, cell), target), cell_order(cell)),
    )


def lend(fleet: Fleet, level: int, arrival=None) -> None:
    """Step B: every orphan (uncovered, nobody in it) borrows a UAV from a neighbour."""
    for orphan in fleet.cells[level]:
        if fleet.is_covered(level, orphan) or fleet.members(level, orphan):
            continue  # not an orphan
        source = lender(fleet, level, orphan)
        if source is None:
            continue  # stays uncovered: its parent deals with it at the next level
        # The paper's x1: one UAV of the lender goes over the orphan.
        x1 = rule_c(fleet, fleet.members(level, source), level, orphan, arrival)
        fleet.move(x1, "lend", level, orphan)
        # The paper's x2: if that left the lender with a hole, one more covers the lender.
        # The lender held two UAVs or more, so at least one is still in it.
        if not fleet.is_covered(level, source):
            x2 = rule_c(fleet, fleet.members(level, source), level, source, arrival)
            fleet.move(x2, "lender-promote", level, source)


def outcome(fleet: Fleet) -> Outcome:
    """What the final state covers, how well, and where the fleet ended up."""
    active = fleet.active()
    best = [0.0] * len(fleet.leaves)  # best quality per leaf, 0 if uncovered
    for u in active:
        for x in fleet.leaves_under(fleet.level[u], fleet.cell[u]):
            best[x] = max(best[x], quality(fleet.level[u]))
    uncovered = [x for x in range(len(fleet.leaves)) if best[x] == 0.0]
    total = sum(fleet.weights)
    covered_weight = sum(w for w, q in zip(fleet.weights, best) if q > 0)
    quality_weight = sum(w * q for w, q in zip(fleet.weights, best))
    levels = {level: 0 for level in range(1, fleet.top + 1)}
    for u in active:
        levels[fleet.level[u]] += 1
    return Outcome(
        failed=sorted(fleet.failed),
        level=[0 if u in fleet.failed else fleet.level[u] for u in range(len(fleet.leaves))],
        cell=[None if u in fleet.failed else fleet.cell[u] for u in range(len(fleet.leaves))],
        moves=list(fleet.moves),
        success=not uncovered,
        uncovered=uncovered,
        coverage=covered_weight / total if total > 0 else 0.0,
        qoc=quality_weight / total if total > 0 else 0.0,
        levels=levels,
        top_level=max((fleet.level[u] for u in active), default=1),
    )


def recover(packing, failed, lending: bool = True, arrival=None) -> Outcome:
    """Apply the recovery rules of SPEC section 3 to one failure scenario.

    ``packing`` needs only ``cells[0]`` (the leaves' (i, j) in UAV-id order), ``levels`` (L)
    and ``weights`` (per leaf); ``failed`` is an iterable of UAV ids. ``lending=False`` is
    SPEC 10's ablation: step B is skipped at every level. ``arrival``: SPEC 10's
    ``selection: arrival``, rule C by the key ``arrival(level, dx, dy)``
    (:func:`mcres.reference.selection.arrival_key`).
    """
    fleet = Fleet(packing, failed)
    # Level 1 has no rules: the survivors simply stay over their leaves.
    for level in range(2, fleet.top + 1):
        promote(fleet, level, arrival)
        if lending:
            lend(fleet, level, arrival)
    return outcome(fleet)


def _as_list(values) -> list:
    """A numpy array (or any sequence) as a plain Python list."""
    return values.tolist() if hasattr(values, "tolist") else list(values)


def packing_leaf(packing, u: int) -> Cell:
    """The leaf (i, j) of UAV ``u``."""
    return tuple(int(v) for v in packing.cells[0][u])
