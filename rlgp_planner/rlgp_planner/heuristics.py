"""Motion-cost providers for the symbolic search (paper Alg. 1: heuristicCost).

A provider prices the move of the end effector between consecutive actions. Pairs come in batches (all successors
of one expanded node) so a provider behind a service answers one request per expansion. The reachability-graph
provider (in-process graph or ROS client) implements the same Protocol.
"""

from __future__ import annotations

from typing import Protocol, Sequence

import numpy as np

from rlgp_core.errors import QueryError

PointPair = tuple[np.ndarray, np.ndarray]


class HeuristicProvider(Protocol):
    def costs(self, pairs: Sequence[PointPair]) -> list[float]:
        """One cost per (start, goal) pair, math.inf where the goal cannot be reached from the start."""
        ...


def _pair_arrays(pairs: Sequence[PointPair]) -> tuple[np.ndarray, np.ndarray]:
    starts = np.array([np.asarray(a, dtype=float).ravel() for a, _ in pairs])
    goals = np.array([np.asarray(b, dtype=float).ravel() for _, b in pairs])
    if starts.ndim != 2 or starts.shape != goals.shape:
        raise QueryError(
            f"cost pairs must be points of one dimension each, got shapes {starts.shape} and {goals.shape}"
        )
    if not (np.isfinite(starts).all() and np.isfinite(goals).all()):
        bad = int(np.flatnonzero(~(np.isfinite(starts).all(axis=1) & np.isfinite(goals).all(axis=1)))[0])
        raise QueryError(f"cost pair {bad} holds a non-finite point: {starts[bad]} -> {goals[bad]}")
    return starts, goals


class NoHeuristic:
    """Plain LGP: every move is free, so the search orders plans by their number of actions."""

    def costs(self, pairs: Sequence[PointPair]) -> list[float]:
        return [0.0] * len(pairs)


class EuclideanHeuristic:
    """Straight-line end-effector distance: the distance-based baseline of RHH-LGP (blind to obstacles and reach)."""

    def costs(self, pairs: Sequence[PointPair]) -> list[float]:
        if not pairs:
            return []
        starts, goals = _pair_arrays(pairs)
        return np.linalg.norm(goals - starts, axis=1).tolist()


class CachedProvider:
    """Memo in front of another provider: only pairs never asked before reach it, still as one batch."""

    def __init__(self, inner: HeuristicProvider) -> None:
        self.inner = inner
        self.hits = 0
        self.misses = 0
        self._memo: dict[tuple[bytes, bytes], float] = {}

    def costs(self, pairs: Sequence[PointPair]) -> list[float]:
        keys = [(np.asarray(a, dtype=float).tobytes(), np.asarray(b, dtype=float).tobytes()) for a, b in pairs]
        unknown = {key: pair for key, pair in zip(keys, pairs) if key not in self._memo}
        if unknown:
            answers = list(self.inner.costs(list(unknown.values())))
            if len(answers) != len(unknown):
                raise QueryError(f"{type(self.inner).__name__} returned {len(answers)} costs for {len(unknown)} pairs")
            self._memo.update(zip(unknown, (float(c) for c in answers)))
        self.misses += len(unknown)
        self.hits += len(keys) - len(unknown)
        return [self._memo[key] for key in keys]

    def clear(self) -> None:
        """Forget all answers, e.g. after the reachability graph changed."""
        self._memo.clear()
