"""Reachability graph (paper Sec. IV): LazyPRM-like graph of end-effector positions.

constructRG (Sec. IV-A) samples task-space points U(p_min, p_max), validates each by the IK of
Eq. 2 into a node n(x, q, c) and links every node to its k nearest neighbours (Cartesian) with
lazy, unchecked edges costed by Eq. 3; clusters the k-nearest edges leave apart (regions above
distant tables) are joined lazily by their k closest node pairs.

A query (Sec. IV-B) looks in the solution library first; otherwise it adds IK nodes for both end
points with collision-checked edges (enhancing them by shrinking Gaussian sampling when they
cannot connect), runs Dijkstra, checks the path's unchecked edges at L interpolation steps,
removes colliding edges and replans. A node that loses all its edges is enhanced and replaced by
the sampled node of lowest IK cost that connects; a graph split by removals is re-joined across
the gap (closest node pairs checked, then enhancement there).

The graph takes its geometry as callables (GraphGeometry), so it is testable without a robot.
"""

from __future__ import annotations

import heapq
import math
import threading
import time
from collections import Counter
from dataclasses import dataclass, field, fields, replace
from typing import Any, Callable, Iterable, Iterator, Mapping, Protocol

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from rlgp_core.errors import ConfigError, QueryError, RlgpError

from .solution_library import PathResult, PointKey, SolutionKey, SolutionLibrary, as_point

EdgeKey = tuple[int, int]


# rounds of IK restarts (IkParams.restarts base placements each, fresh headings) before a query's end point counts as
# unreachable. A box reachable over a table from one side only (generated sorting world, seed 30) is found by about
# 1 IK call in 4 (most converged solutions collide), so two rounds declared it unreachable and R-LGP pruned every plan
# through it; twelve rounds leave about 3 % of such points. Only unreachable points pay for all rounds.
ENDPOINT_IK_ROUNDS = 12
UNREACHABLE = "unreachable (IK of Eq. 2 found no collision-free configuration reaching it)"


# Valid values of each graph parameter, in field order: (low, high, low open, high open); high None: an integer
# >= low. GraphParams.validate checks them; the service node declares the same ranges to ROS.
GRAPH_PARAMETER_BOUNDS: dict[str, tuple[float, float | None, bool, bool]] = {
    "n_nodes": (2, None, False, False),
    "k": (1, None, False, False),
    "attach_edges": (1, None, False, False),
    "w_x": (0.0, math.inf, False, True),
    "w_q": (0.0, math.inf, False, True),
    "w_c": (0.0, math.inf, False, True),
    "interpolation_steps": (1, None, False, False),
    "enhance_rounds": (1, None, False, False),
    "enhance_samples": (1, None, False, False),
    "enhance_sigma": (0.0, math.inf, True, True),
    "enhance_shrink": (0.0, 1.0, True, False),
    "max_replans": (1, None, False, False),
    "bridge_pairs": (1, None, False, False),
    "max_sample_attempts": (1, None, False, False),
    "seed": (0, None, False, False),
    "library_resolution": (0.0, math.inf, True, True),
    "endpoint_placements": (1, None, False, False),
    "endpoint_separation": (0.0, math.inf, False, True),
}


@dataclass(frozen=True)
class GraphParams:
    """Every tunable of the graph; lengths in metres, sigma of enhancement in Cartesian space."""

    n_nodes: int = 200
    k: int = 10
    attach_edges: int = 10  # a query node stops checking its k nearest once this many edges are free
    w_x: float = 1.0
    w_q: float = 0.3
    w_c: float = 1.0
    interpolation_steps: int = 20  # L of Sec. IV-B: C-space steps per edge check
    enhance_rounds: int = 5
    enhance_samples: int = 12  # per round
    enhance_sigma: float = 0.15
    enhance_shrink: float = 0.6  # sigma of round r is enhance_sigma * enhance_shrink ** r
    max_replans: int = 200
    bridge_pairs: int = 100  # closest node pairs checked across a gap before enhancing it
    max_sample_attempts: int = 20000
    seed: int = 0
    library_resolution: float = 1e-3
    # A query end point gets IK nodes at up to this many base placements, this far apart (m), and a path may end at
    # any of them: one arbitrary placement can put the base on the far side of a table and price every move to the
    # point around it.
    endpoint_placements: int = 4
    endpoint_separation: float = 0.3

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ConfigError naming the first field outside its valid range."""

        for name, (low, high, low_open, high_open) in GRAPH_PARAMETER_BOUNDS.items():
            value = getattr(self, name)
            if high is None:  # an integer
                if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                    raise ConfigError(f"graph parameter {name} must be an integer >= {low}; got {value!r}")
            else:
                ok = (
                    not isinstance(value, bool)
                    and isinstance(value, (int, float, np.floating))
                    and math.isfinite(value)
                )
                ok = (
                    ok
                    and (value > low if low_open else value >= low)
                    and (value < high if high_open else value <= high)
                )
                if not ok:
                    interval = f"{'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
                    raise ConfigError(f"graph parameter {name} must be a finite number in {interval}; got {value!r}")
            if name == "w_c" and self.w_x + self.w_q + self.w_c <= 0.0:
                raise ConfigError("graph parameters w_x, w_q, w_c must not all be 0 (every edge would cost 0)")
            if name == "max_sample_attempts" and self.max_sample_attempts < self.n_nodes:
                raise ConfigError(
                    f"graph parameter max_sample_attempts ({self.max_sample_attempts}) must be >= n_nodes "
                    f"({self.n_nodes})"
                )

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], source: str) -> GraphParams:
        """Parameters from a config mapping (e.g. a YAML section); source names it in errors."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"{source}: unknown graph parameter(s) {unknown}; valid: {sorted(known)}")
        try:
            return cls(**values)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from exc


@dataclass(frozen=True)
class IkSolution:
    """Result of Eq. 2: configuration q reaching end-effector position x at optimisation cost."""

    q: np.ndarray
    cost: float
    x: np.ndarray


class GraphGeometry(Protocol):
    """What the graph needs from a robot in a world (caelan's motion-planners style callables)."""

    def sample_point(self, rng: np.random.Generator) -> np.ndarray:
        """A point drawn uniformly from the task-space regions U(p_min, p_max)."""

    def solve_ik(self, x: np.ndarray, rng: np.random.Generator, q_hint: np.ndarray | None = None) -> IkSolution | None:
        """Eq. 2 with its precondition: None if x is in an obstacle, IK fails, or the result collides."""

    def solve_ik_placements(
        self,
        x: np.ndarray,
        rng: np.random.Generator,
        count: int,
        min_separation: float,
        q_hint: np.ndarray | None = None,
    ) -> list[IkSolution]:
        """Up to count solutions of Eq. 2 whose base placements lie min_separation apart, the hint's first;
        empty when there is none."""

    def edge_free(self, q1: np.ndarray, q2: np.ndarray, steps: int) -> bool:
        """True if the C-space interpolation q1 -> q2 is collision-free at all steps + 1 points."""

    def config_distance(self, q1: np.ndarray, q2: np.ndarray) -> float:
        """C-space distance (the real one wraps the base yaw)."""

    def interpolate(self, q1: np.ndarray, q2: np.ndarray, steps: int) -> np.ndarray:
        """(steps + 1, nq) configurations from q1 to q2, both ends included."""

    def check_query_point(self, x: np.ndarray) -> None:
        """Raise QueryError if x is not finite, outside the workspace, or inside an obstacle."""


@dataclass(frozen=True)
class GraphNode:
    """n(x, q, c) of Sec. IV-A."""

    x: np.ndarray
    q: np.ndarray
    cost: float


@dataclass(frozen=True)
class GraphEdge:
    cost: float
    checked: bool  # True once edge_free has confirmed it (lazy edges start unchecked)


@dataclass(frozen=True)
class BuildReport:
    build_time_s: float = 0.0
    attempts: int = 0
    rejections: dict[str, int] = field(default_factory=dict)  # reason -> count


@dataclass(frozen=True)
class GraphStats:
    nodes: int
    edges: int
    checked_edges: int
    removed_edges: int  # edges found in collision and remembered as removed
    enhanced_nodes: int  # nodes added by enhancement around query ends
    replaced_nodes: int  # isolated nodes replaced by a connecting sample
    dropped_nodes: int  # nodes dropped: isolated and irreplaceable, or invalid after a world change
    library_size: int
    build: BuildReport
    edge_checks: int  # edge_free calls since construction or load
    queries: int  # answered queries, library hits included
    library_hits: int
    failed_queries: int


@dataclass(frozen=True)
class GraphState:
    """Everything that defines a graph, as plain arrays (for persistence). Dead node slots stay."""

    points: np.ndarray  # (n, 3)
    configurations: np.ndarray  # (n, nq)
    node_costs: np.ndarray  # (n,)
    alive: np.ndarray  # (n,) bool
    edge_pairs: np.ndarray  # (e, 2) int64, i < j
    edge_costs: np.ndarray  # (e,)
    edge_checked: np.ndarray  # (e,) bool
    removed_pairs: np.ndarray  # (r, 2) int64
    enhanced_nodes: int
    replaced_nodes: int
    dropped_nodes: int
    build: BuildReport
    rng_state: Mapping[str, Any]  # numpy's bit_generator.state
    library: list[tuple[SolutionKey, PathResult]]


def _edge_key(i: int, j: int) -> EdgeKey:
    return (i, j) if i < j else (j, i)


def _frozen(array: np.ndarray) -> np.ndarray:
    copy = np.array(array, dtype=float, copy=True)
    copy.flags.writeable = False
    return copy


@dataclass
class _Structure:
    """The mutable graph; copied before a query so a failed query can be rolled back whole."""

    x: list[np.ndarray] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)
    c: list[float] = field(default_factory=list)
    alive: list[bool] = field(default_factory=list)
    adjacency: list[dict[int, float]] = field(default_factory=list)  # neighbour -> edge cost, for the search
    edges: dict[EdgeKey, GraphEdge] = field(default_factory=dict)
    removed: set[EdgeKey] = field(default_factory=set)
    enhanced_nodes: int = 0
    replaced_nodes: int = 0
    dropped_nodes: int = 0

    def copy(self) -> _Structure:
        # Node arrays and edges are immutable, so shallow copies of the containers suffice.
        return replace(
            self,
            x=list(self.x),
            q=list(self.q),
            c=list(self.c),
            alive=list(self.alive),
            adjacency=[dict(a) for a in self.adjacency],
            edges=dict(self.edges),
            removed=set(self.removed),
        )


class _UnionFind:
    def __init__(self) -> None:
        self._parent: dict[int, int] = {}

    def find(self, item: int) -> int:
        root = item
        while self._parent.get(root, root) != root:
            root = self._parent[root]
        while item != root:  # path compression
            self._parent[item], item = root, self._parent.get(item, item)
        return root

    def union(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self._parent[ra] = rb


class ReachabilityGraph:
    """The reachability graph and its solution library; every public method is thread-safe."""

    def __init__(self, geometry: GraphGeometry, params: GraphParams) -> None:
        params.validate()
        self.geometry = geometry
        self.params = params
        self.library = SolutionLibrary(params.library_resolution)
        # end points no IK round reached, until the graph or its world changes: the symbolic search asks for the
        # same unreachable grasp point from many states, and each answer costs ENDPOINT_IK_ROUNDS of restarts
        self._unreachable: set[PointKey] = set()
        self._rng = np.random.default_rng(params.seed)
        self._lock = threading.RLock()  # guards the structure and the generator
        self._counter_lock = threading.Lock()  # query counters, updated on the lock-free library path too
        self._s = _Structure()
        self._alive_cache: tuple[np.ndarray, np.ndarray] | None = None  # (ids, points) of alive nodes
        self._build = BuildReport()
        self._built = False
        self._edge_checks = 0
        self._queries = 0
        self._library_hits = 0
        self._failed_queries = 0

    # ------------------------------------------------------------------ constructRG (Sec. IV-A)
    def build(self) -> BuildReport:
        """Sample until n_nodes IK-validated nodes exist, then add lazy k-nearest edges (Eq. 3)."""
        p = self.params
        with self._lock:
            start = time.perf_counter()
            previous = self._s
            self._set_structure(_Structure())
            try:
                attempts, rejections = self._sample_nodes()
            except BaseException:
                self._set_structure(previous)  # a failed build leaves the old graph in place
                raise
            points = np.stack(self._s.x)
            count = min(p.k + 1, len(points))  # +1: each point's nearest is itself
            _, neighbours = cKDTree(points).query(points, k=count)
            for i, row in enumerate(neighbours):
                for j in row[1:]:
                    self._add_edge(i, int(j), checked=False)
            self._join_components()
            self.library.clear()
            self._unreachable.clear()
            self._build = BuildReport(time.perf_counter() - start, attempts, dict(rejections))
            self._built = True
            return self._build

    def _sample_nodes(self) -> tuple[int, Counter[str]]:
        p = self.params
        rejections: Counter[str] = Counter()
        attempts = 0
        while len(self._s.x) < p.n_nodes:
            if attempts >= p.max_sample_attempts:
                raise ConfigError(
                    f"only {len(self._s.x)} of n_nodes={p.n_nodes} samples validated after "
                    f"max_sample_attempts={p.max_sample_attempts} (rejected: {dict(rejections)}); the "
                    "sampling regions are mostly unreachable or blocked: enlarge them or raise the limit"
                )
            attempts += 1
            solution, reason = self._validated_sample(self.geometry.sample_point(self._rng), q_hint=None)
            if solution is None:
                rejections[reason] += 1
            else:
                self._add_node(solution)
        return attempts, rejections

    def _join_components(self) -> None:
        """Link every component lazily to the rest by its k closest node pairs until one component is left.

        k-nearest edges alone leave separate clusters unconnected, e.g. the regions above two
        distant tables; the paper requires a fully connected graph.
        """
        while True:
            components = self.connected_components()
            if len(components) <= 1:
                return
            rest = set().union(*components[:-1])
            for i, j in self._closest_pairs(components[-1], rest, self.params.k):
                self._add_edge(i, j, checked=False)

    # ------------------------------------------------------------------ queries (Sec. IV-B)
    def query(self, x_start: object, x_goal: object) -> PathResult:
        """Shortest collision-free path from x_start to x_goal; QueryError says which end failed and why."""
        start_point, goal_point = as_point(x_start, "x_start"), as_point(x_goal, "x_goal")
        cached = self.library.get(start_point, goal_point)
        if cached is not None:
            return self._count_answer(cached)
        with self._lock:
            cached = self.library.get(start_point, goal_point)  # another thread may have solved it meanwhile
            if cached is not None:
                return self._count_answer(cached)
            if not self._built:
                raise QueryError("the reachability graph is empty: call build() or load it before querying")
            for name, point in (("start", start_point), ("goal", goal_point)):
                try:
                    self.geometry.check_query_point(point)
                except QueryError as exc:
                    self._count_failure()
                    raise QueryError(f"{name} point {point.tolist()}: {exc}") from exc
            snapshot = self._s.copy()
            try:
                result = self._plan(start_point, goal_point)
            except BaseException:
                self._set_structure(snapshot)  # a failed query leaves no half-added nodes or edges
                self._count_failure()
                raise
            self.library.put(start_point, goal_point, result)
            return self._count_answer(result)

    def costs(self, pairs: Iterable[tuple[object, object]]) -> list[float | QueryError]:
        """Heuristic costs h for many (start, goal) pairs; a failed pair yields its QueryError."""
        answers: list[float | QueryError] = []
        for x_start, x_goal in pairs:
            try:
                answers.append(self.query(x_start, x_goal).cost)
            except QueryError as exc:
                answers.append(exc)
        return answers

    def _plan(self, start_point: np.ndarray, goal_point: np.ndarray) -> PathResult:
        p = self.params
        if self.library.point_key(start_point) == self.library.point_key(goal_point):
            nodes = self._nodes_at(start_point)
            if nodes:
                return self._path_result([nodes[0]])
            solution = self._solve_endpoint(start_point, "start")[0]
            return PathResult(0.0, solution.q[None, :], (-1,), solution.x[None, :])  # -1: not a graph node
        ends = {"start": self._attach_endpoint(start_point, "start"), "goal": self._attach_endpoint(goal_point, "goal")}
        for _ in range(p.max_replans):
            path = self._shortest_path(ends["start"], ends["goal"])
            if path is None:
                self._bridge(ends["start"][0], ends["goal"][0])
                continue
            stranded = self._verify_path(path)
            if stranded is None:
                return self._path_result(path)
            for node in stranded:
                name = next((name for name, nodes in ends.items() if node in nodes), None)
                if name is None:
                    self._replace_isolated(node)
                elif len(ends[name]) > 1:  # other placements of that end remain: not worth an enhancement
                    ends[name] = [other for other in ends[name] if other != node]
                    self._drop_node(node)
                elif not self._enhance_around(node, target=None):
                    raise QueryError(
                        f"{name} point {self._s.x[node].tolist()}: all its edges collide and enhancement "
                        f"({p.enhance_rounds} rounds x {p.enhance_samples} samples) found no connection"
                    )
        raise QueryError(
            f"no collision-free path from start {start_point.tolist()} to goal {goal_point.tolist()} "
            f"after max_replans={p.max_replans} replans"
        )

    def _solve_endpoint(self, point: np.ndarray, name: str) -> list[IkSolution]:
        p = self.params
        key = self.library.point_key(point)
        if key in self._unreachable:
            raise QueryError(f"{name} point {point.tolist()}: {UNREACHABLE}")
        hint = self._nearest_configuration(point)
        solutions = self.geometry.solve_ik_placements(
            point, self._rng, p.endpoint_placements, p.endpoint_separation, q_hint=hint
        )
        # A local IK can fail from the neighbour's configuration yet succeed from its own starts; a point reachable
        # from a narrow side only (over a table) may need more base placements than one round tries. An endpoint
        # wrongly declared unreachable makes the search prune every plan through it, so failure costs more rounds.
        for _ in range(ENDPOINT_IK_ROUNDS):
            if solutions:
                break
            solutions = self.geometry.solve_ik_placements(
                point, self._rng, p.endpoint_placements, p.endpoint_separation, q_hint=None
            )
        if not solutions:
            self._unreachable.add(key)
            raise QueryError(f"{name} point {point.tolist()}: {UNREACHABLE}")
        return solutions

    def _attach_endpoint(self, point: np.ndarray, name: str) -> list[int]:
        """The nodes at the point (one per base placement), else new IK nodes: the first placement that connects
        by collision-checked edges (enhanced if needed), the others by lazy k-nearest edges, checked only if a
        path uses them (a placement left without edges is then dropped)."""
        existing = self._nodes_at(point)
        if existing:
            return existing
        p = self.params
        attached: list[int] = []
        failure = ""
        for solution in self._solve_endpoint(point, name):
            neighbours = self._nearest_alive(solution.x, p.k)
            node = self._add_node(solution)
            if attached:
                for other in neighbours:
                    self._add_edge(node, other, checked=False)
                attached.append(node)
                continue
            for other in neighbours:  # nearest first
                if self._edge_free(node, other):
                    self._add_edge(node, other, checked=True)
                    if len(self._s.adjacency[node]) == p.attach_edges:
                        break
            if self._s.adjacency[node] or self._enhance_around(node, target=None):
                attached.append(node)
                continue
            self._drop_node(node)
            failure = (
                f"{name} point {point.tolist()}: cannot connect to the graph: the edges to its "
                f"{len(neighbours)} nearest nodes collide and enhancement ({p.enhance_rounds} rounds x "
                f"{p.enhance_samples} samples, sigma {p.enhance_sigma} m) found no collision-free connection"
            )
        if not attached:
            raise QueryError(failure)
        return attached

    def _bridge(self, start: int, goal: int) -> None:
        """Start and goal are in different components (removed edges split the graph): reconnect them.

        First the bridge_pairs closest node pairs across the gap are collision-checked; if all collide,
        the gap is enhanced: Gaussian samples around the closest pair's node on the smaller side.
        """
        component_of = {node: component for component in self.connected_components() for node in component}
        small, large = sorted((component_of[start], component_of[goal]), key=len)
        pairs = self._closest_pairs(small, large, self.params.bridge_pairs)
        for i, j in pairs:
            if self._edge_free(i, j):
                self._add_edge(i, j, checked=True)
                return
            self._s.removed.add(_edge_key(i, j))
        if pairs and self._enhance_around(pairs[0][0], target=pairs[0][1]):
            return
        gap = self._s.x[pairs[0][0]].tolist() if pairs else "none"
        raise QueryError(
            f"start and goal lie in disconnected parts of the graph ({len(component_of[start])} and "
            f"{len(component_of[goal])} nodes): the {len(pairs)} closest node pairs between them collide and "
            f"enhancement around the gap at {gap} found no bridge"
        )

    def _closest_pairs(self, group: set[int], others: set[int], count: int) -> list[EdgeKey]:
        """Up to count (i in group, j in others) pairs, closest first, skipping pairs known to collide."""
        s = self._s
        inside, outside = sorted(group), sorted(others)
        distances = cdist(np.stack([s.x[i] for i in inside]), np.stack([s.x[j] for j in outside]))
        pairs: list[EdgeKey] = []
        for flat in np.argsort(distances, axis=None, kind="stable"):
            i, j = inside[flat // len(outside)], outside[flat % len(outside)]
            if _edge_key(i, j) not in s.removed:
                pairs.append((i, j))
                if len(pairs) == count:
                    break
        return pairs

    def _shortest_path(self, starts: list[int], goals: list[int]) -> list[int] | None:
        """Shortest path from any start node to any goal node over the non-removed edges (checked or lazy); None
        if no goal is reachable. All starts lie at one point, and so do all goals (one node per base placement).

        Dijkstra's answer, found faster by A* with h(n) = w_x |x_n - x_goal| + w_c (c_n + min c_goal):
        every edge costs at least w_x |x1 - x2| + w_c (c1 + c2), so h is consistent and the search
        returns a shortest path, exploring only nodes that could lie on one.
        """
        s, p = self._s, self.params
        ids, points = self._alive_points()
        remaining = np.zeros(len(s.x))
        remaining[ids] = p.w_x * np.linalg.norm(points - s.x[goals[0]], axis=1) + p.w_c * (
            np.asarray(s.c)[ids] + min(s.c[g] for g in goals)
        )
        remaining[goals] = 0.0
        h = remaining.tolist()
        goal_set = set(goals)
        distance = {start: 0.0 for start in starts}
        previous: dict[int, int] = {}
        done: set[int] = set()
        heap = [(h[start], start) for start in starts]
        heapq.heapify(heap)
        reached = None
        while heap:
            _, u = heapq.heappop(heap)
            if u in goal_set:
                reached = u
                break
            if u in done:
                continue
            done.add(u)
            d = distance[u]
            for v, cost in s.adjacency[u].items():
                candidate = d + cost
                if candidate < distance.get(v, math.inf):
                    distance[v] = candidate
                    previous[v] = u
                    heapq.heappush(heap, (candidate + h[v], v))
        if reached is None:
            return None
        path = [reached]
        while path[-1] in previous:
            path.append(previous[path[-1]])
        return path[::-1]

    def _verify_path(self, path: list[int]) -> list[int] | None:
        """Check every unchecked edge of the path; remove colliding ones.

        Returns None if the whole path is free, else the nodes left without any edge (maybe none).
        All edges are checked, not just up to the first collision, so one round learns as much as it can.
        """
        touched: set[int] = set()
        for u, v in zip(path, path[1:]):
            if not self._check_edge(u, v):
                touched.update((u, v))
        if not touched:
            return None
        return sorted(node for node in touched if not self._s.adjacency[node])

    def _check_edge(self, u: int, v: int) -> bool:
        """Collision-check a lazy edge once: mark it checked if free, else remove it and remember that."""
        s = self._s
        key = _edge_key(u, v)
        edge = s.edges[key]
        if edge.checked:
            return True
        if self._edge_free(u, v):
            s.edges[key] = replace(edge, checked=True)
            return True
        self._remove_edge(u, v)
        s.removed.add(key)
        return False

    def _path_result(self, path: list[int]) -> PathResult:
        s = self._s
        cost = sum(s.edges[_edge_key(u, v)].cost for u, v in zip(path, path[1:]))
        return PathResult(cost, np.stack([s.q[i] for i in path]), tuple(path), np.stack([s.x[i] for i in path]))

    # ------------------------------------------------------------------ enhancement and replacement
    def _gaussian_rounds(self, center: np.ndarray, q_hint: np.ndarray) -> Iterator[Iterator[IkSolution]]:
        """Rounds of valid Gaussian samples around center; sigma shrinks by enhance_shrink every round.

        Samples are drawn lazily, so a caller that stops early solves no further IK.
        """
        p = self.params
        for round_index in range(p.enhance_rounds):
            yield self._gaussian_round(center, q_hint, p.enhance_sigma * p.enhance_shrink**round_index)

    def _gaussian_round(self, center: np.ndarray, q_hint: np.ndarray, sigma: float) -> Iterator[IkSolution]:
        for _ in range(self.params.enhance_samples):
            solution, _ = self._validated_sample(center + sigma * self._rng.standard_normal(3), q_hint)
            if solution is not None:
                yield solution

    def _enhance_around(self, anchor: int, target: int | None) -> bool:
        """Sec. IV-B enhancement of a node that must stay (a query end).

        Gaussian samples around the anchor are IK-validated and linked by collision-checked edges
        to the anchor, to each other and to their k nearest graph nodes, until the anchor joins
        the target's component (any other component if target is None). The samples on the way
        then become graph nodes; the others are discarded. Returns False if no round succeeded.
        """
        s = self._s
        components = self.connected_components()
        label = {node: index for index, component in enumerate(components) for node in component}
        anchor_label = label[anchor]
        target_labels = {label[target]} if target is not None else set(range(len(components))) - {anchor_label}
        union = _UnionFind()
        staged: list[IkSolution] = []
        staged_links: list[list[int]] = []  # >= 0: graph node id; < 0: ~index into staged

        def token(ref: int) -> int:
            return label[ref] if ref >= 0 else len(components) + ~ref

        for samples in self._gaussian_rounds(s.x[anchor], s.q[anchor]):
            for solution in samples:
                candidates = self._nearest_refs(solution.x, staged)
                if anchor not in candidates:
                    candidates.append(anchor)  # the point of enhancement is to reach the anchor: always try it
                links = [ref for ref in candidates if self._edge_free_q(solution.q, self._ref_q(ref, staged))]
                if not links:
                    continue
                index = len(staged)
                staged.append(solution)
                staged_links.append(links)
                for ref in links:
                    union.union(len(components) + index, token(ref))
                root = union.find(anchor_label)
                if any(union.find(t) == root for t in target_labels):
                    self._commit_staged(
                        staged, staged_links, [i for i in range(len(staged)) if union.find(len(components) + i) == root]
                    )
                    return True
        return False

    def _commit_staged(self, staged: list[IkSolution], links: list[list[int]], chosen: list[int]) -> None:
        node_of: dict[int, int] = {i: self._add_node(staged[i]) for i in chosen}
        for i in chosen:
            for ref in links[i]:
                if ref >= 0:
                    self._add_edge(node_of[i], ref, checked=True)
                elif ~ref in node_of:
                    self._add_edge(node_of[i], node_of[~ref], checked=True)
        self._s.enhanced_nodes += len(chosen)

    def _replace_isolated(self, node: int) -> None:
        """A node that lost all edges is replaced by the lowest-IK-cost sample around it that connects.

        Samples are drawn as in enhancement; the first round yielding any connecting sample ends the
        search. If none connects the node is dropped, so no isolated node stays in the graph.
        """
        s = self._s
        center, q_hint = s.x[node], s.q[node]
        self._kill_node(node)
        best: tuple[IkSolution, list[int]] | None = None
        for samples in self._gaussian_rounds(center, q_hint):
            for solution in samples:
                links = [
                    j for j in self._nearest_alive(solution.x, self.params.k) if self._edge_free_q(solution.q, s.q[j])
                ]
                if links and (best is None or solution.cost < best[0].cost):
                    best = (solution, links)
            if best is not None:
                break
        if best is None:
            s.dropped_nodes += 1
            return
        replacement = self._add_node(best[0])
        for j in best[1]:
            self._add_edge(replacement, j, checked=True)
        s.replaced_nodes += 1

    def verify_edges(self, node_ids: Iterable[int] | None = None) -> int:
        """Check now, instead of lazily, every unchecked edge of the given nodes (all nodes if None).

        Colliding edges are removed as during a query and a node left without edges is replaced
        (or dropped), e.g. to re-verify the part of the graph near a moved object. Returns the
        number of removed edges.
        """
        with self._lock:
            s = self._s
            nodes = [int(i) for i in (self._alive_ids() if node_ids is None else node_ids)]
            for node in nodes:
                if not (0 <= node < len(s.x) and s.alive[node]):
                    raise QueryError(f"no node {node} in the graph (valid: the ids from node_ids())")
            removed = 0
            stranded: set[int] = set()
            for node in nodes:
                for other in sorted(s.adjacency[node]):
                    if not self._check_edge(node, other):
                        removed += 1
                        stranded.update((node, other))
            for node in sorted(stranded):
                if s.alive[node] and not s.adjacency[node]:
                    self._replace_isolated(node)
            return removed

    # ------------------------------------------------------------------ world changes
    def invalidate_for_world_change(self, node_valid: Callable[[np.ndarray], bool]) -> int:
        """The world changed: clear the library, drop nodes whose q is no longer valid, mark all edges unchecked.

        Pairs known to collide (removed edges, failed bridge pairs) become lazy edges again, as
        their obstacle may be gone; parts split off by the drops are re-joined lazily as
        constructRG does. Returns the number of dropped nodes.
        """
        with self._lock:
            s = self._s
            self.library.clear()
            self._unreachable.clear()
            dropped = [i for i in self._alive_ids() if not node_valid(s.q[i])]
            for i in dropped:
                self._kill_node(i)
            s.dropped_nodes += len(dropped)
            restored, s.removed = s.removed, set()
            for i, j in restored:
                if s.alive[i] and s.alive[j]:
                    self._add_edge(i, j, checked=False)
            for key, edge in s.edges.items():
                s.edges[key] = replace(edge, checked=False)
            self._join_components()
            return len(dropped)

    # ------------------------------------------------------------------ inspection
    def stats(self) -> GraphStats:
        with self._lock:
            s = self._s
            with self._counter_lock:
                queries, hits, failed = self._queries, self._library_hits, self._failed_queries
            return GraphStats(
                nodes=int(sum(s.alive)),
                edges=len(s.edges),
                checked_edges=sum(1 for e in s.edges.values() if e.checked),
                removed_edges=len(s.removed),
                enhanced_nodes=s.enhanced_nodes,
                replaced_nodes=s.replaced_nodes,
                dropped_nodes=s.dropped_nodes,
                library_size=len(self.library),
                build=self._build,
                edge_checks=self._edge_checks,
                queries=queries,
                library_hits=hits,
                failed_queries=failed,
            )

    def node_ids(self) -> list[int]:
        """Ids of the nodes in the graph (ids of replaced or dropped nodes are never reused)."""
        with self._lock:
            return [int(i) for i in self._alive_ids()]

    def node(self, node_id: int) -> GraphNode:
        with self._lock:
            if not 0 <= node_id < len(self._s.x) or not self._s.alive[node_id]:
                raise QueryError(f"no node {node_id} in the graph (valid: the ids from node_ids())")
            return GraphNode(self._s.x[node_id], self._s.q[node_id], self._s.c[node_id])

    def edges(self) -> dict[EdgeKey, GraphEdge]:
        """All edges, keyed (i, j) with i < j."""
        with self._lock:
            return dict(self._s.edges)

    def removed_edges(self) -> frozenset[EdgeKey]:
        with self._lock:
            return frozenset(self._s.removed)

    def connected_components(self) -> list[set[int]]:
        """Node sets of the graph's connected components, largest first."""
        with self._lock:
            s = self._s
            seen: set[int] = set()
            components: list[set[int]] = []
            for root in self._alive_ids():
                root = int(root)
                if root in seen:
                    continue
                component, frontier = {root}, [root]
                while frontier:
                    for v in s.adjacency[frontier.pop()]:
                        if v not in component:
                            component.add(v)
                            frontier.append(v)
                seen |= component
                components.append(component)
            return sorted(components, key=len, reverse=True)

    # ------------------------------------------------------------------ persistence
    def export_state(self) -> GraphState:
        with self._lock:
            s = self._s
            if not self._built:
                raise RlgpError("cannot export a graph that was never built or loaded")
            keys = sorted(s.edges)
            return GraphState(
                points=np.stack(s.x),
                configurations=np.stack(s.q),
                node_costs=np.array(s.c, dtype=float),
                alive=np.array(s.alive, dtype=bool),
                edge_pairs=np.array(keys, dtype=np.int64).reshape(-1, 2),
                edge_costs=np.array([s.edges[k].cost for k in keys], dtype=float),
                edge_checked=np.array([s.edges[k].checked for k in keys], dtype=bool),
                removed_pairs=np.array(sorted(s.removed), dtype=np.int64).reshape(-1, 2),
                enhanced_nodes=s.enhanced_nodes,
                replaced_nodes=s.replaced_nodes,
                dropped_nodes=s.dropped_nodes,
                build=self._build,
                rng_state=self._rng.bit_generator.state,
                library=self.library.entries(),
            )

    @classmethod
    def from_state(cls, geometry: GraphGeometry, params: GraphParams, state: GraphState) -> ReachabilityGraph:
        """A graph restored from export_state(); ValueError if the arrays are inconsistent."""
        n = len(state.points)
        if (
            state.points.shape != (n, 3)
            or state.configurations.ndim != 2
            or len(state.configurations) != n
            or state.node_costs.shape != (n,)
            or state.alive.shape != (n,)
        ):
            raise ValueError(
                f"node arrays disagree: points {state.points.shape}, configurations "
                f"{state.configurations.shape}, costs {state.node_costs.shape}, alive {state.alive.shape}"
            )
        for name, pairs in (("edge", state.edge_pairs), ("removed edge", state.removed_pairs)):
            if pairs.ndim != 2 or pairs.shape[1] != 2 or (pairs.size and (pairs.min() < 0 or pairs.max() >= n)):
                raise ValueError(f"{name} pairs must be (m, 2) node indices in [0, {n}); got shape {pairs.shape}")
        if state.edge_costs.shape != (len(state.edge_pairs),) or state.edge_checked.shape != state.edge_costs.shape:
            raise ValueError("edge cost/checked arrays do not match the edge list")
        graph = cls(geometry, params)
        s = graph._s
        for x, q, c, alive in zip(state.points, state.configurations, state.node_costs, state.alive):
            s.x.append(_frozen(x))
            s.q.append(_frozen(q))
            s.c.append(float(c))
            s.alive.append(bool(alive))
            s.adjacency.append({})
        for (i, j), cost, checked in zip(state.edge_pairs.tolist(), state.edge_costs, state.edge_checked):
            if not (s.alive[i] and s.alive[j]) or i == j:
                raise ValueError(f"edge ({i}, {j}) joins a dropped node or a node to itself")
            s.edges[_edge_key(i, j)] = GraphEdge(float(cost), bool(checked))
            s.adjacency[i][j] = s.adjacency[j][i] = float(cost)
        s.removed = {_edge_key(i, j) for i, j in state.removed_pairs.tolist()}
        s.enhanced_nodes, s.replaced_nodes, s.dropped_nodes = (
            state.enhanced_nodes,
            state.replaced_nodes,
            state.dropped_nodes,
        )
        graph._build = state.build
        graph._rng.bit_generator.state = state.rng_state
        graph.library.insert_entries(state.library)
        graph._built = True
        return graph

    # ------------------------------------------------------------------ structure primitives
    def _set_structure(self, structure: _Structure) -> None:
        self._s = structure
        self._alive_cache = None

    def _validated_sample(self, x: np.ndarray, q_hint: np.ndarray | None) -> tuple[IkSolution | None, str]:
        """IK node for a sampled point, or (None, rejection reason)."""
        try:
            self.geometry.check_query_point(x)
        except QueryError:
            return None, "outside workspace or in obstacle"
        solution = self.geometry.solve_ik(x, self._rng, q_hint=q_hint)
        return (solution, "") if solution is not None else (None, "IK failed or configuration collides")

    def _add_node(self, solution: IkSolution) -> int:
        s = self._s
        s.x.append(_frozen(solution.x))
        s.q.append(_frozen(solution.q))
        s.c.append(float(solution.cost))
        s.alive.append(True)
        s.adjacency.append({})
        self._alive_cache = None
        return len(s.x) - 1

    def _drop_node(self, node: int) -> None:
        self._kill_node(node)
        self._s.dropped_nodes += 1

    def _kill_node(self, node: int) -> None:
        for other in list(self._s.adjacency[node]):
            self._remove_edge(node, other)
        self._s.alive[node] = False
        self._alive_cache = None

    def _edge_cost(self, i: int, j: int) -> float:
        """Eq. 3: c_e = w_x |x1 - x2| + w_q |q1 - q2| + w_c (c1 + c2)."""
        s, p = self._s, self.params
        return (
            p.w_x * float(np.linalg.norm(s.x[i] - s.x[j]))
            + p.w_q * float(self.geometry.config_distance(s.q[i], s.q[j]))
            + p.w_c * (s.c[i] + s.c[j])
        )

    def _add_edge(self, i: int, j: int, checked: bool) -> None:
        s = self._s
        key = _edge_key(i, j)
        if i == j or key in s.removed:
            return
        existing = s.edges.get(key)
        if existing is None:
            cost = self._edge_cost(i, j)
            s.edges[key] = GraphEdge(cost, checked)
            s.adjacency[i][j] = s.adjacency[j][i] = cost
        elif checked and not existing.checked:
            s.edges[key] = replace(existing, checked=True)

    def _remove_edge(self, i: int, j: int) -> None:
        s = self._s
        del s.edges[_edge_key(i, j)]
        del s.adjacency[i][j]
        del s.adjacency[j][i]

    def _edge_free_q(self, q1: np.ndarray, q2: np.ndarray) -> bool:
        self._edge_checks += 1
        return bool(self.geometry.edge_free(q1, q2, self.params.interpolation_steps))

    def _edge_free(self, i: int, j: int) -> bool:
        return self._edge_free_q(self._s.q[i], self._s.q[j])

    def _alive_ids(self) -> np.ndarray:
        return self._alive_points()[0]

    def _alive_points(self) -> tuple[np.ndarray, np.ndarray]:
        if self._alive_cache is None:
            s = self._s
            ids = np.flatnonzero(np.array(s.alive, dtype=bool))
            points = np.stack([s.x[i] for i in ids]) if len(ids) else np.empty((0, 3))
            self._alive_cache = (ids, points)
        return self._alive_cache

    def _nearest_alive(self, x: np.ndarray, k: int) -> list[int]:
        """Up to k alive node ids nearest to x (Cartesian), nearest first."""
        ids, points = self._alive_points()
        if len(ids) == 0:
            return []
        distances = np.linalg.norm(points - x, axis=1)
        order = np.argsort(distances, kind="stable")[:k]
        return [int(i) for i in ids[order]]

    def _nearest_refs(self, x: np.ndarray, staged: list[IkSolution]) -> list[int]:
        """The k nearest among graph nodes (ids >= 0) and staged samples (~index), nearest first."""
        graph_ids = self._nearest_alive(x, self.params.k)
        refs = graph_ids + [~i for i in range(len(staged))]
        distances = [float(np.linalg.norm(self._s.x[r] - x)) for r in graph_ids] + [
            float(np.linalg.norm(sample.x - x)) for sample in staged
        ]
        order = np.argsort(distances, kind="stable")[: self.params.k]
        return [refs[i] for i in order]

    def _ref_q(self, ref: int, staged: list[IkSolution]) -> np.ndarray:
        return self._s.q[ref] if ref >= 0 else staged[~ref].q

    def _nodes_at(self, point: np.ndarray) -> list[int]:
        """The alive nodes within library_resolution of point: a repeated query end reuses its placements."""
        ids, points = self._alive_points()
        if len(ids) == 0:
            return []
        return [int(i) for i in ids[np.linalg.norm(points - point, axis=1) <= self.params.library_resolution]]

    def _nearest_configuration(self, point: np.ndarray) -> np.ndarray | None:
        nearest = self._nearest_alive(point, 1)
        return self._s.q[nearest[0]] if nearest else None

    def _count_answer(self, result: PathResult) -> PathResult:
        with self._counter_lock:
            self._queries += 1
            self._library_hits += int(result.from_library)
        return result

    def _count_failure(self) -> None:
        with self._counter_lock:
            self._failed_queries += 1


def params_as_dict(params: GraphParams) -> dict[str, Any]:
    """JSON-ready parameters (for fingerprints and file metadata)."""
    # Cast by declared type so w_x=1 and w_x=1.0 give the same JSON (and fingerprint).
    return {f.name: (float if f.type == "float" else int)(getattr(params, f.name)) for f in fields(params)}
