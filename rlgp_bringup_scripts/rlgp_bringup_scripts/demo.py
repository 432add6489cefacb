"""The README's main job: a task planned and executed end to end on the pybullet stand-in HSR.

Starts the four nodes (reachability service, planner, executor, simulator) as separate processes, asks the planner
for a plan through the blocking commander, executes it, checks the simulator's ground truth against the task's
goal, and saves a top-down picture of the scene with the base path and the reachability graph (as the paper's
Fig. 5 and 6) plus rendered frames of the execution. Node logs go to <out>/nodes.log.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from rlgp_core.errors import RlgpError
from rlgp_core.world import load_world

from .bringup import Bringup
from .paths import config_dir, default_output_dir
from .sim_execute import goal_report

SPINNER = "|/-\\"


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default=str(config_dir() / "worlds" / "sorting.yaml"))
    parser.add_argument("--heuristic", default="reachability", choices=["reachability", "euclidean", "none"])
    parser.add_argument("--budget", type=float, default=120.0, help="planning time budget (s)")
    parser.add_argument("--frames", type=int, default=6, help="rendered frames of the execution")
    parser.add_argument("--out", default=str(default_output_dir()))
    parser.add_argument("--record", help="MCAP file of every topic (default: OUT/<world>.mcap; 'none': no recording)")
    parser.add_argument("--gif", help="animated GIF of the plan executed (default: OUT/<world>.gif; 'none': none)")
    parser.add_argument("--mp4", help="MP4 video of the plan executed (default: OUT/<world>.mp4; 'none': none)")
    return parser.parse_args(argv)


PLAIN_PROGRESS_PERIOD = 10.0  # s between progress lines when the output is a file or a pipe
_last_plain_progress = [-math.inf]


def progress_line(text: str) -> None:
    """One line redrawn in place on a terminal; into a file or a pipe, a plain line every PLAIN_PROGRESS_PERIOD."""
    if sys.stdout.isatty():
        sys.stdout.write("\r" + text[:110].ljust(110))
        sys.stdout.flush()
    elif text and time.monotonic() - _last_plain_progress[0] >= PLAIN_PROGRESS_PERIOD:
        _last_plain_progress[0] = time.monotonic()
        print(text[2:] if text[:1] in SPINNER else text, flush=True)


def end_progress() -> None:
    if sys.stdout.isatty():
        progress_line("")
        sys.stdout.write("\r")
    _last_plain_progress[0] = -math.inf


def wait_with_progress(commander, describe) -> Any:  # the action's Result message, None without one
    tick = 0
    while not commander.is_task_complete():
        progress_line(f"{SPINNER[tick % 4]} {describe(commander.feedback())}")
        tick += 1
    end_progress()
    return commander.result()


def describe_planning(feedback) -> str:
    if feedback is None:
        return "planning: waiting for the planner"
    best = "-" if not math.isfinite(feedback.best_cost) else f"{feedback.best_cost:.2f}"
    return (
        f"planning: level {feedback.level:8s} nodes expanded {feedback.nodes_expanded:6d}  "
        f"best cost {best}  {feedback.elapsed:6.1f} s"
    )


def describe_execution(feedback) -> str:
    if feedback is None:
        return "executing: starting"
    bar = "#" * int(30 * feedback.progress)
    return (
        f"executing: [{bar:30s}] {100 * feedback.progress:5.1f}%  t = {feedback.time_from_start:6.1f} s  "
        f"tracking error {feedback.tracking_error:.3f}"
    )


class SimObserver:
    """Reads the simulator's ground truth, snapshots and the graph markers (a small rclpy node)."""

    def __init__(self, node):
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from std_srvs.srv import Trigger
        from visualization_msgs.msg import MarkerArray

        from rlgp_interfaces.msg import SimState

        self.node = node
        self.state = None
        self.markers = None
        node.create_subscription(SimState, "/sim/state", self._on_state, 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(MarkerArray, "/reachability_service/graph_markers", self._on_markers, latched)
        self.snapshot = node.create_client(Trigger, "/sim/save_snapshot")
        self._trigger = Trigger

    def _on_state(self, message) -> None:
        self.state = message

    def _on_markers(self, message) -> None:
        self.markers = message

    def spin_for(self, seconds: float) -> None:
        import rclpy

        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def save_snapshot(self) -> str | None:
        import rclpy

        if not self.snapshot.wait_for_service(timeout_sec=2.0):
            return None
        future = self.snapshot.call_async(self._trigger.Request())
        rclpy.spin_until_future_complete(self.node, future, timeout_sec=10.0)
        answer = future.result() if future.done() else None
        return answer.message if answer is not None and answer.success else None

    def object_positions(self) -> dict[str, np.ndarray]:
        if self.state is None:
            return {}
        return {
            name: np.array([pose.position.x, pose.position.y, pose.position.z])
            for name, pose in zip(self.state.object_names, self.state.object_poses)
        }


def save_picture(world, trajectory_xy: np.ndarray, markers, path: Path) -> None:
    from .plotting import save_top_down

    def overlay(ax) -> None:
        if markers is not None:
            for marker in markers.markers:
                points = np.array([[p.x, p.y] for p in marker.points]) if marker.points else np.zeros((0, 2))
                if marker.type == marker.LINE_LIST and len(points):
                    for a, b in zip(points[0::2], points[1::2]):
                        ax.plot([a[0], b[0]], [a[1], b[1]], color="0.6", linewidth=0.3, alpha=0.5, zorder=3)
                elif marker.type == marker.SPHERE_LIST and len(points):
                    colour = "tab:green" if marker.id == 1 else "tab:blue"
                    label = "graph nodes added by queries" if marker.id == 1 else "graph nodes"
                    ax.scatter(points[:, 0], points[:, 1], s=5, color=colour, zorder=4, label=label)
        if len(trajectory_xy):
            ax.plot(trajectory_xy[:, 0], trajectory_xy[:, 1], color="gold", linewidth=2.2, zorder=6, label="base path")
        ax.legend(loc="upper right", fontsize=7)

    save_top_down(world, path, title=f"{world.name}: R-LGP plan (base path) and reachability graph", extra=overlay)


def write_videos(world, trajectory_message, gif: Path | None, mp4: Path | None) -> None:
    """The plan replayed on the simulator core, as a GIF and an MP4 (video.py), once the nodes are down; a failure
    here costs the videos, not the demo."""
    from rlgp_core.robot_model import load_robot

    from .paths import config_dir
    from .video import message_trajectory, record_video

    try:
        robot = load_robot(config_dir() / "robots" / "hsrb.yaml")
        _, frames = record_video(robot, world, message_trajectory(robot, trajectory_message), gif, mp4)
        print(f"saved {', '.join(str(path) for path in (gif, mp4) if path is not None)} ({frames} frames)")
    except Exception as error:  # noqa: BLE001 -- reported, and the run's result stands
        print(f"no video: {type(error).__name__}: {error}")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    world_file = Path(args.world).resolve()
    try:
        world = load_world(world_file)
    except RlgpError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    log_file = (out / "nodes.log").open("w")

    def node_log(line: str) -> None:
        log_file.write(line + "\n")
        log_file.flush()

    print(f"R-LGP demo: world '{world.name}' ({world_file}), goal {[list(f) for f in world.goal]}")
    print(f"starting the reachability service, planner, executor and simulator (logs: {out / 'nodes.log'})")
    import rclpy

    from rlgp_planner.ros_commander import PlannerCommander

    status = 1
    planned = None
    frames_dir = out / "frames"
    # the simulator shares this machine's cores with the other nodes (and, in the tests, with other jobs): a
    # feedback gap of half a second means a busy machine here, not a lost robot, so the executor waits longer
    overrides: dict[str, dict] = {
        "sim_robot": {"snapshot_dir": str(frames_dir)},
        "executor": {"joint_state_timeout": 5.0},
    }
    record = None if args.record == "none" else Path(args.record) if args.record else out / f"{world.name}.mcap"
    with Bringup("sim_hsr", world=str(world_file), log=node_log, overrides=overrides, record=record) as bringup:
        rclpy.init()
        commander = PlannerCommander("rlgp_demo")
        observer = SimObserver(rclpy.create_node("rlgp_demo_observer"))
        try:
            if not commander.wait_until_ready(timeout=120.0, executor=True):
                print("error: the planner or executor did not come up; see nodes.log", file=sys.stderr)
                return 1
            commander.plan(str(world_file), heuristic=args.heuristic, time_budget=args.budget, wait=False)
            result = wait_with_progress(commander, describe_planning)
            if result is None or not result.success:
                print(f"planning failed: {result.message if result else 'no result'}")
                return 1
            plan = result.plan
            planned = plan.trajectory
            metrics = plan.metrics
            print(f"plan ({len(plan.actions)} actions): {', '.join(plan.actions)}")
            print(
                f"  planning time {metrics.planning_time:.2f} s (symbolic {metrics.symbolic_time:.2f}, switches "
                f"{metrics.switch_time:.2f}, full path {metrics.path_time:.2f}); "
                f"base path {metrics.base_path_length:.2f} m; "
                f"{metrics.num_steps} steps; {metrics.nodes_expanded} nodes expanded; {metrics.replans} replans"
            )
            duration = plan.trajectory.points[-1].time_from_start.sec if plan.trajectory.points else 0
            frame_times: np.ndarray | list[float] = np.linspace(0.0, duration, args.frames) if args.frames > 0 else []
            frames: list[str | None] = []
            commander.execute(plan, wait=False)
            started = time.monotonic()
            tick = 0
            while not commander.is_task_complete():
                progress_line(f"{SPINNER[tick % 4]} {describe_execution(commander.feedback())}")
                tick += 1
                if len(frames) < len(frame_times) and time.monotonic() - started >= frame_times[len(frames)]:
                    frames.append(observer.save_snapshot())
            end_progress()
            executed = commander.result()
            frames.append(observer.save_snapshot())
            print(
                f"execution: {'succeeded' if executed and executed.success else 'FAILED'} "
                f"{executed.message if executed else ''} (max tracking error "
                f"{executed.max_tracking_error if executed else float('nan'):.3f})"
            )
            observer.spin_for(1.0)
            report = goal_report(world, observer.object_positions())
            for what, ok, where in report:
                print(f"  {'ok  ' if ok else 'MISS'} {what} {where}")
            contacts = observer.state.contact_events if observer.state is not None else -1
            print(f"  robot-furniture contact events during the run: {contacts}")
            xy = np.array([[p.positions[0], p.positions[1]] for p in plan.trajectory.points])
            picture = out / f"{world.name}_plan_top_down.png"
            save_picture(world, xy, observer.markers, picture)
            print(f"saved {picture}; frames: {[f for f in frames if f]}")
            status = 0 if executed and executed.success and all(ok for _, ok, _ in report) and contacts == 0 else 1
        finally:
            commander.destroy()
            observer.node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()
    codes = bringup.exit_codes
    print(f"nodes stopped: {codes}")
    if record is not None:
        print(f"recording: {record} (ros2 bag info / Foxglove)")
    videos = {
        kind: None if choice == "none" else Path(choice) if choice else out / f"{world.name}.{kind}"
        for kind, choice in (("gif", args.gif), ("mp4", args.mp4))
    }
    if planned is not None and any(videos.values()):
        write_videos(world, planned, videos["gif"], videos["mp4"])
    log_file.close()
    return status if all(code == 0 for code in codes.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
