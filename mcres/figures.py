"""The report's figures, one function per figure, each returning a matplotlib Figure.

Every function takes objects of the Python API (a :class:`~mcres.packing.Packing`, the
config's :class:`~mcres.config.Vehicle`, a :class:`~mcres.scenario.Scenario`, Monte-Carlo
:class:`~mcres.montecarlo.Point` objects or their ``summary.json`` dicts), never file paths,
so a notebook draws them from a fresh ``simulate`` exactly as the report draws them from a
saved run::

    result = mcres.simulate(config, trials=2000)
    fig = figures.resilience_curves(result.summary()["points"][1:], "failures.k",
                                    result.planner.packing.n_leaves)

Figures are bare :class:`matplotlib.figure.Figure` objects (no pyplot): drawing neither
needs nor changes a global backend or figure registry, and nothing has to be closed.
Lengths are metres. Each level keeps one colour (:data:`LEVEL_COLOURS`) in every figure.
"""

from __future__ import annotations

import functools
import math

import matplotlib as mpl
import numpy as np
from matplotlib.collections import EllipseCollection, PolyCollection
from matplotlib.figure import Figure, FigureBase
from matplotlib.lines import Line2D
from matplotlib.patches import FancyArrowPatch, Patch
from matplotlib.patches import Polygon as PolygonPatch
from scipy import stats as _stats

from .config import Vehicle
from .montecarlo import HIST_BINS, KINDS, Point
from .packing import Packing
from .scenario import Scenario
from .stats import hist_quantile

#: One colour per altitude level (index l-1): the Okabe-Ito palette, which stays distinct
#: for colour-blind readers; black is left out because failed UAVs are drawn dark.
LEVEL_COLOURS = ("#0072B2", "#E69F00", "#009E73", "#D55E00",
                 "#CC79A7", "#56B4E9", "#F0E442", "#999933")
FAILED_COLOUR = "#303030"
ACTIVE_FILL = "#D9D9D9"
AREA_FILL = "#F3F3F3"
BAND_ALPHA = 0.25
#: Line style of each kind of move, so kinds read apart while colour stays the level's.
KIND_STYLES = {"promote": "-", "lend": "--", "lender-promote": ":"}

#: Axis labels of the swept failure parameters (SPEC 4).
PARAM_LABELS = {
    "k": "failed UAVs k",
    "f": "failed share of the fleet f",
    "p": "failure probability per UAV p",
    "count": "cluster centres (count)",
    "radius": "cluster radius (m)",
    "p_inside": "failure probability inside a cluster",
}
#: The parameter that sets the size of the loss, per failure model (for a run without sweep).
MAIN_PARAM = {"k_of_n": "k", "fraction": "f", "iid": "p", "cluster": "count"}


#: Type sizes of every figure, applied while it is built, so that a figure drawn from the API
#: looks like the report's.
STYLE = {
    "font.family": "DejaVu Sans",
    "font.size": 9,
    "axes.titlesize": 9.5,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "figure.titlesize": 10,
}


def _styled(draw):
    """Build the figure under :data:`STYLE` (fonts are fixed when artists are created)."""

    @functools.wraps(draw)
    def wrapper(*args, **kwargs):
        with mpl.rc_context(STYLE):
            return draw(*args, **kwargs)

    return wrapper


def level_colour(level: int) -> str:
    """The colour of altitude level ``level`` (1-based) in every figure."""
    return LEVEL_COLOURS[(level - 1) % len(LEVEL_COLOURS)]


def setting_label(params: dict) -> str:
    """A failure setting as a reader writes it: ``k = 19``, ``p = 0.1``."""
    parts = []
    for name, value in params.items():
        if name == "model":
            continue
        unit = " m" if name == "radius" else ""
        parts.append(f"{name} = {value:g}{unit}")
    return ", ".join(parts)


# --- shared drawing helpers ------------------------------------------------------------------


def _figure(width: float, height: float, fig: FigureBase | None) -> FigureBase:
    """A new figure of the given size (inches), or ``fig`` when the caller gives one (the
    report draws each figure into a subfigure of a PDF page, under its heading)."""
    if fig is not None:
        return fig
    # Constrained layout keeps titles, colour bars and outside legends from overlapping.
    return Figure(figsize=(width, height), layout="constrained")


def _draw_area(ax, area, outline_zorder: float = 6) -> list:
    """Fill the area (holes blank and hatched) and outline it above everything else."""
    ax.add_patch(PolygonPatch(np.asarray(area.exterior.coords), facecolor=AREA_FILL,
                              edgecolor="none", zorder=0))
    ax.add_patch(PolygonPatch(np.asarray(area.exterior.coords), facecolor="none",
                              edgecolor="black", lw=1.3, zorder=outline_zorder))
    handles = [Patch(facecolor=AREA_FILL, edgecolor="black", label="area")]
    for ring in area.interiors:
        ax.add_patch(PolygonPatch(np.asarray(ring.coords), facecolor="white", edgecolor="0.35",
                                  hatch="...", lw=1.0, zorder=outline_zorder))
    if area.interiors:
        handles.append(Patch(facecolor="white", edgecolor="0.35", hatch="...",
                             label="no-deployment hole"))
    return handles


def _square_corners(lower_left: np.ndarray, side: float) -> np.ndarray:
    x, y = lower_left[:, 0], lower_left[:, 1]
    return np.stack([np.stack([x, y], 1), np.stack([x + side, y], 1),
                     np.stack([x + side, y + side], 1), np.stack([x, y + side], 1)], axis=1)


def _cell_corners(packing: Packing, level: int, cells: np.ndarray) -> np.ndarray:
    side = packing.side(level)
    return _square_corners(packing.origin + np.asarray(cells, float).reshape(-1, 2) * side, side)


def _cell_centre(packing: Packing, level: int, cell) -> np.ndarray:
    return packing.origin + (np.asarray(cell, float) + 0.5) * packing.side(level)


def _add_squares(ax, corners: np.ndarray, **style) -> None:
    if len(corners):
        ax.add_collection(PolyCollection(corners, **style), autolim=False)


def _add_circles(ax, centres: np.ndarray, radius: float, **style) -> None:
    # One collection of offsets: hundreds of circles draw as fast as one.
    if len(centres):
        size = np.full(len(centres), 2.0 * radius)
        ax.add_collection(EllipseCollection(size, size, np.zeros(len(centres)), units="xy",
                                            offsets=np.asarray(centres, float),
                                            offset_transform=ax.transData, facecolor="none",
                                            **style), autolim=False)


def _frame_map(ax, packing: Packing, circles: list[tuple[np.ndarray, float]] = ()) -> None:
    """Equal-aspect map axes showing the area, the deployed leaves and the given circles
    (pairs of centres and a radius), with a small margin."""
    lo = packing.origin + packing.cells[0].min(axis=0) * packing.leaf_side
    hi = packing.origin + (packing.cells[0].max(axis=0) + 1) * packing.leaf_side
    minx, miny, maxx, maxy = packing.area.bounds
    lo, hi = np.minimum(lo, (minx, miny)), np.maximum(hi, (maxx, maxy))
    for centres, radius in circles:
        if len(centres):
            lo = np.minimum(lo, centres.min(axis=0) - radius)
            hi = np.maximum(hi, centres.max(axis=0) + radius)
    pad = 0.02 * (hi - lo).max()
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _wilson(rate: np.ndarray, trials: np.ndarray, confidence: float = 0.95):
    """Wilson interval in closed form (vectorised; agrees with stats.proportion_ci)."""
    z = _stats.norm.ppf(0.5 + confidence / 2)
    n = np.asarray(trials, float)
    centre = (rate + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z / (1 + z**2 / n) * np.sqrt(rate * (1 - rate) / n + z**2 / (4 * n**2))
    return np.clip(centre - half, 0, 1), np.clip(centre + half, 0, 1)


# --- 1. deployment map -----------------------------------------------------------------------


@_styled
def deployment_map(packing: Packing, vehicle: Vehicle, fig: FigureBase | None = None) -> FigureBase:
    """The area, the packing squares of every level and the level-1 loiter circles (Fig. 4a).

    ``fig``, here and in every figure function: draw into this figure or subfigure instead
    of a new one."""
    fig = _figure(7.5, 6.6, fig)
    ax = fig.subplots()
    handles = _draw_area(ax, packing.area)
    r_min = vehicle.min_loiter_radius
    counts = packing.counts()
    # Lower levels first and thinner, so every coarser square stays visible on top.
    for level in range(1, packing.levels + 1):
        width = 0.5 + 0.55 * (level - 1)
        _add_squares(ax, _cell_corners(packing, level, packing.cells[level - 1]),
                     facecolor="none", edgecolor=level_colour(level), lw=width, zorder=1 + level)
        handles.append(Line2D([], [], color=level_colour(level), lw=width + 0.6,
                              label=f"level {level}: {counts[level]} squares, "
                                    f"side {packing.side(level):g} m"))
    centres = packing.centers(1)
    _add_circles(ax, centres, r_min, edgecolor=level_colour(1), lw=0.7, alpha=0.75,
                 zorder=2 + packing.levels)
    ax.plot(centres[:, 0], centres[:, 1], ".", ms=2.0, color=level_colour(1),
            zorder=2 + packing.levels)
    handles.append(Line2D([], [], color=level_colour(1), lw=0.8, marker="o", ms=6,
                          markerfacecolor="none",
                          label=f"level-1 loiter circles: {packing.n_leaves} UAVs, "
                                f"r = {r_min:g} m"))
    _frame_map(ax, packing, [(centres, r_min)])
    coarse = [f"{counts[lv]} level-{lv}" for lv in range(2, packing.levels + 1)]
    ax.set_title(f"{packing.n_leaves} UAVs" + (
        f" under {', '.join(coarse[:-1])}{' and ' if len(coarse) > 1 else ''}{coarse[-1]} squares"
        if coarse else ", one level"))
    fig.legend(handles=handles, loc="outside lower center", ncols=2, frameon=False, fontsize=8)
    return fig


# --- 2. example scenario ---------------------------------------------------------------------


@_styled
def scenario_panels(packing: Packing, vehicle: Vehicle, scenario: Scenario,
                    fig: FigureBase | None = None) -> FigureBase:
    """One failure scenario in four panels (Fig. 4a-d): the initial fleet, the failed UAVs,
    the moves with their new loiter circles, and the final layout by level."""
    fig = _figure(10.0, 9.6, fig)
    axes = fig.subplots(2, 2, sharex=True, sharey=True)
    (a, b), (c, d) = axes
    r_min = vehicle.min_loiter_radius
    n, L = packing.n_leaves, packing.levels
    leaves = packing.cells[0]
    leaf_corners = _cell_corners(packing, 1, leaves)
    failed = np.zeros(n, bool)
    failed[scenario.failed] = True
    # Every panel frames all circles of the scenario, so the four maps line up.
    reach = [(packing.centers(1), r_min)]
    for u, level in enumerate(scenario.level):
        if level > 1:
            reach.append((_cell_centre(packing, level, scenario.cell[u])[None],
                          r_min * 2 ** (level - 1)))
    for ax in axes.flat:
        _draw_area(ax, packing.area)
        _frame_map(ax, packing, reach)
        ax.label_outer()

    # (a) everyone at level 1 over its leaf.
    _add_squares(a, leaf_corners, facecolor="none", edgecolor="0.55", lw=0.4,
                 linestyle=(0, (3, 2)), zorder=1)
    _add_circles(a, packing.centers(1), r_min, edgecolor=level_colour(1), lw=0.7, zorder=3)
    a.set_title(f"(a) initial fleet: {n} UAVs at level 1")

    # (b) and (c) share the failure picture: survivors grey, failed dark.
    def failure_picture(ax, alpha):
        _add_squares(ax, leaf_corners[~failed], facecolor=ACTIVE_FILL, edgecolor="white",
                     lw=0.5, alpha=alpha, zorder=1)
        _add_squares(ax, leaf_corners[failed], facecolor=FAILED_COLOUR, edgecolor="white",
                     lw=0.5, alpha=alpha, zorder=2)

    failure_picture(b, 1.0)
    b.set_title(f"(b) {len(scenario.failed)} UAV{'s' if len(scenario.failed) != 1 else ''} fail"
                if scenario.failed else "(b) no UAV fails in this scenario")

    failure_picture(c, 0.55)
    final = {}
    for move in scenario.moves:
        start = _cell_centre(packing, move.from_level, move.from_cell)
        end = _cell_centre(packing, move.to_level, move.to_cell)
        c.add_patch(FancyArrowPatch(start, end, arrowstyle="-|>", mutation_scale=7, lw=0.9,
                                    color="0.15", linestyle=KIND_STYLES[move.kind],
                                    shrinkA=0, shrinkB=2, zorder=5))
        final[move.uav] = move
    for move in final.values():
        level = move.to_level
        colour = level_colour(level)
        _add_squares(c, _cell_corners(packing, level, [move.to_cell]), facecolor=colour,
                     alpha=0.18, edgecolor=colour, lw=1.0, zorder=3)
        _add_circles(c, _cell_centre(packing, level, move.to_cell)[None], r_min * 2 ** (level - 1),
                     edgecolor=colour, lw=1.6, linestyle=KIND_STYLES[move.kind], zorder=4)
    tally = {kind: sum(m.kind == kind for m in scenario.moves) for kind in KINDS}
    c.set_title("(c) moves: " + ", ".join(
        f"{tally[k]} {label}" for k, label in
        [("promote", "promoted"), ("lend", "lent"), ("lender-promote", "lender promoted")])
        if scenario.moves else "(c) no UAV has to move")

    # (d) the final layout: every active UAV's cell and circle in its level's colour.
    active = [u for u in range(n) if scenario.level[u]]
    for level in range(L, 0, -1):  # coarse cells underneath, so level 1 reads on top
        ids = [u for u in active if scenario.level[u] == level]
        if not ids:
            continue
        colour = level_colour(level)
        cells = np.array([scenario.cell[u] for u in ids])
        _add_squares(d, _cell_corners(packing, level, cells), facecolor=colour,
                     alpha=0.10 if level == 1 else 0.22, edgecolor=colour,
                     lw=0.4 if level == 1 else 1.0, zorder=1 + 0.1 * (L - level))
        centres = packing.origin + (cells + 0.5) * packing.side(level)
        _add_circles(d, centres, r_min * 2 ** (level - 1), edgecolor=colour,
                     lw=0.6 if level == 1 else 1.5, zorder=3 + level)
    if scenario.uncovered:
        _add_squares(d, leaf_corners[scenario.uncovered], facecolor="white", edgecolor="black",
                     hatch="////", lw=0.8, zorder=8)
    outcome = ("full coverage restored" if scenario.success
               else f"{len(scenario.uncovered)} leaves uncovered")
    d.set_title(f"(d) final layout: {outcome}, QoC {scenario.qoc:.3f}")

    levels_used = sorted({scenario.level[u] for u in active} | {1})
    handles = [Patch(facecolor=level_colour(lv), alpha=0.6, edgecolor=level_colour(lv),
                     label=f"level {lv} ({scenario.levels.get(lv, 0)} UAVs, "
                           f"r = {r_min * 2 ** (lv - 1):g} m)") for lv in levels_used]
    handles.append(Patch(facecolor=FAILED_COLOUR, label=f"failed ({len(scenario.failed)})"))
    handles.append(Patch(facecolor=ACTIVE_FILL, label="surviving leaf UAV"))
    if scenario.uncovered:
        handles.append(Patch(facecolor="white", edgecolor="black", hatch="////",
                             label=f"uncovered leaf ({len(scenario.uncovered)})"))
    handles += [Line2D([], [], color="0.15", lw=1.2, linestyle=KIND_STYLES[k], label=k)
                for k in KINDS if tally[k]]
    fig.legend(handles=handles, loc="outside lower center", ncols=4, frameon=False, fontsize=8)
    return fig


# --- 3. resilience curves --------------------------------------------------------------------


@_styled
def resilience_curves(points: list[dict], param: str, fleet_size: int,
                      headline: dict | None = None, fig: FigureBase | None = None) -> FigureBase:
    """Success rate (with its interval band), mean UAVs per level (stacked) and QoC loss
    (median, 5-95 % band) against the swept failure parameter.

    ``points`` are point summaries (``summary.json`` / ``RunResult.summary()["points"]``), in
    any order; ``param`` is the swept field (``failures.k``, ``failures.p``, ...); with one
    point (a run without sweep) the estimates are drawn as points with interval bars.
    """
    name = param.split(".")[-1]
    xs = np.array([float(p["params"][name]) for p in points])
    order = np.argsort(xs, kind="stable")
    xs = xs[order]
    pts = [points[i] for i in order]
    rate = np.array([p["success"]["rate"] for p in pts])
    lo = np.array([p["success"]["ci"][0] for p in pts])
    hi = np.array([p["success"]["ci"][1] for p in pts])
    L = len(pts[0]["levels_mean"])
    single = len(pts) == 1

    fig = _figure(7.5, 8.4, fig)
    ax_s, ax_l, ax_q = fig.subplots(3, 1, sharex=True)

    if single:
        ax_s.errorbar(xs, rate, yerr=np.maximum([rate - lo, hi - rate], 0.0), fmt="o",
                      color="black", ecolor="0.3", capsize=6,
                      label="success rate, 95 % Wilson interval")
    else:
        ax_s.fill_between(xs, lo, hi, color="0.3", alpha=BAND_ALPHA, lw=0,
                          label="95 % Wilson interval")
        # Edges of the band as lines too: a band only 0.002 wide must still show.
        ax_s.plot(xs, lo, color="0.45", lw=0.6)
        ax_s.plot(xs, hi, color="0.45", lw=0.6)
        ax_s.plot(xs, rate, "o-", color="black", ms=3.5, lw=1.3, label="success rate")
    floor = float(lo.min())
    # Zoom in when every interval is near 1, so the band is visible rather than a line at 1.
    bottom = 0.0 if floor < 0.5 else max(0.0, floor - 0.15 * (1 - floor) - 0.002)
    ax_s.set_ylim(bottom, 1 + 0.04 * (1 - bottom))
    ax_s.set_ylabel("P(full coverage restored)")
    ax_s.set_title("Success rate")

    level_means = np.array([[p["levels_mean"][str(lv)] for lv in range(1, L + 1)] for p in pts]).T
    failed = np.array([p["failed_mean"] for p in pts])
    labels = [f"level {lv}" for lv in range(1, L + 1)] + ["failed"]
    colours = [level_colour(lv) for lv in range(1, L + 1)] + [FAILED_COLOUR]
    if single:
        width = _single_window(xs[0]) / 5
        bottom_ = 0.0
        for values, label, colour in zip([*level_means, failed], labels, colours):
            ax_l.bar(xs, values, width=width, bottom=bottom_, color=colour, label=label,
                     alpha=0.9 if label != "failed" else 0.55)
            bottom_ = bottom_ + values
    else:
        stack = ax_l.stackplot(xs, *level_means, failed, colors=colours, labels=labels,
                               alpha=0.9, lw=0)
        stack[-1].set_alpha(0.55)
    ax_l.set_ylim(0, fleet_size * 1.03)
    ax_l.set_ylabel("mean UAVs")
    ax_l.set_title(f"UAVs per level (fleet of {fleet_size})")

    loss_mid = np.array([1 - p["qoc"]["p50"] for p in pts])
    loss_lo = np.array([1 - p["qoc"]["p95"] for p in pts])
    loss_hi = np.array([1 - p["qoc"]["p05"] for p in pts])
    loss_mean = np.array([1 - p["qoc"]["mean"] for p in pts])
    if single:
        ax_q.errorbar(xs, loss_mid, yerr=np.maximum([loss_mid - loss_lo, loss_hi - loss_mid], 0.0),
                      fmt="o",
                      color="#7B3294", capsize=6, label="median, 5-95 % of trials")
        ax_q.plot(xs, loss_mean, "D", color="#7B3294", mfc="white", label="mean")
    else:
        ax_q.fill_between(xs, loss_lo, loss_hi, color="#7B3294", alpha=BAND_ALPHA, lw=0,
                          label="5-95 % of trials")
        ax_q.plot(xs, loss_mid, "o-", color="#7B3294", ms=3.5, lw=1.3, label="median")
        ax_q.plot(xs, loss_mean, "--", color="#7B3294", lw=0.9, label="mean")
    top = float(loss_hi.max()) if loss_hi.max() > 0 else 0.05
    ax_q.set_ylim(-0.03 * top, top * 1.12)  # a loss of exactly 0 stays off the axis line
    ax_q.set_ylabel("QoC loss = 1 - QoC")
    ax_q.set_title("Quality-of-coverage loss")
    ax_q.set_xlabel(PARAM_LABELS.get(name, name))

    if single:
        pad = _single_window(xs[0])
        # Failure parameters are never negative: keep the window on the valid side of 0.
        left = xs[0] - pad if xs[0] - pad >= 0 else -0.15 * pad
        ax_q.set_xlim(left, left + 2 * pad)
    else:
        span = xs[-1] - xs[0]
        ax_q.set_xlim(xs[0] - 0.02 * span, xs[-1] + 0.02 * span)
    if headline is not None and name in headline["params"] and not single:
        h = float(headline["params"][name])
        for ax in (ax_s, ax_l, ax_q):
            ax.axvline(h, color="0.2", lw=0.9, linestyle=(0, (2, 2)), zorder=0.5,
                       label=f"headline ({setting_label({name: h})})" if ax is ax_s else None)
    _share_axis(ax_s, name, fleet_size)
    for ax in (ax_s, ax_l, ax_q):
        ax.grid(True, color="0.9", lw=0.6)
        ax.set_axisbelow(True)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize=8)
    return fig


def _single_window(x: float) -> float:
    """Half-width of the x window around a lone point: a quarter of its value, at least a
    little (0.06 for a probability or share, 3 for a count)."""
    return max(abs(x) * 0.25, 0.06 if abs(x) < 1 else 3.0)


def _share_axis(ax, name: str, fleet_size: int) -> None:
    """A second x axis on top that reads the swept value as a share / number of UAVs."""
    n = fleet_size
    if name == "k":
        top = ax.secondary_xaxis("top", functions=(lambda k: 100 * k / n, lambda s: s * n / 100))
        top.set_xlabel("share of the fleet failed (%)")
    elif name in ("p", "f"):
        top = ax.secondary_xaxis("top", functions=(lambda p: p * n, lambda k: k / n))
        top.set_xlabel("expected failed UAVs" if name == "p" else "failed UAVs k = round(f n)")


# --- 4. altitude levels at the headline ------------------------------------------------------


@_styled
def level_distribution(point: Point, fig: FigureBase | None = None) -> FigureBase:
    """At one setting: the share of trials by highest level used, and mean UAVs per level."""
    acc = point.acc
    n, L = acc.trials, acc.levels
    fig = _figure(9.0, 3.9, fig)
    ax_top, ax_lv = fig.subplots(1, 2)
    levels = np.arange(1, L + 1)
    colours = [level_colour(lv) for lv in levels]

    share = acc.top_level / n
    bars = ax_top.bar(levels, share, color=colours, width=0.7)
    ax_top.bar_label(bars, labels=[f"{100 * s:.1f} %" for s in share], fontsize=8, padding=2)
    ax_top.set_xticks(levels, [f"level {lv}" for lv in levels])
    ax_top.set_ylim(0, 1.15)
    ax_top.set_ylabel("share of trials")
    ax_top.set_title("Highest level used")

    mean = acc.level_count / n
    sd = np.sqrt(np.maximum(acc.level_sq / n - mean**2, 0.0))
    failed = acc.failed / n
    xs = np.arange(1, L + 2)
    values = np.append(mean, failed)
    bars = ax_lv.bar(xs, values, color=[*colours, FAILED_COLOUR], alpha=0.9, width=0.7,
                     yerr=np.append(sd, 0.0), ecolor="0.2", capsize=3)
    ax_lv.bar_label(bars, labels=[f"{v:.1f}" for v in values], fontsize=8, padding=2)
    ax_lv.set_xticks(xs, [f"level {lv}" for lv in levels] + ["failed"])
    fleet = acc.n_leaves
    ax_lv.set_ylim(0, max(fleet, 1) * 1.12)
    ax_lv.set_ylabel("UAVs (mean, bar = 1 s.d.)")
    ax_lv.set_title(f"UAVs per level (fleet of {fleet})")
    for ax in (ax_top, ax_lv):
        ax.grid(True, axis="y", color="0.9", lw=0.6)
        ax.set_axisbelow(True)
    fig.suptitle(f"{setting_label(point.params)}: {n:,} trials", fontsize=10)
    return fig


# --- 5. QoC loss and coverage distributions --------------------------------------------------


def _display_bins(hist: np.ndarray, max_bars: int = 45):
    """Group a fine [0, 1] histogram into at most ``max_bars`` bars over its occupied range.

    Returns (lower edges, widths, counts) in the histogram's value units; bin HIST_BINS (the
    value exactly 1) gets its own bar.
    """
    hist = np.asarray(hist)
    occupied = np.nonzero(hist[:HIST_BINS])[0]
    edges, widths, counts = [], [], []
    if len(occupied):
        first, last = occupied[0], occupied[-1]
        group = max(1, math.ceil((last - first + 1) / max_bars))
        for start in range(first, last + 1, group):
            count = hist[start:min(start + group, HIST_BINS)].sum()
            if count:
                edges.append(start / HIST_BINS)
                widths.append(group / HIST_BINS)
                counts.append(count)
    if hist[HIST_BINS]:
        edges.append(1.0)
        widths.append(0.0)
        counts.append(hist[HIST_BINS])
    return np.array(edges), np.array(widths), np.array(counts, float)


def _loss_bars(ax, hist: np.ndarray, colour: str, loss: bool, label: str) -> None:
    """Histogram bars of ``1 - value`` (loss) or ``value``, as shares of trials."""
    edges, widths, counts = _display_bins(hist)
    share = counts / hist.sum()
    if loss:
        lefts = 1 - edges - widths  # the bin [e, e+w) of the value is (1-e-w, 1-e] of the loss
    else:
        lefts = edges
    span = (lefts + widths).max() - lefts.min()
    # A value hit exactly (QoC = 1, coverage = 1) or a single bin still needs a visible bar.
    floor = max(span, 0.02) / 60
    shown = np.maximum(widths, floor)
    ax.bar(lefts + widths / 2, share, width=shown, color=colour, alpha=0.85,
           edgecolor=colour, lw=0.3, label=label)
    low, high = lefts.min(), (lefts + widths).max()
    margin = max(high - low, 0.02) * 0.12
    # Values live in [0, 1]: show no more than a sliver beyond either end.
    ax.set_xlim(max(low - margin, -0.2 * margin), min(high + margin, 1 + 0.2 * margin))
    ax.set_ylim(0, share.max() * 1.2)
    ax.set_ylabel("share of trials")
    if len(counts) == 1:
        ax.annotate(f"all {int(hist.sum()):,} trials", (lefts[0] + widths[0] / 2, share[0]),
                    xytext=(6, 4), textcoords="offset points", fontsize=8)


@_styled
def qoc_distribution(point: Point, fig: FigureBase | None = None) -> FigureBase:
    """QoC loss over the trials of one setting, and the coverage fraction when it falls below
    1 in some trial (otherwise the cumulative distribution of the QoC loss)."""
    acc = point.acc
    fig = _figure(9.0, 3.9, fig)
    ax_q, ax_r = fig.subplots(1, 2)
    colour = "#7B3294"
    _loss_bars(ax_q, acc.qoc_hist, colour, loss=True, label="trials")
    quantiles = {q: 1 - hist_quantile(acc.qoc_hist, 1 - q) for q in (0.05, 0.5, 0.95)}
    for q, style in [(0.05, ":"), (0.5, "-"), (0.95, ":")]:
        ax_q.axvline(quantiles[q], color="black", lw=1.0, linestyle=style,
                     label="median" if q == 0.5 else ("5 % / 95 %" if q == 0.05 else None))
    ax_q.set_xlabel("QoC loss = 1 - QoC")
    ax_q.set_title(f"QoC loss\nmedian {quantiles[0.5]:.4f} "
                   f"(5 %: {quantiles[0.05]:.4f}, 95 %: {quantiles[0.95]:.4f})")
    ax_q.legend(loc="best", frameon=True, framealpha=0.9, fontsize=8)

    full = int(acc.coverage_hist[HIST_BINS])
    if full < acc.trials:
        _loss_bars(ax_r, acc.coverage_hist, "#1B7837", loss=False, label="trials")
        ax_r.set_xlabel("coverage fraction (area-weighted)")
        ax_r.set_title(f"Coverage fraction\nfull in {100 * full / acc.trials:.1f} % of trials")
    else:
        hist = acc.qoc_hist[::-1]  # index i: QoC bin HIST_BINS - i, loss up to i / HIST_BINS
        seen = np.nonzero(hist)[0]
        loss = seen / HIST_BINS
        cdf = np.cumsum(hist)[seen] / hist.sum()
        ax_r.step(np.r_[loss[0], loss], np.r_[0.0, cdf], where="post", color=colour, lw=1.4)
        for q, style in [(0.05, ":"), (0.5, "-"), (0.95, ":")]:
            ax_r.axhline(q, color="0.6", lw=0.7, linestyle=style)
        ax_r.set_xlim(ax_q.get_xlim())  # the same loss axis as the histogram beside it
        ax_r.set_ylim(0, 1.03)
        ax_r.set_xlabel("QoC loss = 1 - QoC")
        ax_r.set_ylabel("share of trials with loss <= x")
        ax_r.set_title("Cumulative QoC loss\n(coverage was full in every trial)")
    for ax in (ax_q, ax_r):
        ax.grid(True, color="0.9", lw=0.6)
        ax.set_axisbelow(True)
    fig.suptitle(f"{setting_label(point.params)}: {acc.trials:,} trials", fontsize=10)
    return fig


# --- 6. criticality map ----------------------------------------------------------------------


@_styled
def criticality_map(packing: Packing, point: Point, fig: FigureBase | None = None) -> FigureBase:
    """Per leaf, the share of trials that left it uncovered and the share that served it only
    from level 2 or above, drawn over the area."""
    acc = point.acc
    fig = _figure(12.0, 5.4, fig)
    axes = fig.subplots(1, 2, sharey=True)
    corners = _cell_corners(packing, 1, packing.cells[0])
    panels = [
        (acc.leaf_uncovered / acc.trials, "Reds", "Left uncovered",
         "never uncovered in {n:,} trials"),
        (acc.leaf_high / acc.trials, "Blues", "Served only from level ≥ 2",
         "always served from level 1 in {n:,} trials"),
    ]
    for ax, (share, cmap, title, empty) in zip(axes, panels):
        _draw_area(ax, packing.area)
        top = float(share.max())
        # A fixed scale when nothing happened, so the map reads as 'zero everywhere'.
        vmax = top if top > 0 else 1.0
        tiles = PolyCollection(corners, array=share, cmap=cmap, clim=(0, vmax),
                               edgecolor="0.6", lw=0.3, zorder=2)
        ax.add_collection(tiles, autolim=False)
        _frame_map(ax, packing)
        bar = fig.colorbar(tiles, ax=ax, shrink=0.85, pad=0.02)
        bar.set_label("share of trials")
        worst = int(np.argmax(share))
        if top > 0:
            ax.set_title(f"{title}\nmean over leaves {100 * share.mean():.2f} %, "
                         f"highest {100 * top:.1f} % (leaf {worst})")
        else:
            ax.set_title(f"{title}\n{empty.format(n=acc.trials)}")
    axes[1].label_outer()
    fig.suptitle(f"{setting_label(point.params)}: {acc.trials:,} trials", fontsize=10)
    return fig


# --- 7. convergence --------------------------------------------------------------------------


@_styled
def convergence(point: Point, fig: FigureBase | None = None) -> FigureBase:
    """The running success estimate and its Wilson interval against trials (log x), from the
    per-chunk trace, with the interval the final rate would have at every trial count."""
    acc = point.acc
    trace = np.array(acc.trace, dtype=float).reshape(-1, 2)
    fig = _figure(7.5, 4.4, fig)
    ax = fig.subplots()
    final = acc.success / acc.trials
    grid = np.unique(np.geomspace(1, acc.trials, 200).round())
    env_lo, env_hi = _wilson(final, grid)
    ax.fill_between(grid, env_lo, env_hi, color="0.3", alpha=0.12, lw=0,
                    label="Wilson 95 % interval at the final rate")
    ax.plot(grid, env_lo, color="0.5", lw=0.6)
    ax.plot(grid, env_hi, color="0.5", lw=0.6)
    n, s = trace[:, 0], trace[:, 1]
    rate = s / n
    lo, hi = _wilson(rate, n)
    # Rounding can put a closed-form bound a hair on the wrong side of the estimate.
    yerr = np.maximum([rate - lo, hi - rate], 0.0)
    ax.errorbar(n, rate, yerr=yerr, fmt="o-", color="black", ms=4, lw=1.1,
                ecolor="0.25", capsize=3,
                label=f"running estimate after each chunk ({len(n)})")
    ax.axhline(final, color="black", lw=0.7, linestyle=(0, (2, 2)),
               label=f"final {final:.4f} [{lo[-1]:.4f}, {hi[-1]:.4f}]")
    ax.set_xscale("log")
    ax.set_xlim(0.8, acc.trials * 1.4)
    # Down to the envelope's lowest point: its rise with the trials is the picture.
    bottom = max(0.0, float(min(env_lo.min(), lo.min())) - 0.05)
    top = min(1.0, float(max(env_hi.max(), hi.max())) + 0.05)
    ax.set_ylim(bottom - 0.01 * (top - bottom), top + 0.03 * (top - bottom))
    ax.set_xlabel("trials")
    ax.set_ylabel("P(full coverage restored)")
    ax.set_title(f"Convergence of the success estimate ({setting_label(point.params)})")
    ax.grid(True, which="both", color="0.92", lw=0.5)
    ax.set_axisbelow(True)
    fig.legend(loc="outside lower center", ncols=2, frameon=False, fontsize=8)
    return fig
