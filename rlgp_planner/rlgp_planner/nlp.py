"""The CasADi/IPOPT program both optimisation levels solve: NlpProgram collects constraint rows with their bounds,
builds the IPOPT solver once and returns an NlpSolution (x, success, status, time, constraint violation, cost,
iterations).

Kept apart from the switch (switch_optimiser) and path (path_optimisation) problems so both call IPOPT one way.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass
class NlpSolution:
    x: np.ndarray
    success: bool
    status: str
    seconds: float
    violation: float
    cost: float
    iterations: int


class NlpProgram:
    """min f(x) s.t. lower <= g(x) <= upper, bounds on x: rows are collected, then built once and solved."""

    def __init__(self, x: ca.SX | ca.MX):
        self.x = x
        self._symbol = type(x)
        self._rows: list[ca.SX | ca.MX] = []
        self._lower: list[np.ndarray] = []
        self._upper: list[np.ndarray] = []

    def constrain(self, expression, lower, upper) -> None:
        expression = ca.vec(self._symbol(expression))
        count = expression.numel()
        if count == 0:
            return
        self._rows.append(expression)
        self._lower.append(np.broadcast_to(np.asarray(lower, float), (count,)).copy())
        self._upper.append(np.broadcast_to(np.asarray(upper, float), (count,)).copy())

    @property
    def num_constraints(self) -> int:
        return int(sum(len(lower) for lower in self._lower))

    def stacked(self) -> tuple[ca.SX | ca.MX, np.ndarray, np.ndarray]:
        """(g, lower, upper) of all rows so far."""
        g = ca.vertcat(*self._rows) if self._rows else self._symbol(0, 1)
        lbg = np.concatenate(self._lower) if self._lower else np.zeros(0)
        ubg = np.concatenate(self._upper) if self._upper else np.zeros(0)
        return g, lbg, ubg

    def solve(self, objective, x0: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, *, max_cpu_time: float,
              hessian: str, tolerance: float, max_iter: int = 500, warm: bool = False) -> NlpSolution:
        """`warm`: x0 is nearly the answer (a feasible-looking path): start IPOPT's barrier small and x0 close to
        the bounds it sits at, which saves about a third of the iterations."""
        g, lbg, ubg = self.stacked()
        ipopt = {"print_level": 0, "sb": "yes", "max_cpu_time": max_cpu_time, "max_iter": max_iter,
                 "hessian_approximation": hessian, "tol": 1e-6, "constr_viol_tol": tolerance / 10}
        if warm:
            ipopt.update(mu_init=1e-4, warm_start_init_point="yes", warm_start_bound_push=1e-6,
                         warm_start_mult_bound_push=1e-6)
        options = {"print_time": False, "ipopt": ipopt}
        solver = ca.nlpsol("nlp", "ipopt", {"x": self.x, "f": objective, "g": g}, options)
        start = time.perf_counter()
        result = solver(x0=np.clip(x0, lbx, ubx), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        seconds = time.perf_counter() - start
        x = np.asarray(result["x"]).ravel()
        values = np.asarray(result["g"]).ravel()
        violation = float(max(np.max(lbg - values, initial=0.0), np.max(values - ubg, initial=0.0),
                              np.max(lbx - x, initial=0.0), np.max(x - ubx, initial=0.0)))
        stats = solver.stats()
        status = str(stats["return_status"])
        success = status in ("Solve_Succeeded", "Solved_To_Acceptable_Level") and violation <= tolerance
        return NlpSolution(x, success, status, seconds, violation, float(result["f"]), int(stats["iter_count"]))
