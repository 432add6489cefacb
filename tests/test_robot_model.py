"""Robot model (pinocchio + coal) checked against pybullet loading the same URDF, and against HSR_FACTS.md."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from robot_helpers import (
    CONTACT_TOLERANCE,
    HSR_HARDWARE_VELOCITY,
    HSR_PLANNER_ACCELERATION,
    HSR_PLANNER_VELOCITY,
    HSR_POSITION_LIMITS,
    HSRB_CONFIG,
    PR2_CONFIG,
    box,
    cylinder,
    geometry_links,
    load_in_pybullet,
    pose,
    random_configuration,
    rotation_angle,
    write_robot_config,
)
from scipy.spatial.transform import Rotation

from rlgp_core.errors import ConfigError
from rlgp_core.robot_model import RobotModel, load_robot

FK_TOLERANCE = 1e-6  # metres and radians
HSR_FK_LINKS = (
    "hand_palm_link",
    "arm_roll_link",
    "head_tilt_link",
    "hand_l_finger_link",
    "hand_r_finger_link",
    "wrist_roll_link",
    "torso_lift_link",
    "base_footprint",
)


@pytest.fixture(scope="module")
def hsr() -> RobotModel:
    return load_robot(HSRB_CONFIG)


@pytest.fixture(scope="module")
def hsr_bullet(hsr, tmp_path_factory):
    bullet = load_in_pybullet(hsr, tmp_path_factory.mktemp("hsr_bullet"))
    yield bullet
    bullet.close()


@pytest.fixture
def fresh_hsr_bullet(hsr, tmp_path):
    """A client of its own, for tests that add obstacles (they must not leak into other tests)."""
    bullet = load_in_pybullet(hsr, tmp_path)
    yield bullet
    bullet.close()


def planning_q(hsr: RobotModel, **joints: float) -> np.ndarray:
    q = np.zeros(hsr.nq)
    for name, value in joints.items():
        q[hsr.joint_names.index(name)] = value
    return q


def link_pairs(pairs: list[tuple[str, str]], links: dict[str, str]) -> set[frozenset[str]]:
    """Geometry-name pairs from the checker -> unordered link-name pairs."""
    return {frozenset((links[a], links[b])) for a, b in pairs}


# ----- forward kinematics ------------------------------------------------------------------------------------------
def test_fk_matches_pybullet_at_200_random_configurations(hsr, hsr_bullet):
    rng = np.random.default_rng(20240601)
    worst_position = worst_angle = 0.0
    for _ in range(200):
        q = random_configuration(hsr, rng)
        hsr_bullet.set_joints(hsr.full_joint_values(q))
        for link in HSR_FK_LINKS:
            X_WL_bullet, X_WL = hsr_bullet.link_pose(link), hsr.frame_pose(q, link)
            worst_position = max(worst_position, float(np.max(np.abs(X_WL[:3, 3] - X_WL_bullet[:3, 3]))))
            worst_angle = max(worst_angle, rotation_angle(X_WL[:3, :3], X_WL_bullet[:3, :3]))
    print(f"HSR FK vs pybullet: worst position error {worst_position:.2e} m, worst angle {worst_angle:.2e} rad")
    assert worst_position < FK_TOLERANCE
    assert worst_angle < FK_TOLERANCE


def test_threads_share_one_robot_model_each_with_its_own_pinocchio_data(hsr):
    """Pinocchio's one Data per user: threads calling one RobotModel's kinematics at once, each with its own
    collision checker, get what a separate pinocchio model computes alone (with one shared Data, a thread read the
    frame placements another thread had just written)."""
    import sys
    import threading

    rng = np.random.default_rng(7)
    qs = [random_configuration(hsr, rng, base_extent=0.5) for _ in range(40)]
    # the independent computation: another pinocchio model of the same URDF, its own Data, one thread
    model = pin.buildModelFromXML(hsr.urdf_text)
    data = model.createData()
    palm = model.getFrameId("hand_palm_link")
    expected_pose = []
    for q in qs:
        pin.framesForwardKinematics(model, data, hsr.full_configuration(q))
        expected_pose.append(data.oMf[palm].homogeneous.copy())
    table = [box("table", (0.6, 1.2, 0.7), pose((0.75, 0.1, 0.35), (0, 0, 0.3)))]
    expected_collision = [hsr.collision_checker(table).in_collision(q) for q in qs]
    assert 0 < sum(expected_collision) < len(qs)  # both answers occur
    wrong: list[str] = []

    def work(order: np.ndarray) -> None:
        checker = hsr.collision_checker(table)  # a checker is one user: one per thread
        for _ in range(25):
            for k in order:
                if not np.allclose(hsr.frame_pose(qs[k], "hand_palm_link"), expected_pose[k], atol=1e-9):
                    wrong.append(f"frame_pose {k}")
                if not np.allclose(hsr.ee_position_and_jacobian(qs[k])[0], hsr.ee_position(qs[k]), atol=1e-9):
                    wrong.append(f"ee_position_and_jacobian {k}")
                if checker.in_collision(qs[k]) != expected_collision[k]:
                    wrong.append(f"in_collision {k}")

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as the interpreter can
    try:
        threads = [threading.Thread(target=work, args=(rng.permutation(len(qs)),)) for _ in range(4)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    finally:
        sys.setswitchinterval(interval)
    assert not wrong, wrong[:5]


def test_finger_mimics_follow_the_gripper_command_like_pybullet(hsr, hsr_bullet):
    rng = np.random.default_rng(5)
    data = hsr.model.createData()
    for _ in range(30):
        q, gripper = random_configuration(hsr, rng), rng.uniform(-0.798, 1.24)
        pin.framesForwardKinematics(hsr.model, data, hsr.full_configuration(q, gripper))
        hsr_bullet.set_joints(hsr.full_joint_values(q, gripper))
        for link in ("hand_l_finger_link", "hand_r_finger_link"):
            position = data.oMf[hsr.model.getFrameId(link)].translation
            np.testing.assert_allclose(position, hsr_bullet.link_pose(link)[:3, 3], atol=FK_TOLERANCE)


# the URDF's fingers are a linear fit through the first two points; the third shows its error at full opening
@pytest.mark.parametrize(
    "gripper, separation, tolerance", [(0.0, 0.0044, 1e-3), (1.2, 0.135, 1e-3), (1.24, 0.137, 2.5e-3)]
)
def test_fingertip_separation_matches_hsr_facts(hsr, hsr_bullet, gripper, separation, tolerance):
    # the inner face of each finger box lies on its link frame, so the frames' distance is the opening
    hsr_bullet.set_joints(hsr.full_joint_values(hsr.home, gripper))
    left = hsr_bullet.link_pose("hand_l_finger_link")[:3, 3]
    right = hsr_bullet.link_pose("hand_r_finger_link")[:3, 3]
    assert abs(np.linalg.norm(left - right) - separation) < tolerance


@pytest.mark.parametrize(
    "joints, palm_position, palm_z",
    [
        ({}, (0.158, 0.078, 0.8255), (0, 0, 1)),
        ({"arm_lift_joint": 0.69}, (0.158, 0.078, 1.5155), (0, 0, 1)),
        ({"arm_flex_joint": -math.pi / 2}, (0.6265, 0.078, 0.323), (1, 0, 0)),
        ({"wrist_flex_joint": -1.57}, (0.2865, 0.078, 0.6731), (1, 0, 0)),
    ],
)
def test_palm_pose_reproduces_the_derived_hsr_facts(hsr, joints, palm_position, palm_z):
    X_WP = hsr.frame_pose(planning_q(hsr, **joints), "hand_palm_link")
    np.testing.assert_allclose(X_WP[:3, 3], palm_position, atol=1e-4)
    np.testing.assert_allclose(X_WP[:3, 2], palm_z, atol=1e-3)


@pytest.mark.parametrize("arm_lift", [0.0, 0.2, 0.69])
def test_torso_and_head_rise_by_half_the_arm_lift(hsr, arm_lift):
    q = planning_q(hsr, arm_lift_joint=arm_lift)
    assert hsr.full_joint_values(q)["torso_lift_joint"] == pytest.approx(0.5 * arm_lift, abs=1e-12)
    assert hsr.frame_pose(q, "torso_lift_link")[2, 3] == pytest.approx(0.752 + 0.5 * arm_lift, abs=1e-12)
    assert hsr.frame_pose(q, "head_tilt_link")[2, 3] == pytest.approx(0.752 + 0.5 * arm_lift, abs=1e-12)
    assert hsr.frame_pose(q, "arm_lift_link")[2, 3] == pytest.approx(0.340 + arm_lift, abs=1e-12)


def test_yaw_joint_rotates_the_base_frame_about_z(hsr):
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = random_configuration(hsr, rng)
        x, y, yaw = q[:3]
        X_WB = hsr.frame_pose(q, "base_footprint")
        expected = pose((x, y, 0.0), (0.0, 0.0, yaw))
        np.testing.assert_allclose(X_WB, expected, atol=1e-12)
        # the arm rides along: the palm in the base frame does not depend on the base pose
        at_origin = q.copy()
        at_origin[:3] = 0.0
        np.testing.assert_allclose(
            X_WB @ hsr.frame_pose(at_origin, "hand_palm_link"), hsr.frame_pose(q, "hand_palm_link"), atol=1e-12
        )


def test_joint_limits_and_velocity_limits_match_hsr_facts(hsr):
    assert hsr.joint_names == ("odom_x", "odom_y", "odom_t", *HSR_POSITION_LIMITS)
    assert hsr.continuous.tolist() == [False, False, True, False, False, False, False, False]
    np.testing.assert_array_equal(hsr.lower[:3], [-10.0, -10.0, -np.inf])
    np.testing.assert_array_equal(hsr.upper[:3], [10.0, 10.0, np.inf])
    np.testing.assert_allclose(hsr.lower[3:], [lo for lo, _ in HSR_POSITION_LIMITS.values()])
    np.testing.assert_allclose(hsr.upper[3:], [hi for _, hi in HSR_POSITION_LIMITS.values()])
    # the model's velocity limits are Toyota's planner limits; the URDF keeps the hardware maxima
    np.testing.assert_allclose(hsr.velocity_limits, [HSR_PLANNER_VELOCITY[n] for n in hsr.joint_names])
    urdf_velocity = [hsr.model.velocityLimit[hsr.model.joints[hsr.model.getJointId(n)].idx_v] for n in hsr.joint_names]
    np.testing.assert_allclose(urdf_velocity, [HSR_HARDWARE_VELOCITY[n] for n in hsr.joint_names])
    for name, limit in HSR_PLANNER_ACCELERATION.items():
        assert hsr.acceleration_limits[hsr.joint_names.index(name)] == pytest.approx(limit)
    for name, (lower, upper) in {
        "torso_lift_joint": (0.0, 0.345),
        "head_pan_joint": (-3.84, 1.75),
        "head_tilt_joint": (-1.57, 0.52),
        "hand_motor_joint": (-0.798, 1.24),
    }.items():
        index_q = hsr.model.joints[hsr.model.getJointId(name)].idx_q
        limits = (hsr.model.lowerPositionLimit[index_q], hsr.model.upperPositionLimit[index_q])
        assert limits == pytest.approx((lower, upper)), name


def test_within_limits_and_clip_use_those_limits(hsr):
    q = planning_q(hsr, arm_lift_joint=0.7)
    assert not hsr.within_limits(q)
    clipped = hsr.clip(q)
    assert clipped[3] == pytest.approx(0.69)
    assert hsr.within_limits(clipped)
    assert hsr.within_limits(planning_q(hsr, odom_t=100.0)), "the yaw is continuous: any angle is within limits"


# ----- Jacobian ----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("frame", ["hand_palm_link", "head_tilt_link", "torso_lift_link", "arm_roll_link"])
def test_frame_jacobian_equals_central_differences_of_fk(hsr, frame):
    rng = np.random.default_rng(11)
    step = 1e-6
    for _ in range(10):
        q = random_configuration(hsr, rng)
        numeric = np.zeros((6, hsr.nq))
        for k in range(hsr.nq):
            dq = np.zeros(hsr.nq)
            dq[k] = step
            X_plus, X_minus = hsr.frame_pose(q + dq, frame), hsr.frame_pose(q - dq, frame)
            numeric[:3, k] = (X_plus[:3, 3] - X_minus[:3, 3]) / (2 * step)
            # world-aligned angular velocity: rotation vector of R(q + h) R(q - h)^T
            numeric[3:, k] = Rotation.from_matrix(X_plus[:3, :3] @ X_minus[:3, :3].T).as_rotvec() / (2 * step)
        np.testing.assert_allclose(hsr.frame_jacobian(q, frame), numeric, atol=1e-6)


def test_head_jacobian_carries_the_mimic_torso_contribution(hsr):
    column = hsr.frame_jacobian(hsr.home, "head_tilt_link")[:, hsr.joint_names.index("arm_lift_joint")]
    np.testing.assert_allclose(column, [0, 0, 0.5, 0, 0, 0], atol=1e-12)


def test_ee_position_and_jacobian_is_the_palm_translation_and_linear_rows(hsr):
    q = random_configuration(hsr, np.random.default_rng(2))
    position, jacobian = hsr.ee_position_and_jacobian(q)
    np.testing.assert_allclose(position, hsr.frame_pose(q, "hand_palm_link")[:3, 3], atol=1e-12)
    np.testing.assert_allclose(jacobian, hsr.frame_jacobian(q, "hand_palm_link")[:3], atol=1e-12)


# ----- configuration space -----------------------------------------------------------------------------------------
def test_yaw_difference_takes_the_short_way_round(hsr):
    q1, q2 = planning_q(hsr, odom_t=3.1), planning_q(hsr, odom_t=-3.1)
    assert hsr.distance(q1, q2) == pytest.approx(2 * math.pi - 6.2, abs=1e-12)
    assert hsr.difference(q1, q2)[2] == pytest.approx(2 * math.pi - 6.2, abs=1e-12)
    assert hsr.difference(q2, q1)[2] == pytest.approx(-(2 * math.pi - 6.2), abs=1e-12)
    # joints with limits never wrap, even when the straight difference exceeds pi
    q3, q4 = planning_q(hsr, arm_roll_joint=-2.0), planning_q(hsr, arm_roll_joint=3.5)
    assert hsr.difference(q3, q4)[5] == pytest.approx(5.5)
    assert hsr.distance(q3, q4) == pytest.approx(5.5)


def test_distance_is_the_euclidean_norm_of_the_difference(hsr):
    rng = np.random.default_rng(8)
    for _ in range(20):
        q1, q2 = random_configuration(hsr, rng), random_configuration(hsr, rng)
        delta = q2 - q1
        delta[2] = math.remainder(delta[2], 2 * math.pi)
        assert hsr.distance(q1, q2) == pytest.approx(float(np.linalg.norm(delta)), abs=1e-12)


def test_interpolation_crosses_yaw_pi_along_the_short_arc(hsr):
    path = hsr.interpolate(planning_q(hsr, odom_t=3.1), planning_q(hsr, odom_t=-3.1), 4)
    assert path.shape == (5, hsr.nq)
    np.testing.assert_allclose(np.diff(path[:, 2]), (2 * math.pi - 6.2) / 4, atol=1e-12)


def test_interpolation_endpoints_are_exact(hsr):
    rng = np.random.default_rng(13)
    for _ in range(200):
        q1, q2 = random_configuration(hsr, rng), random_configuration(hsr, rng)
        path = hsr.interpolate(q1, q2, 7)
        assert path.shape == (8, hsr.nq)
        np.testing.assert_array_equal(path[0], q1)
        # exact on every joint with limits; the yaw may end on q2's angle + 2 k pi (the path stays continuous)
        np.testing.assert_array_equal(path[-1][~hsr.continuous], q2[~hsr.continuous])
        assert abs(math.remainder(path[-1][2] - q2[2], 2 * math.pi)) < 1e-12


# ----- self-collision ----------------------------------------------------------------------------------------------
def test_home_and_zero_postures_are_free_of_self_collision(hsr):
    checker = hsr.collision_checker()
    assert not checker.in_collision(hsr.home)
    assert not checker.in_collision(np.zeros(hsr.nq))


def test_hand_folded_into_the_base_reports_the_hand_base_pairs(hsr, hsr_bullet):
    checker = hsr.collision_checker()
    # arm swung forward and down, wrist folded back: the fingers dig into the wheel disc
    q = planning_q(hsr, arm_lift_joint=0.1, arm_flex_joint=-2.4, wrist_flex_joint=-1.92)
    assert checker.in_collision(q)
    reported = link_pairs(checker.colliding_pairs(q), geometry_links(hsr))
    assert frozenset(("base_link", "hand_l_finger_link")) in reported
    hsr_bullet.set_joints(hsr.full_joint_values(q))
    penetrating = {
        frozenset((a, b)) for a, b, _ in hsr_bullet.self_penetrations([tuple(pair) for pair in reported], depth=0.0)
    }
    assert penetrating == reported, "every pair coal reports must interpenetrate in pybullet as well"
    distance, pair = checker.min_distance(q)
    assert distance < 0 and frozenset(geometry_links(hsr)[g] for g in pair) in reported


@pytest.mark.parametrize(
    "joints, gripper, pair",
    [
        ({}, -0.15, ("hand_l_finger_link", "hand_r_finger_link")),  # fingers closed past each other
        (
            {"arm_lift_joint": 0.3, "arm_flex_joint": -1.57, "wrist_flex_joint": 1.22},
            None,
            ("arm_roll_link", "wrist_roll_link"),
        ),  # wrist bent fully
    ],
)
def test_ignored_pairs_are_ignored_although_they_overlap(hsr, hsr_bullet, joints, gripper, pair):
    q = hsr.home.copy()
    for name, value in joints.items():
        q[hsr.joint_names.index(name)] = value
    hsr_bullet.set_joints(hsr.full_joint_values(q, gripper))
    assert hsr_bullet.link_pair_distance(*pair, max_distance=0.05) < 0, "the pair must really overlap here"
    assert not hsr.collision_checker().in_collision(q, gripper)
    without_ignore_list = RobotModel(dataclasses.replace(hsr.config, ignore_pairs=()))
    reported = link_pairs(without_ignore_list.collision_checker().colliding_pairs(q, gripper), geometry_links(hsr))
    assert reported == {frozenset(pair)}


def test_adjacent_links_are_never_checked(hsr, hsr_bullet):
    # the shoulder box and the arm's lower sphere overlap at every posture: parent and child links
    hsr_bullet.set_joints(hsr.full_joint_values(hsr.home))
    assert hsr_bullet.link_pair_distance("arm_lift_link", "arm_flex_link", max_distance=0.05) < 0
    without_ignore_list = RobotModel(dataclasses.replace(hsr.config, ignore_pairs=()))
    assert without_ignore_list.collision_checker().colliding_pairs(hsr.home) == []


# ----- robot vs world: coal against Bullet -------------------------------------------------------------------------
def test_coal_and_pybullet_agree_on_collisions_near_obstacles(hsr, fresh_hsr_bullet):
    bullet = fresh_hsr_bullet
    world = [
        box("table", (0.6, 1.2, 0.7), pose((0.75, 0.1, 0.35), (0, 0, 0.3))),
        cylinder("post", 0.08, 1.2, pose((0.0, -0.55, 0.6), (0.4, 0, 0))),
    ]
    obstacles = [bullet.add_obstacle(item) for item in world]
    checker = hsr.collision_checker(world, self_collision=False)
    rng = np.random.default_rng(77)
    coal_distance, bullet_distance = [], []
    for _ in range(1000):
        q = random_configuration(hsr, rng)
        q[:2] = rng.uniform([-0.1, -0.25], [0.35, 0.25])  # base within a hand's length of both obstacles
        coal_distance.append(checker.min_distance(q)[0])
        assert checker.in_collision(q) == (coal_distance[-1] < 0)
        bullet.set_joints(hsr.full_joint_values(q))
        bullet_distance.append(bullet.world_distance(obstacles, max_distance=0.05))
    coal_distance, bullet_distance = np.array(coal_distance), np.array(bullet_distance)
    coal_hit, bullet_hit = coal_distance < 0, bullet_distance < 0
    agreement = float(np.mean(coal_hit == bullet_hit))
    # near contact both engines measure the same distance; deep penetration depths are not compared (the two
    # penetration-depth algorithms differed by up to 9 cm at 10 cm depth)
    near_contact = np.isfinite(bullet_distance) & (np.abs(coal_distance) < 0.01)
    print(
        f"coal/pybullet collision agreement {agreement:.1%} over {len(coal_hit)} samples "
        f"({coal_hit.mean():.0%} colliding); within 1 cm of contact ({near_contact.sum()} samples) the distances "
        f"differ by at most {np.max(np.abs(coal_distance - bullet_distance)[near_contact]) * 1e3:.2f} mm"
    )
    assert 0.2 < coal_hit.mean() < 0.8, "the samples must exercise both outcomes"
    assert agreement >= 0.98
    assert np.all(np.abs(coal_distance[coal_hit != bullet_hit]) <= CONTACT_TOLERANCE)
    assert near_contact.sum() > 50
    np.testing.assert_allclose(coal_distance[near_contact], bullet_distance[near_contact], atol=CONTACT_TOLERANCE)


# ----- second robot ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pr2() -> RobotModel:
    return load_robot(PR2_CONFIG)


def test_pr2_loads_through_the_same_code_path_with_a_planar_base(pr2):
    assert pr2.nq == 3 + 8
    assert pr2.joint_names[:3] == ("base_x", "base_y", "base_theta")
    assert pr2.continuous[2] and not pr2.continuous[:2].any()
    q = np.zeros(pr2.nq)
    q[:3] = (1.0, -0.5, math.pi / 2)
    np.testing.assert_allclose(
        pr2.frame_pose(q, "base_footprint"), pose((1.0, -0.5, 0), (0, 0, math.pi / 2)), atol=1e-12
    )
    # HSR_FACTS.md: the shoulders sit at y +-0.188 in the base frame
    assert pr2.frame_pose(np.zeros(pr2.nq), "r_shoulder_pan_link")[1, 3] == pytest.approx(-0.188, abs=1e-6)


@pytest.fixture
def pr2_bullet(pr2, tmp_path):
    bullet = load_in_pybullet(pr2, tmp_path)
    yield bullet
    bullet.close()


def test_pr2_fk_matches_pybullet_at_50_random_configurations(pr2, pr2_bullet):
    rng = np.random.default_rng(31)
    for _ in range(50):
        q = random_configuration(pr2, rng)
        pr2_bullet.set_joints(pr2.full_joint_values(q))
        X_WP_bullet, X_WP = pr2_bullet.link_pose("r_gripper_palm_link"), pr2.frame_pose(q, "r_gripper_palm_link")
        np.testing.assert_allclose(X_WP[:3, 3], X_WP_bullet[:3, 3], atol=FK_TOLERANCE)
        assert rotation_angle(X_WP[:3, :3], X_WP_bullet[:3, :3]) < FK_TOLERANCE


# ----- malformed robot configs -------------------------------------------------------------------------------------
def write_hsr_config(directory: Path, **changes) -> Path:
    """hsrb.yaml with some fields replaced (a value of None deletes the field); the URDF path made absolute."""
    return write_robot_config(HSRB_CONFIG, directory, **changes)


def test_missing_field_raises_config_error_naming_file_and_field(tmp_path):
    path = write_hsr_config(tmp_path, arm_joints=None)
    with pytest.raises(ConfigError, match="arm_joints") as error:
        load_robot(path)
    assert str(path) in str(error.value)


def test_unknown_arm_joint_raises_config_error_naming_file_and_joint(tmp_path):
    arm = ["arm_lift_joint", "arm_flex_joint", "elbow_joint", "wrist_flex_joint", "wrist_roll_joint"]
    path = write_hsr_config(tmp_path, arm_joints=arm)
    with pytest.raises(ConfigError, match="elbow_joint") as error:
        load_robot(path)
    assert str(path) in str(error.value)


def test_missing_urdf_raises_config_error_naming_config_and_urdf(tmp_path):
    path = write_hsr_config(tmp_path, urdf="no_such_dir/hsrb.urdf")
    with pytest.raises(ConfigError, match="no_such_dir") as error:
        load_robot(path)
    assert str(path) in str(error.value)


def test_missing_config_file_raises_config_error(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_robot(tmp_path / "absent.yaml")


@pytest.mark.parametrize(
    "changes, named",
    [
        pytest.param({"planar_base": {"joints": ["odom_x", "odom_y"]}}, "planar_base.joints", id="two-base-joints"),
        pytest.param({"gripper": {"joint": "claw_joint"}}, "claw_joint", id="unknown-gripper-joint"),
        pytest.param({"fixed_joint_values": {"neck_joint": 0.1}}, "neck_joint", id="unknown-fixed-joint"),
        pytest.param({"end_effector_frame": "tool0"}, "tool0", id="unknown-end-effector-frame"),
        pytest.param({"home": {"elbow_joint": 0.3}}, "elbow_joint", id="unknown-home-joint"),
        pytest.param({"velocity_limits": {"elbow_joint": 1.0}}, "elbow_joint", id="unknown-velocity-limit-joint"),
        pytest.param(
            {"acceleration_limits": {"elbow_joint": 1.0}}, "elbow_joint", id="unknown-acceleration-limit-joint"
        ),
        pytest.param({"ignore_collision_pairs": [["base_link", "wing_link"]]}, "wing_link", id="unknown-ignored-link"),
        pytest.param({"velocity_limits": {"arm_lift_joint": -0.15}}, "arm_lift_joint", id="negative-velocity-limit"),
    ],
)
def test_bad_names_and_values_raise_config_error_naming_file_and_culprit(tmp_path, changes, named):
    path = write_hsr_config(tmp_path, **changes)
    with pytest.raises(ConfigError, match=named) as error:
        load_robot(path)
    assert str(path) in str(error.value)
