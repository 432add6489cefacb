"""Container capacities (world file -> problem -> grounding -> search) and where a re-pick is priced from."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from rlgp_core.errors import ConfigError, QueryError
from rlgp_core.world import load_world, world_from_dict
from rlgp_planner.heuristics import EuclideanHeuristic
from rlgp_planner.lgp import GRASP_STANDOFF, EndEffectorTargets, problem_for_world
from rlgp_planner.pddl_model import contents, ground_actions, load_domain, with_capacities
from rlgp_planner.symbolic_search import SymbolicSearch

ROOT = Path(__file__).resolve().parents[1]
DOMAIN = load_domain(ROOT / "ros_ws/src/rlgp_description/config/tasks/domain.pddl")
SORTING = ROOT / "ros_ws/src/rlgp_description/config/worlds/sorting.yaml"
CLEARING = ROOT / "ros_ws/src/rlgp_description/config/worlds/table_clearing.yaml"


@pytest.fixture(scope="module")
def sorting():
    return load_world(SORTING)


def edited(world, body: str, **fields) -> dict:
    data = copy.deepcopy(world.to_dict())
    next(b for b in data["bodies"] if b["name"] == body).update(fields)
    return data


def action(problem, text: str):
    return next(a for a in ground_actions(problem) if str(a) == text)


def test_a_tray_holds_as_many_as_the_goal_puts_on_it_unless_its_file_says(sorting):
    assert {t.name: sorting.capacity(t.name) for t in sorting.trays()} == {
        "tray_red": 1,
        "tray_green": 1,
        "tray_blue": 1,
        "tray_yellow": 1,
    }
    assert sorting.capacity("table1") is None
    two_blue = world_from_dict(
        edited(sorting, "box_yellow4")
        | {"goal": [["on", "box_blue1", "tray_blue"], ["on", "box_yellow4", "tray_blue"]]},
        "two_blue",
    )
    assert two_blue.capacity("tray_blue") == 2 and two_blue.capacity("tray_red") == 1
    roomy = world_from_dict(edited(sorting, "tray_red", capacity=3), "roomy")
    assert roomy.capacity("tray_red") == 3 and roomy.fingerprint() != sorting.fingerprint()
    clearing = load_world(CLEARING)
    drawer = next(iter(clearing.drawers))
    assert clearing.capacity(drawer) == sum(1 for fact in clearing.goal if fact[0] == "in")
    with pytest.raises(QueryError, match="no body or drawer 'sofa'"):
        sorting.capacity("sofa")


@pytest.mark.parametrize("value", [0, -1, 1.5, True, "two", None])
def test_a_bad_capacity_is_refused_naming_the_tray_and_the_field(sorting, value):
    with pytest.raises(ConfigError, match=r"body 'tray_red'.*field 'capacity'.*integer >= 1"):
        world_from_dict(edited(sorting, "tray_red", capacity=value), "bad")


def test_a_goal_beyond_a_capacity_is_refused_when_the_world_is_read(sorting):
    data = edited(sorting, "tray_blue", capacity=1)
    data["goal"] = [["on", "box_blue1", "tray_blue"], ["on", "box_red2", "tray_blue"]]
    with pytest.raises(ConfigError, match="puts 2 objects into 'tray_blue', whose capacity is 1"):
        world_from_dict(data, "crowded")


def test_a_problem_refuses_capacities_it_cannot_keep(sorting):
    problem = problem_for_world(sorting, DOMAIN)
    with pytest.raises(ConfigError, match="'sofa'.*not one of its objects"):
        with_capacities(problem, {"sofa": 1})
    with pytest.raises(ConfigError, match="integer >= 1"):
        with_capacities(problem, {"tray_red": 0})


def test_placing_into_a_full_tray_is_not_applicable(sorting):
    problem = problem_for_world(sorting, DOMAIN)
    assert problem.capacities == {"tray_red": 1, "tray_green": 1, "tray_blue": 1, "tray_yellow": 1}
    state = problem.init
    for step in ("pick(box_yellow4, table1)", "place(box_yellow4, tray_blue)", "pick(box_blue1, table1)"):
        state = action(problem, step).apply(state)
    assert contents(state, "tray_blue") == 1
    full = action(problem, "place(box_blue1, tray_blue)")
    assert not full.applicable(state)
    with pytest.raises(QueryError, match="tray_blue is full"):
        full.apply(state)
    assert action(problem, "place(box_blue1, tray_red)").applicable(state)
    assert action(problem, "place(box_blue1, table1)").applicable(state), "a table holds any number"


def test_no_plan_of_the_search_overfills_a_tray(sorting):
    problem = problem_for_world(sorting, DOMAIN)
    targets = EndEffectorTargets(sorting)
    search = SymbolicSearch(problem, EuclideanHeuristic(), targets, np.array([0.0, 0.0, 0.8]), action_cost=2.0)
    for _ in range(5):
        plan = search.next_plan()
        assert plan is not None and problem.is_goal(plan.states[-1])
        for state in plan.states:
            assert all(contents(state, tray) <= limit for tray, limit in problem.capacities.items())


def test_an_object_placed_in_a_tray_is_picked_again_from_where_it_rests(sorting):
    problem = problem_for_world(sorting, DOMAIN)
    targets = EndEffectorTargets(sorting)
    place = action(problem, "place(box_yellow4, tray_blue)")
    placed = place.apply(action(problem, "pick(box_yellow4, table1)").apply(problem.init))
    repick = action(problem, "pick(box_yellow4, tray_blue)")
    place_point, grasp_point = targets(place, problem.init), targets(repick, placed)
    box = sorting.bodies["box_yellow4"]
    resting_centre = sorting.surface_height("tray_blue") + box.primitives[0].size[2] / 2
    assert grasp_point[2] == pytest.approx(resting_centre + GRASP_STANDOFF)
    np.testing.assert_allclose(grasp_point[:2], place_point[:2])
    assert EuclideanHeuristic().costs([(place_point, grasp_point)])[0] > 0.01
