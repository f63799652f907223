"""Shared fixtures: the project's configs, packed once per test session."""

import logging
import os
from pathlib import Path

import jax
import pytest

from mcres.config import load_config
from mcres.sim.model import Model

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


@pytest.fixture(scope="session", autouse=True)
def _cache_folder(tmp_path_factory):
    """The command line's cache (compiled programs, arrival tables) in a folder of the test
    session, never the user's; subprocesses inherit it."""
    saved = os.environ.get("MCRES_CACHE_DIR")
    os.environ["MCRES_CACHE_DIR"] = str(tmp_path_factory.mktemp("mcres-cache"))
    yield
    if saved is None:
        os.environ.pop("MCRES_CACHE_DIR")
    else:
        os.environ["MCRES_CACHE_DIR"] = saved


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
