"""The CasADi/IPOPT program both optimisation levels solve: NlpProgram collects constraint rows with their bounds,
builds the IPOPT solver once and returns an NlpSolution (x, success, status, time, constraint violation, cost,
iterations).

Kept apart from the switch (switch_optimiser) and path (path_optimisation) problems so both call IPOPT one way.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

import casadi as ca
import numpy as np

from rlgp_core.errors import Cancelled

StopCondition = Callable[[], bool]
# The program's symbol kind: its rows are of the kind of x, and casadi's stubs type each operation per kind
Symbolic = TypeVar("Symbolic", ca.SX, ca.MX)
USER_STOP = "User_Requested_Stop"  # IPOPT's status when its intermediate callback asks it to stop


@dataclass
class NlpSolution:
    x: np.ndarray
    success: bool
    status: str
    seconds: float
    violation: float
    cost: float
    iterations: int


class _StopCallback(ca.Callback):
    """IPOPT's intermediate callback (CasADi's iteration_callback, called once per iteration with the iterate):
    answering 1 makes IPOPT return at once with User_Requested_Stop, so a cancel does not wait for the solve."""

    def __init__(self, nx: int, ng: int, should_stop: StopCondition):
        ca.Callback.__init__(self)
        self._sizes = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "f": 1}
        self.should_stop = should_stop
        self.construct("stop_check", {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, index: int) -> str:
        return ca.nlpsol_out(index)

    def get_name_out(self, index: int) -> str:
        return "stop"

    def get_sparsity_in(self, index: int) -> ca.Sparsity:
        size = self._sizes.get(ca.nlpsol_out(index), 0)
        return ca.Sparsity.dense(size) if size else ca.Sparsity(0, 0)

    def eval(self, arguments):
        return [1 if self.should_stop() else 0]


class NlpProgram(Generic[Symbolic]):
    """min f(x) s.t. lower <= g(x) <= upper, bounds on x: rows are collected, then built once and solved."""

    def __init__(self, x: Symbolic):
        self.x: Symbolic = x
        self._symbol: type[Symbolic] = type(x)
        self._rows: list[Symbolic] = []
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

    def stacked(self) -> tuple[Symbolic, np.ndarray, np.ndarray]:
        """(g, lower, upper) of all rows so far."""
        g = ca.vertcat(*self._rows) if self._rows else self._symbol(0, 1)
        lbg = np.concatenate(self._lower) if self._lower else np.zeros(0)
        ubg = np.concatenate(self._upper) if self._upper else np.zeros(0)
        return g, lbg, ubg

    def solve(
        self,
        objective,
        x0: np.ndarray,
        lbx: np.ndarray,
        ubx: np.ndarray,
        *,
        max_cpu_time: float,
        hessian: str,
        tolerance: float,
        max_iter: int = 500,
        warm: bool = False,
        should_stop: StopCondition | None = None,
        derivatives: dict | None = None,
    ) -> NlpSolution:
        """`warm`: x0 is nearly the answer (a feasible-looking path): start IPOPT's barrier small and x0 close to
        the bounds it sits at, which saves about a third of the iterations. `should_stop` is asked before the solve
        and at every IPOPT iteration; once it is true the solve raises Cancelled. `derivatives`: nlpsol's jac_g
        and hess_lag Functions, when the caller assembles them (assembled_nlp) instead of CasADi deriving them."""
        if should_stop is not None and should_stop():
            raise Cancelled("optimisation stopped before IPOPT started")
        g, lbg, ubg = self.stacked()
        ipopt = {
            "print_level": 0,
            "sb": "yes",
            "max_cpu_time": max_cpu_time,
            "max_iter": max_iter,
            "hessian_approximation": hessian,
            "tol": 1e-6,
            "constr_viol_tol": tolerance / 10,
        }
        if warm:
            ipopt.update(
                mu_init=1e-4, warm_start_init_point="yes", warm_start_bound_push=1e-6, warm_start_mult_bound_push=1e-6
            )
        options = {"print_time": False, "ipopt": ipopt, **(derivatives or {})}
        if should_stop is not None:
            # `options` holds the callback for as long as the solver lives: CasADi keeps no Python reference
            options["iteration_callback"] = _StopCallback(self.x.numel(), g.numel(), should_stop)
        solver = ca.nlpsol("nlp", "ipopt", {"x": self.x, "f": objective, "g": g}, options)
        start = time.perf_counter()
        result = solver(x0=np.clip(x0, lbx, ubx), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        seconds = time.perf_counter() - start
        x = np.asarray(result["x"]).ravel()
        values = np.asarray(result["g"]).ravel()
        violation = float(
            max(
                np.max(lbg - values, initial=0.0),
                np.max(values - ubg, initial=0.0),
                np.max(lbx - x, initial=0.0),
                np.max(x - ubx, initial=0.0),
            )
        )
        stats = solver.stats()
        status = str(stats["return_status"])
        if status == USER_STOP:
            raise Cancelled(f"IPOPT stopped after {int(stats['iter_count'])} iterations ({seconds:.2f} s)")
        success = status in ("Solve_Succeeded", "Solved_To_Acceptable_Level") and violation <= tolerance
        return NlpSolution(x, success, status, seconds, violation, float(result["f"]), int(stats["iter_count"]))
