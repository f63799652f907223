"""Several devices and several processes give the single-device summary exactly."""

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

CONFIG = """
name: tiny
area: {x: [0, 900, 900, 0], y: [0, 0, 500, 500]}
vehicle: {min_loiter_radius: 60, speed: 15}
failures: {model: k_of_n, k: 12}
sweep: {param: failures.k, values: [40]}
run: {chunk_size: 1024, seed: 5}
transitions: {phase_grid: 72}  # a coarse grid: cheaper arrival rows, the same code
"""
TRIALS = "5000"  # not a multiple of the chunk: the last chunk is padded on every path


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    return {**os.environ, "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
            "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0",
            "JAX_COMPILATION_CACHE_DIR": str(tmp_path_factory.mktemp("jax-cache"))}


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "tiny.yaml"
    path.write_text(CONFIG)
    return path


def run(config, out, env, *extra, wait=True):
    cmd = [sys.executable, "-m", "mcres.cli", "run", str(config), "--trials", TRIALS, "--quiet",
           "--no-report", "--out", str(out), *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    if wait:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
    return proc


def results(out):
    summary = json.loads((out / "summary.json").read_text())
    with np.load(out / "accumulators.npz") as data:
        arrays = {name: data[name].tolist() for name in data.files if name != "points"}
        scalars = json.loads(str(data["points"]))["points"]
    return summary["points"], arrays, scalars, summary["provenance"]


@pytest.fixture(scope="module")
def single(config, env, tmp_path_factory):
    out = tmp_path_factory.mktemp("single") / "out"
    run(config, out, env)
    return results(out)


def test_two_devices_give_the_single_device_results(config, env, single, tmp_path):
    two = {**env, "JAX_NUM_CPU_DEVICES": "2"}
    run(config, tmp_path / "out", two, "--devices", "all")
    points, arrays, scalars, provenance = results(tmp_path / "out")
    assert provenance["devices"] == ["cpu:0", "cpu:1"]
    assert (points, arrays, scalars) == single[:3]


def test_two_processes_give_the_single_process_results(config, env, single, tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    common = ["--coordinator", f"127.0.0.1:{port}", "--num-processes", "2"]
    out = tmp_path / "out"
    worker = run(config, out, env, *common, "--process-id", "1", wait=False)
    run(config, out, env, *common, "--process-id", "0")
    _, err = worker.communicate(timeout=120)
    assert worker.returncode == 0, err
    points, arrays, scalars, provenance = results(out)
    assert provenance["processes"] == 2
    assert (points, arrays, scalars) == single[:3]
