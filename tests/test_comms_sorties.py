"""Sorties over radio links (SPEC 8 + 9): the engine held to the reference, sortie by sortie,
and `mission:` beside `comms:` end to end."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mcres.config import Comms
from mcres.engine.comms_sorties import heard_sorties, radio_links
from mcres.reference.comms import heard_sortie


@pytest.mark.parametrize("range_m", [100.0, 1e5])  # edge neighbours only; everyone linked
def test_engine_radio_sorties_match_the_reference(uh_model, range_m):
    packing, tables, vehicle = uh_model.packing, uh_model.tables, uh_model.config.vehicle
    n, duration = packing.n_leaves, 3600.0
    grid = np.linspace(0.0, duration, 13, dtype=np.float32)
    rng = np.random.default_rng(16)
    # Whole seconds (exact in float32), some equal; two sorties lose a block of 25 UAVs
    # within 10 s, so detections find failed neighbours and the news needs relays.
    life = rng.integers(1, int(duration * 6), size=(8, n)).astype(np.float32)
    life[:, :5] = rng.integers(1, 60, size=(8, 5))
    life[:2, 60:85] = rng.integers(100, 110, size=(2, 25))
    # Failures whose detection would come after the end (the last at the end itself), and
    # one at t = 0.
    life[2, 90:93] = [3598, 3599, 3600]
    life[3, 95] = 0
    links = radio_links(packing, vehicle, tables, range_m)
    assert bool(links.exact)  # UH's centres are whole metres: float32 distances decide
    seen = _held_to_the_reference(uh_model, links, range_m, life, duration, grid)
    assert seen["unreached"] > 0 and seen["lost"] > 0
    if range_m == 100.0:
        assert seen["undetected"] > 0


def _held_to_the_reference(model, links, range_m, life, duration, grid) -> dict:
    """The engine's radio sorties of lifetimes ``life`` (one row a sortie) against the
    reference's, sortie by sortie; the reference's undetected, unreached and lost totals."""
    packing, tables, vehicle = model.packing, model.tables, model.config.vehicle
    times = np.where(life <= duration, life, np.inf).astype(np.float32)
    comms = Comms(range_m=range_m, heartbeat_s=1, timeout_beats=3)
    got = jax.device_get(jax.jit(heard_sorties)(
        tables, links, jnp.float32(range_m), jnp.float32(3.0), jnp.asarray(times),
        jnp.float32(duration), jnp.asarray(grid)))
    total, top = tables.total_weight, tables.total_weight * 2 ** (packing.levels - 1)
    seen = {"undetected": 0, "unreached": 0, "lost": 0}
    for t in range(len(life)):
        want = heard_sortie(packing, vehicle, comms, life[t].tolist(), duration)
        assert int(got.n_failures[t]) == want.n_failures
        assert int(got.n_events[t]) == want.events
        assert bool(got.lost[t]) == want.lost and float(got.loss_time[t]) == want.loss_time
        assert int(got.n_undetected[t]) == want.undetected
        assert int(got.n_movers[t]) == want.movers and int(got.n_unreached[t]) == want.unreached
        kinds = [m.kind for m in want.moves]
        assert list(got.moves[t]) == [kinds.count(k) for k in ("promote", "lend", "lender-promote")]
        assert 1 - float(got.coverage_s[t]) / duration == pytest.approx(want.coverage_mean, abs=1e-5)
        assert 1 - float(got.qoc_s[t]) / duration == pytest.approx(want.qoc_mean, abs=1e-5)
        for g, at in enumerate(grid):
            before = [p for p in want.points if p[0] <= at]
            cov, qoc = (before[-1][1], before[-1][2]) if before else (1.0, 1.0)
            assert got.coverage_at[t, g] / total == pytest.approx(cov, abs=1e-4)
            assert got.quality_at[t, g] / top == pytest.approx(qoc, abs=1e-4)
        seen["undetected"] += want.undetected
        seen["unreached"] += want.unreached
        seen["lost"] += want.lost
    return seen


def test_mission_runs_over_radio_links(uh_config):
    """`mission:` beside `comms:` (the refusal lifted): with everyone linked and a 1 ms
    detection delay the sorties are the plain ones (same trials; no two lifetimes within
    1 ms), each loss 1 ms later; the summary's `mission.comms` block counts what the radio
    missed, and at 100 m it misses failures of UAVs left without neighbours."""
    from mcres.config.schema import Mission, Transitions
    from mcres.sim.mission import mission_summary, run_mission
    from mcres.sim.model import Model

    # Transits instantaneous in both: sorties over radio links do not time flights yet.
    base = uh_config.model_copy(update={"mission": Mission(duration_s=3600, mtbf_s=20000),
                                        "sweep": None, "expect": [],
                                        "transitions": Transitions(enabled=False)})
    plain = run_mission(Model(base), 32, seed=1)
    near = run_mission(Model(base.model_copy(update={"comms": Comms(
        range_m=1e5, heartbeat_s=1e-3, timeout_beats=1)})), 32, seed=1)
    assert near.failures == plain.failures and near.events == plain.events
    assert near.lost == plain.lost and near.moves.tolist() == plain.moves.tolist()
    assert near.loss_s == pytest.approx(plain.loss_s + 1e-3 * plain.lost, abs=1e-2)
    assert near.coverage_s == pytest.approx(plain.coverage_s, abs=1e-4)
    assert near.radio["undetected"] == 0 and near.radio["unreached"] == 0
    model = Model(base.model_copy(update={"comms": Comms(range_m=100, heartbeat_s=1,
                                                         timeout_beats=3)}))
    far = run_mission(model, 32, seed=1)
    total = model.tables.total_weight
    block = mission_summary(model.config, far, total, total * 2 ** 3)["comms"]
    assert far.failures == plain.failures and block["movers"] > 0
    assert far.coverage_s <= plain.coverage_s
    assert 0 <= block["undetected_share"] <= 1 and 0 <= block["unreached_share"] <= 1


def test_the_news_reaches_exactly_the_movers_a_flood_reaches():
    """`_reach` stops once every mover is reached; a mover's answer is still the flood's
    (breadth first over links between alive UAVs, here in plain Python), on chains where
    the news needs many hops, movers cut off by failed relays, and no mover at all."""
    from mcres.engine.comms_sorties import _links, _reach

    rng = np.random.default_rng(9)
    for _ in range(40):
        n = int(rng.integers(5, 40))
        xyz = np.zeros((n, 3), np.float32)
        xyz[:, 0] = np.sort(rng.uniform(0, 10 * n, n))  # a strip: long chains of relays
        xyz[:, 1] = rng.uniform(0, 20, n)
        alive = rng.random(n) > 0.2
        detector = alive & (rng.random(n) < 0.1)
        # Failed UAVs among the targets too: a mover may have failed unnoticed.
        target = rng.random(n) < rng.choice([0.0, 0.1, 0.5])
        link = np.asarray(_links(jnp.asarray(xyz), jnp.float32(25.0)))
        want, frontier = detector.copy(), list(np.flatnonzero(detector))
        while frontier:
            u = frontier.pop()
            for v in np.flatnonzero(link[u] & alive & ~want):
                want[v] = True
                frontier.append(v)
        got = np.asarray(_reach(jnp.asarray(link), jnp.asarray(alive), jnp.asarray(detector),
                                jnp.asarray(target)))
        assert (got[target] == want[target]).all()
        assert (got <= want).all()  # never reaches one the flood does not


def test_the_report_of_radio_sorties_says_what_the_radio_missed(tmp_path):
    """A run of sorties over radio links whose batch at t = 0 fails nobody: the sortie's
    sentence and table give the undetected and unreached shares of `mission.comms` and the
    paper's range bound; the t = 0 radio table (an untouched fleet) is left out."""
    import json
    import re

    from conftest import SORTIES

    from mcres.cli import main

    config = tmp_path / "radio.yaml"
    config.write_text(SORTIES + "run: {trials: 16}\n"
                      "comms: {range_m: 70, heartbeat_s: 1, timeout_beats: 3}\n")
    out = tmp_path / "out"
    assert main(["run", str(config), "--out", str(out), "--quiet"]) == 0
    radio = json.loads((out / "summary.json").read_text())["mission"]["comms"]
    assert radio["undetected"] > 0  # at 70 m the thinning fleet leaves UAVs unlinked
    html = (out / "report.html").read_text()
    assert 'id="table-mission"' in html and 'id="table-comms"' not in html
    share = f"{100 * radio['undetected_share']:.1f} % of them went undetected"
    assert "learnt over radio links" in html and share in html
    rows = dict(re.findall(r"<td>(failures undetected \(share\)|movers unreached \(share\))"
                           r"</td>\s*<td[^>]*>([0-9.]+)</td>", html))
    assert float(rows["failures undetected (share)"]) == pytest.approx(
        radio["undetected_share"], abs=5e-5)
    assert float(rows["movers unreached (share)"]) == pytest.approx(
        radio["unreached_share"], abs=5e-5)
    assert "The radio range 70 m does NOT meet" in html
    assert "(transitions: enabled: false)" not in html  # instantaneous over the radio anyway


def test_links_off_float32s_grid_are_the_references():
    """Centres off float32's grid (origin 0.2922 m) at a range that distances between them
    equal (two leaf sides): float32 distances decide 50 links between seats otherwise than
    the reference's float64 squares, and a sortie of these 8 with them, so the program
    gathers the host's table instead, and every sortie is the reference's."""
    range_m = 120.0
    from conftest import SORTIES

    from mcres.config import parse_config
    from mcres.sim.model import Model

    shifted = SORTIES.replace("area: {x: [0, 500, 500, 0], y: [0, 0, 400, 400]}",
                              "area: {x: [0.2922, 500.2922, 500.2922, 0.2922],\n"
                              "       y: [0.2922, 0.2922, 400.2922, 400.2922]}")
    model = Model(parse_config(shifted))
    packing, tables, vehicle = model.packing, model.tables, model.config.vehicle
    n, duration = packing.n_leaves, 3600.0
    links = radio_links(packing, vehicle, tables, range_m)
    assert packing.leaf_side == 60.0 and not bool(links.exact)
    life = np.random.default_rng(16).integers(1, int(duration * 3), size=(8, n))
    _held_to_the_reference(model, links, range_m, life.astype(np.float32), duration,
                           np.linspace(0.0, duration, 5, dtype=np.float32))
