"""Mesh links as spheres (sphere_model.cover_mesh): every vertex and surface point of the PR2's meshes inside some
sphere, checked with coal distances; the overshoot bound holds where it is measured; fits are cached per mesh and a
corrupt cache file is rebuilt."""

from __future__ import annotations

import time

import coal
import numpy as np
import pytest
from robot_helpers import PR2_CONFIG

from rlgp_core.robot_model import RobotModel, load_robot
from rlgp_planner.sphere_model import _is_closed, cover_geometry, mesh_arrays, mesh_overshoot


@pytest.fixture(scope="module")
def pr2() -> RobotModel:
    return load_robot(PR2_CONFIG)


def geometry(robot: RobotModel, name: str):
    return robot.geometry_model.geometryObjects[robot.geometry_model.getGeometryId(name)].geometry


def inside_some_sphere_by_coal(
    points: np.ndarray, centres: np.ndarray, radii: np.ndarray, tolerance: float
) -> np.ndarray:
    """Per point: does a tiny coal sphere there penetrate (or touch within tolerance) one of the covering spheres?"""
    probe = coal.Sphere(1e-6)
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    found = np.zeros(len(points), bool)
    shapes = [coal.Sphere(float(r)) for r in radii]
    for i, point in enumerate(points):
        X_point = coal.Transform3s(np.eye(3), np.asarray(point, float))
        for shape, centre in zip(shapes, centres):
            result.clear()
            if coal.distance(probe, X_point, shape, coal.Transform3s(np.eye(3), centre), request, result) <= tolerance:
                found[i] = True
                break
    return found


@pytest.mark.parametrize(
    "name, overshoot",
    [
        ("r_gripper_l_finger_tip_link_0", 0.02),
        ("r_gripper_palm_link_0", 0.02),
        ("r_forearm_roll_link_0", 0.05),
        ("r_elbow_flex_link_0", 0.05),
    ],
)
def test_mesh_covering_holds_every_vertex_and_surface_point_within_its_overshoot(pr2, tmp_path, name, overshoot):
    mesh = geometry(pr2, name)
    started = time.perf_counter()
    covering = cover_geometry(mesh, 32, overshoot, name, cache_dir=tmp_path)
    fitted = time.perf_counter() - started
    vertices, triangles = mesh_arrays(mesh)
    assert len(vertices) == mesh.num_vertices
    assert 1 <= len(covering.radii) <= 32 and covering.overshoot <= overshoot + 1e-9
    # every vertex, and random points on the triangles (not the fit's own grid), by coal
    rng = np.random.default_rng(3)
    corners = vertices[triangles[rng.integers(0, len(triangles), 400)]]
    u, v = rng.random((2, 400))
    flip = u + v > 1
    u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
    surface = (
        corners[:, 0] + u[:, None] * (corners[:, 1] - corners[:, 0]) + v[:, None] * (corners[:, 2] - corners[:, 0])
    )
    points = np.concatenate([vertices, surface])
    assert inside_some_sphere_by_coal(points, covering.centres, covering.radii, 1e-6).all()
    # the bound: no point of any sphere's surface is farther outside the mesh than the overshoot
    measured = mesh_overshoot(
        covering.centres, covering.radii, vertices, triangles, _is_closed(triangles), directions=200
    )
    assert measured <= covering.overshoot + 1e-6
    print(
        f"{name}: {len(covering.radii)} spheres, overshoot bound {covering.overshoot:.3f} m (measured "
        f"{measured:.3f}), fitted in {fitted:.2f} s"
    )


def test_the_mesh_fit_is_cached_and_a_corrupt_cache_file_is_rebuilt(pr2, tmp_path):
    mesh = geometry(pr2, "r_gripper_palm_link_0")
    first = cover_geometry(mesh, 32, 0.02, "palm", cache_dir=tmp_path)
    files = list(tmp_path.glob("mesh-*.npz"))
    assert len(files) == 1
    started = time.perf_counter()
    again = cover_geometry(mesh, 32, 0.02, "palm", cache_dir=tmp_path)
    loaded = time.perf_counter() - started
    np.testing.assert_array_equal(again.centres, first.centres)
    np.testing.assert_array_equal(again.radii, first.radii)
    assert loaded < 0.1, loaded
    # another budget is another fit, in another file
    cover_geometry(mesh, 32, 0.03, "palm", cache_dir=tmp_path)
    assert len(list(tmp_path.glob("mesh-*.npz"))) == 2
    for garbage in (b"not an npz", files[0].read_bytes()[:100]):
        files[0].write_bytes(garbage)
        rebuilt = cover_geometry(mesh, 32, 0.02, "palm", cache_dir=tmp_path)
        np.testing.assert_allclose(rebuilt.radii, first.radii)
        with np.load(files[0]) as data:  # rewritten, valid again
            np.testing.assert_allclose(data["radii"], first.radii)
    # a valid file with a poisoned covering (radii negative) is not trusted either
    with np.load(files[0]) as data:
        content = {k: data[k] for k in data.files}
    content["radii"] = -content["radii"]
    with open(files[0], "wb") as stream:
        np.savez(stream, **content)
    np.testing.assert_allclose(cover_geometry(mesh, 32, 0.02, "palm", cache_dir=tmp_path).radii, first.radii)
