"""Shared fixtures: one world per env per test session (worlds are cheap, IK warm-up is not)."""

from __future__ import annotations

import pytest

from hap_gym.config.spec import load_env_spec
from hap_gym.scene.world import World


@pytest.fixture(scope="session")
def ur5_world():
    w = World(load_env_spec("bookshelf-ur5"))
    yield w
    w.close()


@pytest.fixture(scope="session")
def sawyer_world():
    w = World(load_env_spec("bookshelf-sawyer"))
    yield w
    w.close()
