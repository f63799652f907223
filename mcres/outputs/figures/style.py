"""What every figure shares: colours per level, type sizes, labels, and the map helpers."""

from __future__ import annotations

import functools

import matplotlib as mpl
import numpy as np
from matplotlib.collections import EllipseCollection, PolyCollection
from matplotlib.figure import Figure, FigureBase
from matplotlib.patches import Patch
from matplotlib.patches import Polygon as PolygonPatch

from ...geometry.packing import Packing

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


#: Passed as ``fig`` to a figure function: it stops where it would make its figure and
#: :func:`figure_size` returns the size it chose (the report sizes each page before drawing
#: the figure into it, and building every figure twice for that was a tenth of the report).
SIZE_ONLY = object()


class _Sized(Exception):
    def __init__(self, size: tuple[float, float]):
        super().__init__(size)
        self.size = size


def figure_size(draw) -> tuple[float, float]:
    """The size (inches) that ``draw(fig)``, a figure function of one argument, gives its
    figure, without building it."""
    try:
        fig = draw(SIZE_ONLY)
    except _Sized as sized:
        return sized.size
    return tuple(fig.get_size_inches())  # a figure made without :func:`_figure`


def _figure(width: float, height: float, fig: FigureBase | None) -> FigureBase:
    """A new figure of the given size (inches), or ``fig`` when the caller gives one (the
    report draws each figure into a subfigure of a PDF page, under its heading)."""
    if fig is SIZE_ONLY:
        raise _Sized((width, height))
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
