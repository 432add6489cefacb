"""Reachability-graph benchmark (issue: build <= 2 s for 200 nodes, uncached query <= 50 ms, library hit <= 2 ms).

Prints medians over repeated runs on this machine, and baselines measured in the same run: IPOPT solving the same
position IK (Eq. 2 without the collision term) through CasADi, against the projected Levenberg-Marquardt solver the
graph uses; and uncached queries whose end points get one IK solution each, against the default base placements.
`--loss N` times how long a client waiting on the service node takes to notice that the node was killed or frozen
(N trials of each), against the 20 s in which DDS alone drops a killed participant. `--dds` also times the library
hit as a service round trip between two processes over DDS.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from rlgp_core.robot_model import load_robot
from rlgp_core.world import load_world
from rlgp_reachability_srv.reachability_graph import GraphGeometry, GraphParams, ReachabilityGraph
from rlgp_reachability_srv.robot_geometry import RobotGraphGeometry

from .paths import config_dir


def median_ms(samples: list[float]) -> str:
    return f"{statistics.median(samples) * 1000:8.2f} ms (median of {len(samples)})"


def bench_build(
    robot, world, builds: int, nodes: int, first_seed: int = 0, **params
) -> tuple[list[float], ReachabilityGraph]:
    times, graph = [], None
    for seed in range(first_seed, first_seed + builds):
        geometry = RobotGraphGeometry(robot, world)
        graph = ReachabilityGraph(geometry, GraphParams(n_nodes=nodes, seed=seed, **params))
        started = time.perf_counter()
        graph.build()
        times.append(time.perf_counter() - started)
    if graph is None:
        raise ValueError(f"bench_build: builds must be at least 1, got {builds}")
    return times, graph


def query_points(geometry: GraphGeometry, count: int, seed: int) -> list[tuple]:
    """Pairs of fresh points in the sampling regions that IK accepts (so timings are of answered queries)."""
    rng = np.random.default_rng(seed)
    pairs: list[tuple[np.ndarray, np.ndarray]] = []
    while len(pairs) < count:
        a, b = geometry.sample_point(rng), geometry.sample_point(rng)
        if geometry.solve_ik(a, rng) is not None and geometry.solve_ik(b, rng) is not None:
            pairs.append((a, b))
    return pairs


def bench_ik(robot, world, count: int) -> None:
    from rlgp_planner.casadi_kinematics import SymbolicKinematics, solve_position_ik_ipopt

    geometry = RobotGraphGeometry(robot, world)
    rng = np.random.default_rng(7)
    targets = [geometry.sample_point(rng) for _ in range(count)]
    kinematics = SymbolicKinematics(robot)
    ours, ours_ok, ipopt, ipopt_ok = [], 0, [], 0
    for x in targets:
        started = time.perf_counter()
        ours_ok += geometry.solve_ik(x, rng) is not None
        ours.append(time.perf_counter() - started)
        seed = geometry.ik.seeds(x, rng, None)
        q_init = seed[0] if seed else robot.home
        q, success, seconds = solve_position_ik_ipopt(robot, kinematics, x, q_init)
        ipopt.append(seconds)
        ipopt_ok += bool(success) and not geometry.checker.in_collision(q)
    print(f"node IK, projected LM with restarts + exact collision check: {median_ms(ours)}, valid {ours_ok}/{count}")
    print(f"node IK, IPOPT (CasADi, one start, collision checked after): {median_ms(ipopt)}, valid {ipopt_ok}/{count}")
    print(f"  ratio IPOPT / ours (median time): {statistics.median(ipopt) / statistics.median(ours):.1f}x")


def bench_dds(world_file: Path, robot_file: Path, calls: int) -> None:
    import rclpy
    from geometry_msgs.msg import Point

    from rlgp_interfaces.srv import HeuristicCost

    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rlgp_reachability_srv.service_node",
            "--ros-args",
            "-p",
            f"robot_config:={robot_file}",
            "-p",
            f"world_file:={world_file}",
        ],
        env=env,
    )
    rclpy.init()
    node = rclpy.create_node("bench_reachability_client")
    try:
        client = node.create_client(HeuristicCost, "/reachability_service/heuristic_cost")
        if not client.wait_for_service(timeout_sec=120.0):
            print("service did not come up within 120 s")
            return
        request = HeuristicCost.Request(start=Point(x=0.0, y=0.0, z=0.8), goal=Point(x=0.3, y=0.2, z=0.8))
        first = client.call_async(request)
        rclpy.spin_until_future_complete(node, first, timeout_sec=30.0)
        times = []
        for _ in range(calls):
            started = time.perf_counter()
            future = client.call_async(request)
            rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
            times.append(time.perf_counter() - started)
        answer = future.result()
        print(
            f"library hit over DDS (service round trip, 2 processes): {median_ms(times)}; "
            f"success={answer.success} from_library={answer.from_library} {answer.message}"
        )
    finally:
        node.destroy_node()
        rclpy.shutdown()
        server.terminate()
        server.wait(timeout=20)


def bench_queries(graph: ReachabilityGraph, pairs: list[tuple]) -> tuple[list[float], list[float], list]:
    """Uncached query times, library-hit times of the reversed pairs, and each pair's cost (None if it failed)."""
    uncached: list[float] = []
    hits: list[float] = []
    costs: list[float | None] = []
    for a, b in pairs:
        started = time.perf_counter()
        try:
            costs.append(graph.query(a, b).cost)
        except Exception as error:  # a failed query counts, and is reported, but has no time
            costs.append(None)
            print(f"  query failed: {error}")
            continue
        uncached.append(time.perf_counter() - started)
        started = time.perf_counter()
        graph.query(b, a)
        hits.append(time.perf_counter() - started)
    print(f"  {len(uncached)}/{len(pairs)} queries answered")
    return uncached, hits, costs


def _answers_within(client, seconds: float) -> bool:
    """True once the service answers graph_stats and its liveliness is seen (a new node is discovered a moment
    after an old one was lost)."""
    from rlgp_core.errors import ServiceUnavailable

    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            client.graph_stats()
            if client.liveliness():
                return True
        except ServiceUnavailable:
            pass
        time.sleep(0.2)
    return False


def bench_service_loss(world_file: Path, robot_file: Path, trials: int) -> None:
    import signal
    import threading

    import rclpy

    from rlgp_core.errors import ServiceUnavailable
    from rlgp_planner.ros_reachability_client import RosReachabilityClient
    from rlgp_ros_common.ros_node_runner import CallbackPool

    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    command = [
        sys.executable,
        "-m",
        "rlgp_reachability_srv.service_node",
        "--ros-args",
        "-r",
        "__ns:=/loss_bench",
        "-p",
        f"robot_config:={robot_file}",
        "-p",
        f"world_file:={world_file}",
    ]
    rclpy.init()
    node = rclpy.create_node("bench_service_loss")
    executor = CallbackPool(2)
    executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    client = RosReachabilityClient(node, prefix="/loss_bench/reachability_service", timeout=60.0)
    noticed: dict[str, list[float]] = {"SIGKILL": [], "SIGSTOP": []}
    try:
        for _ in range(trials):
            for how in noticed:
                server = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                try:
                    if not _answers_within(client, 120.0):
                        print("service did not come up within 120 s")
                        return
                    server.send_signal(getattr(signal, how))
                    started = time.perf_counter()
                    try:
                        client.load_world(str(world_file), rebuild=True)
                    except ServiceUnavailable:
                        noticed[how].append(time.perf_counter() - started)
                finally:
                    server.kill()
                    server.wait()
        for how, times in noticed.items():
            print(
                f"service loss ({how}) noticed by a waiting client: {median_ms(times)}, {len(times)}/{trials} "
                f"noticed (DDS alone: 20 s participant lease)"
            )
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default=str(config_dir() / "worlds" / "sorting.yaml"))
    parser.add_argument("--robot", default=str(config_dir() / "robots" / "hsrb.yaml"))
    parser.add_argument("--nodes", type=int, default=200)
    parser.add_argument("--builds", type=int, default=5)
    parser.add_argument("--queries", type=int, default=30)
    parser.add_argument("--dds", action="store_true", help="also time the service round trip over DDS")
    parser.add_argument(
        "--loss",
        type=int,
        default=0,
        metavar="N",
        help="also time N times how fast a client notices a killed or frozen service node",
    )
    args = parser.parse_args(argv)
    robot, world = load_robot(args.robot), load_world(args.world)
    print(f"machine: {os.cpu_count()} cores; world '{world.name}', robot '{robot.config.name}', N_node {args.nodes}")

    build_times, graph = bench_build(robot, world, args.builds, args.nodes)
    stats = graph.stats()
    print(
        f"build ({args.nodes} nodes, {stats.edges} lazy edges): "
        f"{statistics.median(build_times):.3f} s median of {args.builds}  (paper: 14.2 s; target <= 2 s); "
        f"attempts {stats.build.attempts}, rejections {dict(stats.build.rejections)}"
    )

    pairs = query_points(graph.geometry, args.queries, seed=123)
    _, single = bench_build(robot, world, 1, args.nodes, args.builds - 1, endpoint_placements=1)
    uncached, hits, costs = bench_queries(graph, pairs)
    print(
        f"uncached query, {graph.params.endpoint_placements} base placements per end point: {median_ms(uncached)}  "
        f"(target <= 50 ms)"
    )
    print(f"library hit in-process (reversed pair): {median_ms(hits)}  (target <= 2 ms)")
    print(f"after the queries: {graph.stats()}")
    single_uncached, _, single_costs = bench_queries(single, pairs)
    print(
        f"uncached query, 1 placement per end point (baseline): {median_ms(single_uncached)}; ratio "
        f"{statistics.median(uncached) / statistics.median(single_uncached):.2f}x"
    )
    both = [(c, s) for c, s in zip(costs, single_costs) if c is not None and s is not None]
    print(
        f"  median query cost with placements / with one: {statistics.median(c / s for c, s in both):.3f} "
        f"over {len(both)} pairs answered by both"
    )
    bench_ik(robot, world, 50)
    if args.dds:
        bench_dds(Path(args.world), Path(args.robot), 50)
    if args.loss:
        bench_service_loss(Path(args.world), Path(args.robot), args.loss)
    return 0


if __name__ == "__main__":
    sys.exit(main())
