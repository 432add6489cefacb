"""Executor node under 100 Hz feedback: rclpy's MultiThreadedExecutor against R-LGP's CallbackPool (ros_node_runner).

Starts a publisher of 100 Hz joint states, wheel odometry and odometry (a robot standing still at zero, as the
simulator's topics), then the executor node
spun by each executor in turn, and sends --goals stand-still plans of --duration seconds. Prints per executor: goals
that succeeded (a feedback gap longer than joint_state_timeout, 0.5 s, aborts a goal), the node's CPU use idle and
during the goals, and the ratios. Run inside the environment (source rlgp_bringup_scripts/scripts/env.sh) with a
ROS_DOMAIN_ID of its own:

    python -m rlgp_bringup_scripts.bench_executor --goals 10 --duration 3
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

SENSORS = r"""
import rclpy
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("bench_sensors")
joints = node.create_publisher(JointState, "/joint_states", 10)
odometry = [node.create_publisher(Odometry, topic, 10) for topic in ("/omni_base_controller/wheel_odom", "/odom")]
names = ["arm_lift_joint", "arm_flex_joint", "arm_roll_joint", "wrist_flex_joint", "wrist_roll_joint",
         "hand_motor_joint", "head_pan_joint", "head_tilt_joint"]

def publish():
    stamp = node.get_clock().now().to_msg()
    message = JointState(name=names, position=[0.0] * len(names))
    message.header.stamp = stamp
    joints.publish(message)
    pose = Odometry()
    pose.header.stamp = stamp
    pose.pose.pose.orientation.w = 1.0
    for publisher in odometry:
        publisher.publish(pose)

node.create_timer(0.01, publish)
try:
    rclpy.spin(node)
except BaseException:
    pass
"""

EXECUTOR = r"""
import sys
from rclpy.executors import MultiThreadedExecutor
import rlgp_ros_common.ros_node_runner as runner
from rlgp_planner.executor_node import ExecutorNode
if sys.argv[1] == "rclpy":
    runner.CallbackPool = lambda threads: MultiThreadedExecutor(num_threads=threads)
sys.exit(runner.run_node(ExecutorNode, "executor"))
"""

KINDS = {"rclpy": "rclpy MultiThreadedExecutor", "pool": "R-LGP CallbackPool"}


def cpu_seconds(pid: int) -> float:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def stand_still_plan(duration: float):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from rlgp_interfaces.msg import Plan
    from rlgp_planner.execution import ARM_JOINTS, BASE_JOINTS, GRIPPER_JOINT
    from rlgp_ros_common.messages import seconds_to_duration

    names = list(BASE_JOINTS + ARM_JOINTS + (GRIPPER_JOINT,))
    trajectory = JointTrajectory(joint_names=names)
    for t in (0.0, duration):
        trajectory.points.append(
            JointTrajectoryPoint(positions=[0.0] * len(names), time_from_start=seconds_to_duration(t))
        )
    return Plan(task="bench", actions=["stand"], trajectory=trajectory)


def run_goals(kind: str, goals: int, duration: float, idle: float) -> dict:
    import rclpy
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor

    from rlgp_interfaces.action import ExecutePlan

    process = subprocess.Popen([sys.executable, "-c", EXECUTOR, kind])
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_executor_client", context=context)
    client = ActionClient(node, ExecutePlan, "/executor/execute_plan")
    spinner = SingleThreadedExecutor(context=context)
    spinner.add_node(node)
    try:
        if not client.wait_for_server(timeout_sec=30.0):
            raise RuntimeError("the executor's action server did not come up")
        time.sleep(1.0)  # discovery of the sensor topics
        cpu_start = cpu_seconds(process.pid)
        time.sleep(idle)
        idle_cpu = (cpu_seconds(process.pid) - cpu_start) / idle
        succeeded, messages, busy_start, started = 0, [], cpu_seconds(process.pid), time.monotonic()
        for _ in range(goals):
            sent = client.send_goal_async(ExecutePlan.Goal(plan=stand_still_plan(duration)))
            spinner.spin_until_future_complete(sent, timeout_sec=10.0)
            handle = sent.result()
            if handle is None or not handle.accepted:
                messages.append("goal not accepted")
                continue
            result = handle.get_result_async()
            spinner.spin_until_future_complete(result, timeout_sec=duration + 30.0)
            if result.done() and result.result().result.success:
                succeeded += 1
            else:
                messages.append(result.result().result.message if result.done() else "no result")
        busy_cpu = (cpu_seconds(process.pid) - busy_start) / (time.monotonic() - started)
    finally:
        spinner.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        process.terminate()
        process.wait(timeout=20.0)
    return {
        "kind": kind,
        "succeeded": succeeded,
        "goals": goals,
        "idle_cpu": idle_cpu,
        "busy_cpu": busy_cpu,
        "failures": messages,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--goals", type=int, default=10)
    parser.add_argument("--duration", type=float, default=3.0, help="seconds of each stand-still plan")
    parser.add_argument("--idle", type=float, default=5.0, help="seconds of idle CPU measurement")
    args = parser.parse_args(argv)
    sensors = subprocess.Popen([sys.executable, "-c", SENSORS])
    try:
        results = [run_goals(kind, args.goals, args.duration, args.idle) for kind in KINDS]
    finally:
        sensors.terminate()
        sensors.wait(timeout=20.0)
    print(f"{'executor':<30} {'goals ok':>9} {'idle CPU':>9} {'busy CPU':>9}")
    for result in results:
        print(
            f"{KINDS[result['kind']]:<30} {result['succeeded']:>4}/{result['goals']:<4} "
            f"{100 * result['idle_cpu']:>8.0f}% {100 * result['busy_cpu']:>8.0f}%"
        )
        for message in sorted(set(result["failures"])):
            print(f"    failed: {message[:150]}")
    baseline, ours = results
    print(
        f"CPU ratio (CallbackPool / MultiThreadedExecutor): idle {ours['idle_cpu'] / baseline['idle_cpu']:.2f}, "
        f"busy {ours['busy_cpu'] / baseline['busy_cpu']:.2f}"
    )
    return 0 if ours["succeeded"] == ours["goals"] else 1


if __name__ == "__main__":
    sys.exit(main())
