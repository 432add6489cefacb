"""Level 3's phase NLP (path_optimisation) as a handful of batched CasADi calls.

Built the direct way (a call of the sphere-centres function per step, of each obstacle's distance per step, of the
hand pose per line step), a phase NLP had hundreds of MX call nodes, and building IPOPT's derivatives through them
cost a phase as much as solving it (docs/BENCHMARKS.md, "What a level-3 NLP costs"). Here each family of rows is
one mapped call of one SX function that every phase of the robot shares:

- the sphere centres of all steps in one call; the active pairs picked from them by one index and evaluated by one
  call of a signed distance that takes its primitive as numbers (the obstacle, or for a planar disc its outline:
  sphere_model.primitive_parameters), with the pair's radius, margin and the disc's heights;
- the same for the points between steps that the active-set rounds add;
- the approach and retreat line rows at their steps, and the drawer rows.

The mapped functions are kept per size, so CasADi generates their derivatives once per size, not once per NLP.
The rows are those of collision_model.collision_rows and of the paper's PathOptimization;
tests/test_path_program.py checks them, and a solved phase, against the direct construction.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .collision_model import CollisionModel, Obstacle, SphereSet
from .nlp import NlpProgram
from .sphere_model import PRIMITIVE_PARAMETERS, sd_points_primitives

_FAR = 1e6  # the height range of a spatial pair: its vertical gap never decides
PAIR_PARAMETERS = PRIMITIVE_PARAMETERS + 6  # + planar flag, z_low, z_high, half height, radius, margin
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


class _Assembly:
    """A sparse matrix whose nonzeros are linear in a column of source values: entry (row, col) = sum of
    coefficient x source[index] over its terms. Built numerically, then applied as one sparse product, so the
    NLP's Jacobian and Hessian are a few MX nodes however many pairs the phase has."""

    def __init__(self):
        self._rows, self._cols, self._sources, self._coefficients = [], [], [], []

    def add(self, rows, cols, sources, coefficients=1.0) -> None:
        rows, cols, sources = (np.asarray(v, int).ravel() for v in (rows, cols, sources))
        self._rows.append(rows)
        self._cols.append(cols)
        self._sources.append(sources)
        self._coefficients.append(np.broadcast_to(np.asarray(coefficients, float), rows.shape).ravel())

    def matrix(self, shape: tuple[int, int], source: ca.MX, upper: bool = False) -> ca.MX:
        """The matrix of `shape` (only its upper triangle when `upper`) from the source column."""
        rows, cols, sources, coefficients = (
            np.concatenate(v) if v else np.zeros(0, kind)
            for v, kind in (
                (self._rows, int),
                (self._cols, int),
                (self._sources, int),
                (self._coefficients, float),
            )
        )
        if upper:
            keep = rows <= cols
            rows, cols, sources, coefficients = rows[keep], cols[keep], sources[keep], coefficients[keep]
        # CasADi's sparsity is column-major: entries sorted by (col, row), duplicates summed by the product
        entries, entry_of_term = np.unique(cols * shape[0] + rows, return_inverse=True)
        sparsity = ca.Sparsity.triplet(
            shape[0], shape[1], (entries % shape[0]).tolist(), (entries // shape[0]).tolist()
        )
        if len(entries) == 0:
            return ca.MX(sparsity)
        mapping = _summed(entry_of_term, sources, coefficients, len(entries), source.numel())
        return ca.MX(sparsity, ca.mtimes(mapping, source))


def _summed(rows: np.ndarray, cols: np.ndarray, values: np.ndarray, n_rows: int, n_cols: int) -> ca.DM:
    """A sparse DM with duplicate (row, col) entries added (DM.triplet keeps only one)."""
    keys, index = np.unique(cols * n_rows + rows, return_inverse=True)
    total = np.zeros(len(keys))
    np.add.at(total, index, values)
    return ca.DM.triplet((keys % n_rows).tolist(), (keys // n_rows).tolist(), ca.DM(total), n_rows, n_cols)


class PathRows:
    """Builds the phase NLPs of one collision model (see the module docstring), with their Jacobian and Hessian
    assembled from derivative functions CasADi generates once per robot and sphere set; thread-safe."""

    def __init__(self, model: CollisionModel, weights: np.ndarray, acceleration_weight: float):
        self.model = model
        self._weights = np.asarray(weights, float)
        self._acceleration_weight = acceleration_weight
        nq = model.robot.nq
        point, table = ca.SX.sym("point", 3), ca.SX.sym("pair", PAIR_PARAMETERS)
        primitive = table[:PRIMITIVE_PARAMETERS]
        planar, z_low, z_high, half_height, radius, margin = (table[PRIMITIVE_PARAMETERS + k] for k in range(6))
        # a planar disc is measured against its outline at the outline's own height
        level = ca.vertcat(point[0], point[1], point[2] + planar * (primitive[11] - point[2]))
        gap = ca.fmax(z_low - (point[2] + half_height), point[2] - half_height - z_high)
        row = ca.fmax(sd_points_primitives(level, primitive) - radius, gap) - margin
        jacobian = ca.SX.sym("jacobian", 3, nq)  # of the sphere centre with respect to q
        weight = ca.SX.sym("weight")
        gradient, curvature = ca.hessian(row, point)[::-1]
        self._pair = ca.Function("pair_row", [point, table], [row])
        self._pair_jacobian = ca.Function(
            "pair_jacobian", [point, table, jacobian], [row, ca.mtimes(gradient.T, jacobian)]
        )
        self._pair_curvature = ca.Function(
            "pair_curvature",
            [point, table, jacobian, weight],
            [weight * gradient, weight * ca.mtimes(ca.mtimes(jacobian.T, curvature), jacobian)],
        )
        q = ca.SX.sym("q", nq)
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
        self._line = _RowFamily("line", q, line, line_rows)
        self._drawer = _RowFamily("drawer", q, drawer, drawer_rows)
        self._centres: dict[int, tuple[ca.Function, ca.Function, ca.Function]] = {}
        self._maps: dict[tuple[int, int], tuple[ca.Function, ca.Function]] = {}
        self._lock = threading.Lock()

    def _mapped(self, function: ca.Function, count: int) -> ca.Function:
        key = (id(function), count)
        with self._lock:
            if key not in self._maps:
                self._maps[key] = (function, function.map(count))  # the function is kept so its id stays its own
            return self._maps[key][1]

    def _centre_derivatives(self, spheres: SphereSet) -> tuple[ca.Function, ca.Function]:
        """(q -> centres 3 x n and their Jacobian 3n x nq, (q, weights 3 x n) -> sum of the weighted centres'
        Hessians nq x nq) of a sphere set, generated once per set."""
        key = id(spheres.centres)
        with self._lock:
            if key not in self._centres:
                q = ca.SX.sym("q", self.model.robot.nq)
                centres = spheres.centres(q)
                weights = ca.SX.sym("weights", *centres.shape)
                self._centres[key] = (
                    spheres.centres,
                    ca.Function("centre_jacobian", [q], [centres, ca.jacobian(ca.vec(centres), q)]),
                    ca.Function("centre_curvature", [q, weights], [ca.hessian(ca.dot(weights, centres), q)[0]]),
                )
            return self._centres[key][1:]

    def program(self, phase: Phase) -> tuple[ca.MX, NlpProgram, ca.MX, dict]:
        """(X, the NLP's rows, objective, nlpsol options with its Jacobian and Hessian): velocity limits, the pairs
        of every step, the pairs of the points between steps, the line rows, the drawer rows."""
        robot = self.model.robot
        nq, T = robot.nq, phase.steps
        nx = nq * (T - 1)
        X = ca.MX.sym("q", nq, T - 1)
        x = ca.vec(X)
        Q = ca.horzcat(ca.DM(phase.q_from), X, ca.DM(phase.q_to))
        program = NlpProgram(x)
        jacobian, hessian = _Assembly(), _Assembly()
        jacobian_sources = [ca.MX(ca.DM.ones(1))]  # source 0: the constant 1 of the linear rows
        # (multipliers -> Hessian source column, where its blocks go, its size): applied once the rows are known
        curvature_terms = []

        def variable_block(step: int) -> int | None:
            return step - 1 if 1 <= step <= T - 1 else None

        # velocity limits: Q_t - Q_{t-1}, t = 1 .. T (linear)
        step_limit = np.tile(robot.velocity_limits * phase.dt, T)
        program.constrain(ca.vec(Q[:, 1:] - Q[:, :-1]), -step_limit, step_limit)
        for t in range(1, T + 1):
            for step, sign in ((t, 1.0), (t - 1, -1.0)):
                block = variable_block(step)
                if block is not None:
                    jacobian.add((t - 1) * nq + np.arange(nq), block * nq + np.arange(nq), np.zeros(nq), sign)
        row_count = nq * T

        # configurations the pairs are taken at: the steps, then the points between steps (fixed weights on Q)
        groups = [((t, 1.0),) for t in range(1, T)]
        pair_groups = list(phase.step_pairs[1:T])
        for k, s in sorted(phase.between):
            groups.append(((k, 1.0 - s), (k + 1, s)))
            pair_groups.append(phase.between[(k, s)])
        pairs = [(g, j, i) for g, group_pairs in enumerate(pair_groups) for j, i in sorted(group_pairs)]
        spheres, obstacles = phase.spheres, phase.obstacles
        if pairs:
            count = len(spheres.radii)
            mixing = np.zeros((T + 1, len(groups)))
            for g, group in enumerate(groups):
                for step, weight in group:
                    mixing[step, g] += weight
            configurations = ca.mtimes(Q, ca.DM(mixing))
            centres_and_jacobian, centre_curvature = self._centre_derivatives(spheres)
            centres, centre_jacobian = self._mapped(centres_and_jacobian, len(groups))(configurations)
            group_of = np.array([g for g, _, _ in pairs])
            sphere_of = np.array([i for _, _, i in pairs])
            tables = ca.DM(np.array([pair_table(spheres, obstacles[j], i, phase.margins[j, i]) for _, j, i in pairs]).T)
            points = centres[:, (group_of * count + sphere_of).tolist()]
            # the 3 x nq block of the sphere's centre Jacobian at its group: rows 3i.., columns g nq.. of 3n x nq G
            a, d = np.meshgrid(np.arange(3), np.arange(nq), indexing="ij")
            linear = (group_of[:, None, None] * nq + d[None]) * (3 * count) + 3 * sphere_of[:, None, None] + a[None]
            blocks = ca.reshape(ca.vec(centre_jacobian)[linear.transpose(0, 2, 1).ravel().tolist()], 3, nq * len(pairs))
            program.constrain(ca.vec(self._mapped(self._pair, len(pairs))(points, tables)), 0.0, np.inf)
            _, rows_jacobian = self._mapped(self._pair_jacobian, len(pairs))(points, tables, blocks)
            source = sum(s.numel() for s in jacobian_sources)
            jacobian_sources.append(ca.vec(rows_jacobian))  # 1 x nq per pair, column-major: pair p's d at p + P d
            for g, group in enumerate(groups):
                members = np.flatnonzero(group_of == g)
                for step, weight in group:
                    block = variable_block(step)
                    if block is None or not len(members):
                        continue
                    jacobian.add(
                        row_count + members[:, None] + 0 * np.arange(nq)[None],
                        block * nq + np.arange(nq)[None] + 0 * members[:, None],
                        source + members[:, None] * nq + np.arange(nq)[None],
                        weight,
                    )
            first = row_count

            def pair_curvature(lam, first=first, points=points, tables=tables, blocks=blocks, at=configurations):
                multipliers = lam[first : first + len(pairs)].T
                weighted, own = self._mapped(self._pair_curvature, len(pairs))(points, tables, blocks, multipliers)
                selector = _summed(
                    np.arange(len(pairs)),
                    group_of * count + sphere_of,
                    np.ones(len(pairs)),
                    len(pairs),
                    count * len(groups),
                )
                # the centres' own curvature, weighted by each pair's multiplier x its gradient
                spread = ca.mtimes(weighted, selector)
                centre_part = self._mapped(centre_curvature, len(groups))(at, spread)
                per_group = _summed(np.arange(len(pairs)), group_of, np.ones(len(pairs)), len(pairs), len(groups))
                pair_part = ca.reshape(ca.mtimes(ca.reshape(own, nq * nq, len(pairs)), per_group), nq, nq * len(groups))
                return ca.vertcat(ca.vec(centre_part), ca.vec(pair_part))

            def place_pairs(offset):
                for g, group in enumerate(groups):
                    for part in (0, nq * nq * len(groups)):
                        self._place_blocks(hessian, group, g, offset + part, variable_block, nq)

            curvature_terms.append((pair_curvature, place_pairs, 2 * nq * nq * len(groups)))
            row_count += len(pairs)

        for family, steps, tables, lower, upper in (self._line_rows(phase), self._drawer_rows(phase)):
            if not steps:
                continue
            mapped_rows, mapped_jacobian = family.mapped(self, len(steps))
            configurations = Q[:, steps]
            tables = ca.DM(np.array(tables).T)
            program.constrain(ca.vec(mapped_rows(configurations, tables)), np.array(lower), np.array(upper))
            n_rows = family.rows
            _, rows_jacobian = mapped_jacobian(configurations, tables)  # n_rows x nq per step, side by side
            source = sum(s.numel() for s in jacobian_sources)
            jacobian_sources.append(ca.vec(rows_jacobian))
            r, d = np.meshgrid(np.arange(n_rows), np.arange(nq), indexing="ij")
            for index, step in enumerate(steps):
                block = variable_block(step)
                if block is not None:
                    jacobian.add(
                        row_count + index * n_rows + r,
                        block * nq + d,
                        source + index * n_rows * nq + d * n_rows + r,
                    )
            first = row_count

            def family_curvature(
                lam, first=first, family=family, steps=steps, configurations=configurations, tables=tables
            ):
                multipliers = ca.reshape(lam[first : first + family.rows * len(steps)], family.rows, len(steps))
                return ca.vec(family.mapped_curvature(self, len(steps))(configurations, tables, multipliers))

            def place_family(offset, steps=steps):
                for index, step in enumerate(steps):
                    self._place_blocks(hessian, ((step, 1.0),), index, offset, variable_block, nq)

            curvature_terms.append((family_curvature, place_family, nq * nq * len(steps)))
            row_count += n_rows * len(steps)

        g, lbg, ubg = program.stacked()
        jac_g = ca.Function(
            "jac_g",
            [x, ca.MX.sym("p", 0)],
            [g, jacobian.matrix((row_count, nx), ca.vertcat(*jacobian_sources))],
            ["x", "p"],
            ["g", "jac_g_x"],
        )
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", row_count)
        objective_hessian = self._objective_hessian(T, phase.dt)
        upper_rows, upper_cols = np.nonzero(np.triu(objective_hessian))
        hessian.add(upper_rows, upper_cols, np.arange(len(upper_rows)), 1.0)
        hessian_sources = [lam_f * ca.DM(objective_hessian[upper_rows, upper_cols])]
        offset = len(upper_rows)
        for curvature, place, size in curvature_terms:
            hessian_sources.append(curvature(lam_g))
            place(offset)
            offset += size
        hess_lag = ca.Function(
            "hess_lag",
            [x, ca.MX.sym("p", 0), lam_f, lam_g],
            [hessian.matrix((nx, nx), ca.vertcat(*hessian_sources), upper=True)],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        )
        velocity = Q[:, 1:] - Q[:, :-1]
        acceleration = Q[:, 2:] - 2 * Q[:, 1:-1] + Q[:, :-2]
        weights = ca.DM(self._weights)
        objective = (
            ca.sum2(ca.sum1(weights * velocity**2)) / phase.dt
            + self._acceleration_weight * ca.sum2(ca.sum1(weights * acceleration**2)) / phase.dt**3
        )
        return X, program, objective, {"jac_g": jac_g, "hess_lag": hess_lag}

    @staticmethod
    def _place_blocks(hessian: _Assembly, group, index: int, offset: int, variable_block, nq: int) -> None:
        """Adds weight_a x weight_b x H (H: the nq x nq source block `index` from `offset`, column-major) to the
        Hessian blocks of every pair of the group's variable steps."""
        a, b = np.meshgrid(np.arange(nq), np.arange(nq), indexing="ij")
        source = offset + index * nq * nq + a + nq * b
        for first, weight_first in group:
            for second, weight_second in group:
                block_first, block_second = variable_block(first), variable_block(second)
                if block_first is None or block_second is None:
                    continue
                hessian.add(block_first * nq + a, block_second * nq + b, source, weight_first * weight_second)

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


class _RowFamily:
    """Rows of a configuration and a parameter column (line or drawer rows), with their Jacobian and weighted
    Hessian functions, mapped per size through PathRows."""

    def __init__(self, name: str, q: ca.SX, table: ca.SX, rows: ca.SX):
        self.rows = rows.numel()
        multipliers = ca.SX.sym("multipliers", self.rows)
        self.value = ca.Function(f"{name}_rows", [q, table], [rows])
        self.jacobian = ca.Function(f"{name}_jacobian", [q, table], [rows, ca.jacobian(rows, q)])
        self.curvature = ca.Function(
            f"{name}_curvature", [q, table, multipliers], [ca.hessian(ca.dot(multipliers, rows), q)[0]]
        )

    def mapped(self, owner: PathRows, count: int) -> tuple[ca.Function, ca.Function]:
        return owner._mapped(self.value, count), owner._mapped(self.jacobian, count)

    def mapped_curvature(self, owner: PathRows, count: int) -> ca.Function:
        return owner._mapped(self.curvature, count)


def pair_table(spheres: SphereSet, obstacle: Obstacle, sphere: int, margin: float) -> np.ndarray:
    """The numbers of one pair for the pair row: the obstacle's primitive (its outline for a planar disc), whether
    the sphere is a planar disc, the heights the disc's vertical gap is taken against, its half height, the
    sphere's radius and the pair's margin."""
    planar = bool(spheres.is_planar[sphere])
    return np.concatenate(
        [
            obstacle.planar if planar else obstacle.spatial,
            [
                float(planar),
                obstacle.z_low if planar else -_FAR,
                obstacle.z_high if planar else _FAR,
                spheres.half_heights[sphere],
                spheres.radii[sphere],
                margin,
            ],
        ]
    )
