"""Killed and interrupted runs: checkpoints, --resume, Ctrl-C, and atomic run folders."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

CONFIG = """
name: tiny
area: {x: [0, 700, 700, 0], y: [0, 0, 500, 500]}
vehicle: {min_loiter_radius: 60, speed: 15}
failures: {model: k_of_n, k: 9}
sweep: {param: failures.k, values: [20, 40]}
run: {chunk_size: 2048}
transitions: {phase_grid: 72}  # a coarse grid: cheaper arrival rows, the same code
"""
TRIALS = "150000"
# Subprocesses share compiled programs through JAX's persistent cache.
CACHE = {"JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
         "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0"}


ENV: dict = {}


@pytest.fixture(scope="module", autouse=True)
def compile_cache(tmp_path_factory):
    # The environment as the session set it (conftest: its cache folder, never the user's),
    # not as it was when this module was imported.
    ENV.update(os.environ, **CACHE,
               JAX_COMPILATION_CACHE_DIR=str(tmp_path_factory.mktemp("jax-cache")))


def start(tmp_path, *extra):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(CONFIG)
    cmd = [sys.executable, "-m", "mcres.cli", "run", str(cfg), "--trials", TRIALS, "--quiet",
           "--no-report", "--out", str(tmp_path / "out"), "--checkpoint-every", "0.2", *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)


def wait_for(path: Path, proc, timeout=120.0):
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, f"the run ended before its first checkpoint: {proc.stderr.read()}"
        assert time.monotonic() < deadline, "no checkpoint appeared"
        time.sleep(0.05)


def points(folder: Path):
    return json.loads((folder / "summary.json").read_text())["points"]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("whole")
    proc = start(tmp)
    assert proc.wait() == 0, proc.stderr.read()
    return points(tmp / "out")


def run_once(tmp_path, *extra):
    return subprocess.run(
        [sys.executable, "-m", "mcres.cli", "run", str(tmp_path / "tiny.yaml"), "--quiet",
         "--no-report", "--out", str(tmp_path / "out"), *extra],
        capture_output=True, text=True, env=ENV)


def test_resume_after_sigkill_gives_the_uninterrupted_summary(tmp_path, uninterrupted):
    (tmp_path / "tiny.yaml").write_text(CONFIG)
    earlier = run_once(tmp_path, "--trials", "300")
    assert earlier.returncode == 0, earlier.stderr
    before = (tmp_path / "out" / "summary.json").read_bytes()

    checkpoint = tmp_path / ".out.checkpoint.npz"
    proc = start(tmp_path)
    wait_for(checkpoint, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert (tmp_path / "out" / "summary.json").read_bytes() == before, \
        "a killed run leaves the earlier run folder as it was"

    other = run_once(tmp_path, "--trials", TRIALS, "--seed", "7", "--resume")
    assert other.returncode == 2 and "--resume" in other.stderr, other.stderr
    assert "Traceback" not in other.stderr

    resumed = start(tmp_path, "--resume")
    assert resumed.wait() == 0, resumed.stderr.read()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["provenance"]["resumed_from_trials"] > 0
    assert summary["points"] == uninterrupted
    assert not checkpoint.exists(), "a finished run removes its checkpoint"


def test_ctrl_c_keeps_the_checkpoint_and_exits_130(tmp_path):
    checkpoint = tmp_path / ".out.checkpoint.npz"
    proc = start(tmp_path)
    wait_for(checkpoint, proc)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 130
    assert "--resume" in proc.stderr.read()
    assert checkpoint.exists() and not (tmp_path / "out").exists()
