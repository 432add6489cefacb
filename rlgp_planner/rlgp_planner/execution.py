"""Executing a whole-body plan on the HSR's three trajectory controllers, without ROS.

A plan (joint names, times from start, one row of positions per time) is checked and cleaned once
(`build_execution_plan`), split into the base / arm / gripper streams on one shared time grid (`split_plan`), so that
the three controllers, started with one header stamp, move in step. While it runs, an `ExecutionMonitor` compares the
desired state (`ExecutionPlan.desired_at`) with the measured one (`FeedbackCache`: base from odometry, arm and gripper
from joint states by name) and decides: running -> succeeded | aborted | cancelled. executor_node.py turns messages
into these values and back.
"""

from __future__ import annotations

import enum
import math
import threading
from dataclasses import dataclass, field
from typing import Sequence, overload

import numpy as np
from numpy.typing import ArrayLike

from rlgp_core.errors import ConfigError, QueryError

BASE_JOINTS = ("odom_x", "odom_y", "odom_t")
ARM_JOINTS = ("arm_lift_joint", "arm_flex_joint", "arm_roll_joint", "wrist_flex_joint", "wrist_roll_joint")
GRIPPER_JOINT = "hand_motor_joint"
SAME_INSTANT = 1e-6  # s: points closer in time than this are at one instant
SAME_POSITION = 1e-9  # rad or m: a point this close to the one before at the same instant repeats it
MAX_STAMP_DELAY = 0.5  # s: a header stamp older than this at arrival, or from the future, is a clock offset


def wrap_angle(angle: float) -> float:
    """The same angle in (-pi, pi]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


@dataclass(frozen=True)
class JointGroups:
    """Joint names of the three controllers; the base's are x, y, yaw in this order."""

    base: tuple[str, ...] = BASE_JOINTS
    arm: tuple[str, ...] = ARM_JOINTS
    gripper: str = GRIPPER_JOINT

    def __post_init__(self) -> None:
        object.__setattr__(self, "base", tuple(self.base))
        object.__setattr__(self, "arm", tuple(self.arm))
        if len(self.base) != 3:
            raise ConfigError(f"base_joints must name 3 joints (x, y, yaw), got {list(self.base)}")
        if not self.arm:
            raise ConfigError("arm_joints must name at least one joint")
        names = [*self.base, *self.arm, self.gripper]
        if any(not isinstance(name, str) or not name for name in names):
            raise ConfigError(f"joint names must be non-empty strings, got {names}")
        if len(set(names)) != len(names):
            raise ConfigError(f"base_joints, arm_joints and gripper_joint must be distinct, got {names}")

    @property
    def planning(self) -> tuple[str, ...]:
        return self.base + self.arm


@dataclass(frozen=True)
class RobotState:
    """Base pose (x, y, yaw), arm joint positions in JointGroups.arm order, gripper position (None: unknown)."""

    base: np.ndarray
    arm: np.ndarray
    gripper: float | None = None


@dataclass(frozen=True, eq=False)
class ExecutionPlan:
    """A checked plan: `times` strictly increasing from >= 0; `positions` columns in the order of `joint_names`
    (base, arm, then the gripper when the plan commands it). The base yaw may be unwrapped (continuous beyond +-pi)."""

    groups: JointGroups
    times: np.ndarray
    positions: np.ndarray
    has_gripper: bool

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.groups.planning + ((self.groups.gripper,) if self.has_gripper else ())

    @property
    def duration(self) -> float:
        """Seconds from the shared start stamp to the last point."""
        return float(self.times[-1])

    def state(self, row: np.ndarray) -> RobotState:
        arm_end = 3 + len(self.groups.arm)
        return RobotState(row[:3].copy(), row[3:arm_end].copy(), float(row[arm_end]) if self.has_gripper else None)

    def desired_at(self, t: float) -> RobotState:
        """Linear interpolation between the points (as the controllers do); before the first and after the last
        point, that point."""
        row = np.array([np.interp(t, self.times, column) for column in self.positions.T])
        return self.state(row)

    def starting_from(self, measured: RobotState, tolerances: Tolerances, speeds: StartSpeeds) -> ExecutionPlan:
        """The plan as the controllers run it: when the first point lies after the start stamp, a controller moves
        there from where it is, so the measured state becomes the point at t = 0 (its yaw taken nearest the plan's
        first yaw, so that the motion does not turn a full circle; an unmeasured gripper keeps the first command),
        and the plan is delayed where that move would be faster than `speeds` allow.

        Raises QueryError when the first point is beyond `tolerances` of the measured state, whatever its time: a
        plan that begins elsewhere was made for another start (once accepted when its first point came 2 s after the
        start stamp, and the base drove 1.5 m at 0.75 m/s into the tracking abort)."""
        first = self.positions[0]
        errors = tracking_errors(self.state(first), measured, self.groups)
        violation = errors.violation(tolerances)
        if violation is not None:
            raise QueryError(
                f"plan: the robot is not at the plan's start (its first point, at t = "
                f"{self.times[0]:.2f} s): {violation}"
            )
        if self.times[0] <= SAME_INSTANT:
            return self
        yaw = first[2] - wrap_angle(first[2] - measured.base[2])
        row = [measured.base[0], measured.base[1], yaw, *measured.arm]
        if self.has_gripper:
            row.append(first[-1] if measured.gripper is None else measured.gripper)
        needed = max(errors.base_xy / speeds.base, errors.base_yaw / speeds.yaw, errors.arm / speeds.arm)
        delay = max(0.0, needed - float(self.times[0]))
        return ExecutionPlan(
            self.groups,
            np.concatenate([[0.0], self.times + delay]),
            np.vstack([np.asarray(row, float), self.positions]),
            self.has_gripper,
        )


def build_execution_plan(
    joint_names: Sequence[str],
    times: ArrayLike,
    positions: Sequence[Sequence[float]] | np.ndarray,
    groups: JointGroups = JointGroups(),
) -> ExecutionPlan:
    """Checks a plan and puts its joints in controller order. The planning joints (base and arm) are required, the
    gripper is optional, other joints are refused. A point at the instant of the one before is dropped when it
    repeats it; any other time that does not increase is refused. Raises QueryError naming what is wrong."""
    names = list(joint_names)
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise QueryError(f"plan: joint names repeat {duplicates}")
    missing = [name for name in groups.planning if name not in names]
    if missing:
        raise QueryError(
            f"plan: joint names lack {missing}; a plan must command {list(groups.planning)} "
            f"(and optionally {groups.gripper})"
        )
    unknown = [name for name in names if name not in groups.planning and name != groups.gripper]
    if unknown:
        raise QueryError(f"plan: unknown joints {unknown}; valid: {list(groups.planning) + [groups.gripper]}")
    times = np.asarray(times, float)
    if times.ndim != 1 or len(times) == 0:
        raise QueryError("plan: the trajectory has no points")
    rows = [np.asarray(row, float) for row in positions]
    if len(rows) != len(times):
        raise QueryError(f"plan: {len(times)} times but {len(rows)} position rows")
    for index, row in enumerate(rows):
        if row.shape != (len(names),):
            raise QueryError(f"plan: point {index} has {row.size} positions for {len(names)} joints {names}")
    matrix = np.array(rows)
    for index in range(len(times)):
        if not math.isfinite(times[index]):
            raise QueryError(f"plan: point {index} has time_from_start {times[index]}; times must be finite")
        bad = [names[j] for j in np.flatnonzero(~np.isfinite(matrix[index]))]
        if bad:
            raise QueryError(f"plan: point {index} has non-finite positions for {bad}")
    if times[0] < 0.0:
        raise QueryError(f"plan: point 0 has time_from_start {times[0]} s; times must be >= 0")
    has_gripper = groups.gripper in names
    order = [names.index(name) for name in groups.planning + ((groups.gripper,) if has_gripper else ())]
    matrix = matrix[:, order]
    keep = [0]
    for index in range(1, len(times)):
        step = times[index] - times[keep[-1]]
        if step > SAME_INSTANT:
            keep.append(index)
        elif abs(step) <= SAME_INSTANT and np.max(np.abs(matrix[index] - matrix[keep[-1]])) <= SAME_POSITION:
            continue  # a repeated point: a zero-length segment
        else:
            jump = " with other positions (a jump)" if abs(step) <= SAME_INSTANT else ""
            raise QueryError(
                f"plan: times must increase, but point {index} is at {times[index]} s after point "
                f"{keep[-1]} at {times[keep[-1]]} s{jump}"
            )
    return ExecutionPlan(groups, times[keep].copy(), matrix[keep].copy(), has_gripper)


@dataclass(frozen=True, eq=False)
class GroupTrajectory:
    """One controller's stream: `positions[k]` (columns in `joint_names` order) at `times[k]` after the shared stamp."""

    group: str  # base | arm | gripper
    joint_names: tuple[str, ...]
    times: np.ndarray
    positions: np.ndarray


def split_plan(plan: ExecutionPlan) -> list[GroupTrajectory]:
    """The base, arm and (when commanded) gripper streams, all on the plan's time grid."""
    arm_end = 3 + len(plan.groups.arm)
    streams = [
        GroupTrajectory("base", plan.groups.base, plan.times, plan.positions[:, :3]),
        GroupTrajectory("arm", plan.groups.arm, plan.times, plan.positions[:, 3:arm_end]),
    ]
    if plan.has_gripper:
        streams.append(GroupTrajectory("gripper", (plan.groups.gripper,), plan.times, plan.positions[:, arm_end:]))
    return streams


@dataclass(frozen=True)
class Tolerances:
    """Largest tracking errors accepted; a gripper closed on an object cannot reach its command, so it is checked
    only when max_gripper_error is set."""

    max_base_error: float = 0.15  # m, xy distance
    max_yaw_error: float = 0.3  # rad
    max_arm_error: float = 0.25  # rad (m for arm_lift_joint)
    max_gripper_error: float | None = None  # rad

    def __post_init__(self) -> None:
        for name in ("max_base_error", "max_yaw_error", "max_arm_error", "max_gripper_error"):
            value = getattr(self, name)
            if value is None and name == "max_gripper_error":
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be a positive number, got {value!r}")


@dataclass(frozen=True)
class StartSpeeds:
    """Speeds of the move from the measured state to a plan's first point (HSR defaults: HSR_FACTS.md, the limits
    Toyota's planners use; one arm speed, the slowest arm joint's, since the move is short)."""

    base: float = 0.2  # m/s
    yaw: float = 1.0  # rad/s
    arm: float = 0.15  # rad/s or m/s

    def __post_init__(self) -> None:
        for name in ("base", "yaw", "arm"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"start_{name}_speed must be a positive number, got {value!r}")


@dataclass(frozen=True)
class TrackingErrors:
    base_xy: float  # m
    base_yaw: float  # rad, wrapped
    arm: float  # largest |error| over the arm joints
    arm_joint: str  # the joint with that error
    gripper: float | None  # None: not measured or not commanded

    def largest(self, tolerances: Tolerances) -> float:
        """The largest of the checked errors (mixed units, like the thresholds)."""
        values = [self.base_xy, self.base_yaw, self.arm]
        if tolerances.max_gripper_error is not None and self.gripper is not None:
            values.append(self.gripper)
        return max(values)

    def violation(self, tolerances: Tolerances) -> str | None:
        """The first group beyond its threshold, with its value and the threshold; None when all are within."""
        if self.base_xy > tolerances.max_base_error:
            return f"base position error {self.base_xy:.3f} m > max_base_error {tolerances.max_base_error:.3f} m"
        if self.base_yaw > tolerances.max_yaw_error:
            return f"base yaw error {self.base_yaw:.3f} rad > max_yaw_error {tolerances.max_yaw_error:.3f} rad"
        if self.arm > tolerances.max_arm_error:
            return f"arm error {self.arm:.3f} at {self.arm_joint} > max_arm_error {tolerances.max_arm_error:.3f}"
        if (
            tolerances.max_gripper_error is not None
            and self.gripper is not None
            and self.gripper > tolerances.max_gripper_error
        ):
            return f"gripper error {self.gripper:.3f} rad > max_gripper_error {tolerances.max_gripper_error:.3f} rad"
        return None


def tracking_errors(desired: RobotState, measured: RobotState, groups: JointGroups) -> TrackingErrors:
    arm_errors = np.abs(np.asarray(desired.arm) - np.asarray(measured.arm))
    worst = int(np.argmax(arm_errors))
    gripper = None if desired.gripper is None or measured.gripper is None else abs(desired.gripper - measured.gripper)
    return TrackingErrors(
        base_xy=float(math.hypot(desired.base[0] - measured.base[0], desired.base[1] - measured.base[1])),
        base_yaw=abs(wrap_angle(desired.base[2] - measured.base[2])),
        arm=float(arm_errors[worst]),
        arm_joint=groups.arm[worst],
        gripper=gripper,
    )


def hold_state(desired: RobotState, measured: RobotState) -> RobotState:
    """Where to stop: the measured pose, its yaw taken nearest the commanded (possibly unwrapped) yaw so that the
    base controller does not turn a full circle; the gripper keeps its command, since a gripper closed on an object
    measures the object's width and commanding that would loosen the grasp."""
    yaw = desired.base[2] - wrap_angle(desired.base[2] - measured.base[2])
    return RobotState(
        np.array([measured.base[0], measured.base[1], yaw]), np.array(measured.arm, float), desired.gripper
    )


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Rotation about z of a quaternion (the heading of a planar base)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class FeedbackCache:
    """The latest measurement of every joint the executor tracks, with the time it was received (for staleness) and
    the time it was taken (its header stamp; for comparing with the plan, so that transport and scheduling delays do
    not count as tracking error). Callbacks on other threads write it while the monitor reads, hence the lock."""

    def __init__(
        self,
        groups: JointGroups,
        track_gripper: bool,
        joint_states_topic: str = "/joint_states",
        odometry_topic: str = "odometry",
    ):
        self.groups = groups
        self.track_gripper = track_gripper
        self.joint_states_topic = joint_states_topic
        self.odometry_topic = odometry_topic
        self._joints: dict[str, tuple[float, float, float]] = {}  # name -> (position, received, taken)
        self._base: tuple[np.ndarray, float, float] | None = None  # (x, y, yaw), received, taken
        self._lock = threading.Lock()

    @property
    def tracked_joints(self) -> tuple[str, ...]:
        return self.groups.arm + ((self.groups.gripper,) if self.track_gripper else ())

    @staticmethod
    def _taken(received: float, stamp: float | None) -> float:
        """When a measurement was taken: its stamp, unless there is none (0) or it cannot be on this clock."""
        if stamp is None or stamp <= 0.0 or not received - MAX_STAMP_DELAY <= stamp <= received:
            return received
        return stamp

    def on_joint_state(
        self, names: Sequence[str], positions: Sequence[float], received: float, stamp: float | None = None
    ) -> None:
        """Joints not tracked are ignored, and so are non-finite positions (they say nothing about the robot)."""
        wanted = set(self.groups.arm) | {self.groups.gripper}
        taken = self._taken(received, stamp)
        with self._lock:
            for name, position in zip(names, positions):
                if name in wanted and math.isfinite(position):
                    self._joints[name] = (float(position), received, taken)

    def on_odometry(self, x: float, y: float, yaw: float, received: float, stamp: float | None = None) -> None:
        if all(math.isfinite(v) for v in (x, y, yaw)):
            with self._lock:
                self._base = (np.array([x, y, yaw], float), received, self._taken(received, stamp))

    def measurement_times(self) -> tuple[float, float]:
        """When the latest base pose and the latest tracked joint positions (the oldest of them) were taken; call
        only once `measured()` is not None."""
        with self._lock:
            if self._base is None:
                raise RuntimeError("measurement_times: no base pose received yet; call it once measured() is not None")
            return self._base[2], min(self._joints[name][2] for name in self.tracked_joints)

    @overload
    def measured(self, fallback: RobotState) -> RobotState: ...
    @overload
    def measured(self, fallback: None = None) -> RobotState | None: ...
    def measured(self, fallback: RobotState | None = None) -> RobotState | None:
        """The latest measurement; values never received come from `fallback`, or, without one, give None."""
        with self._lock:
            joints, base = dict(self._joints), self._base
        if fallback is None and (base is None or any(name not in joints for name in self.groups.arm)):
            return None

        def fallback_state() -> RobotState:  # asked only for a value not received: then there is a fallback (above)
            if fallback is None:
                raise RuntimeError("measured: a value was never received and there is no fallback")
            return fallback

        arm = np.array(
            [joints[name][0] if name in joints else fallback_state().arm[k] for k, name in enumerate(self.groups.arm)]
        )
        gripper = (
            joints[self.groups.gripper][0]
            if self.groups.gripper in joints
            else (fallback.gripper if fallback is not None else None)
        )
        return RobotState(base[0].copy() if base is not None else np.array(fallback_state().base, float), arm, gripper)

    def staleness(self, now: float, timeout: float, waiting_since: float) -> str | None:
        """Why the feedback cannot be trusted at `now` (a source silent for longer than `timeout`, or never heard
        since `waiting_since`), or None when it is fresh. The message gives the age of both sources: when a whole
        controller stops, whichever went quiet first trips the check, and the other is about as old."""
        with self._lock:
            joints, base = dict(self._joints), self._base
        age_of = lambda name: now - joints[name][1] if name in joints else now - waiting_since  # noqa: E731
        base_age = now - (base[1] if base is not None else waiting_since)
        old = [name for name in self.tracked_joints if age_of(name) > timeout]
        if base_age <= timeout and not old:
            return None
        odometry = self._describe("odometry", self.odometry_topic, base is not None, base_age, base_age > timeout)
        if old:
            joint_part = self._describe(
                f"joint states for {old}",
                self.joint_states_topic,
                all(name in joints for name in old),
                max(age_of(name) for name in old),
                True,
            )
        else:
            joint_part = self._describe(
                "joint states", self.joint_states_topic, True, max(age_of(name) for name in self.tracked_joints), False
            )
        stale_first = [part for part, stale in ((odometry, base_age > timeout), (joint_part, bool(old))) if stale]
        fresh = [part for part in (odometry, joint_part) if part not in stale_first]
        return "; ".join(stale_first + fresh) + f" (joint_state_timeout {timeout:.2f} s)"

    @staticmethod
    def _describe(what: str, topic: str, heard: bool, age: float, stale: bool) -> str:
        if not stale:
            return f"{what} on {topic} last received {age:.2f} s ago"
        return f"no {what} on {topic} for {age:.2f} s" if heard else f"no {what} received on {topic} in {age:.2f} s"


class Status(enum.Enum):
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    ABORTED = "aborted"
    CANCELLED = "cancelled"


@dataclass(frozen=True)
class MonitorSettings:
    tolerances: Tolerances = field(default_factory=Tolerances)
    joint_state_timeout: float = 0.5  # s: older feedback aborts
    timeout_margin: float = 10.0  # s after the plan's end to settle within tolerance
    settle_time: float = 0.3  # s within tolerance after the end before the plan counts as executed

    def __post_init__(self) -> None:
        for name in ("joint_state_timeout", "timeout_margin", "settle_time"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be a non-negative number of seconds, got {value!r}")
        if self.joint_state_timeout == 0:
            raise ConfigError("joint_state_timeout must be positive, got 0")


class ExecutionMonitor:
    """The decision logic of one execution. Times are seconds on the caller's clock; the plan's t = 0 is
    `start_time` (the stamp all three streams carry), the feedback is waited for since `accepted_time`.

    running -> aborted when feedback is older than joint_state_timeout, when an error exceeds its threshold before
    the plan's end (before the start: the robot is not where the plan begins), or when the robot has not been within
    tolerance for settle_time by duration + timeout_margin; -> succeeded once it has, after the end; -> cancelled.
    """

    def __init__(self, plan: ExecutionPlan, settings: MonitorSettings, start_time: float, accepted_time: float):
        self.plan = plan
        self.settings = settings
        self.start_time = start_time
        self.accepted_time = accepted_time
        self.status = Status.RUNNING
        self.message = ""
        self.time_from_start = 0.0
        self.tracking_error = 0.0
        self.max_tracking_error = 0.0
        self._within_since: float | None = None

    @property
    def progress(self) -> float:
        if self.plan.duration <= 0.0:
            return 1.0 if self.status is Status.SUCCEEDED else 0.0
        return min(max(self.time_from_start / self.plan.duration, 0.0), 1.0)

    def update(self, now: float, feedback: FeedbackCache) -> Status:
        if self.status is not Status.RUNNING:
            return self.status
        t = now - self.start_time
        self.time_from_start = max(t, 0.0)
        stale = feedback.staleness(now, self.settings.joint_state_timeout, self.accepted_time)
        if stale is not None:
            return self._finish(Status.ABORTED, f"feedback lost at t = {t:.2f} s: {stale}")
        measured = feedback.measured()
        if measured is None:
            return self.status  # still waiting for the first feedback (not yet joint_state_timeout)
        # each measurement against the plan at the time it was taken
        base_taken, joints_taken = feedback.measurement_times()
        at_joints = self.plan.desired_at(joints_taken - self.start_time)
        desired = RobotState(self.plan.desired_at(base_taken - self.start_time).base, at_joints.arm, at_joints.gripper)
        errors = tracking_errors(desired, measured, self.plan.groups)
        tolerances = self.settings.tolerances
        self.tracking_error = errors.largest(tolerances)
        self.max_tracking_error = max(self.max_tracking_error, self.tracking_error)
        violation = errors.violation(tolerances)
        duration = self.plan.duration
        if t < 0.0 and violation is not None:
            return self._finish(Status.ABORTED, f"the robot is not at the plan's start: {violation}")
        if t < duration:
            if violation is not None:
                return self._finish(Status.ABORTED, f"tracking error at t = {t:.2f} s of {duration:.2f} s: {violation}")
            return self.status
        if violation is not None:
            self._within_since = None
        elif self._within_since is None:
            self._within_since = now
        if self._within_since is not None and now - self._within_since >= self.settings.settle_time:
            return self._finish(
                Status.SUCCEEDED,
                f"plan executed in {t:.2f} s (duration {duration:.2f} s); "
                f"largest tracking error {self.max_tracking_error:.3f}",
            )
        deadline = duration + self.settings.timeout_margin
        if t > deadline:
            return self._finish(
                Status.ABORTED,
                f"timeout: not within tolerance for settle_time "
                f"{self.settings.settle_time:.2f} s by duration {duration:.2f} s + "
                f"timeout_margin {self.settings.timeout_margin:.2f} s = "
                f"{deadline:.2f} s: {violation or 'settling'}",
            )
        return self.status

    def cancel(self, now: float) -> Status:
        if self.status is Status.RUNNING:
            self._finish(
                Status.CANCELLED, f"cancelled at t = {now - self.start_time:.2f} s of {self.plan.duration:.2f} s"
            )
        return self.status

    def abort(self, reason: str) -> Status:
        """Stops for a reason the monitor does not see itself (e.g. the executor shutting down)."""
        if self.status is Status.RUNNING:
            self._finish(Status.ABORTED, reason)
        return self.status

    def _finish(self, status: Status, message: str) -> Status:
        self.status, self.message = status, message
        return status
