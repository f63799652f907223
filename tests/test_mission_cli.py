"""Sorties on the command line (SPEC 8): the run's mission block, the gate's metrics,
``scenario --then`` and bad input."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import SORTIES

from mcres.cli import main
from mcres.config import ConfigError, parse_config
from mcres.outputs.report.mission import BATCH_FIGURES
from mcres.sim.events import run_events
from mcres.sim.mission import mission_summary, run_mission
from mcres.sim.model import Model

ROOT = Path(__file__).resolve().parent.parent
UH = ROOT / "configs" / "uh.yaml"
SORTIE = ROOT / "configs" / "uh_sortie.yaml"

SMALL = SORTIES + "run: {trials: 64}\n"


def weights(model):
    total = model.tables.total_weight
    return total, total * 2 ** (model.tables.levels - 1)


def mcres(*args):
    return subprocess.run([sys.executable, "-m", "mcres.cli", *map(str, args)],
                          capture_output=True, text=True)


def test_run_of_sorties_writes_the_mission_block_and_figures(tmp_path):
    config = tmp_path / "small.yaml"
    config.write_text(SMALL)
    out = tmp_path / "out"
    # The command line gives JAX a device per core and splits each chunk over them.
    result = mcres("run", config, "--out", out, "--quiet")
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    m = summary["mission"]
    # The sorties run after the plain trials, and the time line says how long they took.
    assert list(summary["provenance"]["timings_s"])[-2:] == ["sorties", "report"]
    assert summary["provenance"]["timings_s"]["sorties"] > 0
    model = Model(parse_config(SMALL))
    here = mission_summary(model.config, run_mission(model), *weights(model))
    # ... and the same sorties in this process, on one device, give the same block: the
    # command line ran the program it saved in the cache folder, this is the traced function.
    assert {k: v for k, v in m.items() if k != "trials_per_s"} == json.loads(json.dumps(
        {k: v for k, v in here.items() if k != "trials_per_s"}))
    assert m["trials"] == 64 and m["duration_s"] == 3600 and m["mtbf_s"] == 1200
    s = m["survival"]
    assert s["time_s"][0] == 0 and s["time_s"][-1] == 3600
    assert all(a >= b for a, b in zip(s["fraction"], s["fraction"][1:]))  # never recovers
    assert all(lo <= f <= hi for lo, f, hi in zip(s["ci_low"], s["fraction"], s["ci_high"]))
    assert s["fraction"][-1] == pytest.approx(1 - m["loss_time"]["lost_fraction"])
    assert 0 <= m["loss_time"]["p05"] <= m["loss_time"]["p50"] <= 3600
    for key in ("coverage_over_time", "qoc_over_time"):
        c = m[key]
        # (The mean may lie outside the 5-95 % band: a few sorties at 0 pull it below p05.)
        assert all(lo <= hi for lo, hi in zip(c["p05"], c["p95"]))
        assert all(0 <= mean <= 1 for mean in c["mean"]) and c["mean"][0] == 1.0
    assert m["qoc_over_time"]["mean"][0] <= 1.0 and m["qoc_mean"]["mean"] < 1.0
    html = (out / "report.html").read_text()
    assert "fig-survival" in html and "fig-coverage-time" in html
    # A run of sorties leads with the sortie; the plain batch at t = 0 comes second.
    assert html.index("table-mission") < html.index("table-headline")
    listed = re.findall(r'href="#(fig-[a-z-]+)"', html)  # the figures' list, in order
    assert listed[:3] == ["fig-survival", "fig-coverage-time", "fig-sortie-example"]
    # Nobody fails at t = 0 here: the plain run's figures would show an untouched fleet.
    assert "fig-deployment" in listed and not set(BATCH_FIGURES) & set(listed)
    assert 'id="table-scenario"' not in html
    assert html.index("sorties of 1 h") < html.index("No trial fails a UAV at t = 0")


def test_bench_times_the_sorties_it_says_it_ran(capsys):
    import jax

    from mcres.bench import print_result
    from mcres.sim.benchmark import bench

    config = parse_config(SMALL)
    line = bench(config, 64, repeats=1, reference_sample=0)["line"]
    events = run_mission(Model(config)).events / 64  # the same 64 sorties (seed, trials)
    assert line["mission_trials"] == 64 and line["mission_transits"] == "instantaneous"
    assert line["mission_events_mean"] == round(events, 2) and events > 1
    assert line["mission_devices"] == len(jax.local_devices())
    # the time of one event on one device: the devices' seconds over every event timed
    per_event = 1e6 * line["mission_devices"] / (line["mission_trials_per_s"] * events)
    assert line["mission_event_us"] == pytest.approx(per_event, rel=1e-3, abs=0.006)  # rounded
    print_result({"line": line, "scaling": []}, [])
    said = capsys.readouterr().out
    assert f"{events:.1f} events each, transits instantaneous; " in said
    assert f"{line['mission_event_us']:.2f} us an event on each of " in said


def test_check_judges_sortie_metrics(tmp_path, capsys):
    config = tmp_path / "gate.yaml"
    # At MTBF 1200 s over an hour 95 % of the fleet fails: coverage is lost in some
    # sorties, so full survival at the end is false and survival at t = 0 is true.
    config.write_text(SMALL + """expect:
  - {metric: "survival_at:0", op: ">=", value: 0.9}
  - {metric: mission_coverage_mean, op: "<=", value: 1.0}
  - {metric: "survival_at:3600", op: ">=", value: 0.999}
""")
    code = main(["check", str(config), "--trials", "256", "--json"])
    doc = json.loads(capsys.readouterr().out)
    verdicts = {v["metric"]: v["verdict"] for v in doc["verdicts"]}
    assert verdicts == {"survival_at:0": "PASS", "mission_coverage_mean": "PASS",
                        "survival_at:3600": "FAIL"}
    assert code == 1


@pytest.mark.parametrize("patch, field", [
    ("mission: {duration_s: 3600, mtbf_s: 1200}", None),
    ("mission: {duration_s: 0, mtbf_s: 2000}", "mission.duration_s"),
    ("mission: {duration_s: -5, mtbf_s: 2000}", "mission.duration_s"),
    ("mission: {duration_s: 3600, mtbf_s: 0}", "mission.mtbf_s"),
    ("mission: {duration_s: 3600, mtbf_s: -1}", "mission.mtbf_s"),
])
def test_bad_mission_exits_2_naming_the_field(tmp_path, patch, field, capsys):
    if field is None:
        return  # the good block itself, kept in the table for contrast
    config = tmp_path / "bad.yaml"
    config.write_text(SMALL.replace("mission: {duration_s: 3600, mtbf_s: 1200}", patch))
    out = tmp_path / "out"
    code = main(["run", str(config), "--out", str(out), "--quiet", "--no-report"])
    err = capsys.readouterr().err
    assert code == 2 and field in err and "Traceback" not in err
    assert not out.exists()


def test_sortie_metrics_need_a_mission(tmp_path, capsys):
    config = tmp_path / "plain.yaml"
    config.write_text(SMALL.replace("mission: {duration_s: 3600, mtbf_s: 1200}",
                                    "failures: {model: k_of_n, k: 1}")
                      + 'expect:\n  - {metric: "survival_at:60", op: ">=", value: 0.5}\n')
    assert main(["check", str(config)]) == 2
    assert "mission" in capsys.readouterr().err


def test_scenario_then_gives_every_event_and_the_final_state(capsys):
    assert main(["scenario", str(UH), "--fail", "17", "--then", "300:18", "--then", "900:40,41",
                 "--phase", "0.3", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    events = doc["events"]
    assert [e["time"] for e in events] == [0, 300, 900]
    assert [e["new_failures"] for e in events] == [[17], [18], [40, 41]]
    assert events[-1]["failed"] == [17, 18, 40, 41]
    for e in events:
        for m in e["moves"]:
            assert m["path"] is None or m["path"]["transit_time"] > 0
        assert e["recovery_time"] >= 0
    assert doc["final"]["uavs"] == events[-1]["uavs"]
    # The first event is the plain scenario, paths included, at the phase rounded to the
    # phase grid (sorties keep their phases on it, transits/sortie.py): 0.3 rad is grid
    # value 17 of 360. The two time their flights from different tables (to float32), and
    # where a level's candidate references tie on the latest arrival to round-off (UAV 17's
    # does over a range of them) they may choose different ones: same times, other join-in.
    grid_phase = str(2 * math.pi * 17 / 360)
    assert main(["scenario", str(UH), "--fail", "17", "--phase", grid_phase, "--json"]) == 0
    plain = json.loads(capsys.readouterr().out)
    skip = ("phase_reference", "join_in", "word")
    drop = lambda doc: {k: v for k, v in doc.items() if k not in skip}  # noqa: E731
    first = drop({k: events[0][k] for k in plain})
    plain = drop(plain)
    for doc in (first, plain):
        doc["moves"] = [{**m, "path": drop(m["path"])} for m in doc["moves"]]
    assert_close(first, plain)


def assert_close(got, want, where="doc"):
    """Equal structures; numbers to float32 round-off."""
    if isinstance(want, dict):
        assert got.keys() == want.keys(), where
        for k in want:
            assert_close(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert len(got) == len(want), where
        for k, (g, w) in enumerate(zip(got, want)):
            assert_close(g, w, f"{where}[{k}]")
    elif isinstance(want, float):
        assert got == pytest.approx(want, rel=1e-5, abs=1e-3), where
    else:
        assert got == want, where


@pytest.mark.parametrize("then, words", [
    (["300:18", "200:19"], "times must increase"),
    (["0:18"], "times must increase"),
    (["300:17"], "already failed"),
    (["300:18", "400:18"], "already failed"),
    (["300:999"], "out of range"),
    (["soon:18"], "TIME:IDS"),
    (["300:x"], "not a UAV id"),
])
def test_bad_then_exits_2(then, words):
    args = ["scenario", UH, "--fail", "17"]
    for t in then:
        args += ["--then", t]
    result = mcres(*args)
    assert result.returncode == 2 and "--then" in result.stderr and words in result.stderr
    assert "Traceback" not in result.stderr and not result.stdout


@pytest.mark.parametrize("block, field", [
    ("policy: {lending: false}", "policy.lending"),
    ("comms: {range_m: 300, heartbeat_s: 1, timeout_beats: 3}", "comms"),
])
def test_events_over_time_refuse_what_they_would_ignore(block, field):
    model = Model(parse_config(UH.read_text() + "\n" + block + "\n"))
    with pytest.raises(ConfigError) as err:
        run_events(model, [(0, [17]), (300, [18])])
    assert err.value.field == field
