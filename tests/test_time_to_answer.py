"""Time to answer (issue 15): what makes the main job quicker changes no result.

Speed itself is measured by ``mcres bench --main-job``, never here; these tests hold the
shapes that keep compiles down, and the report's second process, to the same outputs.
"""

import os
import shutil

import jax
import jax.numpy as jnp
import pytest
from test_transitions import engine_rows, with_transitions

import mcres
from mcres.outputs import figures
from mcres.outputs.folder import load_saved_run
from mcres.outputs.report import parallel, write_report
from mcres.outputs.runs import write_run
from mcres.sim.model import Model
from mcres.sim.simulate import simulate
from mcres.transits.classes import VIEW_ROWS, ClassTables, offset_width

GRID = 72  # a coarse phase grid keeps the arrival tables quick to build


def coarse(config):
    t = config.transitions.model_copy(update={"phase_grid": GRID})
    return config.model_copy(update={"transitions": t})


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


def _render(i: int) -> str:
    return f"page {i}"


def test_the_background_renders_in_a_child_in_order(monkeypatch):
    monkeypatch.setenv("MCRES_REPORT_PROCESSES", "2")
    background = parallel.Background(_render, 3)
    assert background.running
    assert background.results() == ["page 0", "page 1", "page 2"]


def test_a_failing_or_jax_touching_child_falls_back_to_the_parent(monkeypatch):
    monkeypatch.setenv("MCRES_REPORT_PROCESSES", "2")
    monkeypatch.setattr(parallel, "WAIT_S", 60.0)
    parent = os.getpid()
    values = jnp.arange(3.0)  # a JAX array: its host value would deadlock a forked child

    def render(i: int) -> str:
        if os.getpid() != parent and i == 1:
            return str(jax.device_get(values)[i])  # refused in the child: an error, no hang
        return f"page {i}"

    background = parallel.Background(render, 3)
    assert background.running
    assert background.results() == ["page 0", "page 1", "page 2"]  # rendered here instead

    monkeypatch.setenv("MCRES_REPORT_PROCESSES", "1")
    assert not parallel.Background(render, 3).running


@pytest.fixture(scope="module")
def small_run_dir(uh_config, tmp_path_factory):
    config = coarse(uh_config).model_copy(
        update={"sweep": uh_config.sweep.model_copy(update={"values": [0, 19]}), "expect": []})
    return write_run(simulate(config, trials=128, seed=0, chunk_size=128),
                     tmp_path_factory.mktemp("fast") / "uh", report=False)


def test_the_report_is_the_same_rendered_in_one_process_or_two(small_run_dir, tmp_path,
                                                               monkeypatch):
    files = {}
    for processes in ("1", "2"):
        monkeypatch.setenv("MCRES_REPORT_PROCESSES", processes)
        folder = tmp_path / processes
        shutil.copytree(small_run_dir, folder)
        write_report(folder)
        files[processes] = {name: (folder / name).read_bytes()
                            for name in ("report.html", "report.pdf")}
        assert not [p.name for p in folder.iterdir() if ".partial-" in p.name]
    assert files["1"] == files["2"]
    # The figures that draw flights (paths sampled before the child forks) are in it.
    assert load_saved_run(small_run_dir).model.timed
    for figure in ("fig-deployment-paths", "fig-transitions", "fig-transition-detail"):
        assert f'id="{figure}"'.encode() in files["2"]["report.html"], figure
