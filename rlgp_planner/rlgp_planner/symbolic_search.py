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
not returned or rejected yet. Every expansion asks the provider once, for all its successors and the moves their
bounds need (the first search asks the root's in one batch before); restarts ask the same pairs again, so wrap a
provider that is slow or remote in heuristics.CachedProvider.

Node cost: g = sum of provider transition costs + action_cost * number of actions; h = RemainingCostBound, a lower
bound of the remaining cost built from the provider's own costs: admissible for any provider with costs >= 0, and
consistent, so exact A* needs no reopening. Goal nodes are not expanded. With weight w > 1 the search orders nodes
by g + w h (weighted A*): far fewer expansions, and each plan costs at most w times the cheapest plan not returned
or rejected yet (CandidatePlan.suboptimality_bound); w = 1 is exact. A weighted search that spends `patience`
expansions on one plan raises its weight to 1 + 2 (w - 1) and starts that plan over (1.25 -> 1.5 -> 2 -> 3 ...):
where many orderings cost nearly the same, a greedier search still finds one soon, and says how far it may be off.
"""

from __future__ import annotations

import enum
import heapq
import math
import time
from dataclasses import dataclass
from typing import Callable, Final, Literal, Sequence

import numpy as np

from rlgp_core.errors import Cancelled, ConfigError, QueryError

from .heuristics import HeuristicProvider
from .pddl_model import Atom, GroundAction, Problem, State, Switch, SwitchKind, ground_actions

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
    suboptimality_bound: float = 1.0  # estimated_cost <= this * the cheapest plan not returned or rejected before

    @property
    def switches(self) -> tuple[Switch, ...]:
        return tuple(action.switch for action in self.actions)


class SearchStatus(enum.Enum):
    RUNNING = "running"
    EXHAUSTED = "exhausted"
    NODE_BUDGET = "node_budget"
    DEADLINE = "deadline"


_OFF_TRIE = -1  # the sequence has left every excluded sequence behind


class _Impatient(enum.Enum):
    """_attempt's answer when a weighted attempt used up its patience (an enum, so that the type says it)."""

    IMPATIENT = enum.auto()


_IMPATIENT: Final = _Impatient.IMPATIENT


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


class RemainingCostBound:
    """h: a lower bound of the cost still to pay from a node, for any provider whose costs are >= 0.

    It sums costs that every completion of the plan pays, each in its own actions and moves:
    - a goal (on o t) or (in o d) not met needs o's last grasp and then that placement (the hand holds one object,
      so the placement's move starts at o's grasp point), and, while o is not held, a move into o's next grasp,
      which starts where some action left the hand empty (a placement, a knob release, the start). With o on s:
        the least move into o's grasp on s  +  least of [ move(grasp on s -> target) + 2 actions,
        move(grasp on s -> another support) + move(grasp on some other support -> target) + 4 actions ]
      (a placement right after its pick cannot put o back where it was: the search never undoes an action).
      Held, picked from s: 1 action + least of [ move(hand -> target), move(hand -> a support but s) + move(grasp
      anywhere -> target) + 2 actions ]. On no support it can be grasped from (in a drawer): 2 actions + the least
      move(grasp anywhere -> target).
    - a drawer that must still open (a drop into it is pending, or the goal says open) needs take_knob, then
      open_drawer from the closed knob; one that must still close needs take_knob, then close_drawer from the open
      knob: 2 actions + that knob move each (1 action + the move from the hand while it holds the knob).
    Other moves are >= 0 and left out. All points come from ee_target applied in a state where only the action's own
    object's atoms are set: exact for an ee_target that, like lgp.EndEffectorTargets, looks at no other atoms. The
    moves into grasps assume an empty hand rests at one of those points or the start; a node whose empty hand is
    elsewhere (another ee_target) gets no such term, so the bound stays a lower bound.
    """

    def __init__(
        self,
        problem: Problem,
        actions: Sequence[GroundAction],
        ee_target: EeTarget,
        ee_start: np.ndarray,
        action_cost: float,
    ):
        self.action_cost = action_cost
        self._pair_cost: dict[tuple[bytes, bytes], float] = {}
        self._term: dict[tuple[Atom, Atom], float] = {}  # (goal, support) -> the goal's term, object not held
        self._into: dict[tuple[Atom, Atom], float] = {}  # (goal, support) -> least move into that grasp
        self._asked: set = set()  # groups of moves needs() handed out
        init = problem.init

        def point(action: GroundAction, extra: frozenset = frozenset()) -> np.ndarray | None:
            """None where ee_target has no point for the action (EndEffectorTargets: a placement on a cabinet):
            the search cannot take that action either, so the bound may leave it out."""
            own = action.switch.object
            state = frozenset(a for a in init if own not in a[1:] and a != ("handempty",)) | action.pre_pos | extra
            try:
                target = ee_target(action, state)
            except LookupError:
                return None
            return SymbolicSearch._checked_point(target, f"ee_target({action})")

        grasps: dict[str, dict[Atom, np.ndarray]] = {}
        places: dict[str, dict[Atom, np.ndarray]] = {}  # object -> the atom a placement makes true -> its point
        releases = {ee_start.tobytes(): ee_start}
        for action in actions:
            obj, at = action.switch.object, point(action)
            if at is None:
                continue
            if action.switch.kind == "grasp":
                grasps.setdefault(obj, {}).update((atom, at) for atom in action.pre_pos if atom[0] == "on")
            elif action.switch.kind in ("place", "drop"):
                places.setdefault(obj, {}).update((atom, at) for atom in action.add if atom[1:2] == (obj,))
            if ("handempty",) in action.add and action.switch.kind not in ("open_drawer", "close_drawer"):
                releases[at.tobytes()] = at
        # goal -> (held atom, target point, support -> grasp point, placed atom -> placement point)
        self._moves: dict[Atom, tuple[Atom, np.ndarray, dict[Atom, np.ndarray], dict[Atom, np.ndarray]]] = {
            atom: (("holding", atom[1]), places[atom[1]][atom], grasps[atom[1]], places[atom[1]])
            # sorted: the bound sums its terms in this order, and a set's order changes with PYTHONHASHSEED (equal-cost
            # orders of boxes onto one tray then tied differently from run to run)
            for atom in sorted(problem.goal_pos)
            if atom[1:2] and atom in places.get(atom[1], {}) and atom[1] in grasps
        }
        # drawer -> (goal open?, goal closed?, closed knob grasp, open_drawer point, open knob grasp, close point)
        self._drawers: dict[str, tuple[bool, bool, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        knob_kinds: tuple[SwitchKind, ...] = ("grasp_knob", "open_drawer", "close_drawer")
        by_kind = {(a.switch.kind, a.switch.object): a for a in actions if a.switch.kind in knob_kinds}
        for drawer in sorted({obj for _, obj in by_kind}):
            take, opening, closing = (by_kind.get((kind, drawer)) for kind in knob_kinds)
            if take is None or opening is None or closing is None:
                continue
            closed_grasp, open_point, open_grasp, close_point = (
                point(take, frozenset({("closed", drawer)})),
                point(opening),
                point(take, frozenset({("open", drawer)})),
                point(closing),
            )
            if closed_grasp is None or open_point is None or open_grasp is None or close_point is None:
                continue
            self._drawers[drawer] = (
                ("open", drawer) in problem.goal_pos,
                ("closed", drawer) in problem.goal_pos,
                closed_grasp,
                open_point,
                open_grasp,
                close_point,
            )
            releases.update((p.tobytes(), p) for p in (open_point, close_point))
        self._releases = list(releases.values())
        self._release_keys = frozenset(releases)

    def needs(self, state: State, hand: np.ndarray, previous: State | None) -> list[tuple[np.ndarray, np.ndarray]]:
        """The moves the bound of this node prices that were not asked for before: learn() them before evaluating.

        Each group of moves is handed out once (nodes by the thousand share them), so this stays cheap."""
        pairs: list[tuple[np.ndarray, np.ndarray]] = []

        def ask(key, moves) -> None:
            if key not in self._asked:
                self._asked.add(key)
                pairs.extend(moves)

        ask(
            "every node",
            [(grasp, finish) for _, finish, grasps, _ in self._moves.values() for grasp in grasps.values()]
            + [
                pair
                for _, _, closed_knob, opened, open_knob, closed in self._drawers.values()
                for pair in ((closed_knob, opened), (open_knob, closed))
            ],
        )
        for atom, (held, finish, grasps, places) in self._moves.items():
            if atom in state:
                continue
            if held in state:
                ask((atom, hand.tobytes()), [(hand, place) for place in places.values()])
                continue
            for support, grasp in grasps.items():
                if support in state:
                    ask(
                        (atom, support),
                        [(grasp, place) for place in places.values()]
                        + [(release, grasp) for release in self._releases],
                    )
        for drawer, (_, _, _, opened, _, closed) in self._drawers.items():
            if ("holding_knob", drawer) in state:
                ask((drawer, hand.tobytes()), [(hand, closed if ("open", drawer) in state else opened)])
        return list({_pair_key(pair): pair for pair in pairs if _pair_key(pair) not in self._pair_cost}.values())

    def learn(self, pairs: Sequence[tuple[np.ndarray, np.ndarray]], costs: Sequence[float]) -> None:
        self._pair_cost.update(zip(map(_pair_key, pairs), costs))

    def __call__(self, state: State, hand: np.ndarray, previous: State | None) -> float:
        a = self.action_cost
        hand_at_rest = hand.tobytes() in self._release_keys
        total = 0.0
        for atom, (held, finish, grasps, places) in self._moves.items():
            if atom in state:
                continue
            if held in state:
                last = min(self._cost(grasp, finish) for grasp in grasps.values())
                away = min(
                    [
                        self._cost(hand, place)
                        for placed, place in places.items()
                        if previous is None or placed not in previous
                    ],
                    default=math.inf,
                )
                total += a + min(self._cost(hand, finish), away + last + 2 * a)
                continue
            support = next((s for s in grasps if s in state), None)
            if support is None:
                total += 2 * a + min(self._cost(grasp, finish) for grasp in grasps.values())
                continue
            if (atom, support) not in self._term:
                self._term[atom, support] = self._object_term(atom, support)
                self._into[atom, support] = min(self._cost(release, grasps[support]) for release in self._releases)
            into_grasp = self._into[atom, support] if hand_at_rest or ("handempty",) not in state else 0.0
            total += into_grasp + self._term[atom, support]
        for drawer, (wants_open, wants_closed, closed_knob, opened, open_knob, closed) in self._drawers.items():
            is_open, holds_knob = ("open", drawer) in state, ("holding_knob", drawer) in state
            must_open = not is_open and (
                wants_open or any(atom not in state and atom[0] == "in" and atom[2] == drawer for atom in self._moves)
            )
            if must_open:
                total += a + (self._cost(hand, opened) if holds_knob else a + self._cost(closed_knob, opened))
            if wants_closed and (is_open or must_open):
                total += a + (self._cost(hand, closed) if holds_knob and is_open else a + self._cost(open_knob, closed))
        return total

    def _object_term(self, atom: Atom, support: Atom) -> float:
        """The goal's last grasp and placement, directly from `support` or after a move elsewhere first."""
        a = self.action_cost
        _, finish, grasps, places = self._moves[atom]
        direct = self._cost(grasps[support], finish) + 2 * a
        first_move = min(
            [self._cost(grasps[support], place) for placed, place in places.items() if placed != support],
            default=math.inf,
        )
        last_move = min(
            [self._cost(grasp, finish) for other, grasp in grasps.items() if other != support], default=math.inf
        )
        return min(direct, first_move + last_move + 4 * a)

    def _cost(self, start: np.ndarray, goal: np.ndarray) -> float:
        return self._pair_cost[_pair_key((start, goal))]


def _pair_key(pair: tuple[np.ndarray, np.ndarray]) -> tuple[bytes, bytes]:
    return pair[0].tobytes(), pair[1].tobytes()


class SymbolicSearch:
    """Yields distinct candidate plans, cheapest first; the caller prunes infeasible prefixes with reject().

    `deadline` is a time.monotonic() value; `node_budget` caps expansions over the search's whole life;
    `should_stop` is asked before each expansion, and once true next_plan() raises Cancelled.
    """

    def __init__(
        self,
        problem: Problem,
        provider: HeuristicProvider,
        ee_target: EeTarget,
        ee_start: np.ndarray,
        *,
        action_cost: float = 0.1,
        node_budget: int | None = None,
        deadline: float | None = None,
        weight: float = 1.0,
        patience: int | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> None:
        if not (math.isfinite(action_cost) and action_cost >= 0.0):
            raise ConfigError(f"symbolic search: action_cost must be a finite number >= 0, got {action_cost}")
        if not (math.isfinite(weight) and weight >= 1.0):
            raise ConfigError(f"symbolic search: weight must be a finite number >= 1 (1 = exact A*), got {weight}")
        if node_budget is not None and node_budget < 1:
            raise ConfigError(f"symbolic search: node_budget must be at least 1 or None (unlimited), got {node_budget}")
        if patience is not None and patience < 1:
            raise ConfigError(
                f"symbolic search: patience must be at least 1 or None (never raise the weight), got {patience}"
            )
        self.problem = problem
        self.provider = provider
        self.ee_target = ee_target
        self.action_cost = action_cost
        self.node_budget = node_budget
        self.deadline = deadline
        self.should_stop = should_stop
        self.weight = weight
        self.patience = patience
        self.actions = ground_actions(problem)
        self.nodes_expanded = 0
        self.status = SearchStatus.RUNNING
        self._ee_start = self._checked_point(ee_start, "the initial end-effector position")
        self._index_of = {action: index for index, action in enumerate(self.actions)}
        self._exclusions = _ExclusionTrie()
        self._bound = RemainingCostBound(problem, self.actions, ee_target, self._ee_start, action_cost)
        self._penalties: dict[int, list[tuple[frozenset[Atom], float]]] = {}

    def next_plan(self) -> CandidatePlan | None:
        """The cheapest goal-reaching sequence not returned or rejected yet; None when exhausted or out of budget."""
        goal = self._search()
        if goal is None:
            return None
        nodes = goal.lineage()
        self._exclusions.exclude([n.action_index for n in nodes[1:]])
        return CandidatePlan(
            actions=tuple(self.actions[n.action_index] for n in nodes[1:]),
            states=tuple(n.state for n in nodes),
            ee_points=tuple(n.ee_point for n in nodes),
            transition_costs=tuple(n.transition_cost for n in nodes[1:]),
            estimated_cost=goal.g,
            suboptimality_bound=self.weight,
        )

    def reject(self, prefix: Sequence[GroundAction]) -> None:
        """No plan starting with `prefix` will be returned (e.g. its switches have no feasible geometry)."""
        if not prefix:
            raise QueryError(
                "reject(): the prefix must hold at least one action (an empty prefix would reject every plan)"
            )
        unknown = [str(action) for action in prefix if action not in self._index_of]
        if unknown:
            raise QueryError(f"reject(): action {unknown[0]} is not a ground action of problem '{self.problem.name}'")
        self._exclusions.exclude([self._index_of[action] for action in prefix])

    def penalise(self, action: GroundAction, facts: frozenset[Atom], penalty: float) -> None:
        """`action` costs `penalty` more in every state that holds all of `facts` (level 2 found it infeasible in such
        a state: the search tries other orders first, but keeps this one, since level 2 may have been unlucky).
        Costs only rise, so the remaining-cost bound stays admissible; a state's penalty depends on the state
        alone, so merging stays exact."""
        if action not in self._index_of:
            raise QueryError(f"penalise(): action {action} is not a ground action of problem '{self.problem.name}'")
        if not (math.isfinite(penalty) and penalty > 0.0):
            raise QueryError(f"penalise(): the penalty must be a finite number > 0, got {penalty}")
        self._penalties.setdefault(self._index_of[action], []).append((frozenset(facts), float(penalty)))

    def _penalty(self, index: int, state: State) -> float:
        return sum(penalty for facts, penalty in self._penalties.get(index, ()) if facts <= state)

    def _search(self) -> _Node | None:
        self.status = SearchStatus.RUNNING
        if self._exclusions.excludes_everything():
            self.status = SearchStatus.EXHAUSTED
            return None
        patience = self.patience
        while True:
            goal = self._attempt(patience)
            if goal is not _IMPATIENT:
                return goal
            # each rise also doubles the patience, so that a plan deeper than the patience is still reached
            self.weight = 1.0 + 2.0 * (self.weight - 1.0)
            if patience is None:  # without a patience _attempt is never impatient
                raise RuntimeError("symbolic search: an attempt ran out of a patience it did not have")
            patience *= 2

    def _attempt(self, patience: int | None) -> "_Node | None | Literal[_Impatient.IMPATIENT]":
        """One A* run at the current weight; _IMPATIENT after `patience` expansions at a weight above 1."""
        open_list: list[tuple[float, float, int, _Node]] = []
        closed: set[tuple[State, State | None, bytes, int]] = set()
        pushes = 0
        impatient_at = self.nodes_expanded + patience if self.weight > 1.0 and patience is not None else math.inf
        root_needs = self._bound.needs(self.problem.init, self._ee_start, None)
        if root_needs:
            self._bound.learn(root_needs, self._costs(root_needs))

        def push(node: _Node) -> None:
            nonlocal pushes
            h = self._bound(node.state, node.ee_point, node.parent.state if node.parent is not None else None)
            if h == math.inf:
                return  # even the bound's moves are unreachable: no plan through this node
            # Ties: the smaller remaining bound first, then insertion order, so equal inputs give equal plans.
            heapq.heappush(open_list, (node.g + self.weight * h, h, pushes, node))
            pushes += 1

        push(_Node(self.problem.init, None, -1, self._ee_start, 0.0, 0.0, 0))
        while open_list:
            if self.should_stop is not None and self.should_stop():
                raise Cancelled(f"symbolic search stopped after {self.nodes_expanded} expansions")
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
            if self.nodes_expanded >= impatient_at:
                return _IMPATIENT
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
        pairs = [(node.ee_point, ee_point) for *_, ee_point in candidates]
        # the moves the children's bounds need are asked in the same batch
        bound_pairs = list(
            {
                _pair_key(pair): pair
                for _, next_state, _, ee_point in candidates
                for pair in self._bound.needs(next_state, ee_point, node.state)
            }.values()
        )
        costs = self._costs(pairs + bound_pairs)
        self._bound.learn(bound_pairs, costs[len(pairs) :])
        nodes = []
        for (index, next_state, trie_position, ee_point), cost in zip(candidates, costs):
            if cost != math.inf:
                cost += self._penalty(index, node.state)
                nodes.append(
                    _Node(next_state, node, index, ee_point, cost, node.g + cost + self.action_cost, trie_position)
                )
        return nodes

    def _costs(self, pairs: list[tuple[np.ndarray, np.ndarray]]) -> list[float]:
        costs = [float(c) for c in self.provider.costs(pairs)]
        if len(costs) != len(pairs):
            raise QueryError(f"{type(self.provider).__name__} returned {len(costs)} costs for {len(pairs)} pairs")
        for (start, goal), cost in zip(pairs, costs):
            if math.isnan(cost) or cost < 0.0:
                raise QueryError(
                    f"{type(self.provider).__name__} returned cost {cost} for {start} -> {goal}; "
                    f"a cost is a number >= 0, or math.inf when unreachable"
                )
        return costs

    @staticmethod
    def _checked_point(point: np.ndarray, what: str) -> np.ndarray:
        array = np.asarray(point, dtype=float)
        if array.ndim != 1 or array.size == 0 or not np.isfinite(array).all():
            raise QueryError(f"{what} must be a finite 1-D point such as [x, y, z], got {point!r}")
        return array
