"""Level 3's phase NLP (path_optimisation): its data (Phase, Line, DrawerMotion) and its rows (PathRows).

Each family of rows is one mapped call of a function every phase of the robot shares, with derivatives assembled by
assembled_nlp: velocity limits, the sphere-obstacle pairs of every step and of the points between steps that the
active-set rounds add, the approach and retreat line rows, and a held drawer's axis rows. The rows are those of the
paper's PathOptimization; tests/test_path_program.py checks them, their derivatives and a solved phase against the
direct construction (a call of the centres and of each pair's distance per step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .assembled_nlp import AssembledNlp, RowFamily, RowFunctions
from .collision_model import CollisionModel, Obstacle, SphereSet
from .nlp import NlpProgram

LINE_PARAMETERS = 15  # origin (3), perpendicular basis (6), direction (3), palm z (3)
DRAWER_PARAMETERS = 21  # start (3), perpendicular basis (6), direction (3), R_WE at the start, column-major (9)


@dataclass(frozen=True)
class Line:
    """The palm stays within `tolerance` of the line through `origin` along `direction` at the given steps, at
    least `distance` out at `far_step`, with its z axis within `angle` of `palm_z`."""

    steps: tuple[int, ...]
    far_step: int
    origin: np.ndarray
    direction: np.ndarray
    distance: float
    palm_z: np.ndarray
    tolerance: float
    angle: float
    excluded: frozenset[tuple[int, int]]  # (obstacle, sphere) pairs in contact at the switch: free on the line


@dataclass(frozen=True)
class DrawerMotion:
    """A held drawer: the palm on the segment start -> end, orientation fixed."""

    start: np.ndarray
    end: np.ndarray
    R_WE: np.ndarray
    tolerance: float
    angle: float


@dataclass
class Phase:
    """One phase's NLP data: the fixed ends, step count and time, sphere set and obstacles, the active pairs at each
    step and at points between steps (segment k, fraction s), the lines and the drawer motion, and the clearance
    each obstacle-sphere pair keeps in the NLP (pair_margins, with the step slack) and in a guess kept as it is
    (without)."""

    q_from: np.ndarray
    q_to: np.ndarray
    steps: int
    dt: float
    spheres: SphereSet
    obstacles: list[Obstacle]
    step_pairs: list[set[tuple[int, int]]]
    between: dict[tuple[int, float], set[tuple[int, int]]]
    lines: list[Line]
    drawer: DrawerMotion | None
    margins: np.ndarray
    kept: np.ndarray


def perpendicular_basis(direction: np.ndarray) -> np.ndarray:
    """2 x 3: two unit vectors orthogonal to `direction` and to each other."""
    direction = direction / np.linalg.norm(direction)
    helper = np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    first = np.cross(direction, helper)
    first /= np.linalg.norm(first)
    return np.vstack([first, np.cross(direction, first)])


def axis_of(drawer: DrawerMotion) -> tuple[np.ndarray, float]:
    """(unit direction, length) of the drawer's segment (x when it has no length)."""
    axis = drawer.end - drawer.start
    length = float(np.linalg.norm(axis))
    return (axis / length if length > 1e-9 else np.array([1.0, 0.0, 0.0])), length


class PathRows:
    """Builds the phase NLPs of one collision model (see the module docstring) with assembled_nlp, whose derivative
    functions both levels share; thread-safe."""

    def __init__(self, model: CollisionModel, weights: np.ndarray, acceleration_weight: float):
        self.model = model
        self.functions = RowFunctions.for_model(model)
        self._weights = np.asarray(weights, float)
        self._acceleration_weight = acceleration_weight
        q = ca.SX.sym("q", model.robot.nq)
        R_WE, p_WE = model.ee_pose(q)
        line = ca.SX.sym("line", LINE_PARAMETERS)
        offset = p_WE - line[0:3]
        line_rows = ca.vertcat(
            ca.mtimes(ca.reshape(line[3:9], 2, 3), offset), ca.dot(offset, line[9:12]), ca.dot(R_WE[:, 2], line[12:15])
        )
        drawer = ca.SX.sym("drawer", DRAWER_PARAMETERS)
        offset = p_WE - drawer[0:3]
        error = ca.mtimes(ca.reshape(drawer[12:21], 3, 3).T, R_WE)
        skew = 0.5 * ca.vertcat(error[2, 1] - error[1, 2], error[0, 2] - error[2, 0], error[1, 0] - error[0, 1])
        drawer_rows = ca.vertcat(ca.mtimes(ca.reshape(drawer[3:9], 2, 3), offset), ca.dot(offset, drawer[9:12]), skew)
        self._line = RowFamily("line", q, line, line_rows)
        self._drawer = RowFamily("drawer", q, drawer, drawer_rows)

    def program(self, phase: Phase) -> tuple[ca.MX, NlpProgram[ca.MX], ca.MX, dict]:
        """(X, the NLP's rows, objective, nlpsol options with its Jacobian and Hessian): velocity limits, the pairs
        of every step, the pairs of the points between steps, the line rows, the drawer rows."""
        robot = self.model.robot
        nq, T = robot.nq, phase.steps
        X = ca.MX.sym("q", nq, T - 1)
        Q = ca.horzcat(ca.DM(phase.q_from), X, ca.DM(phase.q_to))
        nlp = AssembledNlp(self.functions, ca.vec(X), Q, lambda column: column - 1 if 1 <= column <= T - 1 else None)
        step_limit = np.tile(robot.velocity_limits * phase.dt, T)
        differences = [((t - 1) * nq, t, 1.0) for t in range(1, T + 1)] + [
            ((t - 1) * nq, t - 1, -1.0) for t in range(1, T + 1)
        ]
        nlp.linear(ca.vec(Q[:, 1:] - Q[:, :-1]), -step_limit, step_limit, differences)
        # the pairs at the steps, then at the points between steps (fixed weights on the two steps)
        groups: list[tuple[tuple[int, float], ...]] = [((t, 1.0),) for t in range(1, T)]
        pair_groups = list(phase.step_pairs[1:T])
        for k, s in sorted(phase.between):
            groups.append(((k, 1.0 - s), (k + 1, s)))
            pair_groups.append(phase.between[(k, s)])
        nlp.pairs(phase.spheres, phase.obstacles, phase.margins, groups, pair_groups)
        for family, steps, tables, lower, upper in (self._line_rows(phase), self._drawer_rows(phase)):
            nlp.family(family, steps, np.array(tables).T, np.array(lower), np.array(upper))
        velocity = Q[:, 1:] - Q[:, :-1]
        acceleration = Q[:, 2:] - 2 * Q[:, 1:-1] + Q[:, :-2]
        weights = ca.DM(self._weights)
        objective = (
            ca.sum2(ca.sum1(weights * velocity**2)) / phase.dt
            + self._acceleration_weight * ca.sum2(ca.sum1(weights * acceleration**2)) / phase.dt**3
        )
        program, objective, derivatives = nlp.finish(objective, self._objective_hessian(T, phase.dt))
        return X, program, objective, derivatives

    def _objective_hessian(self, T: int, dt: float) -> np.ndarray:
        """The constant Hessian of the smoothness objective in the variables q_1 .. q_{T-1}."""
        velocity = np.diff(np.eye(T + 1), axis=0)[:, 1:T]  # T x (T-1): Q_{t+1} - Q_t in the variable columns
        acceleration = np.diff(np.eye(T + 1), n=2, axis=0)[:, 1:T]
        weights = np.diag(self._weights)
        return 2 * (
            np.kron(velocity.T @ velocity, weights) / dt
            + self._acceleration_weight * np.kron(acceleration.T @ acceleration, weights) / dt**3
        )

    def _line_rows(self, phase: Phase):
        steps, tables, lower, upper = [], [], [], []
        for line in phase.lines:
            if not line.distance:
                continue
            basis = perpendicular_basis(line.direction).ravel(order="F")
            for t in line.steps:
                steps.append(t)
                tables.append(np.concatenate([line.origin, basis, line.direction, line.palm_z]))
                far = line.distance if t == line.far_step else 0.0
                lower += [-line.tolerance, -line.tolerance, far, math.cos(line.angle)]
                upper += [line.tolerance, line.tolerance, np.inf, 1.0]
        return self._line, steps, tables, lower, upper

    def _drawer_rows(self, phase: Phase):
        if phase.drawer is None:
            return self._drawer, [], [], [], []
        drawer, T = phase.drawer, phase.steps
        direction, length = axis_of(drawer)
        table = np.concatenate(
            [drawer.start, perpendicular_basis(direction).ravel(order="F"), direction, drawer.R_WE.ravel("F")]
        )
        bound = np.array([drawer.tolerance, drawer.tolerance, length] + [drawer.angle] * 3)
        return (
            self._drawer,
            list(range(1, T)),
            [table] * (T - 1),
            np.tile(bound * [-1, -1, 0, -1, -1, -1], T - 1).tolist(),
            np.tile(bound, T - 1).tolist(),
        )
