"""One of the run's own sorties (SPEC 8): the report's example, at its first loss of full
coverage; ``mcres scenario --sortie T``, event by event; and the report of a run of sorties
that fails nobody at t = 0."""

from __future__ import annotations

import json
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SORTIES

from mcres.cli import main
from mcres.config import parse_config
from mcres.engine.failures import build_failure_tables, sampler
from mcres.engine.mission import run_sorties
from mcres.outputs import figures
from mcres.outputs.report import sortie_example
from mcres.outputs.report.mission import batch_fails_nobody, secondary
from mcres.outputs.report.sortie_example import SORTIE_TRIALS, example_sortie
from mcres.sim.model import Model

#: conftest's small sorties, which lose full coverage now and then: with this seed sortie 2
#: is the first of 0..7 to lose it, so the example is not simply sortie 0.
SMALL = SORTIES + "run: {trials: 64, seed: 5}\n"


@pytest.fixture(scope="module")
def small():
    return Model(parse_config(SMALL))


def engine_sorties(model: Model):
    """Sorties 0..SORTIE_TRIALS-1 of the run, as the Monte Carlo's engine runs them."""
    config, n = model.config, model.packing.n_leaves
    fail, params = sampler([config.failures], n)
    grid = jnp.linspace(0.0, config.mission.duration_s, 5, dtype=jnp.float32)
    run = jax.jit(run_sorties, static_argnames=("fail", "batch", "random_phase"))
    return jax.device_get(run(model.tables, build_failure_tables(model.packing), params[0],
                              jax.random.key(config.run.seed),
                              jnp.arange(SORTIE_TRIALS, dtype=jnp.int32),
                              jnp.float32(config.mission.duration_s),
                              jnp.float32(config.mission.mtbf_s), grid, fail=fail))


def test_example_is_the_engines_first_lost_sortie_at_its_loss(small):
    ex = example_sortie(small)
    rows = engine_sorties(small)
    lost = np.asarray(rows.lost)
    assert lost.any() and not lost.all()  # the search has something to skip or to find
    assert ex.lost and ex.trial == int(np.argmax(lost)) > 0
    assert ex.time == float(rows.loss_time[ex.trial])  # the same float32 time
    # The event's own failures join the earlier ones; the plan before it still covered the
    # area, the plan after does not.
    assert sorted(ex.after.failed) == sorted(ex.before.failed + ex.new)
    assert not set(ex.new) & set(ex.before.failed)
    assert ex.before.success and not ex.after.success and ex.after.uncovered
    assert ex.before.moves == [] and 0 < ex.event <= len(ex.after.failed)


def test_no_example_without_a_mission(small):
    plain = Model(parse_config(SMALL.replace("mission: {duration_s: 3600, mtbf_s: 1200}",
                                             "failures: {model: k_of_n, k: 2}")))
    assert example_sortie(plain) is None


def test_example_sortie_figure_names_the_event(small):
    ex = example_sortie(small)
    fig = figures.sortie_panels(small.packing, small.config.vehicle, ex.before, ex.after,
                                ex.new, ex.time)
    titles = [ax.get_title() for ax in fig.axes]
    assert len(titles) == 4
    assert titles[1].startswith(f"(b) UAV {ex.new[0]} fails at {ex.time / 3600:.2f} h")
    assert f"{len(ex.after.uncovered)} leaves uncovered" in titles[3]
    active = sum(1 for lv in ex.before.level if lv)
    assert titles[0] == f"(a) the plan before: {active} UAVs active"


def test_the_plain_figures_go_only_when_no_setting_fails_a_uav():
    def run(*failed):
        points = [{"failed_mean": f} for f in failed]
        return SimpleNamespace(headline=points[0], sweep=points[1:] or None)

    assert batch_fails_nobody(run(0.0))
    assert batch_fails_nobody(run(0.0, 0.0, 0.0))
    assert not batch_fails_nobody(run(0.0, 0.0, 2.0))  # one point of a sweep fails some
    assert not batch_fails_nobody(run(2.0, 0.0))  # the headline does
    assert not batch_fails_nobody(run(0.5))
    verdict = "At the headline setting (k = 2), the rules restored full coverage."
    assert secondary(verdict, run(2.0)).endswith("at the headline setting (k = 2), the rules "
                                                 "restored full coverage.")
    assert secondary(verdict, run(0.0)).startswith("No trial fails a UAV at t = 0")


@pytest.fixture
def small_file(tmp_path):
    path = tmp_path / "small.yaml"
    path.write_text(SMALL)
    return path


def test_scenario_sortie_replays_the_monte_carlos_sortie(small, small_file, capsys):
    rows = engine_sorties(small)
    for trial in (2, 3):  # one that loses full coverage, one that keeps it
        assert main(["scenario", str(small_file), "--sortie", str(trial), "--json",
                     "--no-cache"]) == 0
        doc = json.loads(capsys.readouterr().out)
        events = doc["events"]
        assert doc["sortie"] == trial and len(events) == rows.n_events[trial]
        assert sum(len(e["new_failures"]) for e in events) == rows.n_failures[trial]
        assert doc["lost"] == bool(rows.lost[trial])
        assert doc["loss_time"] == float(rows.loss_time[trial])
        kinds = [m["kind"] for e in events for m in e["moves"]]
        assert [kinds.count(k) for k in ("promote", "lend", "lender-promote")] == list(
            rows.moves[trial])
        assert [e["time"] for e in events] == sorted(e["time"] for e in events)
        assert doc["final"]["failed"] == sorted(u for e in events for u in e["new_failures"])
    assert [bool(rows.lost[2]), bool(rows.lost[3])] == [True, False]


def test_scenario_sortie_refuses_what_it_would_ignore(small_file, capsys):
    assert main(["scenario", str(small_file), "--sortie", "1", "--then", "300:4"]) == 2
    assert capsys.readouterr().err.startswith("mcres: error: --then: adds failures to --fail")
    with pytest.raises(SystemExit) as stop:  # argparse: one of --fail, --fail-file, --sortie
        main(["scenario", str(small_file), "--sortie", "1", "--fail", "3"])
    assert stop.value.code == 2
    assert "argument --fail: not allowed with argument --sortie" in capsys.readouterr().err


def test_scenario_sortie_needs_a_mission(small_file, capsys):
    small_file.write_text(SMALL.replace("mission: {duration_s: 3600, mtbf_s: 1200}",
                                        "failures: {model: k_of_n, k: 2}"))
    assert main(["scenario", str(small_file), "--sortie", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mcres: error: --sortie: needs a config with a mission: block")


def test_a_sortie_without_failures_ends_in_the_fresh_fleet(small_file, capsys):
    small_file.write_text(SMALL.replace("mtbf_s: 1200", "mtbf_s: 1.0e+12"))
    assert main(["scenario", str(small_file), "--sortie", "0", "--json", "--no-cache"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["events"] == [] and not doc["lost"] and doc["loss_time"] == 3600
    final = doc["final"]
    assert final["failed"] == [] and final["success"] and final["qoc"] == 1.0
    assert final["levels"]["1"] == len(final["uavs"]) == 63


def sortie_doc(path, trial: int, capsys) -> dict:
    assert main(["scenario", str(path), "--sortie", str(trial), "--json", "--no-cache"]) == 0
    return json.loads(capsys.readouterr().out)


def test_the_example_is_the_event_scenario_sortie_lists(small, small_file, capsys):
    ex = example_sortie(small)
    events = sortie_doc(small_file, ex.trial, capsys)["events"]
    first = next(k for k, e in enumerate(events, start=1) if not e["success"])
    assert ex.event == first and events[first - 1]["time"] == ex.time
    assert events[first - 1]["new_failures"] == ex.new
    assert events[first - 1]["uncovered"] == ex.after.uncovered


def test_a_batch_at_t0_is_the_sorties_first_event(small_file, capsys):
    small_file.write_text(SMALL + "failures: {model: k_of_n, k: 3}\n")
    model = Model(parse_config(small_file.read_text()))
    first = sortie_doc(small_file, 0, capsys)["events"][0]
    assert first["time"] == 0 and len(first["new_failures"]) == 3
    ex = example_sortie(model)
    events = sortie_doc(small_file, ex.trial, capsys)["events"]
    assert events[0]["time"] == 0 and events[ex.event - 1]["time"] == ex.time


@pytest.mark.parametrize("mtbf, shown", [(4000, "last"), (1.0e12, None)])
def test_without_a_loss_the_example_is_sortie_0_at_its_last_event(mtbf, shown, small_file,
                                                                  capsys):
    small_file.write_text(SMALL.replace("mtbf_s: 1200", f"mtbf_s: {mtbf}"))
    ex = example_sortie(Model(parse_config(small_file.read_text())))
    events = sortie_doc(small_file, 0, capsys)["events"]
    if shown is None:  # nobody fails in sortie 0: nothing to show
        assert events == [] and ex is None
        return
    assert all(e["success"] for e in events)
    assert not ex.lost and ex.trial == 0 and ex.event == len(events) > 0
    assert ex.time == events[-1]["time"] and ex.after.success


def test_no_example_sortie_above_the_fleet_limit(small, monkeypatch):
    monkeypatch.setattr(sortie_example, "SORTIE_MAX_UAVS", small.packing.n_leaves - 1)
    assert example_sortie(small) is None
