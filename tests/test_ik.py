"""Whole-body IK (paper Eq. 2) on a table world; every solution is re-checked in pybullet, independently of coal."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pytest
from robot_helpers import (
    CONTACT_TOLERANCE,
    HSR_POSITION_LIMITS,
    HSRB_CONFIG,
    PybulletRobot,
    box,
    checked_link_pairs,
    load_in_pybullet,
    point_in_boxes,
    pose,
)

from rlgp_core.errors import ConfigError
from rlgp_core.robot_model import RobotModel, load_robot
from rlgp_reachability_srv.ik import IkParams, IkResult, WholeBodyIk

TABLE_TOP = 0.7
TABLE = box("table", (0.6, 1.2, TABLE_TOP), pose((1.0, 0.0, TABLE_TOP / 2)))  # near edge at x = 0.7
EDGE_TARGETS = 100


@dataclass
class TableScene:
    robot: RobotModel
    ik: WholeBodyIk
    bullet: PybulletRobot
    table_body: int


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    robot = load_robot(HSRB_CONFIG)
    ik = WholeBodyIk(robot, robot.collision_checker([TABLE]), point_in_boxes([TABLE]))
    bullet = load_in_pybullet(robot, tmp_path_factory.mktemp("ik_bullet"))
    table_body = bullet.add_obstacle(TABLE)
    yield TableScene(robot, ik, bullet, table_body)
    bullet.close()


@dataclass
class EdgeRun:
    targets: np.ndarray
    results: list[IkResult]
    seconds: list[float]


@pytest.fixture(scope="module")
def edge_run(scene) -> EdgeRun:
    """Targets within 25 cm either side of the table's near edge, 10 to 35 cm above the top: all reachable."""
    rng = np.random.default_rng(2024)
    targets = rng.uniform([0.45, -0.5, TABLE_TOP + 0.10], [0.95, 0.5, TABLE_TOP + 0.35], (EDGE_TARGETS, 3))
    results, seconds = [], []
    for k, target in enumerate(targets):
        start = time.perf_counter()
        results.append(scene.ik.solve(target, np.random.default_rng(k)))
        seconds.append(time.perf_counter() - start)
    return EdgeRun(targets, results, seconds)


def test_success_rate_on_reachable_points_near_the_table_edge(edge_run):
    successes = sum(result.ok for result in edge_run.results)
    print(
        f"IK near the table edge: {successes}/{EDGE_TARGETS} solved, median solve "
        f"{np.median(edge_run.seconds) * 1e3:.1f} ms, slowest {max(edge_run.seconds) * 1e3:.1f} ms"
    )
    failures = [result.reason for result in edge_run.results if not result.ok]
    assert successes >= 0.95 * EDGE_TARGETS, failures


def test_solutions_reach_the_target_within_limits_and_free_in_pybullet(scene, edge_run):
    robot, bullet = scene.robot, scene.bullet
    tolerance = scene.ik.params.position_tolerance
    self_pairs = checked_link_pairs(robot)
    lower = np.array([-10.0, -10.0, -math.pi] + [lo for lo, _ in HSR_POSITION_LIMITS.values()])
    upper = np.array([10.0, 10.0, math.pi] + [hi for _, hi in HSR_POSITION_LIMITS.values()])
    solved = [(target, result) for target, result in zip(edge_run.targets, edge_run.results) if result.ok]
    assert solved
    for target, result in solved:
        assert result.reason == ""
        assert np.all(result.q >= lower - 1e-9) and np.all(result.q <= upper + 1e-9), result.q
        bullet.set_joints(robot.full_joint_values(result.q))
        palm = bullet.link_pose("hand_palm_link")[:3, 3]
        assert np.linalg.norm(palm - target) <= tolerance
        np.testing.assert_allclose(result.x, palm, atol=1e-6)
        assert bullet.world_distance([scene.table_body], max_distance=0.05) >= -CONTACT_TOLERANCE
        assert bullet.self_penetrations(self_pairs, depth=CONTACT_TOLERANCE) == []
        # Eq. 2's objective at the solution: squared reach error plus the posture term of the node cost
        posture = result.q[3:] - robot.home[3:]
        expected_cost = float(np.sum((palm - target) ** 2) + scene.ik.params.posture_weight * posture @ posture)
        assert result.cost == pytest.approx(expected_cost, abs=1e-8)


def test_target_inside_the_table_is_rejected_at_once_naming_the_table(scene):
    target = np.array([1.0, 0.1, 0.5])
    fastest = math.inf
    for _ in range(3):  # best of three: the bound is about the work done, not the scheduler
        start = time.perf_counter()
        result = scene.ik.solve(target, np.random.default_rng(0))
        fastest = min(fastest, time.perf_counter() - start)
    assert not result.ok and result.q is None and result.x is None and result.cost == math.inf
    assert "inside obstacle 'table'" in result.reason
    # a search that tried its restarts before giving up takes about 20 ms here
    assert fastest < 2e-3


def test_the_obstacle_precondition_decides_before_any_optimisation(scene):
    # a free, reachable point that the precondition calls occupied: the IK must reject it, not solve it
    robot, target = scene.robot, np.array([0.6, 0.0, 0.9])
    assert scene.ik.solve(target, np.random.default_rng(0)).ok
    claims_occupied = WholeBodyIk(robot, robot.collision_checker([TABLE]), lambda point: "phantom")
    result = claims_occupied.solve(target, np.random.default_rng(0))
    assert not result.ok and "inside obstacle 'phantom'" in result.reason


def test_target_three_metres_up_is_out_of_reach(scene):
    result = scene.ik.solve(np.array([0.3, 0.0, 3.0]), np.random.default_rng(0))
    assert not result.ok and result.cost == math.inf
    assert "out of reach" in result.reason


@pytest.mark.parametrize("target", [[np.nan, 0.0, 1.0], [0.5, np.inf, 0.8], [0.5, 0.0]])
def test_non_finite_or_malformed_target_is_rejected(scene, target):
    result = scene.ik.solve(np.array(target), np.random.default_rng(0))
    assert not result.ok
    assert "not a finite 3-D point" in result.reason


def test_same_seed_gives_the_same_solution(scene):
    target = np.array([0.8, 0.2, 0.9])
    first = scene.ik.solve(target, np.random.default_rng(42))
    second = scene.ik.solve(target, np.random.default_rng(42))
    assert first.ok and second.ok
    np.testing.assert_array_equal(first.q, second.q)
    assert first.cost == second.cost


@pytest.mark.parametrize(
    "field, value",
    [
        ("position_tolerance", 0.0),
        ("damping", -1e-4),
        ("restarts", 0),
        ("max_iterations", 0),
        ("posture_weight", -0.1),
        ("step_limit", 0.0),
    ],
)
def test_invalid_ik_parameters_raise_config_error_naming_the_parameter(scene, field, value):
    robot = scene.robot
    with pytest.raises(ConfigError, match=field):
        WholeBodyIk(robot, robot.collision_checker([TABLE]), point_in_boxes([TABLE]), IkParams(**{field: value}))
