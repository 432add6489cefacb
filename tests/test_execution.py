"""Plan execution logic without ROS: checking and splitting a plan, the desired state over time, tracking errors and
the decision to succeed, abort or cancel, driven by synthetic feedback streams (the node over DDS is tested in
test_executor_node.py)."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rlgp_core.errors import ConfigError, QueryError
from rlgp_planner.execution import (
    ARM_JOINTS,
    BASE_JOINTS,
    GRIPPER_JOINT,
    ExecutionMonitor,
    FeedbackCache,
    JointGroups,
    MonitorSettings,
    RobotState,
    StartSpeeds,
    Status,
    Tolerances,
    build_execution_plan,
    hold_state,
    split_plan,
    tracking_errors,
    wrap_angle,
    yaw_from_quaternion,
)

GROUPS = JointGroups()
NAMES = list(BASE_JOINTS + ARM_JOINTS + (GRIPPER_JOINT,))
RATE = 50.0  # Hz of the synthetic feedback and of the monitor's updates


def straight_plan(duration: float = 2.0, steps: int = 4, yaw_end: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Times and rows (NAMES order) of a plan moving every joint linearly from 0: base 0.4 m along x, arm joints
    0.4 rad (arm_lift 0.2 m), the gripper from open 1.2 to closed -0.05."""
    times = np.linspace(0.0, duration, steps + 1)
    end = np.array([0.4, 0.0, yaw_end, 0.2, -0.4, 0.4, -0.4, 0.4, -0.05])
    start = np.zeros(9)
    start[-1] = 1.2
    return times, np.array([start + (end - start) * s for s in np.linspace(0.0, 1.0, steps + 1)])


def state_from_row(row: np.ndarray) -> RobotState:
    return RobotState(row[:3].copy(), row[3:8].copy(), float(row[8]))


def lerp_row(times: np.ndarray, rows: np.ndarray, t: float) -> np.ndarray:
    """Independent piecewise-linear interpolation, held at the ends."""
    if t <= times[0]:
        return rows[0]
    if t >= times[-1]:
        return rows[-1]
    k = int(np.searchsorted(times, t, side="right")) - 1
    s = (t - times[k]) / (times[k + 1] - times[k])
    return rows[k] + s * (rows[k + 1] - rows[k])


def run(
    monitor: ExecutionMonitor,
    robot: Callable[[float], RobotState | None],
    odometry_until: float = math.inf,
    joint_states_until: float = math.inf,
    stop: float = 30.0,
) -> list[tuple[float, float, float]]:
    """Feeds the monitor at RATE: the robot's state at plan time t (None: the robot says nothing), odometry and
    joint states published only up to the given plan times, unstamped (taken when received). Returns
    (t, progress, tracking_error) per update."""
    feedback = FeedbackCache(
        monitor.plan.groups, monitor.settings.tolerances.max_gripper_error is not None, odometry_topic="/odom"
    )
    history = []
    now = monitor.accepted_time
    while monitor.status is Status.RUNNING and now - monitor.start_time < stop:
        t = now - monitor.start_time
        state = robot(t)
        if state is not None:
            if t <= odometry_until:
                feedback.on_odometry(*state.base, received=now)
            if t <= joint_states_until:
                names = list(ARM_JOINTS) + [GRIPPER_JOINT, "head_pan_joint"]
                positions = list(state.arm) + [state.gripper if state.gripper is not None else math.nan, 0.3]
                feedback.on_joint_state(names, positions, received=now)
        monitor.update(now, feedback)
        history.append((t, monitor.progress, monitor.tracking_error))
        now += 1.0 / RATE
    return history


def monitor_for(
    times: np.ndarray, rows: np.ndarray, settings: MonitorSettings = MonitorSettings(), start_delay: float = 0.2
) -> ExecutionMonitor:
    plan = build_execution_plan(NAMES, times, rows)
    accepted = 100.0  # any clock: only differences count
    return ExecutionMonitor(plan, settings, accepted + start_delay, accepted)


# ----- checking and splitting ------------------------------------------------------------------------------------
def test_split_puts_each_joint_in_its_controller_stream_on_one_time_grid():
    times, rows = straight_plan()
    shuffled = [NAMES[k] for k in (8, 4, 0, 7, 2, 3, 1, 6, 5)]
    plan = build_execution_plan(shuffled, times, rows[:, [8, 4, 0, 7, 2, 3, 1, 6, 5]])
    streams = {stream.group: stream for stream in split_plan(plan)}
    assert list(streams) == ["base", "arm", "gripper"]
    assert streams["base"].joint_names == BASE_JOINTS and streams["arm"].joint_names == ARM_JOINTS
    assert streams["gripper"].joint_names == (GRIPPER_JOINT,)
    for stream in streams.values():
        np.testing.assert_array_equal(stream.times, times)
    np.testing.assert_allclose(streams["base"].positions, rows[:, :3])
    np.testing.assert_allclose(streams["arm"].positions, rows[:, 3:8])
    np.testing.assert_allclose(streams["gripper"].positions[:, 0], rows[:, 8])


def test_a_plan_without_gripper_gives_base_and_arm_streams_only():
    times, rows = straight_plan()
    plan = build_execution_plan(NAMES[:8], times, rows[:, :8])
    assert [stream.group for stream in split_plan(plan)] == ["base", "arm"]
    assert plan.desired_at(1.0).gripper is None


def test_repeated_points_are_dropped_and_times_stay_strictly_increasing():
    times, rows = straight_plan(steps=3)
    # every point twice (zero-length segments), plus one repeat within a microsecond
    doubled_times = np.repeat(times, 2)
    doubled_times[3] += 5e-7
    plan = build_execution_plan(NAMES, doubled_times, np.repeat(rows, 2, axis=0))
    np.testing.assert_array_equal(plan.times, times)
    np.testing.assert_allclose(plan.positions, rows)
    assert np.all(np.diff(plan.times) > 0)


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda n, t, r: (n, t[:0], r[:0]), ["no points"]),
        (lambda n, t, r: (n, t, r.__setitem__((2, 4), math.nan) or r), ["point 2", "arm_flex_joint", "non-finite"]),
        (lambda n, t, r: (n, t.__setitem__(1, math.inf) or t, r), ["point 1", "finite"]),
        (lambda n, t, r: (n, t.__setitem__(2, t[1] - 0.1) or t, r), ["point 2", "increase"]),
        (lambda n, t, r: (n, t.__setitem__(2, t[1]) or t, r), ["point 2", "jump"]),
        (lambda n, t, r: (n, t - 1.0, r), ["point 0", ">= 0"]),
        (lambda n, t, r: (n[:2] + n[3:], t, r[:, [0, 1, 3, 4, 5, 6, 7, 8]]), ["lack", "odom_t"]),
        (lambda n, t, r: (n[:8] + ["head_pan_joint"], t, r), ["unknown", "head_pan_joint"]),
        (lambda n, t, r: (n[:8] + ["odom_x"], t, r), ["repeat", "odom_x"]),
        (lambda n, t, r: (n, t, r[:, :8]), ["point 0", "8 positions", "9 joints"]),
    ],
)
def test_malformed_plans_are_refused_with_what_is_wrong(change, words):
    times, rows = straight_plan()
    names, times, rows = change(list(NAMES), times.copy(), rows.copy())
    with pytest.raises(QueryError) as caught:
        build_execution_plan(names, times, rows)
    for word in words:
        assert word in str(caught.value)


def test_bad_joint_groups_and_thresholds_are_config_errors():
    with pytest.raises(ConfigError, match="3 joints"):
        JointGroups(base=("odom_x", "odom_y"))
    with pytest.raises(ConfigError, match="distinct"):
        JointGroups(gripper="odom_x")
    with pytest.raises(ConfigError, match="max_arm_error"):
        Tolerances(max_arm_error=-0.1)
    with pytest.raises(ConfigError, match="joint_state_timeout"):
        MonitorSettings(joint_state_timeout=math.nan)


# ----- desired state and errors ----------------------------------------------------------------------------------
def test_desired_state_interpolates_linearly_and_holds_the_ends():
    rng = np.random.default_rng(7)
    times = np.cumsum(rng.uniform(0.1, 0.8, 6))
    rows = rng.uniform(-1.0, 1.0, (6, 9))
    plan = build_execution_plan(NAMES, times, rows)
    for t in [-1.0, *rng.uniform(times[0], times[-1], 20), times[-1] + 3.0]:
        desired = plan.desired_at(t)
        expected = lerp_row(times, rows, t)
        np.testing.assert_allclose(np.concatenate([desired.base, desired.arm, [desired.gripper]]), expected, atol=1e-12)


def test_an_unwrapped_yaw_is_interpolated_unwrapped_and_compared_wrapped():
    times = np.array([0.0, 1.0])
    rows = np.zeros((2, 9))
    rows[:, 2] = [3.0, 3.5]  # beyond +pi: continuous along the plan
    plan = build_execution_plan(NAMES, times, rows)
    desired = plan.desired_at(0.5)
    assert desired.base[2] == pytest.approx(3.25)
    measured = RobotState(np.array([0.0, 0.0, 3.25 - 2 * math.pi]), np.zeros(5), 0.0)  # odometry's (-pi, pi]
    assert tracking_errors(desired, measured, GROUPS).base_yaw == pytest.approx(0.0, abs=1e-12)
    across = RobotState(np.array([0.0, 0.0, -3.1]), np.zeros(5), None)
    errors = tracking_errors(RobotState(np.array([0.0, 0.0, 3.1]), np.zeros(5), None), across, GROUPS)
    assert errors.base_yaw == pytest.approx(2 * math.pi - 6.2)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi) and wrap_angle(7.0) == pytest.approx(7.0 - 2 * math.pi)


def test_tracking_errors_per_group():
    desired = RobotState(np.array([1.0, 2.0, 0.5]), np.array([0.1, -0.5, 0.0, -1.0, 0.3]), -0.05)
    measured = RobotState(np.array([1.3, 2.4, 0.2]), np.array([0.1, -0.5, 0.2, -1.35, 0.3]), 0.25)
    errors = tracking_errors(desired, measured, GROUPS)
    assert errors.base_xy == pytest.approx(0.5)  # 0.3-0.4-0.5 triangle
    assert errors.base_yaw == pytest.approx(0.3)
    assert errors.arm == pytest.approx(0.35) and errors.arm_joint == "wrist_flex_joint"
    assert errors.gripper == pytest.approx(0.3)
    assert errors.largest(Tolerances()) == pytest.approx(0.5)
    assert "base position error 0.500 m > max_base_error 0.150 m" == errors.violation(Tolerances())
    loose_base = Tolerances(max_base_error=1.0, max_yaw_error=0.31)
    assert errors.violation(loose_base) == "arm error 0.350 at wrist_flex_joint > max_arm_error 0.250"
    loose_arm = Tolerances(max_base_error=1.0, max_yaw_error=0.31, max_arm_error=0.4)
    assert errors.violation(loose_arm) is None  # the gripper is not checked
    assert "gripper error 0.300" in errors.violation(Tolerances(1.0, 0.31, 0.4, max_gripper_error=0.2))


def test_yaw_from_quaternion_matches_scipy():
    rng = np.random.default_rng(3)
    for yaw in rng.uniform(-math.pi, math.pi, 10):
        x, y, z, w = Rotation.from_euler("z", yaw).as_quat()
        assert yaw_from_quaternion(x, y, z, w) == pytest.approx(yaw, abs=1e-12)
    tilted = Rotation.from_euler("ZYX", [1.0, 0.05, -0.03])  # a base on a slightly uneven floor
    R = tilted.as_matrix()
    assert yaw_from_quaternion(*tilted.as_quat()) == pytest.approx(math.atan2(R[1, 0], R[0, 0]), abs=1e-12)


def test_a_plan_starting_later_starts_from_the_measured_state_with_the_nearest_yaw():
    times, rows = straight_plan()
    rows[:, 2] += 2 * math.pi  # the plan's yaw branch is one turn up
    plan = build_execution_plan(NAMES, times + 1.0, rows)
    measured = RobotState(np.array([0.05, -0.02, -0.1]), np.full(5, 0.01), 0.9)
    started = plan.starting_from(measured, Tolerances(), StartSpeeds())
    np.testing.assert_array_equal(started.times, np.concatenate([[0.0], times + 1.0]))
    np.testing.assert_allclose(started.positions[0], [0.05, -0.02, 2 * math.pi - 0.1, *np.full(5, 0.01), 0.9])
    assert started.positions[1:] == pytest.approx(rows)
    at_zero = build_execution_plan(NAMES, times, rows)
    assert at_zero.starting_from(measured, Tolerances(), StartSpeeds()) is at_zero


@pytest.mark.parametrize("first_time", [0.0, 2.0])
def test_a_plan_whose_first_point_is_far_from_the_robot_is_refused_whatever_its_time(first_time):
    """The first point 1.5 m from the measured base: refused at t = 0 and, as it once was not, 2 s later too (the
    executor put the measured state at t = 0 and the base drove 1.5 m in 2 s, 3.75 x its 0.2 m/s limit)."""
    times, rows = straight_plan()
    rows[:, 0] += 1.5
    plan = build_execution_plan(NAMES, times + first_time, rows)
    measured = RobotState(np.zeros(3), np.zeros(5), 0.0)
    with pytest.raises(QueryError, match=r"not at the plan's start.*base position error 1\.500 m > max_base_error"):
        plan.starting_from(measured, Tolerances(), StartSpeeds())


def test_the_move_to_a_later_first_point_keeps_the_start_speeds():
    """0.1 m and 0.2 rad of arm away, the first point 0.1 s after the start: the plan is delayed so that the base
    needs 0.1 / 0.2 = 0.5 s and the arm 0.2 / 0.15 = 1.33 s; every later point keeps its spacing."""
    times, rows = straight_plan()
    plan = build_execution_plan(NAMES, times + 0.1, rows)
    measured = RobotState(np.array([rows[0, 0] - 0.1, rows[0, 1], rows[0, 2]]), rows[0, 3:8] + [0.2, 0, 0, 0, 0], 0.0)
    started = plan.starting_from(measured, Tolerances(), StartSpeeds())
    assert started.times[1] == pytest.approx(0.2 / 0.15)
    np.testing.assert_allclose(np.diff(started.times[1:]), np.diff(times))
    implied = np.abs(started.positions[1] - started.positions[0]) / started.times[1]
    assert implied[0] <= 0.2 + 1e-9 and np.all(implied[3:8] <= 0.15 + 1e-9)


def test_hold_keeps_the_measured_pose_near_the_commanded_yaw_and_the_gripper_command():
    desired = RobotState(np.array([1.0, 0.0, 2 * math.pi + 0.2]), np.zeros(5), -0.05)
    measured = RobotState(np.array([0.9, 0.1, 0.25]), np.full(5, 0.2), 0.3)  # closed on an object: 0.3
    hold = hold_state(desired, measured)
    np.testing.assert_allclose(hold.base, [0.9, 0.1, 2 * math.pi + 0.25])
    np.testing.assert_allclose(hold.arm, measured.arm)
    assert hold.gripper == -0.05


def test_feedback_takes_joints_by_name_and_ignores_others_and_nan():
    feedback = FeedbackCache(GROUPS, track_gripper=False)
    assert feedback.measured() is None
    feedback.on_odometry(1.0, 2.0, 0.3, received=0.0)
    reversed_arm = list(reversed(ARM_JOINTS))
    feedback.on_joint_state(["head_tilt_joint", *reversed_arm], [9.0, 0.5, 0.4, 0.3, 0.2, 0.1], received=0.0)
    feedback.on_joint_state(["arm_flex_joint", GRIPPER_JOINT], [math.nan, 0.8], received=0.1)
    measured = feedback.measured()
    np.testing.assert_allclose(measured.arm, [0.1, 0.2, 0.3, 0.4, 0.5])
    np.testing.assert_allclose(measured.base, [1.0, 2.0, 0.3])
    assert measured.gripper == 0.8


# ----- the decision logic ----------------------------------------------------------------------------------------
def test_a_well_tracked_plan_succeeds_after_its_end_and_settle_time():
    times, rows = straight_plan(duration=2.0)
    monitor = monitor_for(times, rows)
    lag = 0.05  # the robot follows 50 ms late: a small, known error
    history = run(monitor, lambda t: state_from_row(lerp_row(times, rows, t - lag)))
    assert monitor.status is Status.SUCCEEDED, monitor.message
    finished = history[-1][0]
    settle = monitor.settings.settle_time
    assert 2.0 + settle - 1e-9 <= finished <= 2.0 + lag + settle + 2.0 / RATE
    progress = [p for _, p, _ in history]
    assert progress == sorted(progress) and progress[-1] == 1.0
    # largest error: the fastest checked joint x lag: the yaw (0.5 rad in 2 s; the gripper's 1.25 rad is not checked)
    assert monitor.max_tracking_error == pytest.approx(0.5 / 2.0 * lag, rel=1e-6)
    assert "executed" in monitor.message


@pytest.mark.parametrize("stamp_offset, compared_at_stamp", [(0.0, True), (0.6, False), (-0.3, False)])
def test_measurements_are_compared_with_the_plan_when_they_were_taken(stamp_offset, compared_at_stamp):
    """Feedback arriving 0.2 s late is no tracking error when its stamps say when it was taken; a stamp that cannot
    be on the executor's clock (older than MAX_STAMP_DELAY or in the future) falls back to the arrival time."""
    times, rows = straight_plan(duration=2.0)
    monitor = monitor_for(times, rows)
    late = 0.2
    feedback = FeedbackCache(GROUPS, track_gripper=False)
    t = 1.0
    now = monitor.start_time + t
    state = state_from_row(lerp_row(times, rows, t - late))
    feedback.on_odometry(*state.base, received=now, stamp=now - late - stamp_offset)
    feedback.on_joint_state(ARM_JOINTS, state.arm, received=now, stamp=now - late - stamp_offset)
    monitor.update(now, feedback)
    # without stamps: the error of a 0.2 s lag, led by the yaw (0.25 rad/s)
    assert monitor.tracking_error == pytest.approx(0.0 if compared_at_stamp else 0.25 * late, abs=1e-9)


def test_a_frozen_arm_joint_aborts_when_its_error_passes_the_threshold():
    times, rows = straight_plan(duration=4.0, steps=2)
    rows[:, 4] = [0.0, -1.0, -2.0]  # arm_flex_joint at 0.5 rad/s
    monitor = monitor_for(times, rows)
    freeze = 1.0

    def robot(t: float) -> RobotState:
        state = state_from_row(lerp_row(times, rows, t))
        state.arm[1] = lerp_row(times, rows, min(t, freeze))[4]
        return state

    history = run(monitor, robot)
    assert monitor.status is Status.ABORTED
    for words in ("tracking error", "arm error", "arm_flex_joint", "max_arm_error 0.250"):
        assert words in monitor.message
    crossing = freeze + 0.25 / 0.5  # error = 0.5 rad/s x (t - freeze)
    assert crossing < history[-1][0] <= crossing + 1.5 / RATE


def test_a_base_that_falls_behind_aborts_naming_the_base():
    times, rows = straight_plan(duration=2.0)
    rows[:, 0] *= 2.0  # 0.8 m in 2 s
    monitor = monitor_for(times, rows)
    history = run(monitor, lambda t: state_from_row(lerp_row(times, rows, t) * np.r_[0.5, np.ones(8)]))
    assert monitor.status is Status.ABORTED
    assert "base position error" in monitor.message and "max_base_error 0.150 m" in monitor.message
    assert history[-1][0] == pytest.approx(0.15 / 0.2, abs=1.5 / RATE)  # lag = 0.4 m/s x t / 2


def test_a_base_that_does_not_turn_aborts_on_yaw():
    times, rows = straight_plan(duration=2.0, yaw_end=1.0)
    monitor = monitor_for(times, rows)
    run(monitor, lambda t: state_from_row(lerp_row(times, rows, t) * np.r_[1.0, 1.0, 0.0, np.ones(6)]))
    assert monitor.status is Status.ABORTED and "base yaw error" in monitor.message
    assert "max_yaw_error 0.300 rad" in monitor.message


@pytest.mark.parametrize(
    "silent, words",
    [
        (
            "joint_states",
            ["no joint states for", "arm_lift_joint", "/joint_states", "odometry on /odom last received 0.0"],
        ),
        ("odometry", ["no odometry on /odom", "joint states on /joint_states last received 0.0"]),
    ],
)
def test_silent_feedback_aborts_after_joint_state_timeout(silent, words):
    times, rows = straight_plan(duration=3.0)
    monitor = monitor_for(times, rows)
    silence = {"joint_states_until": 1.0} if silent == "joint_states" else {"odometry_until": 1.0}
    history = run(monitor, lambda t: state_from_row(lerp_row(times, rows, t)), **silence)
    assert monitor.status is Status.ABORTED
    for word in words + ["joint_state_timeout 0.50 s", "feedback lost"]:
        assert word in monitor.message
    assert 1.5 < history[-1][0] <= 1.5 + 1.5 / RATE


def test_feedback_never_heard_aborts_saying_so():
    times, rows = straight_plan()
    monitor = monitor_for(times, rows, start_delay=1.0)
    history = run(monitor, lambda t: None)
    assert monitor.status is Status.ABORTED and "received" in monitor.message and "odometry" in monitor.message
    waited = history[-1][0] + 1.0
    assert 0.5 < waited <= 0.5 + 1.5 / RATE


def test_a_robot_short_of_the_goal_times_out_after_duration_plus_margin():
    times, rows = straight_plan(duration=2.0)
    settings = MonitorSettings(timeout_margin=1.0)
    monitor = monitor_for(times, rows, settings)
    short = rows[-1].copy()
    short[6] += 0.3  # wrist_flex stuck 0.3 rad short at the end

    def robot(t: float) -> RobotState:
        return state_from_row(lerp_row(times, rows, t) if t < 2.0 else short)

    history = run(monitor, robot)
    assert monitor.status is Status.ABORTED
    for word in ("timeout", "duration 2.00 s + timeout_margin 1.00 s = 3.00 s", "wrist_flex_joint"):
        assert word in monitor.message
    assert 3.0 < history[-1][0] <= 3.0 + 1.5 / RATE


def test_a_robot_that_arrives_late_within_the_margin_succeeds():
    times, rows = straight_plan(duration=2.0)
    short = rows[-1].copy()
    short[6] += 0.3

    def robot(t: float) -> RobotState:  # stuck after the end for 1 s, then there
        return state_from_row(lerp_row(times, rows, t) if t < 2.0 or t > 3.0 else short)

    monitor = monitor_for(times, rows)
    history = run(monitor, robot)
    assert monitor.status is Status.SUCCEEDED
    assert history[-1][0] >= 3.0 + monitor.settings.settle_time - 1e-9


def test_a_robot_away_from_the_start_aborts_before_the_start():
    times, rows = straight_plan()
    monitor = monitor_for(times, rows)
    run(monitor, lambda t: state_from_row(rows[0] + np.r_[0.5, np.zeros(8)]))
    assert monitor.status is Status.ABORTED and "not at the plan's start" in monitor.message
    assert monitor.time_from_start == 0.0


def test_the_gripper_is_checked_only_when_asked():
    times, rows = straight_plan(duration=1.0)

    def grasping(t: float) -> RobotState:
        row = lerp_row(times, rows, t)
        return RobotState(row[:3], row[3:8], max(row[8], 0.3))  # the object stops the fingers at 0.3

    unchecked = monitor_for(times, rows)
    run(unchecked, grasping)
    assert unchecked.status is Status.SUCCEEDED
    checked = monitor_for(times, rows, MonitorSettings(Tolerances(max_gripper_error=0.25)))
    run(checked, grasping)
    assert checked.status is Status.ABORTED and "gripper error" in checked.message


def test_cancel_ends_the_execution_and_later_updates_change_nothing():
    times, rows = straight_plan()
    monitor = monitor_for(times, rows)
    feedback = FeedbackCache(GROUPS, track_gripper=False)
    state = state_from_row(rows[0])
    feedback.on_odometry(*state.base, received=monitor.start_time + 0.5)
    feedback.on_joint_state(ARM_JOINTS, state.arm, received=monitor.start_time + 0.5)
    assert monitor.cancel(monitor.start_time + 0.5) is Status.CANCELLED
    assert "cancelled at t = 0.50 s of 2.00 s" == monitor.message
    assert monitor.update(monitor.start_time + 5.0, feedback) is Status.CANCELLED
    assert monitor.abort("late") is Status.CANCELLED and monitor.message.startswith("cancelled")
