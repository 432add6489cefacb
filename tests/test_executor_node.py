"""The executor node in its own process over DDS: it splits a plan onto the three controller topics with one stamp,
tracks odometry and joint states, and ends every goal with a result; on abort, cancel or Ctrl-C it holds the robot.

The controllers are, in turn, a test-only echo controller process (below the layer under test: it follows commands
exactly and can freeze a joint) and the pybullet stand-in HSR node (rlgp_bringup_scripts/sim_robot_node.py).
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("rlgp_interfaces", reason="run rlgp_bringup_scripts/scripts/setup_env.sh to build the interfaces")

from action_msgs.msg import GoalStatus  # noqa: E402
from builtin_interfaces.msg import Duration  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from robot_helpers import node_env  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from rlgp_interfaces.action import ExecutePlan  # noqa: E402
from rlgp_interfaces.msg import Plan  # noqa: E402
from rlgp_planner.execution import ARM_JOINTS, BASE_JOINTS, GRIPPER_JOINT, wrap_angle, yaw_from_quaternion  # noqa: E402

# Real processes on a shared 2-core machine: a scheduling hiccup of a second can starve a real-time feedback
# stream; a test that fails is run again (at most twice) before it counts, and every run asserts the same.
pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[1]
ROBOT = REPO / "ros_ws/src/rlgp_description/config/robots/hsrb.yaml"
WORLD = REPO / "ros_ws/src/rlgp_description/config/worlds/pick_and_place.yaml"
SIMULATOR = REPO / "rlgp_bringup_scripts/rlgp_bringup_scripts/sim_robot_node.py"
NAMES = list(BASE_JOINTS + ARM_JOINTS + (GRIPPER_JOINT,))
TOPICS = {
    "base": "/omni_base_controller/joint_trajectory",
    "arm": "/arm_trajectory_controller/joint_trajectory",
    "gripper": "/gripper_controller/joint_trajectory",
}
ODOM_TOPIC = "/omni_base_controller/wheel_odom"
START_DELAY = 0.5  # the executor's default
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)

ECHO_CONTROLLER = textwrap.dedent(r"""
    # Test fake of the HSR's three trajectory controllers: follows each command exactly (linear interpolation from
    # where the joints are at the command's stamp), publishes /joint_states and odometry at 100 Hz. A joint named on
    # /echo_controller/freeze stops following (empty string: none); /echo_controller/frozen confirms.
    import math, sys
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from trajectory_msgs.msg import JointTrajectory

    TOPICS = ["/omni_base_controller/joint_trajectory", "/arm_trajectory_controller/joint_trajectory",
              "/gripper_controller/joint_trajectory"]
    MEASURED = ["arm_lift_joint", "arm_flex_joint", "arm_roll_joint", "wrist_flex_joint", "wrist_roll_joint",
                "hand_motor_joint", "head_pan_joint", "head_tilt_joint"]
    LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)

    def seconds(stamp):
        return stamp.sec + stamp.nanosec * 1e-9

    def interpolate(times, points, t):
        if t >= times[-1]:
            return points[-1]
        k = max(i for i in range(len(times)) if times[i] <= t)
        span = times[k + 1] - times[k]
        s = 0.0 if span <= 0 else (t - times[k]) / span
        return [a + s * (b - a) for a, b in zip(points[k], points[k + 1])]

    rclpy.init()
    node = rclpy.create_node("echo_controller")
    q = {name: 0.0 for name in ["odom_x", "odom_y", "odom_t"] + MEASURED}
    q["hand_motor_joint"] = 1.2
    pending, active, frozen = {}, {}, set()
    now = lambda: node.get_clock().now().nanoseconds * 1e-9

    def on_command(topic, message):
        stamp = seconds(message.header.stamp)
        points = message.points
        pending[topic] = (stamp if stamp > 0 else now(), list(message.joint_names),
                          [seconds(p.time_from_start) for p in points], [list(p.positions) for p in points])

    def on_freeze(message):
        frozen.clear()
        frozen.update(name for name in message.data.split(",") if name)
        confirm.publish(String(data=",".join(sorted(frozen))))

    def step():
        t_now = now()
        for topic in [t for t, command in pending.items() if t_now >= command[0]]:
            start, names, times, points = pending.pop(topic)
            active[topic] = (start, names, [0.0] + times, [[q[n] for n in names]] + points)
        for start, names, times, points in active.values():
            for name, value in zip(names, interpolate(times, points, t_now - start)):
                if name not in frozen:
                    q[name] = value
        stamp = node.get_clock().now().to_msg()
        states = JointState(name=MEASURED, position=[q[n] for n in MEASURED])
        states.header.stamp = stamp
        joint_states.publish(states)
        odometry = Odometry()
        odometry.header.stamp, odometry.header.frame_id, odometry.child_frame_id = stamp, "odom", "base_footprint"
        odometry.pose.pose.position.x, odometry.pose.pose.position.y = q["odom_x"], q["odom_y"]
        odometry.pose.pose.orientation.z = math.sin(q["odom_t"] / 2)
        odometry.pose.pose.orientation.w = math.cos(q["odom_t"] / 2)
        for publisher in odometry_publishers:
            publisher.publish(odometry)

    for topic in TOPICS:
        node.create_subscription(JointTrajectory, topic, lambda m, topic=topic: on_command(topic, m), 10)
    node.create_subscription(String, "/echo_controller/freeze", on_freeze, LATCHED)
    confirm = node.create_publisher(String, "/echo_controller/frozen", LATCHED)
    joint_states = node.create_publisher(JointState, "/joint_states", 10)
    odometry_publishers = [node.create_publisher(Odometry, topic, 10)
                           for topic in ("/omni_base_controller/wheel_odom", "/odom")]
    node.create_timer(0.01, step)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
""")


def seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def plan_message(times: np.ndarray, rows: np.ndarray, names: list[str] = NAMES) -> Plan:
    trajectory = JointTrajectory(joint_names=list(names))
    for t, row in zip(times, rows):
        whole = int(math.floor(t))
        since_start = Duration(sec=whole, nanosec=int(round((t - whole) * 1e9)))
        trajectory.points.append(JointTrajectoryPoint(positions=[float(v) for v in row], time_from_start=since_start))
    return Plan(task="test", actions=["move"], trajectory=trajectory)


def linear_plan(
    start: np.ndarray, change: dict[str, float], duration: float, steps: int = 10
) -> tuple[np.ndarray, np.ndarray]:
    """A plan from `start` (NAMES order) moving the named joints by the given amounts, linearly over `duration`."""
    end = start.copy()
    for name, delta in change.items():
        end[NAMES.index(name)] += delta
    times = np.linspace(0.0, duration, steps + 1)
    return times, np.array([start + (end - start) * s for s in np.linspace(0.0, 1.0, steps + 1)])


@dataclass
class Outcome:
    status: int | None  # GoalStatus.STATUS_*; None: no result arrived
    result: ExecutePlan.Result | None
    feedback: list[ExecutePlan.Feedback] = field(default_factory=list)
    ended: float = 0.0  # wall time the result arrived


class Bench:
    """The test's own ROS node in its own context: action client of the executor, listener of the controller
    topics, joint states and odometry, publisher of the echo controller's freeze switch."""

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("executor_test_bench", context=self.context)
        self.lock = threading.Lock()
        self.commands: dict[str, list[tuple[float, JointTrajectory]]] = {group: [] for group in TOPICS}
        self.joint_state: tuple[float, dict[str, float]] | None = None
        self.odometry: tuple[float, np.ndarray] | None = None
        self.frozen: str | None = None
        for group, topic in TOPICS.items():
            self.node.create_subscription(JointTrajectory, topic, lambda m, g=group: self._record(g, m), 10)
        self.node.create_subscription(JointState, "/joint_states", self._on_joint_state, qos_profile_sensor_data)
        self.node.create_subscription(Odometry, ODOM_TOPIC, self._on_odometry, qos_profile_sensor_data)
        self.node.create_subscription(String, "/echo_controller/frozen", self._on_frozen, LATCHED)
        self.freeze_publisher = self.node.create_publisher(String, "/echo_controller/freeze", LATCHED)
        self.client = ActionClient(self.node, ExecutePlan, "/executor/execute_plan")
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def in_spin_thread(self, call: Callable[[], object]) -> object:
        """Runs `call` in the thread that spins: rclpy's ActionClient files a request's future only after sending
        it, so a response handled on another thread in between would be dropped."""
        task = self.executor.create_task(call)
        self.executor.wake()
        deadline = time.monotonic() + 10.0
        while not task.done() and time.monotonic() < deadline:
            time.sleep(0.005)
        assert task.done(), "the test node's executor did not run a task"
        return task.result()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def _record(self, group: str, message: JointTrajectory) -> None:
        with self.lock:
            self.commands[group].append((time.time(), message))

    def _on_joint_state(self, message: JointState) -> None:
        with self.lock:
            previous = dict(self.joint_state[1]) if self.joint_state else {}
            previous.update(zip(message.name, message.position))
            self.joint_state = (time.monotonic(), previous)

    def _on_odometry(self, message: Odometry) -> None:
        pose = message.pose.pose
        o = pose.orientation
        with self.lock:
            self.odometry = (
                time.monotonic(),
                np.array([pose.position.x, pose.position.y, yaw_from_quaternion(o.x, o.y, o.z, o.w)]),
            )

    def forget_feedback(self) -> None:
        """After a controller change: what the last one said is no longer the robot."""
        with self.lock:
            self.joint_state = self.odometry = None

    def _on_frozen(self, message: String) -> None:
        with self.lock:
            self.frozen = message.data

    def state(self, fresh: float = 0.3, timeout: float = 20.0) -> np.ndarray:
        """The measured state in NAMES order, waiting for joint states and odometry younger than `fresh` s
        (any age when `fresh` is infinite)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                joints, base = self.joint_state, self.odometry
            now = time.monotonic()
            if (
                joints
                and base
                and now - joints[0] < fresh
                and now - base[0] < fresh
                and all(name in joints[1] for name in NAMES[3:])
            ):
                return np.array([*base[1], *(joints[1][name] for name in NAMES[3:])])
            time.sleep(0.02)
        raise AssertionError("no fresh joint states and odometry from the controller")

    def freeze(self, joints: str) -> None:
        self.freeze_publisher.publish(String(data=joints))
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            with self.lock:
                if self.frozen == joints:
                    return
            time.sleep(0.02)
        raise AssertionError(f"the echo controller did not confirm freezing {joints!r}")

    def commands_since(self, since: float) -> dict[str, list[JointTrajectory]]:
        with self.lock:
            return {group: [m for t, m in messages if t >= since] for group, messages in self.commands.items()}

    def execute(
        self,
        plan: Plan,
        when: Callable[[ExecutePlan.Feedback], bool] | None = None,
        then: Callable[[object], bool | None] | None = None,
        timeout: float = 30.0,
    ) -> Outcome:
        """Sends the plan and waits for the result; `then(goal_handle)` runs once, at the first feedback for which
        `when` holds, and when it returns True the wait ends without a result."""
        assert self.client.wait_for_server(timeout_sec=30.0), "no executor action server"
        outcome = Outcome(None, None)
        triggered = threading.Event()

        def on_feedback(message) -> None:
            outcome.feedback.append(message.feedback)

        goal_future = self.in_spin_thread(
            lambda: self.client.send_goal_async(ExecutePlan.Goal(plan=plan), feedback_callback=on_feedback)
        )
        deadline = time.monotonic() + timeout
        while not goal_future.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        goal_handle = goal_future.result()
        assert goal_handle is not None and goal_handle.accepted, "the executor did not accept the goal"
        result_future = self.in_spin_thread(goal_handle.get_result_async)
        while not result_future.done() and time.monotonic() < deadline:
            if when is not None and not triggered.is_set() and outcome.feedback and when(outcome.feedback[-1]):
                triggered.set()
                if then(goal_handle) is True:
                    break
            time.sleep(0.01)
        if result_future.done():
            response = result_future.result()
            outcome.status, outcome.result, outcome.ended = response.status, response.result, time.time()
        return outcome


class Processes:
    """The executor and one controller process (echo or simulator); each started on demand."""

    def __init__(self, logs: Path):
        self.logs = logs
        self.executor: subprocess.Popen | None = None
        self.controller: subprocess.Popen | None = None
        self.controller_kind = ""

    def _start(self, name: str, command: list[str]) -> subprocess.Popen:
        log = open(self.logs / f"{name}-{time.monotonic_ns()}.log", "w")
        process = subprocess.Popen(command, env=node_env(), stdout=log, stderr=subprocess.STDOUT, text=True)
        process.log_path = Path(log.name)
        log.close()
        return process

    def ensure_executor(self) -> bool:
        """Runs the executor unless it runs; True when it started it."""
        if self.executor is not None and self.executor.poll() is None:
            return False
        self.executor = self._start("executor", [sys.executable, "-m", "rlgp_planner.executor_node"])
        return True

    def use_controller(self, kind: str) -> bool:
        """Runs the echo controller or the simulator (stopping the other); True when it started one."""
        if self.controller is not None and self.controller.poll() is None and self.controller_kind == kind:
            return False
        self.stop_controller()
        if kind == "echo":
            command = [sys.executable, "-c", ECHO_CONTROLLER]
        else:
            command = [
                sys.executable,
                "-m",
                "rlgp_bringup_scripts.sim_robot_node",
                "--ros-args",
                "-p",
                f"robot_config:={ROBOT}",
                "-p",
                f"world_file:={WORLD}",
                "-p",
                f"snapshot_dir:={self.logs}",
            ]
        self.controller, self.controller_kind = self._start(kind, command), kind
        return True

    def stop_controller(self) -> None:
        if self.controller is not None:
            assert stop(self.controller) == 0, output(self.controller)
            self.controller = None


def output(process: subprocess.Popen) -> str:
    return process.log_path.read_text()


def stop(process: subprocess.Popen, timeout: float = 20.0) -> int:
    """Ctrl-C, then the exit code (killed if it does not end in time)."""
    if process.poll() is None:
        os.kill(process.pid, signal.SIGCONT)  # a stopped process cannot handle SIGINT
        process.send_signal(signal.SIGINT)
    try:
        return process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        return -999


@pytest.fixture(scope="module")
def processes(tmp_path_factory):
    running = Processes(tmp_path_factory.mktemp("executor_logs"))
    yield running
    running.stop_controller()
    if running.executor is not None:
        code = stop(running.executor)
        assert code == 0, f"executor exited with {code}:\n{output(running.executor)}"
        assert "Traceback" not in output(running.executor), output(running.executor)


@pytest.fixture(scope="module")
def bench():
    bench = Bench()
    yield bench
    bench.close()


def wait_until_ready(processes: Processes, bench: Bench, controller: str, timeout: float = 60.0) -> None:
    """Starts what is not running; after a start, retries a stand-still plan until the executor hears the controller
    (discovery takes a moment, and the executor waits for feedback only joint_state_timeout)."""
    started_controller = processes.use_controller(controller)
    if started_controller:
        bench.forget_feedback()
    started_executor = processes.ensure_executor()
    bench.state(timeout=timeout)
    if not (started_controller or started_executor):
        return
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        outcome = bench.execute(plan_message(np.zeros(1), bench.state()[None, :]))
        if outcome.result is not None and outcome.result.success:
            return
        time.sleep(0.2)
    raise AssertionError(f"the executor never executed a stand-still plan on the {controller}")


@pytest.fixture
def echo(processes, bench):
    wait_until_ready(processes, bench, "echo")
    bench.freeze("")
    return processes


def assert_holds_at(commands: dict[str, list[JointTrajectory]], measured: np.ndarray, tolerance: float = 0.02) -> None:
    """The last message on each controller topic is a single-point hold at the measured position (the gripper: at
    its command, which is where it stands in these plans, as they do not move it)."""
    groups = {
        "base": (BASE_JOINTS, measured[:3]),
        "arm": (ARM_JOINTS, measured[3:8]),
        "gripper": ((GRIPPER_JOINT,), measured[8:]),
    }
    for group, (names, expected) in groups.items():
        assert commands[group], f"no hold published on {TOPICS[group]}"
        hold = commands[group][-1]
        assert tuple(hold.joint_names) == names and len(hold.points) == 1, hold
        positions = np.array(hold.points[0].positions)
        if group == "base":
            positions[2] = wrap_angle(positions[2])
        np.testing.assert_allclose(positions, expected, atol=tolerance, err_msg=f"{group} hold")
        assert seconds(hold.points[0].time_from_start) <= 0.2


def test_a_plan_runs_on_three_synchronised_streams_and_succeeds(echo, bench):
    start = bench.state()
    times, rows = linear_plan(
        start,
        {
            "odom_x": 0.3,
            "odom_y": -0.1,
            "odom_t": 0.4,
            "arm_lift_joint": 0.1,
            "arm_flex_joint": -0.3,
            "wrist_flex_joint": -0.3,
            GRIPPER_JOINT: -0.7,
        },
        2.0,
    )
    sent = time.time()
    outcome = bench.execute(plan_message(times, rows))
    assert outcome.status == GoalStatus.STATUS_SUCCEEDED and outcome.result.success, outcome.result
    assert outcome.result.max_tracking_error < 0.05
    # the controllers got one message each, on one time grid with one stamp half a second after the goal
    commands = bench.commands_since(sent)
    assert [len(commands[group]) for group in TOPICS] == [1, 1, 1]
    stamps = {seconds(commands[group][0].header.stamp) for group in TOPICS}
    assert len(stamps) == 1 and sent + START_DELAY - 0.05 < stamps.pop() < sent + START_DELAY + 0.5
    for group, names, columns in (
        ("base", BASE_JOINTS, slice(0, 3)),
        ("arm", ARM_JOINTS, slice(3, 8)),
        ("gripper", (GRIPPER_JOINT,), slice(8, 9)),
    ):
        message = commands[group][0]
        assert tuple(message.joint_names) == names
        np.testing.assert_allclose([seconds(p.time_from_start) for p in message.points], times, atol=1e-9)
        np.testing.assert_allclose([p.positions for p in message.points], rows[:, columns], atol=1e-12)
    progress = [f.progress for f in outcome.feedback]
    # feedback_rate is 10 Hz over a 2.5 s plan; a busy machine may drop a few, never the order or the end
    assert len(progress) >= 10 and progress == sorted(progress) and progress[-1] > 0.9
    assert max(f.tracking_error for f in outcome.feedback) < 0.05
    final = bench.state()
    final[2] = rows[-1, 2] + wrap_angle(final[2] - rows[-1, 2])  # odometry's yaw is wrapped, the plan's is not
    np.testing.assert_allclose(final, rows[-1], atol=1e-3)


def test_malformed_plans_get_messages_and_the_node_keeps_serving(echo, bench):
    start = bench.state()
    times, rows = linear_plan(start, {"arm_lift_joint": 0.05}, 1.0, steps=4)
    with_nan = rows.copy()
    with_nan[2, 4] = math.nan
    backwards = times.copy()
    backwards[3] = backwards[1]
    cases = [
        (plan_message(times, with_nan), ["non-finite", "arm_flex_joint"]),
        (plan_message(times, rows[:, 3:8], NAMES[3:8]), ["lack", "odom_x"]),
        (plan_message(backwards, rows), ["increase", "point 3"]),
        (plan_message(times[:0], rows[:0]), ["no points"]),
    ]
    for plan, words in cases:
        outcome = bench.execute(plan)
        assert outcome.status == GoalStatus.STATUS_ABORTED and not outcome.result.success
        assert outcome.result.message.startswith("rejected plan: ")
        for word in words:
            assert word in outcome.result.message
    assert echo.executor.poll() is None, "the executor died on a bad plan"
    outcome = bench.execute(plan_message(times, rows))
    assert outcome.status == GoalStatus.STATUS_SUCCEEDED and outcome.result.success, outcome.result.message


def test_a_plan_starting_far_from_the_robot_is_refused_even_when_its_first_point_comes_later(echo, bench):
    """The first point 1.5 m from the measured base at time_from_start 2 s: refused before anything is sent (it was
    accepted once, and the base was commanded to 0.75 m/s, its limit 0.2 m/s, until the tracking abort)."""
    start = bench.state()
    far = start.copy()
    far[0] += 1.5
    times, rows = linear_plan(far, {"arm_lift_joint": 0.05}, 1.0, steps=4)
    outcome = bench.execute(plan_message(times + 2.0, rows))
    assert outcome.status == GoalStatus.STATUS_ABORTED and not outcome.result.success
    assert outcome.result.message.startswith("rejected plan: the robot is not at the plan's start"), (
        outcome.result.message
    )
    assert "base position error 1.500 m" in outcome.result.message
    np.testing.assert_allclose(bench.state()[:2], start[:2], atol=0.01)


def test_a_frozen_arm_joint_aborts_on_tracking_error_and_holds(echo, bench):
    start = bench.state()
    times, rows = linear_plan(start, {"odom_x": -0.2, "arm_flex_joint": -0.8}, 2.0)
    bench.freeze("arm_flex_joint")
    sent = time.time()
    outcome = bench.execute(plan_message(times, rows))
    assert outcome.status == GoalStatus.STATUS_ABORTED and not outcome.result.success
    for word in ("tracking error", "arm_flex_joint", "max_arm_error 0.250"):
        assert word in outcome.result.message
    assert 0.25 <= outcome.result.max_tracking_error < 0.35  # 0.4 rad/s, checked at 10 Hz
    time.sleep(0.2)
    measured = bench.state()
    assert_holds_at(bench.commands_since(sent), measured)
    assert measured[4] == pytest.approx(start[4], abs=1e-9)  # the frozen joint never moved
    time.sleep(0.5)
    np.testing.assert_allclose(bench.state(), measured, atol=1e-6)  # the hold stopped the robot


def test_a_stopped_controller_aborts_on_missing_joint_states_and_gets_a_hold(echo, bench):
    start = bench.state()
    times, rows = linear_plan(start, {"odom_y": 0.3, "arm_lift_joint": 0.15, "wrist_roll_joint": 0.6}, 2.0)
    stopped = {}

    def stop_controller(goal_handle) -> None:
        os.kill(echo.controller.pid, signal.SIGSTOP)
        stopped["at"] = time.time()

    sent = time.time()
    try:
        outcome = bench.execute(plan_message(times, rows), when=lambda f: f.progress > 0.3, then=stop_controller)
    finally:
        os.kill(echo.controller.pid, signal.SIGCONT)
    assert outcome.status == GoalStatus.STATUS_ABORTED and not outcome.result.success
    message = outcome.result.message
    # both feedback streams went quiet together: whichever tripped first, the message gives the age of both
    assert "feedback lost" in message and "joint_state_timeout 0.50 s" in message
    assert "joint states" in message and "/joint_states" in message and f"odometry on {ODOM_TOPIC}" in message
    ages = [float(age) for age in re.findall(r"(?:for|last received) ([0-9.]+) s", message)]
    assert len(ages) == 2 and 0.5 <= ages[0] < 1.0, message
    assert 0.4 <= outcome.ended - stopped["at"] < 1.2  # its last messages left a little before the stop
    # the hold is the last position the controller reported (the executor and this test heard the same messages,
    # but over best effort: within a few of the controller's 10 ms steps)
    assert_holds_at(bench.commands_since(sent), bench.state(fresh=math.inf), tolerance=0.01)


def test_ctrl_c_during_a_plan_holds_the_robot_and_exits_cleanly(echo, bench):
    start = bench.state()
    times, rows = linear_plan(start, {"odom_x": 0.2, "arm_flex_joint": 0.3}, 2.0)
    executor = echo.executor
    codes = {}

    def interrupt(goal_handle) -> None:
        executor.send_signal(signal.SIGINT)
        codes["exit"] = executor.wait(timeout=15.0)
        return True  # no result can come from a process that has gone

    sent = time.time()
    bench.execute(plan_message(times, rows), when=lambda f: f.progress > 0.3, then=interrupt, timeout=20.0)
    assert codes["exit"] == 0, output(executor)
    assert "Traceback" not in output(executor), output(executor)
    time.sleep(0.3)
    assert_holds_at(bench.commands_since(sent), bench.state())


def test_a_second_goal_while_one_runs_is_refused_and_the_first_goes_on(echo, bench):
    start = bench.state()
    times, rows = linear_plan(start, {"arm_lift_joint": 0.1}, 1.5)
    second: dict[str, Outcome] = {}

    def send_another(goal_handle) -> None:
        second["outcome"] = bench.execute(plan_message(times, rows))

    outcome = bench.execute(plan_message(times, rows), when=lambda f: f.progress > 0.2, then=send_another)
    refused = second["outcome"]
    assert refused.status == GoalStatus.STATUS_ABORTED and not refused.result.success
    assert "already executing" in refused.result.message
    assert outcome.status == GoalStatus.STATUS_SUCCEEDED and outcome.result.success, outcome.result.message


def test_cancel_holds_the_robot_and_ends_cancelled(echo, bench):
    start = bench.state()
    times, rows = linear_plan(start, {"odom_x": 0.3, "odom_t": -0.5, "arm_roll_joint": 0.8}, 2.0)

    def cancel(goal_handle) -> None:
        bench.in_spin_thread(goal_handle.cancel_goal_async)

    sent = time.time()
    outcome = bench.execute(plan_message(times, rows), when=lambda f: f.progress > 0.3, then=cancel)
    assert outcome.status == GoalStatus.STATUS_CANCELED and not outcome.result.success
    assert "cancelled" in outcome.result.message
    time.sleep(0.3)
    measured = bench.state()
    assert_holds_at(bench.commands_since(sent), measured)
    moved = np.abs(measured - start)
    assert 0.05 < moved[0] < 0.25 and 0.1 < moved[5] < 0.7  # stopped part-way
    time.sleep(0.5)
    np.testing.assert_allclose(bench.state(), measured, atol=1e-6)


@pytest.fixture
def simulator(processes, bench):
    if not SIMULATOR.is_file():
        pytest.skip(f"{SIMULATOR.relative_to(REPO)} is not written yet")
    wait_until_ready(processes, bench, "sim")  # the simulator loads the robot and the world first
    return processes


def test_a_short_plan_succeeds_on_the_simulated_hsr_in_the_pick_and_place_world(simulator, bench):
    from rlgp_interfaces.msg import SimState

    contact_events = []
    bench.node.create_subscription(SimState, "/sim/state", lambda m: contact_events.append(m.contact_events), 10)
    start = bench.state()
    # in the open middle of the scene (tables 1.6 m away and more): a base, arm and gripper motion at once
    times, rows = linear_plan(
        start,
        {
            "odom_x": 0.25,
            "odom_y": 0.1,
            "odom_t": 0.3,
            "arm_lift_joint": 0.1,
            "arm_flex_joint": -0.4,
            "wrist_flex_joint": 0.3,
            GRIPPER_JOINT: -0.6,
        },
        3.0,
        steps=12,
    )
    outcome = bench.execute(plan_message(times, rows))
    assert outcome.status == GoalStatus.STATUS_SUCCEEDED and outcome.result.success, outcome.result.message
    assert outcome.result.max_tracking_error < 0.1
    final = bench.state()
    np.testing.assert_allclose(final[:2], rows[-1, :2], atol=0.03)
    assert abs(wrap_angle(final[2] - rows[-1, 2])) < 0.05
    np.testing.assert_allclose(final[3:8], rows[-1, 3:8], atol=0.05)
    assert final[8] == pytest.approx(rows[-1, 8], abs=0.1)
    assert contact_events and max(contact_events) == 0, "the robot touched furniture"
