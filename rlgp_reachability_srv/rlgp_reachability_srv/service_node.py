"""ROS 2 node serving the reachability graph: heuristic costs, waypoints, statistics, world loading.

Services (under the node's name, default /reachability_service/...):
  heuristic_cost (rlgp_interfaces/HeuristicCost), heuristic_cost_batch (HeuristicCostBatch),
  get_waypoints (GetWaypoints), graph_stats (GraphStats), load_world (LoadWorld).
Topics: ~/graph_markers (visualization_msgs/MarkerArray, transient local): nodes, edges, the last path; ~/alive
(std_msgs/Empty, never published; its DDS liveliness tells clients within a second that the node died or froze).
Callbacks run in a reentrant group on a multi-threaded executor, so many clients are served at once; the graph's
own lock keeps it consistent. Every failure becomes success=false with a message, never a crash.

Started bare (as `ros2 run` does), the node serves the packaged HSR config and pick_and_place world of
rlgp_bringup_scripts, found through the ament index (this package sits below that one and imports nothing from it).
load_world reads only below world_dirs: by default the packaged worlds and the start-up world's directory.
"""

from __future__ import annotations

import math
import sys
import threading

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Empty
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from rlgp_core.errors import RlgpError
from rlgp_core.input_files import bounded
from rlgp_interfaces.srv import GetWaypoints, GraphStats, HeuristicCost, HeuristicCostBatch, LoadWorld
from rlgp_ros_common.messages import array_to_point, marker, point_to_array, seconds_to_duration
from rlgp_ros_common.ros_node_runner import (
    ALIVE_TOPIC,
    NodeParameter,
    declare_parameters,
    default_file,
    liveliness_qos,
    packaged_config,
    run_node,
)

from .reachability_graph import GRAPH_PARAMETER_BOUNDS, GraphParams
from .reachability_service import ReachabilityService, settings_from_parameters

MAX_WAYPOINT_PERIOD = 3600.0  # s; bounds the trajectory's times (a Duration's seconds are an int32)

# what each graph parameter means; its range is GraphParams' own (GRAPH_PARAMETER_BOUNDS)
GRAPH_PARAMETER_MEANINGS = {
    "n_nodes": "end-effector positions the graph samples and validates by whole-body IK",
    "k": "nearest neighbours each node gets lazy edges to",
    "attach_edges": "a query node stops checking its k nearest once this many edges are free",
    "w_x": "Eq. 3 weight of the Cartesian distance of an edge",
    "w_q": "Eq. 3 weight of the joint-space distance of an edge",
    "w_c": "Eq. 3 weight of the node cost (posture) of an edge",
    "interpolation_steps": "configurations checked along an edge (L of Sec. IV-B)",
    "enhance_rounds": "node-enhancement rounds before a query gives up",
    "enhance_samples": "samples per enhancement round",
    "enhance_sigma": "m, spread of the first enhancement round's samples",
    "enhance_shrink": "factor the spread shrinks by each round",
    "max_replans": "Dijkstra replans after edge removals per query",
    "bridge_pairs": "closest node pairs checked across a gap before enhancing it",
    "max_sample_attempts": "samples drawn at most to validate n_nodes nodes",
    "seed": "random seed of sampling and enhancement",
    "library_resolution": "m, rounding of end points in the solution library's keys (Eq. 4)",
    "endpoint_placements": "IK nodes at different base placements per query end point",
    "endpoint_separation": "m, least distance between those base placements",
}
PARAMETERS = {
    "robot_config": NodeParameter("", "robot config YAML; empty: the packaged HSR"),
    "world_file": NodeParameter("", "world YAML served at start-up; empty: the packaged pick_and_place world"),
    "cache_dir": NodeParameter("", "folder of the graph cache; empty: no cache"),
    "frame_id": NodeParameter("odom", "frame of the markers and waypoints"),
    "waypoint_period": NodeParameter(0.5, "s between waypoints of a returned trajectory", 1e-3, MAX_WAYPOINT_PERIOD),
    "max_batch_pairs": NodeParameter(1000, "most pairs one heuristic_cost_batch request may hold", 1),
    "build_timeout": NodeParameter(300.0, "s a graph build may take", 1e-3),
    **{
        name: NodeParameter(
            field.default,
            f"GraphParams.{name}: {GRAPH_PARAMETER_MEANINGS[name]}",
            GRAPH_PARAMETER_BOUNDS[name][0],
            None if GRAPH_PARAMETER_BOUNDS[name][1] in (None, math.inf) else GRAPH_PARAMETER_BOUNDS[name][1],
        )
        for name, field in GraphParams.__dataclass_fields__.items()
    },
}
DEFAULT_ROBOT = ("robots", "hsrb.yaml")
DEFAULT_WORLD = ("worlds", "pick_and_place.yaml")


class ReachabilityServiceNode(Node):
    def __init__(self):
        super().__init__("reachability_service")
        get = declare_parameters(self, PARAMETERS).__getitem__
        # a string array has no default to declare it by
        self.declare_parameter(
            "world_dirs",
            Parameter.Type.STRING_ARRAY,
            ParameterDescriptor(description="folders load_world may read besides the packaged worlds", read_only=True),
        )
        self.waypoint_period = float(get("waypoint_period"))
        self.max_batch_pairs = int(get("max_batch_pairs"))
        robot_config = get("robot_config") or default_file("robot_config", DEFAULT_ROBOT)
        world_file = get("world_file") or default_file("world_file", DEFAULT_WORLD)
        packaged_worlds = packaged_config(DEFAULT_WORLD[0])
        world_dirs = [
            *([str(packaged_worlds)] if packaged_worlds else []),
            *self.get_parameter_or("world_dirs", Parameter("world_dirs", value=[])).value,
        ]
        settings = settings_from_parameters(
            robot_config,
            world_file,
            get("cache_dir"),
            {name: get(name) for name in GraphParams.__dataclass_fields__},
            world_dirs=world_dirs,
            build_timeout=get("build_timeout"),
        )
        self.service = ReachabilityService(settings, log=self.get_logger().info, warn=self.get_logger().warning)
        self.frame_id = get("frame_id")
        group = ReentrantCallbackGroup()
        self.create_service(HeuristicCost, "~/heuristic_cost", self.on_heuristic_cost, callback_group=group)
        self.create_service(
            HeuristicCostBatch, "~/heuristic_cost_batch", self.on_heuristic_cost_batch, callback_group=group
        )
        self.create_service(GetWaypoints, "~/get_waypoints", self.on_get_waypoints, callback_group=group)
        self.create_service(GraphStats, "~/graph_stats", self.on_graph_stats, callback_group=group)
        self.create_service(LoadWorld, "~/load_world", self.on_load_world, callback_group=group)
        latched = QoSProfile(
            depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE
        )
        self.marker_publisher = self.create_publisher(MarkerArray, "~/graph_markers", latched)
        self.alive_publisher = self.create_publisher(Empty, f"~/{ALIVE_TOPIC}", liveliness_qos())
        self._marker_lock = threading.Lock()
        if self.service.graph is not None:
            self.publish_markers()
        self.get_logger().info("reachability service ready")

    # ----- callbacks ---------------------------------------------------------------------------------------
    def on_heuristic_cost(self, request, response):
        answer = self.service.heuristic_cost(point_to_array(request.start), point_to_array(request.goal))
        response.success, response.message = answer.ok, answer.failure or ""
        response.cost, response.from_library = answer.cost, answer.from_library
        return response

    def on_heuristic_cost_batch(self, request, response):
        if len(request.starts) != len(request.goals):
            response.success = False
            response.message = f"starts and goals differ in length ({len(request.starts)} vs {len(request.goals)})"
            return response
        if len(request.starts) > self.max_batch_pairs:
            response.success = False
            response.message = (
                f"batch of {len(request.starts)} pairs; the limit is {self.max_batch_pairs} "
                "(parameter max_batch_pairs): split it"
            )
            return response
        answers = self.service.heuristic_costs(
            [(point_to_array(a), point_to_array(b)) for a, b in zip(request.starts, request.goals)]
        )
        response.costs = [a.cost for a in answers]
        response.reachable = [a.ok for a in answers]
        response.messages = [a.failure or "" for a in answers]
        failed = sum(not a.ok for a in answers)
        response.success = failed == 0
        response.message = "" if failed == 0 else f"{failed} of {len(answers)} pairs failed; see messages"
        return response

    def on_get_waypoints(self, request, response):
        try:
            result = self.service.path(point_to_array(request.start), point_to_array(request.goal))
        except RlgpError as error:
            response.success, response.message = False, str(error)
            return response
        trajectory = JointTrajectory()
        trajectory.header.frame_id = self.frame_id
        trajectory.joint_names = list(self.service.robot.joint_names)
        for index, q in enumerate(result.configurations):
            trajectory.points.append(
                JointTrajectoryPoint(
                    positions=[float(v) for v in q], time_from_start=seconds_to_duration(index * self.waypoint_period)
                )
            )
        response.success, response.message = True, "from library" if result.from_library else ""
        response.cost, response.waypoints = result.cost, trajectory
        self.publish_markers()
        return response

    def on_graph_stats(self, request, response):
        try:
            stats = self.service.stats()
        except RlgpError as error:
            response.success, response.message = False, str(error)
            return response
        response.success = True
        graph = stats.graph
        response.robot, response.world = stats.robot, stats.world
        response.num_nodes, response.num_edges = graph.nodes, graph.edges
        response.num_checked_edges = graph.checked_edges
        response.num_removed_edges = graph.removed_edges
        response.num_enhanced_nodes = graph.enhanced_nodes
        response.library_size = graph.library_size
        response.build_time = float(graph.build.build_time_s)
        response.cache_file = str(stats.cache_file or "")
        return response

    def on_load_world(self, request, response):
        try:
            report = self.service.load_world(request.world_file, rebuild=request.rebuild)
        except (RlgpError, OSError) as error:
            response.success = False
            response.message = bounded(f"world not loaded, the previous one stays: {error}")
            return response
        response.success, response.message = True, report.message
        response.num_nodes, response.build_time, response.from_cache = (
            report.num_nodes,
            report.build_time,
            report.from_cache,
        )
        self.publish_markers()
        return response

    def stop(self) -> None:
        """Ends a running build, then persists what the queries taught the graph (enhanced nodes, removed edges,
        library) before exiting."""
        self.service.stop()
        self.service.save()

    # ----- RViz --------------------------------------------------------------------------------------------
    def publish_markers(self) -> None:
        graph = self.service.graph
        if graph is None:
            return
        with self._marker_lock:
            state = graph.export_state()
            points = state.points
            built = self.service.settings.graph.n_nodes  # ids past the build's nodes were added by queries
            alive = [k for k in range(len(points)) if state.alive[k]]
            stamp = self.get_clock().now().to_msg()

            def graph_marker(identifier: int, kind: int, scale: float, rgba: tuple[float, float, float, float]):
                return marker("reachability_graph", identifier, kind, scale, rgba, self.frame_id, stamp)

            nodes = graph_marker(0, Marker.SPHERE_LIST, 0.03, (0.2, 0.4, 1.0, 0.9))
            nodes.points = [array_to_point(points[k]) for k in alive if k < built]
            added = graph_marker(1, Marker.SPHERE_LIST, 0.03, (0.1, 0.8, 0.2, 0.9))
            added.points = [array_to_point(points[k]) for k in alive if k >= built]
            lines = graph_marker(2, Marker.LINE_LIST, 0.004, (0.6, 0.6, 0.6, 0.5))
            for i, j in state.edge_pairs:
                lines.points.extend([array_to_point(points[i]), array_to_point(points[j])])
            path = graph_marker(3, Marker.LINE_STRIP, 0.015, (1.0, 0.1, 0.1, 1.0))
            if self.service.last_path is not None:
                path.points = [array_to_point(x) for x in self.service.last_path.points]
            self.marker_publisher.publish(MarkerArray(markers=[nodes, added, lines, path]))


def main(args: list[str] | None = None) -> int:
    return run_node(ReachabilityServiceNode, "reachability_service", args)


if __name__ == "__main__":
    sys.exit(main())
