"""Failure detection and relay over radio links (SPEC 9): the engine against the reference."""

from __future__ import annotations

import math
import random
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

from mcres.config import Comms
from mcres.engine.comms import UNREACHED, comms_tables, recover_heard
from mcres.engine.rules import recover_batch
from mcres.reference.comms import hear
from mcres.reference.comms import recover_heard as reference_heard

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def random_failures(n: int, seed: int) -> list[int]:
    """Spread losses or a run of consecutive ids (neighbouring leaves: wiped-out clusters)."""
    rng = random.Random(seed)
    if seed % 2:
        start = rng.randrange(n)
        return sorted({(start + d) % n for d in range(rng.randint(3, n // 3))})
    return sorted(rng.sample(range(n), rng.randint(1, n // 3)))


@pytest.fixture(scope="module")
def engine_heard():
    return jax.jit(recover_heard, static_argnames="recover")


@pytest.mark.parametrize("range_m", [100.0, 180.0, 250.0])
def test_engine_matches_reference(uh_model, engine_heard, range_m):
    """Detectors, hop counts, unreached movers and the outcome in truth, trial by trial."""
    packing, vehicle = uh_model.packing, uh_model.config.vehicle
    comms = Comms(range_m=range_m, heartbeat_s=1.0, timeout_beats=3, hop_latency_s=0.5)
    n = packing.n_leaves
    sets = [random_failures(n, seed) for seed in range(16)]
    masks = np.zeros((len(sets), n), bool)
    for t, s in enumerate(sets):
        masks[t, s] = True
    ct = comms_tables(packing, vehicle, range_m)
    out, heard = jax.device_get(engine_heard(uh_model.tables, ct, jnp.asarray(masks),
                                             recover=recover_batch))
    total = uh_model.tables.total_weight
    unreached_seen = undetected_seen = 0
    for t, failed in enumerate(sets):
        ref, radio = reference_heard(packing, vehicle, comms, failed)
        assert int(heard.n_undetected[t]) == len(radio.undetected)
        assert sorted(np.nonzero(masks[t] & ~heard.detected[t])[0]) == radio.undetected
        detectors = sorted({d for near in radio.detectors.values() for d in near})
        assert sorted(np.nonzero(heard.detector[t])[0]) == detectors
        assert int(heard.n_movers[t]) == len(radio.hops)
        for m, h in radio.hops.items():
            assert int(heard.hops[t][m]) == (UNREACHED if h is None else h), (t, m)
        assert int(heard.n_unreached[t]) == len(radio.unreached)
        reached = [h for h in radio.hops.values() if h is not None]
        assert int(heard.max_hops[t]) == max(reached, default=-1)
        assert bool(out.success[t]) == ref.success
        # Integer weights (the engine's) against float areas: as in test_engine.
        assert int(out.covered_weight[t]) / total == pytest.approx(ref.coverage, abs=1e-6)
        assert [int(c) for c in out.levels[t]] == [ref.levels[lv] for lv in sorted(ref.levels)]
        unreached_seen += len(radio.unreached)
        undetected_seen += len(radio.undetected)
    if range_m == 100.0:
        # The short range must exercise what it is there for: failures nobody hears, movers
        # nobody reaches (else the comparison above proves little).
        assert undetected_seen > 0 and unreached_seen > 0


def test_everyone_linked_is_plain_rules(uh_model, engine_heard):
    """A range that links every pair: every failure detected, every mover reached, and the
    outcome is the plain rules' (what a config without `comms:` computes)."""
    packing, vehicle = uh_model.packing, uh_model.config.vehicle
    n = packing.n_leaves
    masks = np.zeros((8, n), bool)
    for t in range(8):
        masks[t, random_failures(n, t)] = True
    ct = comms_tables(packing, vehicle, 1e5)
    out, heard = engine_heard(uh_model.tables, ct, jnp.asarray(masks), recover=recover_batch)
    plain = recover_batch(uh_model.tables, jnp.asarray(masks))
    assert int(heard.n_undetected.sum()) == 0 and int(heard.n_unreached.sum()) == 0
    assert int(heard.n_movers.sum()) > 0
    for name in ("success", "levels", "moves", "covered_weight", "quality_weight", "leaf_level"):
        np.testing.assert_array_equal(getattr(out, name), getattr(plain, name))


def test_reference_hops_by_hand(uh_model):
    """A row of four leaves, the first failed, a range just over one leaf side (edge
    neighbours only): the second detects it, the third is 1 hop away, the fourth 2 (any
    other detector, an edge neighbour of the first, is 3 grid steps from them)."""
    packing, vehicle = uh_model.packing, uh_model.config.vehicle
    leaves = [tuple(int(v) for v in ij) for ij in packing.cells[0]]
    index = {ij: u for u, ij in enumerate(leaves)}
    row = next([index[(i + d, j)] for d in range(4)] for (i, j) in leaves
               if all((i + d, j) in index for d in range(4)))
    comms = Comms(range_m=1.01 * packing.leaf_side, heartbeat_s=2.0, timeout_beats=2,
                  hop_latency_s=0.25)
    alive = set(range(len(leaves))) - {row[0]}
    radio = hear(packing, vehicle, comms, [1] * len(leaves), leaves, alive, [row[0]],
                 row[1:], failure_time=10.0)
    assert radio.detection_time == 14.0
    assert row[1] in radio.detectors[row[0]] and row[2] not in radio.detectors[row[0]]
    assert radio.hops == {row[1]: 0, row[2]: 1, row[3]: 2}
    assert radio.break_off[row[3]] == 14.5 and radio.unreached == []


def _model(config, **comms):
    from mcres.sim.model import Model

    return Model(config.model_copy(update={"comms": Comms(**comms) if comms else None}))


def test_recovery_is_delay_plus_advanced_phase(uh_config):
    """SPEC 9 (issue item 8): everyone linked, no hop latency. The recovery time counted from
    the failure is the detection delay plus the plain scenario's with level 1's phase
    advanced by that delay (the fleet flew on for the delay before breaking off)."""
    from mcres.sim.radio import any_scenarios as scenarios

    # Phases on the phase grid, where flights from a break-off time take them (SPEC 8's
    # quantisation): level 1's phase at t = 0 and its advance over the delay, 64 grid steps.
    step = 2 * math.pi / uh_config.transitions.phase_grid
    omega = uh_config.vehicle.speed / uh_config.vehicle.min_loiter_radius
    delay, phi0 = 64 * step / omega, 17 * step
    radio = _model(uh_config, range_m=1e5, heartbeat_s=delay / 3, timeout_beats=3,
                   hop_latency_s=0)
    plain = _model(uh_config)
    fail = [3, 17, 42, 60, 61, 62, 63, 100]
    (heard,) = scenarios(radio, [fail], phi0, flights=True)
    (base,) = scenarios(plain, [fail], phi0 + omega * delay, flights=True)
    assert [(m.uav, m.to_level, m.to_cell) for m in heard.moves] == \
        [(m.uav, m.to_level, m.to_cell) for m in base.moves]
    assert len(heard.flights.flights) == len(base.flights.flights) > 0
    assert heard.flights.recovery_time == pytest.approx(delay + base.flights.recovery_time,
                                                        abs=1e-3)


def test_short_range_leaves_movers_unreached(uh_config):
    """A range shorter than a leaf side links nobody: every failure undetected, nothing
    moves, the failed leaves stay holes; the document says so."""
    from mcres.sim.radio import any_scenarios as scenarios
    from mcres.sim.scenario import scenario_document

    model = _model(uh_config, range_m=50, heartbeat_s=1, timeout_beats=2)
    (s,) = scenarios(model, [[3, 17]], 0.0, flights=True)
    doc = scenario_document(model, s)
    assert doc["comms"]["undetected"] == [3, 17] and doc["moves"] == []
    assert not doc["success"] and sorted(doc["uncovered"]) == [3, 17]
    assert all(f["detectors"] == [] and f["detection_time"] is None
               for f in doc["comms"]["failures"])


BAD = [("range_m", 0, "comms.range_m"), ("range_m", -5, "comms.range_m"),
       ("heartbeat_s", 0, "comms.heartbeat_s"), ("timeout_beats", 0, "comms.timeout_beats"),
       ("hop_latency_s", -0.1, "comms.hop_latency_s")]


@pytest.mark.parametrize("key,value,field", BAD)
def test_bad_comms_exits_2_naming_the_field(tmp_path, key, value, field):
    config = yaml.safe_load((CONFIGS / "uh_radio.yaml").read_text())
    config["comms"][key] = value
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(config))
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "mcres.cli", "run", str(path), "--out",
                           str(out)], capture_output=True, text=True)
    assert done.returncode == 2, done.stderr
    assert field in done.stderr and "Traceback" not in done.stderr
    assert not out.exists()


def test_relayed_movers_break_off_late(uh_config):
    """Edge neighbours only (100 m), a block of losses: some movers hear the news over a
    relay hop, break off at t_d + h * hop_latency and arrive after it; the recovery time,
    counted from the failure, is the latest arrival."""
    from mcres.sim.radio import any_scenarios as scenarios
    from mcres.sim.scenario import scenario_document

    model = _model(uh_config, range_m=100, heartbeat_s=1, timeout_beats=3, hop_latency_s=0.2)
    (s,) = scenarios(model, [list(range(60, 81))], 0.0, flights=True)
    doc = scenario_document(model, s)
    movers = doc["comms"]["movers"]
    assert any(m["hops"] >= 1 for m in movers)
    arrival = {f.uav: f.arrival for f in s.flights.flights}
    for m in movers:
        assert m["break_off"] == pytest.approx(3.0 + 0.2 * m["hops"])
        assert arrival[m["uav"]] > m["break_off"]
    assert doc["recovery_time"] == pytest.approx(max(arrival.values()))
