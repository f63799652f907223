"""SPEC 10's comparisons: common random numbers and paired differences."""

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml
from scipy import stats

from mcres.config import ConfigError
from mcres.sim.compare import compare, compare_frame, parse_policy, policy_variants
from mcres.sim.stats import mean_interval, paired_quantile_difference


@pytest.fixture(scope="module")
def headline_only(uh_config):
    return uh_config.model_copy(update={"sweep": None})


@pytest.fixture(scope="module")
def lending_doc(headline_only):
    """One comparison at 60 losses: the config, two variants identical to it, lending off."""
    config = headline_only.model_copy(update={"failures": headline_only.failures.model_copy(
        update={"k": 60})})
    variants = policy_variants(config, ["lending=true", "selection=nearest", "lending=false"])
    return compare(variants, trials=384, seed=2)


def test_identical_policies_differ_by_exactly_zero(lending_doc):
    (point,) = lending_doc["points"]
    names = [d["name"] for d in point["differences"]]
    assert names == ["lending=true", "selection=nearest", "lending=false"]
    for diff in point["differences"][:2]:
        assert set(diff) >= {"success_rate", "qoc_mean", "recovery_time_mean",
                             "recovery_time_p95"}
        for metric, value in diff.items():
            if metric in ("name", "against"):
                continue
            assert value == {"difference": 0.0, "ci_low": 0.0, "ci_high": 0.0}, metric
    first, *rest = point["variants"]
    assert all(v["qoc_mean"] == first["qoc_mean"] for v in rest[:2])


def test_lending_off_is_paired_trial_by_trial(lending_doc):
    (point,) = lending_doc["points"]
    base, off = point["variants"][0], point["variants"][3]
    diff = point["differences"][2]
    # The paired mean difference is the difference of the means (same trials in both).
    assert diff["qoc_mean"]["difference"] == pytest.approx(
        off["qoc_mean"]["estimate"] - base["qoc_mean"]["estimate"], abs=1e-12)
    # Without loans, orphans wait for their parents: QoC is lower and recovery slower.
    assert diff["qoc_mean"]["ci_high"] < 0
    assert diff["recovery_time_mean"]["ci_low"] > 0
    # A paired interval is narrower than the variant's own interval.
    paired = diff["qoc_mean"]["ci_high"] - diff["qoc_mean"]["ci_low"]
    alone = off["qoc_mean"]["ci_high"] - off["qoc_mean"]["ci_low"]
    assert paired < alone
    frame = compare_frame(lending_doc)
    assert set(frame["metric"]) == {"success_rate", "qoc_mean", "recovery_time_mean",
                                    "recovery_time_p95"}
    assert len(frame) == 16


def test_paired_statistics():
    rng = np.random.default_rng(0)
    a = rng.normal(size=500)
    b = a + 0.1 + rng.normal(scale=0.05, size=500)
    mean, lo, hi = mean_interval(b - a, 0.95)
    ref = stats.ttest_1samp(b - a, 0).confidence_interval(0.95)
    assert (lo, hi) == pytest.approx((ref.low, ref.high))
    assert mean_interval(np.zeros(10)) == (0.0, 0.0, 0.0)
    assert paired_quantile_difference(a, a, 0.95) == (0.0, 0.0, 0.0)
    d, lo, hi = paired_quantile_difference(a, b, 0.95, seed=1)
    assert lo < d < hi and lo > 0
    assert paired_quantile_difference(a, b, 0.95, seed=1) == (d, lo, hi)  # seeded


def test_policy_flags_are_checked(headline_only):
    assert parse_policy("selection=nearest,lending=false") == {"selection": "nearest",
                                                               "lending": False}
    with pytest.raises(ConfigError, match="--policy"):
        parse_policy("lending")
    with pytest.raises(ConfigError, match=r"policy\.speed.*unknown key"):
        policy_variants(headline_only, ["speed=3"])


def test_compare_cli_two_configs(tmp_path, headline_only):
    raw = headline_only.model_dump()
    raw["failures"] = {"model": "k_of_n", "k": 40}
    raw["sweep"] = {"param": "failures.k", "values": [80]}
    raw["transitions"]["enabled"] = False
    raw["expect"] = []
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text(yaml.safe_dump(raw))
    b.write_text(yaml.safe_dump({**raw, "policy": {"lending": False}}))
    out = tmp_path / "cmp"
    run = lambda *x: subprocess.run([sys.executable, "-m", "mcres.cli", "compare", *x],  # noqa: E731
                                    capture_output=True, text=True, timeout=600)
    done = run(str(a), str(b), "--trials", "256", "--out", str(out), "--json")
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert doc == json.loads((out / "compare.json").read_text())
    assert [v["policy"]["lending"] for v in doc["variants"]] == [True, False]
    assert len(doc["points"]) == 2 and "recovery_time_mean" not in doc["points"][0]["variants"][0]
    assert (out / "compare.csv").read_text().startswith("point,")
    assert "data:image/png;base64," in (out / "compare.html").read_text()
    bad = run(str(a), "--policy", "lending=maybe")
    assert bad.returncode == 2 and "policy.lending" in bad.stderr and "Traceback" not in bad.stderr
    other = dict(raw, failures={"model": "k_of_n", "k": 3})
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(other))
    bad = run(str(a), str(tmp_path / "c.yaml"))
    assert bad.returncode == 2 and "common random numbers" in bad.stderr
