"""``mcres export`` against the clients that read its files (SPEC 11): pymavlink's waypoint
loader, QGroundControl's plan structure (as MAVSDK's importer checks it), shapely for GeoJSON
and fastkml for KML. Positions are checked by projecting back to local metres."""

import csv
import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, shape

from mcres.config import Transitions, load_config
from mcres.export import folder as export_folder
from mcres.export.folder import write_export as export
from mcres.geometry.levels import altitude, loiter_radius
from mcres.sim.model import Model
from mcres.sim.scenario import scenario_document, scenarios
from mcres.transits.flights import default_base

mavwp = pytest.importorskip("pymavlink.mavwp")
mavutil = pytest.importorskip("pymavlink.mavutil")
fastkml = pytest.importorskip("fastkml")

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
FAILED = [3, 17, 42, 60, 61, 62]  # includes a whole block, so some UAVs are lent or promoted
HALF_METRE = 0.5


@pytest.fixture(scope="module")
def uh():
    return Model(load_config(CONFIGS / "uh_geo.yaml"))


@pytest.fixture(scope="module")
def campus():
    # Without transitions (no arrival search to compile): the break-in point is the circle's
    # point nearest to where the UAV comes from.
    config = load_config(CONFIGS / "campus_geo.yaml")
    return Model(config.model_copy(update={"transitions": Transitions(enabled=False)}))


def local(model, lon, lat):
    x, y = model.config.area.frame.from_lonlat(np.asarray(lon, float), np.asarray(lat, float))
    return np.stack([np.asarray(x), np.asarray(y)], axis=-1)


def read_index(folder: Path) -> list[dict]:
    with open(folder / "index.csv", newline="") as f:
        return list(csv.DictReader(f))


def expected_state(model, failed):
    """Per active UAV: (level, centre) from ``mcres scenario``'s document."""
    if failed is None:
        return {u: (1, c) for u, c in enumerate(model.packing.centers(1))}
    doc = scenario_document(model, scenarios(model, [failed], flights=True)[0])
    return {u["id"]: (u["level"], np.asarray(u["center"])) for u in doc["uavs"]
            if u["status"] == "active"}


@pytest.mark.parametrize("failed", [None, FAILED], ids=["plan", "recovered"])
def test_waypoint_files_load_in_pymavlink_and_loiter_on_the_plans_circles(uh, tmp_path, failed):
    out, _ = export(uh, "wpl", tmp_path / "wpl", failed)
    state, vehicle = expected_state(uh, failed), uh.config.vehicle
    rows = read_index(out)
    assert [int(r["uav"]) for r in rows] == sorted(state)  # the failed UAVs have no mission
    base = default_base(uh.config)
    for row in rows:
        u = int(row["uav"])
        level, center = state[u]
        loader = mavwp.MAVWPLoader()
        assert loader.load(str(out / row["file"])) == 4
        home, takeoff, join, loiter = (loader.wp(k) for k in range(4))
        assert local(uh, home.y, home.x) == pytest.approx([base.x, base.y], abs=HALF_METRE)
        assert takeoff.command == mavutil.mavlink.MAV_CMD_NAV_TAKEOFF
        assert loiter.command == mavutil.mavlink.MAV_CMD_NAV_LOITER_UNLIM == 17
        assert loiter.frame == join.frame == mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
        assert loiter.param3 == -loiter_radius(vehicle, level)  # counter-clockwise
        assert loiter.z == join.z == altitude(vehicle, level) == float(row["alt"])
        assert local(uh, loiter.y, loiter.x) == pytest.approx(center, abs=HALF_METRE)
        assert local(uh, float(row["lon"]), float(row["lat"])) == pytest.approx(center, abs=HALF_METRE)
        # The break-in point lies on the circle.
        gap = np.hypot(*(local(uh, join.y, join.x) - center))
        assert gap == pytest.approx(loiter_radius(vehicle, level), abs=HALF_METRE)
    if failed is not None:
        assert {int(r["level"]) for r in rows} >= {1, 2}
        assert not any((out / f"uav_{u:03d}.waypoints").exists() for u in FAILED)


def mavsdk_import(plan: dict) -> list:
    """The checks of MAVSDK's QGC plan importer (mission_raw/mission_import.cpp), with the
    items as pymavlink MISSION_ITEM messages."""
    assert plan["version"] == 1 and plan["fileType"] == "Plan"
    mission = plan["mission"]
    assert mission["version"] == 2 and len(mission["plannedHomePosition"]) == 3
    assert plan["geoFence"]["version"] == 2 and plan["rallyPoints"]["version"] == 2
    items = []
    for seq, item in enumerate(mission["items"], start=1):
        assert item["type"] == "SimpleItem"
        assert {"command", "autoContinue", "frame", "params"} <= set(item)
        assert len(item["params"]) == 7
        p = [float("nan") if v is None else v for v in item["params"]]
        fields = [0, 0, seq, item["frame"], item["command"], int(seq == 1),
                  int(item["autoContinue"]), *p]
        if mavutil.mavlink20():  # as pymavlink's own waypoint reader builds its messages
            fields.append(mavutil.mavlink.MAV_MISSION_TYPE_MISSION)
        items.append(mavutil.mavlink.MAVLink_mission_item_message(*fields))
    return items


def test_qgc_plans_have_qgroundcontrols_structure_and_the_area_as_fences(campus, tmp_path):
    out, _ = export(campus, "qgc", tmp_path / "qgc")
    rows = read_index(out)
    assert len(rows) == campus.packing.n_leaves
    area = campus.packing.area
    for row in rows[:: max(1, len(rows) // 20)]:  # a sample: every file has the same shape
        plan = json.loads((out / row["file"]).read_text())
        loader = mavwp.MAVWPLoader()
        for item in mavsdk_import(plan):
            loader.add(item)
        assert loader.count() == 3 and loader.wp_is_loiter(2)
        loiter = loader.wp(2)
        center = campus.packing.centers(1)[int(row["uav"])]
        assert local(campus, loiter.y, loiter.x) == pytest.approx(center, abs=HALF_METRE)
        # Home is the config's base, given there in lat/lon.
        assert plan["mission"]["plannedHomePosition"] == pytest.approx([52.2039, 0.1141, 0.0], abs=1e-9)
        fences = plan["geoFence"]["polygons"]
        assert [f["inclusion"] for f in fences] == [True, False]  # the area, then its lake
        rings = [local(campus, [p[1] for p in f["polygon"]], [p[0] for p in f["polygon"]])
                 for f in fences]
        fence = Polygon(rings[0], rings[1:])
        assert fence.is_valid and fence.symmetric_difference(area).area < 1e-6 * area.area
        join, base = local(campus, loader.wp(1).y, loader.wp(1).x), default_base(campus.config)
        toward_base = np.asarray([base.x, base.y]) - center
        expected = center + 60.0 * toward_base / np.hypot(*toward_base)  # r_1 = 60 m
        assert join == pytest.approx(expected, abs=HALF_METRE)


def test_geojson_layers_round_trip_through_shapely(uh, tmp_path):
    out, state = export(uh, "geojson", tmp_path / "gis", FAILED)
    layers = {p.stem: json.loads(p.read_text())["features"] for p in out.glob("*.geojson")}
    packing, vehicle = uh.packing, uh.config.vehicle
    (area,) = layers["area"]
    geometry = shape(area["geometry"])
    assert geometry.is_valid and geometry.exterior.is_ccw  # RFC 7946
    back = Polygon(local(uh, *np.asarray(geometry.exterior.coords).T))
    assert back.symmetric_difference(packing.area).area < 1e-6 * packing.area.area
    for level, count in packing.counts().items():
        cells = [shape(f["geometry"]) for f in layers[f"cells_level_{level}"]]
        assert len(cells) == count and all(c.is_valid for c in cells)
        square = Polygon(local(uh, *np.asarray(cells[0].exterior.coords).T))
        assert square.area == pytest.approx(packing.side(level) ** 2, rel=1e-6)
    occupied = {f["properties"]["uav"] for lv in range(1, packing.levels + 1)
                for f in layers[f"cells_level_{lv}"]} - {None}
    assert occupied == {m.uav for m in state.missions}
    expected = expected_state(uh, FAILED)
    assert len(layers["circles"]) == len(expected)
    for feature in layers["circles"]:
        u, level = feature["properties"]["uav"], feature["properties"]["level"]
        ring = np.asarray(shape(feature["geometry"]).exterior.coords)
        assert ring.shape == (65, 3) and np.all(ring[:, 2] == altitude(vehicle, level))
        radius = np.hypot(*(local(uh, ring[:, 0], ring[:, 1]) - expected[u][1]).T)
        assert np.allclose(radius, loiter_radius(vehicle, level), atol=HALF_METRE)
    movers = {u for u, (level, _) in expected.items() if level >= 2}
    assert {f["properties"]["uav"] for f in layers["moves"]} == movers
    assert all(shape(f["geometry"]).geom_type == "LineString" for f in layers["moves"])
    assert shape(layers["base"][0]["geometry"]).geom_type == "Point"


@pytest.mark.parametrize("which, failed", [("campus", None), ("uh", FAILED)])
def test_kml_parses_with_fastkml_and_holds_every_layer(request, tmp_path, which, failed):
    model = request.getfixturevalue(which)
    out, state = export(model, "kml", tmp_path / "kml", failed)
    text = (out / f"{model.config.name}.kml").read_text()
    ET.fromstring(text)  # well-formed XML
    document = fastkml.kml.KML.from_string(text.encode()).features[0]
    folders = {f.name: f.features for f in document.features}
    moves = {"moves": sum(m.moved_from is not None for m in state.missions)} if failed else {}
    assert {k: len(v) for k, v in folders.items()} == {
        "area": 1, **{f"cells_level_{lv}": c for lv, c in model.packing.counts().items()},
        "circles": len(state.missions), "base": 1, **moves}
    assert not failed or moves["moves"] > 0
    (area,) = folders["area"]
    holes = len(shapely.geometry.shape(area.geometry).interiors)
    assert holes == len(model.packing.area.interiors) == (1 if which == "campus" else 0)
    for mark in folders["circles"]:
        ring = np.asarray(shapely.geometry.shape(mark.geometry).exterior.coords)
        level = int(mark.extended_data.elements[1].value)  # uav, level, radius_m, altitude_m
        assert ring.shape == (65, 3) and np.all(ring[:, 2] == altitude(model.config.vehicle, level))


def test_an_area_with_no_place_on_the_map_exits_2_naming_area_origin_before_jax(tmp_path):
    code = ("import sys\n"
            "from mcres.cli import main\n"
            f"code = main(['export', {str(CONFIGS / 'uh.yaml')!r}, '--format', 'qgc', "
            f"'--out', {str(tmp_path / 'out')!r}])\n"
            "print(code, ','.join(m for m in ('jax', 'scipy', 'matplotlib') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.stdout.split() == ["2"], done.stdout + done.stderr
    assert "area.origin: the area has no place on the map" in done.stderr
    assert not any(tmp_path.iterdir())  # nothing written


def test_a_failed_export_leaves_the_existing_folder_as_it_was(uh, tmp_path, monkeypatch):
    out = tmp_path / "missions"
    export(uh, "wpl", out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def broken(*args):
        raise OSError("disk full")

    monkeypatch.setattr(export_folder, "index_csv", broken)
    with pytest.raises(OSError):
        export(uh, "qgc", out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["missions"]  # no staging left behind
