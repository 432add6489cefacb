"""Reachability-guided LGP (paper Alg. 1): symbolic search -> switch optimisation -> full-path optimisation.

Level 1 orders candidate action sequences by the motion cost between the end-effector points of consecutive
actions, asked of a heuristic provider in batches (the reachability graph, straight-line distance, or nothing).
Level 2 optimises a configuration per kinematic switch; an infeasible switch prunes every sequence with that
prefix. Level 3 optimises the whole-body trajectory through all phases, initialised from the graph's joint-space
waypoints (getWaypoints) or, for the baselines, by linear interpolation between keyframes, and checks it with coal
at fine resolution. A failure at level 3 sends the search on to the next candidate (replanning), within the
caller's time budget, and prunes the prefix up to the failing phase: keyframes and phases are cached per plan()
call, so a candidate with that prefix would fail the same way. A candidate that comes back to a symbolic state it
was in (take the knob, open, take it, close) is pruned before any geometry is solved.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Callable, Protocol, Sequence

import numpy as np

from rlgp_core.errors import Cancelled, ConfigError, QueryError, RlgpError, ServiceUnavailable
from rlgp_core.robot_model import RobotModel
from rlgp_core.world import World

from .heuristics import CachedProvider, EuclideanHeuristic, HeuristicProvider, NoHeuristic
from .path_optimisation import PathInit, PathOptimiser, PathParams
from .pddl_model import Domain, GroundAction, Problem, State, parse_problem, problem_from_world, with_capacities
from .switch_optimiser import KeyframeParams, SwitchOptimiser, SwitchResult
from .symbolic_search import SymbolicSearch
from .trajectory import Trajectory


class Heuristic(StrEnum):
    """What level 1 prices a move with."""

    REACHABILITY = "reachability"  # the reachability graph's path cost (the paper)
    EUCLIDEAN = "euclidean"  # straight-line distance of the end effector
    NONE = "none"  # nothing: uniform-cost search over action counts


KNOB_STANDOFF = 0.1  # m the palm stays in front of the knob along the drawer axis (the knob itself is an obstacle)
ABOVE_SUPPORT = 0.15  # m above a tray floor / table top / drawer floor where a placing hand is, for the heuristic
# m above an object's centre where a grasping hand is by default (a top grasp's palm; the HSR's grasp.depth): the
# object's centre itself puts the fingers into the surface under a small object, which the graph's IK rightly calls
# unreachable
GRASP_STANDOFF = 0.08
# cost of a move the reachability graph could not confirm (see ReachabilityHeuristic): above the graph's own costs
# for a move across a room (Eq. 3 costs of 4-12 in the paper's worlds), so confirmed plans come first
UNCONFIRMED_PENALTY = 20.0
UNCONFIRMED_COST_PER_METRE = 5.0
# a grasp level 2 found infeasible costs this much more wherever the objects within BLOCKING_RADIUS (m) of it stand
# as they stood then (SymbolicSearch.penalise): the search moves the neighbour out of the way first; the same for a
# placement beside the objects already on or in its target
BLOCKED_SWITCH_PENALTY = 20.0
BLOCKING_RADIUS = 0.6


class ReachabilityQueries(Protocol):
    """What the planner needs of the reachability graph: in-process ReachabilityService or the ROS client."""

    def heuristic_costs(self, pairs: Sequence[tuple[np.ndarray, np.ndarray]]) -> list: ...  # items with .cost, .ok

    def path(self, start: np.ndarray, goal: np.ndarray): ...  # .configurations (n, nq), .cost


class ReachabilityHeuristic:
    """heuristicCost(RG) of Alg. 1: the graph's path cost h between two end-effector points.

    A move the graph cannot confirm (its sampled IK found no configuration for an end point, or no path) is not
    pruned: it costs UNCONFIRMED_PENALTY plus UNCONFIRMED_COST_PER_METRE per metre, after every confirmed move of
    similar length, and level 2 decides. Measured: cans on a cabinet's low step that level 2 grasps were unreachable
    for the graph in 3 of 100 generated table-clearing worlds. A move to or from a point inside an obstacle (of
    `world`, when given) is unreachable (inf)."""

    def __init__(self, queries: ReachabilityQueries, world: World | None = None):
        self.queries = queries
        self.world = world

    def costs(self, pairs: Sequence[tuple[np.ndarray, np.ndarray]]) -> list[float]:
        pairs = list(pairs)
        answers = self.queries.heuristic_costs(pairs)
        return [
            answer.cost if answer.ok else self._unconfirmed(start, goal)
            for (start, goal), answer in zip(pairs, answers)
        ]

    def _unconfirmed(self, start: np.ndarray, goal: np.ndarray) -> float:
        if self.world is None or any(
            self.world.point_in_obstacle(p, include_objects=False) is not None for p in (start, goal)
        ):
            return math.inf
        distance = float(np.linalg.norm(np.asarray(goal, float) - np.asarray(start, float)))
        return UNCONFIRMED_PENALTY + UNCONFIRMED_COST_PER_METRE * distance


@dataclass(frozen=True)
class PlannerParams:
    heuristic: Heuristic = Heuristic.REACHABILITY  # a Heuristic or its value
    init: PathInit | None = None  # level-3 initialisation (a PathInit or its value); None: waypoints with the graph,
    # linear without
    time_budget: float = 60.0  # s for the whole plan() call
    node_budget: int = 50000  # symbolic expansions
    action_cost: float = 2.0  # per action, in heuristic-cost units: a grasp or release is not free
    max_candidates: int = 100
    # Level 1 is exact A* for tasks of at most exact_search_goals goal atoms (up to 4 objects: under 100 expansions)
    # and weighted A* with search_weight beyond, where exact search grows 4-5x per object (sorting, 8 objects: about
    # 22,000 expansions). With 1.25, 8 objects took at most 328 and their plans cost 1 % more than the optimum on
    # average (3 % at most); each plan's cost is proven within the weight (PlanMetrics.suboptimality_bound).
    search_weight: float = 1.25
    exact_search_goals: int = 4
    # expansions one weighted candidate may take before the weight rises (1.25 -> 1.5 -> 2 ...): where near-equal
    # orderings abound (cheap re-picks from trays) 30,000 expansions at 1.25 found no plan
    search_patience: int = 500
    seed: int = 0
    keyframes: KeyframeParams = field(default_factory=KeyframeParams)
    path: PathParams = field(default_factory=PathParams)

    def __post_init__(self) -> None:
        # frozen: the values become the enums they name; a value no member has is the error
        try:
            object.__setattr__(self, "heuristic", Heuristic(self.heuristic))
        except ValueError:
            raise ConfigError(
                f"planner: heuristic must be one of {[str(h) for h in Heuristic]}, got {self.heuristic!r}"
            ) from None
        try:
            object.__setattr__(self, "init", None if self.init is None else PathInit(self.init))
        except ValueError:
            raise ConfigError(
                f"planner: init must be one of {[str(i) for i in PathInit]} or None, got {self.init!r}"
            ) from None
        if not (math.isfinite(self.time_budget) and self.time_budget > 0):
            raise ConfigError(f"planner: time_budget must be a positive number of seconds, got {self.time_budget}")
        if self.max_candidates < 1 or self.node_budget < 1:
            raise ConfigError("planner: max_candidates and node_budget must be at least 1")
        if not (math.isfinite(self.search_weight) and self.search_weight >= 1.0):
            raise ConfigError(
                f"planner: search_weight must be a finite number >= 1 (1 = exact search), got {self.search_weight}"
            )
        if self.exact_search_goals < 0:
            raise ConfigError(f"planner: exact_search_goals must be >= 0, got {self.exact_search_goals}")
        if self.search_patience < 1:
            raise ConfigError(f"planner: search_patience must be at least 1, got {self.search_patience}")
        if self.keyframes.margins != self.path.margins:
            # level 3 starts and ends at level 2's keyframes: with other margins they would violate its constraints
            raise ConfigError(
                f"planner: keyframes.margins ({self.keyframes.margins}) and path.margins "
                f"({self.path.margins}) must be the same"
            )

    @property
    def path_init(self) -> PathInit:
        if self.init is not None:
            return self.init
        return PathInit.WAYPOINTS if self.heuristic is Heuristic.REACHABILITY else PathInit.LINEAR


@dataclass(frozen=True)
class PlanMetrics:
    planning_time: float = 0.0
    symbolic_time: float = 0.0
    switch_time: float = 0.0
    path_time: float = 0.0
    base_path_length: float = 0.0
    num_steps: int = 0
    cost: float = math.inf
    nodes_expanded: int = 0
    replans: int = 0
    # the search weight in use at the end: the plan's symbolic cost is at most this times the cheapest candidate's
    suboptimality_bound: float = 1.0


@dataclass(frozen=True, eq=False)
class Plan:
    success: bool
    message: str
    task: str
    actions: tuple[GroundAction, ...] = ()
    states: tuple[State, ...] = ()
    trajectory: Trajectory | None = None
    metrics: PlanMetrics = PlanMetrics()

    @property
    def action_names(self) -> list[str]:
        return [str(a) for a in self.actions]


ProgressCallback = Callable[[str, int, float, float], None]  # (level, nodes expanded, best cost, elapsed s)


def half_height(body) -> float:
    """Half the height of an upright object (its frame is at its centre)."""
    return max(abs(p.X_BP[2, 3]) + p.size[2 if p.shape == "box" else 1] / 2 for p in body.primitives)


def support_of(world: World, name: str) -> str:
    """The table, tray, cabinet or drawer an object rests on (the body just below its bottom face)."""
    body = world.bodies[name]
    below = body.X_WB[:3, 3] - np.array([0.0, 0.0, half_height(body) + 0.01])
    support = world.point_in_obstacle(below, include_objects=False)
    if support is None:
        raise ConfigError(
            f"world '{world.name}' ({world.source}): object '{name}' rests on nothing "
            f"(no table, tray, cabinet or drawer under {np.round(below, 3).tolist()})"
        )
    return support


def problem_for_world(world: World, domain: Domain) -> Problem:
    """The PDDL problem of a world file: initial supports from the geometry, the goal from the file."""
    description = {
        "name": world.name,
        "objects": [{"name": o.name, "support": support_of(world, o.name)} for o in world.objects()],
        "tables": [t.name for t in world.tables()],
        "cabinets": [b.name for b in world.bodies.values() if b.kind == "cabinet"],
        "trays": [t.name for t in world.trays()],
        "drawers": [{"name": d.name, "open": d.opening > 1e-3} for d in world.drawers.values()],
        "goal": [list(fact) for fact in world.goal],
    }
    problem = parse_problem(problem_from_world(description, domain), domain, f"{world.source} (generated problem)")
    return with_capacities(problem, container_capacities(world, problem))


def container_capacities(world: World, problem: Problem) -> dict[str, int]:
    """World.capacity of the problem's trays and drawers (a task file may name only some of the world's)."""
    containers = [t.name for t in world.trays()] + list(world.drawers)
    capacities: dict[str, int] = {}
    for name in containers:
        if name in problem.objects:
            capacity = world.capacity(name)
            if capacity is None:  # World.capacity is None only for tables and cabinets
                raise QueryError(f"world '{world.name}': container {name!r} has no capacity")
            capacities[name] = capacity
    return capacities


def _penalise_blocked_grasp(
    search: SymbolicSearch, problem: Problem, world: World, candidate, failure: SwitchResult
) -> None:
    """After level 2 found a grasp of an object where it started infeasible: the same grasp in any state where the
    objects near it (BLOCKING_RADIUS) still stand where they started, and the drawers are as they were, is
    penalised (more obstacles only make a grasp harder). Measured on 6-object sorting, seed 0: 5 candidates in a
    row grasped the same box beside the same unmoved neighbour, about 2 s of level 2 each. Nothing is learnt when
    an object placed by the candidate stands near it (its pose was level 2's choice, not the state's)."""
    index = failure.failed_index
    action = candidate.actions[index]
    if action.switch.kind != "grasp":
        return
    state = candidate.states[index]
    initial = {atom[1]: atom for atom in problem.init if atom[0] in ("on", "in")}
    name = action.switch.object
    if initial.get(name) not in state or name not in world.bodies:
        return
    world_then = failure.keyframes[-1].world_after if failure.keyframes else world
    centre = world.bodies[name].X_WB[:2, 3]
    facts = {initial[name]} | {atom for atom in state if atom[0] in ("open", "closed")}
    for other, atom in initial.items():
        if other == name or other not in world_then.bodies:
            continue
        if np.linalg.norm(world_then.bodies[other].X_WB[:2, 3] - centre) <= BLOCKING_RADIUS:
            if atom not in state:
                return
            facts.add(atom)
    search.penalise(action, frozenset(facts), BLOCKED_SWITCH_PENALTY)


def _penalise_blocked_place(search: SymbolicSearch, candidate, failure: SwitchResult) -> None:
    """After level 2 found a placement infeasible beside the objects already on or in its target: the same placement
    is penalised in any state where those objects are there (the search fills the target in another order first).
    Measured on 8-object sorting, seed 4: two candidates in a row, differing only in the order of two boxes of
    another colour, each spent about 15 s of level 2 failing the same second box into the same tray. Nothing is
    learnt for an empty target: the placement then failed for reasons of its own."""
    action = candidate.actions[failure.failed_index]
    if action.switch.kind not in ("place", "drop"):
        return
    state = candidate.states[failure.failed_index]
    beside = frozenset(atom for atom in state if atom[0] in ("on", "in") and atom[2] == action.switch.target)
    if beside:
        search.penalise(action, beside, BLOCKED_SWITCH_PENALTY)


def _first_repeat(states: Sequence[State]) -> int | None:
    """The number of actions after which a sequence first returns to a state it was in before, or None."""
    seen = set()
    for index, state in enumerate(states):
        if state in seen:
            return index
        seen.add(state)
    return None


class EndEffectorTargets:
    """ee_target(action, state) of the search: where the hand is when the action's switch happens.

    Everything that depends only on the world is computed once here: the search calls this per successor.
    """

    def __init__(self, world: World, grasp_standoff: float = GRASP_STANDOFF):
        """grasp_standoff: palm above the object's centre in a top grasp (the robot config's grasp.depth)."""
        self.world = world
        self._initial = {
            o.name: (o.X_WB[:3, 3] + (0.0, 0.0, grasp_standoff), support_of(world, o.name)) for o in world.objects()
        }
        self._above = {
            b.name: self._above_support(world, b.name) for b in world.bodies.values() if b.kind in ("table", "tray")
        }
        # where the hand grasps an object that an earlier action put on a table or tray: at its palm height above
        # the surface, not at the placing hand's point, so taking it out again is priced as the motion it is
        self._placed = {
            (o.name, support): np.array(
                [above[0], above[1], world.surface_height(support) + half_height(o) + grasp_standoff]
            )
            for o in world.objects()
            for support, above in self._above.items()
        }
        self._knob: dict[tuple[str, bool], np.ndarray] = {}
        for drawer in world.drawers.values():
            opened = world.with_drawer_opening(drawer.name, drawer.max_opening)
            self._above[drawer.name] = self._above_support(opened, drawer.name)
            for is_open, state_world in ((False, world.with_drawer_opening(drawer.name, 0.0)), (True, opened)):
                self._knob[drawer.name, is_open] = state_world.knob_position(drawer.name) + KNOB_STANDOFF * np.asarray(
                    drawer.axis_W, float
                )

    @staticmethod
    def _above_support(world: World, target: str) -> np.ndarray:
        centre = world.drawers[target].X_WD[:3, 3] if target in world.drawers else world.bodies[target].X_WB[:3, 3]
        return np.array([centre[0], centre[1], world.surface_height(target) + ABOVE_SUPPORT])

    def __call__(self, action: GroundAction, state: State) -> np.ndarray:
        switch = action.switch
        if switch.kind == "grasp":
            position, initial_support = self._initial[switch.object]
            moved_to = [atom[2] for atom in state if atom[0] == "on" and atom[1] == switch.object]
            if moved_to and moved_to[0] != initial_support and moved_to[0] in self._above:
                return self._placed[switch.object, moved_to[0]]  # re-picked where an earlier action put it
            return position
        if switch.kind in ("place", "drop"):
            if switch.target is None:  # ground actions of place and drop always name their target
                raise QueryError(f"ee_target: {action} has no target")
            return self._above[switch.target]
        # knob switches: open_drawer ends at the opened knob, close_drawer at the closed one
        if switch.kind == "open_drawer":
            return self._knob[switch.object, True]
        if switch.kind == "close_drawer":
            return self._knob[switch.object, False]
        return self._knob[switch.object, ("open", switch.object) in state]


class LgpPlanner:
    """Algorithm 1. Build once per robot (CasADi models are compiled here), then plan() many tasks."""

    def __init__(
        self,
        robot: RobotModel,
        domain: Domain,
        params: PlannerParams = PlannerParams(),
        reachability: ReachabilityQueries | None = None,
    ):
        needs_graph = params.heuristic is Heuristic.REACHABILITY or params.path_init is PathInit.WAYPOINTS
        if needs_graph and reachability is None:
            raise ConfigError(
                "planner: the reachability heuristic and waypoint initialisation need a reachability "
                "graph (service or in-process)"
            )
        self.robot, self.domain, self.params = robot, domain, params
        self.reachability = reachability
        self.switches = SwitchOptimiser(robot, params.keyframes)
        self.paths = PathOptimiser(robot, params.path, self.switches.model)

    def _provider(self, world: World) -> HeuristicProvider:
        if self.params.heuristic is Heuristic.REACHABILITY:
            if self.reachability is None:  # refused by __init__
                raise ConfigError("planner: the reachability heuristic needs a reachability graph")
            return CachedProvider(ReachabilityHeuristic(self.reachability, world))
        return CachedProvider(EuclideanHeuristic() if self.params.heuristic is Heuristic.EUCLIDEAN else NoHeuristic())

    def start_configuration(self, world: World) -> np.ndarray:
        q = self.robot.home.copy()
        q[:3] = world.robot_start
        return q

    def plan(
        self,
        world: World,
        problem: Problem | None = None,
        q_start: np.ndarray | None = None,
        progress: ProgressCallback | None = None,
        should_cancel: Callable[[], bool] | None = None,
        log: Callable[[str], None] | None = None,
    ) -> Plan:
        """A verified plan, or success=False with a message saying what failed; never raises on a bad task."""
        started = time.perf_counter()
        params = self.params
        deadline = time.monotonic() + params.time_budget
        try:
            problem = (
                problem_for_world(world, self.domain)
                if problem is None
                else problem
                if problem.capacities
                else with_capacities(problem, container_capacities(world, problem))
            )
        except RlgpError as error:
            return Plan(False, f"task not understood: {error}", world.name)
        q_start = self.start_configuration(world) if q_start is None else np.asarray(q_start, float)
        ee_targets = EndEffectorTargets(world, self.robot.config.grasp_depth)
        exact = len(problem.goal_pos) + len(problem.goal_neg) <= params.exact_search_goals
        search = SymbolicSearch(
            problem,
            self._provider(world),
            ee_targets,
            self.robot.ee_position(q_start),
            action_cost=params.action_cost,
            node_budget=params.node_budget,
            deadline=deadline,
            weight=1.0 if exact else params.search_weight,
            patience=params.search_patience,
            should_stop=should_cancel,
        )
        rng = np.random.default_rng(params.seed)

        def out_of_time() -> bool:
            return time.monotonic() > deadline

        def stop_switches() -> bool:  # level 2 has no deadline of its own: its IPOPT solves stop at the budget too
            return (should_cancel is not None and should_cancel()) or out_of_time()

        # candidates share prefixes: a switch or phase solved (or failed) for one is not solved again for the next
        keyframe_cache: dict = {}
        phase_cache: dict = {}
        times = {"symbolic": 0.0, "switch": 0.0, "path": 0.0}
        replans, last_failure = 0, "no candidate action sequence was tried"
        report = progress or (lambda *args: None)
        say = log or (lambda text: None)

        def metrics(**extra) -> PlanMetrics:
            return PlanMetrics(
                planning_time=time.perf_counter() - started,
                symbolic_time=times["symbolic"],
                switch_time=times["switch"],
                path_time=times["path"],
                nodes_expanded=search.nodes_expanded,
                replans=replans,
                suboptimality_bound=search.weight,
                **extra,
            )

        level = "symbolic"
        try:
            for _ in range(params.max_candidates):
                if should_cancel is not None and should_cancel():
                    return Plan(False, "cancelled", world.name, metrics=metrics())
                if out_of_time():
                    return Plan(
                        False,
                        f"time budget of {params.time_budget:.1f} s used up after {replans} replans; "
                        f"last failure: {last_failure}",
                        world.name,
                        metrics=metrics(),
                    )
                level = "symbolic"
                report(level, search.nodes_expanded, math.inf, time.perf_counter() - started)
                t0 = time.perf_counter()
                try:
                    candidate = search.next_plan()
                except Cancelled:
                    raise
                except RlgpError as error:
                    return Plan(False, f"symbolic search failed: {error}", world.name, metrics=metrics())
                times["symbolic"] += time.perf_counter() - t0
                if candidate is None:
                    return Plan(
                        False,
                        f"no feasible action sequence ({search.status.value}) after {replans} replans; "
                        f"last failure: {last_failure}",
                        world.name,
                        metrics=metrics(),
                    )
                if not math.isfinite(candidate.estimated_cost):
                    return Plan(
                        False,
                        "every action sequence has an unreachable step (infinite heuristic cost)",
                        world.name,
                        metrics=metrics(),
                    )
                loop = _first_repeat(candidate.states)
                if loop is not None:
                    # the actions between two visits of one symbolic state undo each other (take the knob, open the
                    # drawer, take it, close it): every plan through that prefix has a shorter twin
                    search.reject(candidate.actions[:loop])
                    continue
                level = "switch"
                report(level, search.nodes_expanded, candidate.estimated_cost, time.perf_counter() - started)
                t0 = time.perf_counter()
                # level 2 seeds itself by IK at each grasp/placement pose; the graph's node reaches the bare EE point
                # (palm at the object centre), a poorer start for the pose-constrained NLP
                switch_result = self.switches.solve(
                    world, candidate.switches, q_start, rng, cache=keyframe_cache, should_stop=stop_switches
                )
                times["switch"] += time.perf_counter() - t0
                if not switch_result.success:
                    if switch_result.failed_index is None:  # a failed SwitchResult names the failing switch
                        raise RuntimeError(
                            f"switch optimisation failed without a failed switch: {switch_result.reason}"
                        )
                    search.reject(candidate.actions[: switch_result.failed_index + 1])
                    _penalise_blocked_grasp(search, problem, world, candidate, switch_result)
                    _penalise_blocked_place(search, candidate, switch_result)
                    replans += 1
                    last_failure = switch_result.reason
                    say(f"candidate {[str(a) for a in candidate.actions]} pruned: {last_failure}")
                    continue
                level = "path"
                report(level, search.nodes_expanded, candidate.estimated_cost, time.perf_counter() - started)
                try:
                    guided = params.path_init is PathInit.WAYPOINTS
                    guidance_paths = self._waypoints(candidate.ee_points) if guided else None
                except ServiceUnavailable as error:
                    # not an unreachable pair: planning on without the graph would hide it
                    return Plan(False, f"getWaypoints failed: {error}", world.name, metrics=metrics())
                guidance = (
                    [path[1:-1] if path is not None and len(path) > 2 else None for path in guidance_paths]
                    if guidance_paths
                    else None
                )
                t0 = time.perf_counter()
                path_result = self.paths.solve(
                    world,
                    q_start,
                    switch_result.keyframes,
                    guidance=guidance,
                    init=params.path_init,
                    cache=phase_cache,
                    deadline=deadline,
                    should_stop=should_cancel,
                )
                times["path"] += time.perf_counter() - t0
                if not path_result.success:
                    replans += 1
                    last_failure = f"full-path optimisation: {path_result.reason}"
                    if path_result.failed_phase is not None and not out_of_time():
                        # the same prefix gives the same keyframes, guidance and so the same failing phase
                        search.reject(candidate.actions[: path_result.failed_phase + 1])
                    say(f"candidate {[str(a) for a in candidate.actions]} replanned: {last_failure}")
                    continue
                trajectory = path_result.trajectory
                if trajectory is None:  # a successful PathResult has its trajectory
                    raise RuntimeError("full-path optimisation succeeded without a trajectory")
                return Plan(
                    True,
                    "",
                    world.name,
                    candidate.actions,
                    candidate.states,
                    trajectory,
                    metrics(
                        base_path_length=trajectory.base_path_length(),
                        num_steps=len(candidate.actions),
                        cost=candidate.estimated_cost,
                    ),
                )
        except Cancelled as stopped:  # a cancel seen inside a level's work (IPOPT, search, a service call)
            if level == "switch" and out_of_time() and not (should_cancel is not None and should_cancel()):
                return Plan(
                    False,
                    f"time budget of {params.time_budget:.1f} s used up in the switch level after {replans} "
                    f"replans ({stopped}); last failure: {last_failure}",
                    world.name,
                    metrics=metrics(),
                )
            return Plan(False, f"cancelled in the {level} level ({stopped})", world.name, metrics=metrics())
        return Plan(
            False,
            f"gave up after {params.max_candidates} candidates; last failure: {last_failure}",
            world.name,
            metrics=metrics(),
        )

    def _waypoints(self, ee_points: Sequence[np.ndarray]) -> list[np.ndarray | None]:
        """getWaypoints(RG, n): the graph's joint-space path between consecutive end-effector points."""
        paths: list[np.ndarray | None] = []
        for a, b in zip(ee_points[:-1], ee_points[1:]):
            if self.reachability is None:  # refused by __init__ for waypoint initialisation
                raise ConfigError("planner: waypoint initialisation needs a reachability graph")
            try:
                paths.append(np.asarray(self.reachability.path(a, b).configurations))
            except QueryError:
                paths.append(None)
        return paths
