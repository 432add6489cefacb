"""The reachability service node seen through ROS 2 with the in-process ReachabilityService's query interface.

LgpPlanner needs `heuristic_costs(pairs)` (answers with .cost, .ok, .failure) and `path(start, goal)` (.configurations,
.cost; QueryError when unreachable). RosReachabilityClient offers exactly these over the service node's
~/heuristic_cost_batch and ~/get_waypoints (one batch call per search expansion), plus graph_stats and load_world.

Calls block the calling thread until the answer comes, the timeout passes, `interrupted()` turns true or the service
node's liveliness topic lapses (it was killed or froze: noticed within about a second, not at the timeout); the node
must be spun by another thread meanwhile (a CallbackPool, as the planner node does), and the clients live in a
reentrant callback group so the answers are handled while the caller waits. A service absent, lost or silent past
the timeout raises ServiceUnavailable, an answer with success=false QueryError, each naming the service and what went
wrong. A service node that comes back is used again at the next call.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from geometry_msgs.msg import Point
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from std_msgs.msg import Empty

from rlgp_core.errors import Cancelled, QueryError, ServiceUnavailable
from rlgp_interfaces.srv import GetWaypoints, GraphStats, HeuristicCostBatch, LoadWorld
from rlgp_reachability_srv.reachability_service import PairAnswer
from rlgp_ros_common.ros_node_runner import ALIVE_TOPIC, LIVELINESS_LEASE, liveliness_qos

POLL_PERIOD = 0.05  # s between looks at `interrupted` while waiting for an answer
REVIVAL_WAIT = 5.0  # s a call waits for a lost service's liveliness to return: a restarted node is matched a
# moment after it is up (seen: 0.1-3 s on a loaded machine)


@dataclass(frozen=True)
class WaypointPath:
    """getWaypoints' answer: joint-space waypoints (n, nq) of the graph path and its cost (Eq. 4 units)."""

    configurations: np.ndarray
    cost: float
    joint_names: tuple[str, ...]
    from_library: bool


@dataclass(frozen=True)
class GraphStatus:
    robot: str
    world: str  # the name of the world the graph is built for
    num_nodes: int
    num_edges: int
    library_size: int
    cache_file: str


@dataclass(frozen=True)
class WorldLoad:
    message: str
    num_nodes: int
    build_time: float
    from_cache: bool


# a workspace point: a list, a tuple or an array of 3 numbers
PointLike = Sequence[float] | np.ndarray


def _point(x: PointLike) -> Point:
    values = [float(v) for v in x]
    if len(values) != 3:
        raise QueryError(f"reachability client: a workspace point has 3 coordinates, got {values}")
    return Point(x=values[0], y=values[1], z=values[2])


class RosReachabilityClient:
    def __init__(
        self,
        node: Node,
        prefix: str = "/reachability_service",
        timeout: float = 30.0,
        load_timeout: float = 300.0,
        interrupted: Callable[[], bool] = lambda: False,
    ):
        if not (math.isfinite(timeout) and timeout > 0 and math.isfinite(load_timeout) and load_timeout > 0):
            raise QueryError(
                f"reachability client: timeouts must be positive seconds, got timeout={timeout}, "
                f"load_timeout={load_timeout}"
            )
        self.node = node
        self.prefix = prefix.rstrip("/")
        self.timeout, self.load_timeout = timeout, load_timeout
        self.interrupted = interrupted
        group = ReentrantCallbackGroup()
        self._clients = {
            kind: node.create_client(kind, f"{self.prefix}/{name}", callback_group=group)
            for kind, name in (
                (HeuristicCostBatch, "heuristic_cost_batch"),
                (GetWaypoints, "get_waypoints"),
                (GraphStats, "graph_stats"),
                (LoadWorld, "load_world"),
            )
        }
        # None until the service's liveliness is first seen (a service without the topic falls back to timeouts)
        self._alive_count: int | None = None
        node.create_subscription(
            Empty,
            f"{self.prefix}/{ALIVE_TOPIC}",
            lambda _: None,
            liveliness_qos(),
            callback_group=group,
            event_callbacks=SubscriptionEventCallbacks(liveliness=self._on_liveliness),
        )

    def _on_liveliness(self, info) -> None:
        # a drop counts even when the rise was not seen (it may have come before the first wait)
        if info.alive_count > 0 or info.alive_count_change < 0 or self._alive_count is not None:
            self._alive_count = info.alive_count

    def liveliness(self) -> bool | None:
        """Whether the service node is alive by its liveliness topic; None until that was first seen."""
        return None if self._alive_count is None else self._alive_count > 0

    def _lost(self) -> bool:
        return self._alive_count == 0

    def wait_until_ready(self, timeout: float) -> bool:
        """True when every service of the node answers to discovery within `timeout` seconds."""
        return all(client.wait_for_service(timeout_sec=timeout) for client in self._clients.values())

    # ----- ReachabilityService's query interface ---------------------------------------------------------------
    def heuristic_costs(self, pairs: Sequence[tuple[PointLike, PointLike]]) -> list[PairAnswer]:
        """One answer per (start, goal) pair, in one service call; an unreachable pair has cost inf and an error."""
        if not pairs:
            return []
        request = HeuristicCostBatch.Request(starts=[_point(a) for a, _ in pairs], goals=[_point(b) for _, b in pairs])
        response = self._call(HeuristicCostBatch, request, self.timeout)
        if not (len(response.costs) == len(response.reachable) == len(response.messages) == len(pairs)):
            raise QueryError(
                f"{self._name(HeuristicCostBatch)} answered {len(response.costs)} costs for "
                f"{len(pairs)} pairs: {response.message}"
            )
        # the batch answer does not say which costs came from the library
        return [
            PairAnswer(cost, False) if ok else PairAnswer(math.inf, False, message or "unreachable (no reason given)")
            for cost, ok, message in zip(response.costs, response.reachable, response.messages)
        ]

    def path(self, start: PointLike, goal: PointLike) -> WaypointPath:
        response = self._call(GetWaypoints, GetWaypoints.Request(start=_point(start), goal=_point(goal)), self.timeout)
        if not response.success:
            raise QueryError(f"{self._name(GetWaypoints)}: {response.message}")
        waypoints = response.waypoints
        return WaypointPath(
            np.array([list(p.positions) for p in waypoints.points], float),
            response.cost,
            tuple(waypoints.joint_names),
            response.message == "from library",
        )

    # ----- the graph's world ---------------------------------------------------------------------------------
    def graph_stats(self) -> GraphStatus:
        response = self._call(GraphStats, GraphStats.Request(), self.timeout)
        if not response.success:
            raise QueryError(f"{self._name(GraphStats)}: {response.message}")
        return GraphStatus(
            response.robot,
            response.world,
            response.num_nodes,
            response.num_edges,
            response.library_size,
            response.cache_file,
        )

    def load_world(self, world_file: str, rebuild: bool = False) -> WorldLoad:
        """Makes the service build (or load from its cache) the graph of another world; waits up to load_timeout."""
        response = self._call(
            LoadWorld, LoadWorld.Request(world_file=str(world_file), rebuild=rebuild), self.load_timeout
        )
        if not response.success:
            raise QueryError(f"{self._name(LoadWorld)}: {response.message}")
        return WorldLoad(response.message, response.num_nodes, response.build_time, response.from_cache)

    # ----- plumbing ------------------------------------------------------------------------------------------
    def _name(self, kind: type) -> str:
        return self._clients[kind].service_name

    def _call(self, kind: type, request, timeout: float):
        client = self._clients[kind]
        lost = (
            f"{self._name(kind)}: the reachability service node stopped answering (its liveliness lapsed "
            f"{LIVELINESS_LEASE:.0f} s after its last sign of life: killed, crashed or frozen)"
        )
        revival_deadline = time.monotonic() + REVIVAL_WAIT
        while self._lost() and time.monotonic() < revival_deadline:
            time.sleep(POLL_PERIOD)
        if self._lost():
            raise ServiceUnavailable(lost)
        discovery_wait = min(timeout, 5.0)
        if not client.service_is_ready() and not client.wait_for_service(timeout_sec=discovery_wait):
            raise ServiceUnavailable(
                f"{self._name(kind)} is not available (not discovered within {discovery_wait:g} s): is the "
                f"reachability service node running (its prefix here is '{self.prefix}')?"
            )
        answered = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: answered.set())
        deadline = time.monotonic() + timeout
        while not answered.wait(POLL_PERIOD):
            if self.interrupted():
                client.remove_pending_request(future)
                raise Cancelled(f"{self._name(kind)}: call cancelled while waiting for the answer")
            if self._lost():
                client.remove_pending_request(future)
                raise ServiceUnavailable(lost)
            if time.monotonic() >= deadline:
                client.remove_pending_request(future)
                raise ServiceUnavailable(f"{self._name(kind)}: no answer within {timeout:.1f} s")
        if future.exception() is not None:
            raise ServiceUnavailable(f"{self._name(kind)}: the call failed: {future.exception()}")
        return future.result()
