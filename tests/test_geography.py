"""Areas on the map (SPEC 11): lon/lat and GeoJSON areas projected to local metres, metric
areas anchored by an origin, and bad geometry named by its field. No JAX here."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from pyproj import Geod, Transformer

from mcres.config import ConfigError, load_config, parse_config
from mcres.geometry.packing import build_packing

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
VEHICLE = "vehicle: {min_loiter_radius: 80}\nfailures: {model: k_of_n, k: 1}\n"
#: A quadrilateral around the University of Houston (lon, lat), about 1 x 1.1 km.
HOUSTON = {"crs": "EPSG:4326", "x": [-95.35, -95.34, -95.34, -95.35],
           "y": [29.72, 29.72, 29.73, 29.73]}
WGS84 = Geod(ellps="WGS84")


def geo_config(area: dict, name: str = "geo"):
    return parse_config(yaml.safe_dump({"area": area}) + VEHICLE, name=name)


def test_a_lonlat_area_is_projected_to_the_utm_zone_of_its_centroid_and_back():
    config = geo_config(HOUSTON)
    frame, local = config.area.frame, config.area.local
    assert frame.crs == "EPSG:32615"  # Houston, 95.3 W, is in UTM zone 15 north
    assert min(local.x) >= 0 and min(local.y) >= 0 and min(min(local.x), min(local.y)) < 1
    lon, lat = frame.to_lonlat(local.x, local.y)
    assert max(abs(a - b) for a, b in zip(lon, HOUSTON["x"])) < 1e-9
    assert max(abs(a - b) for a, b in zip(lat, HOUSTON["y"])) < 1e-9
    # The packing's area against the geodesic area: UTM's scale factor within 0.9996..1.0004
    # near the central meridian changes areas by less than 0.1 %.
    geodesic, _ = WGS84.polygon_area_perimeter(HOUSTON["x"], HOUSTON["y"])
    assert build_packing(config).area.area == pytest.approx(abs(geodesic), rel=1e-3)


def test_project_to_names_the_metric_crs():
    config = geo_config({**HOUSTON, "project_to": "EPSG:3857"})
    assert config.area.frame.crs == "EPSG:3857"
    lon, lat = config.area.frame.to_lonlat(config.area.local.x[2], config.area.local.y[2])
    assert (lon, lat) == pytest.approx((-95.34, 29.73), abs=1e-9)


def test_a_metric_origin_puts_local_zero_there_with_x_east_and_y_north():
    config = load_config(CONFIGS / "uh_geo.yaml")
    frame = config.area.frame
    assert frame.to_lonlat(0.0, 0.0) == pytest.approx((-95.348, 29.714), abs=1e-12)
    assert config.area.local is config.area  # metres in, metres used
    for (x, y), azimuth in [((1000.0, 0.0), 90.0), ((0.0, 1000.0), 0.0)]:
        lon, lat = frame.to_lonlat(x, y)
        forward, _, distance = WGS84.inv(-95.348, 29.714, lon, lat)
        assert distance == pytest.approx(1000.0, abs=0.01)
        assert forward == pytest.approx(azimuth, abs=1e-3)
    # The same packing as the metric UH config: the origin changes nothing but the map.
    assert build_packing(config).counts() == build_packing(load_config(CONFIGS / "uh.yaml")).counts()


def test_a_geojson_area_is_read_relative_to_the_config_with_its_hole():
    config = load_config(CONFIGS / "campus_geo.yaml")
    assert config.area.frame.crs == "EPSG:32631" and len(config.area.holes) == 1
    ring = json.loads((CONFIGS / "campus.geojson").read_text())["features"][0]["geometry"]
    inline = geo_config({"crs": "EPSG:4326",
                         "x": [p[0] for p in ring["coordinates"][0][:-1]],
                         "y": [p[1] for p in ring["coordinates"][0][:-1]],
                         "holes": [{"x": [p[0] for p in ring["coordinates"][1][:-1]],
                                    "y": [p[1] for p in ring["coordinates"][1][:-1]]}]})
    assert config.area.local == inline.area.local
    packing = build_packing(config)
    assert len(packing.area.interiors) == 1 and packing.n_leaves > 200


def test_the_resolved_config_reloads_to_the_same_local_area(tmp_path):
    # The run folder keeps config.model_dump(); mcres report parses it again.
    config = load_config(CONFIGS / "campus_geo.yaml")
    dumped = yaml.safe_dump(config.model_dump(mode="json", exclude_none=True))
    assert "geojson" not in dumped  # the run folder does not depend on the file
    again = parse_config(dumped, folder=tmp_path)
    assert again.area.local == config.area.local and again.area.frame == config.area.frame


def test_plan_json_gives_every_centre_in_metres_and_lonlat(capsys):
    from mcres.cli import main

    assert main(["plan", str(CONFIGS / "campus_geo.yaml"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    geo = doc["geo"]
    to_local = Transformer.from_crs("EPSG:4326", geo["crs"], always_xy=True)
    assert len(doc["leaves"]) == 292
    for leaf in doc["leaves"]:
        x, y = to_local.transform(*leaf["lonlat"])
        assert (x - geo["offset"][0], y - geo["offset"][1]) == pytest.approx(leaf["center"], abs=1e-6)


@pytest.mark.parametrize("area, field, problem", [
    ({**HOUSTON, "y": [29.72, 29.72, 91.0, 29.73]}, "area.y.2", "latitude 91 is outside [-90, 90]"),
    ({**HOUSTON, "crs": "EPSG:999999"}, "area.crs", "unknown CRS"),
    ({**HOUSTON, "project_to": "EPSG:4326"}, "area.project_to", "not a projected CRS in metres"),
    ({"x": [0, 1, 1], "y": [0, 0, 1], "project_to": "EPSG:32615"}, "area.project_to", "needs area.crs"),
    ({**HOUSTON, "origin": {"lat": 1, "lon": 2}}, "area.origin", "for metric areas only"),
    ({"x": [0, 1, 1], "y": [0, 0, 1], "origin": {"lat": 95, "lon": 2}}, "area.origin.lat", "less than"),
    ({"crs": "EPSG:4326", "x": [-95.35, -95.34], "y": [29.72, 29.73]}, "area", "at least 3 vertices"),
    ({"geojson": "missing.geojson"}, "area.geojson", "no such file"),
    ({"geojson": "a.geojson", "x": [0, 1, 1]}, "area.geojson", "not both"),
])
def test_bad_geography_is_named_by_its_field(area, field, problem):
    with pytest.raises(ConfigError) as err:
        geo_config(area)
    assert err.value.field == field and problem in err.value.problem


def test_a_self_intersecting_lonlat_area_and_a_bad_geojson_exit_2_naming_the_field(tmp_path):
    bowtie = {"crs": "EPSG:4326", "x": [-95.35, -95.34, -95.35, -95.34],
              "y": [29.72, 29.73, 29.73, 29.72]}
    (tmp_path / "bowtie.yaml").write_text(yaml.safe_dump({"area": bowtie}) + VEHICLE)
    (tmp_path / "line.geojson").write_text(json.dumps(
        {"type": "Feature", "geometry": {"type": "LineString", "coordinates": [[0, 0], [1, 1]]}}))
    (tmp_path / "line.yaml").write_text("area: {geojson: line.geojson}\n" + VEHICLE)
    for name, message in [("bowtie", "area: the outer polygon is not valid: Self-intersection"),
                          ("line", "area.geojson: ")]:
        done = subprocess.run([sys.executable, "-m", "mcres.cli", "plan", str(tmp_path / f"{name}.yaml")],
                              capture_output=True, text=True)
        assert done.returncode == 2 and message in done.stderr, done.stderr
        assert "Traceback" not in done.stderr


def test_a_base_in_lonlat_is_placed_in_local_metres():
    from mcres.transits.flights import default_base

    config = load_config(CONFIGS / "campus_geo.yaml")
    base = default_base(config)
    assert config.area.frame.to_lonlat(base.x, base.y) == pytest.approx((0.1141, 52.2039), abs=1e-10)
    assert base.x < 0  # west of the site, whose outline starts at x >= 0


@pytest.mark.parametrize("area, base, field, problem", [
    ({"x": [0, 1000, 1000], "y": [0, 0, 1000]}, {"lat": 1, "lon": 2}, "base.lat", "needs an area on the map"),
    (HOUSTON, {"lat": 29.72, "lon": -95.35, "x": 0}, "base", "not both"),
    (HOUSTON, {"lat": 29.72}, "base.lon", "lat and lon go together"),
    (HOUSTON, {"x": 0}, "base.y", "required key is missing"),
    (HOUSTON, {"heading": 0}, "base.x", "required key is missing"),
])
def test_a_bad_base_is_named(area, base, field, problem):
    with pytest.raises(ConfigError) as err:
        parse_config(yaml.safe_dump({"area": area, "base": base}) + VEHICLE)
    assert err.value.field == field and problem in err.value.problem
