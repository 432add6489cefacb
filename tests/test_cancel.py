"""Cancel inside a level's work: IPOPT stops at its next iteration (its intermediate callback), the symbolic search
before its next expansion, and the planner ends the plan saying where it was cancelled. The 0.5 s figure over ROS
is bench_cancel's."""

from __future__ import annotations

import threading
import time

import casadi as ca
import numpy as np
import pytest
from robot_helpers import HSRB_CONFIG, REPO

from rlgp_core.errors import Cancelled
from rlgp_planner.lgp import LgpPlanner, PlannerParams
from rlgp_planner.nlp import NlpProgram
from rlgp_planner.pddl_model import load_domain
from rlgp_reachability_srv.reachability_graph import GraphParams
from rlgp_reachability_srv.reachability_service import ReachabilityService, ServiceSettings

CONFIG = REPO / "ros_ws/src/rlgp_description/config"


def _rosenbrock_chain(n: int = 60) -> tuple[NlpProgram, ca.SX, np.ndarray]:
    """A problem IPOPT needs tens of iterations for, with constraints, and its analytic optimum x = 1."""
    x = ca.SX.sym("x", n)
    program = NlpProgram(x)
    program.constrain(x[:10], -10.0, 10.0)
    objective = ca.sum1(100 * (x[1:] - x[:-1] ** 2) ** 2) + ca.sum1((1 - x[:-1]) ** 2)
    return program, objective, np.full(n, -1.2)


def _solve(program, objective, x0, **options):
    return program.solve(
        objective,
        x0,
        np.full(len(x0), -10.0),
        np.full(len(x0), 10.0),
        max_cpu_time=30.0,
        hessian="exact",
        tolerance=1e-6,
        **options,
    )


def test_a_stop_condition_that_never_holds_leaves_the_solution_as_without_it():
    program, objective, x0 = _rosenbrock_chain()
    plain = _solve(program, objective, x0)
    watched = _solve(program, objective, x0, should_stop=lambda: False)
    assert plain.success and watched.success
    assert watched.iterations == plain.iterations
    np.testing.assert_allclose(watched.x, plain.x, atol=1e-9)
    # the Rosenbrock chain's minimum is all ones: an independent check that the answer is the optimum
    np.testing.assert_allclose(plain.x, np.ones(len(x0)), atol=1e-5)


def test_ipopt_stops_at_the_iteration_the_condition_turns_true():
    program, objective, x0 = _rosenbrock_chain()
    full = _solve(program, objective, x0)
    assert full.iterations > 10, "the problem must take more iterations than the stop point"
    asked = []

    def stop_after_five() -> bool:
        asked.append(True)
        return len(asked) > 6  # once before the solve, then once per iteration (the starting point's included)

    with pytest.raises(Cancelled, match="IPOPT stopped after 5 iterations"):
        _solve(program, objective, x0, should_stop=stop_after_five)
    assert len(asked) == 7


def test_a_solve_asked_to_stop_before_it_starts_raises_without_calling_ipopt():
    program, objective, x0 = _rosenbrock_chain()
    with pytest.raises(Cancelled, match="before IPOPT started"):
        _solve(program, objective, x0, should_stop=lambda: True)


@pytest.fixture(scope="module")
def service(tmp_path_factory) -> ReachabilityService:
    service = ReachabilityService(
        ServiceSettings(HSRB_CONFIG, None, tmp_path_factory.mktemp("graphs"), GraphParams()), log=lambda text: None
    )
    service.load_world(CONFIG / "worlds/sorting.yaml")
    return service


@pytest.mark.parametrize("level", ["symbolic", "switch", "path"])
def test_a_cancel_during_a_level_ends_the_plan_inside_that_level(service, level):
    """The cancel is set from another thread a moment after the planner reports the level, as the planner node's
    action server does while the planner runs."""
    planner = LgpPlanner(
        service.robot, load_domain(CONFIG / "tasks/domain.pddl"), PlannerParams(time_budget=300.0), service
    )
    reached, cancelled = threading.Event(), threading.Event()

    def progress(reported, *rest) -> None:
        if reported == level:
            reached.set()

    def cancel_soon() -> None:
        if reached.wait(timeout=300.0):
            time.sleep(0.2)  # inside the level's work, not at its first check
            cancelled.set()

    canceller = threading.Thread(target=cancel_soon, daemon=True)
    canceller.start()
    plan = planner.plan(service.world, progress=progress, should_cancel=cancelled.is_set)
    canceller.join(timeout=1.0)
    assert reached.is_set(), f"planning never reached the {level} level: {plan.message}"
    assert not plan.success, "the plan ended before the cancel"
    # the symbolic search of this world may hand over to level 2 within the 0.2 s; any level it was in is named
    assert plan.message.startswith("cancelled"), plan.message
    if level != "symbolic":
        # ended inside the level's work (IPOPT's callback or the check before a solve), not after the candidate:
        # how fast is bench_cancel's figure, not a test's
        assert f"in the {level} level" in plan.message and "stopped" in plan.message, plan.message


def test_the_time_budget_ends_level_2_inside_its_work(service, monkeypatch):
    """Level 2 stops at the budget as the other levels do; it used to stop only for a cancel (PR2 runs with a 60 s
    budget took up to 97 s). A clock that jumps past the deadline as level 2 starts ends the plan there, with the
    budget's message (the benchmark's "budget" category)."""
    from rlgp_planner import lgp

    planner = LgpPlanner(
        service.robot, load_domain(CONFIG / "tasks/domain.pddl"), PlannerParams(time_budget=300.0), service
    )
    real_clock, offset = time.monotonic, [0.0]
    monkeypatch.setattr(lgp.time, "monotonic", lambda: real_clock() + offset[0])

    def progress(reported, *rest) -> None:
        if reported == "switch":
            offset[0] = 1000.0

    plan = planner.plan(service.world, progress=progress)
    assert not plan.success
    assert plan.message.startswith("time budget of 300.0 s used up in the switch level"), plan.message
