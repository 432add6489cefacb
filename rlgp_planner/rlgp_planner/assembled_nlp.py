"""NLP rows with their Jacobian and Hessian assembled from derivative functions generated once, for levels 2 and 3.

nlpsol derives an NLP's Jacobian and Hessian symbolically when it is built. For the collision rows of a phase that
cost as much as solving it (docs/BENCHMARKS.md, "What a level-3 NLP costs"), and every phase, round and candidate
builds a new NLP. Here the rows come in families of one shape, each with derivative functions CasADi generates once
per robot (a sphere-obstacle pair, a line or drawer row family) or per sphere set (the sphere centres):

- sphere-obstacle pairs at configurations that are fixed linear combinations of the variable columns (a step, or a
  point between two steps): one mapped call of the centres and their Jacobian, the pairs picked by index, one
  mapped call of collision_model.pair_row with its gradient and curvature; the Hessian adds the centres' own
  curvature weighted by each pair's multiplier times its gradient (chain rule);
- row families of one configuration and a column of numbers (approach lines, the drawer axis), mapped likewise;
- linear rows (velocity limits), whose Jacobian entries are constants;
- a few general rows (level 2's palm pose), differentiated by CasADi, which is cheap for them.

The Jacobian and Hessian are then sparse matrices whose nonzeros are one constant sparse matrix times the column of
all these derivative values (_Assembly), handed to nlpsol as its jac_g and hess_lag. tests/test_path_program.py
checks them, for both levels, against CasADi's own differentiation of the same rows.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np

from .collision_model import CollisionModel, Obstacle, SphereSet, pair_curvature_functions, pair_row, pair_tables
from .nlp import NlpProgram


class _Assembly:
    """A sparse matrix whose nonzeros are linear in a column of source values: entry (row, col) = sum of
    coefficient x source[index] over its terms. Built numerically, then applied as one sparse product, so the
    NLP's Jacobian and Hessian are a few MX nodes however many rows it has."""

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
            for v, kind in ((self._rows, int), (self._cols, int), (self._sources, int), (self._coefficients, float))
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


class RowFamily:
    """Rows of one configuration and a column of numbers (approach line, drawer axis), with their Jacobian and
    weighted Hessian functions."""

    def __init__(self, name: str, q: ca.SX, table: ca.SX, rows: ca.SX):
        self.rows = rows.numel()
        multipliers = ca.SX.sym("multipliers", self.rows)
        self.value = ca.Function(f"{name}_rows", [q, table], [rows])
        self.jacobian = ca.Function(f"{name}_jacobian", [q, table], [rows, ca.jacobian(rows, q)])
        self.curvature = ca.Function(
            f"{name}_curvature", [q, table, multipliers], [ca.hessian(ca.dot(multipliers, rows), q)[0]]
        )


class RowFunctions:
    """The derivative functions of one collision model, generated once and shared by both levels (for_model):
    the pair functions, per sphere set the centres' Jacobian and weighted curvature, and their maps per size."""

    _by_model: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
    _models_lock = threading.Lock()

    @classmethod
    def for_model(cls, model: CollisionModel) -> RowFunctions:
        with cls._models_lock:
            if model not in cls._by_model:
                cls._by_model[model] = cls(model)
            return cls._by_model[model]

    def __init__(self, model: CollisionModel):
        self.model = model
        self.nq = model.robot.nq
        self.pair = pair_row()
        self.pair_jacobian, self.pair_curvature, self.sphere_curvature = pair_curvature_functions(self.nq)
        self._centres: dict[int, tuple[ca.Function, ca.Function, ca.Function]] = {}
        self._maps: dict[tuple[int, int], tuple[ca.Function, ca.Function]] = {}
        self._lock = threading.Lock()

    def mapped(self, function: ca.Function, count: int) -> ca.Function:
        key = (id(function), count)
        with self._lock:
            if key not in self._maps:
                self._maps[key] = (function, function.map(count))  # the function is kept so its id stays its own
            return self._maps[key][1]

    def centre_derivatives(self, spheres: SphereSet) -> tuple[ca.Function, ca.Function]:
        """(q -> centres 3 x n and their Jacobian 3n x nq, (q, weights 3 x n) -> the weighted sum of the centres'
        Hessians nq x nq) of a sphere set, generated once per set."""
        key = id(spheres.centres)
        with self._lock:
            if key not in self._centres:
                q = ca.SX.sym("q", self.nq)
                centres = spheres.centres(q)
                weights = ca.SX.sym("weights", *centres.shape)
                self._centres[key] = (
                    spheres.centres,  # kept so its id stays its own
                    ca.Function("centre_jacobian", [q], [centres, ca.jacobian(ca.vec(centres), q)]),
                    ca.Function("centre_curvature", [q, weights], [ca.hessian(ca.dot(weights, centres), q)[0]]),
                )
            return self._centres[key][1:]

    @property
    def generated_sets(self) -> int:
        """Sphere sets whose centre derivatives were generated (the tests count reuse with it)."""
        return len(self._centres)


class AssembledNlp:
    """Rows added family by family, then `finish` gives the NlpProgram, objective and nlpsol's jac_g / hess_lag.

    The variables x = vec(X) are columns of nq; `columns` (nq x C) holds them between constant columns (level 3:
    the fixed ends), and `variable_block(c)` says which variable block column c is (None for a constant one)."""

    def __init__(
        self,
        functions: RowFunctions,
        x: ca.MX,
        columns: ca.MX,
        variable_block: Callable[[int], int | None],
    ):
        self.functions, self.x, self.columns = functions, x, columns
        self.nq, self.nx = functions.nq, x.numel()
        self._variable_block = variable_block
        self.program = NlpProgram(x)
        self._jacobian, self._hessian = _Assembly(), _Assembly()
        self._jacobian_sources = [ca.MX(ca.DM.ones(1))]  # source 0: the constant 1 of linear rows
        # (multipliers -> Hessian source column, where its blocks go, its size): applied in finish
        self._curvatures: list[tuple[Callable, Callable, int]] = []
        self._general: list[tuple[int, ca.MX]] = []
        self.rows = 0

    def _jacobian_source(self, values: ca.MX) -> int:
        offset = sum(s.numel() for s in self._jacobian_sources)
        self._jacobian_sources.append(values)
        return offset

    def linear(self, expression: ca.MX, lower, upper, entries: Sequence[tuple[int, int, float]]) -> None:
        """Rows linear in the variables, with their Jacobian entries (row within these rows, column c, coefficient):
        the rows' coefficient times the identity on column c's variable block."""
        self.program.constrain(expression, lower, upper)
        nq = self.nq
        for row, column, coefficient in entries:
            block = self._variable_block(column)
            if block is not None:
                self._jacobian.add(
                    self.rows + row + np.arange(nq), block * nq + np.arange(nq), np.zeros(nq), coefficient
                )
        self.rows += expression.numel()

    def general(self, expression: ca.MX, lower, upper) -> None:
        """A few rows CasADi differentiates (cheap for small expressions of x)."""
        self.program.constrain(expression, lower, upper)
        count = expression.numel()
        if count == 0:
            return
        jacobian = ca.jacobian(expression, self.x)
        rows, cols = jacobian.sparsity().get_triplet()
        source = self._jacobian_source(ca.vec(jacobian.nz[:]))
        self._jacobian.add(self.rows + np.asarray(rows), cols, source + np.arange(len(rows)))
        self._general.append((self.rows, expression))
        self.rows += count

    def pairs(
        self,
        spheres: SphereSet,
        obstacles: Sequence[Obstacle],
        margins: np.ndarray,
        groups: Sequence[tuple[tuple[int, float], ...]],
        pair_groups: Sequence[set[tuple[int, int]]],
    ) -> None:
        """Rows >= 0 when each (obstacle, sphere) pair of pair_groups[g] keeps its margin at configuration g, the
        combination sum weight x columns[:, c] over groups[g]'s (c, weight)."""
        pairs = [(g, j, i) for g, members in enumerate(pair_groups) for j, i in sorted(members)]
        if not pairs:
            return
        functions, nq = self.functions, self.nq
        count, n_groups = len(spheres.radii), len(groups)
        mixing = np.zeros((self.columns.shape[1], n_groups))
        for g, group in enumerate(groups):
            for column, weight in group:
                mixing[column, g] += weight
        configurations = ca.mtimes(self.columns, ca.DM(mixing))
        centres_and_jacobian, centre_curvature = functions.centre_derivatives(spheres)
        centres, centre_jacobian = functions.mapped(centres_and_jacobian, n_groups)(configurations)
        group_of, obstacle_of, sphere_of = (np.array(v) for v in zip(*pairs))
        tables = ca.DM(pair_tables(spheres, obstacles, obstacle_of, sphere_of, margins[obstacle_of, sphere_of]))
        points = centres[:, (group_of * count + sphere_of).tolist()]
        a, d = np.meshgrid(np.arange(3), np.arange(nq), indexing="ij")

        def jacobian_blocks(groups_of: np.ndarray, spheres_of: np.ndarray) -> ca.MX:
            """3 x nq per (group, sphere), side by side: rows 3i.., columns g nq.. of the 3n x nq G Jacobian."""
            linear = (groups_of[:, None, None] * nq + d[None]) * (3 * count) + 3 * spheres_of[:, None, None] + a[None]
            gathered = ca.vec(centre_jacobian)[linear.transpose(0, 2, 1).ravel().tolist()]
            return ca.reshape(gathered, 3, nq * len(groups_of))

        blocks = jacobian_blocks(group_of, sphere_of)
        # the rows from the centres alone, so that evaluating them does not evaluate the Jacobian too
        plain = functions.mapped(spheres.centres, n_groups)(configurations)[:, (group_of * count + sphere_of).tolist()]
        self.program.constrain(ca.vec(functions.mapped(functions.pair, len(pairs))(plain, tables)), 0.0, np.inf)
        _, rows_jacobian = functions.mapped(functions.pair_jacobian, len(pairs))(points, tables, blocks)
        source = self._jacobian_source(ca.vec(rows_jacobian))  # pair p's derivative in joint d at p nq + d
        for g, group in enumerate(groups):
            members = np.flatnonzero(group_of == g)
            for column, weight in group:
                block = self._variable_block(column)
                if block is None or not len(members):
                    continue
                self._jacobian.add(
                    self.rows + np.repeat(members, nq),
                    block * nq + np.tile(np.arange(nq), len(members)),
                    source + (members[:, None] * nq + np.arange(nq)[None]).ravel(),
                    weight,
                )
        first = self.rows
        # pairs of one sphere at one configuration share its centre: their curvatures are summed before the
        # product with the centre's Jacobian
        spheres_used, sphere_of_pair = np.unique(group_of * count + sphere_of, return_inverse=True)
        to_sphere = _summed(np.arange(len(pairs)), sphere_of_pair, np.ones(len(pairs)), len(pairs), len(spheres_used))
        selector = _summed(
            np.arange(len(spheres_used)), spheres_used, np.ones(len(spheres_used)), len(spheres_used), count * n_groups
        )
        per_group = _summed(
            np.arange(len(spheres_used)), spheres_used // count, np.ones(len(spheres_used)), len(spheres_used), n_groups
        )
        sphere_blocks = jacobian_blocks(spheres_used // count, spheres_used % count)

        def curvature(lam: ca.MX) -> ca.MX:
            multipliers = lam[first : first + len(pairs)].T
            weighted, own = functions.mapped(functions.pair_curvature, len(pairs))(points, tables, multipliers)
            # the centres' own curvature, weighted by each pair's multiplier x its gradient
            spread = ca.mtimes(ca.mtimes(weighted, to_sphere), selector)
            centre_part = functions.mapped(centre_curvature, n_groups)(configurations, spread)
            summed = ca.reshape(ca.mtimes(own, to_sphere), 3, 3 * len(spheres_used))
            products = functions.mapped(functions.sphere_curvature, len(spheres_used))(sphere_blocks, summed)
            pair_part = ca.reshape(
                ca.mtimes(ca.reshape(products, nq * nq, len(spheres_used)), per_group), nq, nq * n_groups
            )
            return ca.vertcat(ca.vec(centre_part), ca.vec(pair_part))

        def place(offset: int) -> None:
            for g, group in enumerate(groups):
                for part in (0, nq * nq * n_groups):
                    self._place_blocks(group, g, offset + part)

        self._curvatures.append((curvature, place, 2 * nq * nq * n_groups))
        self.rows += len(pairs)

    def family(self, family: RowFamily, columns: Sequence[int], tables: np.ndarray, lower, upper) -> None:
        """family's rows at each of the columns, with tables[:, k] the numbers for columns[k]."""
        if not len(columns):
            return
        functions, nq, n_rows = self.functions, self.nq, family.rows
        configurations = self.columns[:, list(columns)]
        table_values = ca.DM(tables)
        self.program.constrain(
            ca.vec(functions.mapped(family.value, len(columns))(configurations, table_values)), lower, upper
        )
        _, rows_jacobian = functions.mapped(family.jacobian, len(columns))(configurations, table_values)
        source = self._jacobian_source(ca.vec(rows_jacobian))  # n_rows x nq per column, side by side
        r, d = np.meshgrid(np.arange(n_rows), np.arange(nq), indexing="ij")
        for index, column in enumerate(columns):
            block = self._variable_block(column)
            if block is not None:
                self._jacobian.add(
                    self.rows + index * n_rows + r, block * nq + d, source + index * n_rows * nq + d * n_rows + r
                )
        first = self.rows

        def curvature(lam: ca.MX) -> ca.MX:
            multipliers = ca.reshape(lam[first : first + n_rows * len(columns)], n_rows, len(columns))
            return ca.vec(functions.mapped(family.curvature, len(columns))(configurations, table_values, multipliers))

        def place(offset: int) -> None:
            for index, column in enumerate(columns):
                self._place_blocks(((column, 1.0),), index, offset)

        self._curvatures.append((curvature, place, nq * nq * len(columns)))
        self.rows += n_rows * len(columns)

    def _place_blocks(self, group, index: int, offset: int) -> None:
        """Adds weight_a x weight_b x H (H: the nq x nq source block `index` from `offset`, column-major) to the
        Hessian blocks of every pair of the group's variable columns."""
        nq = self.nq
        a, b = np.meshgrid(np.arange(nq), np.arange(nq), indexing="ij")
        source = offset + index * nq * nq + a + nq * b
        for first, weight_first in group:
            for second, weight_second in group:
                block_first, block_second = self._variable_block(first), self._variable_block(second)
                if block_first is not None and block_second is not None:
                    self._hessian.add(block_first * nq + a, block_second * nq + b, source, weight_first * weight_second)

    def finish(self, objective: ca.MX, objective_hessian: np.ndarray) -> tuple[NlpProgram[ca.MX], ca.MX, dict]:
        """(the program, the objective, nlpsol options jac_g and hess_lag); objective_hessian: the objective's
        constant Hessian in x (the objectives of both levels are quadratic)."""
        g, _, _ = self.program.stacked()
        jac_g = ca.Function(
            "jac_g",
            [self.x, ca.MX.sym("p", 0)],
            [g, self._jacobian.matrix((self.rows, self.nx), ca.vertcat(*self._jacobian_sources))],
            ["x", "p"],
            ["g", "jac_g_x"],
        )
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", self.rows)
        upper_rows, upper_cols = np.nonzero(np.triu(objective_hessian))
        self._hessian.add(upper_rows, upper_cols, np.arange(len(upper_rows)))
        sources = [lam_f * ca.DM(objective_hessian[upper_rows, upper_cols])]
        offset = len(upper_rows)
        for curvature, place, size in self._curvatures:
            sources.append(curvature(lam_g))
            place(offset)
            offset += size
        for first, expression in self._general:
            multipliers = lam_g[first : first + expression.numel()]
            hessian = ca.hessian(ca.dot(multipliers, expression), self.x)[0]
            rows, cols = hessian.sparsity().get_triplet()
            self._hessian.add(rows, cols, offset + np.arange(len(rows)))
            sources.append(ca.vec(hessian.nz[:]))
            offset += len(rows)
        hess_lag = ca.Function(
            "hess_lag",
            [self.x, ca.MX.sym("p", 0), lam_f, lam_g],
            [self._hessian.matrix((self.nx, self.nx), ca.vertcat(*sources), upper=True)],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        )
        return self.program, objective, {"jac_g": jac_g, "hess_lag": hess_lag}
