"""LGP level 2: switch (keyframe) optimisation with CasADi/IPOPT on the HSR, judged by pinocchio FK and coal.

Every keyframe is checked outside the optimiser: the palm pose by pinocchio's numeric FK (the NLP used CasADi's
symbolic FK), collisions by a coal checker built here from the world, object poses from the scene's own numbers.
"""

from __future__ import annotations

import math
import time

import coal
import numpy as np
import pinocchio as pin
import pytest
from robot_helpers import rotation_angle

from rlgp_core.errors import QueryError
from rlgp_core.scenes import generate, generate_table_clearing
from rlgp_core.world import world_from_dict
from rlgp_planner.collision_model import clearances, clearances_along
from rlgp_planner.grasp_geometry import finger_gap, pose_configuration
from rlgp_planner.pddl_model import Switch
from rlgp_planner.sphere_model import sd_point_box, sd_point_cylinder
from rlgp_planner.switch_optimiser import KeyframeParams, SwitchOptimiser
from rlgp_reachability_srv.ik import WholeBodyIk

TABLE_TOP = 0.7
TRAY_XY, TRAY_WALL, TRAY_SIZE = (0.95, -0.3), 0.01, 0.27
BOX_SIZE = (0.05, 0.05, 0.1)
PALM_TO_CENTRE = 0.08  # KeyframeParams.grasp_depth
FINGER_LENGTH = 0.094  # HSR_FACTS.md: fingertips along palm +z


def table(name, xy, size=(0.6, 1.0, TABLE_TOP)):
    return {
        "name": name,
        "kind": "table",
        "pose": {"xyz": [xy[0], xy[1], 0.0], "rpy": [0, 0, 0]},
        "size": list(size),
        "top_thickness": 0.05,
        "leg_size": 0.05,
        "colour": "grey",
    }


def box(name, xyz, yaw=0.0, size=BOX_SIZE):
    return {
        "name": name,
        "kind": "object",
        "shape": "box",
        "pose": {"xyz": list(xyz), "rpy": [0, 0, yaw]},
        "size": list(size),
        "colour": "red",
    }


def wall(name, xy, size):
    return {
        "name": name,
        "kind": "wall",
        "pose": {"xyz": [xy[0], xy[1], 0.0], "rpy": [0, 0, 0]},
        "size": list(size),
        "colour": "white",
    }


def tray(yaw=0.0):
    return {
        "name": "tray",
        "kind": "tray",
        "pose": {"xyz": [TRAY_XY[0], TRAY_XY[1], TABLE_TOP], "rpy": [0, 0, yaw]},
        "size": [TRAY_SIZE, TRAY_SIZE, 0.04],
        "wall_thickness": TRAY_WALL,
        "colour": "blue",
    }


def make_world(bodies, name="keyframe_test"):
    return world_from_dict(
        {
            "name": name,
            "workspace": {"min": [-3, -3, 0], "max": [3, 3, 2.5]},
            "robot_start": {"x": 0.0, "y": 0.0, "yaw": 0.0},
            "regions": [{"name": "above", "min": [0.6, -0.5, 0.7], "max": [1.2, 0.5, 1.0]}],
            "bodies": bodies,
            "goal": [],
        },
        name,
    )


@pytest.fixture(scope="module")
def pick_world():
    return make_world(
        [table("table", (1.0, 0.0)), box("box1", (0.85, 0.1, TABLE_TOP + BOX_SIZE[2] / 2), yaw=0.3), tray()]
    )


def optimiser(robot, collision_model, **params):
    return SwitchOptimiser(robot, KeyframeParams(**params), collision_model=collision_model)


def timed_solve(opt, world, switches, q_start, label):
    start = time.perf_counter()
    result = opt.solve(world, switches, q_start, np.random.default_rng(0))
    per_switch = [round(k.seconds, 3) for k in result.keyframes]
    print(f"{label}: {time.perf_counter() - start:.3f} s ({per_switch} per switch)")
    return result


def _signed_distance(item, point: np.ndarray) -> float:
    """The point's signed distance to a world box or cylinder, by the per-primitive functions."""
    geometry = item.geometry
    if isinstance(geometry, coal.Box):
        return float(sd_point_box(point, item.X_WG, np.asarray(geometry.halfSide, float)))
    return float(sd_point_cylinder(point, item.X_WG, float(geometry.radius), float(geometry.halfLength)))


def test_top_grasp_puts_the_box_between_the_fingers_palm_down_and_collision_free(robot, collision_model, pick_world):
    opt = optimiser(robot, collision_model, grasp_approaches=("top",))
    result = timed_solve(opt, pick_world, [Switch("grasp", "box1", None)], robot.home, "top grasp")
    assert result.success, result.reason
    keyframe = result.keyframes[0]
    q = keyframe.q
    assert keyframe.grasp == "top"
    X_WE = robot.frame_pose(q, "hand_palm_link")
    assert X_WE[:3, 2] @ np.array([0.0, 0.0, -1.0]) > math.cos(KeyframeParams().approach_tolerance) - 1e-6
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


def test_a_box_too_deep_on_the_table_for_a_top_grasp_is_grasped_from_the_side(robot, collision_model):
    # 0.42 m in from the near edge of a 1.2 m deep, 2 m wide table: beyond the palm-down reach from every side,
    # within the reach of a horizontal hand from the near side
    world = make_world(
        [
            table("deep", (1.3, 0.0), size=(1.2, 2.0, TABLE_TOP)),
            box("far", (1.12, 0.0, TABLE_TOP + BOX_SIZE[2] / 2), yaw=0.2),
        ]
    )
    switches = [Switch("grasp", "far", None)]
    top_only = timed_solve(
        optimiser(robot, collision_model, grasp_approaches=("top",)),
        world,
        switches,
        robot.home,
        "top grasp of a deep box",
    )
    assert not top_only.success and "top grasp" in top_only.reason
    result = timed_solve(optimiser(robot, collision_model), world, switches, robot.home, "top, then side")
    assert result.success, result.reason
    keyframe = result.keyframes[0]
    assert keyframe.grasp == "side"
    params = KeyframeParams()
    X_WE = robot.frame_pose(keyframe.q)
    assert abs(X_WE[2, 2]) <= math.sin(params.approach_tolerance) + 1e-6  # palm z horizontal
    centre = world.bodies["far"].X_WB[:3, 3]
    assert X_WE[:2, 2] @ (centre[:2] - keyframe.q[:2]) > 0  # pointing away from the base
    # the fingers hold the box's upper part, so the wrist stays above the table top
    grasp_point = X_WE[:3, 3] + PALM_TO_CENTRE * X_WE[:3, 2]
    expected = centre + np.array([0.0, 0.0, BOX_SIZE[2] / 2 - params.side_grasp_from_top])
    assert np.linalg.norm(grasp_point - expected) < 0.01
    checker = robot.collision_checker(world.collision_geometries())
    assert not checker.in_collision(keyframe.q, robot.config.gripper_open)


def test_place_keeps_the_grasp_transform_and_puts_the_box_upright_on_the_tray(robot, collision_model, pick_world):
    opt = optimiser(robot, collision_model)
    result = timed_solve(
        opt, pick_world, [Switch("grasp", "box1", None), Switch("place", "box1", "tray")], robot.home, "grasp + place"
    )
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
    corners = [
        X_WO[:3, 3] + X_WO[:3, :3] @ np.array([sx * BOX_SIZE[0] / 2, sy * BOX_SIZE[1] / 2, 0.0])
        for sx in (-1, 1)
        for sy in (-1, 1)
    ]
    for corner in corners:
        assert np.all(np.abs(corner[:2] - TRAY_XY) < inner_half)
    # the world after the switch holds the box where the hand released it, settled on the floor
    placed = place.world_after.bodies["box1"].X_WB
    assert np.linalg.norm(placed[:2, 3] - X_WO[:2, 3]) < 1e-3
    assert placed[2, 3] - X_WO[2, 3] == pytest.approx(-0.005, abs=1e-3)
    assert rotation_angle(placed[:3, :3], X_WO[:3, :3]) < math.radians(2)
    holding = robot.collision_checker(pick_world.collision_geometries(exclude=["box1"]), attached=grasp.held.parts)
    assert not holding.in_collision(place.q, grasp.held.gripper), holding.colliding_pairs(place.q, grasp.held.gripper)


def test_an_object_out_of_reach_is_reported_infeasible_naming_its_switch(robot, collision_model):
    world = make_world([wall("pillar", (1.0, 0.0), (0.3, 0.3, 1.95)), box("high_box", (1.0, 0.0, 2.0))])
    result = timed_solve(
        optimiser(robot, collision_model), world, [Switch("grasp", "high_box", None)], robot.home, "unreachable grasp"
    )
    assert not result.success
    assert result.failed_index == 0 and result.keyframes == ()
    assert "switch 0 (grasp high_box)" in result.reason and "infeasible" in result.reason


def test_a_tray_walled_in_is_infeasible_after_a_feasible_grasp(robot, collision_model):
    # the tray's table stands in a closed 1.5 m high enclosure; the box is on another table outside
    enclosure = [
        wall("wall_n", (3.0 - 0.05, 0.0), (0.1, 1.4, 1.5)),
        wall("wall_s", (1.8 + 0.05, 0.0), (0.1, 1.4, 1.5)),
        wall("wall_e", (2.4, 0.65), (1.0, 0.1, 1.5)),
        wall("wall_w", (2.4, -0.65), (1.0, 0.1, 1.5)),
    ]
    walled_tray = dict(tray(), pose={"xyz": [2.4, 0.0, TABLE_TOP], "rpy": [0, 0, 0]})
    furniture = [
        table("table", (1.0, 0.0), size=(0.6, 0.6, TABLE_TOP)),
        box("box1", (0.85, 0.1, 0.75)),
        table("inner_table", (2.4, 0.0), size=(0.6, 0.8, TABLE_TOP)),
        walled_tray,
    ]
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
    result = timed_solve(
        optimiser(robot, collision_model),
        world,
        [Switch("grasp_knob", "drawer", None), Switch("open_drawer", "drawer", None)],
        q_start,
        "knob + open drawer",
    )
    assert result.success, result.reason
    grasp, opened = result.keyframes
    X_grasp, X_open = robot.frame_pose(grasp.q), robot.frame_pose(opened.q)
    assert X_grasp[:3, 2] @ -axis > 0.99  # palm pushes into the drawer
    knob = world.knob_position("drawer")
    # the knob on the palm axis, its outer centimetre and more between the fingers, the fingertips short of the
    # drawer front
    knob_E = X_grasp[:3, :3].T @ (knob - X_grasp[:3, 3])
    knob_length = drawer.primitives[-1].size[1]
    assert np.linalg.norm(knob_E[:2]) < 0.005 and 0.0 < knob_E[2] - knob_length / 2 < FINGER_LENGTH - 0.01
    front = knob - axis * knob_length / 2
    fingertips = X_grasp[:3, 3] + FINGER_LENGTH * X_grasp[:3, 2]
    assert (fingertips - front) @ axis >= KeyframeParams().knob_standoff - 1e-3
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


def test_the_base_keeps_its_exact_distance_to_a_table_and_its_shoulder_passes_above_the_top(robot, collision_model):
    """The planar model of the base is its cylinder itself: the NLP's clearance to the closed table base is the true
    distance (a sphere cover would understate it by its overshoot), and the shoulder over the table top counts its
    height above it."""
    world = make_world([table("table", (1.0, 0.0))])
    spheres = collision_model.sphere_set(robot.config.gripper_open, None)
    obstacles = collision_model.obstacles_near(world, np.zeros((1, 2)), 3.0)
    names = [o.name for o in obstacles]
    base_cylinder = next(
        o.geometry
        for o in robot.geometry_model.geometryObjects
        if o.name.startswith("base_link") and type(o.geometry).__name__ == "Cylinder"
    )
    table_front = 1.0 - 0.3 + 0.05  # the closed base is inset by leg_size under the top
    q = robot.home.copy()
    q[:3] = (table_front - float(base_cylinder.radius) - 0.03, 0.0, 0.4)
    matrix = clearances(spheres, obstacles, q)
    disc = int(np.argmax(spheres.is_planar))  # the first planar disc is the base cylinder's
    assert matrix[names.index("table/base"), disc] == pytest.approx(0.03, abs=1e-6)
    # the shoulder (arm_lift_link) over the table top at a height taken from pinocchio's geometry placement
    q[:3] = (table_front - 0.25, 0.0, 0.0)
    q[3] = 0.69
    data = pin.GeometryData(robot.geometry_model)
    pin.updateGeometryPlacements(robot.model, robot.new_data(), robot.geometry_model, data, robot.full_configuration(q))
    index = next(k for k, o in enumerate(robot.geometry_model.geometryObjects) if o.name.startswith("arm_lift_link"))
    shoulder = robot.geometry_model.geometryObjects[index].geometry
    bottom = data.oMg[index].translation[2] - float(shoulder.halfSide[2])
    matrix = clearances(spheres, obstacles, q)
    shoulder_discs = [i for i, d in enumerate(collision_model.planar) if d.link == "arm_lift_link"]
    offset = len(collision_model.spheres.spheres)
    gaps = matrix[names.index("table/top"), [offset + i for i in shoulder_discs]]
    assert np.all(gaps > 0)
    assert np.max(gaps) == pytest.approx(bottom - TABLE_TOP, abs=1e-6)


def test_pose_configuration_reaches_a_pose_the_arm_lift_alone_cannot(robot):
    # a top grasp near the top of the lift range: 0.036 m of lift are left for a 0.1 m retreat upwards
    q = np.array([0.569, -0.744, 0.234, 0.654, -1.775, -0.116, -1.315, 0.081])
    target = robot.frame_pose(q)
    target[:3, 3] += (0.0, 0.0, 0.1)
    reached = pose_configuration(robot, q, target)
    assert np.linalg.norm(robot.frame_pose(reached)[:3, 3] - target[:3, 3]) < 1e-4
    assert rotation_angle(robot.frame_pose(reached)[:3, :3], target[:3, :3]) < 1e-4
    assert robot.within_limits(reached)


def test_three_boxes_go_onto_one_tray_side_by_side_with_room_for_the_open_fingers(robot, collision_model):
    world = make_world(
        [
            table("table", (1.0, 0.0), size=(0.6, 1.2, TABLE_TOP)),
            box("box1", (0.8, -0.25, 0.75), yaw=0.2),
            box("box2", (0.8, 0.0, 0.75), yaw=-0.3),
            box("box3", (0.8, 0.25, 0.75), yaw=0.5),
            dict(tray(), pose={"xyz": [1.1, 0.0, TABLE_TOP], "rpy": [0, 0, 0]}),
        ]
    )
    switches = [
        Switch(kind, name, target)
        for name in ("box1", "box2", "box3")
        for kind, target in (("grasp", None), ("place", "tray"))
    ]
    result = timed_solve(optimiser(robot, collision_model), world, switches, robot.home, "three boxes onto a tray")
    assert result.success, result.reason
    final = result.keyframes[-1].world_after
    inner_half = TRAY_SIZE / 2 - TRAY_WALL
    centres = []
    for name in ("box1", "box2", "box3"):
        X_WO = final.bodies[name].X_WB
        corners = [
            X_WO[:3, 3] + X_WO[:3, :3] @ np.array([sx * BOX_SIZE[0] / 2, sy * BOX_SIZE[1] / 2, 0.0])
            for sx in (-1, 1)
            for sy in (-1, 1)
        ]
        assert all(np.all(np.abs(c[:2] - (1.1, 0.0)) < inner_half) for c in corners)
        centres.append(X_WO[:2, 3])
    nearest = min(np.linalg.norm(a - b) for k, a in enumerate(centres) for b in centres[k + 1 :])
    assert nearest > BOX_SIZE[0] * math.sqrt(2)  # footprints apart whichever way the boxes turned
    # every release leaves the open hand free of the tray and the boxes placed before
    for keyframe in result.keyframes[1::2]:
        checker = robot.collision_checker(keyframe.world_after.collision_geometries())
        assert not checker.in_collision(keyframe.q, robot.config.gripper_open), checker.colliding_pairs(
            keyframe.q, robot.config.gripper_open
        )


def test_a_shared_cache_returns_the_same_keyframes_and_failures_at_once(
    robot, collision_model, pick_world, monkeypatch
):
    opt = optimiser(robot, collision_model)
    built = []  # switch problems set up (IK seeds, then NLPs): none for an answer from the cache
    make_problems = opt._problems
    monkeypatch.setattr(opt, "_problems", lambda *args: built.append(args[1]) or make_problems(*args))
    cache: dict = {}
    switches = [Switch("grasp", "box1", None), Switch("place", "box1", "tray")]
    first = opt.solve(pick_world, switches, robot.home, np.random.default_rng(0), cache=cache)
    assert first.success, first.reason
    assert len(built) == 2
    again = opt.solve(pick_world, switches, robot.home, np.random.default_rng(1), cache=cache)
    assert len(built) == 2
    assert all(a is b for a, b in zip(first.keyframes, again.keyframes))
    # a switch that cannot be done fails the same way without being solved again
    unreachable = make_world([wall("pillar", (1.0, 0.0), (0.3, 0.3, 1.95)), box("high_box", (1.0, 0.0, 2.0))])
    failed = opt.solve(
        unreachable, [Switch("grasp", "high_box", None)], robot.home, np.random.default_rng(0), cache=cache
    )
    assert len(built) == 3
    repeated = opt.solve(
        unreachable, [Switch("grasp", "high_box", None)], robot.home, np.random.default_rng(0), cache=cache
    )
    assert len(built) == 3
    assert not repeated.success and repeated.reason == failed.reason and repeated.failed_index == 0


def test_clearances_along_a_path_equal_each_pair_evaluated_alone_and_coal_distances(robot, collision_model, pick_world):
    """The batched evaluation (one mapped centres call, one call per obstacle over every configuration) against an
    evaluation per configuration, obstacle and sphere, and, for spheres clear of a box or cylinder, against coal's
    distance between that sphere and the world geometry."""
    spheres = collision_model.sphere_set(robot.config.gripper_open, None)
    obstacles = collision_model.obstacles_near(pick_world, np.zeros((1, 2)), 3.0)
    geometries = {item.name: item for item in pick_world.collision_geometries()}
    rng = np.random.default_rng(4)
    qs = np.array(
        [
            robot.home + np.r_[rng.uniform([0.0, -0.4, -0.5], [0.5, 0.4, 0.5]), rng.uniform(-0.3, 0.3, robot.nq - 3)]
            for _ in range(6)
        ]
    )
    qs[:, 3] = np.clip(qs[:, 3], 0.0, 0.69)
    batched = clearances_along(spheres, obstacles, qs)
    assert batched.shape == (len(qs), len(obstacles), len(spheres.radii))
    compared_with_coal = 0
    for k, q in enumerate(qs):
        np.testing.assert_allclose(batched[k], clearances(spheres, obstacles, q), atol=1e-12)
        centres = np.asarray(spheres.centres(q))
        for j, obstacle in enumerate(obstacles):
            item = geometries[obstacle.name]
            for i, radius in enumerate(spheres.radii):
                if spheres.is_planar[i]:
                    continue
                alone = _signed_distance(item, centres[:, i]) - radius
                assert batched[k, j, i] == pytest.approx(alone, abs=1e-12)
                if alone > 1e-3:
                    request, result = coal.DistanceRequest(), coal.DistanceResult()
                    distance = coal.distance(
                        coal.Sphere(float(radius)),
                        coal.Transform3s(np.eye(3), centres[:, i]),
                        item.geometry,
                        coal.Transform3s(item.X_WG[:3, :3], item.X_WG[:3, 3]),
                        request,
                        result,
                    )
                    assert batched[k, j, i] == pytest.approx(distance, abs=1e-6)
                    compared_with_coal += 1
    assert compared_with_coal > 100


# ----- a box beside its neighbours (generated 6-object sorting, seed 0) ------------------------------------------

AFTER_A_PLACEMENT = (1.3, -1.6, -2.1)  # the base where a placement on the trays' table left it


def crowded_sorting_world(*moved: str):
    """Sorting with 6 boxes, seed 0: box_green3 stands 0.35 m in from table1's +y edge, with box_red5 and box_red4
    between it and that edge; `moved` boxes stand on the trays' table instead (picked earlier in a plan)."""
    world = generate("sorting", 0, n_colours=3, n_objects=6)
    for k, name in enumerate(moved):
        X = world.bodies[name].X_WB.copy()
        X[:2, 3] = (0.9 + 0.2 * k, -2.06)
        world = world.with_object_pose(name, X)
    return world


def test_position_ik_that_pulls_the_base_under_the_table_stops_it_at_the_edge(robot):
    """The target 8 cm above box_green3 is a stretch from the table's edge: the plain descent ends with the base in
    the table from every start; kept out of the furniture, the base stops at the edge and the arm reaches it."""
    world = crowded_sorting_world("box_red4")
    ik = WholeBodyIk(robot, robot.collision_checker(world.collision_geometries()), world.point_in_obstacle)
    target = world.bodies["box_green3"].X_WB[:3, 3] + np.array([0.0, 0.0, 0.08])
    hint = robot.home.copy()
    hint[:3] = AFTER_A_PLACEMENT
    plain, kept_free = [], []
    for start in ik.seeds(target, np.random.default_rng(0), hint):
        for results, keep in ((plain, False), (kept_free, True)):
            q, error = ik.descend(start, target, keep_base_free=keep)
            results.append(error <= ik.params.position_tolerance and not ik.checker.in_collision(q))
            if keep and results[-1]:
                assert np.linalg.norm(robot.ee_position(q) - target) <= ik.params.position_tolerance
                assert ik.base_free(q)
    assert not any(plain) and any(kept_free)


def sorting_switches(world, order: list[str], last: str) -> list[Switch]:
    """Each box of `order` from table1 onto the tray of its colour, then the grasp of `last`."""
    switches = []
    for name in order:
        tray = "tray_" + name.split("_")[1].rstrip("0123456789")
        switches += [Switch("grasp", name, None), Switch("place", name, tray)]
    return switches + [Switch("grasp", last, None)]


def test_a_grasp_whose_approach_runs_into_the_next_box_is_infeasible_at_level_2(robot, collision_model):
    """Level 3 enters a grasp along its approach line. With box_red5 still beside box_green3 the side grasp's line
    runs into it: that keyframe used to pass level 2, and the plan failed in level 3 after all its other phases were
    solved (generated 6-object sorting, seed 0, the planner's first candidate). Moved first, as in the plan the
    planner then found, box_red5 leaves the line free."""
    world = crowded_sorting_world()
    opt = optimiser(robot, collision_model)
    q_start = robot.home.copy()
    q_start[:3] = world.robot_start
    blocked = opt.solve(
        world,
        sorting_switches(world, ["box_red2", "box_red6", "box_blue1", "box_red4"], "box_green3"),
        q_start,
        np.random.default_rng(0),
    )
    assert not blocked.success and blocked.failed_index == 8
    # box_red5 is named either as what the line runs into or as what its point 0.1 m back lies in (the IK seeds
    # for the NLP try that point too), depending on where the earlier keyframes left the robot
    side = blocked.reason.split("side grasp: ", 1)[1]
    assert "box_red5" in side
    assert "the approach line is blocked" in side or "is inside obstacle 'box_red5'" in side
    # the same boxes moved away first (where they stand on the trays' table does not matter here; where a
    # sequence of placements leaves them moves the robot's starts for this grasp), the robot after a placement
    world_then = crowded_sorting_world("box_red4", "box_red2", "box_blue1", "box_red5")
    q_after = robot.home.copy()
    q_after[:3] = AFTER_A_PLACEMENT
    free = opt.solve(world_then, [Switch("grasp", "box_green3", None)], q_after, np.random.default_rng(0))
    assert free.success, free.reason
    still_there = crowded_sorting_world("box_red4", "box_red2", "box_blue1")  # box_red5 beside box_green3
    assert not opt.solve(still_there, [Switch("grasp", "box_green3", None)], q_after, np.random.default_rng(0)).success
    keyframe = free.keyframes[-1]
    # independent check (coal, open fingers): 0.1 m back along the approach the robot touches nothing
    q_pre = pose_configuration(robot, keyframe.q, _shifted(robot.frame_pose(keyframe.q), -0.1 * keyframe.approach_W))
    assert np.linalg.norm(robot.ee_position(q_pre) - robot.ee_position(keyframe.q) + 0.1 * keyframe.approach_W) < 1e-3
    distance, pair = robot.collision_checker(world_then.collision_geometries()).min_distance(
        q_pre, robot.config.gripper_open
    )
    assert distance > 0.0, pair


def _shifted(X: np.ndarray, delta: np.ndarray) -> np.ndarray:
    shifted = X.copy()
    shifted[:3, 3] += delta
    return shifted


def test_ik_starts_are_computed_only_when_the_given_starts_fail(robot, collision_model, pick_world, monkeypatch):
    """The IK starts cost about as much as an NLP, and most keyframes come from the first start: with the graph's
    configuration near the target as a seed, no IK runs; without one, IK provides the starts."""
    opt = optimiser(robot, collision_model, grasp_approaches=("top",))
    calls = []
    ik_starts = opt._ik_starts
    monkeypatch.setattr(opt, "_ik_starts", lambda *args: calls.append(args) or ik_starts(*args))
    grasp = [Switch("grasp", "box1", None)]
    unseeded = opt.solve(pick_world, grasp, robot.home, np.random.default_rng(0))
    assert unseeded.success, unseeded.reason
    assert len(calls) == 1, "without a seed the starts come from IK"
    seed = unseeded.keyframes[0].q
    seeded = opt.solve(pick_world, grasp, robot.home, np.random.default_rng(0), seeds=[seed])
    assert seeded.success, seeded.reason
    assert len(calls) == 1, "a seed that IPOPT solves from needs no IK"
    q = seeded.keyframes[0].q
    assert robot.distance(q, seed) < 0.05  # the seed is the objective's reference (the posture term pulls a little)
    checker = robot.collision_checker(pick_world.collision_geometries())
    assert not checker.in_collision(q, robot.config.gripper_open)


def test_a_later_object_goes_beside_one_on_the_tray_along_a_tray_axis_not_diagonally():
    """With one box near the tray centre, the next release spot is `spacing` beside it along a tray axis, so a
    third box still finds a spot with room for the open fingers (6-object sorting seed 4 replanned 4 times when the
    second box went in diagonally); an empty tray still gets its first object at the centre."""
    from rlgp_planner.collision_model import Held
    from rlgp_planner.grasp_geometry import release_poses, support_region

    tray_top = make_world([table("table", (1.0, 0.0)), tray()]).surface_height("tray")
    first = (TRAY_XY[0] + 0.02, TRAY_XY[1] + 0.01, tray_top + BOX_SIZE[2] / 2)  # off centre, as level 2 leaves it
    X_EO = np.eye(4)
    X_EO[2, 3] = PALM_TO_CENTRE
    footprint = np.array([[sx * BOX_SIZE[0] / 2, sy * BOX_SIZE[1] / 2, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    held = Held("box2", "object", "top", X_EO, 0.3, (), ("box2",), half_height=BOX_SIZE[2] / 2, footprint_O=footprint)
    carried = np.eye(4)
    carried[:3, :3] = pin.rpy.rpyToMatrix(0.0, 0.0, 1.1)  # turned neither like the tray nor like the first box
    spacing, reach = 0.08, 0.077
    for bodies, expect_first in (([], True), ([box("box1", first, yaw=0.4)], False)):
        world = make_world([table("table", (1.0, 0.0)), tray(), *bodies])
        X_WS, half = support_region(world, "tray")
        half_inner = half - 0.005 - held.footprint_radius
        best = release_poses(world, held, X_WS, half, half_inner, carried, BOX_SIZE[2] / 2, reach, spacing)[0]
        spot = (np.linalg.inv(X_WS) @ best @ X_EO)[:2, 3]
        if expect_first:
            assert np.linalg.norm(spot) < 1e-9
            continue
        offset = spot - (np.linalg.inv(X_WS) @ np.array([*first, 1.0]))[:2]
        assert np.linalg.norm(offset) >= spacing
        # on the row or column through the first box, to within half a step of the spot grid (9 spots over
        # +-0.105 m: 0.026 m); the centre-first rule put it diagonally, 0.052 m off both
        assert min(abs(offset[0]), abs(offset[1])) <= 0.014, offset


def test_a_box_is_set_down_square_to_the_tray_whatever_its_carried_yaw():
    """Every release pose puts the box's edges along the tray's axes, turned from how it is carried by the least
    turn that squares it (at most 45 degrees) plus quarter turns; the best turns least. Before, the box kept its
    carried yaw (a box at 45 degrees takes 1.4x the room): PR2 3-object seed 0 replanned twice on its third box."""
    from rlgp_planner.collision_model import Held
    from rlgp_planner.grasp_geometry import release_poses, support_region

    X_EO = np.eye(4)
    X_EO[2, 3] = PALM_TO_CENTRE
    footprint = np.array([[sx * BOX_SIZE[0] / 2, sy * BOX_SIZE[1] / 2, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    held = Held("box2", "object", "top", X_EO, 0.3, (), ("box2",), half_height=BOX_SIZE[2] / 2, footprint_O=footprint)
    world = make_world([table("table", (1.0, 0.0)), tray(yaw=0.3)])
    X_WS, half = support_region(world, "tray")
    half_inner = half - 0.005 - held.footprint_radius
    for carried_yaw in (0.0, 0.2, 0.3 + math.pi / 4 - 0.01, 1.1, -2.9):
        carried = np.eye(4)
        carried[:3, :3] = pin.rpy.rpyToMatrix(0.0, 0.0, carried_yaw)
        poses = release_poses(world, held, X_WS, half, half_inner, carried, BOX_SIZE[2] / 2, 0.077, 0.08)
        turns = []
        for X_WE in poses:
            R_SO = X_WS[:3, :3].T @ (X_WE @ X_EO)[:3, :3]
            yaw_S = math.atan2(R_SO[1, 0], R_SO[0, 0])
            assert abs(math.remainder(yaw_S, math.pi / 2)) < 1e-9, (carried_yaw, yaw_S)
            R_turn = (X_WE @ X_EO)[:3, :3] @ carried[:3, :3].T
            turns.append(abs(math.atan2(R_turn[1, 0], R_turn[0, 0])))
        assert turns[0] == pytest.approx(min(turns)) and turns[0] <= math.pi / 4 + 1e-9
