"""In-phase transitions (SPEC 6): the engine against the plain reference, and independent truths."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mcres
from mcres import reference
from mcres.config import ConfigError, parse_config
from mcres.engine.strategy import Strategy
from mcres.geometry.airplane import (
    airplane_path,
    airplane_path_length,
    sample_airplane_path,
)
from mcres.sim.model import Model
from mcres.sim.simulator import Simulator, sample_failures
from mcres.transits.classes import decode, encode, quarter_turn
from mcres.transits.motion import OVERSAMPLE, arrivals, break_off

GRID = 72  # a coarse phase grid keeps the reference quick; the rule is the same


def with_transitions(config, **fields):
    t = config.transitions.model_copy(update={"phase_grid": GRID, **fields})
    return config.model_copy(update={"transitions": t})


@pytest.fixture(scope="module")
def uh_grid(uh_config):
    return with_transitions(uh_config)


def step_seconds(motion, level):
    """How much later than the exact crossing a grid arrival may be: one join-phase sample."""
    return motion.radius[level - 1] * 2 * math.pi / (motion.phase_grid * OVERSAMPLE) / motion.speed


def engine_rows(config, point, trials, strategy=None):
    simulator = Simulator(Model(config), chunk_size=64, strategy=strategy)
    rows, _, _ = jax.device_get(simulator.chunk(jax.random.key(0), 0, trials, point))
    return simulator, {k: np.asarray(v)[:trials] for k, v in rows.items()}


@pytest.mark.parametrize("point, trials", [(0, 10), (9, 6), (14, 5)])  # k = 19, 50, 100
def test_engine_times_equal_the_reference(uh_grid, point, trials):
    simulator, rows = engine_rows(uh_grid, point, trials)
    packing, motion = simulator.model.packing, simulator.classes.motion
    masks = sample_failures(simulator, range(trials), 0, point)
    close = 0
    for t in range(trials):
        outcome = reference.recover(packing, masks[t].nonzero()[0].tolist())
        phi0 = 2 * math.pi * int(rows["phase_index"][t]) / motion.phase_grid
        ref = reference.transits(packing, motion, outcome, phi0)
        top = max([f.level for f in ref.transits], default=1)
        gap = abs(int(rows["recovery_ms"][t]) / 1000 - ref.recovery_time)
        # float32 round-off may move one arrival to the next join-phase sample, no further
        assert gap <= step_seconds(motion, top) + 1e-3, (t, rows["recovery_ms"][t], ref)
        close += gap <= 2e-3
        if ref.transits:
            assert int(rows["distance_dm"][t]) / 10 == pytest.approx(ref.distance, rel=0.02)
        else:
            assert rows["recovery_ms"][t] == 0 and rows["distance_dm"][t] == 0
    assert close >= trials - 1


def test_a_fixed_failure_phase_gives_the_reference_at_that_phase(uh_grid):
    config = with_transitions(uh_grid, failure_phase=2.5)
    simulator, rows = engine_rows(config, 9, 6)
    packing, motion = simulator.model.packing, simulator.classes.motion
    assert simulator.classes.rows == 4  # the fixed phase and its three quarter turns
    masks = sample_failures(simulator, range(6), 0, 9)
    for t in range(6):
        outcome = reference.recover(packing, masks[t].nonzero()[0].tolist())
        ref = reference.transits(packing, motion, outcome, 2.5)
        assert abs(int(rows["recovery_ms"][t]) / 1000 - ref.recovery_time) <= step_seconds(motion, 2) + 1e-3


@pytest.mark.parametrize("view", [(2, 4096), (64, 16)])  # too few classes; too few rows
def test_times_past_the_engines_view_of_the_tables_are_the_same(uh_grid, view):
    # The Monte-Carlo program reads a fixed-shape view of the arrival tables; movers whose
    # class or row lies past it read as missing and are timed by a lookup in the whole tables.
    _, wide = engine_rows(uh_grid, 14, 64)  # k = 100: movers of many classes
    # builds the rows these trials need
    simulator, _ = engine_rows(uh_grid, 14, 64, Strategy(arrival_view=view))
    assert simulator.classes.count > view[0] or simulator.classes.rows_built > view[1]
    rows, _, _ = jax.device_get(simulator.chunk(jax.random.key(0), 0, 64, 14))  # reads the view
    narrow = {k: np.asarray(v) for k, v in rows.items()}
    for name in ("recovery_ms", "distance_dm", "phase_index"):
        assert (wide[name] == narrow[name]).all(), name


def test_class_codes_round_trip_and_quarter_turns_are_rotations():
    rng = np.random.default_rng(0)
    dx, dy = 2 * rng.integers(-20, 20, 200) + 1, 2 * rng.integers(-20, 20, 200) + 1
    q, cx, cy = quarter_turn(dx, dy)
    assert (cx > 0).all() and (cy > 0).all()
    # (dx, dy) = R^q (cx, cy) with R the counter-clockwise quarter turn
    x, y = cx.copy(), cy.copy()
    for _ in range(3):
        turn = q > 0
        x[turn], y[turn], q = -y[turn], x[turn], np.where(turn, q - 1, q)
    assert (x == dx).all() and (y == dy).all()
    level, q2, cx2, cy2 = decode(encode(3, quarter_turn(dx, dy)[0], cx, cy))
    assert (level == 3).all() and (cx2 == cx).all() and (cy2 == cy).all()
    assert (q2 == quarter_turn(dx, dy)[0]).all()


def test_high_climbs_take_the_climb_time_whatever_the_phase(uh_model):
    # A level-3 promotion climbs 160 m over a short ground track: the medium/high case, whose
    # length |dz| / sin(gamma) does not depend on the join pose, so the path fits exactly when
    # v T reaches it, for every psi and every failure phase.
    motion = uh_model.motion
    phases = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    T, length, _ = arrivals(motion, break_off(motion, phases), np.tile([[60.0, 20.0]], (8, 1)), 3)
    climb = (motion.altitude[2] - motion.altitude[0]) / math.sin(motion.climb)
    assert np.allclose(length, climb, rtol=1e-5)
    assert np.allclose(T, climb / motion.speed, rtol=1e-4)


def test_arrivals_are_feasible_and_no_later_than_one_sample_after_the_earliest(uh_model):
    # Brute force: walk the arrival time on a fine grid with exact lengths.
    motion = uh_model.motion
    r, h, v = motion.radius[1], motion.altitude[1], motion.speed
    start = break_off(motion, 0.7)
    centre = np.array([40.0, 40.0 * 3])  # a lend's offset: the path length varies with psi
    T, length, phase = arrivals(motion, start, centre, 2)
    for m in range(0, motion.phase_grid, 37):
        psi = 2 * np.pi * m / motion.phase_grid
        t = np.linspace(0.05, T[0, m] + 1.0, 40_000)
        theta = psi + v * t / r
        join = np.stack([centre[0] + r * np.cos(theta), centre[1] + r * np.sin(theta),
                         np.full_like(t, h), theta + np.pi / 2], axis=1)
        d = np.asarray(airplane_path_length(jnp.asarray(np.tile(start, (len(t), 1)), jnp.float32),
                                            jnp.asarray(join, jnp.float32),
                                            motion.turn_radius, motion.climb))
        earliest = t[np.argmax(d <= v * t)]
        assert length[0, m] <= v * T[0, m] * (1 + 1e-5) + 1e-3  # feasible
        assert earliest - 2 * (t[1] - t[0]) <= T[0, m] <= earliest + step_seconds(motion, 2) + 1e-3
        assert phase[0, m] == pytest.approx(psi + v * T[0, m] / r, abs=1e-5)


def test_scenario_paths_end_on_the_destination_slot_at_the_arrival(uh_model):
    # The independent check of "in phase": fly the sampled path from the break-off pose and
    # land where the destination level's phase law puts the slot at time T.
    scenario = mcres.scenario(uh_model, [3, 17, 42, 60, 61, 62, 63], phase=1.3)
    flights = scenario.flights
    assert flights.flights and flights.recovery_time == max(f.arrival for f in flights.flights)
    motion, packing = uh_model.motion, uh_model.packing
    # Relative to each break-off point, where float32 is exact enough; one batched path call.
    origin = np.array([f.break_off[:2] for f in flights.flights])
    q0 = np.array([f.break_off for f in flights.flights]) - np.c_[origin, np.zeros((len(origin), 2))]
    q1 = np.array([f.join_in for f in flights.flights]) - np.c_[origin, np.zeros((len(origin), 2))]
    fly = jax.jit(lambda a, b: sample_airplane_path(
        a, airplane_path(a, b, motion.turn_radius, motion.climb), 64)[..., -1, :])
    ends = np.asarray(fly(jnp.asarray(q0, jnp.float32), jnp.asarray(q1, jnp.float32)))
    for f, end, o in zip(flights.flights, ends, origin):
        level, cell = scenario.level[f.uav], scenario.cell[f.uav]
        centre = packing.origin + (np.asarray(cell) + 0.5) * packing.side(level)
        r = motion.radius[level - 1]
        phase = flights.phases[level] + motion.speed * f.arrival / r
        slot = [centre[0] + r * math.cos(phase), centre[1] + r * math.sin(phase)]
        assert np.hypot(*(end[:2] + o - slot)) < 1e-3 * r
        assert end[2] == pytest.approx(motion.altitude[level - 1], abs=1e-2)
        assert math.cos(end[3] - (phase + math.pi / 2)) > 1 - 1e-6  # tangent, counter-clockwise
        # the join-in pose sits at the phase the level's law gives at T
        joined = math.atan2(f.join_in[1] - centre[1], f.join_in[0] - centre[0])
        assert abs(math.remainder(joined - phase, 2 * math.pi)) < 1e-6
        assert f.min_length <= f.length * (1 + 1e-5) + 1e-3


def test_scenario_json_carries_a_path_on_each_movers_last_move(uh_model):
    from mcres.sim.scenario import scenario_document

    doc = scenario_document(uh_model, mcres.scenario(uh_model, [3, 17, 42], phase=0.0))
    assert doc["recovery_time"] > 0 and doc["distance"] > 0
    paths = [m["path"] for m in doc["moves"] if m["path"] is not None]
    assert len(paths) == len({m["uav"] for m in doc["moves"]})
    for p in paths:
        assert set(p) == {"word", "length", "min_length", "transit_time", "break_off", "join_in",
                          "case"}
        assert p["case"] in ("low", "medium", "high") and len(p["join_in"]) == 4
        assert p["length"] == pytest.approx(20.0 * p["transit_time"])


def test_deployment_reaches_every_circle_in_phase(campus_model):
    flights = campus_model.deployment()
    motion, packing = campus_model.motion, campus_model.packing
    assert len(flights.flights) == packing.n_leaves
    base = np.asarray(flights.flights[0].break_off[:2])
    centres = packing.centers(1)
    # nobody can beat the straight line to its circle
    floor = (np.hypot(*(centres - base).T) - motion.radius[0]) / motion.speed
    arrival = np.array([f.arrival for f in flights.flights])
    assert (arrival >= floor - 1e-3).all()
    assert flights.recovery_time == pytest.approx(arrival.max())
    for f in flights.flights[:: max(1, len(flights.flights) // 5)]:
        phase = flights.phases[1] + motion.speed * f.arrival / motion.radius[0]
        c = centres[f.uav]
        assert f.join_in[0] == pytest.approx(c[0] + motion.radius[0] * math.cos(phase), abs=0.05)
        assert f.join_in[1] == pytest.approx(c[1] + motion.radius[0] * math.sin(phase), abs=0.05)


@pytest.mark.parametrize("text, field", [
    ("transitions: {phase_grid: 90}", "transitions.phase_grid"),
    ("transitions: {phase_grid: 0}", "transitions.phase_grid"),
    ("transitions: {failure_phase: .nan}", "transitions.failure_phase"),
    ("transitions: {speed: 3}", "transitions.speed"),
    ("base: {x: 1}", "base.y"),
    ("transitions: {enabled: false}\nexpect: [{metric: recovery_time_p95, op: '<=', value: 30}]",
     "expect.0.metric"),
])
def test_bad_transition_settings_name_the_field(uh_config, text, field):
    import yaml

    doc = yaml.safe_load(yaml.safe_dump(uh_config.model_dump(mode="json", exclude_none=True)))
    doc.pop("expect")
    doc.update(yaml.safe_load(text))
    with pytest.raises(ConfigError) as err:
        parse_config(yaml.safe_dump(doc))
    assert err.value.field == field


def test_trial_phase_is_the_phase_the_engine_drew(uh_grid):
    from mcres.transits.flights import trial_phase

    simulator, rows = engine_rows(uh_grid, 0, 8)
    motion = simulator.classes.motion
    for t in range(8):
        assert trial_phase(motion, 0, t) == pytest.approx(
            2 * math.pi * int(rows["phase_index"][t]) / motion.phase_grid)
