"""The reachability graph's geometry callables for a real robot in a real world (pinocchio + coal).

The graph reasons about the static environment: movable objects are left out, because a query point is often
the position of an object the hand is about to grasp, and the object moves with the plan anyway (the planner's
switch and path optimisation handle it).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from rlgp_core.errors import QueryError
from rlgp_core.robot_model import RobotModel
from rlgp_core.world import World

from .ik import IkParams, IkResult, WholeBodyIk
from .reachability_graph import IkSolution


class RobotGraphGeometry:
    """Implements reachability_graph.GraphGeometry for a RobotModel in a World."""

    def __init__(
        self,
        robot: RobotModel,
        world: World,
        ik_params: IkParams = IkParams(),
        padding: float = 0.0,
        before_sample: Callable[[], None] | None = None,
    ):
        """before_sample runs before each of the build's samples: it may raise to end a build (deadline, shutdown)."""
        self.robot, self.world = robot, world
        self._before_sample = before_sample
        self.checker = robot.collision_checker(world.collision_geometries(include_objects=False), padding=padding)
        self.ik = WholeBodyIk(robot, self.checker, self._static_obstacle_at, ik_params)
        if not world.regions:
            raise QueryError(f"world '{world.name}' defines no sampling regions for the reachability graph")
        self._region_lo = np.array([r.lo for r in world.regions], float)
        self._region_hi = np.array([r.hi for r in world.regions], float)
        volumes = np.prod(self._region_hi - self._region_lo, axis=1)
        self._region_weights = volumes / volumes.sum()

    def _static_obstacle_at(self, x: np.ndarray) -> str | None:
        return self.world.point_in_obstacle(x, include_objects=False)

    def sample_point(self, rng: np.random.Generator) -> np.ndarray:
        """Uniform over the union of the world's sampling regions (a region drawn by volume, then a point in it)."""
        if self._before_sample is not None:
            self._before_sample()
        k = rng.choice(len(self._region_weights), p=self._region_weights)
        return rng.uniform(self._region_lo[k], self._region_hi[k])

    def solve_ik(self, x: np.ndarray, rng: np.random.Generator, q_hint: np.ndarray | None = None) -> IkSolution | None:
        return _solution(self.ik.solve(x, rng, q_hint))

    def solve_ik_placements(
        self,
        x: np.ndarray,
        rng: np.random.Generator,
        count: int,
        min_separation: float,
        q_hint: np.ndarray | None = None,
    ) -> list[IkSolution]:
        solutions = (_solution(result) for result in self.ik.solve_placements(x, rng, q_hint, count, min_separation))
        return [solution for solution in solutions if solution is not None]

    def explain_ik_failure(self, x: np.ndarray, rng: np.random.Generator) -> str:
        return self.ik.solve(x, rng).reason

    def edge_free(self, q1: np.ndarray, q2: np.ndarray, steps: int) -> bool:
        return self.checker.path_free(q1, q2, steps)

    def config_distance(self, q1: np.ndarray, q2: np.ndarray) -> float:
        return self.robot.distance(q1, q2)

    def interpolate(self, q1: np.ndarray, q2: np.ndarray, steps: int) -> np.ndarray:
        return self.robot.interpolate(q1, q2, steps)

    def check_query_point(self, x: np.ndarray) -> None:
        x = np.asarray(x, float)
        if x.shape != (3,) or not np.all(np.isfinite(x)):
            raise QueryError(f"point {np.asarray(x).tolist()} is not a finite 3-D point")
        if not self.world.in_workspace(x):
            raise QueryError(
                f"point {np.round(x, 3).tolist()} is outside the workspace "
                f"{self.world.workspace_lo.tolist()} .. {self.world.workspace_hi.tolist()} of world "
                f"'{self.world.name}'"
            )
        obstacle = self._static_obstacle_at(x)
        if obstacle is not None:
            raise QueryError(f"point {np.round(x, 3).tolist()} is inside obstacle '{obstacle}'")


def _solution(result: IkResult) -> IkSolution | None:
    """The graph's IkSolution of an IK result; None for a failed one (no q)."""
    if result.q is None:
        return None
    if result.x is None:  # WholeBodyIk sets x with every q
        raise ValueError("IK result with a configuration but no end-effector position")
    return IkSolution(q=result.q, cost=result.cost, x=result.x)
