"""Shared fixtures: the project's configs, packed once per test session."""

from pathlib import Path

import pytest

from mcres.config import load_config
from mcres.scenario import Planner

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


@pytest.fixture(scope="session")
def uh_config():
    return load_config(CONFIGS / "uh.yaml")


@pytest.fixture(scope="session")
def campus_config():
    return load_config(CONFIGS / "campus.yaml")


@pytest.fixture(scope="session")
def uh_planner(uh_config):
    return Planner(uh_config)


@pytest.fixture(scope="session")
def campus_planner(campus_config):
    return Planner(campus_config)
