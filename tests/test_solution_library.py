"""Behaviour of the solution library (paper Eq. 4): quantised, sorted, bidirectional keys."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from rlgp_core.errors import ConfigError, QueryError
from rlgp_reachability_srv.solution_library import PathResult, SolutionLibrary, quantise

pytestmark = pytest.mark.timeout(60)

A = np.array([0.1234, -0.5, 0.8])
B = np.array([0.9, 0.25, 0.4])


def path_between(a: np.ndarray, b: np.ndarray, n: int = 4, nq: int = 5, cost: float = 2.5) -> PathResult:
    points = np.linspace(a, b, n)
    configurations = np.column_stack([points, np.arange(n * (nq - 3)).reshape(n, nq - 3)])
    return PathResult(cost, configurations, tuple(range(10, 10 + n)), points)


def test_quantise_rounds_half_away_from_zero_and_treats_minus_zero_as_zero():
    assert quantise([0.0025, -0.0025, 0.0015], 1e-3) == (3, -3, 2)
    assert quantise([0.00249999, -0.00049, -0.0], 1e-3) == (2, 0, 0)
    assert quantise([-0.0, 0.0, 1.0], 0.5) == quantise([0.0, -0.0, 1.0], 0.5) == (0, 0, 2)
    assert quantise([0.25, -0.75, 1.25], 0.5) == (1, -2, 3)


def test_quantise_rejects_non_finite_points():
    with pytest.raises(QueryError, match="finite"):
        quantise([0.0, float("nan"), 0.0], 1e-3)


def test_float_noise_maps_to_the_same_key_and_the_key_is_sorted():
    library = SolutionLibrary(1e-3)
    assert library.key(A, B) == library.key(B, A) == library.key(A + 1e-7, B - 1e-7)
    assert library.key(A, B)[0] <= library.key(A, B)[1]
    assert library.key(A, B) != library.key(A + 2e-3, B)


def test_get_returns_the_stored_path_forwards_and_reversed_the_other_way():
    library = SolutionLibrary(1e-3)
    stored = path_between(A, B)
    library.put(A, B, stored)

    forward = library.get(A + 1e-7, B)
    backward = library.get(B, A)
    assert forward.from_library and backward.from_library and not stored.from_library
    np.testing.assert_array_equal(forward.configurations, stored.configurations)
    np.testing.assert_array_equal(backward.configurations, stored.configurations[::-1])
    np.testing.assert_array_equal(backward.points, stored.points[::-1])
    assert backward.node_ids == stored.node_ids[::-1] and backward.cost == stored.cost
    np.testing.assert_array_equal(backward.points[-1], A)  # the last configuration reaches the asked goal
    assert library.get(A, B + 0.01) is None


def test_a_path_put_in_the_descending_direction_is_found_both_ways():
    library = SolutionLibrary(1e-3)
    stored = path_between(B, A)  # B sorts after A
    library.put(B, A, stored)
    np.testing.assert_array_equal(library.get(B, A).points, stored.points)
    np.testing.assert_array_equal(library.get(A, B).points, stored.points[::-1])
    assert len(library) == 1
    key, oriented = library.entries()[0]
    assert key == library.key(A, B)
    np.testing.assert_array_equal(oriented.points[0], A)  # entries run from key[0] to key[1]


def test_stored_solutions_cannot_be_changed_through_the_caller_s_arrays():
    library = SolutionLibrary(1e-3)
    configurations = np.zeros((2, 4))
    library.put(A, B, PathResult(1.0, configurations, (0, 1), np.stack([A, B])))
    configurations[:] = 7.0
    hit = library.get(A, B)
    assert not hit.configurations.any()
    with pytest.raises(ValueError):
        hit.configurations[0, 0] = 1.0


def test_revalidate_drops_only_paths_that_are_no_longer_valid():
    library = SolutionLibrary(1e-3)
    library.put(A, B, path_between(A, B))
    far = np.array([5.0, 5.0, 5.0])
    library.put(A, far, path_between(A, far))
    dropped = library.revalidate(lambda configurations: float(np.max(configurations[:, :3])) < 2.0)
    assert dropped == 1 and len(library) == 1
    assert library.get(A, B) is not None and library.get(far, A) is None
    library.clear()
    assert len(library) == 0 and library.get(A, B) is None


def test_bad_points_and_resolutions_are_rejected():
    library = SolutionLibrary(1e-3)
    with pytest.raises(QueryError, match="x1.*finite"):
        library.get([np.nan, 0.0, 0.0], B)
    with pytest.raises(QueryError, match="x2.*3-vector"):
        library.put(A, [1.0, 2.0], path_between(A, B))
    for bad in (0.0, -1e-3, float("inf"), True):
        with pytest.raises(ConfigError, match="library_resolution"):
            SolutionLibrary(bad)


def test_concurrent_puts_and_gets_keep_every_entry_and_its_orientation():
    library = SolutionLibrary(1e-3)
    rng = np.random.default_rng(0)
    starts, goals = rng.uniform(-1, 1, (64, 3)), rng.uniform(-1, 1, (64, 3))
    errors = []

    def worker(offset: int) -> None:
        for i in np.roll(np.arange(64), offset * 8):
            a, b = (starts[i], goals[i]) if offset % 2 else (goals[i], starts[i])
            library.put(a, b, path_between(a, b))
            hit = library.get(b, a)
            if not np.allclose(hit.points[0], b) or not np.allclose(hit.points[-1], a):
                errors.append(i)

    threads = [threading.Thread(target=worker, args=(n,)) for n in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors and len(library) == 64
