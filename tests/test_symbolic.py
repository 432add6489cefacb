"""Symbolic level of the LGP planner: PDDL domain and problems, grounding, best-first search, cost providers."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from rlgp_core.errors import ConfigError, QueryError
from rlgp_planner.heuristics import CachedProvider, EuclideanHeuristic, NoHeuristic
from rlgp_planner.pddl_model import (
    SWITCH_OF_ACTION,
    GroundAction,
    Problem,
    ground_actions,
    load_domain,
    load_problem,
    parse_domain,
    parse_problem,
    problem_from_world,
)
from rlgp_planner.symbolic_search import CandidatePlan, RemainingCostBound, SearchStatus, SymbolicSearch

ROOT = Path(__file__).resolve().parents[1]
DOMAIN_FILE = ROOT / "ros_ws" / "src" / "rlgp_description" / "config" / "tasks" / "domain.pddl"
BAD_PDDL = Path(__file__).resolve().parent / "data" / "bad_pddl"
EE_START = np.array([0.0, 0.0, 0.8])
KNOB_PULL = np.array([-0.3, 0.0, 0.0])
pytestmark = pytest.mark.timeout(60)  # a search that loses its finiteness must fail, not hang


@pytest.fixture(scope="module")
def domain():
    return load_domain(DOMAIN_FILE)


@dataclass
class Scene:
    """Positions for a test world and the ee_target rule a caller would give the search."""

    world: dict
    positions: dict[str, np.ndarray]

    def initial_support(self, name: str) -> str:
        return next(o["support"] for o in self.world["objects"] if o["name"] == name)

    def ee_target(self, action: GroundAction, state) -> np.ndarray:
        switch = action.switch
        if switch.kind == "grasp":
            # An object still where it started is grasped there; after a placement, above its new support.
            if ("on", switch.object, self.initial_support(switch.object)) in state:
                return self.positions[switch.object]
            return self.positions[action.args[1]]
        if switch.kind in ("place", "drop"):
            return self.positions[switch.target]
        # The knob of an open drawer is pulled out towards the robot.
        knob = self.positions[switch.object]
        return knob + KNOB_PULL if ("open", switch.object) in state else knob


def scene(
    objects: dict[str, tuple[str, list[float]]],
    surfaces: dict[str, list[float]],
    goal: list[list[str]],
    trays: tuple[str, ...] = (),
    cabinets: tuple[str, ...] = (),
    drawers: dict[str, list[float]] | None = None,
) -> Scene:
    drawers = drawers or {}
    world = {
        "name": "test-world",
        "objects": [{"name": n, "support": s} for n, (s, _) in objects.items()],
        "tables": [n for n in surfaces if n not in trays + cabinets],
        "trays": list(trays),
        "cabinets": list(cabinets),
        "drawers": [{"name": n, "open": False} for n in drawers],
        "goal": goal,
    }
    positions = {n: np.array(p, float) for n, (_, p) in objects.items()}
    positions.update({n: np.array(p, float) for n, p in {**surfaces, **drawers}.items()})
    return Scene(world, positions)


def paper_pick_and_place() -> Scene:
    """Toussaint's pr2-onTray layout: 4 boxes on table1, the tray on table2, goal 3 boxes on the tray."""
    boxes = {f"box{i}": ("table1", [x, 2.0, 0.7]) for i, x in enumerate((-0.3, -0.1, 0.1, 0.3), start=1)}
    surfaces = {
        "table1": [0.0, 2.0, 0.7],
        "table2": [2.0, 0.0, 0.7],
        "table3": [0.0, -2.0, 0.7],
        "tray": [2.0, 0.0, 0.75],
    }
    return scene(boxes, surfaces, [["on", f"box{i}", "tray"] for i in (1, 2, 3)], trays=("tray",))


def two_box_scene() -> Scene:
    """A is nearer the start than B; both go to the tray beyond B."""
    objects = {"box_a": ("table1", [1.0, 0.0, 0.7]), "box_b": ("table1", [2.0, 0.0, 0.7])}
    surfaces = {"table1": [1.5, 0.0, 0.6], "table2": [3.0, 1.0, 0.6], "tray": [3.0, 0.0, 0.7]}
    return scene(objects, surfaces, [["on", "box_a", "tray"], ["on", "box_b", "tray"]], trays=("tray",))


def table_clearing() -> Scene:
    """The paper's real-robot task: a can on a step of the cabinet goes into the cabinet's drawer."""
    return scene(
        {"can1": ("cabinet", [1.44, -0.08, 0.35])},
        {"cabinet": [1.3, 0.0, 0.3]},
        [["in", "can1", "drawer"], ["closed", "drawer"]],
        cabinets=("cabinet",),
        drawers={"drawer": [1.0, 0.37, 0.35]},
    )


def problem_of(domain, s: Scene) -> Problem:
    return parse_problem(problem_from_world(s.world, domain), domain, "test-world")


def search(domain, s: Scene, provider, **options) -> SymbolicSearch:
    return SymbolicSearch(problem_of(domain, s), provider, s.ee_target, EE_START, **options)


def names(plan: CandidatePlan) -> list[str]:
    return [str(a) for a in plan.actions]


def replay(problem: Problem, actions) -> frozenset:
    """Applies the plan with plain set operations, checking every precondition: independent of the search."""
    state = set(problem.init)
    for action in actions:
        assert action.pre_pos <= state and not (action.pre_neg & state), f"{action} not applicable"
        state = (state - action.delete) | action.add
    return frozenset(state)


class WeightedL1:
    """A synthetic metric provider unlike Euclidean distance (y moves cost 3x: say, the robot must drive around)."""

    def costs(self, pairs):
        return [float(abs(b[0] - a[0]) + 3.0 * abs(b[1] - a[1]) + 0.5 * abs(b[2] - a[2])) for a, b in pairs]


class CountingProvider:
    def __init__(self, inner):
        self.inner = inner
        self.batches: list[list[tuple[np.ndarray, np.ndarray]]] = []

    def costs(self, pairs):
        self.batches.append(list(pairs))
        return self.inner.costs(pairs)


def enumerate_plans(
    problem: Problem, s: Scene, provider, action_cost: float, max_length: int, allow_undo: bool
) -> list[tuple[float, tuple[str, ...]]]:
    """Brute force: every applicable sequence up to max_length that ends at its first goal state, with its cost.

    Without allow_undo, no action may return to the state before the previous action (the search's rule).
    """
    actions = ground_actions(problem)
    plans: list[tuple[float, tuple[str, ...]]] = []

    def visit(state, previous, point, cost, sequence):
        if problem.goal_pos <= state and not (problem.goal_neg & state):
            plans.append((cost, tuple(str(a) for a in sequence)))
            return
        if len(sequence) == max_length:
            return
        for action in actions:
            if not (action.pre_pos <= state and not (action.pre_neg & state)):
                continue
            following = frozenset((state - action.delete) | action.add)
            if not allow_undo and following == previous:
                continue
            target = s.ee_target(action, state)
            step = provider.costs([(point, target)])[0]
            if step != math.inf:
                visit(following, state, target, cost + step + action_cost, sequence + [action])

    visit(problem.init, None, EE_START, 0.0, [])
    return sorted(plans)


def all_plans(searcher: SymbolicSearch, limit: int) -> list[CandidatePlan]:
    plans = []
    while len(plans) < limit and (plan := searcher.next_plan()) is not None:
        plans.append(plan)
    return plans


# ------------------------------------------------------------------------------------------------ domain, problems


def test_shipped_domain_declares_the_six_actions_and_each_has_a_switch(domain):
    assert [a.name for a in domain.actions] == ["pick", "place", "drop", "take_knob", "open_drawer", "close_drawer"]
    assert set(SWITCH_OF_ACTION) == {a.name for a in domain.actions}
    assert all(domain.is_subtype(t, "surface") for t in ("table", "tray", "cabinet"))
    assert not domain.is_subtype("drawer", "surface")
    assert domain.predicates["on"] == ("movable", "surface") and domain.predicates["in"] == ("movable", "drawer")


def test_world_goal_facts_and_supports_become_the_problem(domain):
    s = table_clearing()
    s.world["objects"].append({"name": "box1", "support": "drawer"})
    problem = problem_of(domain, s)
    assert problem.objects == {"can1": "movable", "box1": "movable", "cabinet": "cabinet", "drawer": "drawer"}
    assert problem.init == {("handempty",), ("on", "can1", "cabinet"), ("in", "box1", "drawer"), ("closed", "drawer")}
    assert problem.goal_pos == {("in", "can1", "drawer"), ("closed", "drawer")} and not problem.goal_neg
    assert not problem.is_goal(problem.init)
    assert problem.unsatisfied_goals(problem.init) == 1  # the drawer is closed already


def test_world_may_be_an_object_with_attributes_and_an_open_drawer(domain):
    @dataclass
    class Body:
        name: str
        support: str | None = None
        open: bool = False

    @dataclass
    class World:
        objects: list
        tables: list
        drawers: list
        goal: list

    world = World([Body("can1", "table1")], [Body("table1")], [Body("drawer", open=True)], [["in", "can1", "drawer"]])
    problem = parse_problem(problem_from_world(world, domain), domain, "attr-world")
    assert ("open", "drawer") in problem.init and ("closed", "drawer") not in problem.init
    assert problem.name == "world"


def test_user_written_problem_file_equals_the_generated_one(domain, tmp_path):
    s = paper_pick_and_place()
    path = tmp_path / "pick_and_place.pddl"
    path.write_text("""; hand-written, with comments and CAPITALISED keywords
(DEFINE (PROBLEM test-world) (:DOMAIN rlgp-mobile-manipulation)
  (:objects box1 box2 box3 box4 - movable
            table1 table2 table3 - table  tray - tray)
  (:init (handempty) (on box1 table1) (on box2 table1) (on box3 table1) (on box4 table1))
  (:goal (and (on box1 tray) (on box2 tray) (on box3 tray))))
""")
    loaded, generated = load_problem(path, domain), problem_of(domain, s)
    assert (loaded.name, dict(loaded.objects), loaded.init, loaded.goal_pos) == (
        generated.name,
        dict(generated.objects),
        generated.init,
        generated.goal_pos,
    )
    assert loaded.source == str(path)


def test_grounding_binds_parameters_by_type_and_fills_the_switch(domain):
    problem = problem_of(domain, table_clearing())
    by_name = {str(a): a for a in ground_actions(problem)}
    # can1 is the only movable, the cabinet the only surface: type filtering leaves one pick, place and drop.
    assert sorted(by_name) == [
        "close_drawer(drawer)",
        "drop(can1, drawer)",
        "open_drawer(drawer)",
        "pick(can1, cabinet)",
        "place(can1, cabinet)",
        "take_knob(drawer)",
    ]
    drop = by_name["drop(can1, drawer)"]
    assert drop.pre_pos == {("holding", "can1"), ("open", "drawer")}
    assert drop.add == {("in", "can1", "drawer"), ("handempty",)} and drop.delete == {("holding", "can1")}
    assert (drop.switch.kind, drop.switch.object, drop.switch.target) == ("drop", "can1", "drawer")
    pick = by_name["pick(can1, cabinet)"]
    assert (pick.switch.kind, pick.switch.object, pick.switch.target) == ("grasp", "can1", None)
    assert by_name["take_knob(drawer)"].switch.kind == "grasp_knob"


def test_apply_follows_strips_semantics_and_refuses_an_inapplicable_action(domain):
    problem = problem_of(domain, table_clearing())
    by_name = {str(a): a for a in ground_actions(problem)}
    pick = by_name["pick(can1, cabinet)"]
    assert pick.applicable(problem.init)
    assert pick.apply(problem.init) == {("holding", "can1"), ("closed", "drawer")}
    with pytest.raises(QueryError, match=r"drop\(can1, drawer\) is not applicable.*missing.*'open', 'drawer'"):
        by_name["drop(can1, drawer)"].apply(pick.apply(problem.init))
    # An atom both deleted and added stays true (deletes first).
    regrasp = GroundAction(
        "pick",
        ("can1", "cabinet"),
        frozenset(),
        frozenset(),
        frozenset({("holding", "can1")}),
        frozenset({("holding", "can1"), ("handempty",)}),
        pick.switch,
    )
    assert regrasp.apply(problem.init) == {("holding", "can1"), ("on", "can1", "cabinet"), ("closed", "drawer")}


def test_negative_preconditions_are_parsed_and_respected():
    domain = parse_domain(
        """(define (domain rlgp-mobile-manipulation)
      (:requirements :strips :typing :negative-preconditions)
      (:types surface movable)
      (:predicates (handempty) (holding ?o - movable) (on ?o - movable ?s - surface) (heavy ?o - movable))
      (:action pick :parameters (?o - movable ?s - surface)
        :precondition (and (handempty) (on ?o ?s) (not (heavy ?o)))
        :effect (and (holding ?o) (not (handempty)) (not (on ?o ?s)))))""",
        "neg.pddl",
    )
    problem = parse_problem(
        """(define (problem p) (:domain rlgp-mobile-manipulation)
      (:objects light heavy - movable t - surface)
      (:init (handempty) (on light t) (on heavy t) (heavy heavy))
      (:goal (and (holding light) (not (on light t)))))""",
        domain,
        "p.pddl",
    )
    actions = {str(a): a for a in ground_actions(problem)}
    assert actions["pick(heavy, t)"].pre_neg == {("heavy", "heavy")}
    assert not actions["pick(heavy, t)"].applicable(problem.init)
    assert actions["pick(light, t)"].applicable(problem.init)
    assert problem.goal_neg == {("on", "light", "t")}
    assert problem.is_goal(actions["pick(light, t)"].apply(problem.init))


BAD_FILES = [
    ("domain_unclosed_paren.pddl", 7, ["never closed", ":precondition at line 8"]),
    ("domain_extra_paren.pddl", 9, ["unexpected ')'", ":precondition at line 8"]),
    (
        "domain_undefined_predicate.pddl",
        8,
        ["undefined predicate 'clear'", "declared predicates: handempty, holding, on"],
    ),
    ("domain_wrong_arity.pddl", 9, ["'on' takes 2 argument(s)", "got 1 in (on ?o)"]),
    ("domain_unknown_type.pddl", 7, ["unknown type 'box'", "declared types: object, surface, movable"]),
    (
        "domain_unsupported_requirement.pddl",
        3,
        ["':conditional-effects'", "supported: :strips, :typing, :negative-preconditions"],
    ),
    ("domain_negation_without_requirement.pddl", 8, ["(not (holding ?o))", ":negative-preconditions"]),
    ("problem_unknown_goal_object.pddl", 7, ["unknown object 'can9'", "valid objects: box1, box2, table1, tray_red"]),
    ("problem_wrong_arity.pddl", 6, ["'on' takes 2 argument(s)", "(on box1)"]),
    (
        "problem_undefined_predicate.pddl",
        6,
        ["undefined predicate 'stacked'", "declared predicates: closed, handempty"],
    ),
    ("problem_type_mismatch.pddl", 6, ["'drawer' is a drawer", "argument 2 of 'on' must be a surface"]),
    ("problem_wrong_domain.pddl", 3, ["domain 'blocksworld'", "loaded domain is 'rlgp-mobile-manipulation'"]),
    ("problem_unclosed_paren.pddl", 4, ["never closed", ":init at line 5"]),
]


@pytest.mark.parametrize("file_name, line, fragments", BAD_FILES, ids=[f[0] for f in BAD_FILES])
def test_malformed_pddl_is_rejected_naming_file_line_and_what_is_valid(domain, file_name, line, fragments):
    path = BAD_PDDL / file_name
    with pytest.raises(ConfigError) as caught:
        if file_name.startswith("domain_"):
            load_domain(path)
        else:
            load_problem(path, domain)
    message = str(caught.value)
    assert message.startswith(f"{path}:{line}: "), message
    for fragment in fragments:
        assert fragment in message, message


@pytest.mark.parametrize(
    "body, line, fragment",
    [
        (
            "(:objects box1 - movable table1 - table)\n(:init (handempty))\n(:goal (or (holding box1) (handempty)))",
            5,
            "goal: 'or' is not supported; only (and ...), atoms and (not atom)",
        ),
        ("(:objects box1 - movable\n box1 - table)\n(:goal (holding box1))", 4, "object 'box1' is declared twice"),
        (
            "(:objects box1 - movable)\n(:constraints (handempty))\n(:goal (holding box1))",
            4,
            "unknown or unsupported section (:constraints (handempty)); "
            "valid sections: :domain, :objects, :init, :goal",
        ),
        ("(:objects box1 - movable)\n(:init (handempty))", 1, "problem 'p' has no :goal section"),
        (
            "(:objects box1 - crate)\n(:goal (holding box1))",
            3,
            "unknown type 'crate' for box1; declared types: object, table",
        ),
        (
            "(:objects box1 - movable)\n(:init (holding ?x))\n(:goal (holding box1))",
            4,
            "init: each argument of 'holding' must be a name",
        ),
    ],
)
def test_problem_errors_name_the_line_and_the_valid_choices(domain, body, line, fragment):
    text = f"(define (problem p)\n(:domain rlgp-mobile-manipulation)\n{body})"
    with pytest.raises(ConfigError) as caught:
        parse_problem(text, domain, "inline.pddl")
    assert str(caught.value).startswith(f"inline.pddl:{line}: ") and fragment in str(caught.value), str(caught.value)


def test_asking_the_domain_about_an_unknown_type_is_a_query_error(domain):
    with pytest.raises(
        QueryError, match="domain 'rlgp-mobile-manipulation' has no type 'crate'; its types: object, table"
    ):
        domain.is_subtype("crate", "surface")


def test_an_action_without_a_kinematic_switch_is_rejected_when_grounding():
    domain = load_domain(BAD_PDDL / "domain_action_without_switch.pddl")
    problem = parse_problem(
        """(define (problem p) (:domain rlgp-mobile-manipulation) (:objects b - movable t u - surface)
      (:init (handempty) (on b t)) (:goal (on b u)))""",
        domain,
    )
    with pytest.raises(
        ConfigError,
        match=r"domain_action_without_switch.pddl:6: action 'push' has no kinematic switch; "
        r"actions the planner can turn into geometry: pick, place, drop",
    ):
        ground_actions(problem)


def test_a_missing_file_is_a_config_error_naming_it(domain, tmp_path):
    with pytest.raises(ConfigError, match=r"PDDL problem file .*nowhere.pddl: cannot read"):
        load_problem(tmp_path / "nowhere.pddl", domain)


@pytest.mark.parametrize(
    "change, fragments",
    [
        (
            lambda w: w["goal"].append(["on", "can9", "cabinet"]),
            ["world goal[2]", "unknown object 'can9'", "valid objects: can1, cabinet, drawer"],
        ),
        (lambda w: w["goal"].append(["on", "can1"]), ["world goal[2]", "'on' takes 2 argument(s)"]),
        (lambda w: w["goal"].append(["inside", "can1", "drawer"]), ["world goal[2]", "undefined predicate 'inside'"]),
        (
            lambda w: w["goal"].append(["on", "can1", "drawer"]),
            ["world goal[2]", "'drawer' is a drawer", "must be a surface"],
        ),
        (
            lambda w: w["objects"][0].update(support="floor"),
            ["world objects 'can1'", "support 'floor'", "valid supports: cabinet, drawer"],
        ),
        (lambda w: w["objects"][0].pop("support"), ["world objects 'can1'", "missing field 'support'"]),
        (lambda w: w.pop("goal"), ["world: missing field 'goal'"]),
        (lambda w: w["goal"].clear(), ["world goal", "non-empty list"]),
        (lambda w: w["tables"].append("can1"), ["body name 'can1' is used twice"]),
        (lambda w: w["tables"].append("table 2"), ["'table 2' is not a valid PDDL name"]),
        (lambda w: w["drawers"][0].update(open="yes"), ["world drawers 'drawer'", "'open' must be true or false"]),
        (lambda w: w.update(trays=lambda: []), ["world trays: expected a list of names or entries", "got function"]),
    ],
)
def test_bad_world_input_is_a_config_error_naming_the_field(domain, change, fragments):
    world = table_clearing().world
    change(world)
    with pytest.raises(ConfigError) as caught:
        problem_from_world(world, domain)
    for fragment in fragments:
        assert fragment in str(caught.value), str(caught.value)


# ---------------------------------------------------------------------------------------------------- providers


def test_euclidean_heuristic_is_the_straight_line_distance():
    rng = np.random.default_rng(7)
    pairs = [(rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)) for _ in range(20)]
    assert EuclideanHeuristic().costs(pairs) == pytest.approx([math.dist(a, b) for a, b in pairs], rel=1e-12)
    assert EuclideanHeuristic().costs([]) == []
    with pytest.raises(QueryError, match="cost pair 1 holds a non-finite point"):
        EuclideanHeuristic().costs([(np.zeros(3), np.ones(3)), (np.zeros(3), np.array([0.0, np.nan, 0.0]))])


def test_no_heuristic_prices_every_move_at_zero():
    assert NoHeuristic().costs([(np.zeros(3), np.ones(3))] * 3) == [0.0, 0.0, 0.0]


def test_cached_provider_asks_its_inner_provider_only_new_pairs_once_per_batch():
    inner = CountingProvider(EuclideanHeuristic())
    cached = CachedProvider(inner)
    a, b, c = np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 2.0, 0.0])
    assert cached.costs([(a, b), (a, c), (a, b)]) == pytest.approx([1.0, 2.0, 1.0])
    assert [len(batch) for batch in inner.batches] == [2]  # the repeated pair is asked once
    assert cached.costs([(a, c), (b, c), (a, b)]) == pytest.approx([2.0, math.sqrt(5.0), 1.0])
    assert [len(batch) for batch in inner.batches] == [2, 1]
    assert cached.costs([(a, b)]) == [1.0] and len(inner.batches) == 2
    assert (cached.hits, cached.misses) == (4, 3)
    assert cached.costs([(b, a)]) == [1.0] and len(inner.batches) == 3  # ordered pairs: the provider may be asymmetric
    cached.clear()
    cached.costs([(a, b)])
    assert len(inner.batches) == 4


# ------------------------------------------------------------------------------------------------------- search


def test_pick_and_place_three_objects_takes_six_actions_and_reaches_the_goal(domain):
    s = paper_pick_and_place()
    searcher = search(domain, s, EuclideanHeuristic(), action_cost=0.1)
    plan = searcher.next_plan()
    assert plan is not None and len(plan.actions) == 6
    assert [a.name for a in plan.actions] == ["pick", "place"] * 3
    assert all(a.switch.target == "tray" for a in plan.actions[1::2])
    final = replay(searcher.problem, plan.actions)
    assert searcher.problem.goal_pos <= final and final == plan.states[-1]
    assert len(plan.states) == len(plan.ee_points) == 7 and np.array_equal(plan.ee_points[0], EE_START)
    # The estimate is the sum of straight-line moves between the EE points plus the action costs.
    points = [EE_START] + [s.ee_target(a, st) for a, st in zip(plan.actions, plan.states)]
    moves = [math.dist(p, q) for p, q in zip(points, points[1:])]
    assert plan.transition_costs == pytest.approx(moves)
    assert plan.estimated_cost == pytest.approx(sum(moves) + 6 * 0.1)
    # box4 is not in the goal, so the cheapest plan leaves it alone.
    assert "box4" not in " ".join(names(plan))


def test_table_clearing_gives_the_papers_sequence(domain):
    searcher = search(domain, table_clearing(), EuclideanHeuristic())
    plan = searcher.next_plan()
    assert names(plan) == [
        "take_knob(drawer)",
        "open_drawer(drawer)",
        "pick(can1, cabinet)",
        "drop(can1, drawer)",
        "take_knob(drawer)",
        "close_drawer(drawer)",
    ]
    assert [sw.kind for sw in plan.switches] == [
        "grasp_knob",
        "open_drawer",
        "grasp",
        "drop",
        "grasp_knob",
        "close_drawer",
    ]
    assert searcher.problem.goal_pos <= replay(searcher.problem, plan.actions)


@pytest.mark.parametrize(
    "provider, action_cost", [(EuclideanHeuristic(), 0.1), (WeightedL1(), 0.1), (WeightedL1(), 3.0)]
)
def test_first_plan_is_the_cheapest_of_a_brute_force_enumeration(domain, provider, action_cost):
    s = two_box_scene()
    problem = problem_of(domain, s)
    brute = enumerate_plans(problem, s, provider, action_cost, max_length=6, allow_undo=True)
    plan = SymbolicSearch(problem, provider, s.ee_target, EE_START, action_cost=action_cost).next_plan()
    assert plan.estimated_cost == pytest.approx(brute[0][0], rel=1e-12)
    assert tuple(names(plan)) in {n for c, n in brute if c <= brute[0][0] + 1e-9}


def ranked_scene() -> Scene:
    s = two_box_scene()
    s.world["tables"] += ["table3", "table4"]
    s.positions.update(table3=np.array([0.0, -2.0, 0.6]), table4=np.array([-1.0, 1.0, 0.6]))
    return s


class SmallWeightedL1(WeightedL1):
    """Moves small against action_cost 1, so that many plans fall below the enumeration bound."""

    def costs(self, pairs):
        return [0.1 * c for c in super().costs(pairs)]


RANKING_LENGTH = 14
# With action_cost 1, a plan longer than RANKING_LENGTH costs more than this, so below it the enumeration is complete.
RANKING_BOUND = RANKING_LENGTH + 1.0


def test_plans_come_out_cheapest_first_exactly_as_brute_force_ranks_them(domain):
    s = ranked_scene()
    problem = problem_of(domain, s)
    brute = [
        (c, n)
        for c, n in enumerate_plans(problem, s, SmallWeightedL1(), 1.0, RANKING_LENGTH, allow_undo=False)
        if c < RANKING_BOUND
    ]
    searcher = SymbolicSearch(problem, SmallWeightedL1(), s.ee_target, EE_START, action_cost=1.0)
    found = []
    while (plan := searcher.next_plan()) is not None and plan.estimated_cost < RANKING_BOUND:
        found.append((plan.estimated_cost, tuple(names(plan))))
    assert len(brute) > 50
    assert [c for c, _ in found] == pytest.approx([c for c, _ in brute], rel=1e-12)
    assert sorted(n for _, n in found) == sorted(n for _, n in brute)


def test_the_provider_decides_which_object_is_picked_first(domain):
    s = two_box_scene()
    box_a = s.positions["box_a"]

    class BoxAUnreachableFromStart:
        """Reaching box_a from where the robot starts means driving around the table."""

        def costs(self, pairs):
            return [
                math.dist(a, b) + (10.0 if np.array_equal(a, EE_START) and np.array_equal(b, box_a) else 0.0)
                for a, b in pairs
            ]

    euclidean_plan = search(domain, s, EuclideanHeuristic()).next_plan()
    reachability_plan = search(domain, s, BoxAUnreachableFromStart()).next_plan()
    assert names(euclidean_plan)[0] == "pick(box_a, table1)"
    assert names(reachability_plan)[0] == "pick(box_b, table1)"
    assert len(reachability_plan.actions) == 4


def test_an_infinite_transition_cost_prunes_the_branch(domain):
    s = two_box_scene()
    s.world["goal"] = [["on", "box_b", "tray"]]
    box_a = s.positions["box_a"]

    class BoxAUnreachable:
        def costs(self, pairs):
            return [math.inf if np.array_equal(b, box_a) else math.dist(a, b) for a, b in pairs]

    searcher = search(domain, s, BoxAUnreachable())
    plans = all_plans(searcher, limit=30)
    # With box_a out of reach only box_b can move, and it cannot be picked right after being placed (an undo).
    assert [names(p) for p in plans] == [["pick(box_b, table1)", "place(box_b, tray)"]]
    assert searcher.status is SearchStatus.EXHAUSTED
    assert any("pick(box_a, table1)" in names(p) for p in all_plans(search(domain, s, EuclideanHeuristic()), limit=30))

    class NothingReachable:
        def costs(self, pairs):
            return [math.inf] * len(pairs)

    searcher = search(domain, s, NothingReachable())
    assert searcher.next_plan() is None
    # the remaining-cost bound is already infinite at the root: nothing is expanded
    assert searcher.status is SearchStatus.EXHAUSTED and searcher.nodes_expanded == 0


def test_without_a_heuristic_plans_are_ordered_by_action_count(domain):
    searcher = search(domain, two_box_scene(), NoHeuristic(), action_cost=1.0)
    plans = all_plans(searcher, limit=40)
    lengths = [len(p.actions) for p in plans]
    assert lengths[0] == 4 and lengths == sorted(lengths) and lengths[-1] > 4
    assert all(p.estimated_cost == pytest.approx(len(p.actions)) for p in plans)


def test_one_batched_provider_call_per_expansion(domain):
    provider = CountingProvider(EuclideanHeuristic())
    searcher = search(domain, paper_pick_and_place(), provider)
    assert searcher.next_plan() is not None
    # One batch first for the remaining-cost bound of the root, each move once, among them each goal box -> tray.
    assert len(provider.batches) == searcher.nodes_expanded + 1 > 2
    asked = [(tuple(a), tuple(b)) for a, b in provider.batches[0]]
    s = paper_pick_and_place()
    assert len(set(asked)) == len(asked)
    assert {(tuple(s.positions[f"box{i}"]), tuple(s.positions["tray"])) for i in (1, 2, 3)} <= set(asked)
    # The root offers the four picks in one batch, all starting at the robot's end effector.
    assert len(provider.batches[1]) == 4 and all(np.array_equal(a, EE_START) for a, _ in provider.batches[1])


def test_reject_prunes_every_plan_with_that_prefix(domain):
    s = ranked_scene()
    problem = problem_of(domain, s)
    searcher = SymbolicSearch(problem, SmallWeightedL1(), s.ee_target, EE_START, action_cost=1.0)
    first = searcher.next_plan()
    prefix = first.actions[:3]
    searcher.reject(prefix)
    rest = []
    while (plan := searcher.next_plan()) is not None and plan.estimated_cost < RANKING_BOUND:
        rest.append((plan.estimated_cost, tuple(names(plan))))
    rejected = tuple(str(a) for a in prefix)
    brute = [
        (c, n)
        for c, n in enumerate_plans(problem, s, SmallWeightedL1(), 1.0, RANKING_LENGTH, allow_undo=False)
        if c < RANKING_BOUND and n != tuple(names(first)) and n[:3] != rejected
    ]
    assert rest and all(n[:3] != rejected for _, n in rest)
    assert [c for c, _ in rest] == pytest.approx([c for c, _ in brute], rel=1e-12)
    assert sorted(n for _, n in rest) == sorted(n for _, n in brute)

    # Rejecting before searching: the first action itself is infeasible.
    searcher = SymbolicSearch(problem_of(domain, two_box_scene()), EuclideanHeuristic(), s.ee_target, EE_START)
    pick_a = next(a for a in searcher.actions if str(a) == "pick(box_a, table1)")
    searcher.reject((pick_a,))
    plans = all_plans(searcher, limit=30)
    assert len(plans) == 30 and all(p.actions[0] != pick_a for p in plans)


def test_reject_refuses_an_empty_prefix_and_foreign_actions(domain):
    searcher = search(domain, two_box_scene(), EuclideanHeuristic())
    with pytest.raises(QueryError, match="at least one action"):
        searcher.reject(())
    foreign = ground_actions(problem_of(domain, table_clearing()))[0]
    with pytest.raises(QueryError, match=r"pick\(can1, cabinet\) is not a ground action of problem 'test-world'"):
        searcher.reject((foreign,))


def test_search_is_deterministic(domain):
    def run():
        searcher = search(domain, paper_pick_and_place(), EuclideanHeuristic())
        plans = [searcher.next_plan() for _ in range(5)]
        return [(names(p), p.estimated_cost) for p in plans], searcher.nodes_expanded

    assert run() == run()


def test_node_budget_and_deadline_stop_the_search(domain):
    searcher = search(domain, paper_pick_and_place(), EuclideanHeuristic(), node_budget=3)
    assert searcher.next_plan() is None
    assert searcher.status is SearchStatus.NODE_BUDGET and searcher.nodes_expanded == 3
    searcher = search(domain, paper_pick_and_place(), EuclideanHeuristic(), deadline=time.monotonic() - 1.0)
    assert searcher.next_plan() is None
    assert searcher.status is SearchStatus.DEADLINE and searcher.nodes_expanded == 0


def test_actions_the_ee_target_has_no_point_for_are_left_out_of_the_bound(domain):
    """lgp.EndEffectorTargets has no placement point on a cabinet; the search never asks for one (putting the can
    back is an undo), and the bound must not either."""
    s = table_clearing()

    def ee_target(action, state):
        if action.switch.kind == "place" and action.switch.target == "cabinet":
            raise KeyError("cabinet")
        return s.ee_target(action, state)

    plan = SymbolicSearch(problem_of(domain, s), EuclideanHeuristic(), ee_target, EE_START).next_plan()
    assert names(plan) == names(search(domain, s, EuclideanHeuristic()).next_plan())


def test_a_goal_that_already_holds_gives_the_empty_plan(domain):
    s = table_clearing()
    s.world["goal"] = [["on", "can1", "cabinet"]]
    plan = search(domain, s, EuclideanHeuristic()).next_plan()
    assert plan.actions == () and plan.estimated_cost == 0.0 and len(plan.states) == 1


def test_bad_provider_answers_and_settings_are_reported(domain):
    class NaNProvider:
        def costs(self, pairs):
            return [math.nan] * len(pairs)

    class ShortProvider:
        def costs(self, pairs):
            return [1.0]

    with pytest.raises(QueryError, match="NaNProvider returned cost nan"):
        search(domain, two_box_scene(), NaNProvider()).next_plan()
    with pytest.raises(QueryError, match=r"ShortProvider returned 1 costs for \d+ pairs"):
        search(domain, two_box_scene(), ShortProvider()).next_plan()
    with pytest.raises(ConfigError, match="action_cost must be a finite number >= 0"):
        search(domain, two_box_scene(), NoHeuristic(), action_cost=-1.0)
    with pytest.raises(ConfigError, match="node_budget must be at least 1"):
        search(domain, two_box_scene(), NoHeuristic(), node_budget=0)
    s = two_box_scene()
    with pytest.raises(QueryError, match="initial end-effector position must be a finite"):
        SymbolicSearch(problem_of(domain, s), NoHeuristic(), s.ee_target, np.array([0.0, np.nan, 0.0]))
    with pytest.raises(QueryError, match=r"ee_target\(pick\(box_a, table1\)\) must be a finite"):
        SymbolicSearch(problem_of(domain, s), NoHeuristic(), lambda a, st: np.full(3, np.inf), EE_START).next_plan()


# ------------------------------------------------------------------------------------- remaining-cost bound, weights


class RandomCosts:
    """Any non-negative provider: a random cost per ordered pair, some of them 0 and some unreachable, no metric."""

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)
        self.memo: dict[tuple[bytes, bytes], float] = {}

    def costs(self, pairs):
        out = []
        for a, b in pairs:
            key = (np.asarray(a, float).tobytes(), np.asarray(b, float).tobytes())
            if key not in self.memo:
                draw = self.rng.random()
                self.memo[key] = 0.0 if draw < 0.2 else math.inf if draw > 0.97 else float(self.rng.uniform(0, 1.5))
            out.append(self.memo[key])
        return out


def two_trays_scene() -> Scene:
    """Two boxes for two trays, a spare table: moves via a spare surface are possible, and with these costs may pay."""
    objects = {"box_a": ("table1", [1.0, 0.0, 0.7]), "box_b": ("table1", [1.2, 0.3, 0.7])}
    surfaces = {
        "table1": [1.1, 0.0, 0.6],
        "table2": [0.0, 2.0, 0.6],
        "tray_a": [3.0, 0.0, 0.7],
        "tray_b": [3.0, 0.5, 0.7],
    }
    return scene(objects, surfaces, [["on", "box_a", "tray_a"], ["on", "box_b", "tray_b"]], trays=("tray_a", "tray_b"))


BOUND_LENGTH = 10  # actions searched below each node by the brute force; with action_cost 1 see the exactness check


@pytest.mark.parametrize("make_scene", [two_box_scene, two_trays_scene, table_clearing])
@pytest.mark.parametrize("provider_seed", range(4))
def test_remaining_cost_bound_never_exceeds_the_cheapest_completion(domain, make_scene, provider_seed):
    s = make_scene()
    problem = problem_of(domain, s)
    provider = RandomCosts(provider_seed)
    action_cost = 1.0
    bound = RemainingCostBound(problem, ground_actions(problem), s.ee_target, EE_START, action_cost)
    actions = ground_actions(problem)
    memo: dict = {}

    def cheapest(state, previous, point, left) -> float:
        """Brute force: the cheapest goal-reaching continuation of at most `left` actions, never undoing one."""
        key = (state, previous, point.tobytes(), left)
        if key not in memo:
            best = 0.0 if problem.is_goal(state) else math.inf
            if best and left:
                for action in actions:
                    if action.applicable(state) and (following := action.apply(state)) != previous:
                        target = s.ee_target(action, state)
                        step = provider.costs([(point, target)])[0]
                        best = min(best, step + action_cost + cheapest(following, state, target, left - 1))
            memo[key] = best
        return memo[key]

    checked = 0

    def visit(state, previous, point, depth) -> None:
        nonlocal checked
        left = BOUND_LENGTH - depth
        true_cost = cheapest(state, previous, point, left)
        # a continuation longer than `left` costs more than left + 1 (action_cost 1): the capped minimum is exact
        if true_cost <= left + 1:
            needed = bound.needs(state, point, previous)
            bound.learn(needed, provider.costs(needed))
            assert bound(state, point, previous) <= true_cost + 1e-9, (state, depth)
            checked += 1
        if depth < 6 and not problem.is_goal(state):
            for action in actions:
                if action.applicable(state) and (following := action.apply(state)) != previous:
                    visit(following, state, s.ee_target(action, state), depth + 1)

    visit(problem.init, None, EE_START, 0)
    assert checked >= 6  # table clearing has few states; the box scenes give dozens


@pytest.mark.parametrize("make_scene", [ranked_scene, two_trays_scene])
@pytest.mark.parametrize("provider_seed", range(3))
def test_weighted_search_stays_within_its_weight_of_the_optimum(domain, make_scene, provider_seed):
    s = make_scene()
    problem = problem_of(domain, s)
    provider = RandomCosts(provider_seed)
    optimum = enumerate_plans(problem, s, provider, 1.0, max_length=8, allow_undo=False)[0][0]
    assert optimum <= 9.0  # a plan of more than 8 actions costs more than 9: the enumeration holds the optimum
    for weight in (1.0, 1.25, 2.0, 5.0):
        plan = SymbolicSearch(problem, provider, s.ee_target, EE_START, action_cost=1.0, weight=weight).next_plan()
        assert plan.suboptimality_bound == weight
        assert optimum - 1e-9 <= plan.estimated_cost <= weight * optimum + 1e-9
        if weight == 1.0:
            assert plan.estimated_cost == pytest.approx(optimum, rel=1e-12)
    with pytest.raises(ConfigError, match="weight must be a finite number >= 1"):
        SymbolicSearch(problem, provider, s.ee_target, EE_START, weight=0.5)


def test_an_impatient_weighted_search_raises_its_weight_and_reports_it(domain):
    s = paper_pick_and_place()
    problem = problem_of(domain, s)
    provider = RandomCosts(7)
    optimum = SymbolicSearch(problem, provider, s.ee_target, EE_START, action_cost=1.0).next_plan().estimated_cost
    patient = SymbolicSearch(problem, provider, s.ee_target, EE_START, action_cost=1.0, weight=1.1)
    assert patient.next_plan().suboptimality_bound == 1.1 and patient.nodes_expanded > 3
    impatient = SymbolicSearch(problem, provider, s.ee_target, EE_START, action_cost=1.0, weight=1.1, patience=3)
    plan = impatient.next_plan()
    assert plan.suboptimality_bound > 1.1 and plan.suboptimality_bound == impatient.weight
    # 1.1 -> 1.2 -> 1.4 ...: the excess over 1 doubles per rise (and the patience with it: 3, 6, 12 ...)
    assert round(math.log2((plan.suboptimality_bound - 1.0) / 0.1), 9).is_integer()
    assert optimum - 1e-9 <= plan.estimated_cost <= plan.suboptimality_bound * optimum + 1e-9
    exact = SymbolicSearch(problem, provider, s.ee_target, EE_START, action_cost=1.0, patience=3)
    assert exact.next_plan().estimated_cost == pytest.approx(optimum) and exact.weight == 1.0  # exact stays exact
    with pytest.raises(ConfigError, match="patience must be at least 1"):
        SymbolicSearch(problem, provider, s.ee_target, EE_START, patience=0)


def test_a_penalised_action_costs_more_only_where_its_facts_hold(domain):
    """penalise(pick(box_a), {box_b still on table1}): orders that move box_b first are unchanged, orders that take
    box_a beside it pay the penalty; the first plan is the cheapest under those costs (brute force)."""
    s = two_box_scene()
    problem = problem_of(domain, s)
    searcher = SymbolicSearch(problem, EuclideanHeuristic(), s.ee_target, EE_START, action_cost=0.1)
    unpenalised = searcher.next_plan()
    assert names(unpenalised)[0] == "pick(box_a, table1)"  # A is nearer: taken first without the penalty
    searcher = SymbolicSearch(problem, EuclideanHeuristic(), s.ee_target, EE_START, action_cost=0.1)
    pick_a = next(a for a in searcher.actions if str(a) == "pick(box_a, table1)")
    facts = frozenset({("on", "box_a", "table1"), ("on", "box_b", "table1")})
    searcher.penalise(pick_a, facts, 5.0)
    first = searcher.next_plan()

    def penalised_cost(plan_names: tuple[str, ...], cost: float) -> float:
        actions = [next(a for a in searcher.actions if str(a) == n) for n in plan_names]
        state = set(problem.init)
        for action in actions:
            if action == pick_a and facts <= state:
                cost += 5.0
            state = (state - action.delete) | action.add
        return cost

    brute = sorted(
        (penalised_cost(n, c), n)
        for c, n in enumerate_plans(problem, s, EuclideanHeuristic(), 0.1, 4, allow_undo=False)
    )
    assert names(first)[0] == "pick(box_b, table1)"
    assert first.estimated_cost == pytest.approx(brute[0][0], rel=1e-12) and tuple(names(first)) == brute[0][1]
    with pytest.raises(QueryError, match="penalty"):
        searcher.penalise(pick_a, facts, math.inf)
