"""Time to answer (issue 15): what makes the main job quicker changes no result.

Speed itself is measured by ``mcres bench --main-job``, never here; these tests hold the
shapes that keep compiles down to the same outputs (the report's: test_report_speed.py).
"""

import threading

import jax
import jax.monitoring
import numpy as np
from conftest import GRID, coarse
from test_transitions import engine_rows, with_transitions

import mcres
from mcres.outputs import figures
from mcres.sim.model import Model
from mcres.transits import motion as transit_motion
from mcres.transits.classes import VIEW_ROWS, ClassTables, offset_width


def test_the_arrival_view_is_sized_from_the_config(uh_config):
    motion = Model(coarse(uh_config)).motion
    tables = ClassTables(motion, 4)
    classes = offset_width(2) ** 2 + offset_width(3) ** 2 + offset_width(4) ** 2
    assert classes == 525  # 5 x 5, 10 x 10 and 20 x 20 positive offsets
    assert tables.view == (classes, min(classes * GRID, VIEW_ROWS))
    # The tables start at the view's size, so the program reading the view never changes.
    assert tables.index.shape[0] == classes and tables.pool.shape[0] == tables.view[1]


def test_a_run_stays_inside_the_view_and_builds_each_row_once(uh_config):
    # k = 100 (sweep point 14): movers of many classes and quarter turns, all levels; the
    # chunk of test_transitions.py (one program for both).
    simulator, _ = engine_rows(with_transitions(uh_config), 14, 64)
    tables = simulator.classes
    assert tables.rows_built > 0
    # Grown past its view, the lookup in the whole tables would compile once per size.
    assert tables.pool.shape[0] == tables.view[1] and tables.index.shape[0] == tables.view[0]
    # Two quarter turns of one class needing the same row build it once.
    assert tables.rows_built == int((tables.index >= 0).sum())


def test_figure_size_asks_without_building(campus_config):
    packing = mcres.plan(campus_config)
    built = []

    def draw(fig):
        built.append(fig)
        return figures.deployment_map(packing, campus_config.vehicle, fig=fig)

    assert figures.figure_size(draw) == (7.5, 6.6)
    assert tuple(draw(None).get_size_inches()) == (7.5, 6.6)
    assert built[0] is figures.SIZE_ONLY  # asked, the function stopped at its figure


def test_a_warm_up_leaves_the_arrival_programs_compiled(uh_config):
    # A phase grid no other test uses: these programs are compiled here, by the warm-up.
    motion = Model(coarse(uh_config, phase_grid=36)).motion
    transit_motion.warm_up(motion)
    key = (tuple(jax.local_devices()), 36 * transit_motion.OVERSAMPLE, 36, motion.turns(4))
    assert key in transit_motion._warming
    compiled = []

    def listen(event, seconds, **labels):
        # This thread's compiles only: the warm-up's own may end while arrivals waits on it.
        if event.endswith("backend_compile_duration") and threading.current_thread() is main:
            compiled.append(labels.get("fun_name"))

    main = threading.current_thread()

    start = transit_motion.break_off(motion, motion.phases[[0, 9, 20]])
    jax.monitoring.register_event_duration_secs_listener(listen)
    try:  # waits for the warm-up, then runs what it compiled
        T, length, join = transit_motion.arrivals(motion, start, [[40.0, 40.0]] * 3, [2, 3, 4],
                                                  turns=motion.turns(4))
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert not transit_motion._warming[key].is_alive()
    assert not any(name and ("_lengths" in name or "_arrivals" in name) for name in compiled)
    assert T.shape == (3, 36) and np.isfinite(T).all() and (T > 0).all()
    assert (length > 0).all() and np.isfinite(join).all()
