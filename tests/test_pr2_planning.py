"""The PR2 at levels 2 and 3: one box from a table onto a tray on another table (pick_and_place.yaml with box3
only), its mesh links covered by fitted spheres and its hand frame and grasp depth from its config; and the generated
3-object PR2 pick-and-place scenes of the benchmark."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from robot_helpers import PR2_CONFIG, REPO

from rlgp_bringup_scripts.plan_check import check_plan
from rlgp_bringup_scripts.sim_execute import execute_in_sim
from rlgp_core.scenes import generate
from rlgp_core.world import save_world
from rlgp_planner.grasp_geometry import displaced_configuration, finger_gap, palm_face
from rlgp_planner.lgp import LgpPlanner, PlannerParams, problem_for_world
from rlgp_planner.pddl_model import Switch, load_domain
from rlgp_planner.switch_optimiser import KeyframeParams
from rlgp_reachability_srv.reachability_graph import GraphParams
from rlgp_reachability_srv.reachability_service import ReachabilityService, ServiceSettings

CONFIG = REPO / "ros_ws/src/rlgp_description/config"


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    directory = tmp_path_factory.mktemp("pr2_planning")
    world = yaml.safe_load((CONFIG / "worlds/pick_and_place.yaml").read_text())
    world["name"] = "pr2_one_box"
    world["bodies"] = [b for b in world["bodies"] if b["name"] not in ("box1", "box2")]
    world["goal"] = [["on", "box3", "tray"]]
    (directory / "world.yaml").write_text(yaml.safe_dump(world))
    service = ReachabilityService(
        ServiceSettings(PR2_CONFIG, None, directory / "graphs", GraphParams()), log=lambda text: None
    )
    service.load_world(directory / "world.yaml")
    planner = LgpPlanner(
        service.robot, load_domain(CONFIG / "tasks/domain.pddl"), PlannerParams(time_budget=300.0), service
    )
    return service, planner


def test_pr2_top_grasp_and_place_keyframes_put_the_fingertips_around_the_box(setup):
    service, planner = setup
    robot, world = service.robot, service.world
    q_start = planner.start_configuration(world)
    result = planner.switches.solve(
        world, [Switch("grasp", "box3", None), Switch("place", "box3", "tray")], q_start, np.random.default_rng(0)
    )
    assert result.success, result.reason
    grasp, place = result.keyframes
    X_WE = robot.frame_pose(grasp.q)  # the hand frame: z along the approach
    centre = world.bodies["box3"].X_WB[:3, 3]
    # a top grasp: before the palm face was known, coal found the palm on the box at every top keyframe and the
    # planner fell back to a side grasp
    assert grasp.grasp == "top"
    assert X_WE[:3, 2] @ np.array([0.0, 0.0, -1.0]) > math.cos(KeyframeParams().approach_tolerance) - 1e-6
    # the box centre between the fingertips: grasp.depth (0.18 m, the PR2's tool frame) along z, the palm face
    # (0.125 m) and palm_clearance above the box top, inside the gap
    centre_E = X_WE[:3, :3].T @ (centre - X_WE[:3, 3])
    assert centre_E[2] == pytest.approx(robot.config.grasp_depth, abs=0.01)
    assert centre_E[2] - 0.05 >= palm_face(robot) + KeyframeParams().palm_clearance - 1e-3
    assert abs(centre_E[1]) < finger_gap(robot, robot.config.gripper_open) / 2 - 0.025
    tool = robot.frame_pose(grasp.q, "r_gripper_tool_frame")[:3, 3]
    assert np.linalg.norm(tool - centre) < 0.015
    # placed on the tray, upright
    tray = world.bodies["tray"].X_WB[:3, 3]
    X_WO = robot.frame_pose(place.q) @ place.X_EO if place.X_EO is not None else robot.frame_pose(place.q) @ grasp.X_EO
    assert np.linalg.norm(X_WO[:2, 3] - tray[:2]) < 0.135
    # level 3 enters each keyframe along its approach: the palm can back off 0.1 m from it (at the place keyframe it
    # could not, with the torso and shoulder lift at their limits, before level 2 solved the pre-pose)
    back = {"grasp": X_WE[:3, 2], "place": np.array([0.0, 0.0, -1.0])}
    for keyframe in result.keyframes:
        assert robot.within_limits(keyframe.q)
        offset = -KeyframeParams().pre_distance * back[keyframe.switch.kind]
        q_pre = displaced_configuration(robot, keyframe.q, offset)
        reached = robot.ee_position(q_pre) - robot.ee_position(keyframe.q)
        assert np.linalg.norm(reached - offset) < KeyframeParams().approach_slack, keyframe.switch.kind


def test_pr2_pick_and_place_plans_and_verifies_in_process(setup):
    service, planner = setup
    world = service.world
    plan = planner.plan(world)
    print(f"PR2 one box: success {plan.success} in {plan.metrics.planning_time:.1f} s: {plan.message}")
    assert plan.success, plan.message
    result = check_plan(service.robot, world, problem_for_world(world, planner.domain), plan)
    assert result.ok, result.problems
    # and in pybullet, as the executor streams it: the box on the tray, no furniture touched. Before, the PR2's
    # turning fingers closed at arm torque through the box and its mesh fingertips were read as unit boxes, so it
    # was never held
    run = execute_in_sim(service.robot, world, plan.trajectory)
    assert run.goal_met, run.goals
    assert run.contact_events == 0 and run.min_clearance > 0.0, (run.min_clearance_link, run.min_clearance_body)


# ----- the generated 3-object PR2 task (scenes.generate_pr2_pick_and_place, the benchmark's PR2 pick_and_place) -----
SEEDS = range(5)


@pytest.fixture(scope="module")
def generated(setup, tmp_path_factory):
    """The service on each generated scene (seeds 0-4) in turn: (seed, world)."""
    service, _ = setup
    directory = tmp_path_factory.mktemp("pr2_generated")
    worlds = []
    for seed in SEEDS:
        path = directory / f"pr2_pick_and_place-{seed}.yaml"
        save_world(generate("pr2_pick_and_place", seed), path)
        worlds.append(path)
    return worlds


def test_generated_pr2_scenes_start_free_and_their_grasp_points_are_reachable(setup, generated):
    service, planner = setup
    robot = service.robot
    for path in generated:
        service.load_world(path)
        world = service.world
        q_start = planner.start_configuration(world)
        checker = robot.collision_checker(world.collision_geometries())
        assert not checker.in_collision(q_start), path.name
        hand = robot.ee_position(q_start)
        for body in world.objects():
            above = body.X_WB[:3, 3] + [0.0, 0.0, 0.05 + robot.config.grasp_depth]  # a top grasp's palm
            result = service.graph.query(hand, above)  # raises QueryError when unreachable
            assert np.linalg.norm(robot.ee_position(result.configurations[-1]) - above) < 3e-3, (path.name, body.name)
