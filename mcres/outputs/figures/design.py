"""Issue 18's figures: success against fleet size (a design sweep), and each UAV's effective
coverage ``E_k`` as a map."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
from matplotlib.figure import FigureBase

from .style import _cell_corners, _draw_area, _figure, _frame_map, _styled


def _shown(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def success_vs_fleet(points: list[dict], fig: FigureBase | None = None) -> FigureBase:
    """Success rate with its 95 % interval against the number of UAVs, one line per value of
    the swept parameters other than the one that sets the fleet size (``points``: the design
    sweep's points of ``summary.json``, headline left out)."""
    fig = _figure(7.0, 4.2, fig)
    ax = fig.subplots()
    params = list(points[0]["design"]["values"])
    # The parameters that change the fleet size go along x; the others name the lines.
    sizes = {name: {p["design"]["values"][name]: p["design"]["uavs"] for p in points}
             for name in params}
    fleet = [n for n in params if len(set(sizes[n].values())) > 1]
    others = [n for n in params if n not in fleet]
    lines = defaultdict(list)
    for p in points:
        key = ", ".join(f"{n} = {_shown(p['design']['values'][n])}" for n in others)
        lines[key].append(p)
    for key, members in lines.items():
        members = sorted(members, key=lambda p: p["design"]["uavs"])
        x = np.array([p["design"]["uavs"] for p in members])
        rate = np.array([p["success"]["rate"] for p in members])
        lo = np.array([p["success"]["ci"][0] for p in members])
        hi = np.array([p["success"]["ci"][1] for p in members])
        ax.errorbar(x, rate, yerr=[rate - lo, hi - rate], marker="o", capsize=3,
                    label=key or None)
    ax.set_xlabel("fleet size (UAVs)" + (f", set by {', '.join(fleet)}" if fleet else ""))
    ax.set_ylabel("success rate")
    ax.set_ylim(min(0.0, ax.get_ylim()[0]), 1.02)
    ax.set_title("Success against fleet size")
    if any(lines):
        ax.legend(fontsize=8, loc="lower right")
    return fig


@_styled
def effective_coverage_map(packing, coverage: dict, fig: FigureBase | None = None) -> FigureBase:
    """Every leaf coloured by its UAV's effective coverage ``E_k`` (m^2; ``coverage`` from
    :meth:`mcres.geometry.packing.Packing.effective_coverage`), over the area."""
    from matplotlib.collections import PolyCollection

    fig = _figure(7.5, 6.6, fig)
    ax = fig.subplots()
    _draw_area(ax, packing.area)
    values = np.asarray(coverage["per_uav"]) / 1e4  # hectares read better than m^2
    cells = PolyCollection(_cell_corners(packing, 1, packing.cells[0]), array=values,
                           cmap="viridis", edgecolor="white", linewidth=0.3, zorder=3)
    ax.add_collection(cells, autolim=False)
    fig.colorbar(cells, ax=ax, label="effective coverage E_k (ha)", shrink=0.8)
    _frame_map(ax, packing)
    ax.set_title(f"Effective coverage: sum {coverage['total'] / 1e4:,.1f} ha over an area of "
                 f"{coverage['area'] / 1e4:,.1f} ha (overlap {coverage['overlap'] / 1e4:,.1f} ha)")
    return fig
