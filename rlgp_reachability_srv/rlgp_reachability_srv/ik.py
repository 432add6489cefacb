"""Whole-body position IK for node validation (paper Eq. 2).

    min_q  M * max(0, g_prec(x0)) + |f_kin(q) - x0|^2    s.t.  g_prec(x0) <= 0,  joint limits,  collision-free

The precondition g_prec (target inside an obstacle) rejects a point before any optimisation. The solver is a
projected Levenberg-Marquardt iteration on pinocchio's FK and Jacobian, restarted from several base placements
around the target; a restart whose converged configuration collides (exact coal check) is discarded. Any returned
configuration has |f_kin(q) - x0| below the tolerance, within limits and collision-free, so it attains the minimum
of Eq. 2 up to that tolerance: the same problem IPOPT would solve, found faster (see the reachability benchmark).

The node cost c adds a small posture term (distance of the arm from its home posture) so that Eq. 3's w_c term
prefers comfortable configurations over stretched ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from rlgp_core.errors import ConfigError
from rlgp_core.robot_model import CollisionChecker, RobotModel


@dataclass(frozen=True)
class IkParams:
    position_tolerance: float = 2e-3  # metres
    max_iterations: int = 40
    damping: float = 1e-4
    restarts: int = 8  # base placements tried around the target
    posture_weight: float = 0.05  # weight of |q_arm - q_home|^2 in the node cost
    step_limit: float = 0.4  # largest joint step per iteration (rad or m)
    base_weight: float = 10.0  # motion of base joints costs this much more than arm motion

    def validate(self) -> None:
        for name in ("position_tolerance", "damping", "step_limit", "base_weight"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"IK parameter '{name}' must be > 0, got {getattr(self, name)}")
        for name in ("max_iterations", "restarts"):
            if not getattr(self, name) >= 1:
                raise ConfigError(f"IK parameter '{name}' must be >= 1, got {getattr(self, name)}")
        if self.posture_weight < 0:
            raise ConfigError(f"IK parameter 'posture_weight' must be >= 0, got {self.posture_weight}")


@dataclass(frozen=True)
class IkResult:
    q: np.ndarray | None
    cost: float
    x: np.ndarray | None
    reason: str  # "" on success, else why the point was rejected

    @property
    def ok(self) -> bool:
        return self.q is not None


class WholeBodyIk:
    def __init__(
        self,
        robot: RobotModel,
        checker: CollisionChecker,
        point_in_obstacle: Callable[[np.ndarray], str | None],
        params: IkParams = IkParams(),
    ):
        params.validate()
        self.robot, self.checker, self.params = robot, checker, params
        self.point_in_obstacle = point_in_obstacle
        self._arm = slice(3, robot.nq)
        # EE offset in the base frame at the reaching posture: where to put the base so the hand lands near the target
        self._seed_postures = [(posture, robot.ee_position(posture)) for posture in robot.ik_seeds]
        # base joints cost more to move than the arm: the arm reaches, the base adjusts
        self._inverse_weights = np.ones(robot.nq)
        self._inverse_weights[:3] = 1.0 / params.base_weight
        self._finite_lower = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
        self._finite_upper = np.where(np.isfinite(robot.upper), robot.upper, np.pi)

    def node_cost(self, q: np.ndarray, x0: np.ndarray) -> float:
        residual = self.robot.ee_position(q) - x0
        posture = q[self._arm] - self.robot.home[self._arm]
        return float(residual @ residual + self.params.posture_weight * posture @ posture)

    def seeds(self, x0: np.ndarray, rng: np.random.Generator, q_hint: np.ndarray | None) -> list[np.ndarray]:
        """Base placements around x0 with the arm in its reaching posture (the hint first)."""
        count = self.params.restarts
        first = (
            math.atan2(x0[1] - q_hint[1], x0[0] - q_hint[0]) if q_hint is not None else rng.uniform(-math.pi, math.pi)
        )
        seeds = [self.robot.clip(np.asarray(q_hint, float).copy())] if q_hint is not None else []
        for k in range(count):
            posture, reach = self._seed_postures[k % len(self._seed_postures)]
            reach_xy = reach[:2]
            heading = first + 2 * math.pi * k / count + rng.normal(0.0, 0.1)
            # yaw such that base + R(yaw) @ reach_xy lies on the ray from the target back along the heading
            yaw = heading - math.atan2(reach_xy[1], reach_xy[0])
            c, s = math.cos(yaw), math.sin(yaw)
            offset = np.array([c * reach_xy[0] - s * reach_xy[1], s * reach_xy[0] + c * reach_xy[1]])
            direction = offset / max(float(np.linalg.norm(offset)), 1e-9)
            for pull_back in (0.0, 0.15, 0.3, 0.45):
                # the base footprint (arm folded) must be free, else the solution would drag the base into furniture
                base = np.array([*(x0[:2] - offset - pull_back * direction), yaw])
                if self.base_free(base):
                    q = posture.copy()
                    q[:3] = base
                    q[self._arm] += rng.normal(0.0, 0.03, self.robot.nq - 3)
                    seeds.append(self.robot.clip(q))
                    break
        return seeds

    def base_free(self, q: np.ndarray) -> bool:
        """The base at q's placement, arm folded, is collision-free (how seeds() places the base)."""
        folded = self.robot.home.copy()
        folded[:3] = q[:3]
        return not self.checker.in_collision(folded)

    def descend(self, q: np.ndarray, x0: np.ndarray, keep_base_free: bool = False) -> tuple[np.ndarray, float]:
        """Projected damped least squares on |f_kin(q) - x0|^2; returns (q, |error|).

        A nullspace term holds the arm near the seed's posture, so a restart keeps the character (palm down, palm
        forward) it was seeded with instead of drifting into the base or the furniture. `keep_base_free`: a step
        that would put the base into furniture (base_free) moves the base half or a quarter as far, else not at
        all while the arm takes the step alone: position IK pulls the base under a table when the target is a
        stretch from its edge, where a base stopped at the edge and an outstretched arm reach it (sorting, 6
        objects: a box 0.35 m from the edge was out of level 2's reach from every start).
        """
        preferred = q[self._arm].copy()
        params, robot = self.params, self.robot
        error = math.inf
        for _ in range(params.max_iterations):
            x, jacobian = robot.ee_position_and_jacobian(q)
            residual = x0 - x
            error = float(np.linalg.norm(residual))
            if error < params.position_tolerance * 0.25:
                break
            # a joint at a limit that the step (task or posture part) would push further out is left out of this
            # iteration, since clipping would lose its share of the step: else a redundant joint doing most of the
            # work (a lift at its stop) stalls the descent, or undoes the compensation of the posture term
            step = self._limited_step(q, jacobian, residual, self._inverse_weights.copy(), preferred)
            if keep_base_free:
                step = self._step_keeping_base_free(q, jacobian, residual, step, preferred)
            q = robot.clip(q + step)
        else:
            error = float(np.linalg.norm(x0 - robot.ee_position(q)))
        return q, error

    def _limited_step(
        self, q: np.ndarray, jacobian: np.ndarray, residual: np.ndarray, weights: np.ndarray, preferred: np.ndarray
    ) -> np.ndarray:
        """_step within the joint limits and step_limit."""
        robot = self.robot
        for _ in range(3):
            step = self._step(q, jacobian, residual, weights, preferred)
            blocked = (
                ((q <= robot.lower + 1e-9) & (step < 0))  # continuous joints: never
                | ((q >= robot.upper - 1e-9) & (step > 0))
            )
            if not blocked.any():
                break
            weights[blocked] = 0.0
        largest = np.max(np.abs(step))
        if largest > self.params.step_limit:
            step *= self.params.step_limit / largest
        return step

    def _step_keeping_base_free(
        self, q: np.ndarray, jacobian: np.ndarray, residual: np.ndarray, step: np.ndarray, preferred: np.ndarray
    ) -> np.ndarray:
        for scale in (1.0, 0.5, 0.25):
            shortened = step.copy()
            shortened[:3] *= scale
            if self.base_free(self.robot.clip(q + shortened)):
                return shortened
        weights = self._inverse_weights.copy()
        weights[:3] = 0.0
        return self._limited_step(q, jacobian, residual, weights, preferred)

    def _step(
        self, q: np.ndarray, jacobian: np.ndarray, residual: np.ndarray, weights: np.ndarray, preferred: np.ndarray
    ) -> np.ndarray:
        """Damped least-squares step for the residual (joint motion weighted by `weights`; a joint of weight 0 stays)
        plus a pull towards the preferred arm posture in the task's nullspace."""
        weighted_jt = weights[:, None] * jacobian.T
        jjt = jacobian @ weighted_jt + self.params.damping * np.eye(3)
        step = weighted_jt @ np.linalg.solve(jjt, residual)
        nullspace = np.eye(self.robot.nq) - weighted_jt @ np.linalg.solve(jjt, jacobian)
        posture = np.zeros(self.robot.nq)
        posture[self._arm] = preferred - q[self._arm]
        posture[weights == 0.0] = 0.0
        return step + 0.5 * nullspace @ posture

    def solve(self, x0: np.ndarray, rng: np.random.Generator, q_hint: np.ndarray | None = None) -> IkResult:
        return self.solve_placements(x0, rng, q_hint, count=1)[0]

    def solve_placements(
        self,
        x0: np.ndarray,
        rng: np.random.Generator,
        q_hint: np.ndarray | None = None,
        count: int = 1,
        min_separation: float = 0.0,
    ) -> list[IkResult]:
        """Up to `count` valid solutions whose bases lie at least `min_separation` (m) apart, the hint's first; a
        single failed IkResult saying why when there is none. One point reached from several sides lets a path
        query choose the side its path is shortest from."""
        x0 = np.asarray(x0, float)
        if x0.shape != (3,) or not np.all(np.isfinite(x0)):
            return [IkResult(None, math.inf, None, f"target {x0.tolist()} is not a finite 3-D point")]
        obstacle = self.point_in_obstacle(x0)
        if obstacle is not None:  # g_prec(x0) > 0: Eq. 2's precondition, no optimisation
            return [
                IkResult(None, math.inf, None, f"target {np.round(x0, 3).tolist()} is inside obstacle '{obstacle}'")
            ]
        found: list[IkResult] = []
        found_q: list[np.ndarray] = []  # the q of each result in found
        colliding = converged_any = False
        for seed in self.seeds(x0, rng, q_hint):
            q, error = self.descend(seed, x0)
            if error > self.params.position_tolerance:
                continue
            converged_any = True
            if any(np.linalg.norm(q[:2] - other[:2]) < min_separation for other in found_q):
                continue
            if self.checker.in_collision(q):
                colliding = True
                continue
            q[self.robot.continuous] = (q[self.robot.continuous] + np.pi) % (2 * np.pi) - np.pi
            found.append(IkResult(q, self.node_cost(q, x0), self.robot.ee_position(q), ""))
            found_q.append(q)
            if len(found) == count:
                break
        if found:
            return found
        if colliding:
            reason = f"target {np.round(x0, 3).tolist()}: every IK solution collides"
        elif not converged_any:
            reason = f"target {np.round(x0, 3).tolist()} is out of reach (IK did not converge)"
        else:
            reason = f"target {np.round(x0, 3).tolist()}: no valid IK solution"
        return [IkResult(None, math.inf, None, reason)]
