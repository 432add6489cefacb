"""The algorithm core stays free of ROS: only *_node.py modules import rclpy or message packages."""
from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CORE_PACKAGES = ("rlgp_reachability_srv/rlgp_reachability_srv", "rlgp_planner/rlgp_planner")


def ros_imports(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
    roots = {name.split(".")[0] for name in names}
    return sorted(r for r in roots if r in ("rclpy", "rlgp_interfaces") or r.endswith("_msgs") or r.endswith("_srvs"))


def core_modules() -> list[Path]:
    return [p for package in CORE_PACKAGES for p in sorted((REPO / package).glob("*.py"))
            if not p.name.endswith("_node.py")]


def test_algorithm_modules_import_no_ros():
    offenders = {str(p.relative_to(REPO)): ros_imports(p) for p in core_modules() if ros_imports(p)}
    assert not offenders, f"algorithm modules importing ROS (move that code into a *_node.py): {offenders}"


def test_the_check_sees_ros_imports(tmp_path):
    # the rule must be able to fail: a module with a message import is caught
    sample = tmp_path / "graph_helper.py"
    sample.write_text("import numpy\nfrom geometry_msgs.msg import Point\nimport rclpy.node\n")
    assert ros_imports(sample) == ["geometry_msgs", "rclpy"]
    assert len(core_modules()) >= 8
