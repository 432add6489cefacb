"""The rlgp_interfaces package is built, its types match the agreed definitions field by field, and
every message survives a round trip through ROS serialization and through a real service call."""

import importlib
import itertools
import math
import threading
from pathlib import Path
from typing import Any, Iterator

import pytest

REPO = Path(__file__).resolve().parents[1]
INSTALL = REPO / "ros_ws" / "install" / "rlgp_interfaces"
SETUP_HINT = (
    "run `bash rlgp_bringup_scripts/scripts/setup_env.sh`, then run the tests through "
    "rlgp_bringup_scripts/scripts/run_tests.sh (or `source rlgp_bringup_scripts/scripts/env.sh` first)"
)

POINT = "geometry_msgs/Point"
TRAJECTORY = "trajectory_msgs/JointTrajectory"
RESPONSE_HEAD = {"success": "boolean", "message": "string"}

# The agreed definitions, as rosidl reports them.
EXPECTED_FIELDS: dict[str, dict[str, str]] = {
    "srv.HeuristicCost.Request": {"start": POINT, "goal": POINT},
    "srv.HeuristicCost.Response": {**RESPONSE_HEAD, "cost": "double", "from_library": "boolean"},
    "srv.HeuristicCostBatch.Request": {"starts": f"sequence<{POINT}>", "goals": f"sequence<{POINT}>"},
    "srv.HeuristicCostBatch.Response": {
        **RESPONSE_HEAD,
        "costs": "sequence<double>",
        "reachable": "sequence<boolean>",
        "messages": "sequence<string>",
    },
    "srv.GetWaypoints.Request": {"start": POINT, "goal": POINT},
    "srv.GetWaypoints.Response": {**RESPONSE_HEAD, "cost": "double", "waypoints": TRAJECTORY},
    "srv.GraphStats.Request": {},
    "srv.GraphStats.Response": {
        **RESPONSE_HEAD,
        "robot": "string",
        "world": "string",
        "num_nodes": "uint32",
        "num_edges": "uint32",
        "num_checked_edges": "uint32",
        "num_removed_edges": "uint32",
        "num_enhanced_nodes": "uint32",
        "library_size": "uint32",
        "build_time": "double",
        "cache_file": "string",
    },
    "srv.LoadWorld.Request": {"world_file": "string", "rebuild": "boolean"},
    "srv.LoadWorld.Response": {**RESPONSE_HEAD, "num_nodes": "uint32", "build_time": "double", "from_cache": "boolean"},
    "msg.PlanMetrics": {
        "planning_time": "double",
        "symbolic_time": "double",
        "switch_time": "double",
        "path_time": "double",
        "base_path_length": "double",
        "num_steps": "uint32",
        "cost": "double",
        "nodes_expanded": "uint32",
        "replans": "uint32",
    },
    "msg.Plan": {
        "task": "string",
        "actions": "sequence<string>",
        "trajectory": TRAJECTORY,
        "metrics": "rlgp_interfaces/PlanMetrics",
    },
    "action.PlanTask.Goal": {
        "task_file": "string",
        "world_file": "string",
        "heuristic": "string",
        "time_budget": "double",
        "seed": "uint32",
    },
    "action.PlanTask.Result": {**RESPONSE_HEAD, "plan": "rlgp_interfaces/Plan"},
    "action.PlanTask.Feedback": {
        "level": "string",
        "nodes_expanded": "uint32",
        "best_cost": "double",
        "elapsed": "double",
    },
    "action.ExecutePlan.Goal": {"plan": "rlgp_interfaces/Plan"},
    "action.ExecutePlan.Result": {**RESPONSE_HEAD, "max_tracking_error": "double"},
    "action.ExecutePlan.Feedback": {"progress": "double", "time_from_start": "double", "tracking_error": "double"},
}


def interface_type(dotted: str) -> type:
    """'srv.HeuristicCost.Request' -> the generated class; fails with a set-up hint when the build is missing."""
    if not INSTALL.is_dir():
        pytest.fail(f"{INSTALL} does not exist: the interface package is not built; {SETUP_HINT}")
    kind, *names = dotted.split(".")
    try:
        module = importlib.import_module(f"rlgp_interfaces.{kind}")
    except ImportError as error:
        pytest.fail(f"rlgp_interfaces.{kind} does not import ({error}); {SETUP_HINT}")
    value: Any = module
    for name in names:
        value = getattr(value, name)
    return value


def message_type(type_name: str) -> type:
    """'geometry_msgs/Point' -> geometry_msgs.msg.Point."""
    package, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def sample_value(type_name: str, counter: Iterator[int]) -> Any:
    """A value of a rosidl type whose every leaf differs from the default and from the other leaves."""
    if type_name.startswith("sequence<"):
        element = type_name[len("sequence<") : -1]
        return [sample_value(element, counter) for _ in range(2)]
    if type_name == "boolean":
        return True
    if type_name in ("double", "float"):
        return next(counter) + 0.25
    if type_name.startswith(("int", "uint")):
        return next(counter)
    if type_name == "string":
        return f"text {next(counter)}"
    return filled_message(message_type(type_name), counter)


def filled_message(cls: type, counter: Iterator[int]) -> Any:
    message = cls()
    for field, type_name in cls.get_fields_and_field_types().items():
        setattr(message, field, sample_value(type_name, counter))
    return message


@pytest.mark.parametrize("dotted", sorted(EXPECTED_FIELDS))
def test_generated_type_has_exactly_the_agreed_fields(dotted: str) -> None:
    assert interface_type(dotted).get_fields_and_field_types() == EXPECTED_FIELDS[dotted]


@pytest.mark.parametrize("dotted", sorted(EXPECTED_FIELDS))
def test_filled_message_survives_serialization(dotted: str) -> None:
    from rclpy.serialization import deserialize_message, serialize_message

    cls = interface_type(dotted)
    original = filled_message(cls, itertools.count(1))
    restored = deserialize_message(serialize_message(original), cls)
    assert restored == original
    if EXPECTED_FIELDS[dotted]:
        # Guards against a filler that leaves defaults, which would round-trip trivially.
        assert restored != cls()


def test_heuristic_batch_keeps_points_infinite_costs_and_per_pair_messages() -> None:
    from geometry_msgs.msg import Point
    from rclpy.serialization import deserialize_message, serialize_message

    request_type = interface_type("srv.HeuristicCostBatch.Request")
    response_type = interface_type("srv.HeuristicCostBatch.Response")
    request = request_type(
        starts=[Point(x=0.5, y=-1.0, z=0.8), Point(x=2.0, y=0.0, z=0.65)],
        goals=[Point(x=1.5, y=2.0, z=0.7), Point(x=-0.3, y=0.1, z=1.1)],
    )
    restored_request = deserialize_message(serialize_message(request), request_type)
    assert [(p.x, p.y, p.z) for p in restored_request.starts] == [(0.5, -1.0, 0.8), (2.0, 0.0, 0.65)]
    assert [(p.x, p.y, p.z) for p in restored_request.goals] == [(1.5, 2.0, 0.7), (-0.3, 0.1, 1.1)]

    response = response_type(
        success=True, message="", costs=[3.25, math.inf], reachable=[True, False], messages=["", "goal inside table2"]
    )
    restored = deserialize_message(serialize_message(response), response_type)
    assert list(restored.costs) == [3.25, math.inf]
    assert list(restored.reachable) == [True, False]
    assert list(restored.messages) == ["", "goal inside table2"]


def test_action_types_carry_the_goal_result_and_feedback_services() -> None:
    for action in ("PlanTask", "ExecutePlan"):
        action_type = interface_type(f"action.{action}")
        send_goal = action_type.Impl.SendGoalService
        assert send_goal.Request.get_fields_and_field_types()["goal"] == f"rlgp_interfaces/{action}_Goal"
        get_result = action_type.Impl.GetResultService
        assert get_result.Response.get_fields_and_field_types()["result"] == f"rlgp_interfaces/{action}_Result"
        feedback = action_type.Impl.FeedbackMessage
        assert feedback.get_fields_and_field_types()["feedback"] == f"rlgp_interfaces/{action}_Feedback"


def test_batch_service_answers_over_dds_between_two_nodes() -> None:
    import rclpy
    from geometry_msgs.msg import Point
    from rclpy.executors import SingleThreadedExecutor

    service_type = interface_type("srv.HeuristicCostBatch")

    def distances(request: Any, response: Any) -> Any:
        response.costs = [math.dist((a.x, a.y, a.z), (b.x, b.y, b.z)) for a, b in zip(request.starts, request.goals)]
        response.reachable = [True] * len(request.starts)
        response.messages = [""] * len(request.starts)
        response.success = True
        return response

    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    try:
        server_node = rclpy.create_node("test_interfaces_server", context=context)
        client_node = rclpy.create_node("test_interfaces_client", context=context)
        server_node.create_service(service_type, "test_interfaces/heuristic_cost_batch", distances)
        client = client_node.create_client(service_type, "test_interfaces/heuristic_cost_batch")
        executor.add_node(server_node)
        executor.add_node(client_node)
        spinner = threading.Thread(target=executor.spin, daemon=True)
        spinner.start()
        assert client.wait_for_service(timeout_sec=10.0), "service not discovered within 10 s"
        request = service_type.Request(
            starts=[Point(x=0.0, y=0.0, z=0.0), Point(x=1.0, y=1.0, z=1.0)],
            goals=[Point(x=3.0, y=4.0, z=0.0), Point(x=1.0, y=1.0, z=3.0)],
        )
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        assert done.wait(timeout=10.0), "no response within 10 s"
        response = future.result()
        assert response.success
        assert list(response.costs) == pytest.approx([5.0, 2.0])
        assert list(response.reachable) == [True, True]
    finally:
        executor.shutdown()
        rclpy.shutdown(context=context)
