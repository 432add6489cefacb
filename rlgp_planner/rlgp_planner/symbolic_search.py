"""Best-first symbolic search of R-LGP (paper Alg. 1: SymbolicSearch.argmin(heuristicCost(RG))).

The search runs over LGP's decision tree: a node is an action sequence, not just a symbolic state, because the
motion cost of the next action depends on where the previous one left the end effector, and because the switch
optimiser rejects action *prefixes* (reject(prefix) must not hide a different sequence that reaches the same
state). Two rules keep the tree finite and useful: a sequence never revisits a symbolic state it passed through
(that would repeat symbolic work), and goal nodes are not expanded (they are candidate plans).

Node cost: g = sum of provider transition costs + action_cost * number of actions; h = action_cost * the fewest
actions that can still satisfy the open goal atoms (admissible and consistent), so plans come out cheapest first.
"""
from __future__ import annotations

import enum
import heapq
import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from rlgp_reachability_srv.errors import ConfigError, QueryError

from .heuristics import HeuristicProvider
from .pddl_model import GroundAction, Problem, State, Switch, ground_actions

EeTarget = Callable[[GroundAction, State], np.ndarray]
"""End-effector position of an action, given the symbolic state the action is applied in."""


@dataclass(frozen=True)
class CandidatePlan:
    """A goal-reaching action sequence; states and ee_points start with the initial ones (one more than actions)."""

    actions: tuple[GroundAction, ...]
    states: tuple[State, ...]
    ee_points: tuple[np.ndarray, ...]
    transition_costs: tuple[float, ...]
    estimated_cost: float

    @property
    def switches(self) -> tuple[Switch, ...]:
        return tuple(action.switch for action in self.actions)


class SearchStatus(enum.Enum):
    RUNNING = "running"
    EXHAUSTED = "exhausted"
    NODE_BUDGET = "node_budget"
    DEADLINE = "deadline"


@dataclass(eq=False)
class _Node:
    state: State
    parent: "_Node | None"
    path: tuple[int, ...]
    ee_point: np.ndarray
    transition_cost: float
    g: float

    def lineage(self) -> list["_Node"]:
        """Root first."""
        nodes: list[_Node] = []
        node: _Node | None = self
        while node is not None:
            nodes.append(node)
            node = node.parent
        return nodes[::-1]


class SymbolicSearch:
    """Yields candidate plans best first; the caller prunes infeasible prefixes with reject().

    `deadline` is a time.monotonic() value; `node_budget` caps expansions over the search's whole life.
    """

    def __init__(self, problem: Problem, provider: HeuristicProvider, ee_target: EeTarget, ee_start: np.ndarray, *,
                 action_cost: float = 0.1, node_budget: int | None = None, deadline: float | None = None) -> None:
        if not (math.isfinite(action_cost) and action_cost >= 0.0):
            raise ConfigError(f"symbolic search: action_cost must be a finite number >= 0, got {action_cost}")
        if node_budget is not None and node_budget < 1:
            raise ConfigError(f"symbolic search: node_budget must be at least 1 or None (unlimited), got {node_budget}")
        self.problem = problem
        self.provider = provider
        self.ee_target = ee_target
        self.action_cost = action_cost
        self.node_budget = node_budget
        self.deadline = deadline
        self.actions = ground_actions(problem)
        self.nodes_expanded = 0
        self.status = SearchStatus.RUNNING
        self._index_of = {action: index for index, action in enumerate(self.actions)}
        self._rejected: set[tuple[int, ...]] = set()
        # The most goal atoms one action can settle; dividing by it keeps h admissible.
        self._max_goal_progress = max([1, *(len(a.add & problem.goal_pos) + len(a.delete & problem.goal_neg)
                                            for a in self.actions)])
        self._open: list[tuple[float, float, int, _Node]] = []
        self._pushes = 0
        root = _Node(problem.init, None, (), self._checked_point(ee_start, "the initial end-effector position"), 0.0, 0.0)
        self._push(root)

    def next_plan(self) -> CandidatePlan | None:
        """The cheapest goal-reaching sequence not returned or rejected yet; None when exhausted or out of budget."""
        while self._open:
            if self.deadline is not None and time.monotonic() >= self.deadline:
                self.status = SearchStatus.DEADLINE
                return None
            node = self._open[0][3]
            if self._is_rejected(node.path):
                heapq.heappop(self._open)
                continue
            if self.problem.is_goal(node.state):
                heapq.heappop(self._open)
                return self._plan(node)
            if self.node_budget is not None and self.nodes_expanded >= self.node_budget:
                self.status = SearchStatus.NODE_BUDGET
                return None
            heapq.heappop(self._open)
            self._expand(node)
        self.status = SearchStatus.EXHAUSTED
        return None

    def reject(self, prefix: Sequence[GroundAction]) -> None:
        """No plan starting with `prefix` will be returned (e.g. its switches have no feasible geometry)."""
        if not prefix:
            raise QueryError("reject(): the prefix must hold at least one action (an empty prefix would reject every plan)")
        indices = []
        for action in prefix:
            if action not in self._index_of:
                raise QueryError(f"reject(): action {action} is not a ground action of problem '{self.problem.name}'")
            indices.append(self._index_of[action])
        self._rejected.add(tuple(indices))

    def _is_rejected(self, path: tuple[int, ...]) -> bool:
        return bool(self._rejected) and any(path[:length] in self._rejected for length in range(1, len(path) + 1))

    def _heuristic(self, state: State) -> float:
        return self.action_cost * math.ceil(self.problem.unsatisfied_goals(state) / self._max_goal_progress)

    def _push(self, node: _Node) -> None:
        h = self._heuristic(node.state)
        # Ties: fewer open goals first, then insertion order, so equal inputs give equal plans.
        heapq.heappush(self._open, (node.g + h, h, self._pushes, node))
        self._pushes += 1

    def _expand(self, node: _Node) -> None:
        self.nodes_expanded += 1
        visited = {ancestor.state for ancestor in node.lineage()}
        successors: list[tuple[int, State, np.ndarray]] = []
        for index, action in enumerate(self.actions):
            if not action.applicable(node.state):
                continue
            next_state = action.apply(node.state)
            if next_state in visited or node.path + (index,) in self._rejected:
                continue
            successors.append((index, next_state, self._checked_point(self.ee_target(action, node.state), f"ee_target({action})")))
        if not successors:
            return
        costs = self._costs([(node.ee_point, ee_point) for _, _, ee_point in successors])
        for (index, next_state, ee_point), cost in zip(successors, costs):
            if cost == math.inf:
                continue
            self._push(_Node(next_state, node, node.path + (index,), ee_point, cost, node.g + cost + self.action_cost))

    def _costs(self, pairs: list[tuple[np.ndarray, np.ndarray]]) -> list[float]:
        costs = [float(c) for c in self.provider.costs(pairs)]
        if len(costs) != len(pairs):
            raise QueryError(f"{type(self.provider).__name__} returned {len(costs)} costs for {len(pairs)} pairs")
        for (start, goal), cost in zip(pairs, costs):
            if math.isnan(cost) or cost < 0.0:
                raise QueryError(f"{type(self.provider).__name__} returned cost {cost} for {start} -> {goal}; "
                                 f"a cost is a number >= 0, or math.inf when unreachable")
        return costs

    @staticmethod
    def _checked_point(point: np.ndarray, what: str) -> np.ndarray:
        array = np.asarray(point, dtype=float)
        if array.ndim != 1 or array.size == 0 or not np.isfinite(array).all():
            raise QueryError(f"{what} must be a finite 1-D point such as [x, y, z], got {point!r}")
        return array

    def _plan(self, goal: _Node) -> CandidatePlan:
        nodes = goal.lineage()
        return CandidatePlan(actions=tuple(self.actions[i] for i in goal.path),
                             states=tuple(n.state for n in nodes),
                             ee_points=tuple(n.ee_point for n in nodes),
                             transition_costs=tuple(n.transition_cost for n in nodes[1:]),
                             estimated_cost=goal.g)
