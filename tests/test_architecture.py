"""The algorithm core stays free of ROS: only *_node.py modules, ROS edge modules named ros_*.py (clients that give a
ROS service the interface of an in-process class, or the commander facade) import rclpy or message packages."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CORE_PACKAGES = (
    "ros_ws/src/rlgp_core/rlgp_core",
    "rlgp_reachability_srv/rlgp_reachability_srv",
    "rlgp_planner/rlgp_planner",
)


def ros_imports(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
    roots = {name.split(".")[0] for name in names}
    return sorted(r for r in roots if r in ("rclpy", "rlgp_interfaces") or r.endswith("_msgs") or r.endswith("_srvs"))


def is_ros_edge(path: Path) -> bool:
    return path.name.endswith("_node.py") or path.name.startswith("ros_")


def core_modules() -> list[Path]:
    return [p for package in CORE_PACKAGES for p in sorted((REPO / package).glob("*.py")) if not is_ros_edge(p)]


def test_algorithm_modules_import_no_ros():
    offenders = {str(p.relative_to(REPO)): ros_imports(p) for p in core_modules() if ros_imports(p)}
    assert not offenders, f"algorithm modules importing ROS (move that code into a *_node.py or ros_*.py): {offenders}"


def test_the_check_sees_ros_imports(tmp_path):
    # the rule must be able to fail: a module with a message import is caught
    sample = tmp_path / "graph_helper.py"
    sample.write_text("import numpy\nfrom geometry_msgs.msg import Point\nimport rclpy.node\n")
    assert ros_imports(sample) == ["geometry_msgs", "rclpy"]
    assert len(core_modules()) >= 8


def test_only_node_ros_prefixed_and_facade_modules_are_ros_edges():
    # the allow-list is by exact name pattern: "ros" or "node" elsewhere in a name keeps a module in the core
    edges = [Path(name) for name in ("planner_node.py", "ros_reachability_client.py", "ros_commander.py")]
    core = [
        Path(name)
        for name in ("heuristics.py", "macros_helper.py", "node_utils.py", "lgp_ros.py", "robot_commander.py")
    ]
    assert all(is_ros_edge(p) for p in edges)
    assert not any(is_ros_edge(p) for p in core)
