"""The pybullet stand-in HSR: trajectory following, velocity limits, the holonomic base, grasping with the fingers,
furniture contacts, and the sim_robot node over DDS (topics, ground truth, snapshots, bad messages, Ctrl-C)."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from robot_helpers import HSR_PLANNER_VELOCITY, node_env

from rlgp_bringup_scripts.sim_robot import Camera, SimRobot
from rlgp_core.errors import ConfigError, QueryError
from rlgp_core.world import load_world
from rlgp_ros_common.messages import stamp_seconds

# Real processes on a shared 2-core machine: a scheduling hiccup of a second can starve a real-time feedback
# stream; a test that fails is run again (at most twice) before it counts, and every run asserts the same.
pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[1]
ROBOT_CONFIG = REPO / "ros_ws/src/rlgp_description/config/robots/hsrb.yaml"
WORLDS = REPO / "ros_ws/src/rlgp_description/config/worlds"
BASE = ("odom_x", "odom_y", "odom_t")
ARM = ("arm_lift_joint", "arm_flex_joint", "arm_roll_joint", "wrist_flex_joint", "wrist_roll_joint")
GRIPPER = "hand_motor_joint"
# hsrb.urdf: each finger's inner face sits 0.0022 + 0.05435 * hand_motor from the palm centre line
FINGER_OFFSET, FINGER_PER_RAD = 0.0022, 0.05435
# arm stretched forward, palm facing down (arm_flex + wrist_flex = -pi), fingers closing along the world y axis
PALM_DOWN = {
    "arm_flex_joint": -math.pi / 2,
    "arm_roll_joint": 0.0,
    "wrist_flex_joint": -math.pi / 2,
    "wrist_roll_joint": 0.0,
}


@pytest.fixture
def pick_world():
    return load_world(WORLDS / "pick_and_place.yaml")


@pytest.fixture
def sim(robot, pick_world):
    with SimRobot(robot, pick_world) as simulation:
        yield simulation


def record(sim: SimRobot, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Sim times and measured planning configurations after each physics step."""
    times, qs = [], []
    for _ in range(int(round(duration / sim.dt))):
        sim.step()
        times.append(sim.time)
        qs.append(sim.planning_configuration())
    return np.array(times), np.array(qs)


def palm_pose_in_base(robot, arm: dict[str, float]) -> np.ndarray:
    q = np.zeros(robot.nq)
    for name, value in arm.items():
        q[robot.joint_names.index(name)] = value
    return robot.frame_pose(q)


def arm_row(arm: dict[str, float]) -> list[float]:
    return [arm[name] for name in ARM]


def pybullet_link_pose(sim: SimRobot, link: str) -> np.ndarray:
    state = p.getLinkState(sim.body, sim.link_index[link], computeForwardKinematics=True, physicsClientId=sim.client)
    X = np.eye(4)
    X[:3, :3] = np.reshape(p.getMatrixFromQuaternion(state[5]), (3, 3))
    X[:3, 3] = state[4]
    return X


# ----------------------------------------------------------------------------- trajectory following


def test_arm_follows_a_multi_point_trajectory_and_ends_on_its_last_point(sim):
    start = sim.planning_configuration()[3:]
    times = [1.5, 3.0, 4.0]
    points = [[0.15, -0.6, -0.5, -1.2, 0.4], [0.3, -1.0, 0.3, -0.6, -0.3], [0.25, -0.8, 0.0, -0.9, 0.0]]
    sim.command("arm", ARM, times, points)
    t, qs = record(sim, 4.5)
    # an independent reading of the contract: linear interpolation from the start posture through the points
    expected = np.column_stack(
        [np.interp(t, [0.0] + times, [start[j]] + [row[j] for row in points]) for j in range(len(ARM))]
    )
    tracking = np.abs(qs[:, 3:] - expected).max()
    assert tracking < 0.01, f"arm left the interpolated trajectory by {tracking:.4f}"
    final_error = np.abs(qs[t > 4.05][:, 3:] - points[-1]).max()
    assert final_error < 1e-3, f"arm is {final_error:.2e} from the last point after the trajectory end"
    assert np.abs(qs[:, :3]).max() < 1e-6, "the base moved although only the arm was commanded"


def test_commands_are_rate_limited_to_the_joint_velocity_limits(sim):
    # "go here" within 50 ms: far beyond every limit, so each joint moves at its own limit
    base_goal, arm_goal = [-0.5, -0.3, 1.5], [0.6, -1.5, 0.5, 0.5, 1.2]
    sim.command("base", BASE, [0.05], [base_goal])
    sim.command("arm", ARM, [0.05], [arm_goal])
    t, qs = record(sim, 5.0)
    speeds = np.abs(np.diff(qs, axis=0)).max(axis=0) / sim.dt
    limits = np.array([HSR_PLANNER_VELOCITY[name] for name in BASE + ARM])  # hsrb.yaml gives them the robot
    assert np.all(speeds <= limits * 1.02), dict(zip(BASE + ARM, speeds.round(4)))
    assert np.all(speeds >= limits * 0.98), "joints should move at their limits towards a far goal"
    start = np.r_[0.0, 0.0, 0.0, sim.robot.home[3:]]
    goal = np.r_[base_goal, arm_goal]
    for k, name in enumerate(BASE + ARM):
        reached = t[np.argmax(np.abs(qs[:, k] - goal[k]) < 1e-3)]
        assert reached == pytest.approx(abs(goal[k] - start[k]) / limits[k], abs=0.05), name


def test_base_goes_to_commanded_odom_poses_with_an_unwrapped_yaw(sim):
    sim.command("base", BASE, [3.0, 7.5], [[-0.3, 0.4, 2.0], [-0.5, 0.2, 4.0]])
    sim.run(8.0)
    q = sim.planning_configuration()
    assert q[:3] == pytest.approx([-0.5, 0.2, 4.0], abs=1e-3)
    # where pybullet put the robot's base link: the pose the odom joints stand for
    X_WB = pybullet_link_pose(sim, "base_footprint")
    assert X_WB[:3, 3] == pytest.approx([-0.5, 0.2, 0.0], abs=1e-3)
    assert math.atan2(X_WB[1, 0], X_WB[0, 0]) == pytest.approx(4.0 - 2 * math.pi, abs=1e-3)
    assert sim.state().X_WB == pytest.approx(X_WB, abs=1e-3)
    # the same heading written wrapped is the same pose: the base does not turn a full circle back
    sim.command("base", BASE, [1.0], [[-0.5, 0.2, 4.0 - 2 * math.pi]])
    _, qs = record(sim, 1.5)
    assert np.abs(qs[:, 2] - 4.0).max() < 1e-3


def test_a_trajectory_stamped_in_the_future_waits_for_its_start(sim):
    sim.command("arm", ("arm_lift_joint",), [1.0], [[0.15]], start_time=sim.time + 1.0)
    t, qs = record(sim, 2.5)
    lift = qs[:, 3]
    assert np.abs(lift[t < 1.0]).max() < 1e-6
    assert np.interp(1.5, t, lift) == pytest.approx(0.075, abs=0.005)
    assert lift[-1] == pytest.approx(0.15, abs=1e-3)


def test_an_empty_trajectory_stops_the_joints_where_they_are(sim):
    sim.command("base", BASE, [5.0], [[1.0, 0.0, 0.0]])
    sim.run(1.0)
    sim.command("base", BASE, [], [])
    stopped = sim.planning_configuration()[0]
    sim.run(1.0)
    assert 0.15 < stopped < 0.25
    assert sim.planning_configuration()[0] == pytest.approx(stopped, abs=0.01)


def test_malformed_commands_are_rejected_and_change_nothing(sim):
    sim.command("arm", ("arm_lift_joint",), [2.0], [[0.2]])
    bad = {
        "unknown joint": ("arm", ("arm_lift_joint", "elbow_joint"), [1.0], [[0.1, 0.1]]),
        "joint of another group": ("arm", ("odom_x",), [1.0], [[0.1]]),
        "unknown group": ("head", ("arm_lift_joint",), [1.0], [[0.1]]),
        "NaN position": ("arm", ("arm_lift_joint", "arm_flex_joint"), [1.0], [[math.nan, -0.2]]),
        "infinite time": ("arm", ("arm_lift_joint",), [math.inf], [[0.1]]),
        "times not increasing": ("arm", ("arm_lift_joint",), [1.0, 1.0], [[0.1], [0.2]]),
        "negative time": ("arm", ("arm_lift_joint",), [-1.0], [[0.1]]),
        "short point": ("arm", ("arm_lift_joint", "arm_flex_joint"), [1.0, 2.0], [[0.1, -0.2], [0.1]]),
        "outside the joint limits": ("arm", ("arm_lift_joint", "arm_flex_joint"), [1.0], [[0.1, 0.5]]),
        "duplicate joint": ("arm", ("arm_lift_joint", "arm_lift_joint"), [1.0], [[0.1, 0.1]]),
    }
    for label, (group, names, times, points) in bad.items():
        with pytest.raises(QueryError, match="sim_robot") as raised:
            sim.command(group, names, times, points)
        assert str(raised.value), label
    sim.run(2.5)
    # the valid trajectory sent before is still the one followed
    assert sim.planning_configuration()[3] == pytest.approx(0.2, abs=1e-3)
    assert sim.planning_configuration()[4] == pytest.approx(0.0, abs=1e-3)


def test_bad_set_up_values_raise_config_errors(robot, pick_world):
    with pytest.raises(ConfigError, match="physics_rate"):
        SimRobot(robot, pick_world, physics_rate=50.0)
    with pytest.raises(ConfigError, match="eye"):
        Camera(eye=(0.0, math.nan, 1.0), target=(0.0, 0.0, 0.0))


# ----------------------------------------------------------------------------- grasping


def move_hand_around(sim: SimRobot, robot, target_W: np.ndarray, palm_height: float, approach: float = 0.15) -> None:
    """Palm down above target with the open fingers straddling it: reach out at the grasp height beside it, then
    drive the base the last `approach` metres along x so the fingers slide either side of the object."""
    X_BP = palm_pose_in_base(robot, {**PALM_DOWN, "arm_lift_joint": 0.0})
    arm = {**PALM_DOWN, "arm_lift_joint": palm_height - X_BP[2, 3]}
    base_x, base_y = target_W[0] - X_BP[0, 3], target_W[1] - X_BP[1, 3]
    sim.command("arm", ARM, [4.5], [arm_row(arm)])
    sim.run(5.0)
    sim.command("base", BASE, [2.0, 3.5], [[base_x - approach, base_y, 0.0], [base_x, base_y, 0.0]])
    sim.run(4.0)


def set_gripper(sim: SimRobot, value: float, duration: float = 2.0) -> None:
    sim.command("gripper", (GRIPPER,), [1.5], [[value]])
    sim.run(duration)


def lift_arm(sim: SimRobot, delta: float) -> None:
    q = sim.planning_configuration()
    sim.command("arm", ("arm_lift_joint",), [1.0], [[q[3] + delta]])
    sim.run(1.5)


def test_fingers_grasp_lift_and_release_an_object(sim, robot, pick_world):
    name = "box3"
    X_WO = pick_world.bodies[name].X_WB
    width = pick_world.bodies[name].primitives[0].size[0]
    resting_z = pick_world.surface_height("table1") + pick_world.bodies[name].primitives[0].size[2] / 2
    move_hand_around(sim, robot, X_WO[:3, 3], palm_height=X_WO[2, 3] + 0.07)
    state = sim.state()
    assert state.held_object is None and state.robot_contacts == ()
    palm = pybullet_link_pose(sim, "hand_palm_link")
    assert palm[:2, 3] == pytest.approx(X_WO[:2, 3], abs=3e-3), "the hand is not over the object"

    set_gripper(sim, robot.config.gripper_closed)
    state = sim.state()
    assert state.held_object == name
    # the fingers stopped on the object's faces instead of reaching the closed command
    assert state.joint_positions[GRIPPER] == pytest.approx((width / 2 - FINGER_OFFSET) / FINGER_PER_RAD, abs=0.03)
    before = state.object_poses[name]

    lift_arm(sim, 0.08)
    lifted = sim.state()
    assert lifted.held_object == name
    assert lifted.object_poses[name][2, 3] - before[2, 3] == pytest.approx(0.08, abs=3e-3)
    assert lifted.object_poses[name][:2, 3] == pytest.approx(before[:2, 3], abs=3e-3)

    set_gripper(sim, robot.config.gripper_open)
    released = sim.state()
    assert released.held_object is None
    X_released = released.object_poses[name]
    assert X_released[2, 3] == pytest.approx(resting_z, abs=3e-3), "the object did not fall back onto the table"
    assert X_released[:2, 3] == pytest.approx(before[:2, 3], abs=0.01)
    assert X_released[2, 2] > math.cos(0.05), "the object should land upright"
    assert released.contact_events == 0, "touching an object is not a furniture contact"
    others = {n: X for n, X in released.object_poses.items() if n != name}
    for other, X in others.items():
        assert X[:3, 3] == pytest.approx(pick_world.bodies[other].X_WB[:3, 3], abs=2e-3), f"{other} was disturbed"


def test_closing_on_nothing_holds_nothing(sim, robot, pick_world):
    set_gripper(sim, robot.config.gripper_closed)
    state = sim.state()
    assert state.held_object is None
    assert state.joint_positions[GRIPPER] == pytest.approx(robot.config.gripper_closed, abs=0.01)
    # a closed hand driven into an object pushes it along instead of picking it up
    X_WO = pick_world.bodies["box3"].X_WB
    move_hand_around(sim, robot, X_WO[:3, 3], palm_height=X_WO[2, 3] + 0.07)
    state = sim.state()
    assert state.held_object is None
    pushed = state.object_poses["box3"][:3, 3] - X_WO[:3, 3]
    assert pushed[0] > 0.02 and abs(pushed[2]) < 2e-3, f"box3 moved by {pushed.round(4).tolist()}"


def test_a_knob_grasp_pulls_the_drawer_open_without_furniture_contacts(robot):
    world = load_world(WORLDS / "table_clearing.yaml")
    drawer = world.drawers["drawer"]
    knob_W = world.knob_position("drawer")
    assert drawer.axis_W == pytest.approx([-1.0, 0.0, 0.0], abs=1e-6)  # the knob faces the robot at the origin
    with SimRobot(robot, world) as sim:
        # arm stretched forward, palm facing the knob 8 cm in front of its centre (fingertips short of the front)
        arm = {"arm_flex_joint": -math.pi / 2, "arm_roll_joint": 0.0, "wrist_flex_joint": 0.0, "wrist_roll_joint": 0.0}
        X_BP = palm_pose_in_base(robot, {**arm, "arm_lift_joint": 0.0})
        arm["arm_lift_joint"] = knob_W[2] - X_BP[2, 3]
        base = knob_W[:2] - X_BP[:2, 3] - [0.08, 0.0]
        sim.command("arm", ARM, [3.0], [arm_row(arm)])
        sim.command("base", BASE, [2.0, 4.0], [[base[0] - 0.15, base[1], 0.0], [base[0], base[1], 0.0]])
        sim.run(4.5)
        set_gripper(sim, robot.config.gripper_closed)
        assert sim.state().held_object == "knob"
        # backing off 0.2 m pulls the drawer out along its axis
        sim.command("base", BASE, [2.0], [[base[0] - 0.2, base[1], 0.0]])
        sim.run(2.5)
        state = sim.state()
        assert state.drawer_openings["drawer"] == pytest.approx(0.2, abs=0.02)
        set_gripper(sim, robot.config.gripper_open)
        sim.command("base", BASE, [1.5], [[base[0] - 0.4, base[1], 0.0]])
        sim.run(2.0)
        state = sim.state()
        assert state.held_object is None
        assert state.drawer_openings["drawer"] == pytest.approx(0.2, abs=0.02), "the released drawer stays open"
        assert state.contact_events == 0 and state.robot_contacts == ()


# ----------------------------------------------------------------------------- contacts


def test_driving_into_a_table_is_one_contact_episode_per_touch(sim, robot, pick_world):
    # coal on the robot model is the independent judge of where the robot first meets the furniture
    checker = robot.collision_checker(pick_world.collision_geometries(include_objects=False), self_collision=False)
    sim.command("base", BASE, [4.0], [[0.8, 0.0, 0.0]])
    first_contact = None
    for _ in range(int(4.5 / sim.dt)):
        q_before = sim.planning_configuration()
        sim.step()
        if first_contact is None and sim.state().robot_contacts:
            first_contact = q_before  # pybullet finds contacts at the start of a step
    assert first_contact is not None, "no contact although the base was driven into table1"
    distance, (_, obstacle) = checker.min_distance(first_contact)
    assert abs(distance) < 3e-3 and obstacle.startswith("world/table1/"), (distance, obstacle)
    state = sim.state()
    assert state.robot_contacts == ("table1",) and state.contact_events == 1
    assert sim.planning_configuration()[0] < first_contact[0] + 0.05, "the table should stop the base"
    sim.command("base", BASE, [2.0], [[0.0, 0.0, 0.0]])
    sim.run(2.5)
    assert sim.state().robot_contacts == () and sim.state().contact_events == 1
    sim.command("base", BASE, [4.0], [[0.8, 0.0, 0.0]])
    sim.run(4.5)
    assert sim.state().contact_events == 2


def test_render_shows_the_robot(sim):
    camera = Camera(eye=(-1.5, -1.5, 1.5), target=(0.0, 0.0, 0.6), width=160, height=120)
    with_robot = sim.render(camera).astype(int)
    sim.command("base", BASE, [0.1], [[-1.0, 1.0, 0.0]])  # out of this camera's view
    sim.run(8.0)
    without = sim.render(camera).astype(int)
    assert with_robot.shape == (120, 160, 3)
    changed = np.any(np.abs(with_robot - without) > 30, axis=2).mean()
    assert changed > 0.05, f"only {changed:.1%} of the image changed when the robot drove away"


# ----------------------------------------------------------------------------- the node over DDS


def node_command(world: Path, **parameters) -> list[str]:
    """The sim_robot node on the packaged HSR in `world`, with more ROS parameters."""
    arguments = {"robot_config": ROBOT_CONFIG, "world_file": world, **parameters}
    command = [sys.executable, "-m", "rlgp_bringup_scripts.sim_robot_node", "--ros-args"]
    for name, value in arguments.items():
        command += ["-p", f"{name}:={value}"]
    return command


class NodeProcess:
    """The sim_robot process and its output lines, read as they come."""

    def __init__(self, world: Path, snapshot_dir: Path):
        self.process = subprocess.Popen(
            node_command(world, snapshot_dir=snapshot_dir),
            env=node_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        for line in self.process.stdout:
            self.lines.append(line)

    def output(self) -> str:
        return "".join(self.lines)


class Probe:
    """A test node in this process (own rclpy context) that publishes commands and keeps the latest messages."""

    def __init__(self):
        import rclpy
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        from rlgp_interfaces.msg import SimState

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("sim_robot_test_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.messages: dict[str, list] = {
            "/joint_states": [],
            "/odom": [],
            "/omni_base_controller/wheel_odom": [],
            "/sim/state": [],
        }
        kinds = {
            "/joint_states": JointState,
            "/odom": Odometry,
            "/omni_base_controller/wheel_odom": Odometry,
            "/sim/state": SimState,
        }
        for topic, kind in kinds.items():
            self.node.create_subscription(
                kind, topic, lambda message, topic=topic: self.messages[topic].append(message), 50
            )
        self.publishers = {
            group: self.node.create_publisher(JointTrajectory, topic, 10)
            for group, topic in (
                ("base", "/omni_base_controller/joint_trajectory"),
                ("arm", "/arm_trajectory_controller/joint_trajectory"),
                ("gripper", "/gripper_controller/joint_trajectory"),
            )
        }
        self._spinning = threading.Event()
        self._spinning.set()
        self.spinner = threading.Thread(target=self._spin, daemon=True)
        self.spinner.start()

    def _spin(self) -> None:
        while self._spinning.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def latest(self, topic: str):
        return self.messages[topic][-1] if self.messages[topic] else None

    def wait_for(self, condition, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return
            time.sleep(0.05)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def trajectory(self, group: str, names, times, points, delay: float | None = None) -> None:
        from builtin_interfaces.msg import Duration
        from rclpy.duration import Duration as RosDuration
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        message = JointTrajectory(joint_names=list(names))
        if delay is not None:
            message.header.stamp = (self.node.get_clock().now() + RosDuration(seconds=delay)).to_msg()
        for t, point in zip(times, points):
            message.points.append(
                JointTrajectoryPoint(
                    positions=[float(v) for v in point],
                    time_from_start=Duration(sec=int(t), nanosec=int(round((t - int(t)) * 1e9))),
                )
            )
        self.publishers[group].publish(message)

    def joint_positions(self) -> dict[str, float]:
        message = self.latest("/joint_states")
        return dict(zip(message.name, message.position))

    def call_snapshot(self, timeout: float = 20.0):
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, "/sim/save_snapshot")
        assert client.wait_for_service(timeout_sec=timeout), "/sim/save_snapshot did not come up"
        future = client.call_async(Trigger.Request())
        self.wait_for(future.done, timeout, "the snapshot response")
        return future.result()

    def close(self) -> None:
        self._spinning.clear()
        self.spinner.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def odom_pose(message) -> tuple[float, float, float]:
    q = message.pose.pose.orientation
    return (
        message.pose.pose.position.x,
        message.pose.pose.position.y,
        math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2)),
    )


@pytest.fixture(scope="module")
def node(tmp_path_factory):
    pytest.importorskip(
        "rlgp_interfaces", reason="run rlgp_bringup_scripts/scripts/setup_env.sh to build the interfaces"
    )
    snapshot_dir = tmp_path_factory.mktemp("snapshots")
    process = NodeProcess(WORLDS / "pick_and_place.yaml", snapshot_dir)
    probe = Probe()
    try:
        probe.wait_for(
            lambda: probe.latest("/joint_states") is not None and probe.latest("/sim/state") is not None,
            60.0,
            "the first /joint_states and /sim/state",
        )
        yield process, probe, snapshot_dir
    finally:
        probe.close()
        process.process.send_signal(signal.SIGINT)
        try:
            process.process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.process.kill()
            process.process.wait()
        process.reader.join(timeout=5.0)
    assert process.process.returncode == 0, f"sim_robot exited with {process.process.returncode}:\n{process.output()}"
    assert "Traceback" not in process.output(), process.output()


def test_node_follows_arm_and_base_trajectories(node, robot):
    _, probe, _ = node
    arm_goal = [0.3, -0.5, 0.2, -1.0, 0.5]
    probe.trajectory("arm", ARM, [2.5], [arm_goal])
    # stamped 0.5 s ahead: drive 0.3 m along x at 0.1 m/s, then turn 1 rad at 0.5 rad/s
    sent = probe.node.get_clock().now().nanoseconds * 1e-9
    probe.trajectory("base", BASE, [3.0, 5.0], [[0.3, 0.0, 0.0], [0.3, 0.0, 1.0]], delay=0.5)

    def at_goal() -> bool:
        joints, odom = probe.joint_positions(), probe.latest("/odom")
        return all(abs(joints[n] - v) < 1e-3 for n, v in zip(ARM, arm_goal)) and np.allclose(
            odom_pose(odom), [0.3, 0.0, 1.0], atol=1e-3
        )

    probe.wait_for(at_goal, 15.0, "the arm and base to reach their goals")
    names = probe.latest("/joint_states").name
    assert set(names) == {*ARM, GRIPPER, "head_pan_joint", "head_tilt_joint"}, "odom joints are not joint states"
    wheel = probe.latest("/omni_base_controller/wheel_odom")
    assert np.allclose(odom_pose(wheel), [0.3, 0.0, 1.0], atol=1e-3)
    assert wheel.header.frame_id == "odom" and wheel.child_frame_id == "base_footprint"
    # finite-difference twist in the base frame: 0.1 m/s forward, then 0.5 rad/s
    odoms = list(probe.messages["/odom"])
    driving = [m.twist.twist for m in odoms if sent + 1.0 < stamp_seconds(m.header.stamp) < sent + 3.0]
    turning = [m.twist.twist for m in odoms if sent + 4.0 < stamp_seconds(m.header.stamp) < sent + 5.0]
    assert len(driving) > 50 and len(turning) > 30
    assert np.median([t.linear.x for t in driving]) == pytest.approx(0.1, abs=0.01)
    assert np.median([t.angular.z for t in turning]) == pytest.approx(0.5, abs=0.05)
    assert np.median([abs(t.linear.x) + abs(t.linear.y) for t in turning]) < 0.01
    # nothing moved before the stamped start
    early = [m for m in odoms if stamp_seconds(m.header.stamp) < sent + 0.4]
    assert early and all(abs(odom_pose(m)[0]) < 1e-4 for m in early)


def test_node_publishes_ground_truth_of_the_world(node, pick_world):
    _, probe, _ = node
    probe.wait_for(lambda: len(probe.messages["/sim/state"]) >= 11, 10.0, "/sim/state messages")
    state = probe.latest("/sim/state")
    expected = {body.name: body.X_WB[:3, 3] for body in pick_world.objects()}
    assert sorted(state.object_names) == sorted(expected)
    for name, pose in zip(state.object_names, state.object_poses):
        assert [pose.position.x, pose.position.y, pose.position.z] == pytest.approx(expected[name], abs=2e-3)
    assert state.held_object == "" and list(state.robot_contacts) == [] and state.contact_events == 0
    stamps = [stamp_seconds(m.stamp) for m in probe.messages["/sim/state"][-11:]]
    assert 0.07 < np.diff(stamps).mean() < 0.14, "about 10 Hz"


def test_malformed_trajectories_are_rejected_and_the_node_keeps_running(node):
    process, probe, _ = node
    before = probe.joint_positions()
    rejected_before = process.output().count("rejected")
    probe.trajectory("arm", ("arm_lift_joint", "elbow_joint"), [1.0], [[0.1, 0.1]])
    probe.trajectory("arm", ("arm_lift_joint",), [1.0], [[math.nan]])
    probe.trajectory("arm", ("arm_lift_joint",), [1.0, 0.5], [[0.1], [0.2]])
    probe.trajectory("gripper", ("arm_lift_joint",), [1.0], [[0.1]])
    probe.wait_for(lambda: process.output().count("rejected") >= rejected_before + 4, 10.0, "4 rejection warnings")
    time.sleep(0.5)
    assert process.process.poll() is None, "the node died"
    after = probe.joint_positions()
    assert all(abs(after[n] - before[n]) < 1e-3 for n in ARM), "a rejected trajectory moved the arm"
    # and it still follows a good one
    probe.trajectory("arm", ("arm_lift_joint",), [1.0], [[0.1]])
    probe.wait_for(lambda: abs(probe.joint_positions()["arm_lift_joint"] - 0.1) < 1e-3, 10.0, "arm_lift at 0.1")


def test_snapshot_service_writes_a_png_of_the_scene(node):
    from matplotlib.image import imread

    _, probe, snapshot_dir = node
    response = probe.call_snapshot()
    assert response.success, response.message
    path = Path(response.message)
    assert path.parent == snapshot_dir and path.suffix == ".png" and path.is_file()
    image = imread(path)
    assert image.ndim == 3 and image.shape[:2] == (480, 640)
    colours = np.unique((image[:, :, :3] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert image[:, :, :3].std() > 0.05 and len(colours) > 50, "a blank image"


def test_node_with_a_missing_world_file_exits_with_a_message(tmp_path):
    pytest.importorskip(
        "rlgp_interfaces", reason="run rlgp_bringup_scripts/scripts/setup_env.sh to build the interfaces"
    )
    missing = tmp_path / "no_such_world.yaml"
    run = subprocess.run(
        node_command(missing),
        env=node_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2, run.stderr
    assert str(missing) in run.stderr and "Traceback" not in run.stderr
