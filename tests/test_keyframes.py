"""LGP level 2: switch (keyframe) optimisation with CasADi/IPOPT on the HSR, judged by pinocchio FK and coal.

Every keyframe is checked outside the optimiser: the palm pose by pinocchio's numeric FK (the NLP used CasADi's
symbolic FK), collisions by a coal checker built here from the world, object poses from the scene's own numbers.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from rlgp_planner.keyframes import CollisionModel, KeyframeParams, SwitchOptimiser, finger_gap
from rlgp_planner.pddl_model import Switch
from rlgp_reachability_srv.errors import QueryError
from rlgp_reachability_srv.robot_model import load_robot
from rlgp_reachability_srv.scenes import generate_table_clearing
from rlgp_reachability_srv.world import world_from_dict

from robot_helpers import HSRB_CONFIG, rotation_angle

TABLE_TOP = 0.7
TRAY_XY, TRAY_WALL, TRAY_SIZE = (0.95, -0.3), 0.01, 0.27
BOX_SIZE = (0.05, 0.05, 0.1)
PALM_TO_CENTRE = 0.08       # KeyframeParams.grasp_depth
FINGER_LENGTH = 0.094       # HSR_FACTS.md: fingertips along palm +z


def table(name, xy, size=(0.6, 1.0, TABLE_TOP)):
    return {"name": name, "kind": "table", "pose": {"xyz": [xy[0], xy[1], 0.0], "rpy": [0, 0, 0]}, "size": list(size),
            "top_thickness": 0.05, "leg_size": 0.05, "colour": "grey"}


def box(name, xyz, yaw=0.0, size=BOX_SIZE):
    return {"name": name, "kind": "object", "shape": "box", "pose": {"xyz": list(xyz), "rpy": [0, 0, yaw]},
            "size": list(size), "colour": "red"}


def wall(name, xy, size):
    return {"name": name, "kind": "wall", "pose": {"xyz": [xy[0], xy[1], 0.0], "rpy": [0, 0, 0]}, "size": list(size),
            "colour": "white"}


def tray():
    return {"name": "tray", "kind": "tray", "pose": {"xyz": [TRAY_XY[0], TRAY_XY[1], TABLE_TOP], "rpy": [0, 0, 0]},
            "size": [TRAY_SIZE, TRAY_SIZE, 0.04], "wall_thickness": TRAY_WALL, "colour": "blue"}


def make_world(bodies, name="keyframe_test"):
    return world_from_dict({
        "name": name, "workspace": {"min": [-3, -3, 0], "max": [3, 3, 2.5]},
        "robot_start": {"x": 0.0, "y": 0.0, "yaw": 0.0},
        "regions": [{"name": "above", "min": [0.6, -0.5, 0.7], "max": [1.2, 0.5, 1.0]}],
        "bodies": bodies, "goal": []}, name)


@pytest.fixture(scope="module")
def robot():
    return load_robot(HSRB_CONFIG)


@pytest.fixture(scope="module")
def collision_model(robot):
    return CollisionModel(robot)


@pytest.fixture(scope="module")
def pick_world():
    return make_world([table("table", (1.0, 0.0)), box("box1", (0.85, 0.1, TABLE_TOP + BOX_SIZE[2] / 2), yaw=0.3),
                       tray()])


def optimiser(robot, collision_model, **params):
    return SwitchOptimiser(robot, KeyframeParams(**params), collision_model=collision_model)


def timed_solve(opt, world, switches, q_start, label):
    start = time.perf_counter()
    result = opt.solve(world, switches, q_start, np.random.default_rng(0))
    per_switch = [round(k.seconds, 3) for k in result.keyframes]
    print(f"{label}: {time.perf_counter() - start:.3f} s ({per_switch} per switch)")
    return result


def test_top_grasp_puts_the_box_between_the_fingers_palm_down_and_collision_free(robot, collision_model, pick_world):
    opt = optimiser(robot, collision_model, grasp_approaches=("top",))
    result = timed_solve(opt, pick_world, [Switch("grasp", "box1", None)], robot.home, "top grasp")
    assert result.success, result.reason
    keyframe = result.keyframes[0]
    q = keyframe.q
    assert keyframe.grasp == "top"
    X_WE = robot.frame_pose(q, "hand_palm_link")
    assert X_WE[:3, 2] @ np.array([0.0, 0.0, -1.0]) > 0.99
    centre = pick_world.bodies["box1"].X_WB[:3, 3]
    grasp_point = X_WE[:3, 3] + PALM_TO_CENTRE * X_WE[:3, 2]
    assert np.linalg.norm(grasp_point - centre) < 0.01
    # between the fingers: inside the open gap across palm y, short of the fingertips along palm z
    centre_E = X_WE[:3, :3].T @ (centre - X_WE[:3, 3])
    assert abs(centre_E[1]) < finger_gap(robot, robot.config.gripper_open) / 2 - BOX_SIZE[0] / 2
    assert 0.0 < centre_E[2] < FINGER_LENGTH
    # the fingers close across a face: palm y along one of the box's horizontal axes
    R_WO = pick_world.bodies["box1"].X_WB[:3, :3]
    assert max(abs(X_WE[:3, 1] @ R_WO[:, 0]), abs(X_WE[:3, 1] @ R_WO[:, 1])) > math.cos(0.1)
    assert robot.within_limits(q)
    checker = robot.collision_checker(pick_world.collision_geometries())  # the box stays in the world
    assert not checker.in_collision(q, robot.config.gripper_open), checker.colliding_pairs(q, robot.config.gripper_open)
    # X_EO is the box in the palm frame at the keyframe
    np.testing.assert_allclose(X_WE @ keyframe.X_EO, pick_world.bodies["box1"].X_WB, atol=1e-9)


def test_grasp_keeps_the_cheaper_of_top_and_side(robot, collision_model):
    world = make_world([table("table", (1.0, 0.0), size=(0.6, 1.0, 0.6)),
                        box("tall", (0.8, -0.2, 0.7), yaw=0.4, size=(0.06, 0.06, 0.2))])
    switches = [Switch("grasp", "tall", None)]
    costs = {}
    for approaches in (("top",), ("side",)):
        result = timed_solve(optimiser(robot, collision_model, grasp_approaches=approaches), world, switches,
                             robot.home, f"{approaches[0]} grasp of a tall box")
        assert result.success, result.reason
        costs[approaches[0]] = result.keyframes[0].cost
        X_WE = robot.frame_pose(result.keyframes[0].q)
        if approaches == ("side",):
            assert abs(X_WE[2, 2]) < math.sin(0.1)  # palm z horizontal
            towards = world.bodies["tall"].X_WB[:2, 3] - result.keyframes[0].q[:2]
            assert X_WE[:2, 2] @ towards > 0       # pointing away from the robot's base
    both = timed_solve(optimiser(robot, collision_model), world, switches, robot.home, "both grasps")
    assert both.success, both.reason
    cheaper = min(costs, key=costs.get)
    assert both.keyframes[0].grasp == cheaper
    assert both.keyframes[0].cost == pytest.approx(costs[cheaper], rel=1e-6)


def test_place_keeps_the_grasp_transform_and_puts_the_box_upright_on_the_tray(robot, collision_model, pick_world):
    opt = optimiser(robot, collision_model)
    result = timed_solve(opt, pick_world, [Switch("grasp", "box1", None), Switch("place", "box1", "tray")],
                         robot.home, "grasp + place")
    assert result.success, result.reason
    grasp, place = result.keyframes
    assert place.held is None and grasp.held.name == "box1"
    # kinematic consistency: the box where the hand holds it, with the grasp's X_EO
    X_WO = robot.frame_pose(place.q) @ grasp.X_EO
    floor = TABLE_TOP + TRAY_WALL
    bottom = X_WO[2, 3] - BOX_SIZE[2] / 2
    assert bottom - floor == pytest.approx(0.005, abs=1e-3)
    assert X_WO[:3, 2] @ np.array([0.0, 0.0, 1.0]) > math.cos(math.radians(2))
    inner_half = TRAY_SIZE / 2 - TRAY_WALL
    corners = [X_WO[:3, 3] + X_WO[:3, :3] @ np.array([sx * BOX_SIZE[0] / 2, sy * BOX_SIZE[1] / 2, 0.0])
               for sx in (-1, 1) for sy in (-1, 1)]
    for corner in corners:
        assert np.all(np.abs(corner[:2] - TRAY_XY) < inner_half)
    # the world after the switch holds the box where the hand released it, settled on the floor
    placed = place.world_after.bodies["box1"].X_WB
    assert np.linalg.norm(placed[:2, 3] - X_WO[:2, 3]) < 1e-3
    assert placed[2, 3] - X_WO[2, 3] == pytest.approx(-0.005, abs=1e-3)
    assert rotation_angle(placed[:3, :3], X_WO[:3, :3]) < math.radians(2)
    holding = robot.collision_checker(pick_world.collision_geometries(exclude=["box1"]),
                                      attached=grasp.held.parts)
    assert not holding.in_collision(place.q, grasp.held.gripper), holding.colliding_pairs(place.q, grasp.held.gripper)


def test_an_object_out_of_reach_is_reported_infeasible_naming_its_switch(robot, collision_model):
    world = make_world([wall("pillar", (1.0, 0.0), (0.3, 0.3, 1.95)), box("high_box", (1.0, 0.0, 2.0))])
    result = timed_solve(optimiser(robot, collision_model), world, [Switch("grasp", "high_box", None)], robot.home,
                         "unreachable grasp")
    assert not result.success
    assert result.failed_index == 0 and result.keyframes == ()
    assert "switch 0 (grasp high_box)" in result.reason and "infeasible" in result.reason


def test_a_tray_walled_in_is_infeasible_after_a_feasible_grasp(robot, collision_model):
    # the tray's table stands in a closed 1.5 m high enclosure; the box is on another table outside
    enclosure = [wall("wall_n", (3.0 - 0.05, 0.0), (0.1, 1.4, 1.5)), wall("wall_s", (1.8 + 0.05, 0.0), (0.1, 1.4, 1.5)),
                 wall("wall_e", (2.4, 0.65), (1.0, 0.1, 1.5)), wall("wall_w", (2.4, -0.65), (1.0, 0.1, 1.5))]
    walled_tray = dict(tray(), pose={"xyz": [2.4, 0.0, TABLE_TOP], "rpy": [0, 0, 0]})
    furniture = [table("table", (1.0, 0.0), size=(0.6, 0.6, TABLE_TOP)), box("box1", (0.85, 0.1, 0.75)),
                 table("inner_table", (2.4, 0.0), size=(0.6, 0.8, TABLE_TOP)), walled_tray]
    switches = [Switch("grasp", "box1", None), Switch("place", "box1", "tray")]
    opt = optimiser(robot, collision_model)
    result = timed_solve(opt, make_world(furniture + enclosure), switches, robot.home, "walled tray")
    assert not result.success
    assert result.failed_index == 1 and len(result.keyframes) == 1
    assert "switch 1 (place box1 -> tray)" in result.reason
    # the walls make it infeasible: without them the same place succeeds
    control = timed_solve(opt, make_world(furniture), switches, robot.home, "same tray, no walls")
    assert control.success, control.reason


def test_knob_grasp_and_drawer_opening_move_the_hand_with_the_drawer(robot, collision_model):
    world = generate_table_clearing(2)
    drawer = world.drawers["drawer"]
    axis = np.asarray(drawer.axis_W)
    q_start = robot.home.copy()
    q_start[:3] = world.robot_start
    result = timed_solve(optimiser(robot, collision_model), world,
                         [Switch("grasp_knob", "drawer", None), Switch("open_drawer", "drawer", None)], q_start,
                         "knob + open drawer")
    assert result.success, result.reason
    grasp, opened = result.keyframes
    X_grasp, X_open = robot.frame_pose(grasp.q), robot.frame_pose(opened.q)
    assert X_grasp[:3, 2] @ -axis > 0.99                      # palm pushes into the drawer
    knob = world.knob_position("drawer")
    assert np.linalg.norm(X_grasp[:3, 3] + PALM_TO_CENTRE * X_grasp[:3, 2] - knob) < 0.01
    # the hand moved by the opening along the drawer axis, without turning
    np.testing.assert_allclose(X_open[:3, 3] - X_grasp[:3, 3], drawer.max_opening * axis, atol=1e-3)
    assert rotation_angle(X_grasp[:3, :3], X_open[:3, :3]) < 1e-3
    assert opened.world_after.drawers["drawer"].opening == pytest.approx(drawer.max_opening)
    checker = robot.collision_checker(opened.world_after.collision_geometries())
    assert not checker.in_collision(opened.q, robot.config.gripper_open)


def test_bad_requests_raise_query_errors_that_name_the_problem(robot, collision_model, pick_world):
    opt = optimiser(robot, collision_model)
    rng = np.random.default_rng(0)
    with pytest.raises(QueryError, match="'mug' is not a movable object.*box1"):
        opt.solve(pick_world, [Switch("grasp", "mug", None)], robot.home, rng)
    with pytest.raises(QueryError, match="needs 'box1' in the hand, but the hand holds nothing"):
        opt.solve(pick_world, [Switch("place", "box1", "tray")], robot.home, rng)
    with pytest.raises(QueryError, match="q_start must be 8 finite numbers"):
        opt.solve(pick_world, [Switch("grasp", "box1", None)], np.full(8, np.nan), rng)
    with pytest.raises(QueryError, match="'floor' is no support"):
        opt.solve(pick_world, [Switch("grasp", "box1", None), Switch("place", "box1", "floor")], robot.home, rng)
    with pytest.raises(QueryError, match="grasp_depth must be a finite number > 0"):
        KeyframeParams(grasp_depth=-0.1)
