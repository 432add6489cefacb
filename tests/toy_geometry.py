"""Toy geometry for the reachability-graph tests: a 3-D point "robot" with a fake wrapping yaw.

q = [x, y, z, yaw] with yaw = atan2(y, x): the end effector is the point itself, and the yaw
jumps across +-pi on the negative x axis, so C-space distances and interpolation must wrap it.
IK succeeds iff x lies in a sampling region and outside every obstacle; its cost is a smooth
function of x. Obstacles are closed axis-aligned boxes and can be added at run time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rlgp_core.errors import QueryError
from rlgp_reachability_srv.reachability_graph import IkSolution

COST_CENTER = np.array([0.0, 0.0, 0.8])


@dataclass(frozen=True)
class Box:
    lo: np.ndarray
    hi: np.ndarray

    @staticmethod
    def of(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> Box:
        return Box(np.array(lo, dtype=float), np.array(hi, dtype=float))

    def contains(self, p: np.ndarray) -> bool:
        return bool(np.all(p >= self.lo) and np.all(p <= self.hi))

    @property
    def volume(self) -> float:
        return float(np.prod(self.hi - self.lo))


def wrap_angle(a: float) -> float:
    return float((a + np.pi) % (2.0 * np.pi) - np.pi)


def toy_ik_cost(x: np.ndarray) -> float:
    return float(0.05 + 0.1 * np.sum((np.asarray(x) - COST_CENTER) ** 2))


def toy_configuration(x: np.ndarray) -> np.ndarray:
    return np.array([x[0], x[1], x[2], np.arctan2(x[1], x[0])])


@dataclass
class ToyGeometry:
    regions: list[Box]
    obstacles: list[Box] = field(default_factory=list)
    edge_checks: int = 0

    def add_obstacle(self, lo: tuple[float, float, float], hi: tuple[float, float, float]) -> Box:
        box = Box.of(lo, hi)
        self.obstacles.append(box)
        return box

    def in_obstacle(self, p: np.ndarray) -> bool:
        return any(box.contains(p) for box in self.obstacles)

    def in_regions(self, p: np.ndarray) -> bool:
        return any(box.contains(p) for box in self.regions)

    def node_valid(self, q: np.ndarray) -> bool:
        return not self.in_obstacle(q[:3])

    # --- GraphGeometry
    def sample_point(self, rng: np.random.Generator) -> np.ndarray:
        volumes = np.array([box.volume for box in self.regions])
        box = self.regions[int(rng.choice(len(self.regions), p=volumes / volumes.sum()))]
        return rng.uniform(box.lo, box.hi)

    def solve_ik(self, x: np.ndarray, rng: np.random.Generator, q_hint: np.ndarray | None = None) -> IkSolution | None:
        x = np.asarray(x, dtype=float)
        if not self.in_regions(x) or self.in_obstacle(x):
            return None
        return IkSolution(q=toy_configuration(x), cost=toy_ik_cost(x), x=x.copy())

    def solve_ik_placements(
        self,
        x: np.ndarray,
        rng: np.random.Generator,
        count: int,
        min_separation: float,
        q_hint: np.ndarray | None = None,
    ) -> list[IkSolution]:
        """The point robot has one configuration per point."""
        solution = self.solve_ik(x, rng, q_hint)
        return [] if solution is None else [solution]

    def config_distance(self, q1: np.ndarray, q2: np.ndarray) -> float:
        d = np.asarray(q2, dtype=float) - np.asarray(q1, dtype=float)
        d[3] = wrap_angle(d[3])
        return float(np.linalg.norm(d))

    def interpolate(self, q1: np.ndarray, q2: np.ndarray, steps: int) -> np.ndarray:
        q1 = np.asarray(q1, dtype=float)
        d = np.asarray(q2, dtype=float) - q1
        d[3] = wrap_angle(d[3])
        t = np.linspace(0.0, 1.0, steps + 1)[:, None]
        path = q1 + t * d
        path[:, 3] = [wrap_angle(a) for a in path[:, 3]]
        return path

    def edge_free(self, q1: np.ndarray, q2: np.ndarray, steps: int) -> bool:
        self.edge_checks += 1
        return not any(self.in_obstacle(q[:3]) for q in self.interpolate(q1, q2, steps))

    def check_query_point(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=float)
        if x.shape != (3,) or not np.all(np.isfinite(x)):
            raise QueryError(f"point must be 3 finite numbers; got {x.tolist()}")
        if not self.in_regions(x):
            raise QueryError(f"point {x.tolist()} is outside the workspace regions")
        if self.in_obstacle(x):
            raise QueryError(f"point {x.tolist()} is inside an obstacle")


def segment_hits_box(a: np.ndarray, b: np.ndarray, box: Box) -> bool:
    """Exact segment / closed-box intersection by the slab method (independent of any sampling)."""
    direction = b - a
    t_low, t_high = 0.0, 1.0
    for axis in range(3):
        if abs(direction[axis]) < 1e-15:
            if not box.lo[axis] <= a[axis] <= box.hi[axis]:
                return False
            continue
        t1 = (box.lo[axis] - a[axis]) / direction[axis]
        t2 = (box.hi[axis] - a[axis]) / direction[axis]
        t_low, t_high = max(t_low, min(t1, t2)), min(t_high, max(t1, t2))
        if t_low > t_high:
            return False
    return True


def path_collides(points: np.ndarray, obstacles: list[Box]) -> bool:
    return any(segment_hits_box(a, b, box) for a, b in zip(points, points[1:]) for box in obstacles)


WORKSPACE = Box.of((-1.0, -1.0, 0.3), (1.0, 1.0, 1.1))


def table_world() -> ToyGeometry:
    """The workspace with a table block in the middle and a wall the graph must go around (y > 0.5 is open)."""
    return ToyGeometry(
        regions=[WORKSPACE],
        obstacles=[Box.of((-0.35, -0.35, 0.3), (0.35, 0.35, 0.7)), Box.of((0.45, -1.0, 0.3), (0.55, 0.5, 1.1))],
    )


def add_hollow_box(
    geometry: ToyGeometry, center: np.ndarray, half_size: float, thickness: float, hole_half_size: float | None = None
) -> list[Box]:
    """Six walls around an empty cube; with hole_half_size the +x wall has a square hole facing +x."""
    c = np.asarray(center, dtype=float)
    walls = []
    for axis in range(3):
        for side in (-1, 1):
            lo, hi = c - half_size - thickness, c + half_size + thickness
            if side < 0:
                hi[axis] = c[axis] - half_size
            else:
                lo[axis] = c[axis] + half_size
            if axis == 0 and side > 0 and hole_half_size is not None:
                y, z, h = c[1], c[2], hole_half_size
                walls += [
                    geometry.add_obstacle((lo[0], lo[1], lo[2]), (hi[0], y - h, hi[2])),
                    geometry.add_obstacle((lo[0], y + h, lo[2]), (hi[0], hi[1], hi[2])),
                    geometry.add_obstacle((lo[0], y - h, lo[2]), (hi[0], y + h, z - h)),
                    geometry.add_obstacle((lo[0], y - h, z + h), (hi[0], y + h, hi[2])),
                ]
            else:
                walls.append(geometry.add_obstacle(tuple(lo), tuple(hi)))
    return walls
