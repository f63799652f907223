"""Figures drawn over the area: the deployment, an example scenario, an example sortie's
event, the criticality map."""

from __future__ import annotations

import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.figure import FigureBase
from matplotlib.lines import Line2D
from matplotlib.patches import FancyArrowPatch, Patch

from ...config import Vehicle
from ...geometry.levels import loiter_radius
from ...geometry.packing import Packing
from ...sim.accumulator import KINDS, Point
from ...sim.scenario import Scenario
from .cartography import add_map_furniture
from .style import (
    ACTIVE_FILL,
    FAILED_COLOUR,
    KIND_STYLES,
    _add_circles,
    _add_squares,
    _cell_centre,
    _cell_corners,
    _draw_area,
    _figure,
    _frame_map,
    _styled,
    level_colour,
    setting_label,
)

#: The failure a sortie's event reveals, among those before it (dark): hatched and outlined
#: in black, as every colour but black is some level's.
NEW_HATCH = "xxx"


@_styled
def deployment_map(packing: Packing, vehicle: Vehicle, fig: FigureBase | None = None,
                   frame=None) -> FigureBase:
    """The area, the packing squares of every level and the level-1 loiter circles (Fig. 4a),
    with a scale bar and a north arrow; with the area's
    :class:`~mcres.config.geography.GeoFrame` (``config.area.frame``), lon/lat ticks too.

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
    add_map_furniture(ax, frame)
    coarse = [f"{counts[lv]} level-{lv}" for lv in range(2, packing.levels + 1)]
    ax.set_title(f"{packing.n_leaves} UAVs" + (
        f" under {', '.join(coarse[:-1])}{' and ' if len(coarse) > 1 else ''}{coarse[-1]} squares"
        if coarse else ", one level"), pad=6 if frame is None else 16)  # above lon ticks
    fig.legend(handles=handles, loc="outside lower center", ncols=2, frameon=False, fontsize=8)
    return fig


@_styled
def scenario_panels(packing: Packing, vehicle: Vehicle, scenario: Scenario,
                    fig: FigureBase | None = None) -> FigureBase:
    """One failure scenario in four panels (Fig. 4a-d): the initial fleet, the failed UAVs,
    the moves with their new loiter circles, and the final layout by level."""
    fig = _figure(10.0, 9.6, fig)
    (a, b), (c, d) = _four_maps(fig, packing, vehicle, [scenario])
    r_min = vehicle.min_loiter_radius
    leaf_corners = _cell_corners(packing, 1, packing.cells[0])
    failed = np.zeros(packing.n_leaves, bool)
    failed[scenario.failed] = True

    # (a) everyone at level 1 over its leaf.
    _add_squares(a, leaf_corners, facecolor="none", edgecolor="0.55", lw=0.4,
                 linestyle=(0, (3, 2)), zorder=1)
    _add_circles(a, packing.centers(1), r_min, edgecolor=level_colour(1), lw=0.7, zorder=3)
    a.set_title(f"(a) initial fleet: {packing.n_leaves} UAVs at level 1")

    # (b) and (c) share the failure picture: survivors grey, failed dark.
    _failure_picture(b, leaf_corners, failed, 1.0)
    b.set_title(f"(b) {len(scenario.failed)} UAV{'s' if len(scenario.failed) != 1 else ''} fail"
                if scenario.failed else "(b) no UAV fails in this scenario")
    _failure_picture(c, leaf_corners, failed, 0.55)
    tally = _moves_panel(c, packing, vehicle, scenario)
    _final_panel(d, packing, vehicle, scenario, leaf_corners)
    fig.legend(handles=_scenario_legend(vehicle, scenario, tally), loc="outside lower center",
               ncols=4, frameon=False, fontsize=8)
    return fig


@_styled
def sortie_panels(packing: Packing, vehicle: Vehicle, before: Scenario, after: Scenario,
                  new: list[int], time_s: float, fig: FigureBase | None = None) -> FigureBase:
    """One event of a sortie (SPEC 8) in four panels: the plan ``before`` it, the UAVs
    ``new`` that fail at ``time_s`` (s) among those failed before, the event's moves, and
    the plan ``after`` it (its moves: the event's)."""
    fig = _figure(10.0, 9.6, fig)
    (a, b), (c, d) = _four_maps(fig, packing, vehicle, [before, after])
    leaf_corners = _cell_corners(packing, 1, packing.cells[0])
    hours = f"{time_s / 3600:.2f} h"
    active = sum(1 for lv in before.level if lv)
    _final_panel(a, packing, vehicle, before, leaf_corners,
                 title=f"(a) the plan before: {active} UAVs active")
    failed = np.zeros(packing.n_leaves, bool)
    failed[before.failed] = True
    _failure_picture(b, leaf_corners, failed, 1.0)
    _add_squares(b, leaf_corners[new], facecolor=FAILED_COLOUR, edgecolor="white",
                 hatch=NEW_HATCH, lw=0.5, zorder=3)
    for u in new:  # where the failing UAV flew (or was flying to): its cell and circle
        lv, cell = before.level[u], before.cell[u]
        centre = _cell_centre(packing, lv, cell)
        _add_squares(b, _cell_corners(packing, lv, [cell]), facecolor="none",
                     edgecolor="black", lw=1.8, linestyle="--", zorder=4)
        _add_circles(b, centre[None], loiter_radius(vehicle, lv), edgecolor="black", lw=1.2,
                     linestyle="--", zorder=4)
        b.plot(*centre, "x", color="black", ms=9, mew=2, zorder=5)
    who = ", ".join(str(u) for u in new)
    b.set_title(f"(b) UAV{'s' if len(new) > 1 else ''} {who} fail{'' if len(new) > 1 else 's'}"
                f" at {hours} ({len(before.failed)} failed before)")
    everyone = np.zeros(packing.n_leaves, bool)
    everyone[after.failed] = True
    _failure_picture(c, leaf_corners, everyone, 0.55)
    tally = _moves_panel(c, packing, vehicle, after)
    _final_panel(d, packing, vehicle, after, leaf_corners, title=(
        "(d) the plan after: full coverage" if after.success else
        f"(d) the plan after: {len(after.uncovered)} leaves uncovered") + f", QoC {after.qoc:.3f}")
    levels = sorted({lv for s in (before, after) for lv in s.level if lv})
    handles = [Patch(facecolor=level_colour(lv), alpha=0.6, edgecolor=level_colour(lv),
                     label=f"level {lv} (r = {loiter_radius(vehicle, lv):g} m)") for lv in levels]
    handles += [Patch(facecolor=FAILED_COLOUR, label=f"failed before ({len(before.failed)})"),
                Patch(facecolor=FAILED_COLOUR, edgecolor="white", hatch=NEW_HATCH,
                      label=f"failing at {hours} ({len(new)}; its circle dashed)"),
                Patch(facecolor=ACTIVE_FILL, label="leaf of an active UAV")]
    if after.uncovered:
        handles.append(Patch(facecolor="white", edgecolor="black", hatch="////",
                             label=f"uncovered leaf ({len(after.uncovered)})"))
    handles += [Line2D([], [], color="0.15", lw=1.2, linestyle=KIND_STYLES[k], label=k)
                for k in KINDS if tally[k]]
    fig.legend(handles=handles, loc="outside lower center", ncols=4, frameon=False, fontsize=8)
    return fig


def _four_maps(fig: FigureBase, packing: Packing, vehicle: Vehicle, scenarios: list):
    """A 2 x 2 grid of maps of the area, each framing every loiter circle of ``scenarios``
    (the leaves' and those above level 1), so that the four maps line up."""
    axes = fig.subplots(2, 2, sharex=True, sharey=True)
    reach = [(packing.centers(1), vehicle.min_loiter_radius)]
    for s in scenarios:
        reach += [(_cell_centre(packing, lv, s.cell[u])[None], loiter_radius(vehicle, lv))
                  for u, lv in enumerate(s.level) if lv > 1]
    for ax in axes.flat:
        _draw_area(ax, packing.area)
        _frame_map(ax, packing, reach)
        ax.label_outer()
    return axes


def _failure_picture(ax, leaf_corners: np.ndarray, failed: np.ndarray, alpha: float) -> None:
    """The leaf squares (metres), survivors grey and the ``failed`` ones dark."""
    _add_squares(ax, leaf_corners[~failed], facecolor=ACTIVE_FILL, edgecolor="white",
                 lw=0.5, alpha=alpha, zorder=1)
    _add_squares(ax, leaf_corners[failed], facecolor=FAILED_COLOUR, edgecolor="white",
                 lw=0.5, alpha=alpha, zorder=2)


def _moves_panel(ax, packing: Packing, vehicle: Vehicle, scenario: Scenario) -> dict:
    """Panel (c): every move as an arrow between cell centres, and each mover's final cell
    and loiter circle (metres) in its level's colour. Returns the number of moves per kind."""
    final = {}
    for move in scenario.moves:
        start = _cell_centre(packing, move.from_level, move.from_cell)
        end = _cell_centre(packing, move.to_level, move.to_cell)
        ax.add_patch(FancyArrowPatch(start, end, arrowstyle="-|>", mutation_scale=7, lw=0.9,
                                     color="0.15", linestyle=KIND_STYLES[move.kind],
                                     shrinkA=0, shrinkB=2, zorder=5))
        final[move.uav] = move
    for move in final.values():
        level = move.to_level
        colour = level_colour(level)
        _add_squares(ax, _cell_corners(packing, level, [move.to_cell]), facecolor=colour,
                     alpha=0.18, edgecolor=colour, lw=1.0, zorder=3)
        _add_circles(ax, _cell_centre(packing, level, move.to_cell)[None],
                     loiter_radius(vehicle, level), edgecolor=colour, lw=1.6,
                     linestyle=KIND_STYLES[move.kind], zorder=4)
    tally = {kind: sum(m.kind == kind for m in scenario.moves) for kind in KINDS}
    ax.set_title("(c) moves: " + ", ".join(
        f"{tally[k]} {label}" for k, label in
        [("promote", "promoted"), ("lend", "lent"), ("lender-promote", "lender promoted")])
        if scenario.moves else "(c) no UAV has to move")
    return tally


def _final_panel(ax, packing: Packing, vehicle: Vehicle, scenario: Scenario,
                 leaf_corners: np.ndarray, title: str | None = None) -> None:
    """Panel (d), the final layout: every active UAV's cell and loiter circle (metres) in its
    level's colour, and the leaves left uncovered hatched; ``title`` instead of the
    scenario's outcome."""
    L = packing.levels
    active = [u for u in range(packing.n_leaves) if scenario.level[u]]
    for level in range(L, 0, -1):  # coarse cells underneath, so level 1 reads on top
        ids = [u for u in active if scenario.level[u] == level]
        if not ids:
            continue
        colour = level_colour(level)
        cells = np.array([scenario.cell[u] for u in ids])
        _add_squares(ax, _cell_corners(packing, level, cells), facecolor=colour,
                     alpha=0.10 if level == 1 else 0.22, edgecolor=colour,
                     lw=0.4 if level == 1 else 1.0, zorder=1 + 0.1 * (L - level))
        centres = packing.origin + (cells + 0.5) * packing.side(level)
        _add_circles(ax, centres, loiter_radius(vehicle, level), edgecolor=colour,
                     lw=0.6 if level == 1 else 1.5, zorder=3 + level)
    if scenario.uncovered:
        _add_squares(ax, leaf_corners[scenario.uncovered], facecolor="white", edgecolor="black",
                     hatch="////", lw=0.8, zorder=8)
    outcome = ("full coverage restored" if scenario.success
               else f"{len(scenario.uncovered)} leaves uncovered")
    ax.set_title(title or f"(d) final layout: {outcome}, QoC {scenario.qoc:.3f}")


def _scenario_legend(vehicle: Vehicle, scenario: Scenario, tally: dict) -> list:
    """Legend handles of the four panels: the levels in use (loiter radius in metres), failed,
    surviving and uncovered leaves, and the kinds of move that occur (``tally``)."""
    levels_used = sorted({level for level in scenario.level if level} | {1})
    handles = [Patch(facecolor=level_colour(lv), alpha=0.6, edgecolor=level_colour(lv),
                     label=f"level {lv} ({scenario.levels.get(lv, 0)} UAVs, "
                           f"r = {loiter_radius(vehicle, lv):g} m)") for lv in levels_used]
    handles.append(Patch(facecolor=FAILED_COLOUR, label=f"failed ({len(scenario.failed)})"))
    handles.append(Patch(facecolor=ACTIVE_FILL, label="surviving leaf UAV"))
    if scenario.uncovered:
        handles.append(Patch(facecolor="white", edgecolor="black", hatch="////",
                             label=f"uncovered leaf ({len(scenario.uncovered)})"))
    handles += [Line2D([], [], color="0.15", lw=1.2, linestyle=KIND_STYLES[k], label=k)
                for k in KINDS if tally[k]]
    return handles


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
