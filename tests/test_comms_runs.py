"""The Monte Carlo over radio links (SPEC 9): held to the plain run and to the reference,
one compile per sweep, the summary block, the gate's metrics."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

from mcres.cli import main
from mcres.config import Comms
from mcres.engine.comms import comms_tables, run_heard
from mcres.engine.failures import build_failure_tables, sampler
from mcres.engine.rules import recover_batch
from mcres.reference.comms import recover_heard as reference_heard
from mcres.sim.model import Model
from mcres.sim.radio_mc import run_comms
from mcres.sim.simulator import Simulator

TRIALS = 256


def _with(config, **comms):
    return Model(config.model_copy(update={"comms": Comms(**comms)}))


def test_everyone_linked_matches_the_plain_run(uh_config):
    """Same trials (fold_in per index), a range that links every pair: the comms pass's
    successes and covered weight are the plain headline's, and nothing goes unheard."""
    model = _with(uh_config.with_run(trials=TRIALS), range_m=1e5, heartbeat_s=1,
                  timeout_beats=1)
    point = run_comms(model, TRIALS, seed=3, times=False)
    plain = Simulator(Model(uh_config), chunk_size=TRIALS).run_point(0, TRIALS, 3)
    assert point["trials"] == plain.trials == TRIALS
    assert point["success"] == plain.success
    assert point["covered_weight"] == plain.covered_weight
    assert point["n_undetected"] == 0 and point["n_unreached"] == 0 and point["n_movers"] > 0


def test_monte_carlo_rows_match_the_reference(uh_config):
    """The chunk program's per-trial rows against the reference, on the failed sets that
    trial keys draw (a range of 100 m: edge neighbours only, so some losses go unheard)."""
    config = uh_config.model_copy(update={"failures": type(uh_config.failures)(
        model="k_of_n", k=40)})
    model = _with(config, range_m=100, heartbeat_s=1, timeout_beats=2)
    packing = model.packing
    fail, params = sampler([config.failures], packing.n_leaves)
    ftables = build_failure_tables(packing)
    ct = comms_tables(packing, config.vehicle, 100.0)
    key, index = jax.random.key(5), jnp.arange(32, dtype=jnp.int32)
    rows = jax.device_get(run_heard(model.tables, ct, ftables, params[0], key, index,
                                    fail=fail, recover=recover_batch))
    keys = jax.vmap(lambda t: jax.random.fold_in(key, t))(index)
    masks = np.asarray(jax.vmap(lambda k: fail(k, ftables, params[0]))(keys))
    seen = 0
    for t in range(32):
        ref, radio = reference_heard(packing, config.vehicle, model.config.comms,
                                     np.nonzero(masks[t])[0].tolist())
        assert bool(rows["success"][t]) == ref.success
        assert int(rows["n_undetected"][t]) == len(radio.undetected)
        assert int(rows["n_movers"][t]) == len(radio.hops)
        assert int(rows["n_unreached"][t]) == len(radio.unreached)
        seen += len(radio.undetected) + len(radio.unreached)
    assert seen > 0


def test_a_comms_sweep_is_an_ordinary_sweep(uh_config):
    """`sweep: {param: comms.range_m}` (issue 17 item 6): one point per range, each with its
    own radio estimates (recovery time from the failure among them); the radio's program
    compiles once for the sweep; the plain points stay the plain run's."""
    from mcres.sim.simulate import simulate

    config = type(uh_config).model_validate({
        **uh_config.model_dump(exclude={"sweep", "expect"}),
        "comms": {"range_m": 1000, "heartbeat_s": 1, "timeout_beats": 3, "hop_latency_s": 0.5},
        "sweep": {"param": "comms.range_m", "values": [60, 100, 1200]}})
    before = run_heard._cache_size()
    result = simulate(config, trials=64, seed=0)
    assert run_heard._cache_size() - before <= 1  # one program for the whole sweep
    s = result.comms
    assert s["paper_bound_m"] == pytest.approx(np.sqrt(2) * 640)
    assert s["meets_paper_bound"] is True and s["sweep"]["param"] == "comms.range_m"
    r60, r100, r1200 = s["sweep"]["points"]
    assert [p["values"] for p in (r60, r100, r1200)] == [{"comms.range_m": v}
                                                         for v in (60, 100, 1200)]
    # 60 m is less than a leaf side: nobody is linked, every failure is a hole.
    assert r60["undetected_rate"] == 1.0 and r60["success_rate"]["mean"] == 0.0
    assert r60["news_latency_mean_s"] is None and r60["recovery_time"]["p95"] == 0
    assert r1200["meets_paper_bound"] and not r100["meets_paper_bound"]
    assert r1200["undetected_rate"] == 0.0 and r1200["success_rate"]["mean"] == 1.0
    assert r100["news_latency_mean_s"] >= 3.0
    for p in (r100, r1200, s):  # counted from the failure: the detection delay is in it
        rt = p["recovery_time"]
        assert 3.0 < rt["p05"] <= rt["p50"] <= rt["p95"] and p["distance_mean"] > 0
    # Same trials, same plain estimates at every point: the radio does not touch them.
    plain = [pt["success"]["count"] for pt in result.summary()["points"]]
    assert len(plain) == 4 and all(x == plain[0] for x in plain)


def _run_check(tmp_path, config: dict, capsys) -> tuple[int, str, str]:
    """``mcres check`` in this process (the programs of this worker's other tests at hand):
    exit code, stdout, stderr."""
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(config))
    code = main(["check", str(path), "--trials", "200"])
    out, err = capsys.readouterr()
    return code, out, err


def test_gate_judges_undetected_rate(tmp_path, capsys):
    from test_comms import CONFIGS

    config = yaml.safe_load((CONFIGS / "uh_radio.yaml").read_text())
    config["comms"]["range_m"] = 60  # links nobody: every failure undetected
    config.pop("sweep")
    # Nobody is reached, nobody flies: the radio's recovery time is 0, so ">= 3 s" fails.
    config["expect"].append({"metric": "radio_recovery_time_p95", "op": ">=", "value": 3.0})
    code, out, err = _run_check(tmp_path, config, capsys)
    assert code == 1, out + err
    lines = out.splitlines()
    assert any("undetected_rate" in line and "FAIL" in line for line in lines), out
    assert any("radio_recovery_time_p95" in line and "FAIL" in line for line in lines)
    config.pop("comms")
    code, out, err = _run_check(tmp_path, config, capsys)
    assert code == 2 and "comms" in err


def test_summary_json_has_the_comms_block(tmp_path, capsys):
    """`mcres run` of uh_radio.yaml's layout (two of its ranges and a coarse phase grid, to keep
    the test short): the comms block per sweep point and the report's table and range
    figure."""
    from test_comms import CONFIGS

    config = yaml.safe_load((CONFIGS / "uh_radio.yaml").read_text())
    assert config["sweep"]["param"] == "comms.range_m"
    config["sweep"]["values"] = [100, 1200]
    config["transitions"] = {"phase_grid": 72}  # a coarse grid: cheaper arrival rows, same code
    path = tmp_path / "radio.yaml"
    path.write_text(yaml.safe_dump(config))
    out = tmp_path / "run"
    assert main(["run", str(path), "--trials", "64", "--out", str(out)]) == 0, \
        capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    comms = summary["comms"]
    assert [p["range_m"] for p in comms["sweep"]["points"]] == [100, 1200]
    assert summary["provenance"]["timings_s"]["radio"] > 0  # the radio pass, timed
    assert all(p["recovery_time"]["mean"] > 3.0 for p in comms["sweep"]["points"])
    html = (out / "report.html").read_text()
    assert "fig-comms-range" in html and "meets the paper&#39;s bound" in html
    assert "recovery time p95 (s)" in html


def test_without_comms_nothing_changes(uh_config):
    """No `comms:`: the scenario goes the plain way (same document, no comms part), and a
    run's summary has no comms block."""
    from mcres.sim.radio import any_scenarios
    from mcres.sim.scenario import scenario_document, scenarios
    from mcres.sim.simulate import simulate

    model = Model(uh_config)
    fail = [3, 17, 42]
    plain = scenario_document(model, scenarios(model, [fail], 0.0, flights=False)[0])
    routed = scenario_document(model, any_scenarios(model, [fail], 0.0, flights=False)[0])
    assert routed == plain and "comms" not in routed
    result = simulate(uh_config.model_copy(update={"sweep": None}), trials=64)
    assert result.comms is None and "comms" not in result.summary()
