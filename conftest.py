"""Lets tests import the ament_python packages straight from the source tree."""

import sys
from pathlib import Path

_ROOT = Path(__file__).resolve().parent
for _package in (
    "ros_ws/src/rlgp_core",
    "ros_ws/src/rlgp_ros_common",
    "rlgp_reachability_srv",
    "rlgp_planner",
    "rlgp_bringup_scripts",
):
    sys.path.insert(0, str(_ROOT / _package))


def pytest_collection_modifyitems(items):
    """Tests marked `integration` start nodes over DDS, whose timing a loaded machine can upset: they alone get
    reruns (pytest-rerunfailures); every other test must pass the first time."""
    import pytest

    for item in items:
        if item.get_closest_marker("integration") is not None:
            item.add_marker(pytest.mark.flaky(reruns=2, reruns_delay=2))
