"""LGP level 3: full-path optimisation with CasADi/IPOPT and the coal verification of whole trajectories.

Limits are checked from the time stamps with numpy, collisions with coal checkers built here, palm poses with
pinocchio: none of it reuses the optimiser's own constraint functions.
"""

from __future__ import annotations

import dataclasses
import math
import time

import coal
import numpy as np
import pytest

from rlgp_core.errors import QueryError
from rlgp_core.scenes import generate_table_clearing
from rlgp_core.world import world_from_dict
from rlgp_planner.clearance import Margins
from rlgp_planner.collision_model import PhaseScene
from rlgp_planner.floor_map import FloorMap
from rlgp_planner.grasp_geometry import displaced_configuration
from rlgp_planner.path_optimisation import PathOptimiser, PathParams, verify_trajectory
from rlgp_planner.pddl_model import Switch
from rlgp_planner.switch_optimiser import KeyframeParams, SwitchOptimiser, phase_scenes
from rlgp_planner.trajectory import Trajectory

TABLE_HALF = (0.35, 0.8)  # the table in the middle of the room: 0.7 x 1.6 m footprint at the origin
START_XY = (-1.0, 0.0)


def make_world(bodies, name):
    return world_from_dict(
        {
            "name": name,
            "workspace": {"min": [-2.5, -2.5, 0], "max": [2.5, 2.5, 2]},
            "robot_start": {"x": START_XY[0], "y": START_XY[1], "yaw": 0.0},
            "regions": [{"name": "above", "min": [-0.3, -0.7, 0.75], "max": [0.3, 0.7, 1.0]}],
            "bodies": bodies,
            "goal": [],
        },
        name,
    )


def table(name, xy, size):
    return {
        "name": name,
        "kind": "table",
        "pose": {"xyz": [xy[0], xy[1], 0.0], "rpy": [0, 0, 0]},
        "size": list(size),
        "top_thickness": 0.05,
        "leg_size": 0.05,
        "colour": "grey",
    }


def box(name, xyz):
    return {
        "name": name,
        "kind": "object",
        "shape": "box",
        "pose": {"xyz": list(xyz), "rpy": [0, 0, 0]},
        "size": [0.05, 0.05, 0.1],
        "colour": "red",
    }


@pytest.fixture(scope="module")
def around_table(robot, collision_model):
    """Start on the table's -x side; the box stands near the +x edge, reachable only from the far side."""
    world = make_world(
        [table("table", (0.0, 0.0), (2 * TABLE_HALF[0], 2 * TABLE_HALF[1], 0.7)), box("box1", (0.22, 0.0, 0.75))],
        "around_table",
    )
    q_start = robot.home.copy()
    q_start[:2] = START_XY
    seed = robot.ik_seeds[0].copy()
    seed[:3] = (0.8, 0.0, math.pi)  # the reachability graph's node on the far side
    keyframes = SwitchOptimiser(robot, KeyframeParams(grasp_approaches=("top",)), collision_model).solve(
        world, [Switch("grasp", "box1", None)], q_start, np.random.default_rng(0), seeds=[seed]
    )
    assert keyframes.success, keyframes.reason
    # hand-made guidance around the table's -y corners, arm folded
    guidance = []
    for x, y, yaw in ((-1.0, -1.25, -0.8), (0.0, -1.3, 0.0), (0.9, -1.2, 1.2), (0.9, -0.5, 2.5)):
        q = robot.home.copy()
        q[:3] = (x, y, yaw)
        guidance.append(q)
    optimiser = PathOptimiser(robot, collision_model=collision_model)
    results = {}
    for init in ("waypoints", "linear"):
        start = time.perf_counter()
        results[init] = optimiser.solve(world, q_start, keyframes.keyframes, [np.array(guidance)], init=init)
        print(
            f"\n{init}: {time.perf_counter() - start:.2f} s, success {results[init].success} "
            f"({results[init].reason}); phases {results[init].phases}"
        )
    return world, q_start, keyframes, np.array(guidance), results


def test_the_hand_made_guidance_is_collision_free(robot, around_table):
    world, q_start, _, guidance, _ = around_table
    checker = robot.collision_checker(world.collision_geometries())
    path = np.vstack([q_start, guidance])
    for a, b in zip(path[:-1], path[1:]):
        assert checker.path_free(a, b, 200)


def test_waypoint_initialisation_goes_around_the_table_where_the_straight_line_fails(robot, around_table):
    world, q_start, keyframes, _, results = around_table
    scenes = phase_scenes(world, keyframes.keyframes)
    straight = robot.interpolate(q_start, keyframes.keyframes[0].q, 20)
    straight_line = Trajectory(np.arange(21.0), straight, np.full(21, 1.2), np.zeros(21, int))
    assert not verify_trajectory(robot, scenes, straight_line).ok  # the baseline's guess drives through the table
    assert not results["linear"].success
    guided = results["waypoints"]
    assert guided.success, guided.reason
    # an independent check at half the optimiser's resolution
    assert verify_trajectory(robot, scenes, guided.trajectory).ok
    base = guided.trajectory.q[:, :2]
    # it went round an end of the table, not under it (round either: the guidance goes round the -y end, the
    # grid route as short round the +y end may replace it)
    assert np.max(np.abs(base[:, 1])) > TABLE_HALF[1] + 0.2
    print(f"base path {guided.trajectory.base_path_length():.2f} m, duration {guided.trajectory.duration:.1f} s")


def test_the_optimised_trajectory_keeps_limits_and_ends_on_the_keyframes(robot, around_table):
    world, q_start, keyframes, _, results = around_table
    trajectory = results["waypoints"].trajectory
    q, times = trajectory.q, trajectory.times
    finite = np.isfinite(robot.lower)
    assert np.all(q[:, finite] >= robot.lower[finite] - 1e-6) and np.all(q[:, finite] <= robot.upper[finite] + 1e-6)
    velocity = np.abs(np.diff(q, axis=0)) / np.diff(times)[:, None]
    assert np.all(velocity <= robot.velocity_limits * (1 + 1e-6))
    assert trajectory.max_velocity_ratio(robot) == pytest.approx(np.max(velocity / robot.velocity_limits))
    np.testing.assert_allclose(q[0], q_start, atol=1e-12)
    phase_end = int(np.flatnonzero(trajectory.phase_index == 0)[-1])
    np.testing.assert_allclose(robot.difference(keyframes.keyframes[0].q, q[phase_end]), 0.0, atol=1e-9)
    # after the grasp the robot stands still while the gripper closes
    np.testing.assert_allclose(q[-1], q[phase_end])
    assert trajectory.phase_index[-1] == 1
    assert trajectory.gripper[phase_end] == robot.config.gripper_open
    assert trajectory.gripper[-1] == robot.config.gripper_closed
    # the palm comes down onto the box along its z axis (the approach line) for the last steps
    params = PathParams()
    X_grasp = robot.frame_pose(q[phase_end])
    line = [robot.frame_pose(q[phase_end - k])[:3, 3] - X_grasp[:3, 3] for k in range(params.window_steps + 1)]
    for offset in line:
        off_axis = offset - (offset @ X_grasp[:3, 2]) * X_grasp[:3, 2]
        assert np.linalg.norm(off_axis) < params.line_tolerance * math.sqrt(2) + 1e-4
    assert -(line[-1] @ X_grasp[:3, 2]) >= params.approach_distance - 1e-4


def test_verify_catches_a_base_driving_through_the_table(robot, around_table):
    world = around_table[0]
    scenes = [PhaseScene(world, None)]
    q_a, q_b = robot.home.copy(), robot.home.copy()
    q_a[:2], q_b[:2] = (-1.0, 0.0), (1.0, 0.0)
    through = Trajectory(np.array([0.0, 10.0]), np.vstack([q_a, q_b]), np.full(2, 1.2), np.zeros(2, int))
    result = verify_trajectory(robot, scenes, through)
    assert not result.ok
    assert any(name.startswith("world/table/") for pair in result.pairs for name in pair)
    # the reported time is the first check nearer than the base margin, one sweep step (0.02 m = 0.1 s here) after
    # a check that kept every margin: coal's own distances (no padding) say so
    margins = Margins()
    checker = robot.collision_checker(world.collision_geometries(), self_collision=False)
    at = q_a + (q_b - q_a) * result.time / 10.0
    before = q_a + (q_b - q_a) * (result.time - margins.sweep_step / 0.2) / 10.0
    assert checker.min_distance(at)[0] < margins.base
    assert checker.min_distance(before)[0] >= min(margins.base, margins.arm)
    # the same drive stopping short of the table by more than the margin is fine
    q_short = q_a.copy()
    q_short[0] = -0.8
    short = Trajectory(np.array([0.0, 1.0]), np.vstack([q_a, q_short]), np.full(2, 1.2), np.zeros(2, int))
    assert verify_trajectory(robot, scenes, short).ok


def pick_and_place_keyframes(robot, collision_model):
    """(world, start, keyframes) of a box on a table put on a tray beside it."""
    world = make_world(
        [
            table("table", (1.0, 0.0), (0.6, 1.0, 0.7)),
            box("box1", (0.85, 0.1, 0.75)),
            {
                "name": "tray",
                "kind": "tray",
                "pose": {"xyz": [0.95, -0.3, 0.7], "rpy": [0, 0, 0]},
                "size": [0.27, 0.27, 0.04],
                "wall_thickness": 0.01,
                "colour": "blue",
            },
        ],
        "pick_and_place",
    )
    q_start = robot.home.copy()
    keyframes = SwitchOptimiser(robot, collision_model=collision_model).solve(
        world, [Switch("grasp", "box1", None), Switch("place", "box1", "tray")], q_start, np.random.default_rng(0)
    )
    assert keyframes.success, keyframes.reason
    return world, q_start, keyframes


@pytest.fixture(scope="module")
def pick_and_place(robot, collision_model):
    world, q_start, keyframes = pick_and_place_keyframes(robot, collision_model)
    start = time.perf_counter()
    result = PathOptimiser(robot, collision_model=collision_model).solve(world, q_start, keyframes.keyframes)
    print(f"\npick and place path: {time.perf_counter() - start:.2f} s; phases {result.phases}")
    return world, q_start, keyframes, result


def test_pick_and_place_trajectory_carries_the_box_and_commands_the_gripper(robot, pick_and_place):
    world, q_start, keyframes, result = pick_and_place
    assert result.success, result.reason
    trajectory = result.trajectory
    scenes = phase_scenes(world, keyframes.keyframes)
    assert verify_trajectory(robot, scenes, trajectory).ok
    phases = trajectory.phase_index
    assert list(np.unique(phases)) == [0, 1, 2]
    open_, closed = robot.config.gripper_open, robot.config.gripper_closed
    assert np.all(trajectory.gripper[phases == 0] == open_)
    assert np.all(trajectory.gripper[phases == 1] == closed)
    assert np.all(trajectory.gripper[phases == 2] == open_)
    for index, keyframe in enumerate(keyframes.keyframes):
        end = int(np.flatnonzero(phases == index)[-1])
        np.testing.assert_allclose(robot.difference(keyframe.q, trajectory.q[end]), 0.0, atol=1e-9)
    # the box is lifted straight up off the table: after the gripper closes (one standing sample), the palm
    # stays above the grasp point for the first window_steps of phase 1
    grasp_end = int(np.flatnonzero(phases == 0)[-1])
    window = PathParams().window_steps
    palm = np.array([robot.frame_pose(q)[:3, 3] for q in trajectory.q[grasp_end : grasp_end + 2 + window]])
    assert np.all(np.linalg.norm(palm[:, :2] - palm[0, :2], axis=1) < 0.01)
    assert palm[-1, 2] - palm[0, 2] >= PathParams().approach_distance - 1e-4


def test_verify_uses_the_held_object_and_where_objects_are_in_each_phase(robot, pick_and_place):
    world, _, keyframes, _ = pick_and_place
    grasp, place = keyframes.keyframes
    scenes = phase_scenes(world, keyframes.keyframes)

    def standing(q: np.ndarray, phase: int) -> Trajectory:
        return Trajectory(np.array([0.0, 1.0]), np.vstack([q, q]), np.zeros(2), np.full(2, phase))

    # holding the box at the grasp is fine; a 0.4 m stick in its place reaches into the table top
    assert verify_trajectory(robot, scenes, standing(grasp.q, 1)).ok
    name, _, X_EG = grasp.held.parts[0]
    stick = dataclasses.replace(grasp.held, parts=((name, coal.Box(0.05, 0.05, 0.4), X_EG),))
    result = verify_trajectory(robot, [scenes[0], PhaseScene(scenes[1].world, stick)], standing(grasp.q, 1))
    assert not result.ok and ("attached/box1", "world/table/top") in result.pairs
    # after the place the box stands on the tray: lowering the open hand onto it collides there, but not while
    # the box is still held (the hand holds it, it is not an obstacle then); with 1 mm margins the box, not the
    # tray under it, is what the fingers meet first
    lowered = displaced_configuration(robot, place.q, np.array([0.0, 0.0, -0.06]))
    down = Trajectory(np.array([0.0, 1.0]), np.vstack([place.q, lowered]), np.zeros(2), np.full(2, 2))
    thin = Margins(base=1e-3, arm=1e-3)
    result = verify_trajectory(robot, scenes, down, thin)
    assert not result.ok and any("world/box1/shape" in pair for pair in result.pairs)
    held_down = Trajectory(down.times, down.q, down.gripper, np.full(2, 1))
    held_result = verify_trajectory(robot, scenes, held_down, thin)
    assert not any("world/box1/shape" in pair for pair in held_result.pairs)


def test_trajectory_helpers_against_hand_computed_values(robot):
    q = np.zeros((3, robot.nq))
    q[1, :2] = (3.0, 4.0)  # 5 m
    q[2, :2] = (3.0, 0.0)  # 4 m more
    q[2, 3] = 0.3  # arm lift 0.3 m in 4 s
    q[2, 2] = -0.2  # yaw
    trajectory = Trajectory(np.array([0.0, 25.0, 29.0]), q, np.array([1.2, 1.2, -0.05]), np.array([0, 0, 1]))
    assert trajectory.base_path_length() == pytest.approx(9.0)
    # steps: base 0.2 m/s, then 4 m / 4 s = 1 m/s (5 x the 0.2 m/s limit) beside lift 0.075 m/s and yaw 0.05 rad/s
    assert trajectory.max_velocity_ratio(robot) == pytest.approx(5.0)
    resampled = trajectory.resample(1.0)
    assert resampled.times[0] == 0.0 and resampled.times[-1] == 29.0
    np.testing.assert_allclose(np.diff(resampled.times), 1.0)
    np.testing.assert_allclose(resampled.q[10, :2], (1.2, 1.6))  # 10 s of 25 s along the first segment
    np.testing.assert_allclose(resampled.q[-1], q[-1])
    assert list(resampled.phase_index[:26]) == [0] * 26 and list(resampled.phase_index[26:]) == [1] * 4
    with pytest.raises(QueryError, match="times must increase strictly"):
        Trajectory(np.array([0.0, 0.0]), q[:2], np.zeros(2), np.zeros(2, int))
    with pytest.raises(QueryError, match="q holds non-finite values"):
        Trajectory(np.array([0.0, 1.0]), np.full((2, robot.nq), np.nan), np.zeros(2), np.zeros(2, int))
    with pytest.raises(QueryError, match="dt must be a positive number"):
        trajectory.resample(-1.0)


def test_bad_path_requests_raise_query_errors(robot, collision_model, pick_and_place):
    world, q_start, keyframes, _ = pick_and_place
    optimiser = PathOptimiser(robot, collision_model=collision_model)
    with pytest.raises(QueryError, match="init must be one of"):
        optimiser.solve(world, q_start, keyframes.keyframes, init="spline")
    with pytest.raises(QueryError, match="1 guidance paths for 2 phases"):
        optimiser.solve(world, q_start, keyframes.keyframes, guidance=[None])
    with pytest.raises(QueryError, match="window_steps must be an integer"):
        PathParams(steps=6, window_steps=3)


def base_at(robot, x, y, yaw):
    """The arm raised straight up (above every table): only the base's parts can touch the furniture."""
    q = np.zeros(robot.nq)
    q[:3] = (x, y, yaw)
    q[3] = 0.69
    return q


def test_the_floor_map_never_calls_a_colliding_base_drive_free(robot, collision_model, around_table):
    """FloorMap.free (planar discs against outlines) against coal at 1 cm steps on random drives near the table,
    the arm out of the way: 'free' must mean free; it may be cautious about a drive coal lets through, but
    rarely."""
    world = around_table[0]
    floor = FloorMap(collision_model, world)
    checker = robot.collision_checker(world.collision_geometries())
    rng = np.random.default_rng(0)
    agree = free_count = 0
    for _ in range(150):
        a = base_at(robot, *rng.uniform((-1.0, -1.4, -np.pi), (1.0, 1.4, np.pi)))
        b = base_at(robot, *(a[:3] + rng.uniform((-0.6, -0.6, -1.0), (0.6, 0.6, 1.0))))
        steps = max(2, int(np.ceil(np.max(np.abs(robot.difference(a, b)[:3])) / 0.01)))
        coal_free = checker.path_free(a, b, steps)
        if floor.free(a, b):
            assert coal_free, (a[:3], b[:3])
            free_count += 1
        agree += floor.free(a, b) == coal_free
    assert free_count > 20 and agree >= 0.9 * 150


def test_a_route_around_the_table_is_free_for_coal(robot, collision_model, around_table):
    world = around_table[0]
    floor = FloorMap(collision_model, world)
    start, goal = base_at(robot, -0.8, 0.0, 0.0), base_at(robot, 0.8, 0.0, np.pi)
    assert not floor.free(start, goal)  # straight through the table
    route = floor.route(start, goal, posture=start)
    assert route
    checker = robot.collision_checker(world.collision_geometries())
    rows = [start] + route + [goal]
    for a, b in zip(rows[:-1], rows[1:]):
        assert floor.free(a, b)
        assert checker.path_free(a, b, max(2, int(np.ceil(np.linalg.norm(b[:2] - a[:2]) / 0.01))))
    assert max(abs(q[1]) for q in route) > TABLE_HALF[1]  # it goes round an end of the table


def test_guidance_that_detours_to_the_graphs_far_end_is_cut_short(robot, collision_model, around_table):
    world = around_table[0]
    floor = FloorMap(collision_model, world)
    # along the table's -x side: the drive is direct, the graph's path went round to the far side and back
    start, goal = base_at(robot, -0.8, 0.0, -1.57), base_at(robot, -0.8, -1.3, -1.57)
    assert floor.free(start, goal)
    detour = [
        base_at(robot, -0.9, -1.3, 0.0),
        base_at(robot, 0.0, -1.35, 0.0),
        base_at(robot, 0.9, -1.2, 1.2),
        base_at(robot, 0.9, -0.5, 2.5),
    ]
    assert floor.shortcut(start, detour, goal) == []
    # to the far side the way round stays: at least one row of the guidance is kept, and the kept rows are free
    far = base_at(robot, 0.8, 0.0, np.pi)
    assert not floor.free(start, far)
    kept = floor.shortcut(start, detour, far)
    assert kept
    rows = [start] + kept + [far]
    assert all(floor.free(a, b) for a, b in zip(rows[:-1], rows[1:]))


def test_guidance_round_the_far_end_of_a_table_gives_way_to_the_shorter_grid_route(
    robot, collision_model, around_table
):
    """From the -x side to the +x side near the table's +y end, guidance round the -y end is free but 2.5x the
    drive round the +y end; the guess follows the grid route instead (sorting seed 13 drove 3.59 m where the
    straight-line start drove 2.63 m)."""
    world = around_table[0]
    floor = FloorMap(collision_model, world)
    optimiser = PathOptimiser(robot, collision_model=collision_model)
    scene = PhaseScene(world, None)
    start, goal = base_at(robot, -0.8, 0.6, 0.0), base_at(robot, 0.8, 0.6, np.pi)
    far_way = [base_at(robot, -0.8, -1.3, -0.8), base_at(robot, 0.8, -1.3, 0.8)]
    rows = [start, *far_way, goal]
    assert all(floor.free(a, b) for a, b in zip(rows[:-1], rows[1:]))

    def base_length(path):
        return sum(float(np.linalg.norm(b[:2] - a[:2])) for a, b in zip(path[:-1], path[1:]))

    via, note = optimiser._repaired(scene, start, far_way, goal)
    assert note == ""
    taken = [start, *via, goal]
    assert all(floor.free(a, b) for a, b in zip(taken[:-1], taken[1:]))
    assert base_length(taken) < 0.6 * base_length(rows)
    assert min(q[1] for q in via) > TABLE_HALF[1]  # round the +y end
    # guidance round the near end: whichever is kept is no longer than it
    near_way = [base_at(robot, -0.8, 1.25, 0.0), base_at(robot, 0.8, 1.25, np.pi)]
    via, _ = optimiser._repaired(scene, start, near_way, goal)
    assert base_length([start, *via, goal]) <= base_length([start, *near_way, goal]) + 1e-9


def test_a_shared_phase_cache_returns_the_solved_phases(robot, collision_model, pick_and_place, monkeypatch):
    world, q_start, keyframes, result = pick_and_place
    optimiser = PathOptimiser(robot, collision_model=collision_model)
    solved = []  # phases optimised: none for phases from the cache
    solve_phase = optimiser._solve_phase
    monkeypatch.setattr(optimiser, "_solve_phase", lambda *args: solved.append(args[0]) or solve_phase(*args))
    cache: dict = {}
    first = optimiser.solve(world, q_start, keyframes.keyframes, cache=cache)
    assert first.success, first.reason
    assert not any(report.cached for report in first.phases)
    assert len(solved) == len(keyframes.keyframes)
    again = optimiser.solve(world, q_start, keyframes.keyframes, cache=cache)
    assert len(solved) == len(keyframes.keyframes)
    assert all(report.cached for report in again.phases)
    np.testing.assert_array_equal(again.trajectory.q, first.trajectory.q)
    # another initialisation is another phase
    other = optimiser.solve(world, q_start, keyframes.keyframes, init="linear", cache=cache)
    assert not any(report.cached for report in other.phases)


def test_without_guess_acceptance_every_phase_is_optimised_and_still_verified(robot, collision_model, pick_and_place):
    world, q_start, keyframes, _ = pick_and_place
    optimiser = PathOptimiser(robot, PathParams(accept_valid_guess=False), collision_model)
    result = optimiser.solve(world, q_start, keyframes.keyframes)
    assert result.success, result.reason
    assert all(report.status == "Solve_Succeeded" and report.rounds >= 1 for report in result.phases)
    assert verify_trajectory(robot, phase_scenes(world, keyframes.keyframes), result.trajectory).ok


def drawer_pull_keyframes(robot, collision_model):
    """(world, start, keyframes) of a generated table-clearing world's drawer taken by its knob and pulled open."""
    world = generate_table_clearing(2)
    q_start = robot.home.copy()
    q_start[:3] = world.robot_start
    keyframes = SwitchOptimiser(robot, collision_model=collision_model).solve(
        world,
        [Switch("grasp_knob", "drawer", None), Switch("open_drawer", "drawer", None)],
        q_start,
        np.random.default_rng(0),
    )
    assert keyframes.success, keyframes.reason
    return world, q_start, keyframes


def test_a_drawer_is_pulled_with_the_palm_on_its_axis(robot, collision_model):
    world, q_start, keyframes = drawer_pull_keyframes(robot, collision_model)
    params = PathParams()
    result = PathOptimiser(robot, params, collision_model).solve(world, q_start, keyframes.keyframes)
    assert result.success, result.reason
    trajectory = result.trajectory
    pull = trajectory.q[trajectory.phase_slice(1)]
    start, end = (robot.frame_pose(q) for q in (pull[0], pull[-1]))
    axis = np.asarray(world.drawers["drawer"].axis_W, float)
    np.testing.assert_allclose(end[:3, 3] - start[:3, 3], world.drawers["drawer"].max_opening * axis, atol=2e-3)
    for q in pull:
        X = robot.frame_pose(q)
        offset = X[:3, 3] - start[:3, 3]
        assert np.linalg.norm(offset - (offset @ axis) * axis) <= params.drawer_line_tolerance + 1e-4
        assert (
            np.arccos(np.clip((np.trace(start[:3, :3].T @ X[:3, :3]) - 1) / 2, -1, 1))
            <= 0.1 * params.orientation_tolerance * math.sqrt(3) + 1e-4
        )
    assert verify_trajectory(robot, phase_scenes(world, keyframes.keyframes), trajectory).ok


def test_a_passage_too_narrow_for_the_base_margin_has_no_floor_route_and_is_named(robot, collision_model):
    """Two walls leave a 0.62 m gap: the base's outline (radius 0.265 m at the home posture) fits through, with the
    4 cm base margin on both sides it does not. The floor map finds no route keeping the margin and names the
    walls; without the margin it finds one."""

    def wall(name, y):
        return {
            "name": name,
            "kind": "wall",
            "pose": {"xyz": [0.0, y, 0.0], "rpy": [0, 0, 0]},
            "size": [0.4, 0.94, 1.0],
            "colour": "white",
        }

    world = world_from_dict(
        {
            "name": "passage",
            "workspace": {"min": [-2.0, -1.25, 0.0], "max": [2.0, 1.25, 2.0]},
            "robot_start": {"x": -1.5, "y": 0.0, "yaw": 0.0},
            "regions": [{"name": "above", "min": [1.4, -0.3, 0.75], "max": [1.8, 0.3, 1.0]}],
            "bodies": [
                wall("wall1", 0.78),
                wall("wall2", -0.78),
                table("table", (1.6, 0.0), (0.4, 0.6, 0.7)),
                box("box1", (1.6, 0.0, 0.75)),
            ],
            "goal": [["on", "box1", "table"]],
        },
        "passage",
    )
    q_a, q_b = robot.home.copy(), robot.home.copy()
    q_a[:2], q_b[:2] = (-1.5, 0.0), (1.0, 0.0)
    kept = FloorMap(collision_model, world, margin=Margins().base)
    assert kept.route(q_a, q_b) is None
    assert kept.narrow_passage(q_a, q_b) == ["wall1", "wall2"]
    assert FloorMap(collision_model, world).route(q_a, q_b) is not None
