"""ROS 2 node `sim_robot`: the pybullet stand-in robot (the HSR by default) behind the real robot's controller
and sensor topics.

Subscribes (trajectory_msgs/JointTrajectory, joint_trajectory_controller topic semantics; see sim_robot.py):
  base_topic (odom_x, odom_y, odom_t), arm_topic (the 5 arm joints), gripper_topic (hand_motor_joint).
Publishes: joint_states_topic (sensor_msgs/JointState: arm, gripper and head joints, no odom joints, like the
robot), wheel_odom_topic and odom_topic (nav_msgs/Odometry odom -> base_footprint, twist in base_footprint from
finite differences) at publish_rate; sim_state_topic (rlgp_interfaces/SimState: ground truth for tests) at
state_rate. Service /sim/save_snapshot (std_srvs/Trigger): a TinyRenderer PNG in snapshot_dir, its path in message.
Physics steps in a thread of its own at real_time_factor x wall-clock time, and the same thread publishes the joint
states and odometry (a timer on the executor would compete with the callbacks for the GIL and the lock, and its
messages would be late exactly when the physics is). Stamps and trajectory start times map sim time to wall time
through one clock origin, so a simulation that falls behind (a loaded machine) shows up as older stamps, not as
tracking error. A malformed trajectory is rejected with a warning and changes nothing.
Without robot_config or world_file (started bare, as `ros2 run` does) it simulates the packaged HSR in the packaged
pick_and_place world.
"""

from __future__ import annotations

import functools
import math
import multiprocessing
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

from geometry_msgs.msg import Pose
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.time import Time
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from rlgp_core.errors import RlgpError
from rlgp_core.robot_model import load_robot
from rlgp_core.world import load_world
from rlgp_interfaces.msg import SimState as SimStateMsg
from rlgp_ros_common.messages import stamp_seconds
from rlgp_ros_common.ros_node_runner import NodeParameter, declare_parameters, run_node

from .paths import config_dir
from .sim_robot import Camera, SimRobot, SimState

MAX_LAG = 2.0  # s the simulation may fall behind the wall clock (and catch up) before it skips ahead


def pose_message(X) -> Pose:
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in X[:3, 3])
    x, y, z, w = Rotation.from_matrix(X[:3, :3]).as_quat()
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = (
        float(x),
        float(y),
        float(z),
        float(w),
    )
    return pose


PARAMETERS = {
    "robot_config": NodeParameter("", "robot config YAML; empty: the packaged HSR"),
    "world_file": NodeParameter("", "world YAML to simulate; empty: the packaged pick_and_place world"),
    "physics_rate": NodeParameter(240.0, "Hz of the physics steps (the simulated controllers step with them)", 100.0),
    "publish_rate": NodeParameter(100.0, "Hz of joint states and odometry", 1e-3),
    "state_rate": NodeParameter(10.0, "Hz of the object poses and contacts on sim_state_topic", 1e-3),
    "real_time_factor": NodeParameter(1.0, "simulated seconds per wall-clock second", 1e-3),
    "base_topic": NodeParameter("/omni_base_controller/joint_trajectory", "base trajectories it follows"),
    "arm_topic": NodeParameter("/arm_trajectory_controller/joint_trajectory", "arm trajectories it follows"),
    "gripper_topic": NodeParameter("/gripper_controller/joint_trajectory", "gripper trajectories it follows"),
    "joint_states_topic": NodeParameter("/joint_states", "joint states it publishes"),
    "wheel_odom_topic": NodeParameter("/omni_base_controller/wheel_odom", "wheel odometry it publishes"),
    "odom_topic": NodeParameter("/odom", "odometry it publishes"),
    "sim_state_topic": NodeParameter("/sim/state", "object poses and contact events it publishes"),
    "odom_frame": NodeParameter("odom", "frame of the odometry it publishes"),
    "base_frame": NodeParameter("base_footprint", "child frame of that odometry (the base)"),
    "snapshot_dir": NodeParameter(
        str(Path(tempfile.gettempdir()) / "sim_robot_snapshots"), "folder of the ~/snapshot service's pictures"
    ),
}


class SimRobotNode(Node):
    def __init__(self):
        super().__init__("sim_robot")
        get = declare_parameters(self, PARAMETERS).__getitem__
        # started bare (as `ros2 run` does): the packaged HSR in the packaged world, as the reachability service
        robot_config = get("robot_config") or str(config_dir() / "robots" / "hsrb.yaml")
        world_file = get("world_file") or str(config_dir() / "worlds" / "pick_and_place.yaml")
        rates = {name: float(get(name)) for name in ("publish_rate", "state_rate", "real_time_factor")}
        robot, world = load_robot(robot_config), load_world(world_file)
        overview = Camera.overlooking(world)
        # dynamic typing: [1, 2, 3] (integers) is as good a position as [1.0, 2.0, 3.0]; the default overlooks the world
        for name, default in (("camera_eye", overview.eye), ("camera_target", overview.target)):
            description = f"{name[7:]} of the snapshot camera (x, y, z in m)"
            self.declare_parameter(
                name, list(default), ParameterDescriptor(description=description, dynamic_typing=True, read_only=True)
            )
        # Camera checks that each is 3 finite numbers
        eye, target = (tuple(self.get_parameter(name).value) for name in ("camera_eye", "camera_target"))
        camera = Camera(eye, target)
        self.sim = SimRobot(robot, world, physics_rate=float(get("physics_rate")), camera=camera)
        self.real_time_factor = rates["real_time_factor"]
        self.publish_period = 1.0 / rates["publish_rate"]
        self.snapshot_dir = Path(get("snapshot_dir"))
        self.odom_frame, self.base_frame = get("odom_frame"), get("base_frame")
        self.base_joints = set(self.sim.groups["base"])
        self._lock = threading.Lock()  # pybullet's client is not thread-safe
        self._snapshots = 0
        self._last_base: tuple[float, float, float, float] | None = None  # sim time, x, y, yaw of the last odometry
        self._twist = (0.0, 0.0, 0.0)  # base-frame vx, vy, yaw rate of the last odometry

        for group in ("base", "arm", "gripper"):
            self.create_subscription(
                JointTrajectory,
                get(f"{group}_topic"),
                functools.partial(self.on_trajectory, group),
                10,
            )
        self.joint_state_publisher = self.create_publisher(JointState, get("joint_states_topic"), 10)
        self.odom_publishers = [
            self.create_publisher(Odometry, get(name), 10) for name in ("wheel_odom_topic", "odom_topic")
        ]
        self.state_publisher = self.create_publisher(SimStateMsg, get("sim_state_topic"), 10)
        # snapshots render in a process of their own (TinyRenderer holds the GIL for a good part of a second), and
        # the service waits for it in a callback group of its own, so commands keep arriving meanwhile
        self._renderer = SnapshotRenderer(robot_config, world_file, camera)
        self.create_service(
            Trigger, "/sim/save_snapshot", self.on_save_snapshot, callback_group=MutuallyExclusiveCallbackGroup()
        )
        self.create_timer(1.0 / rates["state_rate"], self.publish_sim_state)

        self._set_clock_origin()
        self._stop = threading.Event()
        self._stepper = threading.Thread(target=self._step_in_real_time, name="sim_robot_physics", daemon=True)
        self._stepper.start()
        self.get_logger().info(
            f"sim_robot ready: robot {robot.config.name}, world {world.name}, physics {1.0 / self.sim.dt:g} Hz"
        )

    # ----- physics thread ----------------------------------------------------------------------------------
    def _step_in_real_time(self) -> None:
        next_publish = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            behind = self._sim_time_at(now) - self.sim.time
            if behind > MAX_LAG:
                self.get_logger().warning(
                    f"physics fell {behind:.2f} s behind the wall clock; skipping ahead", throttle_duration_sec=5.0
                )
                self._set_clock_origin()
            elif behind >= self.sim.dt:
                with self._lock:
                    self.sim.step()
            if now >= next_publish:
                self.publish_sensors()
                next_publish = max(next_publish + self.publish_period, now)
            elif behind < self.sim.dt:
                self._stop.wait(min((self.sim.dt - behind) / self.real_time_factor, next_publish - now))

    def _set_clock_origin(self) -> None:
        """From now on, sim time `sim.time` is this instant (monotonic clock, and the node's clock for stamps)."""
        with self._lock:
            self._origin = (time.monotonic(), self.get_clock().now().nanoseconds * 1e-9, self.sim.time)

    def _sim_time_at(self, monotonic: float) -> float:
        wall, _, sim = self._origin
        return sim + (monotonic - wall) * self.real_time_factor

    def _stamp_of(self, sim_time: float) -> Time:
        """The node-clock time at which the simulation is meant to be at `sim_time`."""
        _, clock, sim = self._origin
        return Time(
            nanoseconds=int(round((clock + (sim_time - sim) / self.real_time_factor) * 1e9)),
            clock_type=self.get_clock().clock_type,
        )

    def stop(self) -> None:
        self._stop.set()
        self._stepper.join(timeout=5.0)

    def destroy_node(self) -> None:
        super().destroy_node()
        self.sim.close()  # after the executor stopped: no callback touches pybullet any more
        self._renderer.close()

    def _sim_time_of(self, stamp) -> float | None:
        """Sim time of a header stamp (None for a zero stamp: start now)."""
        if stamp.sec == 0 and stamp.nanosec == 0:
            return None
        _, clock, sim = self._origin
        return sim + (Time.from_msg(stamp).nanoseconds * 1e-9 - clock) * self.real_time_factor

    # ----- callbacks ---------------------------------------------------------------------------------------
    def on_trajectory(self, group: str, message: JointTrajectory) -> None:
        times = [stamp_seconds(point.time_from_start) for point in message.points]
        positions = [list(point.positions) for point in message.points]
        try:
            with self._lock:
                self.sim.command(
                    group, list(message.joint_names), times, positions, self._sim_time_of(message.header.stamp)
                )
        except RlgpError as error:
            self.get_logger().warning(f"rejected {group} trajectory: {error}")

    def publish_sensors(self) -> None:
        with self._lock:
            state = self.sim.state()
        stamp = self._stamp_of(state.time).to_msg()
        joints = JointState()
        joints.header.stamp = stamp
        joints.name = [name for name in state.joint_positions if name not in self.base_joints]
        joints.position = [float(state.joint_positions[name]) for name in joints.name]
        joints.velocity = [float(state.joint_velocities[name]) for name in joints.name]
        self.joint_state_publisher.publish(joints)
        odometry = self.odometry(state)
        odometry.header.stamp = stamp
        for publisher in self.odom_publishers:
            publisher.publish(odometry)

    def odometry(self, state: SimState) -> Odometry:
        x, y, yaw = (state.joint_positions[name] for name in self.sim.groups["base"])
        message = Odometry()
        message.header.frame_id, message.child_frame_id = self.odom_frame, self.base_frame
        message.pose.pose = pose_message(state.X_WB)
        if self._last_base is not None and state.time > self._last_base[0]:
            last_time, last_x, last_y, last_yaw = self._last_base
            dt = state.time - last_time
            vx_W, vy_W = (x - last_x) / dt, (y - last_y) / dt
            # the twist is expressed in the child (base) frame; the yaw is unwrapped, so its difference is the turn
            self._twist = (
                math.cos(yaw) * vx_W + math.sin(yaw) * vy_W,
                -math.sin(yaw) * vx_W + math.cos(yaw) * vy_W,
                (yaw - last_yaw) / dt,
            )
        if self._last_base is None or state.time > self._last_base[0]:
            self._last_base = (state.time, x, y, yaw)
        # no physics step since the last message: the base moves as it did
        twist = message.twist.twist
        twist.linear.x, twist.linear.y, twist.angular.z = self._twist
        return message

    def publish_sim_state(self) -> None:
        with self._lock:
            state = self.sim.state()
        message = SimStateMsg()
        message.stamp = self._stamp_of(state.time).to_msg()
        message.object_names = list(state.object_poses)
        message.object_poses = [pose_message(X) for X in state.object_poses.values()]
        message.held_object = state.held_object or ""
        message.robot_contacts = list(state.robot_contacts)
        message.contact_events = state.contact_events
        message.drawer_names = list(state.drawer_openings)
        message.drawer_openings = [float(v) for v in state.drawer_openings.values()]
        self.state_publisher.publish(message)

    def on_save_snapshot(self, request, response):
        self._snapshots += 1
        with self._lock:
            state = self.sim.state()
        ok, message = self._renderer.render(state, self.snapshot_dir / f"snapshot_{self._snapshots:03d}.png")
        response.success, response.message = ok, message if ok else f"snapshot failed: {message}"
        return response


def _render_snapshots(connection, robot_config: str, world_file: str, camera: Camera) -> None:
    """The renderer process: its own pybullet copy of the scene, posed from each state it is sent."""
    os.nice(10)  # a picture may wait; the simulation's joint states and odometry may not
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C to the group is the node's to handle: it closes us
    sim = SimRobot(load_robot(robot_config), load_world(world_file), camera=camera)
    try:
        while True:
            job = connection.recv()
            if job is None:
                return
            state, path = job
            try:
                sim.show(state)
                connection.send((True, str(sim.save_snapshot(path))))
            except (OSError, RlgpError) as error:
                connection.send((False, str(error)))
    finally:
        sim.close()


class SnapshotRenderer:
    def __init__(self, robot_config: str, world_file: str, camera: Camera):
        context = multiprocessing.get_context("spawn")  # no fork of a process that runs DDS threads
        self._connection, child = context.Pipe()
        self._process = context.Process(
            target=_render_snapshots, args=(child, robot_config, world_file, camera), daemon=True
        )
        self._process.start()
        self._lock = threading.Lock()

    def render(self, state: SimState, path: Path, timeout: float = 30.0) -> tuple[bool, str]:
        with self._lock:
            if not self._process.is_alive():
                return False, "the renderer process is not running"
            self._connection.send((state, path))
            if not self._connection.poll(timeout):
                return False, f"no image within {timeout:.0f} s"
            return self._connection.recv()

    def close(self) -> None:
        if self._process.is_alive():
            self._connection.send(None)
            self._process.join(timeout=5.0)
        if self._process.is_alive():
            self._process.kill()


def main(args: list[str] | None = None) -> int:
    # two threads: the snapshot service waits in one while the other takes commands; every pybullet call of the
    # simulation itself happens under the node's lock
    return run_node(SimRobotNode, "sim_robot", args, threads=2)


if __name__ == "__main__":
    sys.exit(main())
