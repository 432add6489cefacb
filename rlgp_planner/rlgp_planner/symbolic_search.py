"""Best-first symbolic search of R-LGP (paper Alg. 1: SymbolicSearch.argmin(heuristicCost(RG))).

The motion cost of an action depends on where the previous action left the end effector, so A* runs over
nodes keyed by (symbolic state, previous state, end-effector point): orderings of the same work that meet in
the same key merge, which keeps multi-object tasks tractable (a plain decision tree grows with every ordering).
The previous state is in the key because an action may not undo the one before it (placing an object back
where it was just picked): the rule that removes the pointless plans, and one that depends on the key only,
so merging stays exact.

Alg. 1 consumes plans one after another and feeds back infeasible prefixes, so the search keeps a trie of
*excluded* action sequences: every plan already returned and every rejected prefix. A node also carries its
position in that trie; once a sequence leaves the trie it can never be excluded, so such nodes merge freely.
Each next_plan() runs A* from the root against the current exclusions and so returns exactly the cheapest plan
not returned or rejected yet. Every expansion asks the provider once, for all its successors; restarts ask the
same pairs again, so wrap a provider that is slow or remote in heuristics.CachedProvider.

Node cost: g = sum of provider transition costs + action_cost * number of actions; h = action_cost * the fewest
actions that can still settle the open goal atoms (admissible and consistent). Goal nodes are not expanded.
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


_OFF_TRIE = -1  # the sequence has left every excluded sequence behind


class _ExclusionTrie:
    """Excluded action-index sequences; a sequence is excluded when one of its prefixes is."""

    def __init__(self) -> None:
        self._children: list[dict[int, int]] = [{}]
        self._excluded: list[bool] = [False]

    def exclude(self, sequence: Sequence[int]) -> None:
        position = 0
        for index in sequence:
            child = self._children[position].get(index)
            if child is None:
                child = len(self._children)
                self._children[position][index] = child
                self._children.append({})
                self._excluded.append(False)
            position = child
        self._excluded[position] = True

    def step(self, position: int, index: int) -> int | None:
        """Trie position after appending `index`; None when the longer sequence is excluded."""
        if position == _OFF_TRIE:
            return _OFF_TRIE
        child = self._children[position].get(index, _OFF_TRIE)
        return None if child != _OFF_TRIE and self._excluded[child] else child

    def excludes_everything(self) -> bool:
        return self._excluded[0]


@dataclass(eq=False)
class _Node:
    state: State
    parent: "_Node | None"
    action_index: int
    ee_point: np.ndarray
    transition_cost: float
    g: float
    trie_position: int

    def lineage(self) -> list["_Node"]:
        """Root first."""
        nodes: list[_Node] = []
        node: _Node | None = self
        while node is not None:
            nodes.append(node)
            node = node.parent
        return nodes[::-1]


class SymbolicSearch:
    """Yields distinct candidate plans, cheapest first; the caller prunes infeasible prefixes with reject().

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
        self._ee_start = self._checked_point(ee_start, "the initial end-effector position")
        self._index_of = {action: index for index, action in enumerate(self.actions)}
        self._exclusions = _ExclusionTrie()
        # The most goal atoms one action can settle; dividing by it keeps h admissible.
        self._max_goal_progress = max([1, *(len(a.add & problem.goal_pos) + len(a.delete & problem.goal_neg)
                                            for a in self.actions)])

    def next_plan(self) -> CandidatePlan | None:
        """The cheapest goal-reaching sequence not returned or rejected yet; None when exhausted or out of budget."""
        goal = self._search()
        if goal is None:
            return None
        nodes = goal.lineage()
        self._exclusions.exclude([n.action_index for n in nodes[1:]])
        return CandidatePlan(actions=tuple(self.actions[n.action_index] for n in nodes[1:]),
                             states=tuple(n.state for n in nodes),
                             ee_points=tuple(n.ee_point for n in nodes),
                             transition_costs=tuple(n.transition_cost for n in nodes[1:]),
                             estimated_cost=goal.g)

    def reject(self, prefix: Sequence[GroundAction]) -> None:
        """No plan starting with `prefix` will be returned (e.g. its switches have no feasible geometry)."""
        if not prefix:
            raise QueryError("reject(): the prefix must hold at least one action (an empty prefix would reject every plan)")
        unknown = [str(action) for action in prefix if action not in self._index_of]
        if unknown:
            raise QueryError(f"reject(): action {unknown[0]} is not a ground action of problem '{self.problem.name}'")
        self._exclusions.exclude([self._index_of[action] for action in prefix])

    def _search(self) -> _Node | None:
        self.status = SearchStatus.RUNNING
        if self._exclusions.excludes_everything():
            self.status = SearchStatus.EXHAUSTED
            return None
        open_list: list[tuple[float, float, int, _Node]] = []
        closed: set[tuple[State, State | None, bytes, int]] = set()
        pushes = 0

        def push(node: _Node) -> None:
            nonlocal pushes
            h = self._heuristic(node.state)
            # Ties: fewer open goals first, then insertion order, so equal inputs give equal plans.
            heapq.heappush(open_list, (node.g + h, h, pushes, node))
            pushes += 1

        push(_Node(self.problem.init, None, -1, self._ee_start, 0.0, 0.0, 0))
        while open_list:
            if self.deadline is not None and time.monotonic() >= self.deadline:
                self.status = SearchStatus.DEADLINE
                return None
            node = heapq.heappop(open_list)[3]
            previous = node.parent.state if node.parent is not None else None
            key = (node.state, previous, node.ee_point.tobytes(), node.trie_position)
            if key in closed:
                continue
            if self.problem.is_goal(node.state):
                return node
            if self.node_budget is not None and self.nodes_expanded >= self.node_budget:
                self.status = SearchStatus.NODE_BUDGET
                return None
            closed.add(key)
            for child in self._expand(node, previous):
                push(child)
        self.status = SearchStatus.EXHAUSTED
        return None

    def _expand(self, node: _Node, previous: State | None) -> list[_Node]:
        """Successors that are applicable, not excluded, not an undo and reachable, priced in one provider call."""
        self.nodes_expanded += 1
        candidates: list[tuple[int, State, int, np.ndarray]] = []
        for index, action in enumerate(self.actions):
            if not action.applicable(node.state):
                continue
            next_state = action.apply(node.state)
            trie_position = self._exclusions.step(node.trie_position, index)
            if trie_position is None or next_state == previous:
                continue
            ee_point = self._checked_point(self.ee_target(action, node.state), f"ee_target({action})")
            candidates.append((index, next_state, trie_position, ee_point))
        if not candidates:
            return []
        costs = self._costs([(node.ee_point, ee_point) for *_, ee_point in candidates])
        return [_Node(next_state, node, index, ee_point, cost, node.g + cost + self.action_cost, trie_position)
                for (index, next_state, trie_position, ee_point), cost in zip(candidates, costs) if cost != math.inf]

    def _heuristic(self, state: State) -> float:
        return self.action_cost * math.ceil(self.problem.unsatisfied_goals(state) / self._max_goal_progress)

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
