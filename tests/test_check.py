"""``mcres check``: golden verdicts on UH, exit codes, JUnit, bad input, and the gate's own
error rates on synthetic data.

The engine tests run every UH check with 256 trials per look, so one compiled chunk serves
them all; the error-rate tests need no engine (the verdict logic is pure functions of counts).
"""

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml

from mcres.cli import main
from mcres.config import ConfigError, Expectation, parse_config
from mcres.outputs.gate import (
    FAIL,
    INCONCLUSIVE,
    PASS,
    check,
    look_confidence,
    mean_bounds,
    proportion_bounds,
    quantile_bounds,
    schedule,
    verdict,
)
from mcres.sim.accumulator import Accumulator
from mcres.sim.simulator import Simulator
from mcres.sim.stats import proportion_ci

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
TRIALS = 256  # per look; every engine test uses this chunk size
ALPHA = 0.05


def expect(*claims) -> list[Expectation]:
    return [Expectation(**c) for c in claims]


def uh_with(uh_config, *claims):
    return uh_config.model_copy(update={"expect": expect(*claims)})


def uh_text(**changes) -> str:
    """configs/uh.yaml with top-level keys replaced (``None`` drops the key)."""
    data = yaml.safe_load((CONFIGS / "uh.yaml").read_text())
    for key, value in changes.items():
        if value is None:
            data.pop(key, None)
        else:
            data[key] = value
    return yaml.safe_dump(data, sort_keys=False)


def consistent_with_at_most(hits: int, reps: int, rate: float) -> bool:
    """Whether ``hits`` of ``reps`` is consistent (99.9% exact interval) with a rate <= rate."""
    return proportion_ci(hits, reps, 0.999, method="exact")[0] <= rate


# --- golden verdicts on UH ---------------------------------------------------------------


def test_golden_verdicts_on_uh_at_seed_0(uh_config):
    config = uh_with(
        uh_config,
        {"metric": "success_rate", "op": ">=", "value": 0.95},  # 256 of 256: low 0.988
        {"metric": "qoc_mean", "op": ">=", "value": 0.95},  # about 0.886
        {"metric": "success_rate", "op": ">=", "value": 1.0},  # no finite run shows it
        {"metric": "qoc_loss_p95", "op": "<=", "value": 0.15},  # about 0.127
        {"metric": "level_mean.2", "op": "<=", "value": 19},  # 19 failures, one promotion each
        {"metric": "top_level_share.3", "op": "<=", "value": 0.5, "at": 130},  # nearly all
        {"metric": "coverage_mean", "op": ">=", "value": 0.999, "at": 19},
    )
    result = check(config, trials=TRIALS, seed=0)
    assert [v.verdict for v in result.verdicts] == [PASS, FAIL, INCONCLUSIVE, PASS, PASS, FAIL,
                                                    PASS]
    assert result.exit_code == 1 and result.trials == TRIALS and result.looks == [TRIALS]
    assert result.verdicts[5].point == {"model": "k_of_n", "k": 130}
    for v in result.verdicts:
        assert v.low <= v.estimate <= v.high


def test_the_shipped_uh_gate_passes(uh_config):
    assert uh_config.expect, "configs/uh.yaml carries the CI gate's expectations"
    result = check(uh_config, trials=TRIALS, seed=0, until_decided=True, max_trials=16 * TRIALS)
    assert [v.verdict for v in result.verdicts] == [PASS] * len(uh_config.expect)


def test_extending_trials_gives_the_totals_of_one_run(uh_model):
    simulator = Simulator(uh_model, chunk_size=TRIALS)
    stepwise = Accumulator(uh_model.tables.levels, uh_model.tables.n)
    for n in (100, 300, 2 * TRIALS):  # not on chunk boundaries
        simulator.run_point(5, n, seed=3, acc=stepwise)
    at_once = simulator.run_point(5, 2 * TRIALS, seed=3)
    for name in ("trials", "success", "failed", "covered_weight", "quality_weight"):
        assert getattr(stepwise, name) == getattr(at_once, name)
    for name in ("level_count", "level_sq", "top_level", "moves", "qoc_hist", "coverage_hist",
                 "leaf_uncovered", "leaf_high"):
        np.testing.assert_array_equal(getattr(stepwise, name), getattr(at_once, name))
    np.testing.assert_allclose([stepwise.qoc_sq, stepwise.coverage_sq],
                               [at_once.qoc_sq, at_once.coverage_sq], rtol=1e-12)


def test_sequential_mode_stops_at_the_first_look_that_decides(uh_config):
    # Looks 256, 512, 1024 at 1 - 0.05/3 each: 256 of 256 successes give a low bound of 0.984,
    # 512 of 512 give 0.992.
    config = uh_with(uh_config, {"metric": "success_rate", "op": ">=", "value": 0.99})
    result = check(config, trials=TRIALS, seed=0, until_decided=True, max_trials=4 * TRIALS)
    assert result.looks == [TRIALS, 2 * TRIALS, 4 * TRIALS]
    assert result.trials == 2 * TRIALS and result.exit_code == 0
    assert result.verdicts[0].look_confidence == pytest.approx(1 - ALPHA / 3)


def test_sequential_mode_reports_inconclusive_after_the_last_look(uh_config):
    config = uh_with(uh_config, {"metric": "success_rate", "op": ">=", "value": 1.0})
    result = check(config, trials=TRIALS, seed=0, until_decided=True, max_trials=2 * TRIALS)
    assert result.trials == 2 * TRIALS and result.exit_code == 3


# --- the command line --------------------------------------------------------------------


CLAIMS = {
    "pass": [{"metric": "success_rate", "op": ">=", "value": 0.95}],
    "fail": [{"metric": "success_rate", "op": ">=", "value": 0.95},
             {"metric": "qoc_mean", "op": ">=", "value": 0.95}],
    "inconclusive": [{"metric": "success_rate", "op": ">=", "value": 0.95},
                     {"metric": "success_rate", "op": ">=", "value": 1.0}],
}


def write_config(tmp_path, claims, name="gate") -> str:
    path = tmp_path / f"{name}.yaml"
    path.write_text(uh_text(expect=claims, name=name))
    return str(path)


@pytest.mark.parametrize("case, code", [("pass", 0), ("fail", 1), ("inconclusive", 3)])
def test_exit_codes(tmp_path, capsys, case, code):
    path = write_config(tmp_path, CLAIMS[case])
    assert main(["check", path, "--trials", str(TRIALS)]) == code
    assert {"pass": "PASS (exit 0)", "fail": "FAIL (exit 1)",
            "inconclusive": "INCONCLUSIVE (exit 3)"}[case] in capsys.readouterr().out


def test_json_lists_verdicts_with_seed_trials_and_version(tmp_path, capsys):
    path = write_config(tmp_path, CLAIMS["fail"])
    assert main(["check", path, "--trials", str(TRIALS), "--seed", "4", "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["seed"] == 4 and doc["trials"] == TRIALS and doc["mcres"]
    assert [v["verdict"] for v in doc["verdicts"]] == [PASS, FAIL]
    assert doc["verdicts"][1]["metric"] == "qoc_mean" and doc["exit_code"] == 1


def test_junit_has_one_testcase_per_expectation(tmp_path, capsys):
    claims = CLAIMS["fail"] + CLAIMS["inconclusive"][1:]
    path, junit = write_config(tmp_path, claims), tmp_path / "gate.xml"
    assert main(["check", path, "--trials", str(TRIALS), "--junit", str(junit)]) == 1
    suite = ET.parse(junit).getroot().find("testsuite")
    cases = suite.findall("testcase")
    assert len(cases) == 3 and suite.get("tests") == "3"
    assert [(c.find("failure") is not None, c.find("skipped") is not None) for c in cases] == \
        [(False, False), (True, False), (False, True)]
    assert suite.get("failures") == "1" and suite.get("skipped") == "1"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp left


# --- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize("claims, field", [
    ([{"metric": "succes_rate", "op": ">=", "value": 0.9}], "expect.0.metric"),
    ([{"metric": "level_mean.5", "op": "<=", "value": 1}], "expect.0.metric"),  # L = 4
    ([{"metric": "level_mean.0", "op": "<=", "value": 1}], "expect.0.metric"),
    ([{"metric": "level_mean", "op": "<=", "value": 1}], "expect.0.metric"),
    ([{"metric": "success_rate.2", "op": ">=", "value": 0.9}], "expect.0.metric"),
    ([{"metric": "success_rate", "op": ">", "value": 0.9}], "expect.0.op"),
    ([{"metric": "success_rate", "op": ">=", "value": 0.9, "at": 7}], "expect.0.at"),
    ([{"metric": "success_rate", "op": ">=", "value": 0.9, "confidence": 1.0}],
     "expect.0.confidence"),
    ([{"metric": "success_rate", "op": ">=", "value": 0.9, "confidence": 0}],
     "expect.0.confidence"),
    ([{"metric": "success_rate", "op": ">=", "value": 0.9, "tolerance": 0.1}],
     "expect.0.tolerance"),
    ([{"metric": "success_rate", "op": ">="}], "expect.0.value"),
    ([{"metric": "success_rate", "op": ">=", "value": 0.9},
      {"metric": "qoc_p95", "op": "<=", "value": 0.2}], "expect.1.metric"),
])
def test_bad_expectations_name_the_field(claims, field):
    with pytest.raises(ConfigError) as err:
        parse_config(uh_text(expect=claims))
    assert err.value.field == field


def test_at_needs_a_sweep():
    claims = [{"metric": "success_rate", "op": ">=", "value": 0.9, "at": 19}]
    with pytest.raises(ConfigError) as err:
        parse_config(uh_text(expect=claims, sweep=None))
    assert err.value.field == "expect.0.at" and "no sweep" in err.value.problem


@pytest.mark.parametrize("extra, field", [
    ([], "expect"),  # the config has no expect: list
    (["--until-decided"], "--max-trials"),
    (["--max-trials", "1000"], "--max-trials"),
    (["--until-decided", "--trials", "500", "--max-trials", "100"], "--max-trials"),
    (["--junit", "no/such/folder/gate.xml"], "--junit"),
])
def test_bad_input_exits_2_before_simulating(tmp_path, capsys, extra, field):
    path = write_config(tmp_path, None if field == "expect" else CLAIMS["pass"])
    assert main(["check", path, *extra]) == 2
    err = capsys.readouterr().err
    assert f"mcres: error: {field}:" in err and "Traceback" not in err


# --- the gate's error rates on synthetic data (no engine) --------------------------------

REPS = 20_000


@pytest.mark.parametrize("trials, bound", [(50, 0.5), (200, 0.9), (1000, 0.99), (300, 0.2)])
def test_proportion_gate_false_pass_rate_at_the_boundary_is_at_most_alpha(trials, bound):
    # The true rate equals the bound, the limit of the failing side (the pass probability is
    # continuous in the rate), for both directions of the claim; the same draws also bound the
    # false-fail rate of the (true) claims.
    rng = np.random.default_rng(trials)
    for true_rate in (bound, bound - 1e-3):
        low, high = proportion_bounds(rng.binomial(trials, true_rate, REPS), trials, 1 - ALPHA)
        passes = int((verdict(">=", bound, low, high) == PASS).sum())
        assert consistent_with_at_most(passes, REPS, ALPHA), (true_rate, passes)
    low, high = proportion_bounds(rng.binomial(trials, bound, REPS), trials, 1 - ALPHA)
    assert consistent_with_at_most(int((verdict("<=", bound, low, high) == PASS).sum()), REPS,
                                   ALPHA)
    assert consistent_with_at_most(int((verdict(">=", bound, low, high) == FAIL).sum()), REPS,
                                   ALPHA)


def test_proportion_gate_passes_a_clear_margin():
    low, high = proportion_bounds(np.random.default_rng(1).binomial(1000, 0.995, REPS), 1000,
                                  1 - ALPHA)
    assert (verdict(">=", 0.98, low, high) == PASS).mean() > 0.99


def sequential_verdicts(rng, true_rate, bound, first, max_trials, confidence):
    """The sequential gate on one ``>= bound`` claim, REPS times, vectorised over replications:
    cumulative successes at each look, the verdict at the first look that decides."""
    looks = np.array(schedule(first, max_trials))
    counts = np.cumsum(rng.binomial(np.diff(looks, prepend=0), true_rate, (REPS, len(looks))),
                       axis=1)
    low, high = proportion_bounds(counts, looks, confidence)
    verdicts = verdict(">=", bound, low, high)
    decided = verdicts != INCONCLUSIVE
    stop = np.where(decided.any(axis=1), decided.argmax(axis=1), len(looks) - 1)
    return verdicts[np.arange(REPS), stop], looks[stop]


@pytest.mark.parametrize("bound", [0.5, 0.9, 0.99])
def test_sequential_gate_false_pass_rate_at_the_boundary_is_at_most_alpha(bound):
    rng = np.random.default_rng(int(bound * 100))
    looks = len(schedule(50, 1600))
    final, _ = sequential_verdicts(rng, bound, bound, 50, 1600, look_confidence(1 - ALPHA, looks))
    assert consistent_with_at_most(int((final == PASS).sum()), REPS, ALPHA)


def test_repeated_looks_without_spending_alpha_would_pass_too_often():
    final, _ = sequential_verdicts(np.random.default_rng(2), 0.9, 0.9, 50, 1600, 1 - ALPHA)
    hits = int((final == PASS).sum())
    assert proportion_ci(hits, REPS, 0.999, method="exact")[0] > ALPHA


def test_sequential_gate_stops_early_when_the_margin_is_clear():
    looks = len(schedule(50, 1600))
    final, stopped = sequential_verdicts(np.random.default_rng(3), 0.99, 0.9, 50, 1600,
                                         look_confidence(1 - ALPHA, looks))
    assert (final == PASS).mean() > 0.99 and np.median(stopped) <= 100


def test_schedule_doubles_up_to_the_maximum():
    assert schedule(250, 4000) == [250, 500, 1000, 2000, 4000]
    assert schedule(300, 1000) == [300, 600, 1000]
    assert schedule(500, 500) == [500]
    assert look_confidence(0.95, 5) == pytest.approx(0.99)


def test_proportion_bounds_are_the_two_sided_exact_interval_at_2c_minus_1():
    for k, n in [(0, 40), (3, 40), (40, 40), (977, 1000)]:
        low, high = proportion_bounds(k, n, 0.95)
        assert (float(low), float(high)) == pytest.approx(proportion_ci(k, n, 0.90, "exact"))


def test_mean_gate_false_pass_rate_at_the_boundary_is_near_alpha():
    # The CLT bound is approximate; with symmetric data and n = 400 it holds alpha to within
    # the simulation's own error.
    rng = np.random.default_rng(5)
    samples = rng.random((4000, 400))
    bounds = [mean_bounds(x.sum(), (x**2).sum(), x.size, 1 - ALPHA, 0.0, 1.0) for x in samples]
    low, high = np.array(bounds).T
    for op in (">=", "<="):
        assert consistent_with_at_most(int((verdict(op, 0.5, low, high) == PASS).sum()), 4000,
                                       ALPHA)


def test_quantile_gate_false_pass_rate_at_the_boundary_is_at_most_alpha():
    # Uniform samples binned like the QoC-loss histogram (bin j holds ((j-1)/B, j/B]); the true
    # 0.95-quantile is 0.95.
    bins, reps = 100, 2000
    j = np.arange(bins + 1)
    lower, upper = np.maximum(j - 1, 0) / bins, j / bins
    passes = {">=": 0, "<=": 0}
    for x in np.random.default_rng(6).random((reps, 200)):
        hist = np.bincount(np.ceil(x * bins).astype(int), minlength=bins + 1)
        _, low, high = quantile_bounds(hist, 0.95, 1 - ALPHA, lower, upper)
        for op in passes:
            passes[op] += verdict(op, 0.95 + (-0.005 if op == "<=" else 0.005), low, high) == PASS
    # Just on the failing side of each claim: a true quantile of 0.95 against 0.945 / 0.955.
    for op, hits in passes.items():
        assert consistent_with_at_most(int(hits), reps, ALPHA), op


def test_quantile_bounds_bracket_the_estimate():
    hist = np.bincount(np.random.default_rng(7).integers(0, 11, 500), minlength=11)
    edges = np.arange(11) / 10
    estimate, low, high = quantile_bounds(hist, 0.95, 0.95, edges, edges)
    assert low <= estimate <= high and estimate == 1.0
