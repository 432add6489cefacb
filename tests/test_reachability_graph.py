"""Behaviour of the reachability graph (paper Sec. IV) on a toy point robot with a wrapping yaw."""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from toy_geometry import (
    WORKSPACE,
    Box,
    ToyGeometry,
    add_hollow_box,
    path_collides,
    table_world,
    toy_configuration,
    toy_ik_cost,
)

from rlgp_core.errors import ConfigError, QueryError
from rlgp_reachability_srv.reachability_graph import GraphNode, GraphParams, ReachabilityGraph

PARAMS = GraphParams(n_nodes=150, k=8, interpolation_steps=50, seed=3)
START = np.array([-0.8, -0.6, 0.5])
GOAL_BEHIND_WALL = np.array([0.8, -0.6, 0.5])

WORKSPACE_CENTRE = (WORKSPACE.lo + WORKSPACE.hi) / 2

pytestmark = pytest.mark.timeout(60)


class RecordingToyGeometry(ToyGeometry):
    """Toy geometry that remembers every IK solution it hands out."""

    def __init__(self, regions: list[Box]) -> None:
        super().__init__(regions=regions)
        self.solutions = []

    def solve_ik(self, x, rng, q_hint=None):
        solution = super().solve_ik(x, rng, q_hint)
        if solution is not None:
            self.solutions.append(solution)
        return solution


def built(geometry: ToyGeometry, params: GraphParams = PARAMS) -> ReachabilityGraph:
    graph = ReachabilityGraph(geometry, params)
    graph.build()
    return graph


def eq3_cost(params: GraphParams, a: GraphNode, b: GraphNode) -> float:
    """Eq. 3 recomputed here: the yaw difference wrapped through the complex exponential."""
    yaw_step = np.angle(np.exp(1j * (b.q[3] - a.q[3])))
    config_step = math.hypot(float(np.linalg.norm(b.q[:3] - a.q[:3])), float(yaw_step))
    return params.w_x * float(np.linalg.norm(a.x - b.x)) + params.w_q * config_step + params.w_c * (a.cost + b.cost)


def assert_graph_invariants(graph: ReachabilityGraph, geometry: ToyGeometry, params: GraphParams) -> None:
    ids = set(graph.node_ids())
    for i in ids:
        node = graph.node(i)
        assert geometry.in_regions(node.x) and not geometry.in_obstacle(node.x)
        np.testing.assert_allclose(node.q, toy_configuration(node.x), atol=1e-12)
        assert node.cost == pytest.approx(toy_ik_cost(node.x), abs=1e-12)
    edges = graph.edges()
    degree = dict.fromkeys(ids, 0)
    for (i, j), edge in edges.items():
        assert i < j and i in ids and j in ids
        assert edge.cost == pytest.approx(eq3_cost(params, graph.node(i), graph.node(j)), rel=1e-12)
        degree[i] += 1
        degree[j] += 1
    assert min(degree.values()) >= 1, "a node without edges stayed in the graph"
    assert not graph.removed_edges() & set(edges)


def graph_meaning(graph: ReachabilityGraph) -> tuple:
    """What a failed query must not change: nodes, edges with their flags, removed edges, library."""
    stats = graph.stats()
    return (
        graph.node_ids(),
        graph.edges(),
        graph.removed_edges(),
        stats.enhanced_nodes,
        stats.replaced_nodes,
        stats.dropped_nodes,
        [key for key, _ in graph.library.entries()],
    )


def scipy_shortest_cost(graph: ReachabilityGraph, start: int, goal: int, checked_only: bool) -> float:
    size = max(graph.node_ids()) + 1
    rows, cols, weights = [], [], []
    for (i, j), edge in graph.edges().items():
        if edge.checked or not checked_only:
            rows += [i, j]
            cols += [j, i]
            weights += [edge.cost, edge.cost]
    matrix = csr_matrix((weights, (rows, cols)), shape=(size, size))
    return float(dijkstra(matrix, directed=False, indices=start)[goal])


# ---------------------------------------------------------------------------------------- parameters
@pytest.mark.parametrize(
    "field, value",
    [
        ("n_nodes", 1),
        ("k", 0),
        ("k", True),
        ("attach_edges", 0),
        ("w_x", -1.0),
        ("w_q", float("nan")),
        ("w_c", float("inf")),
        ("interpolation_steps", 0),
        ("bridge_pairs", 0),
        ("enhance_rounds", 0),
        ("enhance_samples", 0),
        ("enhance_sigma", 0.0),
        ("enhance_shrink", 1.5),
        ("enhance_shrink", 0.0),
        ("max_replans", 0),
        ("max_sample_attempts", 10),
        ("seed", -1),
        ("seed", 1.5),
        ("library_resolution", 0.0),
        ("library_resolution", -1e-3),
        ("endpoint_placements", 0),
        ("endpoint_separation", -0.1),
    ],
)
def test_params_out_of_range_raise_config_error_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        GraphParams(**{field: value})


def test_params_from_mapping_names_the_source_and_the_valid_keys():
    assert GraphParams.from_mapping({"k": 4, "w_q": 0.5}, "graph.yaml") == GraphParams(k=4, w_q=0.5)
    with pytest.raises(ConfigError, match=r"graph\.yaml.*unknown.*n_neighbours.*valid.*'k'"):
        GraphParams.from_mapping({"n_neighbours": 4}, "graph.yaml")
    with pytest.raises(ConfigError, match=r"graph\.yaml.*enhance_sigma"):
        GraphParams.from_mapping({"enhance_sigma": -1.0}, "graph.yaml")


def test_all_zero_weights_are_rejected():
    with pytest.raises(ConfigError, match="w_x, w_q, w_c"):
        GraphParams(w_x=0.0, w_q=0.0, w_c=0.0)


# ---------------------------------------------------------------------------------------- constructRG
def test_build_keeps_n_nodes_ik_validated_nodes_inside_the_regions():
    geometry = table_world()
    graph = ReachabilityGraph(geometry, PARAMS)
    report = graph.build()
    assert len(graph.node_ids()) == PARAMS.n_nodes
    assert_graph_invariants(graph, geometry, PARAMS)
    # The table and wall hold about 9 % of the workspace volume, so some samples must have been rejected.
    assert report.attempts == PARAMS.n_nodes + sum(report.rejections.values())
    assert sum(report.rejections.values()) > 0 and report.build_time_s > 0.0
    assert graph.stats().build == report


def test_build_links_each_node_to_its_k_nearest_neighbours_lazily_with_eq3_costs():
    graph = built(table_world())
    ids = graph.node_ids()
    points = np.stack([graph.node(i).x for i in ids])
    distances = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    expected = set()
    for row, i in enumerate(ids):
        for column in np.argsort(distances[row])[1 : PARAMS.k + 1]:
            j = ids[column]
            expected.add((min(i, j), max(i, j)))
    edges = graph.edges()
    assert set(edges) == expected
    assert not any(edge.checked for edge in edges.values()), "constructRG must not collision-check edges"
    for (i, j), edge in edges.items():
        assert edge.cost == pytest.approx(eq3_cost(PARAMS, graph.node(i), graph.node(j)), rel=1e-12)
    degree = np.bincount(np.array(list(edges)).ravel(), minlength=len(ids))
    assert degree.min() >= PARAMS.k
    # Some edges cross the yaw seam at +-pi, so the wrapped C-space distance is really exercised.
    yaw_jumps = [abs(graph.node(i).q[3] - graph.node(j).q[3]) for i, j in edges]
    assert max(yaw_jumps) > math.pi


def test_distant_regions_are_joined_into_one_component_by_their_closest_pairs():
    left, right = Box.of((-1.0, -0.4, 0.5), (-0.6, 0.4, 0.9)), Box.of((0.6, -0.4, 0.5), (1.0, 0.4, 0.9))
    geometry = ToyGeometry(regions=[left, right])
    params = dataclasses.replace(PARAMS, n_nodes=100, k=4)
    graph = built(geometry, params)
    side = {i: graph.node(i).x[0] > 0 for i in graph.node_ids()}
    crossing = {e for e in graph.edges() if side[e[0]] != side[e[1]]}
    # Independently: the k closest left-right pairs.
    ids = graph.node_ids()
    pairs = sorted(
        (
            (np.linalg.norm(graph.node(i).x - graph.node(j).x), min(i, j), max(i, j))
            for i in ids
            for j in ids
            if not side[i] and side[j]
        )
    )
    assert crossing == {(i, j) for _, i, j in pairs[: params.k]}
    assert len(graph.connected_components()) == 1 and not any(e.checked for e in graph.edges().values())
    result = graph.query((-0.8, 0.0, 0.7), (0.8, 0.0, 0.7))
    np.testing.assert_allclose(result.points[[0, -1]], [(-0.8, 0.0, 0.7), (0.8, 0.0, 0.7)])


def two_rooms_with_a_window() -> ToyGeometry:
    """Two regions split by a wall at x = 0 with a 12 cm square window at (y, z) = (0, 0.8)."""
    geometry = ToyGeometry(
        regions=[Box.of((-0.6, -0.3, 0.5), (-0.05, 0.3, 1.1)), Box.of((0.05, -0.3, 0.5), (0.6, 0.3, 1.1))]
    )
    w = 0.06
    for lo, hi in [
        ((-0.03, -1, 0.3), (0.03, -w, 1.2)),
        ((-0.03, w, 0.3), (0.03, 1, 1.2)),
        ((-0.03, -w, 0.3), (0.03, w, 0.8 - w)),
        ((-0.03, -w, 0.8 + w), (0.03, w, 1.2)),
    ]:
        geometry.add_obstacle(lo, hi)
    return geometry


@pytest.mark.parametrize("bridge_pairs, seed, enhanced", [(100, 7, False), (6, 1, True)])
def test_a_graph_split_by_removed_edges_is_rejoined_through_the_window(bridge_pairs, seed, enhanced):
    geometry = two_rooms_with_a_window()
    params = dataclasses.replace(PARAMS, n_nodes=120, k=6, seed=seed, enhance_samples=20, bridge_pairs=bridge_pairs)
    graph = built(geometry, params)
    joins = {e for e in graph.edges() if (graph.node(e[0]).x[0] > 0) != (graph.node(e[1]).x[0] > 0)}

    result = graph.query((-0.5, 0.1, 0.6), (0.5, -0.1, 1.0))

    assert joins <= graph.removed_edges(), "test setup: every lazy join edge hits the wall"
    assert not path_collides(result.points, geometry.obstacles)
    assert (graph.stats().enhanced_nodes > 0) == enhanced  # closest pairs suffice, or the gap is enhanced
    assert len(graph.connected_components()) == 1


def test_build_fails_clearly_when_the_regions_are_unreachable():
    geometry = ToyGeometry(regions=[WORKSPACE], obstacles=[Box.of((-2, -2, 0), (2, 2, 2))])
    graph = ReachabilityGraph(geometry, dataclasses.replace(PARAMS, max_sample_attempts=500))
    with pytest.raises(ConfigError, match=r"0 of n_nodes=150.*max_sample_attempts=500"):
        graph.build()


def test_query_before_build_raises():
    with pytest.raises(QueryError, match="build"):
        ReachabilityGraph(table_world(), PARAMS).query(START, GOAL_BEHIND_WALL)


# ---------------------------------------------------------------------------------------- queries
def test_query_returns_collision_free_shortest_path_between_the_two_points():
    geometry = table_world()
    graph = built(geometry)
    nodes_before = len(graph.node_ids())
    result = graph.query(START, GOAL_BEHIND_WALL)

    assert not result.from_library
    np.testing.assert_allclose(result.configurations[0], toy_configuration(START))
    np.testing.assert_allclose(result.configurations[-1], toy_configuration(GOAL_BEHIND_WALL))
    np.testing.assert_allclose(result.points[-1], GOAL_BEHIND_WALL)
    assert not path_collides(result.points, geometry.obstacles), "exact segment test found a collision"
    assert max(p[1] for p in result.points) > 0.5, "the path must go around the wall's open end"

    edges = graph.edges()
    path_edges = [(min(u, v), max(u, v)) for u, v in zip(result.node_ids, result.node_ids[1:])]
    assert all(edges[e].checked for e in path_edges)
    independent = sum(eq3_cost(PARAMS, graph.node(u), graph.node(v)) for u, v in path_edges)
    assert result.cost == pytest.approx(independent, rel=1e-12)
    start, goal = result.node_ids[0], result.node_ids[-1]
    assert result.cost == pytest.approx(scipy_shortest_cost(graph, start, goal, checked_only=False), rel=1e-12)
    assert result.cost == pytest.approx(scipy_shortest_cost(graph, start, goal, checked_only=True), rel=1e-12)

    stats = graph.stats()
    assert stats.removed_edges > 0, "lazy edges through the wall must have been found and removed"
    assert stats.nodes == nodes_before + 2 and {start, goal} <= set(graph.node_ids())
    assert_graph_invariants(graph, geometry, PARAMS)


def test_reversed_and_noisy_queries_are_answered_from_the_library():
    graph = built(table_world())
    forward = graph.query(START, GOAL_BEHIND_WALL)
    checks = graph.stats().edge_checks

    backward = graph.query(GOAL_BEHIND_WALL, START)
    assert backward.from_library and backward.cost == forward.cost
    np.testing.assert_array_equal(backward.configurations, forward.configurations[::-1])
    np.testing.assert_array_equal(backward.points, forward.points[::-1])
    assert backward.node_ids == forward.node_ids[::-1]

    noisy = graph.query(START + 1e-7, GOAL_BEHIND_WALL - 1e-7)
    assert noisy.from_library and noisy.node_ids == forward.node_ids

    stats = graph.stats()
    assert stats.edge_checks == checks and stats.library_hits == 2 and stats.library_size == 1
    assert stats.queries == 3


def test_same_point_query_is_one_configuration_at_zero_cost():
    graph = built(table_world())
    fresh = graph.query(START, START + 1e-7)
    assert fresh.cost == 0.0 and fresh.configurations.shape == (1, 4)
    np.testing.assert_allclose(fresh.configurations[0], toy_configuration(START))
    node = graph.node_ids()[5]
    at_node = graph.query(graph.node(node).x, graph.node(node).x)
    assert at_node.cost == 0.0 and at_node.node_ids == (node,)


def test_a_query_node_is_linked_to_its_nearest_free_neighbours_up_to_attach_edges():
    geometry = table_world()
    params = dataclasses.replace(PARAMS, attach_edges=3)
    graph = built(geometry, params)
    before = graph.node_ids()
    result = graph.query(START, GOAL_BEHIND_WALL)
    for end, point in ((result.node_ids[0], START), (result.node_ids[-1], GOAL_BEHIND_WALL)):
        by_distance = sorted(before, key=lambda i: np.linalg.norm(graph.node(i).x - point))[: params.k]
        free = [i for i in by_distance if not path_collides(np.stack([point, graph.node(i).x]), geometry.obstacles)]
        linked = {j for e in graph.edges() if end in e for j in e if j != end}
        assert linked == set(free[: params.attach_edges])
        assert all(graph.edges()[(min(end, j), max(end, j))].checked for j in linked)


def test_a_repeated_end_point_reuses_its_query_node():
    graph = built(table_world())
    first = graph.query(START, GOAL_BEHIND_WALL)
    nodes = len(graph.node_ids())
    other = np.array([-0.7, 0.8, 0.9])
    second = graph.query(GOAL_BEHIND_WALL, other)
    assert second.node_ids[0] == first.node_ids[-1]
    assert len(graph.node_ids()) == nodes + 1 + graph.stats().enhanced_nodes


class TwoPlacementToyGeometry(ToyGeometry):
    """Query ends get a second configuration at the same point with the yaw turned by 2.5 rad: another "base
    placement", dearer to reach by Eq. 3's w_q term from some neighbours and cheaper from others."""

    def solve_ik_placements(self, x, rng, count, min_separation, q_hint=None):
        solutions = super().solve_ik_placements(x, rng, count, min_separation, q_hint)
        if solutions and count > 1:
            turned = solutions[0].q.copy()
            turned[3] = (turned[3] + 2.5 + math.pi) % (2 * math.pi) - math.pi
            solutions.append(dataclasses.replace(solutions[0], q=turned))
        return solutions


@pytest.mark.parametrize("placements", [1, 2])
def test_a_query_costs_the_least_over_the_base_placements_of_its_ends(placements):
    geometry = TwoPlacementToyGeometry(regions=table_world().regions, obstacles=table_world().obstacles)
    params = dataclasses.replace(PARAMS, endpoint_placements=placements)
    graph = built(geometry, params)
    result = graph.query(START, GOAL_BEHIND_WALL)
    ends = [
        [i for i in graph.node_ids() if np.linalg.norm(graph.node(i).x - point) < 1e-9]
        for point in (START, GOAL_BEHIND_WALL)
    ]
    assert [len(nodes) for nodes in ends] == [placements, placements]
    assert result.node_ids[0] in ends[0] and result.node_ids[-1] in ends[1]
    independent = min(scipy_shortest_cost(graph, s, g, checked_only=False) for s in ends[0] for g in ends[1])
    assert result.cost == pytest.approx(independent, rel=1e-12)
    assert not path_collides(result.points, geometry.obstacles)
    again = graph.query(GOAL_BEHIND_WALL, np.array([-0.7, 0.8, 0.9]))
    assert again.node_ids[0] in ends[1], "a repeated end point reuses its placements"


def test_an_edge_blocked_by_a_new_obstacle_is_removed_and_the_query_replans():
    geometry = table_world()
    graph = built(geometry)
    before = graph.query(START, GOAL_BEHIND_WALL)
    middle = len(before.node_ids) // 2
    u, v = before.node_ids[middle], before.node_ids[middle + 1]
    centre = (graph.node(u).x + graph.node(v).x) / 2
    block = geometry.add_obstacle(tuple(centre - 0.03), tuple(centre + 0.03))
    assert not any(block.contains(graph.node(i).x) for i in graph.node_ids()), "test setup: block holds no node"

    assert graph.invalidate_for_world_change(geometry.node_valid) == 0
    assert len(graph.library) == 0 and graph.stats().checked_edges == 0
    after = graph.query(START, GOAL_BEHIND_WALL)

    assert not after.from_library
    assert (min(u, v), max(u, v)) in graph.removed_edges()
    assert (u, v) not in set(zip(after.node_ids, after.node_ids[1:]))
    assert not path_collides(after.points, geometry.obstacles)
    assert after.cost > before.cost  # the old path was the shortest and is now blocked
    assert_graph_invariants(graph, geometry, PARAMS)


def test_a_goal_in_a_pocket_with_a_narrow_opening_is_connected_by_enhancement():
    geometry = table_world()
    pocket_centre = np.array([-0.3, 0.6, 0.8])
    add_hollow_box(geometry, pocket_centre, half_size=0.1, thickness=0.04, hole_half_size=0.04)
    params = dataclasses.replace(PARAMS, enhance_samples=30)
    graph = built(geometry, params)
    inside = [i for i in graph.node_ids() if np.all(np.abs(graph.node(i).x - pocket_centre) < 0.1)]
    assert not inside, "test setup: no graph node inside the pocket"
    built_nodes = set(graph.node_ids())

    result = graph.query(START, pocket_centre)

    added = set(graph.node_ids()) - built_nodes - {result.node_ids[0], result.node_ids[-1]}
    assert graph.stats().enhanced_nodes == len(added) > 0
    assert all(edge.checked for e, edge in graph.edges().items() if set(e) & added), "enhancement checks its edges"
    np.testing.assert_allclose(result.points[-1], pocket_centre)
    assert not path_collides(result.points, geometry.obstacles)
    assert_graph_invariants(graph, geometry, params)
    assert len(graph.connected_components()) == 1


def test_an_isolated_node_is_replaced_by_the_lowest_cost_connecting_sample():
    geometry = RecordingToyGeometry(regions=[WORKSPACE])
    params = dataclasses.replace(PARAMS, enhance_rounds=1, enhance_samples=20)
    graph = built(geometry, params)
    centre_node = min(graph.node_ids(), key=lambda i: np.linalg.norm(graph.node(i).x - WORKSPACE_CENTRE))
    x = graph.node(centre_node).x
    edges_of_node = [e for e in graph.edges() if centre_node in e]
    nearest = min(np.linalg.norm(graph.node(j).x - x) for e in edges_of_node for j in e if j != centre_node)
    cage = add_hollow_box(geometry, x, half_size=0.3 * nearest, thickness=0.03)
    assert graph.invalidate_for_world_change(geometry.node_valid) == 0, "test setup: the cage holds no node"

    geometry.solutions.clear()
    removed = graph.verify_edges([centre_node])

    assert removed == len(edges_of_node)
    assert centre_node not in graph.node_ids()
    assert graph.stats().replaced_nodes == 1
    replacement = max(graph.node_ids())
    others = [i for i in graph.node_ids() if i != replacement]
    # Independently: which recorded samples have a collision-free segment to one of their k nearest nodes.
    connecting_costs = []
    for solution in geometry.solutions:
        nearest_ids = sorted(others, key=lambda i: np.linalg.norm(graph.node(i).x - solution.x))[: params.k]
        if any(not path_collides(np.stack([solution.x, graph.node(i).x]), cage) for i in nearest_ids):
            connecting_costs.append(solution.cost)
    assert graph.node(replacement).cost == pytest.approx(min(connecting_costs))
    assert all(edge.checked for e, edge in graph.edges().items() if replacement in e)
    assert len(graph.connected_components()) == 1
    assert_graph_invariants(graph, geometry, params)


def test_a_path_node_that_loses_all_its_edges_is_replaced_during_the_query():
    # In a thin corridor with k = 2 most nodes have exactly two edges, both on the end-to-end path.
    geometry = ToyGeometry(regions=[Box.of((-1.0, -0.1, 0.5), (1.0, 0.1, 0.7))])
    params = dataclasses.replace(PARAMS, n_nodes=60, k=2)
    graph = built(geometry, params)
    start, goal = np.array([-0.95, 0.0, 0.6]), np.array([0.95, 0.0, 0.6])
    before = graph.query(start, goal)
    degree = {i: sum(i in e for e in graph.edges()) for i in graph.node_ids()}
    node = next(i for i in before.node_ids[len(before.node_ids) // 2 : -1] if degree[i] == 2)
    x = graph.node(node).x
    nearest = min(np.linalg.norm(graph.node(j).x - x) for e in graph.edges() if node in e for j in e if j != node)
    add_hollow_box(geometry, x, half_size=0.3 * nearest, thickness=0.01)
    assert graph.invalidate_for_world_change(geometry.node_valid) == 0, "test setup: the cage holds no node"

    after = graph.query(start, goal)

    stats = graph.stats()
    assert stats.replaced_nodes == 1 and node not in graph.node_ids() and node not in after.node_ids
    assert not path_collides(after.points, geometry.obstacles)
    assert len(graph.connected_components()) == 1
    assert_graph_invariants(graph, geometry, params)


def test_concurrent_queries_give_the_serial_answers_and_keep_the_graph_consistent():
    serial_graph, concurrent_graph = built(table_world()), built(table_world())
    rng = np.random.default_rng(7)
    ids = serial_graph.node_ids()
    chosen = rng.choice(len(ids), size=(10, 2), replace=False)
    pairs = [(serial_graph.node(ids[a]).x, serial_graph.node(ids[b]).x) for a, b in chosen]
    pairs += [(b, a) for a, b in pairs]  # reversed duplicates exercise the library under contention

    serial = [serial_graph.query(a, b) for a, b in pairs]
    # Precondition for order-independent answers: the queries added no node (all ends are graph nodes).
    assert serial_graph.stats().nodes == PARAMS.n_nodes and serial_graph.stats().enhanced_nodes == 0

    def run(order):
        return [(i, concurrent_graph.query(*pairs[i])) for i in order]

    orders = [np.random.default_rng(seed).permutation(len(pairs)) for seed in range(8)]
    with ThreadPoolExecutor(max_workers=8) as pool:
        answers = [answer for batch in pool.map(run, orders) for answer in batch]

    assert len(answers) == 8 * len(pairs)
    for i, result in answers:
        assert result.node_ids == serial[i].node_ids
        assert result.cost == pytest.approx(serial[i].cost, rel=1e-12)
        np.testing.assert_array_equal(result.configurations, serial[i].configurations)
    stats = concurrent_graph.stats()
    assert stats.library_size == len(serial_graph.library) and stats.queries == len(answers)
    assert stats.nodes == PARAMS.n_nodes and stats.replaced_nodes == 0
    assert_graph_invariants(concurrent_graph, concurrent_graph.geometry, PARAMS)


@pytest.mark.parametrize(
    "start, goal, message",
    [
        ((float("nan"), 0.0, 0.5), (0.8, -0.6, 0.5), "x_start.*finite"),
        ((-0.8, -0.6, 0.5), (0.8, float("inf"), 0.5), "x_goal.*finite"),
        ((-0.8, -0.6), (0.8, -0.6, 0.5), "x_start.*3-vector"),
        ((-0.8, -0.6, 0.5), (3.0, 0.0, 0.5), "goal point.*outside the workspace"),
        ((0.0, 0.0, 0.5), (0.8, -0.6, 0.5), "start point.*inside an obstacle"),
    ],
)
def test_bad_queries_raise_query_error_and_change_nothing(start, goal, message):
    graph = built(table_world())
    graph.query(START, GOAL_BEHIND_WALL)  # some checked and removed edges and a library entry to preserve
    before = graph_meaning(graph)
    with pytest.raises(QueryError, match=message):
        graph.query(start, goal)
    assert graph_meaning(graph) == before


def test_an_unreachable_goal_fails_naming_the_goal_and_rolls_back_the_start_node():
    geometry = table_world()
    sealed_centre = np.array([-0.3, 0.6, 0.8])
    add_hollow_box(geometry, sealed_centre, half_size=0.1, thickness=0.04)
    graph = built(geometry)
    graph.query(START, GOAL_BEHIND_WALL)
    before = graph_meaning(graph)
    new_start = np.array([-0.7, -0.8, 0.9])

    with pytest.raises(QueryError, match="goal point.*cannot connect to the graph"):
        graph.query(new_start, sealed_centre)

    assert graph_meaning(graph) == before, "the start node and enhancement samples must be rolled back"
    assert graph.stats().failed_queries == 1


def test_world_change_drops_invalid_nodes_clears_library_and_unchecks_edges():
    geometry = table_world()
    graph = built(geometry)
    graph.query(START, GOAL_BEHIND_WALL)
    removed_before = graph.removed_edges()
    assert graph.stats().checked_edges > 0 and removed_before
    block = geometry.add_obstacle((-0.9, 0.55, 0.3), (-0.4, 0.95, 1.1))
    inside = {i for i in graph.node_ids() if block.contains(graph.node(i).x)}
    assert inside, "test setup: the new obstacle covers some nodes"

    dropped = graph.invalidate_for_world_change(geometry.node_valid)

    assert dropped == len(inside) and not inside & set(graph.node_ids())
    stats = graph.stats()
    assert stats.library_size == 0 and stats.checked_edges == 0 and stats.removed_edges == 0
    alive = set(graph.node_ids())
    restored = {e for e in removed_before if set(e) <= alive}
    assert restored <= set(graph.edges()), "edges removed in the old world are lazy candidates again"
    assert_graph_invariants(graph, geometry, PARAMS)
    assert not path_collides(graph.query(START, GOAL_BEHIND_WALL).points, geometry.obstacles)


def test_costs_returns_each_pair_cost_or_its_query_error():
    graph = built(table_world())
    other = np.array([-0.7, 0.8, 0.9])
    answers = graph.costs([(START, GOAL_BEHIND_WALL), (START, (0.0, 0.0, 0.5)), (other, START)])
    assert answers[0] == graph.query(START, GOAL_BEHIND_WALL).cost
    assert isinstance(answers[1], QueryError) and "goal point" in str(answers[1])
    assert answers[2] == graph.query(START, other).cost


def test_verify_edges_rejects_unknown_node_ids():
    graph = built(table_world())
    with pytest.raises(QueryError, match="no node 9999"):
        graph.verify_edges([9999])


class ArmTooShortGeometry(ToyGeometry):
    """Toy geometry whose IK cannot reach points above a height (no obstacle there), counting IK calls per point."""

    def __init__(self, regions: list[Box], ceiling: float) -> None:
        super().__init__(regions=regions)
        self.ceiling = ceiling
        self.ik_calls: dict[tuple[float, ...], int] = {}

    def solve_ik_placements(self, x, rng, count, min_separation, q_hint=None):
        key = tuple(np.round(x, 6))
        self.ik_calls[key] = self.ik_calls.get(key, 0) + 1
        return [] if x[2] > self.ceiling else super().solve_ik_placements(x, rng, count, min_separation, q_hint)


def test_an_unreachable_end_point_is_remembered_until_the_world_changes():
    """The symbolic search asks for one unreachable grasp point from many states: the second query gives the same
    answer without running the IK rounds again; a world change may bring the point into reach, so it forgets."""
    geometry = ArmTooShortGeometry(table_world().regions, ceiling=1.05)
    graph = built(geometry)
    high = np.array([-0.7, -0.7, 1.1])
    key = tuple(np.round(high, 6))
    with pytest.raises(QueryError, match=r"goal point .*: unreachable \(IK"):
        graph.query(START, high)
    first_answer_calls = geometry.ik_calls[key]
    assert first_answer_calls > 1, "an unreachable point gets several IK rounds"
    with pytest.raises(QueryError, match=r"goal point .*: unreachable \(IK"):
        graph.query(np.array([-0.7, -0.8, 0.9]), high)
    with pytest.raises(QueryError, match=r"start point .*: unreachable \(IK"):
        graph.query(high, START)
    assert geometry.ik_calls[key] == first_answer_calls
    assert graph.stats().failed_queries == 3

    geometry.ceiling = 1.2
    graph.invalidate_for_world_change(geometry.node_valid)
    assert graph.query(START, high).cost > 0
    assert geometry.ik_calls[key] == first_answer_calls + 1
