"""Level 3's batched phase NLP (path_program): the parametric signed distance against the per-primitive ones, the
assembled Jacobian and Hessian against CasADi's own differentiation of the same rows, and the solution against an
NLP built the direct way (per step a call of the centres and one of the pair row per pair: collision_rows)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from test_path_optimisation import drawer_pull_keyframes, pick_and_place_keyframes

from rlgp_core.scenes import generate_table_clearing
from rlgp_planner.collision_model import pair_row, pair_tables
from rlgp_planner.nlp import NlpProgram
from rlgp_planner.path_optimisation import PathOptimiser, PathParams
from rlgp_planner.path_program import PathRows, perpendicular_basis
from rlgp_planner.pddl_model import Switch
from rlgp_planner.sphere_model import (
    primitive_parameters,
    sd_point_box,
    sd_point_cylinder,
    sd_points_primitives,
)
from rlgp_planner.switch_optimiser import SwitchOptimiser


def _rotation(rng) -> np.ndarray:
    quaternion = rng.normal(size=4)
    w, x, y, z = quaternion / np.linalg.norm(quaternion)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_the_parametric_distance_equals_the_box_and_cylinder_distances():
    rng = np.random.default_rng(3)
    points, parameters, expected = [], [], []
    for index in range(40):
        X = np.eye(4)
        X[:3, :3], X[:3, 3] = _rotation(rng), rng.uniform(-1, 1, 3)
        for _ in range(10):
            p = X[:3, 3] + rng.uniform(-0.45, 0.45, 3)  # inside, outside, near faces, edges and the axis
            if index % 2:
                half = rng.uniform(0.05, 0.4, 3)
                parameters.append(primitive_parameters(X, half))
                expected.append(float(sd_point_box(p, X, half)))
            else:
                radius, half_length = rng.uniform(0.05, 0.4, 2)
                parameters.append(primitive_parameters(X, cylinder=(radius, half_length)))
                expected.append(float(sd_point_cylinder(p, X, radius, half_length)))
            points.append(p)
    point, parameter = ca.SX.sym("p", 3, len(points)), ca.SX.sym("c", 16, len(points))
    batched = ca.Function("sd", [point, parameter], [sd_points_primitives(point, parameter)])
    values = np.asarray(batched(np.array(points).T, np.array(parameters).T)).ravel()
    np.testing.assert_allclose(values, expected, atol=1e-12)
    assert np.sum(np.array(expected) < 0) > 30 and np.sum(np.array(expected) > 0) > 100


def _captured_phases(optimiser: PathOptimiser, monkeypatch, solve) -> list:
    """The phases the optimiser builds NLPs for while `solve` runs (their pair sets as they were then)."""
    phases = []
    build = PathRows.program

    def record(rows, phase):
        snapshot = type(phase)(**vars(phase))
        snapshot.step_pairs = [set(pairs) for pairs in phase.step_pairs]
        snapshot.between = {key: set(pairs) for key, pairs in phase.between.items()}
        phases.append(snapshot)
        return build(rows, phase)

    monkeypatch.setattr(PathRows, "program", record)
    result = solve()
    monkeypatch.undo()
    assert result.success, result.reason
    return phases


@pytest.fixture(scope="module")
def phases(robot, collision_model):
    """Phase NLPs of a pick-and-place (every phase optimised) and of a drawer pull, with points between steps
    added to one of them as the active-set rounds add them."""
    monkeypatch = pytest.MonkeyPatch()
    optimiser = PathOptimiser(robot, PathParams(accept_valid_guess=False), collision_model)
    world, q_start, keyframes = pick_and_place_keyframes(robot, collision_model)
    captured = _captured_phases(optimiser, monkeypatch, lambda: optimiser.solve(world, q_start, keyframes.keyframes))
    drawer_world, q_drawer, pull = drawer_pull_keyframes(robot, collision_model)
    captured += _captured_phases(
        optimiser, monkeypatch, lambda: optimiser.solve(drawer_world, q_drawer, pull.keyframes)
    )
    assert any(phase.drawer is not None for phase in captured)
    assert any(phase.spheres.kinds.tolist().count("held") for phase in captured)
    with_points = type(captured[1])(**vars(captured[1]))
    T = with_points.steps
    points = ((0, 0.5), (3, 0.3), (3, 0.5), (T - 1, 0.7))  # both ends' segments and two points on one segment
    with_points.between = {(k, s): set(with_points.step_pairs[min(max(k, 1), T - 1)]) for k, s in points}
    return optimiser, captured + [with_points]


def collision_rows(spheres, obstacles, centres, pairs, margins):
    """The pairs' rows at one configuration, one pair_row call per pair."""
    rows = [
        pair_row()(centres[:, i], ca.DM(pair_tables(spheres, obstacles, [j], [i], margins[j, i])))
        for j, i in sorted(pairs)
    ]
    return ca.vertcat(*rows) if rows else ca.MX(0, 1)


def _direct_program(rows: PathRows, phase):
    """The same NLP built the direct way: per step a call of the centres and of each obstacle's distance
    (collision_rows), the hand pose per line step."""
    model = rows.model
    robot = model.robot
    T = phase.steps
    X = ca.MX.sym("q", robot.nq, T - 1)
    Q = ca.horzcat(ca.DM(phase.q_from), X, ca.DM(phase.q_to))
    program = NlpProgram(ca.vec(X))
    step_limit = np.tile(robot.velocity_limits * phase.dt, T)
    program.constrain(ca.vec(Q[:, 1:] - Q[:, :-1]), -step_limit, step_limit)
    spheres, obstacles = phase.spheres, phase.obstacles
    for t in range(1, T):
        program.constrain(
            collision_rows(spheres, obstacles, spheres.centres(Q[:, t]), phase.step_pairs[t], phase.margins),
            0.0,
            np.inf,
        )
    for (k, s), pairs in sorted(phase.between.items()):
        q = (1 - s) * Q[:, k] + s * Q[:, k + 1]
        program.constrain(collision_rows(spheres, obstacles, spheres.centres(q), pairs, phase.margins), 0.0, np.inf)
    for line in phase.lines:
        if not line.distance:
            continue
        for t in line.steps:
            R_WE, p_WE = model.ee_pose(Q[:, t])
            offset = p_WE - ca.DM(line.origin)
            program.constrain(
                ca.mtimes(ca.DM(perpendicular_basis(line.direction)), offset), -line.tolerance, line.tolerance
            )
            program.constrain(
                ca.dot(offset, ca.DM(line.direction)), line.distance if t == line.far_step else 0.0, np.inf
            )
            program.constrain(ca.dot(R_WE[:, 2], ca.DM(line.palm_z)), math.cos(line.angle), 1.0)
    if phase.drawer is not None:
        drawer = phase.drawer
        axis = drawer.end - drawer.start
        length = float(np.linalg.norm(axis))
        for t in range(1, T):
            R_WE, p_WE = model.ee_pose(Q[:, t])
            offset = p_WE - ca.DM(drawer.start)
            program.constrain(
                ca.mtimes(ca.DM(perpendicular_basis(axis / length)), offset), -drawer.tolerance, drawer.tolerance
            )
            program.constrain(ca.dot(offset, ca.DM(axis / length)), 0.0, length)
            error = ca.mtimes(ca.DM(drawer.R_WE.T), R_WE)
            skew = 0.5 * ca.vertcat(error[2, 1] - error[1, 2], error[0, 2] - error[2, 0], error[1, 0] - error[0, 1])
            program.constrain(skew, -drawer.angle, drawer.angle)
    weights = np.ones(robot.nq)
    weights[:2], weights[2] = PathParams().base_weight, PathParams().yaw_weight
    velocity, acceleration = Q[:, 1:] - Q[:, :-1], Q[:, 2:] - 2 * Q[:, 1:-1] + Q[:, :-2]
    objective = (
        ca.sum2(ca.sum1(ca.DM(weights) * velocity**2)) / phase.dt
        + PathParams().acceleration_weight * ca.sum2(ca.sum1(ca.DM(weights) * acceleration**2)) / phase.dt**3
    )
    return program, objective


def test_the_assembled_jacobian_and_hessian_equal_casadis_differentiation(phases):
    optimiser, captured = phases
    rng = np.random.default_rng(1)
    for phase in captured:
        _, program, objective, derivatives = optimiser.rows.program(phase)
        g, _, _ = program.stacked()
        automatic = ca.nlpsol("automatic", "ipopt", {"x": program.x, "f": objective, "g": g}, {"print_time": False})
        for _ in range(3):
            x = np.vstack([phase.q_from] * (phase.steps - 1)).ravel() + 0.05 * rng.normal(size=program.x.numel())
            lam_f, lam_g = rng.uniform(0.5, 2.0), rng.normal(size=g.numel())
            values, jacobian = derivatives["jac_g"](x, [])
            expected_values, expected_jacobian = automatic.get_function("nlp_jac_g")(x, [])
            np.testing.assert_allclose(np.asarray(values), np.asarray(expected_values), atol=1e-12)
            np.testing.assert_allclose(np.asarray(jacobian), np.asarray(expected_jacobian), atol=1e-10)
            hessian = np.asarray(derivatives["hess_lag"](x, [], lam_f, lam_g))
            expected = np.asarray(automatic.get_function("nlp_hess_l")(x, [], lam_f, lam_g))
            scale = max(1.0, np.max(np.abs(expected)))
            np.testing.assert_allclose(np.triu(hessian), np.triu(expected), atol=1e-9 * scale)
    assert any(phase.between for phase in captured)


def test_the_batched_nlp_solves_to_the_direct_nlps_solution(phases, robot):
    optimiser, captured = phases
    generated = optimiser.rows.functions.generated_sets
    for phase in captured:
        x0 = robot.interpolate(phase.q_from, phase.q_to, phase.steps)[1:-1].ravel()
        lower = np.tile(robot.lower, phase.steps - 1)
        upper = np.tile(robot.upper, phase.steps - 1)
        solutions = []
        for program, objective, derivatives in (
            optimiser.rows.program(phase)[1:],
            (*_direct_program(optimiser.rows, phase), None),
        ):
            solutions.append(
                program.solve(
                    objective,
                    x0,
                    lower,
                    upper,
                    max_cpu_time=30.0,
                    hessian="exact",
                    tolerance=1e-4,
                    derivatives=derivatives,
                )
            )
        batched, direct = solutions
        assert batched.status == direct.status
        assert batched.iterations == direct.iterations
        np.testing.assert_allclose(batched.x, direct.x, atol=1e-6)
    # the derivative functions of each sphere set were generated once, when the optimiser first met it
    assert optimiser.rows.functions.generated_sets == generated


def test_level_two_assembled_derivatives_equal_casadis_differentiation(robot, collision_model, monkeypatch):
    """The switch NLPs (palm pose rows differentiated by CasADi, pair rows assembled) of a grasp and a place."""
    from rlgp_planner.assembled_nlp import AssembledNlp

    built = []
    finish = AssembledNlp.finish

    def record(nlp, objective, objective_hessian):
        result = finish(nlp, objective, objective_hessian)
        built.append(result)
        return result

    monkeypatch.setattr(AssembledNlp, "finish", record)
    world = generate_table_clearing(0)
    q_start = robot.home.copy()
    q_start[:3] = world.robot_start
    target = next(body.name for body in world.objects() if body.name not in world.drawers)
    SwitchOptimiser(robot, collision_model=collision_model).solve(
        world, [Switch("grasp", target, None)], q_start, np.random.default_rng(0)
    )
    assert built
    rng = np.random.default_rng(2)
    for program, objective, derivatives in built[:6]:
        g, _, _ = program.stacked()
        automatic = ca.nlpsol("automatic", "ipopt", {"x": program.x, "f": objective, "g": g}, {"print_time": False})
        x = q_start + 0.1 * rng.normal(size=robot.nq)
        lam_g = rng.normal(size=g.numel())
        np.testing.assert_allclose(
            np.asarray(derivatives["jac_g"](x, [])[1]),
            np.asarray(automatic.get_function("nlp_jac_g")(x, [])[1]),
            atol=1e-10,
        )
        expected = np.asarray(automatic.get_function("nlp_hess_l")(x, [], 1.3, lam_g))
        np.testing.assert_allclose(
            np.triu(np.asarray(derivatives["hess_lag"](x, [], 1.3, lam_g))), np.triu(expected), atol=1e-9
        )
