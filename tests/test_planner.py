"""Algorithm 1 end to end (no ROS): symbolic goal reached, limits kept, collision-free in pybullet, and the two
effects of the reachability graph the paper claims: a better action order and a trajectory that gets around
furniture."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from robot_helpers import HSRB_CONFIG, REPO

from rlgp_bringup_scripts.plan_check import check_plan
from rlgp_core.errors import ConfigError
from rlgp_core.scenes import generate
from rlgp_core.world import World, load_world, save_world, world_from_dict
from rlgp_planner.heuristics import CachedProvider
from rlgp_planner.lgp import (
    EndEffectorTargets,
    LgpPlanner,
    Plan,
    PlannerParams,
    ReachabilityHeuristic,
    problem_for_world,
)
from rlgp_planner.pddl_model import load_domain, load_problem
from rlgp_planner.symbolic_search import SymbolicSearch
from rlgp_reachability_srv.reachability_graph import GraphParams
from rlgp_reachability_srv.reachability_service import ReachabilityService, ServiceSettings

CONFIG = REPO / "ros_ws/src/rlgp_description/config"
DOMAIN = load_domain(CONFIG / "tasks/domain.pddl")


@pytest.fixture(scope="module")
def service(tmp_path_factory) -> ReachabilityService:
    return ReachabilityService(
        ServiceSettings(HSRB_CONFIG, None, tmp_path_factory.mktemp("graphs"), GraphParams()), log=lambda text: None
    )


def plan_in(service: ReachabilityService, world_file: Path, **params) -> tuple[World, Plan]:
    service.load_world(world_file)
    params.setdefault("time_budget", 120.0)
    planner = LgpPlanner(service.robot, DOMAIN, PlannerParams(**params), service)
    return service.world, planner.plan(service.world)


def check(service, world: World, plan: Plan) -> None:
    assert plan.success, plan.message
    result = check_plan(service.robot, world, problem_for_world(world, DOMAIN), plan)
    assert result.ok, result.problems
    q = plan.trajectory.q
    metrics = plan.metrics
    assert metrics.num_steps == len(plan.actions)
    assert metrics.base_path_length == pytest.approx(float(np.sum(np.linalg.norm(np.diff(q[:, :2], axis=0), axis=1))))
    assert metrics.planning_time >= metrics.symbolic_time + metrics.switch_time + metrics.path_time - 1e-6


@pytest.mark.parametrize(
    "world_name",
    ["table_clearing_drawer_drop", "sorting_box_reachable_from_one_side", "table_clearing_can_on_low_step"],
)
def test_worlds_r_lgp_failed_in_the_first_100_run_study_are_planned(service, world_name):
    """Generated worlds (tests/data/study_worlds) R-LGP failed in the study: in the first table-clearing one (seed 26
    of an earlier generator) the waypoint-guided drop into the drawer ends IPOPT-infeasible and only a straight start
    of that one phase solves it; in the sorting one (seed 30) the graph's IK declared a box that is reachable over its
    table from one side only unreachable, and the search pruned every plan; in the last (seed 15) the graph finds no
    configuration for a can on a low step that level 2 grasps, and only the unconfirmed-move cost lets it try."""
    world, plan = plan_in(service, REPO / f"tests/data/study_worlds/{world_name}.yaml")
    check(service, world, plan)


@pytest.mark.parametrize("task", ["pick_and_place", "sorting", "table_clearing"])
def test_each_task_is_planned_to_its_goal_within_limits_and_collision_free(service, task, tmp_path):
    world, plan = plan_in(service, CONFIG / f"worlds/{task}.yaml")
    check(service, world, plan)
    if task == "table_clearing":
        kinds = [a.switch.kind for a in plan.actions]
        assert kinds[:2] == ["grasp_knob", "open_drawer"] and kinds[-2:] == ["grasp_knob", "close_drawer"]
    if task == "sorting":
        assert len(plan.actions) == 8, plan.action_names  # graph seed 0 once gave 10 (a detour via tray_blue)


@pytest.mark.parametrize("graph_seed", range(10))
def test_the_sorting_world_gets_the_minimal_eight_actions_whatever_the_graph_seed(graph_seed, tmp_path):
    """sorting.yaml: 4 objects, each to its tray, 2 actions each. Graph seed 0 once gave 10 actions (box_yellow4 into
    tray_blue and on to tray_yellow later) because the end point above tray_yellow had one IK solution behind its
    table; level 1's first candidate is the order the planner tries first."""
    service = ReachabilityService(
        ServiceSettings(HSRB_CONFIG, None, tmp_path, GraphParams(seed=graph_seed)), log=lambda text: None
    )
    service.load_world(CONFIG / "worlds/sorting.yaml")
    world = service.world
    problem = problem_for_world(world, DOMAIN)
    q_start = service.robot.home.copy()
    q_start[:3] = world.robot_start
    search = SymbolicSearch(
        problem,
        CachedProvider(ReachabilityHeuristic(service, world)),
        EndEffectorTargets(world),
        service.robot.ee_position(q_start),
        action_cost=PlannerParams().action_cost,
    )
    first = search.next_plan()
    assert problem.is_goal(first.states[-1]) and len(first.actions) == 8, [str(a) for a in first.actions]


def test_six_object_sorting_is_planned_minimal_and_verified_by_the_weighted_search(service, tmp_path):
    """Before the informed bound, 6 objects ran out of the 50,000-node budget (issue 10). Three colours, two boxes
    each; more goal atoms than exact_search_goals, so level 1 searches with the default weight."""
    world_file = tmp_path / "sorting6.yaml"
    save_world(generate("sorting", 1, n_colours=3, n_objects=6), world_file)
    # levels 2 and 3 take 30 s (quiet machine) to 120 s (loaded) on these 12 switches: a budget that does not flake
    world, plan = plan_in(service, world_file, time_budget=600.0)
    check(service, world, plan)
    assert len(plan.actions) == 12  # a pick and a place per box, no detour
    assert plan.metrics.suboptimality_bound == PlannerParams().search_weight > 1.0
    assert plan.metrics.nodes_expanded < PlannerParams().node_budget / 100


def detour_world(tmp_path: Path) -> Path:
    """A long table between the robot and a second table with the trays.

    'near_far' lies at the long table's far edge near the robot's end: close in a straight line, reachable only
    from the far side. 'far_near' lies at the near edge at the other end: far in a straight line, reachable from
    the robot's side. Each tray stands across from the other object, so straight-line costs favour taking
    near_far first, while the base has to go round the table three times that way and once the other way.
    """
    table = {
        "name": "table1",
        "kind": "table",
        "pose": {"xyz": [0.6, 1.6, 0.0], "rpy": [0, 0, 0]},
        "size": [1.2, 4.0, 0.7],
        "top_thickness": 0.05,
        "leg_size": 0.05,
        "colour": "grey",
    }
    trays_table = {
        "name": "table2",
        "kind": "table",
        "pose": {"xyz": [2.75, 1.55, 0.0], "rpy": [0, 0, 0]},
        "size": [0.5, 3.7, 0.7],
        "top_thickness": 0.05,
        "leg_size": 0.05,
        "colour": "grey",
    }

    # the trays' table stands against a wall: the robot reaches the trays from the corridor only
    wall = {
        "name": "wall",
        "kind": "wall",
        "pose": {"xyz": [3.1, 1.55, 0.0], "rpy": [0, 0, 0]},
        "size": [0.1, 6.0, 1.0],
        "colour": "white",
    }

    def box(name, xy, colour):
        return {
            "name": name,
            "kind": "object",
            "shape": "box",
            "pose": {"xyz": [xy[0], xy[1], 0.75], "rpy": [0, 0, 0]},
            "size": [0.05, 0.05, 0.1],
            "colour": colour,
        }

    def tray(name, y, colour):
        return {
            "name": name,
            "kind": "tray",
            "pose": {"xyz": [2.75, y, 0.7], "rpy": [0, 0, 0]},
            "size": [0.27, 0.27, 0.04],
            "wall_thickness": 0.01,
            "colour": colour,
        }

    data = {
        "name": "detour",
        "workspace": {"min": [-1.7, -1.7, 0.0], "max": [3.9, 5.0, 1.6]},
        "robot_start": {"x": -0.7, "y": 0.0, "yaw": 0.0},
        "regions": [
            {"name": "above_table1", "min": [0.0, -0.4, 0.72], "max": [1.2, 3.6, 1.05]},
            {"name": "above_table2", "min": [2.5, -0.3, 0.72], "max": [3.0, 3.4, 1.05]},
            {"name": "transit", "min": [-1.4, -1.4, 0.9], "max": [3.0, 4.7, 0.95]},
        ],
        "bodies": [
            table,
            trays_table,
            wall,
            box("near_far", (1.1, 0.3), "red"),
            box("far_near", (0.12, 3.2), "blue"),
            tray("tray_red", 2.8, "red"),
            tray("tray_blue", 0.3, "blue"),
        ],
        "goal": [["on", "near_far", "tray_red"], ["on", "far_near", "tray_blue"]],
    }
    path = tmp_path / "detour.yaml"
    save_world(world_from_dict(data, "detour (test)"), path)
    return path


def test_reachability_heuristic_picks_the_shorter_order_where_euclidean_does_not(service, tmp_path):
    world_file = detour_world(tmp_path)
    world = load_world(world_file)
    hand = service.robot.ee_position(np.r_[world.robot_start, service.robot.home[3:]])
    distances = {o.name: float(np.linalg.norm(o.X_WB[:3, 3] - hand)) for o in world.objects()}
    assert distances["near_far"] < distances["far_near"], distances  # the premise of the scene
    # both use the graph's waypoints for level 3, so only the symbolic ordering differs
    _, reachability = plan_in(service, world_file)
    _, euclidean = plan_in(service, world_file, heuristic="euclidean", init="waypoints")
    assert reachability.success, reachability.message
    assert euclidean.success, euclidean.message
    assert reachability.actions[0].args[0] == "far_near"
    assert euclidean.actions[0].args[0] == "near_far"
    assert reachability.metrics.base_path_length < euclidean.metrics.base_path_length


def test_waypoint_guidance_gets_around_the_table_where_linear_initialisation_fails(service, tmp_path):
    world_file = detour_world(tmp_path)
    _, guided = plan_in(service, world_file, init="waypoints")
    _, linear = plan_in(service, world_file, init="linear", time_budget=60.0)
    assert guided.success, guided.message
    if linear.success:
        # linear initialisation may still succeed after replanning; then it needed more replans or a longer path
        assert (
            linear.metrics.replans > guided.metrics.replans
            or linear.metrics.base_path_length > guided.metrics.base_path_length
        )
    else:
        assert linear.message


def test_an_object_unreachable_from_every_side_ends_in_a_clear_failure_within_the_budget(service, tmp_path):
    data = load_world(CONFIG / "worlds/pick_and_place.yaml").to_dict()
    for body in data["bodies"]:
        if body["name"] == "table1":
            body["size"] = [2.6, 2.6, body["size"][2]]  # a 2.6 m square table: its centre is out of reach
            body["pose"]["xyz"] = [1.8, -0.1, 0.0]
    data["bodies"] = [b for b in data["bodies"] if b["kind"] != "object"] + [
        {
            "name": "box1",
            "kind": "object",
            "shape": "box",
            "pose": {"xyz": [1.8, -0.1, 0.73], "rpy": [0, 0, 0]},
            "size": [0.05, 0.05, 0.1],
            "colour": "red",
        }
    ]
    data["goal"] = [["on", "box1", "tray"]]
    data["workspace"]["max"][0] = 3.6
    data["regions"] = [r for r in data["regions"] if r["name"] != "above_table1"] + [
        {"name": "above_table1", "min": [0.5, -1.4, 0.72], "max": [3.1, 1.2, 1.05]}
    ]
    path = tmp_path / "unreachable.yaml"
    save_world(world_from_dict(data, "unreachable (test)"), path)
    world, plan = plan_in(service, path, time_budget=30.0)
    assert not plan.success
    assert "unreachable" in plan.message or "no feasible" in plan.message
    assert plan.metrics.planning_time < 30.0 + 15.0


def test_a_task_the_planner_cannot_read_is_rejected_with_a_message(service, tmp_path):
    world = load_world(CONFIG / "worlds/pick_and_place.yaml")
    data = world.to_dict()
    for body in data["bodies"]:
        if body["name"] == "box1":
            body["pose"]["xyz"][2] = 1.3  # floating: no support to start from
    floating = world_from_dict(data, "floating (test)")
    planner = LgpPlanner(service.robot, DOMAIN, PlannerParams(heuristic="none", time_budget=5.0))
    plan = planner.plan(floating)
    assert not plan.success and "task not understood" in plan.message and "box1" in plan.message
    # a user's PDDL problem naming an object the world does not have
    problem = tmp_path / "bad.pddl"
    problem.write_text(
        "(define (problem p) (:domain rlgp-mobile-manipulation)\n"
        "  (:objects box1 - movable table1 - table)\n  (:init (handempty) (on box1 table1))\n"
        "  (:goal (on box9 table1)))\n"
    )
    with pytest.raises(ConfigError, match="box9"):
        load_problem(problem, DOMAIN)


_FIRST_CANDIDATE = """
import sys, tempfile
from pathlib import Path
sys.path[:0] = sys.argv[2].split(":")
from rlgp_reachability_srv.reachability_graph import GraphParams
from rlgp_reachability_srv.reachability_service import ReachabilityService, ServiceSettings
from rlgp_core.scenes import generate
from rlgp_core.world import save_world
from rlgp_planner.lgp import EndEffectorTargets, LgpPlanner, PlannerParams, problem_for_world
from rlgp_planner.pddl_model import load_domain
from rlgp_planner.symbolic_search import SymbolicSearch
config = Path(sys.argv[1])
folder = Path(tempfile.mkdtemp())
save_world(generate("pick_and_place", 10), folder / "world.yaml")
service = ReachabilityService(ServiceSettings(config / "robots/hsrb.yaml", None, folder, GraphParams()),
                              log=lambda text: None)
service.load_world(folder / "world.yaml")
planner = LgpPlanner(service.robot, load_domain(config / "tasks/domain.pddl"), PlannerParams(), service)
world = service.world
search = SymbolicSearch(problem_for_world(world, planner.domain), planner._provider(world), EndEffectorTargets(world),
                        service.robot.ee_position(planner.start_configuration(world)))
candidate = search.next_plan()
print([str(a) for a in candidate.actions], repr(candidate.estimated_cost), search.nodes_expanded)
"""


def test_the_first_candidate_does_not_depend_on_python_hash_seeds():
    """Goal atoms are a frozenset, whose order follows PYTHONHASHSEED: the remaining-cost bound once summed and
    queried the graph in that order, and since the graph learns from its queries, the plan for pick-and-place seed
    10 came out as box3, box2, box1 in one process and box3, box1, box2 in another (costs 37.52 / 37.44 / 37.49)."""
    packages = ("rlgp_reachability_srv", "rlgp_planner", "rlgp_bringup_scripts")
    paths = ":".join(str(REPO / package) for package in packages)
    answers = set()
    for hash_seed in ("1", "2", "4"):
        done = subprocess.run(
            [sys.executable, "-c", _FIRST_CANDIDATE, str(CONFIG), paths],
            capture_output=True,
            text=True,
            timeout=300,
            env=dict(os.environ, PYTHONHASHSEED=hash_seed),
        )
        assert done.returncode == 0, done.stderr[-2000:]
        answers.add(done.stdout.strip().splitlines()[-1])
    assert len(answers) == 1, answers


def _weighted_euclidean_search(world, problem) -> SymbolicSearch:
    """The planner's bounded-suboptimal search with the Euclidean heuristic: level 1 alone, no geometry."""
    from rlgp_planner.heuristics import EuclideanHeuristic

    return SymbolicSearch(
        problem,
        CachedProvider(EuclideanHeuristic()),
        EndEffectorTargets(world),
        np.array([*world.robot_start[:2], 0.9]),
        action_cost=PlannerParams().action_cost,
        weight=1.25,
    )


def test_a_grasp_level_2_found_infeasible_is_tried_later_while_its_neighbours_stand_where_they_did():
    """After level 2 fails the first grasp of a candidate, the search's next candidate does not begin with that
    grasp again: it costs BLOCKED_SWITCH_PENALTY more while the boxes within BLOCKING_RADIUS stand where they did."""
    from rlgp_planner.lgp import BLOCKED_SWITCH_PENALTY, BLOCKING_RADIUS, _penalise_blocked_grasp
    from rlgp_planner.switch_optimiser import SwitchResult

    world = generate("sorting", 0, n_colours=3, n_objects=6)
    problem = problem_for_world(world, DOMAIN)

    def search() -> SymbolicSearch:
        return _weighted_euclidean_search(world, problem)

    plain = search()
    first = plain.next_plan()
    grasped = first.actions[0].switch.object
    plain.reject(first.actions[:1])
    learning = search()
    assert learning.next_plan().actions == first.actions
    learning.reject(first.actions[:1])
    _penalise_blocked_grasp(learning, problem, world, first, SwitchResult(False, (), 0, "infeasible", 0.0))
    unlearnt, learnt = plain.next_plan(), learning.next_plan()
    neighbours = {
        b.name
        for b in world.objects()
        if b.name != grasped and np.linalg.norm(b.X_WB[:2, 3] - world.bodies[grasped].X_WB[:2, 3]) <= BLOCKING_RADIUS
    }
    assert neighbours

    def moved_before_grasp(plan) -> set[str]:
        index = next(k for k, a in enumerate(plan.actions) if a.switch.kind == "grasp" and a.switch.object == grasped)
        return {a.switch.object for a in plan.actions[:index]}

    # without the rule the grasp comes back before any neighbour has moved; with it, after one has (or it pays)
    assert not moved_before_grasp(unlearnt) & neighbours
    assert (
        moved_before_grasp(learnt) & neighbours
        or learnt.estimated_cost >= unlearnt.estimated_cost + BLOCKED_SWITCH_PENALTY - 1e-9
    )


def test_a_placement_level_2_found_infeasible_is_tried_later_while_its_target_holds_what_it_held():
    """After level 2 fails a placement into a tray that already holds a box, the next candidate does not make the
    same placement into the same tray contents (swapping two unrelated boxes is not a new attempt): it fills the
    tray in another order, or the placement costs BLOCKED_SWITCH_PENALTY more."""
    from rlgp_planner.lgp import BLOCKED_SWITCH_PENALTY, _penalise_blocked_place
    from rlgp_planner.switch_optimiser import SwitchResult

    world = generate("sorting", 4, n_colours=4, n_objects=8)
    problem = problem_for_world(world, DOMAIN)

    def search() -> SymbolicSearch:
        return _weighted_euclidean_search(world, problem)

    def beside(plan, index: int) -> frozenset:
        target = plan.actions[index].switch.target
        return frozenset(atom for atom in plan.states[index] if atom[0] == "on" and atom[2] == target)

    def placements_into_filled_target(plan) -> set:
        return {
            (plan.actions[k], beside(plan, k))
            for k in range(len(plan.actions))
            if plan.actions[k].switch.kind == "place" and beside(plan, k)
        }

    plain, learning = search(), search()
    first = plain.next_plan()
    assert learning.next_plan().actions == first.actions
    failed = next(
        k
        for k in range(len(first.actions))
        if (first.actions[k], beside(first, k)) in placements_into_filled_target(first)
    )
    blocked = (first.actions[failed], beside(first, failed))
    failure = SwitchResult(False, (), failed, "infeasible", 0.0)
    for each in (plain, learning):
        each.reject(first.actions[: failed + 1])
    _penalise_blocked_place(learning, first, failure)
    unlearnt, learnt = plain.next_plan(), learning.next_plan()
    # without the rule the next candidate makes the same placement beside the same boxes again
    assert blocked in placements_into_filled_target(unlearnt)
    assert (
        blocked not in placements_into_filled_target(learnt)
        or learnt.estimated_cost >= unlearnt.estimated_cost + BLOCKED_SWITCH_PENALTY - 1e-9
    )
    # an empty target teaches nothing: the placement failed for reasons of its own
    empty = next(
        k for k in range(len(first.actions)) if first.actions[k].switch.kind == "place" and not beside(first, k)
    )
    unchanged = search()
    unchanged.next_plan()
    _penalise_blocked_place(unchanged, first, SwitchResult(False, (), empty, "infeasible", 0.0))
    assert not unchanged._penalties
