"""ROS 2 node executing plans on the HSR's trajectory controllers: action server ~/execute_plan (by default
/executor/execute_plan).

A goal (rlgp_interfaces/action/ExecutePlan: a Plan) is checked, split into the base, arm and gripper
JointTrajectory messages (one time grid, one header stamp = now + start_delay) and published on base_topic,
arm_topic and gripper_topic. The node then follows odometry (odom_topic: the base pose) and joint states
(joint_states_topic: arm and gripper by name) at feedback_rate, sends feedback and ends the goal as execution.py's
monitor decides (parameters as in the contract, plus settle_time: seconds within tolerance after the plan's end).
On abort, cancel or shutdown (Ctrl-C, SIGTERM) every commanded controller gets a hold: one point at the measured
position (the gripper keeps its current command, so a grasp holds). A bad plan ends with success=false and a
message; the node keeps serving; a goal while another runs is refused the same way. Subscriptions and the action
run in a reentrant group on a multi-threaded executor, so feedback keeps flowing during an execution.
"""

from __future__ import annotations

import sys
import threading

from nav_msgs.msg import Odometry
from rclpy.action import ActionServer, CancelResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.time import Time
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from rlgp_core.errors import QueryError
from rlgp_interfaces.action import ExecutePlan
from rlgp_ros_common.messages import stamp_seconds
from rlgp_ros_common.ros_node_runner import NodeParameter, declare_parameters, run_node

from .execution import (
    ExecutionMonitor,
    ExecutionPlan,
    FeedbackCache,
    GroupTrajectory,
    JointGroups,
    MonitorSettings,
    RobotState,
    StartSpeeds,
    Status,
    Tolerances,
    build_execution_plan,
    hold_state,
    split_plan,
    yaw_from_quaternion,
)

HOLD_TIME_FROM_START = 0.1  # s: the hold point is where the robot already is, so it is reached at once
FEEDBACK_WAIT_STEP = 0.02  # s between looks for the first fresh feedback of a goal
SHUTDOWN_WAIT = 3.0  # s for a running goal to publish its holds when the node stops


def plan_from_message(trajectory: JointTrajectory, groups: JointGroups) -> ExecutionPlan:
    times = [stamp_seconds(point.time_from_start) for point in trajectory.points]
    return build_execution_plan(
        list(trajectory.joint_names), times, [list(point.positions) for point in trajectory.points], groups
    )


def stream_message(stream: GroupTrajectory, stamp: Time) -> JointTrajectory:
    message = JointTrajectory(joint_names=list(stream.joint_names))
    message.header.stamp = stamp.to_msg()
    message.points = [
        JointTrajectoryPoint(positions=[float(v) for v in row], time_from_start=Duration(seconds=float(t)).to_msg())
        for t, row in zip(stream.times, stream.positions)
    ]
    return message


def hold_message(joint_names: tuple[str, ...], positions: list[float]) -> JointTrajectory:
    """A single point with a zero stamp: the controller goes (stays) there now."""
    return JointTrajectory(
        joint_names=list(joint_names),
        points=[
            JointTrajectoryPoint(
                positions=[float(v) for v in positions], time_from_start=Duration(seconds=HOLD_TIME_FROM_START).to_msg()
            )
        ],
    )


PARAMETERS = {
    "base_topic": NodeParameter("/omni_base_controller/joint_trajectory", "base trajectory controller topic"),
    "arm_topic": NodeParameter("/arm_trajectory_controller/joint_trajectory", "arm trajectory controller topic"),
    "gripper_topic": NodeParameter("/gripper_controller/joint_trajectory", "gripper trajectory controller topic"),
    "joint_states_topic": NodeParameter("/joint_states", "joint states (arm, gripper) for feedback"),
    "odom_topic": NodeParameter("/omni_base_controller/wheel_odom", "odometry (base pose) for feedback"),
    "base_joints": NodeParameter(list(JointGroups().base), "the base controller's joints (x, y, yaw)"),
    "arm_joints": NodeParameter(list(JointGroups().arm), "the arm controller's joints"),
    "gripper_joint": NodeParameter(JointGroups().gripper, "the gripper controller's joint"),
    "max_base_error": NodeParameter(0.15, "m the base may lag its trajectory before the goal aborts", 1e-6),
    "max_yaw_error": NodeParameter(0.3, "rad the yaw may lag its trajectory before the goal aborts", 1e-6),
    "max_arm_error": NodeParameter(0.25, "rad (m) an arm joint may lag before the goal aborts", 1e-6),
    "joint_state_timeout": NodeParameter(0.5, "s without feedback before the goal aborts", 1e-3),
    "start_delay": NodeParameter(0.5, "s from a goal's acceptance to its first point", 0.0),
    "timeout_margin": NodeParameter(10.0, "s past the trajectory's end before the goal aborts", 0.0),
    "settle_time": NodeParameter(MonitorSettings().settle_time, "s the robot gets to settle at the end", 0.0),
    "feedback_rate": NodeParameter(10.0, "Hz of the action's feedback", 1e-3),
    "check_gripper": NodeParameter(False, "whether the gripper's tracking counts (max_arm_error)"),
    "start_base_speed": NodeParameter(StartSpeeds().base, "m/s the base moves from where it is to the start", 1e-6),
    "start_yaw_speed": NodeParameter(StartSpeeds().yaw, "rad/s of that move's yaw", 1e-6),
    "start_arm_speed": NodeParameter(StartSpeeds().arm, "rad/s (m/s) of that move's arm joints", 1e-6),
}


class ExecutorNode(Node):
    def __init__(self):
        super().__init__("executor")
        get = declare_parameters(self, PARAMETERS).__getitem__
        self.groups = JointGroups(tuple(get("base_joints")), tuple(get("arm_joints")), get("gripper_joint"))
        check_gripper = bool(get("check_gripper"))
        # the gripper's threshold is the arm's: both are joint angles
        tolerances = Tolerances(
            float(get("max_base_error")),
            float(get("max_yaw_error")),
            float(get("max_arm_error")),
            float(get("max_arm_error")) if check_gripper else None,
        )
        self.settings = MonitorSettings(
            tolerances, float(get("joint_state_timeout")), float(get("timeout_margin")), float(get("settle_time"))
        )
        self.start_delay = float(get("start_delay"))
        self.start_speeds = StartSpeeds(
            float(get("start_base_speed")), float(get("start_yaw_speed")), float(get("start_arm_speed"))
        )
        feedback_rate = float(get("feedback_rate"))
        self.feedback_period = 1.0 / feedback_rate
        self.feedback = FeedbackCache(self.groups, check_gripper, get("joint_states_topic"), get("odom_topic"))

        group = ReentrantCallbackGroup()
        self.publishers_by_group = {
            "base": self.create_publisher(JointTrajectory, get("base_topic"), 10),
            "arm": self.create_publisher(JointTrajectory, get("arm_topic"), 10),
            "gripper": self.create_publisher(JointTrajectory, get("gripper_topic"), 10),
        }
        # best effort matches both reliable and best-effort publishers of sensor streams
        self.create_subscription(
            JointState, get("joint_states_topic"), self.on_joint_state, qos_profile_sensor_data, callback_group=group
        )
        self.create_subscription(
            Odometry, get("odom_topic"), self.on_odometry, qos_profile_sensor_data, callback_group=group
        )
        self._busy = threading.Lock()
        self._stopping = threading.Event()
        self._wake = threading.Event()
        # under the node's name, so a namespace moves it with the node (default /executor/execute_plan)
        self.action_server = ActionServer(
            self, ExecutePlan, "~/execute_plan", self.execute, callback_group=group, cancel_callback=self.on_cancel
        )
        self.get_logger().info(f"executor ready on {self.get_fully_qualified_name()}/execute_plan")

    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ----- feedback --------------------------------------------------------------------------------------------
    def on_joint_state(self, message: JointState) -> None:
        self.feedback.on_joint_state(message.name, message.position, self.now(), stamp_seconds(message.header.stamp))

    def on_odometry(self, message: Odometry) -> None:
        pose = message.pose.pose
        q = pose.orientation
        self.feedback.on_odometry(
            pose.position.x,
            pose.position.y,
            yaw_from_quaternion(q.x, q.y, q.z, q.w),
            self.now(),
            stamp_seconds(message.header.stamp),
        )

    # ----- the action ------------------------------------------------------------------------------------------
    def on_cancel(self, goal_handle) -> CancelResponse:
        self._wake.set()
        return CancelResponse.ACCEPT

    def execute(self, goal_handle) -> ExecutePlan.Result:
        if not self._busy.acquire(blocking=False):
            goal_handle.abort()
            return ExecutePlan.Result(success=False, message="the executor is already executing a plan")
        try:
            success, message, max_error = self._run(goal_handle)
        finally:
            self._busy.release()
        if success:
            self.get_logger().info(message)
        else:
            self.get_logger().warning(message)
        return ExecutePlan.Result(success=success, message=message, max_tracking_error=max_error)

    def _run(self, goal_handle) -> tuple[bool, str, float]:
        accepted = self.now()
        try:
            plan = plan_from_message(goal_handle.request.plan.trajectory, self.groups)
        except QueryError as error:
            goal_handle.abort()
            return False, f"rejected {error}", 0.0  # "rejected plan: <what is wrong>"
        # a goal right after start-up may come before the first feedback: wait for it up to joint_state_timeout
        while self.feedback.measured() is None and self.now() - accepted <= self.settings.joint_state_timeout:
            self._stopping.wait(FEEDBACK_WAIT_STEP)
        measured = self.feedback.measured()
        if measured is not None:
            try:
                plan = plan.starting_from(measured, self.settings.tolerances, self.start_speeds)
            except QueryError as error:
                goal_handle.abort()
                return False, f"rejected {error}", 0.0
        start = self.now() + self.start_delay
        monitor = ExecutionMonitor(plan, self.settings, start, accepted)
        # before sending anything: the feedback is fresh and the robot stands where the plan begins
        if monitor.update(self.now(), self.feedback) is Status.RUNNING:
            stamp = Time(nanoseconds=int(round(start * 1e9)), clock_type=self.get_clock().clock_type)
            for stream in split_plan(plan):
                self.publishers_by_group[stream.group].publish(stream_message(stream, stamp))
            self._monitor(goal_handle, monitor)
            if monitor.status is not Status.SUCCEEDED:
                self._publish_hold(plan, monitor)
        if monitor.status is Status.SUCCEEDED:
            goal_handle.succeed()
        elif monitor.status is Status.CANCELLED:
            goal_handle.canceled()
        else:
            goal_handle.abort()
        return monitor.status is Status.SUCCEEDED, monitor.message, monitor.max_tracking_error

    def _monitor(self, goal_handle, monitor: ExecutionMonitor) -> None:
        while True:
            self._wake.clear()
            if goal_handle.is_cancel_requested:
                monitor.cancel(self.now())
            elif self._stopping.is_set():
                monitor.abort(f"the executor is shutting down at t = {self.now() - monitor.start_time:.2f} s")
            elif monitor.update(self.now(), self.feedback) is Status.RUNNING:
                goal_handle.publish_feedback(
                    ExecutePlan.Feedback(
                        progress=monitor.progress,
                        time_from_start=monitor.time_from_start,
                        tracking_error=monitor.tracking_error,
                    )
                )
            if monitor.status is not Status.RUNNING:
                return
            self._wake.wait(self.feedback_period)

    def _publish_hold(self, plan: ExecutionPlan, monitor: ExecutionMonitor) -> None:
        desired = plan.desired_at(self.now() - monitor.start_time)
        hold: RobotState = hold_state(desired, self.feedback.measured(fallback=desired))
        self.publishers_by_group["base"].publish(hold_message(self.groups.base, list(hold.base)))
        self.publishers_by_group["arm"].publish(hold_message(self.groups.arm, list(hold.arm)))
        if plan.has_gripper:
            if hold.gripper is None:  # the plan commands the gripper, so its desired state has a gripper value
                raise RuntimeError("hold: a plan with a gripper column gave no gripper command")
            self.publishers_by_group["gripper"].publish(hold_message((self.groups.gripper,), [hold.gripper]))
        self.get_logger().info("published hold commands at the measured position")

    def stop(self) -> None:
        """Ends a running execution (with its holds) before the node goes away."""
        self._stopping.set()
        self._wake.set()
        if self._busy.acquire(timeout=SHUTDOWN_WAIT):
            self._busy.release()


def main(args: list[str] | None = None) -> int:
    return run_node(ExecutorNode, "executor", args)


if __name__ == "__main__":
    sys.exit(main())
