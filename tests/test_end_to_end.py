"""End to end over DDS: the four nodes as separate processes (bringup), a task planned and executed on the
pybullet stand-in HSR, judged by the simulator's ground truth; and the executor's abort when the simulator stops."""

from __future__ import annotations

import ast
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from robot_helpers import node_env

from rlgp_core.scenes import generate
from rlgp_core.world import save_world

# Real processes on a shared 2-core machine: a scheduling hiccup of a second can starve a real-time feedback
# stream; a test that fails is run again (at most twice) before it counts, and every run asserts the same.
pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[1]


def run_demo(world: Path, out: Path) -> subprocess.CompletedProcess:
    pytest.importorskip(
        "rlgp_interfaces", reason="run rlgp_bringup_scripts/scripts/setup_env.sh to build the interfaces"
    )
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "rlgp_bringup_scripts.demo",
            "--world",
            str(world),
            "--out",
            str(out),
            "--frames",
            "2",
            "--budget",
            "180",
        ],
        capture_output=True,
        text=True,
        timeout=900,
        env=node_env(),
        cwd=REPO,
    )


def assert_demo_succeeded(done: subprocess.CompletedProcess, out: Path, objects: list[str]) -> None:
    text = done.stdout.replace("\r", "\n")
    log = (out / "nodes.log").read_text() if (out / "nodes.log").exists() else ""
    assert done.returncode == 0, f"{text[-4000:]}\n{done.stderr[-2000:]}\n--- node log tail ---\n{log[-3000:]}"
    assert "execution: succeeded" in text
    for name in objects:
        assert re.search(rf"ok\s+{name} on tray", text), text[-3000:]
    assert "contact events during the run: 0" in text
    codes = ast.literal_eval(re.search(r"nodes stopped: (\{.*\})", text).group(1))
    assert codes == dict.fromkeys(("recorder", "reachability_service", "planner", "executor", "sim_robot"), 0), codes
    assert list(out.glob("*_plan_top_down.png")) and list((out / "frames").glob("*.png"))
    assert re.search(r"saved .*\.gif, .*\.mp4 \(\d+ frames\)", text), text[-2000:]
    assert list(out.glob("*.gif")) and list(out.glob("*.mp4"))
    assert "Traceback" not in log
    # the run's recording holds what the demo went through: the plan, the commands and the robot's streams
    (recording,) = out.glob("*.mcap")
    with recording.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    assert counts["/planner/plan"] == 1 and counts["/arm_trajectory_controller/joint_trajectory"] >= 1
    assert counts["/joint_states"] > 1000 and counts["/sim/state"] > 100, counts


def test_sorting_is_planned_and_executed_and_every_object_ends_in_its_tray(tmp_path):
    world = generate("sorting", 1, n_colours=2, n_objects=2)
    world_file = tmp_path / "sorting2.yaml"
    save_world(world, world_file)
    done = run_demo(world_file, tmp_path / "out")
    assert_demo_succeeded(done, tmp_path / "out", [o.name for o in world.objects()])


def test_pick_and_place_is_planned_and_executed_with_all_objects_on_the_tray(tmp_path):
    world_file = REPO / "ros_ws/src/rlgp_description/config/worlds/pick_and_place.yaml"
    done = run_demo(world_file, tmp_path / "out")
    assert_demo_succeeded(done, tmp_path / "out", ["box1", "box2", "box3"])


def test_the_executor_aborts_with_a_message_when_the_simulator_stops_publishing(tmp_path):
    pytest.importorskip("rlgp_interfaces")
    import rclpy
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from rlgp_bringup_scripts.bringup import Bringup
    from rlgp_interfaces.msg import Plan
    from rlgp_planner.ros_commander import PlannerCommander

    lines: list[str] = []
    with Bringup("sim_hsr", nodes=("executor", "sim_robot"), log=lines.append, env=node_env()) as bringup:
        rclpy.init()
        commander = PlannerCommander("abort_test")
        try:
            names = [
                "odom_x",
                "odom_y",
                "odom_t",
                "arm_lift_joint",
                "arm_flex_joint",
                "arm_roll_joint",
                "wrist_flex_joint",
                "wrist_roll_joint",
            ]
            start = [0.0, 0.0, 0.0, 0.0, 0.0, -1.57, -1.57, 0.0]
            goal = [-0.8, 0.0, 0.0, 0.2, 0.0, -1.57, -1.57, 0.0]
            trajectory = JointTrajectory(
                joint_names=names,
                points=[
                    JointTrajectoryPoint(positions=start, time_from_start=Duration(sec=0)),
                    JointTrajectoryPoint(positions=goal, time_from_start=Duration(sec=8)),
                ],
            )
            time.sleep(5.0)  # both nodes up; execute() itself waits for the executor's action server
            commander.execute(Plan(task="abort test", actions=["move"], trajectory=trajectory), wait=False)
            time.sleep(2.0)
            os.killpg(bringup.processes["sim_robot"].pid, signal.SIGSTOP)
            deadline = time.monotonic() + 20.0
            while not commander.is_task_complete() and time.monotonic() < deadline:
                pass
            result = commander.result()
            assert result is not None and not result.success
            assert "joint" in result.message.lower() or "feedback" in result.message.lower(), result.message
        finally:
            os.killpg(bringup.processes["sim_robot"].pid, signal.SIGCONT)
            commander.destroy()
            if rclpy.ok():
                rclpy.shutdown()
    assert bringup.exit_codes == {"executor": 0, "sim_robot": 0}, (bringup.exit_codes, lines[-30:])
