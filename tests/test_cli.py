"""The command line: JSON contracts, the run folder, and bad input (exit 2, no traceback)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from mcres.cli import main

ROOT = Path(__file__).resolve().parent.parent
UH = ROOT / "configs" / "uh.yaml"

GOOD = """
area: {x: [0, 500, 500, 0], y: [0, 0, 400, 400]}
vehicle: {min_loiter_radius: 60, speed: 15}
failures: {model: k_of_n, k: 3}
"""


def mcres(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "mcres.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


def test_plan_json_lists_leaves_in_spec_order(capsys):
    assert main(["plan", str(UH), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["cells"] == {"1": 153, "2": 48, "3": 12, "4": 4}
    assert [leaf["id"] for leaf in doc["leaves"]] == list(range(153))
    assert doc["leaf_side"] == 80.0 and doc["origin"] == [50.0, 50.0]
    first = doc["leaves"][0]
    assert set(first) == {"id", "i", "j", "center", "side", "weight"}
    assert first["center"] == [50 + (first["i"] + 0.5) * 80, 50 + (first["j"] + 0.5) * 80]


def test_scenario_json_follows_the_contract(capsys):
    assert main(["scenario", str(UH), "--fail", "3,17,42", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["failed"] == [3, 17, 42] and doc["success"] is True
    assert {"failed", "success", "qoc", "coverage", "levels", "uavs", "moves", "uncovered"} <= set(doc)
    statuses = [u["status"] for u in doc["uavs"]]
    assert statuses.count("failed") == 3 and len(statuses) == 153
    for move in doc["moves"]:
        assert move["kind"] in {"promote", "lend", "lender-promote"}
        assert move["to_level"] == 2 and move["from_level"] == 1
    moved = {m["uav"] for m in doc["moves"]}
    for u in doc["uavs"]:
        if u["id"] in moved:
            assert u["level"] == 2 and u["loiter_radius"] == 160 and u["altitude"] == 160


def test_scenario_fail_file_prints_a_list(tmp_path, capsys):
    f = tmp_path / "fails.txt"
    f.write_text("1,2\n\n5\n")
    assert main(["scenario", str(UH), "--fail-file", str(f), "--json"]) == 0
    docs = json.loads(capsys.readouterr().out)
    assert [d["failed"] for d in docs] == [[1, 2], [5]]


def test_run_writes_the_run_folder(tmp_path):
    config = tmp_path / "tiny.yaml"
    config.write_text(GOOD + "sweep: {param: failures.k, values: [0, 6]}\n")
    out = tmp_path / "out"
    assert main(["run", str(config), "--trials", "300", "--out", str(out), "--no-report", "--quiet"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "accumulators.npz", "config.yaml", "summary.csv", "summary.json"]
    summary = json.loads((out / "summary.json").read_text())
    assert [p["params"]["k"] for p in summary["points"]] == [3, 0, 6]
    assert summary["provenance"]["trials"] == 300
    assert set(summary["provenance"]["timings_s"]) == {
        "startup", "packing", "compile", "arrival_tables", "simulation"}  # no report here
    assert not list(tmp_path.glob(".out.*")), "no staging folder is left behind"
    # The report, rebuilt from the folder alone by the command line.
    assert main(["report", str(out)]) == 0
    assert (out / "report.html").stat().st_size > 0 and (out / "report.pdf").stat().st_size > 0


# case -> (text replacing part of GOOD, or appended to it; a word the message must contain)
AREA = "area: {x: [0, 500, 500, 0], y: [0, 0, 400, 400]}"
VEHICLE = "vehicle: {min_loiter_radius: 60, speed: 15}"
FAILURES = "failures: {model: k_of_n, k: 3}"
BAD = {
    "self-intersecting": ((AREA, "area: {x: [0, 100, 0, 100], y: [0, 100, 100, 0]}"), "area"),
    "zero area": ((AREA, "area: {x: [0, 100, 200], y: [0, 0, 0]}"), "area"),
    "too few vertices": ((AREA, "area: {x: [0, 100], y: [0, 0]}"), "area"),
    "x and y lengths": ((AREA, "area: {x: [0, 100, 100], y: [0, 0]}"), "area"),
    "NaN": ((AREA, "area: {x: [0, .nan, 100], y: [0, 0, 100]}"), "area.x"),
    "infinite": ((AREA, "area: {x: [0, .inf, 100], y: [0, 0, 100]}"), "area.x"),
    "hole outside": ((AREA, AREA[:-1] + ", holes: [{x: [600, 700, 700], y: [0, 0, 90]}]}"), "area.holes.0"),
    "holes overlap": ((AREA, AREA[:-1] + ", holes: [{x: [100, 300, 300, 100], y: [100, 100, 300, 300]},"
                                      " {x: [200, 400, 400, 200], y: [200, 200, 350, 350]}]}"),
                      "area.holes.1"),
    "r_min": ((VEHICLE, "vehicle: {min_loiter_radius: 0}"), "vehicle.min_loiter_radius"),
    "too fine": ((VEHICLE, "vehicle: {min_loiter_radius: 0.05, speed: 0.5}"), "min_loiter_radius >="),
    "bank": ((VEHICLE, "vehicle: {min_loiter_radius: 60, speed: 15, max_bank_deg: 90}"),
             "vehicle.max_bank_deg"),
    "climb": ((VEHICLE, "vehicle: {min_loiter_radius: 60, speed: 15, max_climb_deg: 50}"),
              "vehicle.max_climb_deg"),
    "enum": ("packing: {leaf_side: huge}", "packing.leaf_side"),
    "cluster radius": ((FAILURES, "failures: {model: cluster, count: 2, radius: -5}"), "failures.radius"),
    "sweep value": ("sweep: {param: failures.k, values: [1, -4]}", "sweep"),
    "wrong type": ((VEHICLE, "vehicle: {min_loiter_radius: wide}"), "vehicle.min_loiter_radius"),
    "fov": ((VEHICLE, "vehicle: {min_loiter_radius: 60, speed: 15, fov_deg: 95}"), "vehicle.fov_deg"),
    "turn radius": ((VEHICLE, "vehicle: {min_loiter_radius: 20, speed: 30}"), "turn radius"),
    "levels": ("packing: {levels: 9}", "packing.levels"),
    "k above fleet": ((FAILURES, "failures: {model: k_of_n, k: 10000}"), "failures.k"),
    "p outside": ((FAILURES, "failures: {model: iid, p: 1.5}"), "failures.p"),
    "unknown model": ((FAILURES, "failures: {model: meteor}"), "failures"),
    "unknown key": ("colour: red", "colour"),
    "unknown sweep": ("sweep: {param: vehicle.colour, values: [1]}", "vehicle has no 'colour'"),
    "sweep point": ("sweep: {param: vehicle.speed, values: [15, 300]}",
                    "sweep point vehicle.speed = 300"),
    "unsweepable": ("sweep: {param: run.trials, values: [1]}", "run cannot be swept"),
    "mission sweep": ("mission: {duration_s: 600, mtbf_s: 900}\n"
                      "sweep: {param: mission.mtbf_s, values: [600, 0]}",
                      "sweep point mission.mtbf_s = 0"),
    "comms sweep": ("comms: {range_m: 300, heartbeat_s: 1, timeout_beats: 3}\n"
                    "sweep: {param: comms.range_m, values: [200, -5]}",
                    "sweep point comms.range_m = -5"),
    "comms sweep beats": ("comms: {range_m: 300, heartbeat_s: 1, timeout_beats: 3}\n"
                          "sweep: {param: comms.timeout_beats, values: [2.5]}",
                          "comms.timeout_beats"),
    "old comms sweep": ("comms: {range_m: 300, heartbeat_s: 1, timeout_beats: 3, "
                        "sweep: {param: range_m, values: [200]}}", "comms.sweep"),
    "sortie lending": ("mission: {duration_s: 600, mtbf_s: 900}\npolicy: {lending: false}",
                       "policy.lending"),
    "grid at": ("sweep: [{param: vehicle.speed, values: [15]}, {param: failures.k, values: [1]}]"
                "\nexpect: [{metric: success_rate, op: '>=', value: 0.9, at: 15}]",
                "expect.0.at"),
    "trials": ("run: {trials: 0}", "run.trials"),
    "yaml syntax": ("oops: [1, 2", "YAML syntax"),
    "yaml tag": ("name: !!python/name:os.system x", "tag"),
    "custom tag": ("name: !secret x", "tag"),
}


def bad_config(tmp_path, patch) -> Path:
    text = GOOD.replace(*patch) if isinstance(patch, tuple) else GOOD + patch + "\n"
    assert text != GOOD
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_config_exits_2_naming_the_field(tmp_path, case, capsys):
    patch, field = BAD[case]
    path = bad_config(tmp_path, patch)
    out = tmp_path / "out"
    code = main(["run", str(path), "--trials", "10", "--out", str(out), "--no-report", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("mcres: error:") and field.lower() in err.lower(), err
    assert "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("args, field", [
    (["run", "missing.yaml"], "no such file"),
    (["scenario", str(UH), "--fail", "3,999"], "--fail"),
    (["scenario", str(UH), "--fail", "3,x"], "--fail"),
    (["scenario", str(UH), "--fail", "3,3"], "--fail"),
    (["run", str(UH), "--trials", "0"], "--trials"),
])
def test_bad_command_line_exits_2(args, field):
    result = mcres(*args)
    assert result.returncode == 2, result.stderr
    assert field in result.stderr and "Traceback" not in result.stderr


def test_non_utf8_and_empty_files_exit_2(tmp_path):
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"name: \xff\xfe\n")
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    listing = tmp_path / "list.yaml"
    listing.write_text("- 1\n- 2\n")
    folder = tmp_path / "folder.yaml"
    folder.mkdir()
    for path, words in [(binary, "UTF-8"), (empty, "empty"), (listing, "mapping"),
                        (folder, "directory")]:
        result = mcres("plan", path)
        assert result.returncode == 2 and words in result.stderr, result.stderr


def test_bench_writes_its_line_and_scaling_table(tmp_path):
    config = tmp_path / "small.yaml"
    config.write_text(GOOD + "transitions: {phase_grid: 36}\n")
    done = mcres("bench", config, "--trials", 256, "--repeats", 1, "--reference-sample", 2,
                 "--scaling", "128,256", "--dubins-pairs", 1000, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    line = json.loads(done.stdout.strip().splitlines()[-1])
    saved = json.loads((tmp_path / "reports" / "bench" / "small.json").read_text())
    assert saved["line"] == line
    assert line["trials"] == 256 and line["repeats"] == 1
    assert line["engine_trials_per_s"] > 0 and line["rules_only_trials_per_s"] > 0
    assert line["reference_trials_per_s"] > 0 and line["first_pass_s"] > 0
    assert line["transit_rows"] >= line["transit_classes"] >= 1
    # engine_trials_per_s is rounded to 0.1: the product agrees to within the leaf count
    assert abs(line["leaf_trials_per_s"] - line["engine_trials_per_s"] * line["leaves"]) <= line["leaves"]
    assert [row["trials"] for row in saved["scaling"]] == [128, 256]
    table = (tmp_path / "reports" / "bench" / "small_scaling.csv").read_text().splitlines()
    assert table[0].startswith("leaves,trials,seconds") and len(table) == 3
    assert line["dubins_pairs"] == 1000 and line["dubins_s"] > 0
    assert "reference: " in done.stdout and "warm-up pass" in done.stdout


@pytest.mark.parametrize("args", [["cache"], ["plan", str(UH), "--json"]])
def test_a_reader_that_goes_away_gets_no_traceback(args):
    # `mcres plan --json | head -c 100`: the pipe is closed before the command prints
    p = subprocess.Popen([sys.executable, "-m", "mcres.cli", *args],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()
    _, err = p.communicate(timeout=120)
    assert (p.returncode, err) == (1, b"")
