"""Clearance as a requirement: the margins' per-link policy in coal, the sweep bound that sets how finely a motion
is checked, and the pybullet plan check that requires half the margin and accepts no penetration."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest
from robot_helpers import HSRB_CONFIG, REPO

from rlgp_bringup_scripts.plan_check import check_plan, pybullet_clearance
from rlgp_bringup_scripts.sim_execute import execute_in_sim, goal_report
from rlgp_core.errors import ConfigError, QueryError
from rlgp_core.world import load_world, world_from_dict
from rlgp_planner.clearance import Margins, lever_arms
from rlgp_planner.collision_model import FurnitureClearance, PhaseScene, planar_discs
from rlgp_planner.grasp_geometry import support_region
from rlgp_planner.lgp import LgpPlanner, Plan, PlannerParams, problem_for_world
from rlgp_planner.pddl_model import load_domain
from rlgp_planner.switch_optimiser import KeyframeParams
from rlgp_planner.trajectory import Trajectory
from rlgp_reachability_srv.reachability_graph import GraphParams
from rlgp_reachability_srv.reachability_service import ReachabilityService, ServiceSettings

DOMAIN = load_domain(REPO / "ros_ws/src/rlgp_description/config/tasks/domain.pddl")


@pytest.fixture(scope="module")
def table_world():
    """A table whose -x edge (x = -0.35) the robot drives at from x = -1.5, along y = 0 (no legs there); the goal,
    a box on the table, holds from the start."""
    return world_from_dict(
        {
            "name": "one_table",
            "workspace": {"min": [-2.5, -2.5, 0], "max": [2.5, 2.5, 2]},
            "robot_start": {"x": -1.5, "y": 0.0, "yaw": 0.0},
            "regions": [{"name": "above", "min": [-0.3, -0.7, 0.75], "max": [0.3, 0.7, 1.0]}],
            "bodies": [
                {
                    "name": "table",
                    "kind": "table",
                    "pose": {"xyz": [0.0, 0.0, 0.0], "rpy": [0, 0, 0]},
                    "size": [0.7, 1.6, 0.7],
                    "top_thickness": 0.05,
                    "leg_size": 0.05,
                    "colour": "grey",
                },
                {
                    "name": "box1",
                    "kind": "object",
                    "shape": "box",
                    "pose": {"xyz": [0.2, 0.6, 0.75], "rpy": [0, 0, 0]},
                    "size": [0.05, 0.05, 0.1],
                    "colour": "red",
                },
            ],
            "goal": [["on", "box1", "table"]],
        },
        "one_table",
    )


def coal_distance(robot, world, q) -> float:
    """Robot-world signed distance by coal, no padding (self-collision aside)."""
    return robot.collision_checker(world.collision_geometries(), self_collision=False).min_distance(q)[0]


def base_at_distance(robot, world, distance: float, yaw: float = np.pi) -> np.ndarray:
    """The home posture, facing away from the table by default (the base's back leads, the arm trails), with the
    base on y = 0 where coal puts the robot `distance` from the table (bisection)."""
    far, near = -1.5, 0.0
    q = robot.home.copy()
    q[2] = yaw
    for _ in range(60):
        q[0] = 0.5 * (far + near)
        far, near = (q[0], near) if coal_distance(robot, world, q) > distance else (far, q[0])
    q[0] = 0.5 * (far + near)
    return q


def drive(robot, q_to: np.ndarray) -> Trajectory:
    q_from = q_to.copy()
    q_from[0] = -1.5
    return Trajectory(np.array([0.0, 10.0]), np.vstack([q_from, q_to]), np.full(2, 1.2), np.zeros(2, int))


def clearance_problems(check) -> list[str]:
    return [problem for problem in check.problems if "half its margin" in problem]


def test_plan_check_fails_a_drive_that_penetrates_the_table_by_1_mm_and_passes_one_that_keeps_the_margin(
    robot, table_world
):
    problem = problem_for_world(table_world, DOMAIN)
    margins = Margins()
    touching = base_at_distance(robot, table_world, -1e-3)
    check = check_plan(robot, table_world, problem, Plan(True, "", "drive", trajectory=drive(robot, touching)))
    assert clearance_problems(check), check.problems
    # pybullet (the check) and coal (the bisection) agree on the penetration, and the check says where it is
    assert check.clearance.distance == pytest.approx(-1e-3, abs=3e-4)
    assert check.clearance.body == "table" and check.clearance.link == check.clearance.shortfall_link == "base_link"
    assert check.clearance.time == pytest.approx(10.0, abs=0.05)
    # the same drive stopping where the base keeps its margin passes; stopping short of half the margin fails
    kept = base_at_distance(robot, table_world, margins.base)
    check = check_plan(robot, table_world, problem, Plan(True, "", "drive", trajectory=drive(robot, kept)))
    assert not clearance_problems(check), check.problems
    assert check.clearance.distance == pytest.approx(margins.base, abs=3e-4)
    short = base_at_distance(robot, table_world, 0.4 * margins.base)
    check = check_plan(robot, table_world, problem, Plan(True, "", "drive", trajectory=drive(robot, short)))
    assert clearance_problems(check)


def test_coal_checks_the_base_against_the_base_margin_and_the_arm_against_the_arm_margin(robot, table_world):
    margins = Margins()
    checker = FurnitureClearance(robot, margins, planar_discs(robot, 0.03)[1]).checker(PhaseScene(table_world, None))
    # the base 3 cm from the table: free for plain coal, inside the 4 cm base margin; 4.1 cm: free
    q = base_at_distance(robot, table_world, 0.03)
    assert coal_distance(robot, table_world, q) > 0 and checker.in_collision(q)
    assert not checker.in_collision(base_at_distance(robot, table_world, margins.base + 1e-3))
    # the arm reaching forward over the table top, the base 28 cm off the edge: 3 cm above the top is outside the
    # 2 cm arm margin (free), 1 cm above is inside it
    for height, colliding in ((0.03, False), (0.01, True)):
        q = robot.home.copy()
        q[0], q[4], q[5], q[6] = -0.85, -np.pi / 2, 0.0, 0.0  # the hand points forward, level
        for _ in range(40):  # the lift moves the hand 1:1 towards the top
            gap = coal_distance(robot, table_world, q)
            if abs(gap - height) < 1e-5:
                break
            q[3] = np.clip(q[3] + (height - gap), robot.lower[3], robot.upper[3])
        assert abs(coal_distance(robot, table_world, q) - height) < 1e-4, "the lift did not reach the height"
        assert checker.in_collision(q) is colliding


def test_the_sweep_bound_holds_for_every_geometry_point_of_the_robot(robot):
    """No corner of any robot collision box (nor a geometry's origin) moves more than lever_arms . |dq| for a
    joint-space step: pinocchio's placements, random pairs of configurations."""
    lever = lever_arms(robot)
    rng = np.random.default_rng(3)
    data = pin.GeometryData(robot.geometry_model)
    low = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    high = np.where(np.isfinite(robot.upper), robot.upper, np.pi)

    def points(q):
        pin.updateGeometryPlacements(
            robot.model, robot.new_data(), robot.geometry_model, data, robot.full_configuration(q)
        )
        result = []
        for k, item in enumerate(robot.geometry_model.geometryObjects):
            X = data.oMg[k]
            half = getattr(item.geometry, "halfSide", None)
            corners = (
                [np.zeros(3)]
                if half is None
                else [np.array(half) * np.array(s) for s in np.ndindex(2, 2, 2) for s in [np.array(s) * 2 - 1]]
            )
            result += [X.act(c) for c in corners]
        return np.array(result)

    worst = 0.0
    for _ in range(200):
        q_a = rng.uniform(low, high)
        q_b = q_a + rng.normal(0.0, 0.05, robot.nq)
        q_b = np.clip(q_b, low, high)
        moved = float(np.max(np.linalg.norm(points(q_b) - points(q_a), axis=1)))
        bound = float(lever @ np.abs(robot.difference(q_a, q_b)))
        assert moved <= bound + 1e-9
        worst = max(worst, moved / bound)
    assert worst > 0.2  # the bound is not vacuous


def test_execution_on_the_simulator_counts_a_1_mm_contact_and_measures_the_clearance_of_one_that_keeps_it(
    robot, table_world
):
    """The hand leading (facing the table from the start pose), driven to 1 mm inside the table edge by coal:
    pybullet's simulator core records a contact event; driven to the arm margin: none, and the least clearance it
    measures is the margin coal put it at."""
    margins = Margins()
    into = execute_in_sim(robot, table_world, drive(robot, base_at_distance(robot, table_world, -1e-3, yaw=0.0)))
    assert into.contact_events >= 1 and into.min_clearance <= 0.0 and into.min_clearance_body == "table"
    kept = execute_in_sim(robot, table_world, drive(robot, base_at_distance(robot, table_world, margins.arm, yaw=0.0)))
    assert kept.contact_events == 0 and kept.goal_met
    assert kept.min_clearance == pytest.approx(margins.arm, abs=2e-3)


def test_margins_refuse_values_that_are_not_positive_lengths():
    for field, value in (("base", 0.0), ("arm", -0.01), ("base", float("nan")), ("objects", -1.0)):
        with pytest.raises(QueryError, match=f"Margins.{field}"):
            Margins(**{field: value})
    with pytest.raises(QueryError, match="contact_tolerance"):
        Margins(contact_tolerance=-1e-3)
    # levels 2 and 3 share one set: level 3 starts and ends at level 2's keyframes
    with pytest.raises(ConfigError, match="keyframes.margins"):
        PlannerParams(keyframes=KeyframeParams(margins=Margins(base=0.05)))


def test_the_old_grazing_trajectory_of_the_demo_fails_the_plan_check(robot):
    """tests/data/demo_grazing_contact.json: the phase of the demo's plan before margins whose base touched
    table1 in the simulator; pybullet finds 1.1 mm there, less than half the base margin."""
    saved = json.loads((REPO / "tests/data/demo_grazing_contact.json").read_text())
    world = load_world(REPO / "ros_ws/src/rlgp_description/config/worlds/sorting.yaml")
    trajectory = Trajectory(
        np.array(saved["times"]), np.array(saved["q"]), np.array(saved["gripper"]), np.array(saved["phase_index"])
    )
    least = pybullet_clearance(robot, world, trajectory, [a.split("(")[0] for a in saved["actions"]])
    assert least.shortfall > 0 and (least.shortfall_link, least.shortfall_body) == ("base_link", "table1")
    assert 0.0 < least.distance < Margins().base / 2
    assert least.time == pytest.approx(24.85, abs=0.2)


def test_the_demo_world_is_planned_with_its_margins_and_executes_without_furniture_contact(robot, tmp_path):
    """The regression of the demo's grazing contact (config/worlds/sorting.yaml, the README's main job): the plan
    keeps half of every margin under pybullet, and run on the simulator core as the executor streams it, it meets
    the goal with no furniture contact (before margins: 1 contact event, base against table1)."""
    service = ReachabilityService(ServiceSettings(HSRB_CONFIG, None, tmp_path, GraphParams()), log=lambda text: None)
    service.load_world(REPO / "ros_ws/src/rlgp_description/config/worlds/sorting.yaml")
    world = service.world
    plan = LgpPlanner(service.robot, DOMAIN, PlannerParams(time_budget=120.0), service).plan(world)
    assert plan.success, plan.message
    check = check_plan(service.robot, world, problem_for_world(world, DOMAIN), plan)
    assert check.ok, check.problems
    assert check.clearance.distance >= min(Margins().base, Margins().arm) / 2
    run = execute_in_sim(service.robot, world, plan.trajectory)
    assert run.contact_events == 0 and run.goal_met, run
    assert run.min_clearance > 0


def test_goals_in_simulation_are_judged_from_object_positions_and_drawer_openings():
    """table_clearing.yaml: the can starts outside the drawer, which is closed; a can standing on the drawer's floor
    meets 'in', wherever the drawer is; a drawer left open misses 'closed'."""
    world = load_world(REPO / "ros_ws/src/rlgp_description/config/worlds/table_clearing.yaml")
    drawer = world.drawers["drawer"]
    start = {body.name: body.X_WB[:3, 3] for body in world.objects()}
    report = dict((what, met) for what, met, _ in goal_report(world, start, {"drawer": 0.0}))
    assert report == {"can1 in drawer": False, "drawer closed": True}
    for opening in (0.0, drawer.max_opening):
        X_WS, _ = support_region(world.with_drawer_opening("drawer", opening), "drawer")
        inside = {"can1": X_WS[:3, 3] + np.array([0.0, 0.0, 0.06])}
        report = dict((what, met) for what, met, _ in goal_report(world, inside, {"drawer": opening}))
        assert report == {"can1 in drawer": True, "drawer closed": opening == 0.0}
    above = {"can1": X_WS[:3, 3] + np.array([0.0, 0.0, 0.4])}
    assert not goal_report(world, above, {"drawer": drawer.max_opening})[0][1]


def test_a_carried_box_keeps_the_carried_margin_from_a_box_it_passes(robot, collision_model):
    """Old: what the hand held kept only Margins.objects (5 mm) from other movable objects, and in simulation a
    carried box grazed and tipped the box beside its path (pick-and-place seed 10, 5 mm into it). The distance is
    measured with coal between the held box (placed by forward kinematics and the keyframe's grasp) and the post,
    densely along the carrying phase."""
    import coal

    from rlgp_planner.path_optimisation import PathOptimiser
    from rlgp_planner.pddl_model import Switch
    from rlgp_planner.switch_optimiser import SwitchOptimiser

    def body(name, kind, xyz, size, **extra):
        return {
            "name": name,
            "kind": kind,
            "pose": {"xyz": list(xyz), "rpy": [0, 0, 0]},
            "size": list(size),
            "colour": "red",
            **extra,
        }

    world = world_from_dict(
        {
            "name": "carry_past_a_post",
            "workspace": {"min": [-2, -2, 0], "max": [2.5, 2, 2]},
            "robot_start": {"x": 0.2, "y": 0.0, "yaw": 0.0},
            "regions": [{"name": "above", "min": [0.6, -0.5, 0.72], "max": [1.1, 0.5, 1.0]}],
            "bodies": [
                body("table", "table", (0.95, 0.0, 0.0), (0.5, 1.2, 0.7), top_thickness=0.05, leg_size=0.05),
                body("box1", "object", (0.8, -0.25, 0.75), (0.05, 0.05, 0.1), shape="box"),
                body("post", "object", (0.8, 0.0, 0.76), (0.05, 0.05, 0.12), shape="box"),
                body("tray", "tray", (0.8, 0.3, 0.7), (0.2, 0.2, 0.04), wall_thickness=0.01),
            ],
            "goal": [],
        },
        "carry_past_a_post",
    )
    q_start = robot.home.copy()
    q_start[:3] = world.robot_start
    switches = SwitchOptimiser(robot, collision_model=collision_model).solve(
        world, [Switch("grasp", "box1", None), Switch("place", "box1", "tray")], q_start, np.random.default_rng(0)
    )
    assert switches.success, switches.reason
    result = PathOptimiser(robot, collision_model=collision_model).solve(world, q_start, switches.keyframes)
    assert result.success, result.reason
    held = switches.keyframes[0].held
    ((_, held_geometry, X_EG),) = held.parts
    post = next(item for item in world.collision_geometries() if item.body == "post")
    trajectory = result.trajectory
    carrying = np.flatnonzero(trajectory.phase_index == 1)
    least = np.inf
    for k in carrying[:-1]:
        for s in np.linspace(0.0, 1.0, 5):
            q = trajectory.q[k] + s * robot.difference(trajectory.q[k], trajectory.q[k + 1])
            X_WG = robot.frame_pose(q) @ X_EG
            least = min(
                least,
                coal.distance(
                    held_geometry,
                    coal.Transform3s(X_WG[:3, :3], X_WG[:3, 3]),
                    post.geometry,
                    coal.Transform3s(post.X_WG[:3, :3], post.X_WG[:3, 3]),
                    coal.DistanceRequest(),
                    coal.DistanceResult(),
                ),
            )
    # measured: 11.1 mm with the old 5 mm margin, 26.9 mm now (the NLP keeps the margin plus its step slack)
    assert least >= Margins().carried, f"the carried box came within {least * 1000:.1f} mm of the post"
