"""Shared fixtures: the project's configs, packed once per test session."""

from pathlib import Path

import pytest

from mcres.config import load_config
from mcres.sim.model import Model

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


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
