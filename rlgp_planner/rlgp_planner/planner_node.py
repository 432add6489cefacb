"""ROS 2 node planning tasks with R-LGP (lgp.py's Algorithm 1): action server /planner/plan_task.

A goal (rlgp_interfaces/action/PlanTask) names a world file, optionally a PDDL problem (empty: the world's own goal),
a heuristic ('reachability' asks the reachability service node over ROS; 'euclidean' and 'none' need no service),
a time budget and a seed; an empty heuristic, a zero time budget and a zero seed take the node's parameters.
With the reachability heuristic the service must hold the goal's world: when graph_stats names another world (worlds
are told apart by name), the node asks the service to load_world the goal's file first.

Feedback comes from the planner's progress callback (level, nodes expanded, best cost, elapsed); a cancel request
stops the planner at its next check and ends the goal cancelled. The result carries success, a message and the Plan
message: the actions, one JointTrajectory over the 8 planning joints plus the gripper joint (time_from_start = the
plan's times; the yaw unwrapped), the metrics. A successful plan is also published on /planner/plan (transient
local) and drawn on /planner/markers (base path LINE_STRIP, a sphere at the hand for every keyframe).

Every bad goal (missing or malformed world or PDDL file, unknown heuristic, non-finite or negative budget, service
down) ends with success=false and a message; the node keeps serving. One goal at a time: a goal that arrives while
another is planning is rejected. Planning runs in the action's execute callback on a CallbackPool thread
(reentrant group), so service answers, feedback and cancel requests are handled meanwhile.

Parameters: robot_config, domain_file (defaults: the HSR config and the domain.pddl of rlgp_bringup_scripts),
reachability_service (prefix), heuristic, time_budget, seed, search_weight, exact_search_goals and search_patience
(level 1: weighted A* beyond that many goal atoms, see PlannerParams), service_timeout (s per query), load_timeout (s
for a world load), service_wait (s to wait for the service to appear), frame_id (of the trajectory and markers).
"""

from __future__ import annotations

import sys
import threading
import traceback
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
from geometry_msgs.msg import Point
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from trajectory_msgs.msg import JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from rlgp_core.errors import ConfigError, QueryError, RlgpError
from rlgp_core.robot_model import RobotConfig, RobotModel
from rlgp_core.world import World, load_world
from rlgp_interfaces.action import PlanTask
from rlgp_interfaces.msg import Plan as PlanMessage
from rlgp_interfaces.msg import PlanMetrics as PlanMetricsMessage
from rlgp_ros_common.messages import array_to_point, marker
from rlgp_ros_common.ros_node_runner import NodeParameter, declare_parameters, default_file, run_node

from .clearance import Margins
from .lgp import Heuristic, LgpPlanner, Plan, PlannerParams
from .path_optimisation import PathParams
from .pddl_model import Problem, load_domain, load_problem
from .ros_reachability_client import RosReachabilityClient
from .switch_optimiser import KeyframeParams

SHUTDOWN_WAIT = 15.0  # s for a running plan to notice the shutdown (the planner checks between candidates)
BASE_PATH_HEIGHT = 0.02  # m above the floor where the base path is drawn
KEYFRAME_DIAMETER = 0.06  # m


@dataclass(frozen=True)
class PlanGoal:
    """A checked goal: absolute file paths and the planner's parameters."""

    world_file: Path
    task_file: Path | None
    params: PlannerParams


def checked_goal(goal: PlanTask.Goal, defaults: PlannerParams) -> PlanGoal:
    """The goal's fields with the node's defaults filled in; ConfigError says which field is wrong."""
    if not goal.world_file:
        raise ConfigError(
            "goal: world_file is empty; give the path of a world YAML file "
            "(e.g. ros_ws/src/rlgp_description/config/worlds/pick_and_place.yaml)"
        )
    # PlannerParams checks the heuristic's name and the budget's value, and says what is valid
    params = replace(
        defaults,
        heuristic=goal.heuristic or defaults.heuristic,
        time_budget=goal.time_budget if goal.time_budget != 0.0 else defaults.time_budget,
        seed=goal.seed or defaults.seed,
    )
    # the service node runs elsewhere: it must get the same file whatever its working directory
    return PlanGoal(
        Path(goal.world_file).expanduser().resolve(),
        Path(goal.task_file).expanduser().resolve() if goal.task_file else None,
        params,
    )


def check_task_fits_world(problem: Problem, world: World) -> None:
    """Every object the PDDL problem names must be a body or drawer of the world, or there is no geometry for it."""
    known = set(world.bodies) | set(world.drawers)
    unknown = sorted(set(problem.objects) - known)
    if unknown:
        raise ConfigError(
            f"task {problem.source}: object(s) {unknown} are not in world '{world.name}' "
            f"({world.source}); its bodies and drawers: {sorted(known)}"
        )


def plan_message(plan: Plan, robot: RobotModel, frame_id: str) -> PlanMessage:
    message = PlanMessage(task=plan.task, actions=plan.action_names)
    message.metrics = PlanMetricsMessage(**{f.name: getattr(plan.metrics, f.name) for f in fields(plan.metrics)})
    trajectory = plan.trajectory
    if trajectory is None:
        return message
    message.trajectory.header.frame_id = frame_id
    gripper_joint = robot.config.gripper_joint
    message.trajectory.joint_names = list(robot.joint_names) + ([gripper_joint] if gripper_joint else [])
    for t, q, gripper in zip(trajectory.times, trajectory.q, trajectory.gripper):
        positions = [float(v) for v in q] + ([float(gripper)] if gripper_joint else [])
        message.trajectory.points.append(
            JointTrajectoryPoint(positions=positions, time_from_start=Duration(seconds=float(t)).to_msg())
        )
    return message


def keyframe_indices(phase_index: np.ndarray) -> list[int]:
    """The last sample of every phase: where the robot is at each kinematic switch (and at the end)."""
    return [int(np.flatnonzero(phase_index == phase)[-1]) for phase in np.unique(phase_index)]


def plan_markers(plan: Plan, robot: RobotModel, frame_id: str, stamp) -> MarkerArray:
    trajectory = plan.trajectory
    if trajectory is None:  # markers are drawn for a found plan only
        raise ValueError(f"plan_markers: the plan for '{plan.task}' has no trajectory")
    base = marker("planner_base_path", 0, Marker.LINE_STRIP, 0.02, (1.0, 0.6, 0.0, 1.0), frame_id, stamp)
    base.points = [Point(x=float(q[0]), y=float(q[1]), z=BASE_PATH_HEIGHT) for q in trajectory.q]
    keyframes = marker(
        "planner_keyframes", 0, Marker.SPHERE_LIST, KEYFRAME_DIAMETER, (0.1, 0.9, 0.3, 0.9), frame_id, stamp
    )
    for index in keyframe_indices(trajectory.phase_index):
        x = robot.ee_position(trajectory.q[index])
        keyframes.points.append(array_to_point(x))
    clear = Marker(action=Marker.DELETEALL)  # an earlier plan's markers go
    return MarkerArray(markers=[clear, base, keyframes])


PARAMETERS = {
    "robot_config": NodeParameter("", "robot config YAML; empty: the packaged HSR"),
    "domain_file": NodeParameter("", "PDDL domain; empty: the packaged domain.pddl"),
    "reachability_service": NodeParameter("/reachability_service", "name of the reachability service node"),
    "heuristic": NodeParameter(
        str(PlannerParams().heuristic), "default level-1 heuristic: reachability, euclidean or none"
    ),
    "time_budget": NodeParameter(PlannerParams().time_budget, "s a plan may take unless its goal says", 1e-3),
    "seed": NodeParameter(0, "random seed of the level-2 starts", 0),
    "search_weight": NodeParameter(
        PlannerParams().search_weight, "weight of the weighted A* beyond exact_search_goals goal atoms", 1.0
    ),
    "exact_search_goals": NodeParameter(
        PlannerParams().exact_search_goals, "goal atoms up to which level 1 is exact A*", 0
    ),
    "search_patience": NodeParameter(
        PlannerParams().search_patience, "expansions of one weighted candidate before the weight rises", 1
    ),
    "base_margin": NodeParameter(Margins().base, "m the base keeps from furniture", 0.0, 0.5),
    "arm_margin": NodeParameter(Margins().arm, "m the arm and hand keep from furniture", 0.0, 0.5),
    "service_timeout": NodeParameter(30.0, "s a reachability service call may take", 1e-3),
    "load_timeout": NodeParameter(300.0, "s a world load (a graph build) may take", 1e-3),
    "service_wait": NodeParameter(5.0, "s a goal waits for the reachability service to appear", 0.0),
    "frame_id": NodeParameter("odom", "frame of the plan and its markers"),
}


class PlannerNode(Node):
    def __init__(self):
        super().__init__("planner")
        get = declare_parameters(self, PARAMETERS).__getitem__
        robot_config = get("robot_config") or default_file("robot_config", ("robots", "hsrb.yaml"))
        domain_file = get("domain_file") or default_file("domain_file", ("tasks", "domain.pddl"))
        self.robot = RobotModel(RobotConfig.from_yaml(robot_config))
        self.domain = load_domain(domain_file)
        margins = Margins(base=float(get("base_margin")), arm=float(get("arm_margin")))
        self.defaults = PlannerParams(
            heuristic=get("heuristic"),
            time_budget=float(get("time_budget")),
            seed=int(get("seed")),
            search_weight=float(get("search_weight")),
            exact_search_goals=int(get("exact_search_goals")),
            search_patience=int(get("search_patience")),
            keyframes=KeyframeParams(margins=margins),
            path=PathParams(margins=margins),
        )
        self.frame_id = get("frame_id")
        self.service_wait = float(get("service_wait"))
        self._stopping = threading.Event()
        self._busy = threading.Lock()
        self._goal_handle = None
        group = ReentrantCallbackGroup()
        self.reachability = RosReachabilityClient(
            self,
            get("reachability_service"),
            float(get("service_timeout")),
            float(get("load_timeout")),
            interrupted=self._interrupted,
        )
        latched = QoSProfile(
            depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE
        )
        self.plan_publisher = self.create_publisher(PlanMessage, "~/plan", latched)
        self.marker_publisher = self.create_publisher(MarkerArray, "~/markers", latched)
        self.action_server = ActionServer(
            self,
            PlanTask,
            "~/plan_task",
            self.execute,
            callback_group=group,
            goal_callback=self.on_goal,
            cancel_callback=self.on_cancel,
        )
        self.get_logger().info(
            f"planner ready for robot '{self.robot.config.name}' on {self.get_fully_qualified_name()}/plan_task"
        )

    # ----- goal admission --------------------------------------------------------------------------------------
    def on_goal(self, goal: PlanTask.Goal) -> GoalResponse:
        # taken here, not in execute: two goals arriving together must not both be accepted
        if self._stopping.is_set() or not self._busy.acquire(blocking=False):
            self.get_logger().warning(f"rejected a goal for {goal.world_file!r}: a plan is being made")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def on_cancel(self, goal_handle) -> CancelResponse:
        return CancelResponse.ACCEPT

    def _interrupted(self) -> bool:
        handle = self._goal_handle
        return self._stopping.is_set() or (handle is not None and handle.is_cancel_requested)

    # ----- planning --------------------------------------------------------------------------------------------
    def execute(self, goal_handle) -> PlanTask.Result:
        # busy until the result is published too: stop() waits for it, so nothing publishes on a destroyed node
        self._goal_handle = goal_handle
        try:
            return self._finish(goal_handle, *self._plan(goal_handle))
        finally:
            self._goal_handle = None
            self._busy.release()

    def _finish(self, goal_handle, success: bool, message: str, plan: Plan | None) -> PlanTask.Result:
        if goal_handle.is_cancel_requested:
            detail = "a plan had been found; it is discarded" if success else message
            # the planner's own "cancelled in the <level> level (...)" is kept: it says where planning stopped
            success, message = False, detail if detail.startswith("cancel") else f"cancelled ({detail})"
            goal_handle.canceled()
        elif self._stopping.is_set() and not success:
            message = f"the planner is shutting down ({message})"
            goal_handle.abort()
        elif success:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        result = PlanTask.Result(success=success, message=message)
        if plan is not None:
            result.plan = plan_message(plan, self.robot, self.frame_id)
            if success:
                self.plan_publisher.publish(result.plan)
                self.marker_publisher.publish(
                    plan_markers(plan, self.robot, self.frame_id, self.get_clock().now().to_msg())
                )
        if success:
            if plan is None:  # _plan returns its Plan with every success
                raise RuntimeError("the planner reported a success without a plan")
            self.get_logger().info(f"plan for {goal_handle.request.world_file}: {plan.action_names}")
        else:
            self.get_logger().warning(f"no plan for {goal_handle.request.world_file!r}: {message}")
        return result

    def _plan(self, goal_handle) -> tuple[bool, str, Plan | None]:
        request = goal_handle.request
        try:
            goal = checked_goal(request, self.defaults)
            world = load_world(goal.world_file)
            problem = load_problem(goal.task_file, self.domain) if goal.task_file else None
            if problem is not None:
                check_task_fits_world(problem, world)
            reachability = None
            if goal.params.heuristic is Heuristic.REACHABILITY:
                reachability = self._reachability_for(world, goal.world_file)
            planner = LgpPlanner(self.robot, self.domain, goal.params, reachability)
        except RlgpError as error:
            return False, str(error), None
        params = goal.params
        self.get_logger().info(
            f"planning '{world.name}' ({goal.task_file or 'the world goal'}) with heuristic "
            f"'{params.heuristic}', budget {params.time_budget:.1f} s, seed {params.seed}"
        )

        def progress(level: str, nodes_expanded: int, best_cost: float, elapsed: float) -> None:
            goal_handle.publish_feedback(
                PlanTask.Feedback(
                    level=level, nodes_expanded=int(nodes_expanded), best_cost=float(best_cost), elapsed=float(elapsed)
                )
            )

        try:
            plan = planner.plan(
                world, problem, progress=progress, should_cancel=self._interrupted, log=self.get_logger().info
            )
        except Exception as error:  # noqa: BLE001 -- a planner bug must not take the node down; the trace is logged
            self.get_logger().error(traceback.format_exc())
            return False, f"internal planner error ({type(error).__name__}: {error})", None
        return plan.success, plan.message, plan

    def _reachability_for(self, world: World, world_file: Path) -> RosReachabilityClient:
        """The service client, after making sure the service is up, plans for this robot and holds this world."""
        client = self.reachability
        if not client.wait_until_ready(self.service_wait):
            raise QueryError(
                f"heuristic 'reachability': the reachability service '{client.prefix}' is not available "
                f"within {self.service_wait:.1f} s; start rlgp_reachability_srv.service_node or use the "
                f"heuristic 'euclidean' or 'none'"
            )
        try:
            status = client.graph_stats()
        except QueryError:
            status = None  # the service has no world yet
        if status is not None and status.robot != self.robot.config.name:
            raise QueryError(
                f"the reachability service '{client.prefix}' holds a graph for robot '{status.robot}', "
                f"this planner plans for '{self.robot.config.name}'"
            )
        if status is None or status.world != world.name:
            self.get_logger().info(
                f"asking {client.prefix} to load world '{world.name}' ({world_file}); it held "
                f"'{status.world if status else 'none'}'"
            )
            loaded = client.load_world(str(world_file))
            self.get_logger().info(f"service loaded '{world.name}': {loaded.num_nodes} nodes, {loaded.message}")
        return client

    def stop(self) -> None:
        """Makes a running plan end at its next check and waits for it, before the node goes away."""
        self._stopping.set()
        if self._busy.acquire(timeout=SHUTDOWN_WAIT):
            self._busy.release()


def main(args: list[str] | None = None) -> int:
    return run_node(PlannerNode, "planner", args)


if __name__ == "__main__":
    sys.exit(main())
