"""The run report (issue 3): ``report.html`` and ``report.pdf`` from a run folder.

The report is rebuilt from the saved files alone (``config.yaml``, ``summary.json``,
``accumulators.npz``); the packing is planned again from the config (cheap, host only) and
no Monte-Carlo trial is run. One example scenario goes through the recovery rules. With
transitions (SPEC 6, issue 5) its movers' flights are timed at the failure phase its trial
drew, and the deployment from the base is planned (up to :data:`DEPLOYMENT_MAX_UAVS` UAVs).

Both files are byte-for-byte functions of those inputs, so two runs with the same seed give
identical reports: matplotlib is told to write no dates or tool names, the SVG hash salt is
fixed, and the provenance fields that change from run to run (timings, the creation time)
stay in ``summary.json`` and out of the report. Each file is written under a temporary name
and renamed into place, so a reader never sees half a report.
"""

from __future__ import annotations

import base64
import io
import json
import math
import os
import re
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import jinja2
import matplotlib as mpl
import numpy as np
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure, FigureBase, SubFigure
from matplotlib.table import Table as MplTable
from matplotlib.transforms import Bbox

from . import __version__, figures, reference
from .config import Base, Config, parse_config
from .figures import PARAM_LABELS, FlightPaths, level_colour, setting_label
from .montecarlo import KINDS, TIME_BIN_MS, Point, Simulator, sample_failures
from .packing import build_packing
from .run import load_accumulators
from .scenario import Move, Planner, Scenario
from .stats import proportion_ci
from .transitions import OVERSAMPLE, Flights, Motion, default_base, scenario_flights, trial_phase

#: Provenance fields that differ between two runs with the same seed (when and how fast it ran,
#: whether it was resumed from a checkpoint, none of which changes a result); they are left
#: out of the report so that it is reproducible (``summary.json`` keeps them).
VOLATILE_PROVENANCE = ("created", "wall_s", "compile_s", "trials_per_s", "resumed_from_trials")

#: The paper's Table 1 (UH area, r_l-min = 80 m) and the node count it states.
PAPER_UH_X = (100, 50, 100, 200, 275, 475, 550, 650, 700, 700, 875, 875, 1075, 1075, 1250,
              1250, 1075, 1075, 875, 875, 700, 700, 650, 475, 475, 420, 330, 275, 275, 100)
PAPER_UH_Y = (1000, 500, 200, 150, 100, 100, 150, 200, 400, 100, 100, 350, 350, 100, 100,
              1000, 1000, 650, 650, 1000, 1000, 600, 1000, 1000, 350, 300, 300, 350, 1000, 1000)
PAPER_UH_R_MIN = 80.0
PAPER_INITIAL_NODES = 109

#: Trials of a setting searched for the example scenario (see :func:`example_scenario`).
EXAMPLE_TRIALS = 32
#: Above this fleet size the report leaves the deployment paths out: the arrival search from
#: the base for every UAV takes minutes for the 50,000 UAVs of configs/large.yaml.
DEPLOYMENT_MAX_UAVS = 5000
#: Flights of the example listed in its table.
FLIGHT_ROWS = 40
PNG_DPI = 120
#: matplotlib settings while the report is written: the figures' type sizes, TrueType fonts
#: in the PDF, and the salt that makes SVG ids reproducible, should a figure be saved as SVG.
RC = {
    "svg.hashsalt": "mcres-report",
    "pdf.fonttype": 42,
    **figures.STYLE,
}
_NUMERIC = re.compile(r"^[-+\d\[\]().,/ %]+$")
PDF_METADATA = {"Creator": None, "Producer": None, "CreationDate": None}
PNG_METADATA = {"Software": None}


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


@dataclass(frozen=True)
class FigureSpec:
    id: str
    title: str
    caption: str
    draw: Callable[[FigureBase | None], FigureBase]  # into a given (sub)figure, or a new one


@dataclass(frozen=True)
class SavedRun:
    """What a run folder holds, loaded: the resolved config, its estimates and totals."""

    config: Config
    planner: Planner
    summary: dict
    points: list[Point]

    @property
    def headline(self) -> dict:
        return self.summary["points"][0]

    @property
    def sweep(self) -> list[dict]:
        return self.summary["points"][1:]


@dataclass(frozen=True)
class Example:
    scenario: Scenario
    params: dict
    trial: int
    why: str


@dataclass(frozen=True)
class Transits:
    """SPEC 6 as the report shows it: the example's flights and the initial deployment."""

    motion: Motion
    trial: int  # the example's Monte-Carlo trial
    example: Flights  # the example scenario's movers, at that trial's failure phase
    example_paths: FlightPaths  # the ones drawn (at most figures.MAX_PATHS)
    base: Base
    deployment: Flights | None  # None above DEPLOYMENT_MAX_UAVS
    deployment_paths: FlightPaths | None


def load_saved_run(run_dir: Path) -> SavedRun:
    run_dir = Path(run_dir)
    config_path = run_dir / "config.yaml"
    config = parse_config(config_path.read_text(encoding="utf-8"), source=str(config_path))
    summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    points = load_accumulators(run_dir / "accumulators.npz")
    return SavedRun(config, Planner(config), summary, points)


# --- the example scenario --------------------------------------------------------------------


def example_scenario(planner: Planner) -> Example:
    """A deterministic, informative scenario: among trials 0..31 of the headline setting (the
    failures the Monte Carlo drew), the first whose recovery uses the most kinds of move.

    When none of those trials loses a UAV (k = 0, p = 0), the sweep settings are tried in
    order. The rules are applied by the plain-Python reference implementation, which the
    tests hold equal to the engine: for a few dozen scenarios it is much quicker than
    compiling the engine.
    """
    config = planner.config
    simulator = Simulator(planner)
    candidates = [(0, "headline")] + [(k, "sweep") for k in range(1, len(simulator.points))]
    chosen = None
    for index, role in candidates:
        masks = sample_failures(simulator, range(EXAMPLE_TRIALS), config.run.seed, index=index)
        outcomes = [reference.recover(planner.packing, np.nonzero(m)[0].tolist()) for m in masks]
        if not any(o.failed for o in outcomes):
            continue
        kinds = [len({m.kind for m in o.moves}) for o in outcomes]
        trial = int(np.argmax(kinds))
        chosen = (index, role, trial, outcomes[trial])
        break
    if chosen is None:
        params = simulator.points[0].model_dump()
        why = (f"trial 0 of the headline setting ({setting_label(params)}); no setting of this "
               f"run loses a UAV in its trials 0-{EXAMPLE_TRIALS - 1}")
        return Example(_as_scenario(reference.recover(planner.packing, [])), params, 0, why)
    index, role, trial, outcome = chosen
    params = simulator.points[index].model_dump()
    if role == "headline":
        why = (f"trial {trial} of the headline setting ({setting_label(params)}), the first "
               f"of its trials 0-{EXAMPLE_TRIALS - 1} whose recovery uses the most kinds of move")
    else:
        why = (f"trial {trial} of the sweep setting {setting_label(params)} (the headline "
               f"setting loses no UAV in its trials 0-{EXAMPLE_TRIALS - 1})")
    return Example(_as_scenario(outcome), params, trial, why)


def _as_scenario(outcome) -> Scenario:
    moves = [Move(m.uav, m.kind, m.from_level, tuple(m.from_cell), m.to_level, tuple(m.to_cell))
             for m in outcome.moves]
    return Scenario(
        failed=list(outcome.failed),
        level=list(outcome.level),
        cell=[None if c is None else tuple(c) for c in outcome.cell],
        moves=moves,
        success=bool(outcome.success),
        coverage=float(outcome.coverage),
        qoc=float(outcome.qoc),
        uncovered=list(outcome.uncovered),
        levels=dict(outcome.levels),
    )


# --- transitions (SPEC 6) --------------------------------------------------------------------

#: How arrival is chosen and slack absorbed, in the words of :mod:`mcres.transitions`.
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


def transits(run: SavedRun, example: Example) -> Transits | None:
    """The example's flights (at the failure phase its Monte-Carlo trial drew) and the
    deployment from the base; None when the run has no transitions (disabled, or one level)."""
    planner = run.planner
    if not (planner.timed and "recovery_time" in run.headline):
        return None
    motion = planner.motion
    phase = trial_phase(motion, run.config.run.seed, example.trial)
    s = example.scenario
    flights = scenario_flights(motion, planner.packing, s.level, s.cell, phase)
    drawn = [flights.flights[i] for i in figures.subset(len(flights.flights))]
    base = default_base(run.config)
    deployment = paths = None
    if planner.packing.n_leaves <= DEPLOYMENT_MAX_UAVS:
        deployment = planner.deployment()
        paths = figures.flight_paths(
            motion, [deployment.flights[i] for i in figures.subset(len(deployment.flights))])
    return Transits(motion, example.trial, flights, figures.flight_paths(motion, drawn), base,
                    deployment, paths)


def _degrees(radians: float) -> str:
    return f"{radians:.4f} rad ({math.degrees(radians) % 360:.1f}°)"


def _drawn_note(drawn: int, total: int, what: str) -> str:
    if drawn >= total:
        return ""
    return (f" For legibility {drawn} of the {total} {what} are drawn, evenly spaced by UAV "
            f"id (a deterministic subset).")


# --- number formatting -----------------------------------------------------------------------


def _f(value: float, digits: int = 4) -> str:
    return f"{value:.{digits}f}"


def _interval(lo: float, hi: float, digits: int = 4) -> str:
    return f"[{lo:.{digits}f}, {hi:.{digits}f}]"


def _mean_interval(total: float, squares: float, n: int, digits: int = 4) -> str:
    """95 % normal interval of a mean from the running sum and sum of squares."""
    mean = total / n
    var = max(squares / n - mean**2, 0.0) * n / max(n - 1, 1)
    half = 1.959964 * math.sqrt(var / n)
    return _interval(mean - half, mean + half, digits)


def _swept_name(config: Config) -> str:
    if config.sweep is not None:
        return config.sweep.param.split(".", 1)[1]
    return figures.MAIN_PARAM[config.failures.model]


# --- tables ----------------------------------------------------------------------------------


def parameter_table(run: SavedRun) -> Table:
    config, packing = run.config, run.planner.packing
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
    if run.planner.packing.levels < 2:
        return "off: one level, no UAV moves"
    phase = "random per trial" if t.failure_phase is None else f"{t.failure_phase:.4f} rad"
    return f"on: φ0 {phase}, {t.phase_grid} phases per turn"


def _value_list(values: list[float], limit: int = 12) -> str:
    text = [f"{v:g}" for v in values]
    if len(text) > limit:
        text = text[: limit - 2] + ["…", text[-1]]
    return ", ".join(text)


def level_table(run: SavedRun) -> Table:
    packing, v = run.planner.packing, run.config.vehicle
    counts = packing.counts()
    tan_fov = math.tan(math.radians(v.fov_deg))
    rows = []
    for level in range(1, packing.levels + 1):
        scale = 2 ** (level - 1)
        h = scale * v.base_altitude
        rows.append([str(level), str(counts[level]), f"{packing.side(level):g}",
                     f"{scale * v.min_loiter_radius:g}", f"{h:g}", f"{h * tan_fov:.1f}",
                     f"{2.0 ** (1 - level):g}"])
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
    n = run.planner.packing.n_leaves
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
    by_level = {}
    for f in flights.flights:
        by_level[f.level] = by_level.get(f.level, 0) + 1
    slack = sum(max(f.length - f.min_length, 0.0) for f in flights.flights)
    rows = [
        ["speed v, minimum turn radius R, maximum climb γ",
         f"{m.speed:g} m/s, {m.turn_radius:.1f} m, {math.degrees(m.climb):g}°"],
        ["example: trial, level 1's phase φ0 at the failures",
         f"trial {transits.trial}, φ0 = {_degrees(flights.failure_phase)}"
         + (" (drawn by the Monte Carlo)" if config.transitions.failure_phase is None else "")],
        ["example: movers by destination level",
         ", ".join(f"level {lv}: {c}" for lv, c in sorted(by_level.items())) or "none"],
        ["example: phase reference ψ_l chosen",
         ", ".join(f"level {lv}: {_degrees(psi)}" for lv, psi in sorted(flights.phases.items()))
         or "-"],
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
                     f"not computed: {run.planner.packing.n_leaves:,} UAVs, above the report's "
                     f"limit of {DEPLOYMENT_MAX_UAVS:,}"])
    note = ARRIVAL_RULE.format(samples=m.phase_grid * OVERSAMPLE)
    if d is None:
        note += (f" The deployment paths are left out of this report: planning them for "
                 f"{run.planner.packing.n_leaves:,} UAVs takes minutes (the report does it up to "
                 f"{DEPLOYMENT_MAX_UAVS:,}).")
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


# --- figures ---------------------------------------------------------------------------------


def figure_specs(run: SavedRun, example: Example,
                 transits: Transits | None = None) -> list[FigureSpec]:
    packing, vehicle = run.planner.packing, run.config.vehicle
    headline = run.headline
    label = setting_label(headline["params"])
    name = _swept_name(run.config)
    sweep_points = run.sweep or [headline]
    param = run.config.sweep.param if run.config.sweep else f"failures.{name}"
    n = packing.n_leaves
    timed_curves = run.config.sweep is not None and all("recovery_time" in p for p in sweep_points)
    specs = [
        FigureSpec(
            "fig-deployment", "Deployment map",
            f"The area (black outline) packed with squares of every level, each level in its "
            f"own colour, and the {n} level-1 loiter circles of radius r_min = "
            f"{vehicle.min_loiter_radius:g} m, one UAV per deployed leaf (the paper's Fig. 4a).",
            lambda fig: figures.deployment_map(packing, vehicle, fig=fig)),
        FigureSpec(
            "fig-scenario", "Example scenario",
            f"One failure scenario through the recovery rules, {example.why}: (a) the initial "
            f"fleet, (b) the failed UAVs, (c) the promoted and lent UAVs with their new loiter "
            f"circles (arrows from where each UAV was), (d) the final layout by level (the "
            f"paper's Fig. 4a-d).",
            lambda fig: figures.scenario_panels(packing, vehicle, example.scenario, fig=fig)),
        FigureSpec(
            "fig-resilience", "Resilience curves",
            f"Against {PARAM_LABELS.get(name, name)}: the share of trials in which the rules "
            f"restore full coverage, with its 95 % Wilson interval band; the mean number of "
            f"UAVs at each level (stacked, failed UAVs on top); the QoC loss, median with the "
            f"band holding 5-95 % of trials" + (
                "; the recovery time (latest arrival, SPEC 6), its mean and the time 95 % of "
                "trials stay within." if timed_curves else ".") + (
                "" if run.config.sweep else " This run has no sweep, so the one setting is "
                "drawn as points with interval bars."),
            lambda fig: figures.resilience_curves(sweep_points, param, n, headline=headline,
                                                  fig=fig)),
        FigureSpec(
            "fig-levels", "Altitude levels at the headline",
            f"At the headline setting ({label}): the share of trials by the highest level "
            f"any UAV had to use, and the mean number of UAVs per level (bars: one standard "
            f"deviation over trials).",
            lambda fig: figures.level_distribution(run.points[0], fig=fig)),
        FigureSpec(
            "fig-qoc", "Quality-of-coverage loss",
            f"At the headline setting ({label}): the distribution of the QoC loss over trials "
            f"(median and 5 % / 95 % marked) and, where some trial leaves part of the area "
            f"uncovered, the distribution of the covered fraction; otherwise the cumulative "
            f"distribution of the QoC loss.",
            lambda fig: figures.qoc_distribution(run.points[0], fig=fig)),
        FigureSpec(
            "fig-criticality", "Criticality map",
            f"At the headline setting ({label}): per leaf, the share of trials that left it "
            f"uncovered and the share that served it only from level 2 or above (its own UAV "
            f"failed or moved up), drawn over the area.",
            lambda fig: figures.criticality_map(packing, run.points[0], fig=fig)),
        FigureSpec(
            "fig-convergence", "Convergence",
            f"At the headline setting ({label}): the running success estimate after each "
            f"chunk of trials with its 95 % Wilson interval (log trial axis); the shaded "
            f"envelope is the interval the final rate would have at each number of trials.",
            lambda fig: figures.convergence(run.points[0], fig=fig)),
    ]
    if transits is not None:
        _add_transit_specs(specs, run, transits)
    return specs


def _add_transit_specs(specs: list[FigureSpec], run: SavedRun, transits: Transits) -> None:
    """The SPEC 6 figures, each after the figure it belongs with."""
    packing, m = run.planner.packing, transits.motion
    label = setting_label(run.headline["params"])
    flights, paths = transits.example, transits.example_paths
    later = []
    if transits.deployment is not None:
        d, b = transits.deployment, transits.base
        last = figures.longest_flight(d)
        later.append(("fig-deployment", FigureSpec(
            "fig-deployment-paths", "Deployment from the base",
            f"The initial deployment (SPEC 6): every UAV takes off from the base at ({b.x:g}, "
            f"{b.y:g}) m, heading {math.degrees(b.heading) % 360:.0f}°, at ground level, and "
            f"flies one Dubins airplane path to its leaf's level-1 circle at h_1 = "
            f"{m.altitude[0]:g} m, joining level 1 in phase. Ground tracks are coloured by "
            f"arrival time; the last to arrive (UAV {last.uav}) is outlined. The fleet is fully "
            f"deployed after {d.recovery_time:.2f} s, having flown {d.distance / 1000:,.1f} km "
            f"in all." + _drawn_note(len(transits.deployment_paths.flights), len(d.flights),
                                     "paths"),
            lambda fig: figures.deployment_paths(packing, m, d, b, paths=transits.deployment_paths,
                                                 fig=fig))))
    if flights.flights:
        detail = figures.longest_flight(flights)
        psi = flights.phases[detail.level]
        drawn = figures.flight_paths(m, [detail])
        turns = int(drawn.helix_turns[0])
        pieces = ([f"{turns} helix turn{'s' if turns != 1 else ''} (H)"] if turns else []) + (
            ["an extra arc (E)"] if drawn.pieces[0, [1, 5]].sum() > 0 else [])
        later.append(("fig-scenario", FigureSpec(
            "fig-transitions", "Transitions between levels",
            f"The example scenario's transitions (the paper's Fig. 5), with level 1 at phase "
            f"φ0 = {math.degrees(flights.failure_phase) % 360:.1f}° at the failures (the phase "
            f"the Monte Carlo drew for trial {transits.trial}): each mover's shortest Dubins "
            f"airplane path from its break-off pose on its level-1 circle (at h_1) to its "
            f"join-in pose on its destination circle (dashed, at that level's altitude), "
            f"coloured by destination level. The last arrives after "
            f"{flights.recovery_time:.2f} s, the recovery time of this scenario; together the "
            f"movers fly {flights.distance:,.0f} m."
            + _drawn_note(len(paths.flights), len(flights.flights), "movers"),
            lambda fig: figures.transition_paths(packing, m, flights, paths=paths, fig=fig))))
        later.append(("fig-transitions", FigureSpec(
            "fig-transition-detail", "One transition, piece by piece",
            f"The example's last mover to arrive, UAV {detail.uav}, to level {detail.level} "
            f"(the paper's Fig. 2). Left, in plan view: break-off (square) and join-in (star) "
            f"with their headings; the pieces in flight order, their boundaries ticked: "
            + "".join(f"{p}, " for p in pieces) + f"the segments of the 2-D Dubins word "
            f"{detail.word} (1-3; L a left turn, S straight, R a right turn); the destination "
            f"circle (dashed) and the slot the UAV joins, at the level's phase reference "
            f"ψ = {math.degrees(psi) % 360:.1f}° at t = 0 (open circle) and moving with the "
            f"level (shaded) until the UAV meets it at T = {detail.arrival:.2f} s. Right: the "
            f"altitude against horizontal distance, flown at one flight-path angle "
            f"({detail.case}-altitude case). The drawn path is the shortest, of length D; the "
            f"slack v T - D ({max(detail.length - detail.min_length, 0.0):.1f} m here) is "
            f"flown off as the transitions table explains.",
            lambda fig: figures.transition_detail(m, flights, uav=detail.uav, fig=fig))))
    later.append(("fig-qoc", FigureSpec(
        "fig-recovery-time", "Recovery time",
        f"At the headline setting ({label}): the recovery time of each trial, the latest arrival "
        f"of its movers on their destination circles (SPEC 6), binned by {TIME_BIN_MS} ms and "
        f"grouped for display, with the median, the time 95 % of trials stay within and the "
        f"mean marked (the headline table's values); right, its cumulative distribution.",
        lambda fig: figures.recovery_time_distribution(run.points[0], fig=fig))))
    for after, spec in later:
        k = next(i for i, s in enumerate(specs) if s.id == after)
        specs.insert(k + 1, spec)


def _freeze_layout(fig: Figure) -> Figure:
    """Lay the figure out once, round every axes and subfigure position to 1e-6 of the
    figure, and switch the layout engine off.

    Constrained layout solves for the positions with kiwisolver, whose last bits vary from
    call to call (its internal order follows memory addresses); the PDF writes coordinates
    to 1e-10 pt, so that noise would leak into the bytes (a '-0' for a '0'). Rounded, the
    positions are a function of the figure alone.
    """
    fig.get_layout_engine().execute(fig)  # the layout pass of a draw, without the drawing
    fig.set_layout_engine("none")

    def snap(part) -> None:
        for ax in part.axes:
            ax.set_position(np.round(ax.get_position().bounds, 6))
        for sub in part.subfigs:
            sub.bbox_relative.set_points(np.round(sub.bbox_relative.get_points(), 6))
            snap(sub)

    snap(fig)
    return fig


def _png_data_uri(page: Figure, body: SubFigure) -> str:
    """The figure part of a figure page as a PNG (the HTML gives the heading and caption)."""
    buffer = io.BytesIO()
    # In inches, with a margin so that text touching the subfigure's edge is not cut.
    box = body.bbox.transformed(page.dpi_scale_trans.inverted())
    box = Bbox.from_extents(box.x0, box.y0 - 0.06, box.x1, box.y1 + 0.06)
    page.savefig(buffer, format="png", dpi=PNG_DPI, metadata=PNG_METADATA, bbox_inches=box)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def _figure_page(spec: FigureSpec, number: int) -> tuple[Figure, SubFigure]:
    """The figure's PDF page, laid out and frozen: its heading above it and its caption
    below, the figure drawn into a subfigure between them so that its own legends and titles
    keep their places. Returns the page and that subfigure."""
    # The figure functions choose their sizes; building one (without drawing) tells it.
    width, height = spec.draw(None).get_size_inches()
    lines = textwrap.wrap(spec.caption, width=int(width * 15))
    head, foot = 0.45, 0.22 + 0.16 * len(lines)
    page = Figure(figsize=(width, head + height + foot), layout="constrained")
    top, body, bottom = page.subfigures(3, 1, height_ratios=[head, height, foot])
    top.text(0.025, 0.45, f"Figure {number}. {spec.title}", fontsize=11, fontweight="bold",
             va="center")
    spec.draw(body)
    bottom.text(0.025, 1 - 0.12 / foot, "\n".join(lines), va="top", fontsize=8.5,
                color="0.15", linespacing=1.35)
    return _freeze_layout(page), body


# --- PDF pages of text and tables ------------------------------------------------------------

PAGE = (8.27, 11.69)  # A4 portrait, inches
MARGIN = 0.6
ROW_H = 0.215
LINE_H = 0.165


class _TextPages:
    """Flows headings, paragraphs and tables down A4 pages, splitting long tables."""

    def __init__(self, pdf: PdfPages):
        self.pdf = pdf
        self.fig = None
        self.y = 0.0  # inches from the top of the page

    def _new_page(self) -> None:
        self.flush()
        self.fig = Figure(figsize=PAGE)
        self.y = MARGIN

    def flush(self) -> None:
        if self.fig is not None:
            self.pdf.savefig(self.fig)
            self.fig = None

    def _room(self, needed: float) -> None:
        if self.fig is None or self.y + needed > PAGE[1] - MARGIN:
            self._new_page()

    def _text(self, text: str, size: float, **kw) -> None:
        self.fig.text(MARGIN / PAGE[0], 1 - self.y / PAGE[1], text, va="top", ha="left",
                      fontsize=size, **kw)

    def heading(self, text: str, size: float = 12) -> None:
        self._room(0.5 + 3 * ROW_H)  # keep a heading with what follows it
        self._text(text, size, fontweight="bold")
        self.y += size / 72 * 1.7

    def paragraph(self, text: str, size: float = 8.5) -> None:
        lines = textwrap.wrap(text, width=int((PAGE[0] - 2 * MARGIN) * 72 / (size * 0.52)))
        self._room(len(lines) * LINE_H + 0.1)
        self._text("\n".join(lines), size, color="0.15", linespacing=1.4)
        self.y += len(lines) * LINE_H * size / 8.5 + 0.12

    def table(self, table: Table) -> None:
        self.heading(table.title, size=10)
        # Columns as wide as their widest cell; headers wrap onto lines of that width.
        body = [max([len(r[c]) for r in table.rows] + [6]) for c in range(len(table.header))]
        header = [textwrap.wrap(h, width=max(w, 12), break_long_words=False)
                  for h, w in zip(table.header, body)]
        # Bold header text runs about a tenth wider than the body's.
        widths = [max([w] + [1.1 * len(line) for line in lines]) + 2
                  for w, lines in zip(body, header)]
        header_lines = max(len(lines) for lines in header)
        header = ["\n".join(lines) for lines in header]
        usable = PAGE[0] - 2 * MARGIN
        size = min(8.0, usable * 72 / (sum(widths) * 0.55))
        rows = list(table.rows)
        first = True
        while rows or first:
            room = int((PAGE[1] - MARGIN - self.y) / ROW_H) - header_lines
            if room < 3:
                self._new_page()
                continue
            part, rows = rows[:room], rows[room:]
            self._draw_table(header, header_lines, part, widths, size, table.numeric)
            first = False
            if rows:
                self._new_page()
                self._text(f"{table.title} (continued)", 10, fontweight="bold")
                self.y += 0.3
        if table.note:
            self.paragraph(table.note)
        self.y += 0.15

    def _draw_table(self, header, header_lines, rows, widths, size, numeric) -> None:
        header_h = 0.35 + 0.65 * header_lines  # in body rows
        height = (len(rows) + header_h) * ROW_H
        usable = PAGE[0] - 2 * MARGIN
        ax = self.fig.add_axes([MARGIN / PAGE[0], 1 - (self.y + height) / PAGE[1],
                                usable / PAGE[0], height / PAGE[1]])
        ax.axis("off")
        grid = MplTable(ax, bbox=[0, 0, 1, 1])  # cell sizes are relative within the bbox
        total = sum(widths)
        for r, row in enumerate([header, *rows]):
            for c, text in enumerate(row):
                cell = grid.add_cell(r, c, width=widths[c] / total,
                                     height=header_h if r == 0 else 1,
                                     text=text, loc="right" if numeric[c] else "left",
                                     edgecolor="0.8", facecolor="#E8EDF3" if r == 0 else "white")
                cell.set_linewidth(0.5)
                # PAD is a fraction of the cell's width; keep the padding 0.05 inch in every column.
                cell.PAD = 0.05 / (usable * widths[c] / total)
                if r == 0:
                    cell.get_text().set_fontweight("bold")
        grid.auto_set_font_size(False)
        grid.set_fontsize(size)
        ax.add_table(grid)
        self.y += height + 0.08


# --- the report ------------------------------------------------------------------------------


def verdict(run: SavedRun, transits: Transits | None = None) -> str:
    """The headline result in a sentence, and with transitions one on the time it takes."""
    h = run.headline
    lo, hi = h["success"]["ci"]
    q = h["qoc"]
    n = run.planner.packing.n_leaves
    exact = run.config.failures.model in ("k_of_n", "fraction")
    lost = (f"{h['failed_mean']:.0f} of {n} UAVs failed" if exact
            else f"{h['failed_mean']:.1f} of {n} UAVs failed on average")
    return (f"At the headline setting ({setting_label(h['params'])}: {lost}), the recovery "
            f"rules restored "
            f"full coverage in {100 * h['success']['rate']:.2f} % of {h['trials']:,} trials "
            f"(95 % interval {100 * lo:.2f}–{100 * hi:.2f} %); the median QoC loss was "
            f"{1 - q['p50']:.4f} (5–95 % of trials: {1 - q['p95']:.4f}–{1 - q['p05']:.4f})."
            + _time_verdict(run, transits))


def _time_verdict(run: SavedRun, transits: Transits | None) -> str:
    if transits is None:
        return ""
    t = run.headline["recovery_time"]
    text = (f" Recovery (the latest mover's arrival in phase) took {t['p50']:.2f} s at the "
            f"median and at most {t['p95']:.2f} s in 95 % of trials")
    if transits.deployment is None:
        return text + "."
    return text + (f"; deploying the fleet from the base takes "
                   f"{transits.deployment.recovery_time:.1f} s.")


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(temporary)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def _template() -> jinja2.Template:
    text = resources.files("mcres").joinpath("templates/report.html.j2").read_text("utf-8")
    env = jinja2.Environment(autoescape=True, trim_blocks=True, lstrip_blocks=True,
                             undefined=jinja2.StrictUndefined)
    return env.from_string(text)


def write_report(run_dir: Path) -> list[Path]:
    """Write ``report.html`` and ``report.pdf`` into ``run_dir`` from its saved files; returns
    their paths. Same files in, same bytes out."""
    run_dir = Path(run_dir)
    run = load_saved_run(run_dir)
    example = example_scenario(run.planner)
    transit = transits(run, example)
    front = [parameter_table(run), level_table(run), packing_table(run)]
    headline = headline_table(run)
    back = [scenario_table(example)]
    if transit is not None:
        back += [transitions_table(run, transit), flights_table(transit)]
    back += [sweep_table(run), provenance_table(run)]
    specs = figure_specs(run, example, transit)
    summary = verdict(run, transit)
    title = f"mcres resilience report: {run.config.name}"
    html_path, pdf_path = run_dir / "report.html", run_dir / "report.pdf"
    rendered: list[dict] = []

    def write_pdf(path: Path) -> None:
        with mpl.rc_context(RC), PdfPages(path, metadata=PDF_METADATA) as pdf:
            pages = _TextPages(pdf)
            pages.heading(title, size=15)
            pages.paragraph(summary, size=9.5)
            for table in front + [headline]:
                pages.table(table)
            pages.flush()
            for number, spec in enumerate(specs, start=1):
                page, body = _figure_page(spec, number)
                rendered.append({"id": spec.id, "number": number, "title": spec.title,
                                 "caption": spec.caption, "src": _png_data_uri(page, body)})
                pdf.savefig(page)
            for table in back:
                pages.table(table)
            pages.flush()

    def write_html(path: Path) -> None:
        html = _template().render(
            title=title, version=__version__, verdict=summary, front=front,
            headline=headline, back=back,
            figures=rendered, levels=[(lv, level_colour(lv)) for lv in
                                      range(1, run.config.packing.levels + 1)],
        )
        path.write_text(html, encoding="utf-8")

    _atomic_write(pdf_path, write_pdf)
    _atomic_write(html_path, write_html)
    return [html_path, pdf_path]
