"""The floor seen from above, for the base: whether it can drive straight from one configuration to another past the
furniture (the arm aside), and a way around the furniture when it cannot (A* on a grid, _grid_path).

Level 3 (path_optimisation) asks it before each phase's NLP and guides the NLP along the way it finds. It is built
from collision_model's planar discs (base, column, shoulder, torso, head) and the obstacles' outlines.
"""

from __future__ import annotations

import heapq
import math
from typing import Sequence

import numpy as np

from rlgp_core.world import World

from .collision_model import E_Z, CollisionModel, footprint, half_extent


class FloorMap:
    """The obstacles' outlines seen from above against the robot's planar discs (base, column, shoulder, torso,
    head at the home posture's heights): a quick test of whether the base can drive straight from one configuration
    to another, the arm aside (the path NLP moves it), and a grid search for a way around furniture when it
    cannot; both keep the discs `margin` (m) off the outlines."""

    def __init__(self, model: CollisionModel, world: World, exclude: Sequence[str] = (), margin: float = 0.0):
        robot = model.robot
        self.robot, self.world, self.margin = robot, world, margin
        q = robot.home.copy()
        q[:3] = 0.0
        planar = model.is_planar
        centres = np.asarray(model.sphere_set(robot.config.gripper_open, None).centres(q))[:, planar]
        self._centres_B = centres[:2].T
        self._radii = model.radii[planar]
        z_low, z_high = centres[2] - model.half_heights[planar], centres[2] + model.half_heights[planar]
        self._outlines, self._bodies = [], []
        for item in world.collision_geometries(exclude=exclude):
            X_WF, half_xy, radius = footprint(item.geometry, np.asarray(item.X_WG, float))
            vertical = half_extent(item.geometry, item.X_WG[:3, :3], E_Z)
            overlap = (z_low < item.X_WG[2, 3] + vertical) & (z_high > item.X_WG[2, 3] - vertical)
            if overlap.any():
                self._outlines.append((X_WF[:2, :2], X_WF[:2, 3], half_xy, radius, overlap))
                self._bodies.append(item.body)

    def free(self, q_a: np.ndarray, q_b: np.ndarray, step: float = 0.05, turn: float = 0.1) -> bool:
        """True when every planar disc stays off every outline it shares heights with while the base moves on the
        straight line from q_a to q_b (checked every `step` m and `turn` rad)."""
        dx, dy = q_b[0] - q_a[0], q_b[1] - q_a[1]
        dyaw = math.remainder(q_b[2] - q_a[2], 2 * math.pi)
        count = max(1, math.ceil(math.hypot(dx, dy) / step), math.ceil(abs(dyaw) / turn))
        s = np.linspace(0.0, 1.0, count + 1)
        yaw = q_a[2] + s * dyaw
        cos, sin = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        x = q_a[0] + s[:, None] * dx + cos * self._centres_B[:, 0] - sin * self._centres_B[:, 1]
        y = q_a[1] + s[:, None] * dy + sin * self._centres_B[:, 0] + cos * self._centres_B[:, 1]
        for R_WF, centre, half_xy, radius, overlap in self._outlines:
            px, py = x[:, overlap] - centre[0], y[:, overlap] - centre[1]
            if radius is not None:
                distance = np.hypot(px, py) - radius
            else:
                u, v = (
                    np.abs(R_WF[0, 0] * px + R_WF[1, 0] * py) - half_xy[0],
                    np.abs(R_WF[0, 1] * px + R_WF[1, 1] * py) - half_xy[1],
                )
                distance = np.hypot(np.maximum(u, 0.0), np.maximum(v, 0.0)) + np.minimum(np.maximum(u, v), 0.0)
            if np.any(distance < self._radii[overlap] + self.margin):
                return False
        return True

    def _outline_distances(self, points: np.ndarray) -> np.ndarray:
        """Distance in the plane from each point (n x 2) to each outline any planar disc shares heights with."""
        columns = [np.full(len(points), np.inf)]
        for R_WF, centre, half_xy, radius, _ in self._outlines:
            offset = points - centre
            if radius is not None:
                distance = np.linalg.norm(offset, axis=1) - radius
            else:
                local = np.abs(offset @ R_WF) - half_xy
                distance = np.linalg.norm(np.maximum(local, 0.0), axis=1) + np.minimum(local.max(axis=1), 0.0)
            columns.append(distance)
        return np.column_stack(columns)[:, 1:]

    @property
    def _reach(self) -> float:
        """The base's outline radius: the farthest any planar disc reaches from the base axis."""
        return float(np.max(np.linalg.norm(self._centres_B, axis=1) + self._radii))

    def _grid_route(
        self, q_from: np.ndarray, q_to: np.ndarray, cell: float, exit_radius: float, margin: float
    ) -> np.ndarray | None:
        """Cell centres (n x 2) of a shortest 8-connected grid path whose cells keep the outline radius plus
        `margin` off every outline, except within exit_radius of either end; None when there is none."""
        lo, hi = self.world.workspace_lo[:2], self.world.workspace_hi[:2]
        shape = np.maximum(np.ceil((hi - lo) / cell).astype(int), 1)
        u, v = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
        centres = lo + (np.column_stack([u.ravel(), v.ravel()]) + 0.5) * cell
        start, goal = (np.clip(((np.asarray(q[:2]) - lo) / cell).astype(int), 0, shape - 1) for q in (q_from, q_to))
        near_end = np.minimum(np.linalg.norm(centres - q_from[:2], axis=1), np.linalg.norm(centres - q_to[:2], axis=1))
        nearest = self._outline_distances(centres).min(axis=1, initial=np.inf)
        free = ((nearest >= self._reach + margin) | (near_end <= exit_radius)).reshape(shape)
        cells = _grid_path(free, tuple(start), tuple(goal))
        return None if cells is None else lo + (np.array(cells, float) + 0.5) * cell

    def narrow_passage(
        self, q_from: np.ndarray, q_to: np.ndarray, cell: float = 0.05, exit_radius: float = 0.2
    ) -> list[str]:
        """When no grid route keeps the margin: the bodies the shortest route without the margin passes nearer than
        the margin (plus a cell) to, away from the ends: what the passage is between; empty when the base cannot
        get through even touching."""
        points = self._grid_route(q_from, q_to, cell, exit_radius, 0.0)
        if points is None:
            return []
        away = (
            np.minimum(np.linalg.norm(points - q_from[:2], axis=1), np.linalg.norm(points - q_to[:2], axis=1))
            > exit_radius
        )
        # a cell's width of slack: the grid route may run a cell off the passage's middle
        tight = self._outline_distances(points[away]) < self._reach + self.margin + cell
        return sorted({self._bodies[j] for j in np.flatnonzero(tight.any(axis=0))})

    def route(
        self,
        q_from: np.ndarray,
        q_to: np.ndarray,
        cell: float = 0.05,
        exit_radius: float = 0.2,
        posture: np.ndarray | None = None,
    ) -> list[np.ndarray] | None:
        """Configurations (the arm in `posture`, default the home posture; yaw blended from q_from's to q_to's)
        along a shortest 8-connected grid path between the two base positions that keeps the base's outline radius
        plus the margin off every outline, except within exit_radius of either end (keyframes stand close to
        furniture); simplified to the rows the base cannot drive straight between. None when the grid has no such
        path."""
        points = self._grid_route(q_from, q_to, cell, exit_radius, self.margin)
        if points is None:
            return None
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
        turn = self.robot.difference(q_from, q_to)[2]
        rows = []
        for point, length in zip(points[1:-1], arc[1:-1]):
            q = self.robot.home.copy() if posture is None else np.asarray(posture, float).copy()
            q[:2] = point
            q[2] = q_from[2] + turn * length / max(arc[-1], 1e-9)
            rows.append(q)
        return self.shortcut(q_from, rows, q_to)

    def shortcut(self, q_from: np.ndarray, via: Sequence[np.ndarray], q_to: np.ndarray) -> list[np.ndarray]:
        """The rows of `via` that remain when, from each row (starting at q_from), the base drives straight to the
        farthest later row (or q_to) it can reach without touching furniture."""
        path = [q_from] + list(via) + [q_to]
        kept, current = [], 0
        while current < len(path) - 1:
            reach = next(
                (j for j in range(len(path) - 1, current, -1) if self.free(path[current], path[j])), current + 1
            )
            if reach < len(path) - 1:
                kept.append(path[reach])
            current = reach
        return kept


def _grid_path(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]] | None:
    """A* over the free cells of a 2-D grid (8-connected, Euclidean costs), start and goal included."""
    if not (free[start] and free[goal]):
        return None
    steps = [(di, dj, math.hypot(di, dj)) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
    best = {start: 0.0}
    parent: dict[tuple[int, int], tuple[int, int]] = {}
    queue = [(math.dist(start, goal), start)]
    while queue:
        _, node = heapq.heappop(queue)
        if node == goal:
            cells = [node]
            while cells[-1] in parent:
                cells.append(parent[cells[-1]])
            return cells[::-1]
        for di, dj, length in steps:
            other = (node[0] + di, node[1] + dj)
            if not (0 <= other[0] < free.shape[0] and 0 <= other[1] < free.shape[1]) or not free[other]:
                continue
            cost = best[node] + length
            if cost < best.get(other, math.inf):
                best[other] = cost
                parent[other] = node
                heapq.heappush(queue, (cost + math.dist(other, goal), other))
    return None
