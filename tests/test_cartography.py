"""The plan map's furniture (SPEC 11, issue 20): scale bar, north arrow, lon/lat ticks."""

import math
from pathlib import Path

import pytest
from matplotlib.axes import Axes
from matplotlib.text import Annotation
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar
from pyproj import Proj

from mcres.config import load_config
from mcres.geometry.packing import build_packing
from mcres.outputs.figures import deployment_map
from mcres.outputs.figures.cartography import nice_length, north_angle

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


@pytest.mark.parametrize("extent, length", [(1300, 200), (5200, 1000), (480, 50), (90, 10)])
def test_the_scale_bar_is_a_round_length_near_a_fifth_of_the_view(extent, length):
    assert nice_length(extent) == length


def test_north_is_turned_by_the_projections_meridian_convergence():
    frame = load_config(CONFIGS / "campus_geo.yaml").area.frame  # UTM 31N, 2.9 deg west of 3 E
    lon, lat = frame.to_lonlat(600.0, 500.0)
    convergence = Proj(frame.crs).get_factors(lon, lat).meridian_convergence
    assert abs(convergence) > 2  # far enough from the central meridian to matter
    assert math.degrees(north_angle(frame, 600.0, 500.0)) - 90 == pytest.approx(convergence, abs=1e-3)
    assert north_angle(None, 0.0, 0.0) == math.pi / 2  # a metric area: y is north


def _map_axes(fig) -> Axes:
    return next(ax for ax in fig.axes if ax.get_xlabel() == "x (m)")


def test_a_geographic_plan_map_has_lonlat_ticks_where_the_graticule_crosses_its_edges():
    config = load_config(CONFIGS / "campus_geo.yaml")
    frame = config.area.frame
    fig = deployment_map(build_packing(config), config.vehicle, frame=frame)
    fig.canvas.draw()
    ax = _map_axes(fig)
    assert any(isinstance(a, AnchoredSizeBar) for a in ax.artists)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    top, right = ax.child_axes  # secondary axes: longitude on top, latitude on the right
    lon_ticks = [(x, t.get_text()) for x, t in zip(top.get_xticks(), top.get_xticklabels())
                 if x0 <= x <= x1]
    lat_ticks = [(y, t.get_text()) for y, t in zip(right.get_yticks(), right.get_yticklabels())
                 if y0 <= y <= y1]
    assert len(lon_ticks) >= 3 and len(lat_ticks) >= 3
    for x, text in lon_ticks:
        lon, _ = frame.to_lonlat(x, y1)
        assert text.endswith("°E") and float(text[:-2]) == pytest.approx(lon, abs=1e-6)
    for y, text in lat_ticks:
        _, lat = frame.to_lonlat(x1, y)
        assert text.endswith("°N") and float(text[:-2]) == pytest.approx(lat, abs=1e-6)


def test_a_metric_plan_map_has_a_scale_bar_and_north_arrow_but_no_lonlat_ticks():
    config = load_config(CONFIGS / "uh.yaml")
    fig = deployment_map(build_packing(config), config.vehicle)
    ax = _map_axes(fig)
    assert any(isinstance(a, AnchoredSizeBar) for a in ax.artists)
    assert "N" in [t.get_text() for t in ax.texts] and not ax.child_axes
    (arrow,) = [t for t in ax.texts if isinstance(t, Annotation)]
    (hx, hy), (tx, ty) = arrow.xy, arrow.xyann
    assert hx == pytest.approx(tx) and hy > ty  # straight up the page: y is north
