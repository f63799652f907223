"""The report in seconds (issue 15, item 4): arrays kept on disk and parts made early change
nothing the report shows.

The report's flights are read from the cache folder once computed
(``mcres/util/saved_arrays.py``), and ``mcres run`` computes the report's config-only parts
in a thread while it simulates (``report.example.prepare``). These tests hold both to the
report written without them, byte for byte. Speed is measured by hand, never here.
"""

import shutil
from concurrent.futures import Future

import jax.numpy as jnp
import numpy as np
import pytest
from test_report_speed import small_uh_run

import mcres.util.saved_arrays as saved
from mcres.outputs.report import write_report
from mcres.outputs.report.example import prepare
from mcres.transits.flights import PATH_ROWS, PATH_SAMPLES, _airplane_path, _words
from mcres.util.arrays import pad_rows


def test_saved_arrays_are_computed_once_and_read_back(tmp_path, monkeypatch):
    monkeypatch.setattr(saved, "cache_folder", lambda: tmp_path)
    calls = []

    def double(x, scale):
        calls.append(scale)
        return {"y": x * scale, "n": np.int64(len(x))}

    x = np.arange(5, dtype=np.float32)
    first = saved.saved_arrays("double", double, x, 2.0)
    second = saved.saved_arrays("double", double, x, 2.0)
    assert calls == [2.0]  # the second call read the file
    assert len(list(tmp_path.glob("double-*.npz"))) == 1
    for out in (first, second):
        np.testing.assert_array_equal(out["y"], x * 2)
        assert out["y"].dtype == np.float32 and int(out["n"]) == 5
    # Any argument that differs is another entry: a value, an array's bytes, its dtype.
    saved.saved_arrays("double", double, x, 3.0)
    saved.saved_arrays("double", double, x + 1, 2.0)
    saved.saved_arrays("double", double, x.astype(np.float64), 2.0)
    assert calls == [2.0, 3.0, 2.0, 2.0]
    assert len(list(tmp_path.glob("double-*.npz"))) == 4


def test_an_unreadable_saved_file_is_computed_again(tmp_path, monkeypatch):
    monkeypatch.setattr(saved, "cache_folder", lambda: tmp_path)
    x = np.ones(3)
    saved.saved_arrays("ones", lambda a: {"y": a}, x)
    (path,) = tmp_path.glob("ones-*.npz")
    path.write_bytes(b"not a zip file")
    out = saved.saved_arrays("ones", lambda a: {"y": a + 1}, x)
    np.testing.assert_array_equal(out["y"], x + 1)  # recomputed, not trusted
    np.testing.assert_array_equal(np.load(path)["y"], x + 1)  # and written over


def test_without_a_cache_folder_nothing_is_written(tmp_path, monkeypatch):
    monkeypatch.setattr(saved, "cache_folder", lambda: None)
    calls = []
    for _ in range(2):
        saved.saved_arrays("f", lambda a: calls.append(1) or {"y": a}, np.zeros(2))
    assert len(calls) == 2 and not list(tmp_path.iterdir())


def test_the_folder_is_mcres_cache_while_it_compiles_there(tmp_path, monkeypatch):
    import os
    from pathlib import Path

    # The session compiles into $MCRES_CACHE_DIR/xla (conftest): its arrays go beside.
    assert saved.cache_folder() == Path(os.environ["MCRES_CACHE_DIR"]) / "arrays"
    # Compiling elsewhere (as with --no-cache, or JAX's cache pointed away): no folder.
    monkeypatch.setenv("MCRES_CACHE_DIR", str(tmp_path))
    assert saved.cache_folder() is None


def test_an_unstable_argument_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(saved, "cache_folder", lambda: tmp_path)
    with pytest.raises(TypeError, match="no stable description"):
        saved.saved_arrays("f", lambda a: {"y": np.zeros(1)}, object())


def test_the_flights_words_are_the_airplane_path_programs(uh_model):
    """The words now come from the program that samples the drawn paths; they are the ones
    the airplane-path program alone gives, on the deployment's 153 flights. That program is
    compiled at another optimisation level (``RUN_FEW_TIMES``), so its lengths may round
    differently in float32, but no further than a few float32 steps."""
    from mcres.transits.flights import default_base, sample_paths

    motion, packing = uh_model.motion, uh_model.packing
    base = default_base(uh_model.config)
    flights = uh_model.deployment().flights
    start = np.array([[0.0, 0.0, 0.0, base.heading]] * len(flights))
    join = np.array([f.join_in for f in flights])
    join[:, :2] -= [base.x, base.y]
    words = _words(motion, start, join)
    expect_word, expect_case = [], []
    for lo in range(0, len(flights), PATH_ROWS):
        hi = min(len(flights), lo + PATH_ROWS)
        q0 = jnp.asarray(pad_rows(start[lo:hi], PATH_ROWS), jnp.float32)
        q1 = jnp.asarray(pad_rows(join[lo:hi], PATH_ROWS), jnp.float32)
        path = _airplane_path(q0, q1, motion.turn_radius, motion.climb)
        expect_word.append(np.asarray(path.word)[: hi - lo])
        expect_case.append(np.asarray(path.case)[: hi - lo])
        drawn, _ = sample_paths(q0, q1, jnp.float32(motion.turn_radius),
                                jnp.float32(motion.climb), n=PATH_SAMPLES)
        np.testing.assert_allclose(np.asarray(drawn.length), np.asarray(path.length),
                                   rtol=4 * np.finfo(np.float32).eps)
    np.testing.assert_array_equal(words["word"], np.concatenate(expect_word))
    np.testing.assert_array_equal(words["case"], np.concatenate(expect_case))
    assert len(set(words["word"].tolist())) > 1  # not one word for every flight
    assert packing.n_leaves == len(flights)


@pytest.fixture(scope="module")
def run_dir(uh_config, tmp_path_factory):
    return small_uh_run(uh_config, tmp_path_factory.mktemp("cache"))


def _report(run_dir, tmp_path, name, **kwargs) -> bytes:
    folder = tmp_path / name
    shutil.copytree(run_dir, folder)
    write_report(folder, **kwargs)
    return (folder / "report.pdf").read_bytes() + (folder / "report.html").read_bytes()


@pytest.fixture(scope="module")
def plain_report(run_dir, tmp_path_factory):
    """The report computed without the array cache (as if --no-cache)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(saved, "cache_folder", lambda: None)
        return _report(run_dir, tmp_path_factory.mktemp("plain"), "uh")


def test_the_report_from_saved_arrays_is_the_computed_one(run_dir, plain_report, tmp_path,
                                                           monkeypatch):
    monkeypatch.setattr(saved, "cache_folder", lambda: tmp_path / "arrays")
    cold = _report(run_dir, tmp_path, "cold")
    kept = sorted(p.name.split("-")[0] for p in (tmp_path / "arrays").iterdir())
    assert {"arrivals", "airplane_words", "flight_paths", "trial_phase",
            "example_failures"} <= set(kept)
    warm = _report(run_dir, tmp_path, "warm")
    assert cold == plain_report and warm == plain_report


def _done(value=None, error=None) -> Future:
    future = Future()
    if error is not None:
        future.set_exception(error)
    else:
        future.set_result(value)
    return future


@pytest.fixture(scope="module")
def prepared(run_dir):
    from mcres.outputs.folder import load_saved_run

    return prepare(load_saved_run(run_dir).config)


def test_prepared_parts_give_the_same_report(run_dir, plain_report, prepared, tmp_path):
    assert _report(run_dir, tmp_path, "prepared", prepared=_done(prepared)) == plain_report


def test_parts_prepared_from_the_runs_model_share_it(prepared):
    # mcres run hands its own model to the thread: the packing is built once, not twice.
    again = prepare(prepared.model)
    assert again.model is prepared.model and again.config is prepared.config
    assert again.example == prepared.example


def test_parts_prepared_from_another_config_or_failed_are_not_used(run_dir, plain_report,
                                                                   prepared, tmp_path):
    other = prepare(prepared.config.with_run(seed=7))
    # Parts that would show another example if they were used.
    assert other.example.scenario != prepared.example.scenario
    assert _report(run_dir, tmp_path, "other", prepared=_done(other)) == plain_report
    failed = _done(error=RuntimeError("the thread failed"))
    assert _report(run_dir, tmp_path, "failed", prepared=failed) == plain_report


def test_mcres_run_prepares_the_report_parts_in_a_thread(prepared):
    import threading

    from mcres.cli.runs import _report_parts

    before = threading.Thread(target=lambda: None)
    before.start()
    parts = _report_parts(prepared.config, before).result(timeout=600)
    assert parts.config == prepared.config and parts.example == prepared.example
    failing = _report_parts("not a config", before)
    with pytest.raises(Exception):
        failing.result(timeout=600)
