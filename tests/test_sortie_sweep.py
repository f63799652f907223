"""``sweep:`` over ``mission.*`` (issue 16): every point of the sweep is a Monte Carlo of
sorties on its own ``mission:``, laid out as the comms sweep lays out its points; the gate
judges sortie metrics per point; bad sweep values exit 2 naming the field."""

from __future__ import annotations

import json

import pytest
from conftest import SORTIES

from mcres.cli import main
from mcres.config import parse_config
from mcres.sim.mission import mission_summary, run_mission
from mcres.sim.model import Model

BASE = SORTIES + "run: {trials: 48, seed: 3}\n"
SWEEP = BASE + "sweep: {param: mission.mtbf_s, values: [600, 2400, 1200]}\n"


def _alone(text: str) -> dict:
    """The mission block of one config's sorties, run here on their own."""
    model = Model(parse_config(text))
    total = model.tables.total_weight
    block = mission_summary(model.config, run_mission(model), total,
                            total * 2 ** (model.tables.levels - 1))
    return json.loads(json.dumps(block))


def _same(a: dict, b: dict) -> bool:
    drop = {"trials_per_s", "values", "sweep"}
    return {k: v for k, v in a.items() if k not in drop} == \
        {k: v for k, v in b.items() if k not in drop}


def test_each_sweep_point_is_the_sorties_of_its_own_mtbf(tmp_path):
    config = tmp_path / "sweep.yaml"
    config.write_text(SWEEP)
    out = tmp_path / "out"
    assert main(["run", str(config), "--out", str(out), "--quiet", "--no-cache"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["provenance"]["timings_s"]["sorties"] > 0  # a design run times them too
    m = summary["mission"]
    assert m["sweep"]["param"] == "mission.mtbf_s"
    points = m["sweep"]["points"]
    assert [p["values"] for p in points] == [{"mission.mtbf_s": v} for v in (600, 2400, 1200)]
    assert _same(m, _alone(BASE))  # the headline is the config's own mission:
    for p in points:
        value = p["values"]["mission.mtbf_s"]
        assert p["mtbf_s"] == value and p["trials"] == 48
        assert _same(p, _alone(BASE.replace("mtbf_s: 1200", f"mtbf_s: {value}")))
    # More failures, less survival: the three points must differ, in the expected order.
    ends = {p["mtbf_s"]: p["survival"]["fraction"][-1] for p in points}
    assert ends[600] < ends[1200] <= ends[2400]
    for p in points:
        low, high = p["loss_time"]["p05_ci"]
        assert low <= p["loss_time"]["p05"] <= high
    html = (out / "report.html").read_text()
    # The sweep's figure leads the report: it is what such a run asks.
    assert html.index('id="fig-mission-sweep"') < html.index('id="fig-survival"')
    # Nobody fails at t = 0 at any point: no plain figure, the design sweep's neither.
    assert 'id="fig-sortie-example"' in html
    assert 'id="fig-design"' not in html and 'id="fig-resilience"' not in html


def test_the_console_gives_one_sortie_line_per_sweep_point(tmp_path, capsys):
    config = tmp_path / "sweep.yaml"
    config.write_text(SWEEP)
    out = tmp_path / "out"
    assert main(["run", str(config), "--out", str(out), "--no-report", "--no-cache"]) == 0
    lines = capsys.readouterr().out.splitlines()
    m = json.loads((out / "summary.json").read_text())["mission"]
    headline = next(t for t in lines if t.startswith("sorties:"))
    assert m["transits"] == "instantaneous" and headline.endswith("; transits instantaneous")
    for p in m["sweep"]["points"]:
        value, loss = p["mtbf_s"], p["loss_time"]
        line = next(t for t in lines if t.startswith(f"  mission.mtbf_s = {value:g}:"))
        assert f"kept to the end {1 - loss['lost_fraction']:.4f}" in line
        assert f"loss time p05 {loss['p05']:g} s" in line
    # The totals give the sorties their own seconds, beside the plain trials' (48 at each
    # of the 4 settings: the headline and the 3 points).
    timings = json.loads((out / "summary.json").read_text())["provenance"]["timings_s"]
    total = next(t for t in lines if " trials in " in t)
    assert total.startswith("192 trials in ") and (
        f", 48 sorties per point in {timings['sorties']:.1f} s; results in " in total)


def test_check_judges_sortie_metrics_at_each_point(tmp_path, capsys):
    config = tmp_path / "gate.yaml"
    config.write_text(SWEEP + """expect:
  - {metric: mission_coverage_mean, op: ">=", value: 0.0, at: 600}
  - {metric: mission_coverage_mean, op: ">=", value: 0.0, at: 2400}
  - {metric: "survival_at:3600", op: ">=", value: 0.0}
""")
    assert main(["check", str(config), "--json", "--no-cache"]) == 0
    verdicts = json.loads(capsys.readouterr().out)["verdicts"]
    for v, mtbf in zip(verdicts[:2], (600, 2400)):
        alone = _alone(BASE.replace("mtbf_s: 1200", f"mtbf_s: {mtbf}"))
        assert v["estimate"] == pytest.approx(alone["coverage_mean"]["mean"], abs=1e-12)
    assert verdicts[0]["estimate"] < verdicts[1]["estimate"]
    headline = _alone(BASE)
    assert verdicts[2]["estimate"] == pytest.approx(headline["survival"]["fraction"][-1])


@pytest.mark.parametrize("sweep, words", [
    ("sweep: {param: mission.mtbf_s, values: [600, 0]}", "mission.mtbf_s"),
    ("sweep: {param: mission.mtbf_s, values: [-100]}", "mission.mtbf_s"),
    ("sweep: {param: mission.duration_s, values: [0]}", "mission.duration_s"),
])
def test_bad_sweep_values_exit_2_naming_the_field(tmp_path, capsys, sweep, words):
    config = tmp_path / "bad.yaml"
    config.write_text(BASE + sweep + "\n")
    out = tmp_path / "out"
    assert main(["run", str(config), "--out", str(out), "--quiet", "--no-cache"]) == 2
    err = capsys.readouterr().err
    assert words in err and "greater than 0" in err and "Traceback" not in err
    assert not out.exists()


def test_a_mission_sweep_needs_a_mission(tmp_path, capsys):
    config = tmp_path / "bad.yaml"
    config.write_text(BASE.replace("mission: {duration_s: 3600, mtbf_s: 1200}\n",
                                   "failures: {model: k_of_n, k: 1}\n") + "sweep: {param: mission.mtbf_s, values: [600]}\n")
    assert main(["plan", str(config)]) == 2
    assert "no mission: block" in capsys.readouterr().err


def test_sortie_metric_at_a_point_past_its_duration_is_refused(tmp_path, capsys):
    config = tmp_path / "bad.yaml"
    config.write_text(BASE + "sweep: {param: mission.duration_s, values: [1800, 3600]}\n"
                      "expect:\n  - {metric: 'survival_at:2000', op: '>=', value: 0.5, "
                      "at: 1800}\n")
    assert main(["check", str(config), "--no-cache"]) == 2
    assert "mission.duration_s = 1800" in capsys.readouterr().err


def test_check_runs_each_points_sorties_once(tmp_path, capsys, monkeypatch):
    from mcres.outputs import gate

    calls = []
    real = gate.run_mission
    monkeypatch.setattr(gate, "run_mission", lambda *a, **k: calls.append(1) or real(*a, **k))
    config = tmp_path / "gate.yaml"
    config.write_text(SWEEP + """expect:
  - {metric: mission_coverage_mean, op: ">=", value: 0.0, at: 600}
  - {metric: loss_time_p05, op: ">=", value: 0.0, at: 600}
  - {metric: mission_coverage_mean, op: ">=", value: 0.0}
  - {metric: "survival_at:3600", op: ">=", value: 0.0}
""")
    assert main(["check", str(config), "--json", "--no-cache"]) == 0
    assert len(json.loads(capsys.readouterr().out)["verdicts"]) == 4
    assert len(calls) == 2  # the point at 600 and the headline, one look each


def test_the_headline_repeated_as_a_sweep_value_runs_once(tmp_path, monkeypatch):
    from mcres.sim import mission

    calls = []
    real = mission.run_mission
    monkeypatch.setattr(mission, "run_mission",
                        lambda *a, **k: calls.append(k["config"].mission.mtbf_s) or real(*a, **k))
    config = tmp_path / "sweep.yaml"
    config.write_text(SWEEP)  # the headline's 1,200 s is the sweep's third value
    out = tmp_path / "out"
    assert main(["run", str(config), "--out", str(out), "--quiet", "--no-report",
                 "--no-cache"]) == 0
    assert sorted(calls) == [600, 1200, 2400]
    m = json.loads((out / "summary.json").read_text())["mission"]
    assert _same(m["sweep"]["points"][2], m)
