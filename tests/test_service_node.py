"""The reachability service node in its own process, over DDS, with two client processes at once."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from robot_helpers import SOURCE_PATH, node_env

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[1]
ROBOT = REPO / "ros_ws/src/rlgp_description/config/robots/hsrb.yaml"
WORLD = REPO / "ros_ws/src/rlgp_description/config/worlds/pick_and_place.yaml"

CLIENT = textwrap.dedent(r"""
    import json, math, sys
    import rclpy
    from geometry_msgs.msg import Point
    from rlgp_interfaces.srv import GraphStats, HeuristicCost, HeuristicCostBatch, GetWaypoints

    pairs = json.loads(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node("test_client_" + sys.argv[2])

    def call(kind, name, request):
        client = node.create_client(kind, "/reachability_service/" + name)
        assert client.wait_for_service(timeout_sec=60.0), name + " did not come up"
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=60.0)
        assert future.done(), name + " timed out"
        return future.result()

    point = lambda p: Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
    out = {"single": [], "batch": None, "waypoints": None}
    for a, b in pairs:
        r = call(HeuristicCost, "heuristic_cost", HeuristicCost.Request(start=point(a), goal=point(b)))
        out["single"].append([r.success, r.cost if math.isfinite(r.cost) else None, r.message])
    r = call(HeuristicCostBatch, "heuristic_cost_batch",
             HeuristicCostBatch.Request(starts=[point(a) for a, _ in pairs], goals=[point(b) for _, b in pairs]))
    out["batch"] = [r.success, [c if math.isfinite(c) else None for c in r.costs], list(r.reachable), list(r.messages)]
    a, b = pairs[0]
    r = call(GetWaypoints, "get_waypoints", GetWaypoints.Request(start=point(a), goal=point(b)))
    out["waypoints"] = [r.success, list(r.waypoints.joint_names), [list(p.positions) for p in r.waypoints.points]]
    r = call(GraphStats, "graph_stats", GraphStats.Request())
    out["stats"] = [r.success, r.num_nodes, r.num_edges, r.library_size, r.world]
    print("RESULT " + json.dumps(out))
    node.destroy_node()
    rclpy.shutdown()
""")


@pytest.fixture(scope="module")
def service_process(tmp_path_factory):
    pytest.importorskip(
        "rlgp_interfaces", reason="run rlgp_bringup_scripts/scripts/setup_env.sh to build the interfaces"
    )
    cache = tmp_path_factory.mktemp("cache")
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rlgp_reachability_srv.service_node",
            "--ros-args",
            "-p",
            f"robot_config:={ROBOT}",
            "-p",
            f"world_file:={WORLD}",
            "-p",
            f"cache_dir:={cache}",
            "-p",
            "n_nodes:=80",
        ],
        env=node_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    yield process
    process.send_signal(signal.SIGINT)  # Ctrl-C: the node saves its graph and exits cleanly
    try:
        output, _ = process.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        process.kill()
        output, _ = process.communicate()
    assert process.returncode == 0, f"service exited with {process.returncode}:\n{output}"
    assert "Traceback" not in output, output


def _run_clients(pairs: list, count: int) -> list[dict]:
    clients = [
        subprocess.Popen(
            [sys.executable, "-c", CLIENT, json.dumps(pairs), str(k)],
            env=node_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for k in range(count)
    ]
    results = []
    for client in clients:
        out, err = client.communicate(timeout=240)
        assert client.returncode == 0, err
        line = next(text for text in out.splitlines() if text.startswith("RESULT "))
        results.append(json.loads(line[len("RESULT ") :]))
    return results


def _reachable_pairs() -> list:
    sys.path[:0] = SOURCE_PATH.split(os.pathsep)
    from rlgp_core.world import load_world

    world = load_world(WORLD)
    objects = [body.X_WB[:3, 3].tolist() for body in world.objects()]
    tray = world.trays()[0]
    above_tray = tray.X_WB[:3, 3].tolist()
    above_tray[2] = world.surface_height(tray.name) + 0.1
    return [[objects[0], above_tray], [objects[1], objects[0]], [objects[0], objects[1]]]


def _point_inside_furniture() -> list:
    """A point straight below the first object, inside the furniture it stands on (by the world's own test)."""
    from rlgp_core.world import load_world

    world = load_world(WORLD)
    x, y, z = world.objects()[0].X_WB[:3, 3]
    for depth in (0.06, 0.08, 0.1, 0.12, 0.15):
        if world.point_in_obstacle([x, y, z - depth], include_objects=False):
            return [float(x), float(y), float(z - depth)]
    raise AssertionError("no furniture found below the first object")


def test_two_client_processes_get_the_same_answers_from_single_and_batch_calls(service_process):
    pairs = _reachable_pairs()
    first, second = _run_clients(pairs, 2)
    for result in (first, second):
        assert all(ok for ok, _, _ in result["single"]), result["single"]
        batch_ok, batch_costs, reachable, _ = result["batch"]
        assert batch_ok and all(reachable)
        assert batch_costs == pytest.approx([cost for _, cost, _ in result["single"]], rel=1e-12)
    # the library answers a pair identically to every client; reversed pairs cost the same
    assert [c for _, c, _ in first["single"]] == pytest.approx([c for _, c, _ in second["single"]], rel=1e-12)
    assert first["single"][1][1] == pytest.approx(first["single"][2][1], rel=1e-12)
    ok, names, points = first["waypoints"]
    assert ok and names[:3] == ["odom_x", "odom_y", "odom_t"] and len(names) == 8
    assert len(points) >= 2 and all(len(p) == 8 and all(math.isfinite(v) for v in p) for p in points)
    ok, nodes, edges, library_size, world = first["stats"]
    assert ok and nodes >= 80 and edges > nodes and library_size >= 2 and world == "pick_and_place"


def test_bad_requests_get_messages_and_the_node_keeps_serving(service_process):
    good = _reachable_pairs()[0]
    bad = [
        [[math.nan, 0.0, 0.8], good[1]],  # NaN
        [[50.0, 0.0, 0.8], good[1]],  # outside the workspace
        [_point_inside_furniture(), good[1]],
    ]  # inside the table under the object
    (result,) = _run_clients(bad + [good], 1)
    messages = [message for _, _, message in result["single"]]
    assert [ok for ok, _, _ in result["single"]] == [False, False, False, True]
    assert "finite" in messages[0].lower() or "nan" in messages[0].lower()
    assert "workspace" in messages[1]
    assert "inside" in messages[2] and "obstacle" in messages[2]
    batch_ok, costs, reachable, batch_messages = result["batch"]
    assert not batch_ok and reachable == [False, False, False, True]
    assert costs[:3] == [None, None, None] and costs[3] is not None
    assert all(batch_messages[:3]) and batch_messages[3] == ""
    assert service_process.poll() is None, "the service died on bad input"
