"""Shared fixtures: the project's configs, packed once per test session."""

import logging
import os
import subprocess
import sys
from pathlib import Path

import jax
import pytest

from mcres.config import load_config
from mcres.sim.model import Model

CONFIGS = Path(__file__).resolve().parent.parent / "configs"

GRID = 72  # a coarse phase grid keeps the arrival tables quick to build

#: Sorties on a small area (63 UAVs), transits instantaneous: quick to compile and to run.
SORTIES = """
area: {x: [0, 500, 500, 0], y: [0, 0, 400, 400]}
vehicle: {min_loiter_radius: 60, speed: 15}
transitions: {enabled: false}
mission: {duration_s: 3600, mtbf_s: 1200}
"""

#: The same sorties timed, on a coarse phase grid: the class tables take seconds.
TIMED = SORTIES.replace("transitions: {enabled: false}",
                        "transitions: {enabled: true, phase_grid: 12}")


def coarse(config, **transitions):
    """``config`` on the coarse phase grid ``GRID`` (and any other ``transitions:`` fields)."""
    t = config.transitions.model_copy(update={"phase_grid": GRID, **transitions})
    return config.model_copy(update={"transitions": t})


#: The session's XLA:CPU setting: its classic emitters instead of the fusion emitters that are
#: the default. Most of the suite's time is XLA compiling each test's programs, and the
#: classic emitters compile them in about 40 % less time (the suite: 888 -> 534 s of XLA
#: compiles, 825 -> 574 s wall, 2-core VM), though the programs they make run up to a third
#: slower, which is why mcres itself keeps the defaults. Results are the same either way
#: (tests/test_xla_setting.py).
SUITE_XLA_FLAG = "--xla_cpu_use_fusion_emitters=false"


def pytest_configure(config):
    """Add :data:`SUITE_XLA_FLAG` to ``XLA_FLAGS`` before any test starts JAX; the xdist
    workers and the subprocesses of tests inherit it. XLA aborts on a flag it does not know,
    so a JAX without this one (a later release) is asked first, and keeps its defaults."""
    flags = os.environ.get("XLA_FLAGS", "")
    if os.environ.get("PYTEST_XDIST_WORKER") or SUITE_XLA_FLAG in flags:
        return  # a worker: the controller decided, and its environment is this one's
    flags = f"{flags} {SUITE_XLA_FLAG}".strip()
    probe = subprocess.run([sys.executable, "-c", "import jax; jax.devices()"],
                           env={**os.environ, "XLA_FLAGS": flags}, capture_output=True,
                           timeout=300)
    if probe.returncode == 0:
        os.environ["XLA_FLAGS"] = flags


@pytest.fixture(scope="session", autouse=True)
def _cache_folder(tmp_path_factory):
    """The command line's cache (compiled programs, arrival tables) in a folder of the test
    session, never the user's; subprocesses inherit it. Under xdist every worker of the
    session uses the same folder (as the subprocesses of one serial session do), so a program
    one worker compiled the other reads; this process keeps its programs there too. JAX
    locks that folder around each entry it reads or writes (mcres gives its cache a limit:
    :data:`mcres.util.cache.JAX_LIMIT`), so no reader sees an entry half written."""
    from mcres.util.cache import enable_compilation_cache

    if os.environ.get("PYTEST_XDIST_WORKER"):
        folder = tmp_path_factory.getbasetemp().parent / "mcres-cache"  # the session's
        folder.mkdir(exist_ok=True)
    else:
        folder = tmp_path_factory.mktemp("mcres-cache")
    saved = {k: os.environ.get(k) for k in ("MCRES_CACHE_DIR", "MCRES_CACHE_MAX_SIZE")}
    os.environ["MCRES_CACHE_DIR"] = str(folder)
    # No trimming of the shared folder: a command ending in one worker would delete what the
    # other is using (the trim itself is tested on folders of its own).
    os.environ["MCRES_CACHE_MAX_SIZE"] = "0"
    enable_compilation_cache(folder)
    yield
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key)
        else:
            os.environ[key] = value


@pytest.fixture(scope="session")
def uh_config():
    return load_config(CONFIGS / "uh.yaml")


@pytest.fixture(scope="session")
def campus_config():
    return load_config(CONFIGS / "campus.yaml")


@pytest.fixture(scope="session")
def uh_model(uh_config):
    return Model(uh_config)


@pytest.fixture(scope="session")
def campus_model(campus_config):
    return Model(campus_config)


class TraceLog(logging.Handler):
    """Counts JAX's "Finished tracing <name>" records while ``jax.log_compiles`` is on."""

    def __init__(self):
        super().__init__(logging.DEBUG)
        self.names = []

    def emit(self, record):
        message = record.getMessage()
        if message.startswith("Finished tracing "):
            self.names.append(message.split()[2])

    def count(self, name):
        return self.names.count(name)


@pytest.fixture
def traces():
    log, logger = TraceLog(), logging.getLogger("jax")
    logger.addHandler(log)
    try:
        with jax.log_compiles(True):
            yield log
    finally:
        logger.removeHandler(log)
