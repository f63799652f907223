"""The sensor footprint decides whether a UAV covers its cell (issue 18, SPEC 2's r_c).

Over one loiter the footprint of radius ``r_c = h tan(theta)`` sweeps the annulus between
``max(0, r - r_c)`` and ``r + r_c``; the cell is seen iff that annulus holds the whole cell.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from mcres.config import ConfigError, load_config
from mcres.geometry.packing import build_packing

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def _uh(**vehicle):
    config = load_config(CONFIGS / "uh.yaml")
    return config.model_copy(update={"vehicle": config.vehicle.model_copy(update=vehicle)})


def test_a_10_degree_camera_on_the_uh_vehicle_exits_2_naming_fov(tmp_path):
    text = (CONFIGS / "uh.yaml").read_text().replace("fov_deg: 45", "fov_deg: 10")
    assert "fov_deg: 10" in text
    path = tmp_path / "narrow.yaml"
    path.write_text(text)
    done = subprocess.run([sys.executable, "-m", "mcres.cli", "plan", str(path)],
                          capture_output=True, text=True)
    assert done.returncode == 2, done.stderr
    assert done.stderr.startswith("mcres: error: vehicle.fov_deg:")
    assert "smallest angle that sees it is 45 degrees" in done.stderr
    assert "Traceback" not in done.stderr


def test_45_degrees_on_the_uh_vehicle_sits_on_the_boundary_and_passes():
    # r_min = h_1 = 80 m: r_c = 80 tan(45°) = 79.99999999999999 m, no blind hole within 1e-9.
    rows = build_packing(_uh(fov_deg=45)).footprints
    assert [row["seen"] for row in rows] == [True] * 4
    assert [row["blind_hole_radius"] for row in rows] == [0.0] * 4


def test_the_smallest_angle_is_computed_from_radius_and_altitude():
    # r_1 = 80 m at h_1 = 100 m: the footprint must reach the centre, tan(theta) >= 0.8.
    need = math.degrees(math.atan(0.8))  # 38.6598...
    with pytest.raises(ConfigError) as err:
        build_packing(_uh(base_altitude=100, fov_deg=need - 1e-3))
    assert err.value.field == "vehicle.fov_deg"
    printed = float(err.value.problem.split("smallest angle that sees it is ")[1].split()[0])
    assert need <= printed <= need + 1e-4
    assert build_packing(_uh(base_altitude=100, fov_deg=printed)).footprints[0]["seen"]


def test_plan_json_gives_every_level_its_footprint_blind_hole_and_seen():
    done = subprocess.run([sys.executable, "-m", "mcres.cli", "plan",
                           str(CONFIGS / "uh.yaml"), "--json"], capture_output=True, text=True)
    doc = json.loads(done.stdout)
    rows = doc["footprints"]
    coverage = doc["effective_coverage"]
    assert len(coverage["per_uav"]) == len(doc["leaves"]) == 153
    assert coverage["union"] == pytest.approx(coverage["area"], rel=1e-6)  # UH is all seen
    assert [row["level"] for row in rows] == [1, 2, 3, 4]
    for row in rows:
        s = 2.0 ** (row["level"] - 1)
        assert row["loiter_radius"] == 80 * s and row["altitude"] == 80 * s
        assert row["footprint_radius"] == pytest.approx(80 * s, rel=1e-12)
        assert row["outer_radius"] == pytest.approx(160 * s, rel=1e-12)
        assert row["cell_circumradius"] == pytest.approx(80 * s / math.sqrt(2), rel=1e-12)
        assert row["blind_hole_radius"] == 0.0 and row["seen"] is True


def test_a_blind_hole_is_the_loiter_radius_less_the_footprint():
    # fov 30° at h_1 = 80 m: r_c = 46.19 m, blind hole 80 - 46.19 = 33.81 m at level 1.
    with pytest.raises(ConfigError, match=r"blind hole of radius 33\.8 m"):
        build_packing(_uh(fov_deg=30))


def test_effective_coverage_is_the_area_inside_each_uavs_swept_disk():
    # A 1600 m square, r_1 = h_1 = 100 m at 45°: each footprint sweeps the disk of radius
    # r_1 + r_c = 200 m around its leaf centre; a leaf 2 leaves from the edge has it whole.
    from mcres.config import parse_config

    config = parse_config("""
area: {x: [0, 1600, 1600, 0], y: [0, 0, 1600, 1600]}
vehicle: {min_loiter_radius: 100, base_altitude: 100}
packing: {levels: 2}
failures: {model: k_of_n, k: 0}
""")
    packing = build_packing(config)
    coverage = packing.effective_coverage(config.vehicle)
    e = dict(zip(map(tuple, packing.cells[0]), coverage["per_uav"]))
    assert e[(7, 7)] == pytest.approx(math.pi * 200**2, rel=1e-3)
    # the corner leaf's disk (centre 50 m from both edges) is cut by them: a quarter disk, the
    # 50 m square between centre and corner, and two strips of the disk 50 m wide
    corner = math.pi * 200**2 / 4 + 50 * 50 + 2 * (
        200**2 * math.asin(50 / 200) / 2 + 50 * math.sqrt(200**2 - 50**2) / 2)
    assert e[(0, 0)] == pytest.approx(corner, rel=1e-3)
    assert coverage["union"] == pytest.approx(1600**2, rel=1e-9)
    assert coverage["overlap"] == pytest.approx(sum(coverage["per_uav"]) - coverage["union"])
