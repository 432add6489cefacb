"""Solution library of the reachability graph (paper Sec. IV-B, Eq. 4).

A solution is {key: sorted (x1, x2), path, cost}. Keys are the two end points quantised to a
resolution, so a query repeated with float noise hits the same entry, and sorted, so the entry
answers both directions: asked from x2 to x1 the stored path comes back reversed.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, replace
from decimal import ROUND_HALF_UP, Decimal
from typing import Callable

import numpy as np

from rlgp_core.errors import ConfigError, QueryError

PointKey = tuple[int, int, int]
SolutionKey = tuple[PointKey, PointKey]


def _read_only(array: np.ndarray) -> np.ndarray:
    """A private read-only copy, so a caller cannot corrupt a stored or shared solution."""
    copy = np.array(array, dtype=float, copy=True)
    copy.flags.writeable = False
    return copy


@dataclass(frozen=True)
class PathResult:
    """A path through the reachability graph from a start point to a goal point.

    configurations[0] is the start node's IK solution and configurations[-1] the goal node's;
    points[i] is the end-effector position reached by configurations[i]; node_ids[i] is its graph
    node (-1 for the single configuration of a same-point query at a point that is no node); cost
    is h of Eq. 4 (the sum of the Eq. 3 costs of the path's edges).
    """

    cost: float
    configurations: np.ndarray  # (n, nq)
    node_ids: tuple[int, ...]
    points: np.ndarray  # (n, 3)
    from_library: bool = False

    def __post_init__(self) -> None:
        configurations = _read_only(self.configurations)
        points = _read_only(self.points)
        if configurations.ndim != 2 or points.shape != (configurations.shape[0], 3):
            raise ValueError(
                f"PathResult needs configurations (n, nq) and points (n, 3); got {configurations.shape} "
                f"and {points.shape}"
            )
        if len(self.node_ids) != configurations.shape[0]:
            raise ValueError(
                f"PathResult has {len(self.node_ids)} node ids for {configurations.shape[0]} configurations"
            )
        object.__setattr__(self, "configurations", configurations)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "node_ids", tuple(int(i) for i in self.node_ids))
        object.__setattr__(self, "cost", float(self.cost))

    def reversed(self) -> PathResult:
        """The same path walked from the goal back to the start (edge costs are symmetric)."""
        return replace(
            self, configurations=self.configurations[::-1], node_ids=self.node_ids[::-1], points=self.points[::-1]
        )


def as_point(x: object, name: str) -> np.ndarray:
    """A finite 3-vector, or QueryError naming the argument."""
    try:
        point = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise QueryError(f"{name} must be a 3-vector of finite numbers; got {x!r}") from exc
    if point.shape != (3,):
        raise QueryError(f"{name} must be a 3-vector of finite numbers; got shape {point.shape}")
    if not np.all(np.isfinite(point)):
        raise QueryError(f"{name} must be a 3-vector of finite numbers; got {point.tolist()}")
    return point


def quantise(x: object, resolution: float, name: str = "point") -> PointKey:
    """Integer cell indices of the 3-vector x at the given resolution, rounding half away from zero.

    The division is done in decimal on the shortest repr of each float, so 0.0025 at 1e-3 is
    exactly 2.5 cells and rounds to 3 (binary division gives 2.4999...). -0.0 maps to 0.
    """
    step = Decimal(repr(float(resolution)))
    return tuple(
        int((Decimal(repr(float(v))) / step).to_integral_value(rounding=ROUND_HALF_UP)) for v in as_point(x, name)
    )  # type: ignore[return-value]


class SolutionLibrary:
    """Thread-safe store of solved queries, looked up bidirectionally by quantised end points."""

    def __init__(self, resolution: float) -> None:
        if (
            isinstance(resolution, bool)
            or not isinstance(resolution, (int, float))
            or not math.isfinite(resolution)
            or resolution <= 0.0
        ):
            raise ConfigError(f"library_resolution must be a finite number > 0 (metres); got {resolution!r}")
        self.resolution = float(resolution)
        self._lock = threading.Lock()
        self._solutions: dict[SolutionKey, PathResult] = {}  # oriented from key[0] to key[1]

    def point_key(self, x: object, name: str = "point") -> PointKey:
        return quantise(x, self.resolution, name)

    def key(self, x1: object, x2: object) -> SolutionKey:
        """The sorted pair of quantised points: the same for (x1, x2) and (x2, x1)."""
        k1, k2 = self.point_key(x1, "x1"), self.point_key(x2, "x2")
        return (k1, k2) if k1 <= k2 else (k2, k1)

    def get(self, x1: object, x2: object) -> PathResult | None:
        """The stored solution from x1 to x2 (reversed if it was stored from x2 to x1), or None."""
        k1, k2 = self.point_key(x1, "x1"), self.point_key(x2, "x2")
        forward = k1 <= k2
        with self._lock:
            stored = self._solutions.get((k1, k2) if forward else (k2, k1))
        if stored is None:
            return None
        oriented = stored if forward else stored.reversed()
        return replace(oriented, from_library=True)

    def put(self, x1: object, x2: object, path: PathResult) -> None:
        """Store path, which runs from x1 to x2; a later put for the same key replaces it."""
        k1, k2 = self.point_key(x1, "x1"), self.point_key(x2, "x2")
        stored = replace(path, from_library=False)
        with self._lock:
            if k1 <= k2:
                self._solutions[(k1, k2)] = stored
            else:
                self._solutions[(k2, k1)] = stored.reversed()

    def clear(self) -> None:
        with self._lock:
            self._solutions.clear()

    def __len__(self) -> int:
        with self._lock:
            return len(self._solutions)

    def revalidate(self, path_ok: Callable[[np.ndarray], bool]) -> int:
        """Drop every solution whose configurations fail path_ok; returns how many were dropped."""
        with self._lock:
            items = list(self._solutions.items())
        # path_ok may be slow (collision checks): run it unlocked, then drop only entries not replaced meanwhile.
        stale = [(key, path) for key, path in items if not path_ok(path.configurations)]
        dropped = 0
        with self._lock:
            for key, path in stale:
                if self._solutions.get(key) is path:
                    del self._solutions[key]
                    dropped += 1
        return dropped

    def entries(self) -> list[tuple[SolutionKey, PathResult]]:
        """All (key, solution) pairs, each solution oriented from key[0] to key[1] (for persistence)."""
        with self._lock:
            return sorted(self._solutions.items(), key=lambda item: item[0])

    def insert_entries(self, entries: list[tuple[SolutionKey, PathResult]]) -> None:
        """Put back pairs produced by entries() (keys already sorted and quantised)."""
        with self._lock:
            for key, path in entries:
                self._solutions[key] = replace(path, from_library=False)
