"""Map furniture for the figures over the area: a scale bar, a north arrow and, for an area on
the map (SPEC 11), longitude / latitude ticks along the top and right edges.

The axes stay in local metres (x east, y north of the projected grid). On the map, true north
differs from the grid's +y by the projection's convergence, so the arrow is turned by it at
the middle of the view; the ticks mark where round meridians cross the top edge and round
parallels the right edge, so they are exact there even though the graticule is not quite
parallel to the axes.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.font_manager import FontProperties
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

#: Tick spacings to choose from, degrees (about 1 m to 100 km at mid latitudes).
DEGREE_STEPS = (1e-5, 2e-5, 5e-5, 1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2, 2e-2, 5e-2, 0.1,
                0.2, 0.5, 1.0)


def nice_length(extent: float) -> float:
    """A round length (1, 2 or 5 times a power of ten) near a fifth of ``extent``, metres."""
    target = max(extent / 5.0, 1e-9)
    power = 10.0 ** math.floor(math.log10(target))
    return max(s * power for s in (1.0, 2.0, 5.0) if s * power <= target)


def add_scale_bar(ax) -> float:
    """A scale bar in the lower right corner; returns its length, metres."""
    x0, x1 = ax.get_xlim()
    length = nice_length(x1 - x0)
    label = f"{length / 1000:g} km" if length >= 1000 else f"{length:g} m"
    ax.add_artist(AnchoredSizeBar(ax.transData, length, label, "lower right", pad=0.4,
                                  sep=3, frameon=True, size_vertical=0,
                                  fontproperties=FontProperties(size=8)))
    return length


def north_angle(frame, x: float, y: float) -> float:
    """The direction of true north at local ``(x, y)``, radians counter-clockwise from +x
    (pi / 2 without a frame, where y is north by definition)."""
    if frame is None:
        return math.pi / 2
    lon, lat = frame.to_lonlat(x, y)
    nx, ny = frame.from_lonlat(lon, lat + 1e-4)  # about 11 m north
    return math.atan2(ny - y, nx - x)


def add_north_arrow(ax, frame=None) -> float:
    """A north arrow in the upper left corner; returns its angle (see :func:`north_angle`)."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    angle = north_angle(frame, (x0 + x1) / 2, (y0 + y1) / 2)
    # In data units: the map's aspect is equal, so a direction there is one on the page.
    length = 0.08 * min(x1 - x0, y1 - y0)
    tail = np.array([x0 + 0.07 * (x1 - x0), y1 - 0.07 * (y1 - y0) - length])
    head = tail + length * np.array([math.cos(angle), math.sin(angle)])
    ax.annotate("", xy=head, xytext=tail, arrowprops=dict(arrowstyle="-|>", color="black",
                                                          lw=1.2), zorder=20)
    ax.text(*(head + 0.25 * length * np.array([math.cos(angle), math.sin(angle)])), "N",
            ha="center", va="center", fontsize=9, fontweight="bold", zorder=20)
    return angle


def _step(span: float) -> float:
    return next((s for s in DEGREE_STEPS if span / s <= 6), DEGREE_STEPS[-1])


def _crossings(values: np.ndarray, along: np.ndarray, step: float):
    """Positions along an edge where ``values`` (monotonic samples) pass multiples of ``step``."""
    if values[-1] < values[0]:
        values, along = values[::-1], along[::-1]
    first = math.ceil(values[0] / step)
    ticks = [k * step for k in range(first, math.floor(values[-1] / step) + 1)]
    return np.interp(ticks, values, along), ticks


def _label(value: float, step: float, positive: str, negative: str) -> str:
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))
    return f"{abs(value):.{decimals}f}°{positive if value >= 0 else negative}"


def add_lonlat_ticks(ax, frame) -> None:
    """Longitude ticks along the top edge and latitude ticks along the right edge."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    xs, ys = np.linspace(x0, x1, 200), np.linspace(y0, y1, 200)
    lon_top, _ = frame.to_lonlat(xs, np.full_like(xs, y1))
    _, lat_right = frame.to_lonlat(np.full_like(ys, x1), ys)
    lon_top, lat_right = np.asarray(lon_top), np.asarray(lat_right)
    step = _step(lon_top.max() - lon_top.min())
    where, ticks = _crossings(lon_top, xs, step)
    top = ax.secondary_xaxis("top")
    top.set_xticks(where, [_label(t, step, "E", "W") for t in ticks])
    step = _step(lat_right.max() - lat_right.min())
    where, ticks = _crossings(lat_right, ys, step)
    right = ax.secondary_yaxis("right")
    right.set_yticks(where, [_label(t, step, "N", "S") for t in ticks])
    for axis in (top, right):
        axis.tick_params(labelsize=7)


def add_map_furniture(ax, frame=None) -> None:
    """Scale bar and north arrow; with a :class:`~mcres.config.geography.GeoFrame`, also the
    longitude / latitude ticks. Call after the axes' limits are final."""
    add_scale_bar(ax)
    add_north_arrow(ax, frame)
    if frame is not None:
        add_lonlat_ticks(ax, frame)
