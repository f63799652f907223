"""SPEC 10's guarantee: exact enumeration, held to the reference, and the defeating-set search
held to brute force on small two-level areas."""

import itertools
import json
import math
import random
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from mcres import reference
from mcres.config import parse_config
from mcres.engine.combinations import enumeration_params, unrank, unrank_host
from mcres.sim.defeat import Search, smallest_defeating_set
from mcres.sim.guarantee import enumerate_sets, sizes_within
from mcres.sim.model import Model

SMALL_AREAS = {  # two-level areas of at most 20 leaves (leaf side 80 m)
    "rectangle": ([0, 400, 400, 0], [0, 0, 320, 320]),
    "plus": ([80, 240, 240, 400, 400, 240, 240, 80, 80, 0, 0, 80],
             [0, 0, 80, 80, 240, 240, 320, 320, 240, 240, 80, 80]),
    "step": ([0, 240, 240, 400, 400, 160, 160, 0], [0, 0, 80, 80, 240, 240, 160, 160]),
}


def small_config_text(name: str) -> str:
    xs, ys = SMALL_AREAS[name]
    return (f"name: {name}\narea: {{x: {xs}, y: {ys}}}\nvehicle: {{min_loiter_radius: 80}}\n"
            "packing: {levels: 2}\nfailures: {model: k_of_n, k: 1}\n"
            "transitions: {enabled: false}\n")


@pytest.fixture(scope="module")
def small_models():
    return {name: Model(parse_config(small_config_text(name))) for name in SMALL_AREAS}


class _Fleet:
    n = 9


def test_unranking_gives_every_combination_once():
    for k in (1, 2, 3, 4):
        params = enumeration_params(9, k, 4)
        masks = np.asarray(jax.vmap(lambda t: unrank(t, _Fleet, params))(
            np.arange(math.comb(9, k))))
        sets = [tuple(np.flatnonzero(m).tolist()) for m in masks]
        assert sorted(sets) == list(itertools.combinations(range(9), k))
        assert all(list(s) == unrank_host(r, 9, k) for r, s in enumerate(sets))


def test_sizes_stop_at_the_budget():
    assert sizes_within(153, None, 50_000_000) == [1, 2, 3, 4]  # C(153, 5) > 5e8
    assert sizes_within(153, 2, 50_000_000) == [1, 2]
    assert sizes_within(153, None, 153) == [1]


def test_uh_enumeration_matches_the_reference(uh_config):
    # Transit times play no part in the levels: off, to skip building arrival tables.
    config = uh_config.model_copy(update={"transitions": uh_config.transitions.model_copy(
        update={"enabled": False})})
    model = Model(config)
    exact = enumerate_sets(model, [1, 2], keep_rows=True)
    assert [e.sets for e in exact] == [153, 11_628]
    rng = random.Random(19)
    for e in exact:
        rows = {key: np.concatenate([r[key] for r in e.rows]) for key in e.rows[0]}
        assert len(rows["success"]) == e.sets and e.successes == int(rows["success"].sum())
        assert sum(e.levels.values()) == e.sets
        for index in rng.sample(range(e.sets), 60):
            failed = unrank_host(index, 153, e.k)
            want = reference.recover(model.packing, failed)
            assert list(rows["levels"][index]) == [want.levels[lv] for lv in range(1, 5)], failed
            assert bool(rows["success"][index]) == want.success


@pytest.mark.parametrize("name", sorted(SMALL_AREAS))
def test_search_reaches_the_brute_force_minimum(name, small_models):
    model = small_models[name]
    found = smallest_defeating_set(model, Search(rounds=40, patience=20, seed=1))
    size = len(found.ids)
    assert 1 < size <= model.packing.n_leaves <= 20
    assert reference.recover(model.packing, found.ids).success is False
    # Brute force: every smaller set recovers, so no search could do better.
    for exact in enumerate_sets(model, list(range(1, size))):
        assert exact.successes == exact.sets, (exact.k, exact.witness)


def test_guarantee_cli_writes_a_replayable_witness(tmp_path):
    config = tmp_path / "step.yaml"
    config.write_text(small_config_text("step"))
    out = tmp_path / "g"
    run = lambda *a: subprocess.run([sys.executable, "-m", "mcres.cli", *a],  # noqa: E731
                                    capture_output=True, text=True, timeout=600)
    done = run("guarantee", str(config), "--out", str(out), "--rounds", "20")
    assert done.returncode == 0, done.stderr
    doc = json.loads((out / "guarantee.json").read_text())
    assert [e["sets"] for e in doc["exact"]] == [math.comb(11, k) for k in range(1, 12)
                                                 if math.comb(11, k) <= 50_000_000]
    found = doc["min_defeating_set"]
    # The enumeration reaches every size here, so the search's minimum is proved.
    first_failing = next(e["k"] for e in doc["exact"] if e["failing_sets"])
    assert found["size"] == first_failing == doc["lower_bound"]["k"] + 1
    assert found["proved_minimal"]
    line = (out / "defeating.txt").read_text().strip()
    assert [int(x) for x in line.split(",")] == found["ids"]
    replay = run("scenario", str(config), "--fail-file", str(out / "defeating.txt"), "--json")
    assert replay.returncode == 0, replay.stderr
    assert json.loads(replay.stdout)[0]["success"] is False
    assert "guarantee" in (out / "guarantee.html").read_text().lower()
    bad = run("guarantee", str(config), "--budget", "0")
    assert bad.returncode == 2 and "--budget" in bad.stderr and "Traceback" not in bad.stderr


def test_guarantee_folder_is_not_half_written(tmp_path):
    config = tmp_path / "step.yaml"
    config.write_text(small_config_text("step"))
    target = tmp_path / "file"
    target.write_text("x")
    done = subprocess.run([sys.executable, "-m", "mcres.cli", "guarantee", str(config),
                           "--out", str(target)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 2 and "--out" in done.stderr
    assert Path(target).read_text() == "x"


def test_gate_judges_exact_claims(tmp_path):
    from mcres.outputs.gate import check

    text = small_config_text("step") + (
        "expect:\n"
        "  - {metric: exact_success_rate@3, op: '>=', value: 1.0}\n"
        "  - {metric: min_defeating_set, op: '>=', value: 4}\n"
        "  - {metric: success_rate, op: '>=', value: 0.5}\n"
        "  - {metric: exact_success_rate@4, op: '>=', value: 1.0}\n"
        "  - {metric: min_defeating_set, op: '>=', value: 5}\n")
    result = check(parse_config(text), trials=64)
    verdicts = [(v.metric, v.verdict) for v in result.verdicts]
    assert verdicts == [("exact_success_rate@3", "PASS"), ("min_defeating_set", "PASS"),
                        ("success_rate", "PASS"), ("exact_success_rate@4", "FAIL"),
                        ("min_defeating_set", "FAIL")]
    exact4 = result.verdicts[3]
    assert exact4.trials == math.comb(11, 4) and exact4.low == exact4.high < 1
    assert result.verdicts[1].low == result.verdicts[1].high == 4  # proved and found
    with pytest.raises(Exception, match=r"expect\.0\.at"):
        parse_config(small_config_text("step") + "sweep: {param: failures.k, values: [2]}\n"
                     "expect:\n  - {metric: exact_success_rate@2, op: '>=', value: 1, at: 2}\n")
    with pytest.raises(Exception, match=r"exact_success_rate@<k>|needs a failure-set size"):
        parse_config(small_config_text("step") +
                     "expect:\n  - {metric: exact_success_rate, op: '>=', value: 1}\n")
