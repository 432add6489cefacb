"""CasADi symbolic kinematics against pinocchio, the IPOPT IK, the sphere model and the signed distances against
numpy references and coal."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import coal
import numpy as np
import pinocchio as pin
import pytest

from rlgp_core.errors import ConfigError, QueryError
from rlgp_core.robot_model import RobotConfig, RobotModel, load_robot
from rlgp_planner.casadi_kinematics import IkConstraint, IpoptPositionIk, SymbolicKinematics, solve_position_ik_ipopt
from rlgp_planner.sphere_model import (
    SphereModel,
    cover_box,
    cover_cylinder,
    cover_geometry,
    sd_point_box,
    sd_point_cylinder,
)

ROBOTS = Path(__file__).resolve().parents[1] / "ros_ws" / "src" / "rlgp_description" / "config" / "robots"


@pytest.fixture(scope="module")
def hsr() -> RobotModel:
    return load_robot(ROBOTS / "hsrb.yaml")


@pytest.fixture(scope="module")
def hsr_kin(hsr: RobotModel) -> SymbolicKinematics:
    return SymbolicKinematics(hsr)


@pytest.fixture(scope="module")
def pr2() -> RobotModel:
    return load_robot(ROBOTS / "pr2.yaml")


def random_configurations(robot: RobotModel, count: int, rng: np.random.Generator) -> np.ndarray:
    lower = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    upper = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    lower[:2], upper[:2] = -3.0, 3.0
    q = rng.uniform(lower, upper, size=(count, robot.nq))
    # continuous joints also far outside [-pi, pi]: the angle enters through cos/sin
    q[:, robot.continuous] *= 3.0
    return q


def pinocchio_pose(robot: RobotModel, q: np.ndarray, frame: str, gripper: float | None = None) -> np.ndarray:
    data = robot.new_data()
    pin.framesForwardKinematics(robot.model, data, robot.full_configuration(q, gripper))
    return data.oMf[robot.frame_id(frame)].homogeneous


def angular_jacobian(kin: SymbolicKinematics, frame: str) -> ca.Function:
    """omega_k from dR/dq_k R^T = skew(omega_k): an independent route to the angular Jacobian."""
    R, _ = kin.frame_pose(kin.q, frame)
    dR_dq = ca.jacobian(ca.vec(R), kin.q)
    columns = []
    for k in range(kin.nq):
        W = ca.mtimes(ca.reshape(dR_dq[:, k], 3, 3), R.T)
        columns.append(ca.vertcat(W[2, 1], W[0, 2], W[1, 0]))
    return ca.Function("omega", [kin.q], [ca.horzcat(*columns)])


# ----- symbolic kinematics --------------------------------------------------------------------------------------
HSR_FRAMES = [
    "hand_palm_link",
    "wrist_roll_link",
    "base_link",
    "torso_lift_link",
    "head_tilt_link",
    "hand_l_finger_link",
    "hand_r_finger_link",
]  # torso and fingers follow mimic rules


@pytest.mark.parametrize("frame", HSR_FRAMES)
def test_hsr_symbolic_pose_equals_pinocchio_on_200_configurations(hsr, hsr_kin, frame):
    rng = np.random.default_rng(1)
    pose = hsr_kin.pose_function(frame)
    position = hsr_kin.position_function(frame)
    for q in random_configurations(hsr, 200, rng):
        X = pinocchio_pose(hsr, q, frame)
        R, p = pose(q)
        np.testing.assert_allclose(np.asarray(R), X[:3, :3], atol=1e-9)
        np.testing.assert_allclose(np.asarray(p).ravel(), X[:3, 3], atol=1e-9)
        np.testing.assert_allclose(np.asarray(position(q)).ravel(), X[:3, 3], atol=1e-9)


@pytest.mark.parametrize("frame", ["hand_palm_link", "torso_lift_link", "arm_roll_link"])
def test_hsr_symbolic_jacobian_equals_robot_model_frame_jacobian(hsr, hsr_kin, frame):
    rng = np.random.default_rng(2)
    _, p = hsr_kin.frame_pose(hsr_kin.q, frame)
    linear = ca.Function("J", [hsr_kin.q], [ca.jacobian(p, hsr_kin.q)])
    angular = angular_jacobian(hsr_kin, frame)
    for q in random_configurations(hsr, 200, rng):
        expected = hsr.frame_jacobian(q, frame)
        np.testing.assert_allclose(np.asarray(linear(q)), expected[:3], atol=1e-7)
        np.testing.assert_allclose(np.asarray(angular(q)), expected[3:], atol=1e-7)


def test_symbolic_pose_of_a_closed_gripper_moves_the_fingers_like_pinocchio(hsr):
    kin = SymbolicKinematics(hsr, gripper=-0.05)
    q = hsr.home.copy()
    R, p = kin.pose_function("hand_l_finger_link")(q)
    X = pinocchio_pose(hsr, q, "hand_l_finger_link", gripper=-0.05)
    np.testing.assert_allclose(np.asarray(p).ravel(), X[:3, 3], atol=1e-12)
    open_p = np.asarray(SymbolicKinematics(hsr).position_function("hand_l_finger_link")(q)).ravel()
    assert np.linalg.norm(open_p - X[:3, 3]) > 0.05  # the fixed default (1.2, open) is elsewhere


def test_frame_pose_accepts_mx_and_sx_and_gives_the_same_numbers(hsr, hsr_kin):
    q_mx = ca.MX.sym("q", hsr.nq)
    q_sx = ca.SX.sym("q", hsr.nq)
    f_mx = ca.Function("f", [q_mx], [hsr_kin.frame_pose(q_mx, "hand_palm_link")[1]])
    f_sx = ca.Function("f", [q_sx], [hsr_kin.frame_pose(q_sx, "hand_palm_link")[1]])
    q = random_configurations(hsr, 1, np.random.default_rng(3))[0]
    np.testing.assert_allclose(np.asarray(f_mx(q)), np.asarray(f_sx(q)), atol=1e-14)
    np.testing.assert_allclose(np.asarray(f_sx(q)).ravel(), hsr.ee_position(q), atol=1e-9)


def test_a_frame_depends_only_on_the_joints_of_its_chain(hsr, hsr_kin):
    R, p = hsr_kin.frame_pose(hsr_kin.q, "arm_lift_link")
    pose = ca.vertcat(ca.vec(R), p)
    depends = [ca.depends_on(pose, hsr_kin.q[k]) for k in range(hsr.nq)]
    assert depends == [True, True, True, True, False, False, False, False]


def test_frame_pose_rejects_unknown_frames_and_wrong_shapes(hsr, hsr_kin):
    with pytest.raises(ConfigError, match="unknown frame 'no_such_link'"):
        hsr_kin.position_function("no_such_link")
    with pytest.raises(QueryError, match="8x1"):
        hsr_kin.frame_pose(ca.SX.sym("q", 5), "hand_palm_link")
    with pytest.raises(QueryError, match="8x1"):
        hsr_kin.frame_pose(np.zeros(8), "hand_palm_link")


def test_a_joint_type_without_a_symbolic_model_is_named_in_the_error(tmp_path):
    urdf = tmp_path / "floating.urdf"
    urdf.write_text("""<robot name="floating">
  <link name="base_footprint"/><link name="body"/><link name="hand"/>
  <joint name="float" type="floating"><parent link="base_footprint"/><child link="body"/></joint>
  <joint name="arm" type="revolute"><parent link="body"/><child link="hand"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>""")
    config = RobotConfig.from_dict(
        {
            "name": "floating",
            "urdf": str(urdf),
            "arm_joints": ["arm"],
            "end_effector_frame": "hand",
            "planar_base": {"joints": ["x", "y", "yaw"], "add_to_urdf": True},
        },
        urdf,
    )
    kin = SymbolicKinematics(RobotModel(config))
    with pytest.raises(ConfigError, match="joint 'float' has type JointModelFreeFlyer; supported: JointModelPX"):
        kin.position_function("hand")


@pytest.mark.parametrize(
    "frame",
    ["r_gripper_palm_link", "r_wrist_roll_link", "r_forearm_link", "torso_lift_link", "r_gripper_r_finger_tip_link"],
)  # the finger mimics the gripper joint
def test_pr2_symbolic_pose_and_jacobian_equal_pinocchio(pr2, frame):
    kin = SymbolicKinematics(pr2)
    rng = np.random.default_rng(4)
    assert pr2.continuous.sum() == 3  # base yaw, forearm roll, wrist roll are continuous
    pose = kin.pose_function(frame)
    _, p = kin.frame_pose(kin.q, frame)
    linear = ca.Function("J", [kin.q], [ca.jacobian(p, kin.q)])
    angular = angular_jacobian(kin, frame)
    for q in random_configurations(pr2, 200, rng):
        X = pinocchio_pose(pr2, q, frame)
        R, p_num = pose(q)
        np.testing.assert_allclose(np.asarray(R), X[:3, :3], atol=1e-9)
        np.testing.assert_allclose(np.asarray(p_num).ravel(), X[:3, 3], atol=1e-9)
    for q in random_configurations(pr2, 50, rng):
        expected = pr2.frame_jacobian(q, frame)
        np.testing.assert_allclose(np.asarray(linear(q)), expected[:3], atol=1e-7)
        np.testing.assert_allclose(np.asarray(angular(q)), expected[3:], atol=1e-7)


# ----- IPOPT IK ---------------------------------------------------------------------------------------------------
def reachable_targets(robot: RobotModel, count: int, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """(target, initial guess): the hand of a random configuration, guessed from the home posture and a nearby base."""
    cases = []
    for q_true in random_configurations(robot, count, rng):
        q_init = robot.home.copy()
        q_init[:3] = q_true[:3] + rng.uniform(-0.2, 0.2, 3)
        cases.append((robot.ee_position(q_true), q_init))
    return cases


def test_ipopt_ik_reaches_targets_of_random_configurations(hsr, hsr_kin):
    rng = np.random.default_rng(5)
    for x0, q_init in reachable_targets(hsr, 10, rng):
        q, success, seconds = solve_position_ik_ipopt(hsr, hsr_kin, x0, q_init)
        assert success
        assert np.linalg.norm(hsr.ee_position(q) - x0) < 1e-4
        assert hsr.within_limits(q, tolerance=1e-7)
        assert seconds > 0  # how fast: bench_reachability's IK comparison, not a test


def test_ipopt_ik_reports_failure_for_an_unreachable_target(hsr, hsr_kin):
    q, success, _ = solve_position_ik_ipopt(hsr, hsr_kin, np.array([0.5, 0.0, 2.5]), hsr.home)
    assert not success
    assert np.linalg.norm(hsr.ee_position(q) - [0.5, 0.0, 2.5]) > 0.5  # the hand tops out near 1.5 m


def test_ipopt_ik_honours_an_extra_base_clearance_constraint(hsr, hsr_kin):
    clearance = IkConstraint(lambda q, x0: ca.sumsqr(q[:2] - x0[:2]), 0.6**2, ca.inf)
    ik = IpoptPositionIk(hsr_kin, [clearance])
    x0 = np.array([1.0, 0.5, 0.7])
    q_init = hsr.home.copy()
    q_init[:2] = x0[:2] - [0.1, 0.0]  # a guess that violates the clearance
    q, success, _ = ik.solve(x0, q_init)
    assert success
    assert np.linalg.norm(q[:2] - x0[:2]) >= 0.6 - 1e-6
    assert np.linalg.norm(hsr.ee_position(q) - x0) < 1e-4
    unconstrained, ok, _ = IpoptPositionIk(hsr_kin).solve(x0, q_init)
    assert ok and np.linalg.norm(unconstrained[:2] - x0[:2]) < 0.6  # the constraint is what moved the base


def test_ipopt_ik_rejects_bad_targets(hsr, hsr_kin):
    with pytest.raises(QueryError, match="3 finite numbers"):
        solve_position_ik_ipopt(hsr, hsr_kin, np.array([np.nan, 0.0, 0.5]), hsr.home)
    with pytest.raises(QueryError, match="q_init must be 8"):
        solve_position_ik_ipopt(hsr, hsr_kin, np.array([1.0, 0.0, 0.5]), hsr.home[:5])


# ----- numpy references for the primitives (closest-point construction, not the excess formula) -----------------
def distance_to_box(points: np.ndarray, half: np.ndarray) -> np.ndarray:
    closest = np.clip(points, -half, half)
    outside = np.linalg.norm(points - closest, axis=1)
    depth = np.min(half - np.abs(points), axis=1)
    return np.where(depth > 0, -depth, outside)


def distance_to_cylinder(points: np.ndarray, radius: float, half_length: float) -> np.ndarray:
    rho = np.linalg.norm(points[:, :2], axis=1)
    scale = np.where(rho > radius, radius / np.maximum(rho, 1e-300), 1.0)
    closest = np.column_stack(
        [points[:, 0] * scale, points[:, 1] * scale, np.clip(points[:, 2], -half_length, half_length)]
    )
    outside = np.linalg.norm(points - closest, axis=1)
    depth = np.minimum(radius - rho, half_length - np.abs(points[:, 2]))
    return np.where(depth > 0, -depth, outside)


def points_in_box(half: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    corners = np.array(np.meshgrid(*[[-1, 1]] * 3, indexing="ij")).reshape(3, -1).T * half
    return np.vstack([rng.uniform(-half, half, (count, 3)), corners])


def points_in_cylinder(radius: float, half_length: float, count: int, rng: np.random.Generator) -> np.ndarray:
    angle = rng.uniform(0, 2 * np.pi, count)
    rho = radius * np.sqrt(rng.uniform(0, 1, count))
    rho[: count // 4] = radius  # a quarter on the rim, the worst place
    z = rng.uniform(-half_length, half_length, count)
    z[: count // 8] = half_length
    return np.column_stack([rho * np.cos(angle), rho * np.sin(angle), z])


def sphere_surface_points(
    centres: np.ndarray, radii: np.ndarray, rng: np.random.Generator, per_sphere: int = 400
) -> np.ndarray:
    directions = rng.normal(size=(per_sphere, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    axes = np.vstack([np.eye(3), -np.eye(3)])  # the predicted worst directions
    directions = np.vstack([directions, axes])
    return (centres[:, None, :] + radii[:, None, None] * directions[None]).reshape(-1, 3)


def covered(points: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    gaps = np.linalg.norm(points[:, None, :] - centres[None], axis=2) - radii[None]
    return gaps.min(axis=1) <= 1e-12


# ----- coverings --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("half", [[0.1125, 0.187, 0.2815], [0.2, 0.2, 0.01], [0.015, 0.006, 0.047], [0.5, 0.02, 0.02]])
def test_box_covering_holds_every_point_and_reaches_out_no_further_than_stated(half):
    rng = np.random.default_rng(6)
    half = np.array(half)
    covering = cover_box(half, max_spheres=64, max_overshoot=0.035)
    assert len(covering.radii) <= 64
    assert covered(points_in_box(half, 4000, rng), covering.centres, covering.radii).all()
    reach = distance_to_box(sphere_surface_points(covering.centres, covering.radii, rng), half).max()
    assert reach <= covering.overshoot + 1e-12
    assert reach >= covering.overshoot - 1e-9  # attained along a face normal: the figure is exact


@pytest.mark.parametrize("radius, half_length", [(0.228, 0.065), (0.05, 0.0865), (0.017, 0.02), (0.3, 0.4)])
def test_cylinder_covering_holds_every_point_and_reaches_out_no_further_than_stated(radius, half_length):
    rng = np.random.default_rng(7)
    covering = cover_cylinder(radius, half_length, max_spheres=64, max_overshoot=0.035)
    assert len(covering.radii) <= 64
    assert covered(points_in_cylinder(radius, half_length, 4000, rng), covering.centres, covering.radii).all()
    reach = distance_to_cylinder(sphere_surface_points(covering.centres, covering.radii, rng), radius, half_length)
    assert reach.max() <= covering.overshoot + 1e-12
    assert reach.max() >= covering.overshoot - 2e-3


def test_a_tighter_overshoot_bound_costs_more_spheres_and_the_budget_caps_them():
    half = np.array([0.1125, 0.187, 0.2815])
    loose, tight = cover_box(half, 400, 0.06), cover_box(half, 400, 0.03)
    assert tight.overshoot <= 0.03 < loose.overshoot <= 0.06
    assert len(tight.radii) > len(loose.radii)
    capped = cover_box(half, 20, 0.03)
    assert len(capped.radii) <= 20 and capped.overshoot > 0.03


def test_hsr_sphere_model_covers_every_collision_primitive(hsr):
    rng = np.random.default_rng(8)
    model = SphereModel.from_robot(hsr)
    assert set(model.overshoot) == {o.name for o in hsr.geometry_model.geometryObjects}
    # the 0.225 x 0.374 x 0.563 m base column needs ~105 spheres for 3.5 cm; within 64 it gets 4 cm
    assert max(model.overshoot.values()) <= 0.041
    for obj in hsr.geometry_model.geometryObjects:
        frame = hsr.model.frames[obj.parentFrame]
        spheres = [s for s in model.spheres if s.geometry == obj.name]
        assert {s.link for s in spheres} == {frame.name}
        geometry = obj.geometry
        if isinstance(geometry, coal.Box):
            points_G = points_in_box(np.asarray(geometry.halfSide), 1000, rng)
        elif isinstance(geometry, coal.Cylinder):
            points_G = points_in_cylinder(geometry.radius, geometry.halfLength, 1000, rng)
        else:
            points_G = points_in_box(np.full(3, geometry.radius / np.sqrt(3)), 1000, rng)
        # the primitive's points in the link frame, through pinocchio's placements
        X_LG = frame.placement.inverse() * obj.placement
        points_L = points_G @ X_LG.rotation.T + X_LG.translation
        centres = np.array([s.centre for s in spheres])
        radii = np.array([s.radius for s in spheres])
        assert covered(points_L, centres, radii).all(), obj.name


def test_sphere_model_link_filter_and_bad_input(hsr, pr2):
    arm = SphereModel.from_robot(hsr, links=["hand_palm_link", "wrist_roll_link"])
    assert set(arm.links) == {"hand_palm_link", "wrist_roll_link"}
    with pytest.raises(ConfigError, match="no_such_link"):
        SphereModel.from_robot(hsr, links=["no_such_link"])
    with pytest.raises(ConfigError, match="max_overshoot"):
        SphereModel.from_robot(hsr, max_overshoot=-0.01)
    with pytest.raises(ConfigError, match="max_spheres_per_geometry"):
        SphereModel.from_robot(hsr, max_spheres_per_geometry=0)
    with pytest.raises(ConfigError, match="half extents"):
        cover_box(np.array([0.1, -0.1, 0.1]), 8, 0.03)
    with pytest.raises(ConfigError, match="only coal Box, Cylinder, Sphere and BVH meshes"):
        cover_geometry(coal.Capsule(0.05, 0.2), 8, 0.03, "capsule")  # meshes are covered (test_sphere_mesh.py)


def test_sphere_centres_follow_the_links_through_the_symbolic_kinematics(hsr, hsr_kin):
    model = SphereModel.from_robot(hsr)
    centres = model.centres_function(hsr_kin)
    rng = np.random.default_rng(9)
    for q in random_configurations(hsr, 20, rng):
        numeric = np.asarray(centres(q))
        for k, sphere in enumerate(model.spheres):
            X_WL = hsr.frame_pose(q, sphere.link)
            np.testing.assert_allclose(numeric[:, k], X_WL[:3, :3] @ sphere.centre + X_WL[:3, 3], atol=1e-9)
    listed = model.sphere_centres(hsr_kin, hsr_kin.q)
    assert [(r, link) for _, r, link in listed] == [(s.radius, s.link) for s in model.spheres]


# ----- signed distances -------------------------------------------------------------------------------------------
def random_pose(rng: np.random.Generator) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3))
    X[:3, 3] = rng.uniform(-1, 1, 3)
    return X


def coal_distance(shape: object, X_WO: np.ndarray, point: np.ndarray, probe: object) -> float:
    result = coal.DistanceResult()
    coal.distance(
        probe,
        coal.Transform3s(np.eye(3), point),
        shape,
        coal.Transform3s(X_WO[:3, :3], X_WO[:3, 3]),
        coal.DistanceRequest(),
        result,
    )
    return result.min_distance


PROBE_RADIUS = 1e-3
PROBE_HALF = 1e-4


def check_against_coal(value: float, expected: float, shape: object, X_WO: np.ndarray, point: np.ndarray) -> None:
    from_sphere = coal_distance(shape, X_WO, point, coal.Sphere(PROBE_RADIUS)) + PROBE_RADIUS
    if expected > PROBE_RADIUS:
        assert value == pytest.approx(from_sphere, abs=1e-6)
    elif expected < -PROBE_RADIUS:
        assert from_sphere < 0
        # coal 3.0.3's sphere-cylinder shortcut reports the radial depth even where a cap is nearer, so the
        # magnitude is compared with its generic GJK/EPA path (a tiny box probe, off by at most its half diagonal)
        from_box = coal_distance(shape, X_WO, point, coal.Box(*[2 * PROBE_HALF] * 3))
        assert value == pytest.approx(from_box, abs=2 * PROBE_HALF)


def test_sd_point_box_equals_numpy_reference_and_coal():
    rng = np.random.default_rng(10)
    half = np.array([0.4, 0.25, 0.05])
    X_WB = random_pose(rng)
    p = ca.SX.sym("p", 3)
    sd = ca.Function("sd", [p], [sd_point_box(p, X_WB, half)])
    points_B = rng.uniform(-1.5 * half - 0.1, 1.5 * half + 0.1, (300, 3))
    points_W = points_B @ X_WB[:3, :3].T + X_WB[:3, 3]
    reference = distance_to_box(points_B, half)
    assert (reference < 0).sum() > 30 and (reference > 0).sum() > 30
    box = coal.Box(*(2 * half))
    for point, expected in zip(points_W, reference):
        value = float(sd(point))
        assert value == pytest.approx(expected, abs=1e-12)
        check_against_coal(value, expected, box, X_WB, point)


def test_sd_point_cylinder_equals_numpy_reference_and_coal():
    rng = np.random.default_rng(11)
    radius, half_length = 0.2, 0.35
    X_WC = random_pose(rng)
    p = ca.SX.sym("p", 3)
    sd = ca.Function("sd", [p], [sd_point_cylinder(p, X_WC, radius, half_length)])
    points_C = rng.uniform([-0.4, -0.4, -0.6], [0.4, 0.4, 0.6], (300, 3))
    points_W = points_C @ X_WC[:3, :3].T + X_WC[:3, 3]
    reference = distance_to_cylinder(points_C, radius, half_length)
    assert (reference < 0).sum() > 30 and (reference > 0).sum() > 30
    cylinder = coal.Cylinder(radius, 2 * half_length)
    for point, expected in zip(points_W, reference):
        value = float(sd(point))
        assert value == pytest.approx(expected, abs=1e-12)
        check_against_coal(value, expected, cylinder, X_WC, point)


def test_signed_distance_gradients_are_finite_on_the_surface_and_the_axis_and_unit_outside():
    p = ca.SX.sym("p", 3)
    X = np.eye(4)
    box = sd_point_box(p, X, np.array([0.3, 0.2, 0.1]))
    cylinder = sd_point_cylinder(p, X, 0.2, 0.3)
    gradient = ca.Function("g", [p], [ca.gradient(box, p), ca.gradient(cylinder, p)])
    for point in ([0.3, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.5], [0.2, 0.0, 0.3], [0.0, 0.0, -0.1]):
        for g in gradient(np.array(point)):
            assert np.all(np.isfinite(np.asarray(g)))
    g_box, _ = gradient(np.array([0.5, 0.4, 0.3]))  # off a corner: along the diagonal to it
    np.testing.assert_allclose(np.asarray(g_box).ravel(), np.full(3, 1 / np.sqrt(3)), atol=1e-12)
    _, g_cylinder = gradient(np.array([0.0, 0.0, 0.5]))  # above the cap, on the axis
    np.testing.assert_allclose(np.asarray(g_cylinder).ravel(), [0, 0, 1], atol=1e-12)
    _, g_cylinder = gradient(np.array([0.3, 0.4, 0.1]))  # beside the side wall: radial
    np.testing.assert_allclose(np.asarray(g_cylinder).ravel(), [0.6, 0.8, 0], atol=1e-12)


def test_signed_distance_rejects_bad_sizes_and_poses():
    p = ca.SX.sym("p", 3)
    with pytest.raises(QueryError, match=r"half_extents\[1\] must be a finite number > 0"):
        sd_point_box(p, np.eye(4), np.array([0.1, -0.2, 0.1]))
    with pytest.raises(QueryError, match="radius must be a finite number > 0"):
        sd_point_cylinder(p, np.eye(4), float("nan"), 0.2)
    with pytest.raises(QueryError, match="finite 4x4"):
        sd_point_box(p, np.eye(3), np.array([0.1, 0.1, 0.1]))
    with pytest.raises(QueryError, match="3x1"):
        sd_point_box(ca.SX.sym("p", 2), np.eye(4), np.array([0.1, 0.1, 0.1]))


# ----- sphere model against coal on the whole robot -----------------------------------------------------------------
@dataclass(frozen=True)
class Obstacle:
    name: str
    geometry: object
    X_WG: np.ndarray


def translation(x: float, y: float, z: float) -> np.ndarray:
    X = np.eye(4)
    X[:3, 3] = (x, y, z)
    return X


def configurations_near(robot: RobotModel, rng: np.random.Generator, count: int, x_range, y_range) -> np.ndarray:
    q = random_configurations(robot, count, rng)
    q[:, 0] = rng.uniform(*x_range, count)
    q[:, 1] = rng.uniform(*y_range, count)
    return q


@pytest.mark.parametrize("obstacle_kind", ["table", "round_bin"])
def test_when_coal_finds_a_collision_with_an_obstacle_some_sphere_penetrates_it(hsr, hsr_kin, obstacle_kind):
    rng = np.random.default_rng(12)
    if obstacle_kind == "table":
        half = np.array([0.4, 0.6, 0.05])
        obstacle = Obstacle("table", coal.Box(*(2 * half)), translation(0.9, 0.0, 0.6))
        x_range, y_range = (0.0, 0.6), (-0.7, 0.7)
    else:
        obstacle = Obstacle("bin", coal.Cylinder(0.2, 0.7), translation(0.7, 0.0, 0.35))
        x_range, y_range = (0.1, 0.5), (-0.5, 0.5)
    model = SphereModel.from_robot(hsr)
    overshoot = max(model.overshoot.values())
    distances = []
    for centre, radius, _ in model.sphere_centres(hsr_kin, hsr_kin.q):
        if obstacle_kind == "table":
            distances.append(sd_point_box(centre, obstacle.X_WG, half) - radius)
        else:
            distances.append(sd_point_cylinder(centre, obstacle.X_WG, 0.2, 0.35) - radius)
    clearance = ca.Function("clearance", [hsr_kin.q], [ca.mmin(ca.vertcat(*distances))])
    checker = hsr.collision_checker([obstacle], self_collision=False)
    colliding = 0
    for q in configurations_near(hsr, rng, 200, x_range, y_range):
        coal_says_collision = checker.in_collision(q)
        sphere_clearance = float(clearance(q))
        if coal_says_collision:
            colliding += 1
            assert sphere_clearance < 0, q
        else:
            # every sphere point lies within the overshoot of the robot, so farther away the spheres are clear too
            # and their clearance is a true distance
            coal_clearance, _ = checker.min_distance(q)
            if coal_clearance > overshoot:
                assert sphere_clearance >= coal_clearance - overshoot - 1e-9
    assert 40 <= colliding <= 190  # both outcomes occur, so the check means something
