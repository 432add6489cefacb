"""The reachability graph alone, without ROS: the HSR in the sorting world with its graph.

Loads the robot and the world, prints a summary, builds (or loads from the cache) the reachability graph, asks it
for the heuristic cost and joint-space path from the robot's hand to every object and from every object to the tray
of its colour, and saves a top-down picture of the scene with the graph and the paths (as the paper's Fig. 6).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from rlgp_core.errors import RlgpError
from rlgp_reachability_srv.reachability_graph import GraphParams
from rlgp_reachability_srv.reachability_service import ReachabilityService, ServiceSettings

from .paths import config_dir, default_output_dir


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default=str(config_dir() / "worlds" / "sorting.yaml"))
    parser.add_argument("--robot", default=str(config_dir() / "robots" / "hsrb.yaml"))
    parser.add_argument("--nodes", type=int, default=200, help="N_node of the reachability graph")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(default_output_dir()), help="folder for the picture and the graph cache")
    return parser.parse_args(argv)


def grasp_point(world, name: str) -> np.ndarray:
    """Where the hand goes for an object or a tray: its centre, a little above the top for trays."""
    body = world.bodies[name]
    centre = body.X_WB[:3, 3].copy()
    if body.kind == "tray":
        centre[2] = world.surface_height(name) + 0.15
    return centre


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    settings = ServiceSettings(
        Path(args.robot), None, out / "graph_cache", GraphParams(n_nodes=args.nodes, seed=args.seed)
    )
    try:
        service = ReachabilityService(settings, log=lambda text: print(f"  {text}"))
        robot = service.robot
        print(f"robot '{robot.config.name}': {robot.nq} planning joints {list(robot.joint_names)}")
        report = service.load_world(args.world)
    except RlgpError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    world = service.world
    if world is None:  # load_world returned, so the service holds the world
        raise RuntimeError(f"{args.world}: loaded, but the service holds no world")
    print(f"world '{world.name}' from {args.world}:")
    for body in world.bodies.values():
        x, y, z = body.X_WB[:3, 3]
        print(f"  {body.kind:8s} {body.name:14s} at ({x:+.2f}, {y:+.2f}, {z:+.2f}) colour {body.colour}")
    print(f"  goal: {world.goal}")
    stats = service.stats().graph
    print(
        f"reachability graph: {stats.nodes} nodes, {stats.edges} edges "
        f"({'cache' if report.from_cache else 'built'} in {report.build_time:.2f} s)"
    )

    start = np.array([world.robot_start[0], world.robot_start[1], world.robot_start[2]])
    q_start = robot.home.copy()
    q_start[:3] = start
    hand = robot.ee_position(q_start)
    pairs = [("hand", hand, fact[1], grasp_point(world, fact[1])) for fact in world.goal if fact[0] == "on"]
    pairs += [
        (fact[1], grasp_point(world, fact[1]), fact[2], grasp_point(world, fact[2]))
        for fact in world.goal
        if fact[0] == "on"
    ]
    paths = []
    print("heuristic costs (reachability graph) and straight-line distances:")
    for name_a, x_a, name_b, x_b in pairs:
        started = time.perf_counter()
        try:
            result = service.path(x_a, x_b)
        except RlgpError as error:
            print(f"  {name_a:>10s} -> {name_b:<10s} unreachable: {error}")
            continue
        elapsed = (time.perf_counter() - started) * 1000
        base = result.configurations[:, :2]
        base_length = float(np.sum(np.linalg.norm(np.diff(base, axis=0), axis=1)))
        print(
            f"  {name_a:>10s} -> {name_b:<10s} h = {result.cost:6.2f}   "
            f"|x_a - x_b| = {np.linalg.norm(x_a - x_b):4.2f} m"
            f"   base travel {base_length:4.2f} m   {len(result.configurations)} waypoints   {elapsed:6.1f} ms"
        )
        paths.append(result)
    service.save()

    picture = out / f"{world.name}_top_down.png"
    draw_scene_with_graph(world, service.graph, paths, picture)
    print(f"saved {picture}")
    return 0


def draw_scene_with_graph(world, graph, paths, picture: Path) -> None:
    from .plotting import save_top_down

    state = graph.export_state()

    def overlay(ax) -> None:
        points = state.points
        for i, j in state.edge_pairs:
            ax.plot(points[[i, j], 0], points[[i, j], 1], color="0.6", linewidth=0.3, alpha=0.5, zorder=3)
        alive = state.alive
        ax.scatter(points[alive, 0], points[alive, 1], s=5, color="tab:blue", zorder=4, label="graph nodes (EE)")
        for k, result in enumerate(paths):
            ax.plot(
                result.configurations[:, 0],
                result.configurations[:, 1],
                color="gold",
                linewidth=2.0,
                zorder=5,
                label="base path" if k == 0 else None,
            )
            ax.plot(
                result.points[:, 0],
                result.points[:, 1],
                color="red",
                linewidth=1.2,
                zorder=6,
                label="hand path" if k == 0 else None,
            )
        ax.legend(loc="upper right", fontsize=7)

    save_top_down(world, picture, title=f"{world.name}: reachability graph and guided paths", extra=overlay)


if __name__ == "__main__":
    sys.exit(main())
