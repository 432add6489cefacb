"""The reachability graph on the real HSR model in a generated world, checked independently in pybullet."""

from __future__ import annotations

import numpy as np
import pytest
from robot_helpers import CONTACT_TOLERANCE, HSRB_CONFIG, REPO, load_in_pybullet

import rlgp_reachability_srv.reachability_graph as graph_module
from rlgp_bringup_scripts.pybullet_scene import load_into_pybullet
from rlgp_core.errors import QueryError
from rlgp_core.robot_model import load_robot
from rlgp_core.scenes import generate
from rlgp_core.world import load_world
from rlgp_reachability_srv.reachability_graph import GraphParams, ReachabilityGraph
from rlgp_reachability_srv.robot_geometry import RobotGraphGeometry

WORLD = REPO / "ros_ws/src/rlgp_description/config/worlds/sorting.yaml"


@pytest.fixture(scope="module")
def robot_world_graph():
    robot, world = load_robot(HSRB_CONFIG), load_world(WORLD)
    graph = ReachabilityGraph(RobotGraphGeometry(robot, world), GraphParams(n_nodes=120, seed=3))
    graph.build()
    return robot, world, graph


def _static_pybullet_scene(robot, world, tmp_path):
    simulated = load_in_pybullet(robot, tmp_path)
    scene = load_into_pybullet(world, simulated.client)
    static_ids = [body_id for name, body_id in scene.body_ids.items() if not world.bodies[name].movable]
    return simulated, static_ids


def test_every_node_is_within_ik_tolerance_and_collision_free(robot_world_graph):
    robot, world, graph = robot_world_graph
    geometry = graph.geometry
    for node_id in graph.node_ids():
        node = graph.node(node_id)
        assert np.linalg.norm(robot.ee_position(node.q) - node.x) <= geometry.ik.params.position_tolerance
        assert robot.within_limits(node.q)
        assert not geometry.checker.in_collision(node.q)
        assert world.point_in_obstacle(node.x, include_objects=False) is None


def test_edge_costs_follow_eq3(robot_world_graph):
    robot, _, graph = robot_world_graph
    p = graph.params
    for (i, j), edge in list(graph.edges().items())[:200]:
        a, b = graph.node(i), graph.node(j)
        expected = p.w_x * np.linalg.norm(a.x - b.x) + p.w_q * robot.distance(a.q, b.q) + p.w_c * (a.cost + b.cost)
        assert edge.cost == pytest.approx(expected, rel=1e-9)


def test_paths_between_the_tables_are_collision_free_in_pybullet(robot_world_graph, tmp_path):
    robot, world, graph = robot_world_graph
    objects = [body.X_WB[:3, 3] for body in world.objects()]
    tray = world.trays()[0]
    above_tray = tray.X_WB[:3, 3].copy()
    above_tray[2] = world.surface_height(tray.name) + 0.15
    simulated, static_ids = _static_pybullet_scene(robot, world, tmp_path)
    try:
        for goal in objects[:2]:
            result = graph.query(above_tray, goal)
            assert np.linalg.norm(robot.ee_position(result.configurations[-1]) - goal) < 3e-3
            assert np.linalg.norm(robot.ee_position(result.configurations[0]) - above_tray) < 3e-3
            checked = 0
            for q1, q2 in zip(result.configurations[:-1], result.configurations[1:]):
                # fine resolution: no joint moves more than 1 cm / 0.02 rad between two checks
                steps = max(1, int(np.ceil(np.max(np.abs(robot.difference(q1, q2))) / 0.01)))
                for q in robot.interpolate(q1, q2, steps):
                    simulated.set_joints(robot.full_joint_values(q))
                    assert simulated.world_distance(static_ids, 0.05) > -CONTACT_TOLERANCE, q
                    checked += 1
            assert checked > 10
    finally:
        simulated.close()


def test_reversed_query_hits_the_library_and_returns_the_reversed_path(robot_world_graph):
    _, world, graph = robot_world_graph
    a, b = (body.X_WB[:3, 3] for body in world.objects()[:2])
    forward = graph.query(a, b)
    backward = graph.query(b, a)
    assert backward.from_library
    np.testing.assert_allclose(backward.configurations, forward.configurations[::-1])
    assert backward.cost == forward.cost


def test_bad_query_points_are_rejected_and_leave_the_graph_unchanged(robot_world_graph):
    _, world, graph = robot_world_graph
    before = graph.stats()
    good = world.objects()[0].X_WB[:3, 3]
    table = world.tables()[0]
    inside_table = table.X_WB[:3, 3].copy()
    inside_table[2] = world.surface_height(table.name) - 0.02
    for bad, words in (([np.nan, 0.0, 0.8], "finite"), ([40.0, 0.0, 0.8], "workspace"), (inside_table, "inside")):
        with pytest.raises(QueryError, match=words):
            graph.query(bad, good)
    after = graph.stats()
    assert (after.nodes, after.edges, after.library_size) == (before.nodes, before.edges, before.library_size)


@pytest.mark.parametrize("rounds, reachable", [(graph_module.ENDPOINT_IK_ROUNDS, True), (1, False)])
def test_a_box_reachable_from_one_side_of_a_table_only_is_not_declared_unreachable(monkeypatch, rounds, reachable):
    """Generated sorting world, seed 30 (the benchmark's failing case before the retry rounds): box_green2 stands
    0.32 m in from the table's edge, reachable over the table from that side alone. With the default retry rounds
    the query from the start finds it and its last configuration reaches the box (pinocchio FK); with one
    round (the old behaviour) the same seeded query declared it unreachable, so the test can tell the two apart."""
    monkeypatch.setattr(graph_module, "ENDPOINT_IK_ROUNDS", rounds)
    robot = load_robot(HSRB_CONFIG)
    world = generate("sorting", 30, n_colours=2, n_objects=2)
    graph = ReachabilityGraph(RobotGraphGeometry(robot, world), GraphParams())
    graph.build()
    start = robot.home.copy()
    start[:3] = world.robot_start
    box = world.bodies["box_green2"].X_WB[:3, 3]
    graph.query(robot.ee_position(start), world.bodies["box_red1"].X_WB[:3, 3])  # the search's first query
    if not reachable:
        with pytest.raises(QueryError, match="unreachable"):
            graph.query(robot.ee_position(start), box)
        return
    result = graph.query(robot.ee_position(start), box)
    assert np.linalg.norm(robot.ee_position(result.configurations[-1]) - box) < 2e-3


@pytest.mark.parametrize("placements", [1, GraphParams().endpoint_placements])
def test_a_tray_reached_over_its_table_is_priced_from_the_near_side(placements):
    """sorting.yaml, graph seed 0: the point above tray_yellow once got a single IK solution with the base at
    (1.31, -2.64), behind table2, so the 2.45 m move from box_yellow4 to it was priced around the table (19.0) above
    the longer move to tray_blue (13.2), and the plan parked box_yellow4 in tray_blue. With several base placements
    per end point the path ends on the robot's side of table2 and the nearer tray is the cheaper one; one placement
    (the old behaviour) still shows the far side, so the test tells the two apart."""
    robot, world = load_robot(HSRB_CONFIG), load_world(WORLD)
    graph = ReachabilityGraph(RobotGraphGeometry(robot, world), GraphParams(seed=0, endpoint_placements=placements))
    graph.build()
    grasp = world.bodies["box_yellow4"].X_WB[:3, 3] + (0.0, 0.0, 0.08)

    def above(tray: str) -> np.ndarray:
        centre = world.bodies[tray].X_WB[:3, 3]
        return np.array([centre[0], centre[1], world.surface_height(tray) + 0.15])

    to_yellow, to_blue = graph.query(grasp, above("tray_yellow")), graph.query(grasp, above("tray_blue"))
    table_centre_y = world.bodies["table2"].X_WB[1, 3]
    base_y = to_yellow.configurations[-1][1]
    assert np.linalg.norm(robot.ee_position(to_yellow.configurations[-1]) - above("tray_yellow")) < 2e-3
    if placements == 1:
        assert base_y < table_centre_y and to_yellow.cost > to_blue.cost
    else:
        assert base_y > table_centre_y and to_yellow.cost < to_blue.cost


def test_each_query_end_gets_several_base_placements_apart_and_collision_free(robot_world_graph):
    robot, world, graph = robot_world_graph
    start = world.bodies["box_yellow4"].X_WB[:3, 3] + (0.0, 0.0, 0.08)
    tray = world.bodies["tray_red"].X_WB[:3, 3]
    goal = np.array([tray[0], tray[1], world.surface_height("tray_red") + 0.15])
    graph.query(start, goal)
    params, geometry = graph.params, graph.geometry
    for point in (start, goal):
        placements = [
            graph.node(i)
            for i in graph.node_ids()
            if np.linalg.norm(graph.node(i).x - point) <= params.library_resolution
        ]
        assert 2 <= len(placements) <= params.endpoint_placements
        bases = np.array([node.q[:2] for node in placements])
        gaps = np.linalg.norm(bases[:, None] - bases[None], axis=2)[np.triu_indices(len(bases), 1)]
        assert np.all(gaps >= params.endpoint_separation)
        for node in placements:
            assert np.linalg.norm(robot.ee_position(node.q) - point) <= geometry.ik.params.position_tolerance
            assert not geometry.checker.in_collision(node.q)
