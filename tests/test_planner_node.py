"""The planner node and the reachability service node in their own processes over DDS, driven by PlannerCommander.

The planner plans the pick-and-place world through the service (its heuristic and waypoints over ROS), answers bad
goals with messages and keeps serving, makes the service load the goal's world, honours a cancel, rejects a second
goal while one runs, and both nodes stop cleanly on Ctrl-C (also in the middle of a plan). The commander also hands a
plan to the executor's action.
"""

from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("rlgp_interfaces", reason="run rlgp_bringup_scripts/scripts/setup_env.sh to build the interfaces")

from action_msgs.msg import GoalStatus  # noqa: E402
from builtin_interfaces.msg import Duration  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from robot_helpers import node_env  # noqa: E402
from trajectory_msgs.msg import JointTrajectoryPoint  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from rlgp_core.errors import QueryError, ServiceUnavailable  # noqa: E402
from rlgp_core.world import load_world  # noqa: E402
from rlgp_interfaces.msg import Plan  # noqa: E402
from rlgp_planner.lgp import problem_for_world  # noqa: E402
from rlgp_planner.pddl_model import ground_actions, load_domain  # noqa: E402
from rlgp_planner.ros_commander import PlannerCommander  # noqa: E402
from rlgp_planner.ros_reachability_client import RosReachabilityClient  # noqa: E402
from rlgp_ros_common.ros_node_runner import CallbackPool  # noqa: E402

# Real processes on a shared 2-core machine: a scheduling hiccup of a second can starve a real-time feedback
# stream; a test that fails is run again (at most twice) before it counts, and every run asserts the same.
pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "ros_ws/src/rlgp_description/config"
ROBOT = CONFIG / "robots/hsrb.yaml"
DOMAIN = CONFIG / "tasks/domain.pddl"
WORLD = CONFIG / "worlds/pick_and_place.yaml"
OTHER_WORLD = CONFIG / "worlds/sorting.yaml"
JOINTS = [
    "odom_x",
    "odom_y",
    "odom_t",
    "arm_lift_joint",
    "arm_flex_joint",
    "arm_roll_joint",
    "wrist_flex_joint",
    "wrist_roll_joint",
    "hand_motor_joint",
]
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
PLAN_BUDGET = 150.0  # s: generous, the planner takes ~10-30 s for pick-and-place on these machines
NO_TIME = 1e-6  # s: a budget used up before the first candidate, so the goal ends right after its checks


def _start(module: str, *parameters: str) -> subprocess.Popen:
    arguments = [item for parameter in parameters for item in ("-p", parameter)]
    return subprocess.Popen(
        [sys.executable, "-m", module, "--ros-args", *arguments],
        env=node_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _interrupt(process: subprocess.Popen, timeout: float = 60.0) -> str:
    """Ctrl-C; the output, after asserting a clean exit."""
    process.send_signal(signal.SIGINT)
    try:
        output, _ = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        output, _ = process.communicate()
        raise AssertionError(f"no exit within {timeout:.0f} s of SIGINT:\n{output}")
    assert process.returncode == 0, f"exited with {process.returncode}:\n{output}"
    assert "Traceback" not in output, output
    return output


@pytest.fixture(scope="module")
def nodes(tmp_path_factory):
    cache = tmp_path_factory.mktemp("graph_cache")
    service = _start(
        "rlgp_reachability_srv.service_node", f"robot_config:={ROBOT}", f"world_file:={WORLD}", f"cache_dir:={cache}"
    )
    planner = _start(
        "rlgp_planner.planner_node", f"robot_config:={ROBOT}", f"domain_file:={DOMAIN}", "service_timeout:=60.0"
    )
    yield {"service": service, "planner": planner}
    outputs = {}
    for name, process in (("planner", planner), ("service", service)):
        outputs[name] = _interrupt(process)
    assert "planner ready for robot 'hsrb' on /planner/plan_task" in outputs["planner"]


@pytest.fixture(scope="module")
def ros():
    owns = not rclpy.ok()
    if owns:
        rclpy.init()
    yield
    if owns:
        rclpy.shutdown()


@pytest.fixture(scope="module")
def commander(ros, nodes):
    commander = PlannerCommander("test_planner_commander")
    assert commander.wait_until_ready(timeout=60.0), "the planner's action server did not come up"
    yield commander
    commander.destroy()


@pytest.fixture(scope="module")
def reachability(ros, nodes):
    """The ROS client on a node of this process, spun by a background thread as in the planner node."""
    node = rclpy.create_node("test_reachability_client")
    executor = CallbackPool(2)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    client = RosReachabilityClient(node, timeout=60.0)
    assert client.wait_until_ready(60.0), "the reachability service did not come up"
    yield client, node
    executor.shutdown()
    node.destroy_node()


def _latched(node_name: str, kind: type, topic: str, timeout: float = 10.0):
    """The message a transient-local publisher holds, as a subscriber that joins late gets it."""
    node = rclpy.create_node(node_name)
    received = []
    node.create_subscription(kind, topic, received.append, LATCHED)
    deadline = time.monotonic() + timeout
    while not received and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_node()
    assert received, f"nothing latched on {topic}"
    return received[-1]


def _seconds(duration) -> float:
    return duration.sec + duration.nanosec * 1e-9


def test_the_client_answers_heuristic_batches_and_waypoints_of_the_service(reachability, robot):
    client, node = reachability
    world = load_world(WORLD)
    a, b, c = (body.X_WB[:3, 3] for body in world.objects())
    inside_table = a - np.array([0.0, 0.0, 0.1])  # under the box, in the table top it stands on
    assert world.point_in_obstacle(inside_table, include_objects=False)
    answers = client.heuristic_costs([(a, b), (b, c), (inside_table, b), ([math.nan, 0.0, 0.8], b)])
    assert [answer.ok for answer in answers] == [True, True, False, False]
    assert all(answer.cost > 0 and math.isfinite(answer.cost) for answer in answers[:2])
    assert all(answer.cost == math.inf and answer.failure for answer in answers[2:])
    assert "inside" in answers[2].failure
    path = client.path(a, b)
    # the batch's cost is the one the path query gives (the library answers both)
    assert path.cost == pytest.approx(answers[0].cost, rel=1e-9)
    assert path.joint_names == tuple(JOINTS[:8]) and path.configurations.shape[1] == 8
    # independent check: pinocchio FK of the returned end configurations reaches the queried points
    assert np.linalg.norm(robot.ee_position(path.configurations[0]) - a) < 1e-3
    assert np.linalg.norm(robot.ee_position(path.configurations[-1]) - b) < 1e-3
    with pytest.raises(QueryError, match="get_waypoints"):
        client.path([math.nan, 0.0, 0.8], b)
    assert client.graph_stats().robot == "hsrb"
    absent = RosReachabilityClient(node, prefix="/no_such_service", timeout=0.5)
    # the client waited its own timeout for discovery, not the default 30 s (said, not timed: the machine is shared)
    with pytest.raises(
        ServiceUnavailable,
        match=r"/no_such_service/heuristic_cost_batch is not available \(not discovered within 0.5 s\)",
    ):
        absent.heuristic_costs([(a, b)])


def test_plans_pick_and_place_through_the_service(commander, reachability, robot):
    result = commander.plan(str(WORLD), heuristic="reachability", time_budget=PLAN_BUDGET)
    assert result.success, result.message
    assert commander.status() == GoalStatus.STATUS_SUCCEEDED
    feedback = commander.feedback()
    assert feedback is not None and feedback.level in ("symbolic", "switch", "path") and feedback.nodes_expanded > 0
    plan = result.plan
    # the actions, replayed on the world's problem, reach its goal
    world = load_world(WORLD)
    problem = problem_for_world(world, load_domain(DOMAIN))
    by_name = {str(action): action for action in ground_actions(problem)}
    state = problem.init
    for name in plan.actions:
        state = by_name[name].apply(state)
    assert problem.is_goal(state), (plan.actions, sorted(problem.goal_pos - state))
    picks = sum(name.startswith("pick(") for name in plan.actions)
    assert picks >= 3  # an object may be put down on the way (a valid, longer plan)
    # one whole-body trajectory over the planning joints and the gripper, starting where the robot stands
    trajectory = plan.trajectory
    assert list(trajectory.joint_names) == JOINTS
    times = np.array([_seconds(point.time_from_start) for point in trajectory.points])
    q = np.array([list(point.positions) for point in trajectory.points])
    assert q.shape == (len(times), 9) and len(times) > 10 and np.all(np.isfinite(q))
    assert times[0] == pytest.approx(0.0) and np.all(np.diff(times) > 0)
    start = robot.home.copy()
    start[:3] = world.robot_start
    np.testing.assert_allclose(q[0, :8], start, atol=1e-6)
    # the gripper closes once per pick (a closed hand holds an object, an open one has let it go)
    closed = q[:, 8] < (robot.config.gripper_open + robot.config.gripper_closed) / 2
    assert not closed[0] and not closed[-1]
    assert int(np.sum(closed[1:] & ~closed[:-1])) == picks
    metrics = plan.metrics
    assert metrics.num_steps == len(plan.actions) == 2 * picks
    assert 0 < metrics.planning_time <= PLAN_BUDGET + 5.0
    base_length = float(np.sum(np.linalg.norm(np.diff(q[:, :2], axis=0), axis=1)))
    assert metrics.base_path_length == pytest.approx(base_length, rel=1e-6)
    assert reachability[0].graph_stats().world == "pick_and_place"
    # the last plan stays on /planner/plan for late subscribers; the markers draw its base path
    latched = _latched("test_plan_listener", Plan, "/planner/plan")
    assert list(latched.actions) == list(plan.actions) and len(latched.trajectory.points) == len(times)
    markers = _latched("test_marker_listener", MarkerArray, "/planner/markers").markers
    base_path = next(m for m in markers if m.type == Marker.LINE_STRIP)
    np.testing.assert_allclose([[p.x, p.y] for p in base_path.points], q[:, :2], atol=1e-9)
    # a keyframe sphere sits at the hand (pinocchio FK here) of a trajectory sample, one at least per switch
    keyframes = next(m for m in markers if m.type == Marker.SPHERE_LIST)
    assert len(keyframes.points) >= len(plan.actions)
    hand = np.array([robot.ee_position(row[:8]) for row in q])
    for sphere in keyframes.points:
        assert np.min(np.linalg.norm(hand - [sphere.x, sphere.y, sphere.z], axis=1)) < 1e-6


def test_bad_goals_end_with_messages_and_the_node_keeps_serving(commander, nodes, tmp_path):
    foreign_task = tmp_path / "foreign_object.pddl"
    foreign_task.write_text(
        "(define (problem foreign) (:domain rlgp-mobile-manipulation)\n"
        "  (:objects box9 - movable tray - tray)\n"
        "  (:init (handempty))\n  (:goal (on box9 tray)))\n"
    )
    bad_goals = [
        (dict(world_file=str(tmp_path / "missing.yaml")), ["missing.yaml", "cannot read"]),
        (dict(world_file=str(REPO / "tests/data/bad_worlds/negative_size.yaml")), ["negative_size.yaml"]),
        (dict(world_file=str(REPO / "tests/data/bad_worlds/not_yaml.yaml")), ["not_yaml.yaml", "YAML"]),
        (dict(world_file=""), ["world_file"]),
        (dict(world_file=str(WORLD), heuristic="dijkstra"), ["heuristic", "dijkstra", "euclidean"]),
        (dict(world_file=str(WORLD), heuristic="none", time_budget=math.nan), ["time_budget", "nan"]),
        (dict(world_file=str(WORLD), heuristic="none", time_budget=-3.0), ["time_budget"]),
        (
            dict(
                world_file=str(WORLD),
                heuristic="none",
                task_file=str(REPO / "tests/data/bad_pddl/problem_unclosed_paren.pddl"),
            ),
            ["problem_unclosed_paren"],
        ),
        (dict(world_file=str(WORLD), heuristic="none", task_file=str(tmp_path / "absent.pddl")), ["absent.pddl"]),
        (dict(world_file=str(WORLD), heuristic="none", task_file=str(foreign_task)), ["box9", "pick_and_place"]),
    ]
    for goal, expected in bad_goals:
        result = commander.plan(**goal, timeout=60.0)
        assert not result.success, goal
        assert commander.status() == GoalStatus.STATUS_ABORTED, (goal, result.message)
        for text in expected:
            assert text.lower() in result.message.lower(), (goal, result.message)
        assert nodes["planner"].poll() is None, f"the planner died on {goal}"
    # a well-formed goal is still planned: here it ends at the planner's own budget check
    result = commander.plan(str(WORLD), heuristic="euclidean", time_budget=NO_TIME, timeout=60.0)
    assert not result.success and "time budget" in result.message, result.message


def test_a_goal_for_another_world_makes_the_service_load_it(commander, reachability):
    client, _ = reachability
    assert client.graph_stats().world != "sorting"
    result = commander.plan(str(OTHER_WORLD), heuristic="reachability", time_budget=NO_TIME, timeout=120.0)
    assert not result.success and "time budget" in result.message, result.message
    assert client.graph_stats().world == "sorting"


def test_cancel_mid_planning_and_a_second_goal_is_rejected(commander):
    assert commander.plan(str(WORLD), heuristic="reachability", time_budget=PLAN_BUDGET, wait=False) is None
    # past the symbolic search, in the optimisation of a candidate: the planner sees the cancel at its next check
    deadline = time.monotonic() + 120.0
    while getattr(commander.feedback(), "level", "symbolic") == "symbolic" and time.monotonic() < deadline:
        assert not commander.is_task_complete(), commander.result()
    assert commander.feedback().level in ("switch", "path"), "planning did not get past the symbolic search"
    other = PlannerCommander("test_second_commander")
    try:
        rejected = other.plan(str(WORLD), heuristic="none", time_budget=PLAN_BUDGET, timeout=30.0)
    finally:
        other.destroy()
    assert not rejected.success and "one goal at a time" in rejected.message
    assert commander.cancel(timeout=120.0)
    assert commander.is_task_complete()
    result = commander.result()
    # stopped inside the level it was in (IPOPT at its next iteration, or a level's own check), not after the solve
    # under way: before, the goal ended 7-9 s later; bench_cancel measures the time (the 0.5 s target)
    assert not result.success and re.search(r"cancelled in the (switch|path) level", result.message), result.message
    assert commander.status() == GoalStatus.STATUS_CANCELED


def test_execute_hands_the_plan_to_the_executor_action(commander):
    # no robot or simulator runs: the executor gets no odometry or joint states and must refuse to move
    executor = _start("rlgp_planner.executor_node")
    try:
        assert commander.wait_until_ready(timeout=60.0, executor=True), "the executor's action server did not come up"
        plan = Plan(task="hold_still", actions=[])
        plan.trajectory.joint_names = JOINTS
        home = [0.0, 0.0, 0.0, 0.0, 0.0, -1.57, -1.57, 0.0, 1.2]
        plan.trajectory.points = [
            JointTrajectoryPoint(positions=home, time_from_start=Duration(sec=sec)) for sec in (0, 1)
        ]
        result = commander.execute(plan, timeout=60.0)
        assert not result.success and result.message, result.message
        assert commander.status() == GoalStatus.STATUS_ABORTED
    finally:
        output = _interrupt(executor)
    assert "executor ready" in output


def test_ctrl_c_in_the_middle_of_a_plan_stops_the_planner_cleanly():
    # its own planner, in a namespace so its action does not meet the module's planner; no service needed
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rlgp_planner.planner_node",
            "--ros-args",
            "-r",
            "__ns:=/ctrl_c_test",
            "-p",
            f"robot_config:={ROBOT}",
            "-p",
            "heuristic:=none",
        ],
        env=node_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    commander = PlannerCommander("test_ctrl_c_commander", plan_action="/ctrl_c_test/planner/plan_task")
    try:
        assert commander.wait_until_ready(timeout=60.0)
        commander.plan(str(WORLD), time_budget=PLAN_BUDGET, wait=False)
        deadline = time.monotonic() + 60.0
        while commander.feedback() is None and time.monotonic() < deadline:
            commander.is_task_complete()
        assert commander.feedback() is not None, "planning did not start"
        output = _interrupt(process, timeout=90.0)
        assert "planning 'pick_and_place'" in output
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
        commander.destroy()


def test_a_reachability_service_lost_mid_plan_fails_the_goal_saying_so_and_a_restarted_one_is_used(tmp_path):
    """The service is killed once the planner is past its symbolic search: the goal fails at the next call (the
    waypoints) with a message that names the lost service, instead of waiting out service_timeout (set to 120 s
    here, the planner once noticed only then), and the planner is not left degraded to planning without the graph
    (a lost service once read as 'unreachable', and level 3 went on from straight lines). A service started again
    under the same name serves the next goal. A frozen service (SIGSTOP) lapses the same way."""
    namespace = "/service_loss_test"
    service_args = [f"robot_config:={ROBOT}", f"world_file:={WORLD}", f"cache_dir:={tmp_path}"]
    logs = []

    def start(module: str, *parameters: str) -> subprocess.Popen:
        log = tmp_path / f"{module.rsplit('.', 1)[-1]}_{len(logs)}.log"
        logs.append(log)
        arguments = [item for parameter in parameters for item in ("-p", parameter)]
        with log.open("w") as output:  # a file, not a pipe: nobody reads it before the end
            return subprocess.Popen(
                [sys.executable, "-m", module, "--ros-args", "-r", f"__ns:={namespace}", *arguments],
                env=node_env(),
                stdout=output,
                stderr=subprocess.STDOUT,
            )

    def start_service() -> subprocess.Popen:
        process = start("rlgp_reachability_srv.service_node", *service_args)
        deadline = time.monotonic() + 120.0
        while "reachability service ready" not in logs[-1].read_text() and time.monotonic() < deadline:
            assert process.poll() is None, logs[-1].read_text()
            time.sleep(0.1)
        return process

    def outputs() -> str:
        return "\n".join(f"--- {log.name}\n{log.read_text()}" for log in logs)

    service = start_service()
    planner = start(
        "rlgp_planner.planner_node",
        f"robot_config:={ROBOT}",
        f"domain_file:={DOMAIN}",
        "service_timeout:=120.0",
        f"reachability_service:={namespace}/reachability_service",
    )
    commander = PlannerCommander("test_service_loss_commander", plan_action=f"{namespace}/planner/plan_task")
    try:
        assert commander.wait_until_ready(timeout=60.0)
        commander.plan(str(WORLD), heuristic="reachability", time_budget=PLAN_BUDGET, wait=False)
        deadline = time.monotonic() + 120.0
        while getattr(commander.feedback(), "level", "symbolic") == "symbolic" and time.monotonic() < deadline:
            assert not commander.is_task_complete(), commander.result()
        service.kill()
        service.communicate()
        deadline = time.monotonic() + PLAN_BUDGET
        while not commander.is_task_complete() and time.monotonic() < deadline:
            time.sleep(0.05)
        result = commander.result()
        assert result is not None, f"the goal did not end after the service was killed:\n{outputs()}"
        assert not result.success and "stopped answering" in result.message, f"{result.message}\n{outputs()}"
        assert "reachability_service" in result.message

        service = start_service()
        deadline = time.monotonic() + 60.0  # the planner learns of the new node by discovery, a moment later
        result = commander.plan(str(WORLD), heuristic="reachability", time_budget=NO_TIME, timeout=120.0)
        while "stopped answering" in result.message and time.monotonic() < deadline:
            result = commander.plan(str(WORLD), heuristic="reachability", time_budget=NO_TIME, timeout=120.0)
        assert not result.success and "time budget" in result.message, f"{result.message}\n{outputs()}"

        service.send_signal(signal.SIGSTOP)
        try:
            result = commander.plan(str(OTHER_WORLD), heuristic="reachability", time_budget=NO_TIME, timeout=120.0)
        finally:
            service.send_signal(signal.SIGCONT)
        assert not result.success and "stopped answering" in result.message, f"{result.message}\n{outputs()}"
        assert planner.poll() is None, f"the planner died:\n{outputs()}"
    finally:
        commander.destroy()
        for process in (planner, service):
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
                try:
                    process.wait(timeout=60.0)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
