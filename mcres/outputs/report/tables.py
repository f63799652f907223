"""The report's tables as text (the HTML template and the PDF draw the same cells)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import matplotlib as mpl

from ... import __version__
from ...config import Config
from ...geometry.levels import altitude, footprint_radius, loiter_radius, quality
from ...geometry.packing import build_packing
from ...sim.accumulator import KINDS, TIME_BIN_MS
from ...sim.stats import mean_bounds, proportion_ci
from ...transits.motion import OVERSAMPLE
from .. import figures
from ..figures import PARAM_LABELS, setting_label
from ..folder import SavedRun
from . import example as _example
from .example import Example, Transits

#: Provenance fields that differ between two runs with the same seed (when and how fast it ran,
#: whether it was resumed from a checkpoint, none of which changes a result); they are left
#: out of the report so that it is reproducible (``summary.json`` keeps them).
VOLATILE_PROVENANCE = ("created", "wall_s", "compile_s", "trials_per_s", "resumed_from_trials",
                       "timings_s", "peak_rss_mb")


#: The paper's Table 1 (UH area, r_l-min = 80 m) and the node count it states.
PAPER_UH_X = (100, 50, 100, 200, 275, 475, 550, 650, 700, 700, 875, 875, 1075, 1075, 1250,
              1250, 1075, 1075, 875, 875, 700, 700, 650, 475, 475, 420, 330, 275, 275, 100)


PAPER_UH_Y = (1000, 500, 200, 150, 100, 100, 150, 200, 400, 100, 100, 350, 350, 100, 100,
              1000, 1000, 650, 650, 1000, 1000, 600, 1000, 1000, 350, 300, 300, 350, 1000, 1000)


PAPER_UH_R_MIN = 80.0


PAPER_INITIAL_NODES = 109


#: Flights of the example listed in its table.
FLIGHT_ROWS = 40


_NUMERIC = re.compile(r"^[-+\d\[\]().,/ %]+$")


@dataclass(frozen=True)
class Table:
    """One table of the report, as text: the HTML template and the PDF draw the same cells."""

    id: str
    title: str
    header: list[str]
    rows: list[list[str]]
    note: str = ""

    @property
    def numeric(self) -> list[bool]:
        """Per column: does every cell hold only numbers (then it is right-aligned)?"""
        return [all(_NUMERIC.match(row[c]) for row in self.rows) for c in range(len(self.header))]


#: How arrival is chosen and slack absorbed, in the words of :mod:`mcres.transits.motion`.
ARRIVAL_RULE = (
    "A mover flies once, along one Dubins airplane path from its level-1 circle at t = 0 to a "
    "pose tangent to its destination circle, and joins at the phase its destination level "
    "has when it gets there: its arrival T is the earliest time at which the shortest path "
    "D to the join pose at that phase fits in the time, D <= v T (join phases searched on a "
    "grid of {samples} per turn, the crossing refined by linear interpolation, so an arrival "
    "is at most one grid step late). A level's phase reference ψ_l is the grid value that "
    "makes its movers' latest arrival smallest. Any slack v T - D (the interpolation's "
    "residual, or where D jumps) is flown off by stretching the climb over the same ground "
    "track: a shallower climb in the low-altitude case, a longer extra arc in the medium "
    "case, a wider helix in the high case; the distance flown is v T. Recovery time is the "
    "latest arrival of a trial's movers (0 s without moves)."
)


def _degrees(radians: float) -> str:
    return f"{radians:.4f} rad ({math.degrees(radians) % 360:.1f}°)"


def _f(value: float, digits: int = 4) -> str:
    return f"{value:.{digits}f}"


def _interval(lo: float, hi: float, digits: int = 4) -> str:
    return f"[{lo:.{digits}f}, {hi:.{digits}f}]"


def _mean_interval(total: float, squares: float, n: int, digits: int = 4) -> str:
    """95 % normal interval of a mean from the running sum and sum of squares: the two
    one-sided bounds at 97.5 %."""
    return _interval(*mean_bounds(total, squares, n, 0.975, -math.inf, math.inf), digits)


def _swept_name(config: Config) -> str:
    if config.sweep is not None:
        return config.sweep.param.split(".", 1)[1]
    return figures.MAIN_PARAM[config.failures.model]


def parameter_table(run: SavedRun) -> Table:
    config, packing = run.config, run.model.packing
    v = config.vehicle
    minx, miny, maxx, maxy = packing.area.bounds
    holes = len(packing.area.interiors)
    root_side = packing.side(packing.levels + 1)
    sweep = config.sweep
    rows = [
        ["run name", config.name],
        ["area", (f"{packing.area.area:,.0f} m² in a {maxx - minx:g} × {maxy - miny:g} m "
                  f"bounding box, {holes} hole{'s' if holes != 1 else ''}")],
        ["grid origin (m, m)", f"({packing.origin:g}, {packing.origin:g}) m"],
        ["altitude levels L", str(packing.levels)],
        ["leaf side a", f"{packing.leaf_side:g} m (rule '{config.packing.leaf_side}')"],
        ["UAVs (deployed leaves)", f"{packing.n_leaves} (rule '{config.packing.keep}')"],
        ["root squares", f"{packing.roots[0]} × {packing.roots[1]}, side 2^L a = {root_side:g} m"],
        ["minimum loiter radius r_min", f"{v.min_loiter_radius:g} m"],
        ["base altitude h_1", f"{v.base_altitude:g} m"],
        ["sensor field of view θ", f"{v.fov_deg:g}°"],
        ["speed v", f"{v.speed:g} m/s"],
        ["maximum bank / climb angle", f"{v.max_bank_deg:g}° / {v.max_climb_deg:g}°"],
        ["minimum turn radius R = v² / (g tan bank)",
         f"{v.min_turn_radius:.1f} m (at most r_min = {v.min_loiter_radius:g} m)"],
        ["failure model (headline)",
         f"{config.failures.model}: {setting_label(run.headline['params'])}"],
        ["sweep", f"{sweep.param} over {len(sweep.values)} values: "
                  f"{_value_list(sweep.values)}" if sweep else "none (headline setting only)"],
        ["trials per setting, seed", f"{config.run.trials:,}, seed {config.run.seed}"],
        ["transitions (SPEC 6)", _transitions_setting(run)],
    ]
    return Table("table-parameters", "Area, vehicle and packing", ["quantity", "value"], rows)


def _transitions_setting(run: SavedRun) -> str:
    t = run.config.transitions
    if not t.enabled:
        return "off (transitions.enabled = false)"
    if run.model.packing.levels < 2:
        return "off: one level, no UAV moves"
    phase = "random per trial" if t.failure_phase is None else f"{t.failure_phase:.4f} rad"
    return f"on: φ0 {phase}, {t.phase_grid} phases per turn"


def _value_list(values: list[float], limit: int = 12) -> str:
    text = [f"{v:g}" for v in values]
    if len(text) > limit:
        text = text[: limit - 2] + ["…", text[-1]]
    return ", ".join(text)


def level_table(run: SavedRun) -> Table:
    packing, v = run.model.packing, run.config.vehicle
    counts = packing.counts()
    rows = []
    for level in range(1, packing.levels + 1):
        rows.append([str(level), str(counts[level]), f"{packing.side(level):g}",
                     f"{loiter_radius(v, level):g}", f"{altitude(v, level):g}",
                     f"{footprint_radius(v, level):.1f}", f"{quality(level):g}"])
    return Table(
        "table-levels", "Per altitude level",
        ["level l", "cells", "cell side a_l (m)", "loiter radius r_l (m)", "altitude h_l (m)",
         "footprint r_c (m)", "quality q_l"],
        rows,
        note="a_l = 2^(l-1) a, r_l = 2^(l-1) r_min, h_l = 2^(l-1) h_1, sensor footprint "
             "r_c = h_l tan θ, quality q_l = h_1 / h_l = 2^(1-l) (SPEC 2). A level-l cell "
             "exists where it holds a deployed leaf; its circumradius a_l / √2 is at most r_l, "
             "so the UAV over it covers it.",
    )


def packing_table(run: SavedRun) -> Table:
    """Leaf counts under each packing rule, and how they compare with the paper's table."""
    config = run.config

    def leaves(**rule) -> int:
        packing = config.packing.model_copy(update=rule)
        return build_packing(config.model_copy(update={"packing": packing})).n_leaves

    rows = [
        ["keep = overlap (default): leaf overlaps the area", str(leaves(keep="overlap"))],
        ["keep = vertex (the paper's text): a leaf corner inside the area",
         str(leaves(keep="vertex"))],
        ["leaf_side = inscribed: a = √2 r_min", str(leaves(leaf_side="inscribed"))],
    ]
    uh = (tuple(config.area.x) == PAPER_UH_X and tuple(config.area.y) == PAPER_UH_Y
          and not config.area.holes and config.vehicle.min_loiter_radius == PAPER_UH_R_MIN)
    n = run.model.packing.n_leaves
    if uh:
        rows.append(["the paper's Table 1 ('Number of Initial Nodes')", str(PAPER_INITIAL_NODES)])
        note = (f"This is the paper's UH area. Its Table 1 lists {PAPER_INITIAL_NODES} initial "
                f"nodes, a count that does not follow from its own text: bisecting the bounding "
                f"square of 16 r_min down to a leaf side of r_min and keeping every leaf with a "
                f"corner inside the area gives {rows[1][1]} leaves. mcres follows SPEC 1, so "
                f"this report has {n} UAVs where the paper has {PAPER_INITIAL_NODES}.")
    else:
        note = (f"This run uses {n} UAVs (rules leaf_side = '{config.packing.leaf_side}', keep = "
                f"'{config.packing.keep}', SPEC 1). For the paper's UH example the same rules "
                f"give 153 leaves where its Table 1 states {PAPER_INITIAL_NODES}; its text's rule "
                f"is followed, not the table.")
    return Table("table-packing", "Packing count by rule", ["packing rule", "UAVs (leaves)"],
                 rows, note=note)


def headline_table(run: SavedRun) -> Table:
    h, acc = run.headline, run.points[0].acc
    n, L = acc.trials, acc.levels
    lo, hi = h["success"]["ci"]
    rows = [
        ["full coverage restored (success rate)",
         f"{_f(h['success']['rate'])} ({h['success']['count']:,} of {n:,})", _interval(lo, hi)],
        ["failed UAVs (mean)", _f(h["failed_mean"], 2), ""],
    ]
    for level in range(1, L + 1):
        rows.append([f"UAVs at level {level} (mean)", _f(h["levels_mean"][str(level)], 2),
                     _mean_interval(acc.level_count[level - 1], acc.level_sq[level - 1], n, 2)])
    for level in range(1, L + 1):
        count = h["top_level_hist"][str(level)]
        rows.append([f"highest level used = {level} (share of trials)", _f(count / n),
                     _interval(*proportion_ci(count, n))])
    for kind in KINDS:
        rows.append([f"moves per trial: {kind} (mean)", _f(h["moves_mean"][kind], 3), ""])
    q = h["qoc"]
    rows += [
        ["QoC (mean)", _f(q["mean"]), _mean_interval(q["mean"] * n, acc.qoc_sq, n)],
        ["QoC loss (median; interval: 5-95 % of trials)", _f(1 - q["p50"]),
         _interval(1 - q["p95"], 1 - q["p05"])],
        ["coverage fraction (mean)", _f(h["coverage_mean"]),
         _mean_interval(h["coverage_mean"] * n, acc.coverage_sq, n)],
    ]
    note = ("Intervals: Wilson for proportions, normal (mean ± 1.96 standard errors) for means; "
            "the QoC-loss row gives the spread over trials instead. QoC = Σ w q / Σ w with "
            "leaf weight w = area(leaf ∩ A); QoC loss = 1 - QoC.")
    if "recovery_time" in h:
        t = h["recovery_time"]
        rows += [
            ["recovery time, latest arrival (mean, s)", _f(t["mean"], 3),
             _mean_interval(acc.time_ms / 1000, acc.time_sq / 1e6, n, 3)],
            ["recovery time (median, s; interval: 5-95 % of trials)", _f(t["p50"], 2),
             _interval(t["p05"], t["p95"], 2)],
            ["distance flown per trial, all movers (mean, m)", _f(h["distance_mean"], 1), ""],
        ]
        note += (f" Recovery time: the latest arrival of a trial's movers on their destination "
                 f"circles (SPEC 6), 0 s without moves; its median and 5-95 % spread are read "
                 f"from {TIME_BIN_MS} ms bins (lower edges). Distance: the sum of v T over the "
                 f"movers.")
    return Table(
        "table-headline", f"Headline estimates ({setting_label(h['params'])}, {n:,} trials)",
        ["quantity", "estimate", "95 % interval"], rows, note=note,
    )


def scenario_table(example: Example, limit: int = 40) -> Table:
    s = example.scenario
    rows = [[str(k + 1), str(m.uav), m.kind, _level_cell(m.from_level, m.from_cell),
             _level_cell(m.to_level, m.to_cell)] for k, m in enumerate(s.moves[:limit])]
    failed = ", ".join(map(str, s.failed)) or "none"
    note = (f"Example: {example.why}. Failed UAVs: {failed}. Outcome: "
            f"{'full coverage' if s.success else f'{len(s.uncovered)} leaves uncovered'}, "
            f"QoC {s.qoc:.4f}, levels "
            + ", ".join(f"{lv}: {c}" for lv, c in s.levels.items()) + ".")
    if len(s.moves) > limit:
        note += f" The first {limit} of {len(s.moves)} moves are listed."
    if not rows:
        rows = [["-", "-", "no moves", "-", "-"]]
    return Table("table-scenario",
                 "Moves of the example scenario, in the order the rules make them",
                 ["#", "UAV", "kind", "from (level, cell)", "to (level, cell)"], rows, note=note)


def _level_cell(level: int, cell) -> str:
    return f"{level}, ({cell[0]}, {cell[1]})"


def sweep_table(run: SavedRun) -> Table:
    config = run.config
    name = _swept_name(config)
    points = run.sweep or [run.headline]
    points = sorted(points, key=lambda p: float(p["params"][name]))
    L = config.packing.levels
    timed = all("recovery_time" in p for p in points)
    rows = []
    for p in points:
        q = p["qoc"]
        rows.append([
            f"{float(p['params'][name]):g}",
            _f(p["success"]["rate"]),
            _interval(*p["success"]["ci"]),
            _f(p["failed_mean"], 1),
            " / ".join(_f(p["levels_mean"][str(lv)], 1) for lv in range(1, L + 1)),
            f"{_f(1 - q['p50'])} [{_f(1 - q['p95'])}, {_f(1 - q['p05'])}]",
            _f(p["coverage_mean"]),
            " / ".join(_f(p["moves_mean"][k], 2) for k in KINDS),
            *([f"{_f(p['recovery_time']['mean'], 2)} / {_f(p['recovery_time']['p95'], 2)}"]
              if timed else []),
        ])
    title = (f"Sweep over {config.sweep.param} ({points[0]['trials']:,} trials per value)"
             if config.sweep else "Sweep: none (the headline setting only)")
    return Table(
        "table-sweep", title,
        [PARAM_LABELS.get(name, name), "success rate", "95 % interval", "failed (mean)",
         "UAVs per level 1/…/" + str(L) + " (mean)", "QoC loss median [5 %, 95 %]",
         "coverage (mean)", "moves " + " / ".join(KINDS) + " (mean)",
         *(["recovery time mean / 95 % (s)"] if timed else [])],
        rows,
    )


def transitions_table(run: SavedRun, transits: Transits) -> Table:
    """SPEC 6 in numbers: the example's transits and the deployment from the base."""
    m, flights = transits.motion, transits.example
    config = run.config
    rows = [["speed v, minimum turn radius R, maximum climb γ",
             f"{m.speed:g} m/s, {m.turn_radius:.1f} m, {math.degrees(m.climb):g}°"]]
    # An example nobody moves in (no failure at t = 0, or none that needs a move) has no
    # transits to tell of.
    if flights.flights:
        by_level = {}
        for f in flights.flights:
            by_level[f.level] = by_level.get(f.level, 0) + 1
        slack = sum(max(f.length - f.min_length, 0.0) for f in flights.flights)
        phases = sorted(flights.phases.items())
        rows += [
            ["example: trial, level 1's phase φ0 at the failures",
             f"trial {transits.trial}, φ0 = {_degrees(flights.failure_phase)}"
             + (" (drawn by the Monte Carlo)" if config.transitions.failure_phase is None
                else "")],
            ["example: movers by destination level",
             ", ".join(f"level {lv}: {c}" for lv, c in sorted(by_level.items()))],
            ["example: phase reference ψ_l chosen",
             ", ".join(f"level {lv}: {_degrees(psi)}" for lv, psi in phases)],
            ["example: recovery time (latest arrival)", f"{flights.recovery_time:.2f} s"],
            ["example: distance flown (sum of v T)", f"{flights.distance:,.1f} m"],
            ["example: slack flown off (sum of v T - D)", f"{slack:,.1f} m"],
        ]
    b = transits.base
    rows.append(["deployment: base pose (ground level)",
                 f"({b.x:g}, {b.y:g}) m, heading {_degrees(b.heading)}"
                 + ("" if config.base is not None else ", the area's south-west corner")])
    d = transits.deployment
    if d is not None:
        last = figures.longest_flight(d)
        rows += [
            ["deployment: time to full deployment",
             f"{d.recovery_time:.2f} s (UAV {last.uav} last)"],
            ["deployment: distance flown (sum of v T)", f"{d.distance:,.1f} m"],
            ["deployment: level 1's phase reference ψ_1", _degrees(d.phases[1])],
        ]
    else:
        rows.append(["deployment: time to full deployment",
                     f"not computed: {run.model.packing.n_leaves:,} UAVs, above the report's "
                     f"limit of {_example.DEPLOYMENT_MAX_UAVS:,}"])
    note = ARRIVAL_RULE.format(samples=m.phase_grid * OVERSAMPLE)
    if d is None:
        note += (f" The deployment paths are left out of this report: planning them for "
                 f"{run.model.packing.n_leaves:,} UAVs takes minutes (the report does it up to "
                 f"{_example.DEPLOYMENT_MAX_UAVS:,}).")
    return Table("table-transitions", "Transitions (SPEC 6)", ["quantity", "value"], rows,
                 note=note)


def flights_table(transits: Transits, limit: int = FLIGHT_ROWS) -> Table:
    """The example's flights, by UAV."""
    flights = transits.example.flights
    rows = [[str(f.uav), str(f.level), f.word, f.case, f"{f.min_length:.1f}", f"{f.length:.1f}",
             f"{f.arrival:.2f}"] for f in flights[:limit]]
    note = ("D: the shortest Dubins airplane length from break-off to join-in; v T: the "
            "distance flown, the slack v T - D flown off as the transitions table says.")
    if len(flights) > limit:
        note += f" The first {limit} of {len(flights)} flights are listed."
    if not rows:
        rows = [["-", "-", "-", "-", "-", "-", "no moves"]]
    return Table("table-flights", "Flights of the example scenario",
                 ["UAV", "to level", "Dubins word", "altitude case", "D (m)", "v T (m)",
                  "arrival T (s)"], rows, note=note)


def provenance_table(run: SavedRun) -> Table:
    provenance = run.summary.get("provenance", {})
    rows = [[key, _plain(value)] for key, value in provenance.items()
            if key not in VOLATILE_PROVENANCE]
    rows.append(["report written by", f"mcres {__version__} (matplotlib {mpl.__version__})"])
    return Table(
        "table-provenance", "Provenance", ["field", "value"], rows,
        note="The fields that change from run to run without changing a result ("
             + ", ".join(VOLATILE_PROVENANCE) + ") are kept in summary.json and left out "
             "here, so that a rerun with the same seed gives an identical report.",
    )


def _plain(value) -> str:
    if isinstance(value, list):
        return ", ".join(map(str, value))
    return str(value)
