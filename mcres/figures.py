"""The report's figures, one function per figure, each returning a matplotlib Figure.

Every function takes objects of the Python API (a :class:`~mcres.packing.Packing`, the
config's :class:`~mcres.config.Vehicle`, a :class:`~mcres.scenario.Scenario`, Monte-Carlo
:class:`~mcres.montecarlo.Point` objects or their ``summary.json`` dicts, the transitions'
:class:`~mcres.transitions.Motion` and :class:`~mcres.transitions.Flights`), never file paths,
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
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import matplotlib as mpl
import numpy as np
from matplotlib.collections import EllipseCollection, LineCollection, PolyCollection
from matplotlib.figure import Figure, FigureBase
from matplotlib.lines import Line2D
from matplotlib.patches import FancyArrowPatch, Patch
from matplotlib.patches import Polygon as PolygonPatch
from mpl_toolkits.mplot3d.art3d import Line3DCollection
from scipy import stats as _stats

from .config import Base, Vehicle
from .dubins import CASES, WORDS, airplane_path, sample_airplane_path
from .montecarlo import HIST_BINS, KINDS, TIME_BIN_MS, Point
from .packing import Packing
from .scenario import Scenario
from .stats import hist_quantile, time_quantile
from .transitions import Flight, Flights, Motion

#: One colour per altitude level (index l-1): the Okabe-Ito palette, which stays distinct
#: for colour-blind readers; black is left out because failed UAVs are drawn dark.
LEVEL_COLOURS = ("#0072B2", "#E69F00", "#009E73", "#D55E00",
                 "#CC79A7", "#56B4E9", "#F0E442", "#999933")
FAILED_COLOUR = "#303030"
TIME_COLOUR = "#B2182B"  # recovery times, in every figure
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
    """Success rate (with its interval band), mean UAVs per level (stacked), QoC loss
    (median, 5-95 % band) and, where the points carry it (SPEC 6), the recovery time (mean
    and 95 % of trials, seconds) against the swept failure parameter.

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

    # Recovery time (SPEC 6) gets a fourth panel when the points carry it and form a curve.
    timed = not single and all("recovery_time" in p for p in pts)
    fig = _figure(7.5, 10.8 if timed else 8.4, fig)
    axes = list(fig.subplots(4 if timed else 3, 1, sharex=True))
    ax_s, ax_l, ax_q = axes[:3]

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
    if timed:
        ax_t = axes[3]
        t_mean = np.array([p["recovery_time"]["mean"] for p in pts])
        t_p95 = np.array([p["recovery_time"]["p95"] for p in pts])
        ax_t.plot(xs, t_p95, "s--", color=TIME_COLOUR, ms=3.5, lw=1.1, label="95 % of trials")
        ax_t.plot(xs, t_mean, "o-", color=TIME_COLOUR, ms=3.5, lw=1.3, label="mean")
        ax_t.set_ylim(0, max(float(t_p95.max()), 1.0) * 1.12)
        ax_t.set_ylabel("recovery time (s)")
        ax_t.set_title("Recovery time (latest arrival)")
    axes[-1].set_xlabel(PARAM_LABELS.get(name, name))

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
        for ax in axes:
            ax.axvline(h, color="0.2", lw=0.9, linestyle=(0, (2, 2)), zorder=0.5,
                       label=f"headline ({setting_label({name: h})})" if ax is ax_s else None)
    _share_axis(ax_s, name, fleet_size)
    for ax in axes:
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


# --- 8. recovery time ------------------------------------------------------------------------


@_styled
def recovery_time_distribution(point: Point, fig: FigureBase | None = None) -> FigureBase:
    """At one setting (SPEC 6): the distribution of the recovery time (the latest arrival of a
    trial's movers, seconds) over its trials, median / 95 % / mean marked, and its cumulative
    distribution. Drawn from the accumulator's 10 ms histogram."""
    acc = point.acc
    hist = np.asarray(acc.time_hist)
    n = int(hist.sum())
    step = TIME_BIN_MS / 1000  # seconds per histogram bin
    fig = _figure(9.0, 3.9, fig)
    ax_h, ax_c = fig.subplots(1, 2)
    occupied = np.nonzero(hist)[0]
    first, last = int(occupied[0]), int(occupied[-1])
    group = max(1, math.ceil((last - first + 1) / 45))
    starts = np.arange(first, last + 1, group)
    counts = np.add.reduceat(hist[first:last + 1], starts - first)
    low, high = first * step, (last + 1) * step
    # A single bar or a narrow spread still needs a window of a few seconds to read.
    span = max(high - low, 2.0)
    ax_h.bar(starts * step, counts / n, width=group * step, align="edge", color=TIME_COLOUR,
             alpha=0.85, edgecolor=TIME_COLOUR, lw=0.3, label="trials")
    p50, p95 = time_quantile(hist, 0.5), time_quantile(hist, 0.95)
    mean = acc.time_ms / acc.trials / 1000
    for value, style, label in [(p50, "-", "median"), (p95, ":", "95 % of trials"),
                                (mean, "--", "mean")]:
        ax_h.axvline(value, color="black", lw=1.0, linestyle=style, label=f"{label} {value:.2f} s")
    centre = (low + high) / 2
    left = max(centre - 0.56 * span, -0.02 * span)
    ax_h.set_xlim(left, left + 1.12 * span)
    ax_h.set_ylim(0, (counts / n).max() * 1.2)
    ax_h.set_xlabel(f"recovery time (s, bins of {group * TIME_BIN_MS} ms)")
    ax_h.set_ylabel("share of trials")
    ax_h.set_title(f"Recovery time (latest arrival)\nmedian {p50:.2f} s, 95 %: {p95:.2f} s")
    ax_h.legend(loc="upper right", frameon=True, framealpha=0.9, fontsize=8)
    if last == 0:
        ax_h.annotate(f"all {n:,} trials: no UAV moves", (0, 1), xytext=(6, -14),
                      textcoords="offset points", fontsize=8)

    edges = np.arange(first, last + 2) * step
    cdf = np.r_[0.0, np.cumsum(hist[first:last + 1]) / n]
    ax_c.plot(edges, cdf, color=TIME_COLOUR, lw=1.4)
    for q, style in [(0.5, "-"), (0.95, ":")]:
        ax_c.axhline(q, color="0.6", lw=0.7, linestyle=style)
    ax_c.set_xlim(ax_h.get_xlim())
    ax_c.set_ylim(0, 1.03)
    ax_c.set_xlabel("recovery time t (s)")
    ax_c.set_ylabel("share of trials recovered by t")
    ax_c.set_title(f"Cumulative\nmean distance flown {acc.distance_dm / acc.trials / 10:,.0f} m "
                   f"per trial (all movers)")
    for ax in (ax_h, ax_c):
        ax.grid(True, color="0.9", lw=0.6)
        ax.set_axisbelow(True)
    fig.suptitle(f"{setting_label(point.params)}: {acc.trials:,} trials", fontsize=10)
    return fig


# --- 9-11. transit paths (SPEC 6) ------------------------------------------------------------

#: Poses sampled along every drawn path, evenly spaced in horizontal distance.
PATH_SAMPLES = 400
#: Paths are sampled in batches of this many, so any number of flights uses one program.
_PATH_BATCH = 64
#: The most paths a figure draws; a larger set is drawn as an evenly spaced subset.
MAX_PATHS = 300
#: The pieces of a Dubins airplane path in flight order, as :func:`sample_airplane_path`
#: flies them: start helix, start extra arc, the three Dubins segments, end arc, end helix.
PIECES = ("helix", "extra arc", "Dubins 1", "Dubins 2", "Dubins 3", "extra arc", "helix")
#: Colours of helix, extra arc and the Dubins turns (L, R) and straight (S), apart from the
#: level colours the circles of the same figure use.
PIECE_COLOURS = {"helix": "#8C510A", "extra arc": "black", "L": "#542788", "R": "#C51B7D",
                 "S": "0.45"}


@dataclass(frozen=True)
class FlightPaths:
    """Sampled shortest Dubins airplane paths of some flights, world frame (metres, radians).

    ``poses[f, i]``: (x, y, z, heading) of flight ``f`` after ``i / (n - 1)`` of its
    horizontal length; ``pieces[f]``: the horizontal lengths of its pieces (:data:`PIECES`).
    The path is the shortest one to the join-in pose (length ``Flight.min_length``); the
    slack ``v T - D`` a UAV flies off on top of it is not drawn.
    """

    flights: list  # the Flight of each row
    poses: np.ndarray  # (F, n, 4)
    pieces: np.ndarray  # (F, 7)
    word: list  # 2-D Dubins word per flight
    case: list  # low | medium | high
    radius: np.ndarray  # (F,) turn radius of helix and Dubins part
    helix_turns: np.ndarray  # (F,)
    climb_angle: np.ndarray  # (F,) radians


@functools.partial(jax.jit, static_argnames="n")
def _sample_paths(q0, q1, radius, climb, *, n):
    path = airplane_path(q0, q1, radius, climb)
    return path, sample_airplane_path(q0, path, n)


def flight_paths(motion: Motion, flights: list, samples: int = PATH_SAMPLES) -> FlightPaths:
    """The paths of ``flights`` (:class:`mcres.transitions.Flight`), sampled for drawing.

    Each is computed relative to its break-off point, where float32 is exact enough."""
    if not flights:
        return FlightPaths([], np.zeros((0, samples, 4)), np.zeros((0, 7)), [], [],
                           np.zeros(0), np.zeros(0, int), np.zeros(0))
    q0 = np.array([f.break_off for f in flights], float).reshape(-1, 4)
    q1 = np.array([f.join_in for f in flights], float).reshape(-1, 4)
    origin = q0[:, :2].copy()
    q0[:, :2] -= origin
    q1[:, :2] -= origin
    parts, poses = [], []
    for lo in range(0, len(flights), _PATH_BATCH):
        hi = min(len(flights), lo + _PATH_BATCH)
        fill = _PATH_BATCH - (hi - lo)
        pad = lambda x: np.concatenate([x[lo:hi], np.repeat(x[hi - 1:hi], fill, 0)])  # noqa: E731
        path, pose = jax.device_get(_sample_paths(
            jnp.asarray(pad(q0), jnp.float32), jnp.asarray(pad(q1), jnp.float32),
            jnp.float32(motion.turn_radius), jnp.float32(motion.climb), n=samples))
        parts.append(jax.tree_util.tree_map(lambda a: np.asarray(a)[: hi - lo], path))
        poses.append(np.asarray(pose, float)[: hi - lo])
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
    poses = np.concatenate(poses)
    poses[..., :2] += origin[:, None, :]
    climb = cat("dz") > 0
    radius = cat("radius").astype(float)
    helix = 2 * np.pi * cat("helix_turns") * radius
    extra = cat("extra_arc").astype(float)
    segments = cat("segments").astype(float)
    zero = np.zeros_like(helix)
    pieces = np.stack([np.where(climb, helix, zero), np.where(climb, extra, zero),
                       *segments.T, np.where(climb, zero, extra), np.where(climb, zero, helix)],
                      axis=1)
    return FlightPaths(list(flights), poses, pieces, [WORDS[int(w)] for w in cat("word")],
                       [CASES[int(c)] for c in cat("case")], radius, cat("helix_turns"),
                       cat("climb_angle").astype(float))


def subset(count: int, limit: int | None = None) -> np.ndarray:
    """At most ``limit`` (default :data:`MAX_PATHS`) indices of ``range(count)``, evenly
    spaced, first and last included."""
    limit = MAX_PATHS if limit is None else limit
    if count <= limit:
        return np.arange(count)
    return np.unique(np.round(np.linspace(0, count - 1, limit)).astype(int))


def longest_flight(flights: Flights) -> Flight:
    """The flight that arrives last (ties: the lowest UAV id)."""
    return max(flights.flights, key=lambda f: (f.arrival, -f.uav))


def _circle_centre(pose, radius: float) -> np.ndarray:
    """The centre of the counter-clockwise circle of ``radius`` that ``pose`` is tangent to."""
    theta = pose[3] - np.pi / 2
    return np.array([pose[0] - radius * np.cos(theta), pose[1] - radius * np.sin(theta)])


def _ring(centre, radius: float, z: float | None = None, points: int = 97) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, points)
    xy = np.stack([centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)], axis=1)
    return xy if z is None else np.column_stack([xy, np.full(points, z)])


def _unique_circles(flights: list, motion: Motion) -> dict:
    """Per destination level: the distinct destination circle centres of ``flights``."""
    found: dict = {}
    for f in flights:
        centre = _circle_centre(f.join_in, motion.radius[f.level - 1])
        found.setdefault(f.level, {})[tuple(np.round(centre, 3))] = centre
    return {lv: np.array(list(c.values())) for lv, c in sorted(found.items())}


@_styled
def transition_paths(packing: Packing, motion: Motion, flights: Flights,
                     paths: FlightPaths | None = None, fig: FigureBase | None = None) -> FigureBase:
    """The example's transitions in 3-D (the paper's Fig. 5): every mover's shortest Dubins
    airplane path from its break-off pose on its level-1 circle to its join-in pose on its
    destination circle, coloured by destination level, with those circles at their altitudes.

    ``paths``: the sampled paths to draw (default: :func:`flight_paths` of at most
    :data:`MAX_PATHS` of the flights, evenly spaced)."""
    if paths is None:
        paths = flight_paths(motion, [flights.flights[i] for i in subset(len(flights.flights))])
    fig = _figure(9.0, 6.6, fig)
    ax = fig.add_subplot(projection="3d")
    area = np.asarray(packing.area.exterior.coords)
    ax.plot(area[:, 0], area[:, 1], 0.0, color="black", lw=0.9)
    handles = [Line2D([], [], color="black", lw=0.9, label="area outline (ground)")]
    r1, h1 = motion.radius[0], motion.altitude[0]
    starts = np.array([_circle_centre(f.break_off, r1) for f in paths.flights])
    ax.add_collection3d(Line3DCollection([_ring(c, r1, h1) for c in starts],
                                         colors=level_colour(1), lw=0.7, alpha=0.8))
    handles.append(Line2D([], [], color=level_colour(1), lw=0.8,
                          label=f"movers' level-1 circles (h = {h1:g} m)"))
    levels = [f.level for f in paths.flights]
    for level, centres in _unique_circles(paths.flights, motion).items():
        colour = level_colour(level)
        r, h = motion.radius[level - 1], motion.altitude[level - 1]
        ax.add_collection3d(Line3DCollection([_ring(c, r, h) for c in centres], colors=colour,
                                             lw=1.3, linestyles="--"))
        movers = sum(f.level == level for f in flights.flights)
        handles.append(Line2D([], [], color=colour, lw=1.6,
                              label=f"to level {level}: {movers} mover{'s' * (movers != 1)}, "
                                    f"circles r = {r:g} m at h = {h:g} m (dashed)"))
    ax.add_collection3d(Line3DCollection(list(paths.poses[..., :3]),
                                         colors=[level_colour(lv) for lv in levels], lw=1.2))
    q0 = np.array([f.break_off for f in paths.flights])
    q1 = np.array([f.join_in for f in paths.flights])
    ax.scatter(q0[:, 0], q0[:, 1], q0[:, 2], color="black", s=9, depthshade=False)
    ax.scatter(q1[:, 0], q1[:, 1], q1[:, 2], color=[level_colour(lv) for lv in levels], s=26,
               marker="^", edgecolor="black", linewidths=0.5, depthshade=False)
    handles += [Line2D([], [], color="black", marker="o", ms=4, lw=0, label="break-off (t = 0)"),
                Line2D([], [], color="0.6", marker="^", ms=6, mec="black", lw=0,
                       label="join-in (t = arrival)")]
    pts = np.concatenate([paths.poses[..., :2].reshape(-1, 2), area[:, :2]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    for level, centres in _unique_circles(paths.flights, motion).items():
        lo = np.minimum(lo, centres.min(axis=0) - motion.radius[level - 1])
        hi = np.maximum(hi, centres.max(axis=0) + motion.radius[level - 1])
    top = max(motion.altitude[lv - 1] for lv in set(levels))
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(0, top * 1.05)
    size = hi - lo
    ax.set_box_aspect((size[0], size[1], 0.5 * size.max()), zoom=1.2)
    ax.set_zticks(sorted({0.0, h1, *(motion.altitude[lv - 1] for lv in set(levels))}))
    ax.view_init(elev=24, azim=-62)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("altitude (m)")
    drawn = len(paths.flights)
    every = (f"{drawn} of {len(flights.flights)} movers drawn" if drawn < len(flights.flights)
             else f"{drawn} mover{'s' if drawn != 1 else ''}")
    ax.set_title(f"Transitions of the example: {every}; recovered after "
                 f"{flights.recovery_time:.2f} s (latest arrival)")
    fig.legend(handles=handles, loc="outside lower center", ncols=2, frameon=False, fontsize=8)
    return fig


def _arrow(ax, pose, length: float, colour: str) -> None:
    """A heading arrow of ``length`` metres at a pose (plan view)."""
    x, y, heading = pose[0], pose[1], pose[3]
    tip = (x + length * np.cos(heading), y + length * np.sin(heading))
    ax.add_patch(FancyArrowPatch((x, y), tip, arrowstyle="-|>", mutation_scale=11, lw=1.2,
                                 color=colour, zorder=9))


def _piece_runs(paths: FlightPaths, row: int):
    """Per drawn piece of flight ``row``: (name, letter, start, end) in horizontal metres."""
    bounds = np.r_[0.0, np.cumsum(paths.pieces[row])]
    word = paths.word[row]
    runs = []
    for k, name in enumerate(PIECES):
        if paths.pieces[row, k] <= 1e-6 * bounds[-1]:
            continue
        letter = word[k - 2] if 2 <= k <= 4 else name
        runs.append((name, letter, bounds[k], bounds[k + 1]))
    return runs


@_styled
def transition_detail(motion: Motion, flights: Flights, uav: int | None = None,
                      fig: FigureBase | None = None) -> FigureBase:
    """One transition with its pieces marked (the paper's Fig. 2): in plan view and as altitude
    against horizontal distance flown. ``uav``: whose flight (default: the latest to arrive,
    :func:`longest_flight`). Marks break-off and join-in, the helix turns, extra arc and
    Dubins segments (:data:`PIECES`), the destination circle and the slot the UAV joins: it
    sits at the level's phase reference ``psi_l`` at ``t = 0`` and moves with the level until
    the arrival."""
    flight = (longest_flight(flights) if uav is None
              else next(f for f in flights.flights if f.uav == uav))
    paths = flight_paths(motion, [flight])
    poses = paths.poses[0]
    total = paths.pieces[0].sum()
    s = np.linspace(0.0, total, len(poses))
    level = flight.level
    r, r1 = motion.radius[level - 1], motion.radius[0]
    colour = level_colour(level)
    centre = _circle_centre(flight.join_in, r)
    fig = _figure(11.0, 5.8, fig)
    ax_p, ax_z = fig.subplots(1, 2, width_ratios=[1.25, 1.0])

    ax_p.plot(*_ring(centre, r).T, color=colour, lw=1.3, linestyle="--",
              label=f"destination circle: level {level}, r = {r:g} m")
    ax_p.plot(*_ring(_circle_centre(flight.break_off, r1), r1).T, color=level_colour(1), lw=0.9,
              label=f"level-1 circle it leaves, r = {r1:g} m")
    psi = flights.phases[level]
    sweep = motion.speed * flight.arrival / r  # radians the slot turns while the UAV flies
    arc = psi + np.linspace(0.0, min(sweep, 2 * np.pi), 120)
    ax_p.plot(centre[0] + r * np.cos(arc), centre[1] + r * np.sin(arc), color=colour, lw=4.0,
              alpha=0.25, solid_capstyle="butt",
              label=f"slot's travel during T ({sweep / (2 * np.pi):.2f} turns)")
    ax_p.plot(centre[0] + r * np.cos(psi), centre[1] + r * np.sin(psi), "o", ms=8, mfc="white",
              mec=colour, mew=1.6, zorder=8, label=f"slot at t = 0 (ψ = {np.degrees(psi):.1f}°)")

    def draw(ax, xs, ys, boundaries: bool):
        for name, letter, a, b in _piece_runs(paths, 0):
            # The samples inside the piece and one either side, so the pieces join up.
            lo = max(int(np.searchsorted(s, a)) - 1, 0)
            hi = min(int(np.searchsorted(s, b, side="right")) + 1, len(s))
            piece_colour = PIECE_COLOURS[letter]
            if name == "helix":
                turns = int(paths.helix_turns[0])
                label = f"helix: {turns} turn{'s' * (turns != 1)}, {b - a:.0f} m"
            elif name == "extra arc":
                label = f"extra arc: {b - a:.0f} m"
            else:
                label = f"{name}: {letter}, {b - a:.0f} m"
            ax.plot(xs[lo:hi], ys[lo:hi], color=piece_colour, lw=2.2, label=label, zorder=6)
            if boundaries and b < total:
                ax.plot(np.interp(b, s, xs), np.interp(b, s, ys), "|", color="black", ms=9,
                        mew=1.4, zorder=7)

    draw(ax_p, poses[:, 0], poses[:, 1], boundaries=True)
    for name, letter, a, b in _piece_runs(paths, 0):
        mid = (a + b) / 2
        tag = {"helix": "H", "extra arc": "E"}.get(name, name[-1])
        ax_p.annotate(tag, (np.interp(mid, s, poses[:, 0]), np.interp(mid, s, poses[:, 1])),
                      xytext=(5, 5), textcoords="offset points", fontsize=8, fontweight="bold",
                      color=PIECE_COLOURS[letter], zorder=10,
                      bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))
    ax_p.plot(*flight.break_off[:2], "s", ms=7, color="black", zorder=9, label="break-off (t = 0)")
    ax_p.plot(*flight.join_in[:2], "*", ms=13, color=colour, mec="black", mew=0.6, zorder=9,
              label=f"join-in (t = T = {flight.arrival:.2f} s)")
    start_circle = _ring(_circle_centre(flight.break_off, r1), r1)
    pts = np.concatenate([poses[:, :2], _ring(centre, r), start_circle])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.06 * (hi - lo).max()
    ax_p.set_xlim(lo[0] - pad, hi[0] + pad)
    ax_p.set_ylim(lo[1] - pad, hi[1] + pad)
    ax_p.set_aspect("equal")
    for pose, c in ((flight.break_off, "black"), (flight.join_in, colour)):
        _arrow(ax_p, pose, 0.07 * (hi - lo).max(), c)
    ax_p.set_xlabel("x (m)")
    ax_p.set_ylabel("y (m)")
    ax_p.set_title(f"UAV {flight.uav}: level 1 → level {level}, plan view")

    draw(ax_z, s, poses[:, 2], boundaries=False)
    for _, _, a, b in _piece_runs(paths, 0)[1:]:
        ax_z.axvline(a, color="0.75", lw=0.7, zorder=1)
    h0, h1 = flight.break_off[2], flight.join_in[2]
    # Labels at the ends the path does not pass (it climbs from lower left to upper right).
    for h, text, x, ha in ((h0, "break-off altitude", 1.0, "right"),
                           (h1, f"level-{level} altitude", 0.0, "left")):
        ax_z.axhline(h, color="0.55", lw=0.8, linestyle=(0, (3, 2)), zorder=1)
        ax_z.annotate(f"{text} {h:g} m", (x, h), xycoords=("axes fraction", "data"),
                      xytext=(3 if ha == "left" else -3, 3), textcoords="offset points", ha=ha,
                      fontsize=7.5, color="0.35")
    ax_z.set_xlim(0, total)
    span = abs(h1 - h0) or 1.0
    ax_z.set_ylim(min(h0, h1) - 0.15 * span, max(h0, h1) + 0.25 * span)
    ax_z.set_xlabel("horizontal distance flown (m)")
    ax_z.set_ylabel("altitude (m)")
    slack = max(flight.length - flight.min_length, 0.0)  # float32 round-off can make it -0
    ax_z.set_title(f"{paths.word[0]} path, {paths.case[0]}-altitude case, "
                   f"climb {np.degrees(paths.climb_angle[0]):.1f}°")
    facts = (f"turn radius {paths.radius[0]:.1f} m\n"
             f"shortest 3-D length D = {flight.min_length:.1f} m\n"
             f"flown v T = {flight.length:.1f} m (slack {slack:.1f} m)\n"
             f"arrival T = {flight.arrival:.2f} s")
    ax_z.text(0.03, 0.80, facts, transform=ax_z.transAxes, ha="left", va="top", fontsize=8,
              bbox=dict(boxstyle="round,pad=0.35", fc="white", ec="0.8"))
    for ax in (ax_p, ax_z):
        ax.grid(True, color="0.92", lw=0.5)
        ax.set_axisbelow(True)
    handles, labels = ax_p.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=3, frameon=False, fontsize=8)
    return fig


@_styled
def deployment_paths(packing: Packing, motion: Motion, deployment: Flights, base: Base,
                     paths: FlightPaths | None = None, fig: FigureBase | None = None) -> FigureBase:
    """The initial deployment in plan view: the ground tracks from the base to every level-1
    circle (at most :data:`MAX_PATHS`, evenly spaced by UAV id, when ``paths`` is not given),
    coloured by arrival time, the last to arrive outlined."""
    flights = deployment.flights
    if paths is None:
        paths = flight_paths(motion, [flights[i] for i in subset(len(flights))])
    fig = _figure(8.0, 7.2, fig)
    ax = fig.subplots()
    handles = _draw_area(ax, packing.area)
    r1 = motion.radius[0]
    _add_circles(ax, packing.centers(1), r1, edgecolor=level_colour(1), lw=0.5, alpha=0.45,
                 zorder=2)
    handles.append(Line2D([], [], color=level_colour(1), lw=0.8, alpha=0.6, marker="o", ms=6,
                          mfc="none", label=f"level-1 circles ({packing.n_leaves}), r = {r1:g} m"))
    arrival = np.array([f.arrival for f in paths.flights])
    tracks = LineCollection(list(paths.poses[..., :2]), array=arrival, cmap="viridis",
                            clim=(0, deployment.recovery_time), lw=0.8, zorder=4)
    ax.add_collection(tracks, autolim=False)
    bar = fig.colorbar(tracks, ax=ax, shrink=0.7, pad=0.02)
    bar.set_label("arrival on its circle (s)")
    last = longest_flight(deployment)
    last_path = flight_paths(motion, [last])
    ax.plot(*last_path.poses[0, :, :2].T, color="black", lw=2.6, zorder=5)
    ax.plot(*last_path.poses[0, :, :2].T, color=mpl.colormaps["viridis"](1.0), lw=1.2, zorder=5)
    handles.append(Line2D([], [], color="black", lw=2.2,
                          label=f"last to arrive: UAV {last.uav}, {last.arrival:.1f} s"))
    ax.plot(base.x, base.y, "*", ms=16, color="black", mec="white", mew=0.8, zorder=9)
    _arrow(ax, (base.x, base.y, 0.0, base.heading), 2.0 * r1, "black")
    handles.append(Line2D([], [], color="black", marker="*", ms=12, lw=0,
                          label="base (ground level)"))
    handles.append(Line2D([], [], color=mpl.colormaps["viridis"](0.5), lw=1.0,
                          label="ground track (colour: arrival)"))
    _frame_map(ax, packing, [(paths.poses[..., :2].reshape(-1, 2), 0.0),
                             (np.array([[base.x, base.y]]), 2.2 * r1)])
    n = len(flights)
    drawn = (f"{len(paths.flights)} of {n} paths drawn (evenly spaced by UAV id)"
             if len(paths.flights) < n else f"all {n} paths")
    ax.set_title(f"Deployment from the base: full after {deployment.recovery_time:.1f} s\n{drawn}")
    fig.legend(handles=handles, loc="outside lower center", ncols=3, frameon=False, fontsize=8)
    return fig
