"""Transit times over radio links in the Monte Carlo (SPEC 9): each reached mover breaks off
when the news reaches it, recovery time counted from the failure. Held to the reference
mover by mover, to ``mcres scenario`` and to the plain engine at an advanced phase."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_transitions import GRID, step_seconds, with_transitions

from mcres.config import Comms
from mcres.engine.comms import comms_tables, hop_schedule, run_heard
from mcres.engine.failures import build_failure_tables, sampler
from mcres.engine.rules import recover_batch
from mcres.reference.comms import heard_transits
from mcres.reference.comms import recover_heard as reference_heard
from mcres.sim.model import Model
from mcres.sim.radio_mc import RadioTables, _Timing
from mcres.sim.simulator import Simulator


def _model(config, **comms):
    return Model(config.model_copy(update={"comms": Comms(**comms)}))


def _engine_rows(model, trials, seed=0):
    """The comms pass's per-trial rows with times, and the trials' failed masks."""
    config, packing = model.config, model.packing
    fail, params = sampler([config.failures], packing.n_leaves)
    ftables = build_failure_tables(packing)
    ct = comms_tables(packing, config.vehicle, config.comms.range_m)
    timing = _Timing(model, config.comms, RadioTables())
    key, index = jax.random.key(seed), jnp.arange(trials, dtype=jnp.int32)
    rows = jax.device_get(run_heard(model.tables, ct, ftables, params[0], key, index,
                                    fail=fail, recover=recover_batch, **timing.engine_args()))
    rows.update(timing.times(rows))
    keys = jax.vmap(lambda t: jax.random.fold_in(key, t))(index)
    masks = np.asarray(jax.vmap(lambda k: fail(k, ftables, params[0]))(keys))
    return rows, masks


def test_engine_times_over_radio_equal_the_reference(uh_config):
    """Edge neighbours only (100 m), 0.35 s per hop: movers break off at different times;
    the engine's recovery time and distance are the reference's, mover by mover."""
    model = _model(with_transitions(uh_config), range_m=100, heartbeat_s=1, timeout_beats=3,
                   hop_latency_s=0.35)
    rows, masks = _engine_rows(model, 8)
    motion, packing = model.motion, model.packing
    late = 0
    for t in range(8):
        truth, heard = reference_heard(packing, model.config.vehicle, model.config.comms,
                                       masks[t].nonzero()[0].tolist())
        ref = heard_transits(packing, motion, truth, heard, int(rows["row"][t]))
        late += any(h for h in heard.hops.values() if h)
        gap = abs(int(rows["recovery_ms"][t]) / 1000 - ref["recovery_time"])
        # float32 round-off may move one arrival to the next join-phase sample, no further
        assert gap <= step_seconds(motion, max(ref["phases"], default=2)) + 1e-3, (t, ref)
        if ref["phases"]:
            assert int(rows["distance_dm"][t]) / 10 == pytest.approx(ref["distance"], rel=0.02)
            assert int(rows["recovery_ms"][t]) >= 3000  # counted from the failure
        else:
            assert rows["recovery_ms"][t] == 0 and rows["distance_dm"][t] == 0
    assert late > 0  # some trial relays the news over a hop


def test_everyone_linked_is_the_delay_plus_the_plain_run_at_the_advanced_phase(uh_config):
    """Issue 17 item 8, in the engine: a range that links everyone, no hop latency. Every
    trial's recovery time is the detection delay plus the plain run's at level 1's phase
    advanced by that delay (the same trials, fixed failure phases on the grid)."""
    step = 2 * math.pi / GRID
    delay = 4.5
    base = with_transitions(uh_config, failure_phase=5 * step)
    model = _model(base, range_m=1e5, heartbeat_s=1.5, timeout_beats=3, hop_latency_s=0)
    _, steps = hop_schedule(model.motion, delay, 0.0, 1)
    advanced = with_transitions(uh_config, failure_phase=(5 + int(steps[0, 0])) * step)
    simulator = Simulator(Model(advanced), chunk_size=64)
    plain, _, _ = jax.device_get(simulator.chunk(jax.random.key(0), 0, 16, 0))
    rows, _ = _engine_rows(model, 16)
    gap = np.abs(rows["recovery_ms"] - (np.asarray(plain["recovery_ms"])[:16] + 4500)) / 1000
    assert (gap <= step_seconds(model.motion, 4) + 2e-3).all(), gap
    assert (gap <= 2e-3).sum() >= 15
    assert (np.asarray(plain["recovery_ms"])[:16] > 0).all()


def test_engine_times_match_the_scenario(uh_config):
    """Break-off times on the phase grid (so nothing is rounded): the Monte Carlo's recovery
    time of a trial is what ``mcres scenario`` flies for its failed set."""
    from mcres.sim.radio import any_scenarios

    config = with_transitions(uh_config, failure_phase=0.0)
    omega = config.vehicle.speed / config.vehicle.min_loiter_radius
    beat = 2 * math.pi / GRID / omega  # one grid step of level 1's phase, seconds
    model = _model(config, range_m=100, heartbeat_s=beat, timeout_beats=8,
                   hop_latency_s=2 * beat)
    rows, masks = _engine_rows(model, 3, seed=2)
    flown = any_scenarios(model, [m.nonzero()[0].tolist() for m in masks], 0.0, flights=True)
    for t, s in enumerate(flown):
        got = int(rows["recovery_ms"][t]) / 1000
        assert got == pytest.approx(s.flights.recovery_time, abs=step_seconds(model.motion, 4) + 2e-3)
