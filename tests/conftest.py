"""Fixtures many test modules share: the HSR model and its sphere collision model (both read-only once built)."""

import pytest
from robot_helpers import HSRB_CONFIG

from rlgp_core.robot_model import load_robot


@pytest.fixture(scope="module")
def robot():
    return load_robot(HSRB_CONFIG)


@pytest.fixture(scope="module")
def collision_model(robot):
    from rlgp_planner.collision_model import CollisionModel

    return CollisionModel(robot)
