"""The report's table of a design sweep (issue 18): every point's swept values, its fleet and
its estimates. The maps and curves above it are the headline's, since every point of such a
sweep may have a packing of its own."""

from __future__ import annotations

from ..figures.design import effective_coverage_map, success_vs_fleet
from ..folder import SavedRun
from .captions import FigureSpec
from .tables import Table


def _value(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def design_table(run: SavedRun) -> Table:
    """One row per point of the sweep (the headline first), from ``summary.json``."""
    points = run.summary["points"]
    params = list(points[0]["design"]["values"])
    levels = max(len(p["design"]["cells"]) for p in points)
    timed = all("recovery_time" in p for p in points)
    rows = []
    for k, p in enumerate(points):
        d, (lo, hi) = p["design"], p["success"]["ci"]
        rows.append([
            "headline" if k == 0 else str(k),
            *(_value(d["values"][name]) for name in params),
            str(d["uavs"]), f"{d['leaf_side']:g}",
            " / ".join(str(d["cells"].get(str(lv), 0)) for lv in range(1, levels + 1)),
            f"{p['success']['rate']:.4f}", f"[{lo:.4f}, {hi:.4f}]",
            f"{p['qoc']['mean']:.4f}",
            *([f"{p['recovery_time']['p95']:.2f}"] if timed else []),
        ])
    return Table(
        "table-design", f"Design sweep over {' x '.join(params)} "
                        f"({points[0]['trials']:,} trials per point)",
        ["point", *params, "UAVs", "leaf side (m)", "cells per level 1/…/" + str(levels),
         "success rate", "95 % interval", "QoC (mean)",
         *(["recovery time 95 % (s)"] if timed else [])],
        rows,
        note="Each point re-packs the area when its geometry changes; the maps and curves "
             "above are the headline setting's.",
    )


def design_figure(run: SavedRun) -> FigureSpec:
    """Success against fleet size over the design sweep's points (the headline left out)."""
    points = run.summary["points"][1:]
    return FigureSpec(
        "fig-design", "Success against fleet size",
        f"Every point of the design sweep ({points[0]['trials']:,} trials each): the share of "
        "trials that end in full coverage, with its 95 % interval, against the number of UAVs "
        "the point's packing deploys; one line per value of the other swept parameters.",
        lambda fig: success_vs_fleet(points, fig=fig))


def coverage_figure(run: SavedRun) -> FigureSpec:
    """The headline packing's effective coverage per UAV, as a map."""
    packing = run.model.packing
    coverage = packing.effective_coverage(run.config.vehicle)
    row = packing.footprints[0]
    return FigureSpec(
        "fig-effective-coverage", "Effective coverage per UAV",
        f"Each leaf coloured by its UAV's effective coverage E_k: the part of the area inside "
        f"the annulus its level-1 footprint (r_c = h_1 tan θ = {row['footprint_radius']:.1f} m) "
        f"sweeps over one loiter, its outer radius {row['outer_radius']:.1f} m around "
        f"the leaf centre (no blind hole: the cell is seen). The sum of E_k exceeds the area by "
        f"the total overlap, {coverage['overlap'] / 1e4:,.1f} ha.",
        lambda fig: effective_coverage_map(packing, coverage, fig=fig))
