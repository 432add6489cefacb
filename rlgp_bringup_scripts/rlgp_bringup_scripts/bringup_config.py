"""Deployment parameter files of the R-LGP nodes (config/bringup/*.yaml): load, validate, resolve.

A bringup file is a ROS 2 parameters file (`node: {ros__parameters: {...}}`, what `--params-file` reads) with one
section per node: reachability_service, planner, executor and, in the simulator's file, sim_robot. Validation catches
what ROS itself lets through or only reports once the robot is running: a missing or misspelt key (rclpy ignores
overrides nobody declares), an integer where a node declares a double (rclpy then refuses to start the node), a limit
above the HSR's hardware maximum, an invalid topic name, a robot or world file that does not exist, and nodes that
disagree on the robot, the world, the joints or the controller topics. Each key's type and range come from the
node's own declaration (the PARAMETERS table in its module), so the check and ROS refuse the same values.

Paths in the files: robot_config, world_file and domain_file are relative to the package's config folder (robots/...,
worlds/..., tasks/...); directories (cache_dir, snapshot_dir) are absolute or start with `~/`. The planner's section
also holds the joint velocity and acceleration limits. The nodes take paths as given and know nothing of the limits,
so a file is resolved before a node reads it: paths made absolute, and the limits folded into a copy of the robot
config that every node's robot_config then names (the planner times its trajectories with the robot config's
limits, the simulator rate-limits its joints with them):

    python3 -m rlgp_bringup_scripts.bringup_config check real_hsr
    params=$(python3 -m rlgp_bringup_scripts.bringup_config resolve real_hsr [--namespace /rlgp] [--output FILE])
    ros2 run rlgp_planner executor_node --ros-args --params-file "$params"
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import math
import re
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import yaml

from rlgp_core.errors import ConfigError
from rlgp_core.input_files import read_yaml
from rlgp_core.robot_model import RobotConfig
from rlgp_planner.executor_node import PARAMETERS as EXECUTOR_PARAMETERS
from rlgp_planner.lgp import PlannerParams
from rlgp_planner.planner_node import PARAMETERS as PLANNER_PARAMETERS
from rlgp_reachability_srv.reachability_graph import GraphParams
from rlgp_reachability_srv.service_node import PARAMETERS as SERVICE_PARAMETERS
from rlgp_ros_common.ros_node_runner import NodeParameter

from .paths import config_dir
from .sim_robot_node import PARAMETERS as SIM_PARAMETERS

PARAMETERS = "ros__parameters"
REQUIRED_NODES = ("reachability_service", "planner", "executor")
OPTIONAL_NODES = ("sim_robot",)
RENAMED_NODES = {"sim_hsr": "sim_robot"}  # old section name -> new, for the hint on an unknown node
FILE_KEYS = ("robot_config", "world_file", "domain_file")  # relative to the config folder
DIRECTORY_KEYS = ("cache_dir", "snapshot_dir")  # absolute or ~/...

# Hardware maxima of the HSR's joint velocities (HSR_FACTS.md, "max vel" column; the URDF's <limit velocity>).
# No acceleration maxima are published, so accelerations are only checked to be positive.
HSR_MAX_VELOCITY = {
    "odom_x": 0.2,
    "odom_y": 0.2,
    "odom_t": 1.0,
    "arm_lift_joint": 0.2,
    "arm_flex_joint": 1.2,
    "arm_roll_joint": 2.0,
    "wrist_flex_joint": 1.5,
    "wrist_roll_joint": 1.5,
}

_NAME_TOKEN = r"[A-Za-z_][A-Za-z0-9_]*"
_TOPIC_NAME = re.compile(rf"(/|~/)?{_NAME_TOKEN}(/{_NAME_TOKEN})*")
_FRAME_ID = re.compile(rf"{_NAME_TOKEN}(/{_NAME_TOKEN})*")


def is_valid_topic_name(name: Any) -> bool:
    """A ROS 2 topic or service name: absolute, relative or private (~/), tokens of letters, digits and underscores
    not starting with a digit, single slashes, no trailing slash. rcl accepts a little more before expanding a name
    (`{node}` substitutions, `~name`, `a//b`); these files have no use for that."""
    return isinstance(name, str) and _TOPIC_NAME.fullmatch(name) is not None


# ----- checks of single values: each returns what is wrong with the value, or None -------------------------------
Rule = Callable[[Any, Path], "str | None"]


def _no_rule(value: Any, config_root: Path) -> str | None:
    return None


def _topic(value: Any, _: Path) -> str | None:
    if is_valid_topic_name(value):
        return None
    return (
        "must be a valid ROS topic name (e.g. /arm_trajectory_controller/joint_trajectory: letters, digits, "
        "underscores, single slashes, no token starting with a digit, no trailing slash)"
    )


def _frame(value: Any, _: Path) -> str | None:
    if _FRAME_ID.fullmatch(value):
        return None
    return "must be a tf2 frame id (e.g. odom: letters, digits, underscores, no leading slash)"


def _existing_file(value: Any, config_root: Path) -> str | None:
    if not value:
        return f"must name a file (relative to {config_root})"
    path = config_root / value
    return None if path.is_file() else f"names {path}, which does not exist"


def _directory(value: Any, _: Path) -> str | None:
    if value == "" or value.startswith("~/") or Path(value).is_absolute():
        return None
    return (
        "must be an absolute path, start with ~/, or be empty (a relative path would depend on the node's "
        "working directory)"
    )


def _xyz(value: Any, _: Path) -> str | None:
    return None if len(value) == 3 else "must be 3 numbers [x, y, z]"


@dataclass(frozen=True)
class Key:
    """One parameter: the ROS type its node declares, what else makes a value valid, and the node's declaration
    (whose range ROS enforces, so the check says so before the node starts)."""

    kind: str  # string, double, integer, bool, string_array, double_array
    rule: Rule = _no_rule
    required: bool = True
    declared: NodeParameter | None = None


@dataclass(frozen=True)
class Check:
    """What a bringup file adds to a declared parameter: a rule beyond its type and range, and whether a file must
    give it."""

    rule: Rule = _no_rule
    required: bool = True


def _type_problem(kind: str, value: Any) -> str | None:
    def is_double(item: Any) -> bool:
        return isinstance(item, float) and math.isfinite(item)

    def is_integer(item: Any) -> bool:
        return isinstance(item, int) and not isinstance(item, bool)

    if kind == "double" and not is_double(value):
        return (
            "must be a finite floating-point number (write 1.0, not 1: ROS refuses an integer for a double parameter)"
        )
    if kind == "integer" and not is_integer(value):
        return "must be an integer"
    if kind == "bool" and not isinstance(value, bool):
        return "must be true or false"
    if kind == "string" and not isinstance(value, str):
        return "must be a string"
    if kind == "string_array" and not (isinstance(value, list) and value and all(isinstance(v, str) for v in value)):
        return "must be a non-empty list of strings"
    if kind == "double_array" and not (isinstance(value, list) and value and all(is_double(v) for v in value)):
        return "must be a non-empty list of floating-point numbers (1.0, not 1)"
    return None


def _ros_kind(default: Any) -> str:
    """The ROS type a node declaring a parameter with this default gives it."""
    if isinstance(default, list):
        return "string_array" if all(isinstance(item, str) for item in default) else "double_array"
    return {bool: "bool", int: "integer", float: "double", str: "string"}[type(default)]


def _range_problem(declared: NodeParameter | None, value: Any) -> str | None:
    if declared is None or isinstance(value, bool) or not isinstance(value, (int, float)) or declared.accepts(value):
        return None
    low = "" if declared.low is None else f"at least {declared.low:g}"
    high = "" if declared.high is None else f"at most {declared.high:g}"
    return f"must be {' and '.join(part for part in (low, high) if part)} (the node declares it so; ROS refuses it)"


def _node_keys(declared: dict[str, NodeParameter], checks: dict[str, Check], extra: dict[str, Key]) -> dict[str, Key]:
    """The keys of a node's section: every parameter it declares, typed by its default, with the bringup file's
    checks (a declared parameter without one is optional); `extra`: what it declares otherwise (no default)."""
    unknown = sorted(set(checks) - set(declared))
    if unknown:
        raise AssertionError(f"bringup checks for parameters no node declares: {unknown}")
    keys = {}
    for name, parameter in declared.items():
        check = checks.get(name, Check(required=False))
        keys[name] = Key(_ros_kind(parameter.default), check.rule, check.required, parameter)
    return {**keys, **extra}


_COMMON = {"use_sim_time": Key("bool", required=False)}
_CONTROLLER_TOPICS = {f"{name}_topic": Check(_topic) for name in ("base", "arm", "gripper", "joint_states", "odom")}

NODE_KEYS: dict[str, dict[str, Key]] = {
    "reachability_service": _node_keys(
        SERVICE_PARAMETERS,
        {
            "robot_config": Check(_existing_file),
            "world_file": Check(_existing_file),
            "cache_dir": Check(_directory),
            "frame_id": Check(_frame),
            **{name: Check() for name in ("n_nodes", "k", "w_x", "w_q", "w_c", "interpolation_steps", "seed")},
        },
        {"world_dirs": Key("string_array", required=False), **_COMMON},
    ),
    "planner": _node_keys(
        PLANNER_PARAMETERS,
        {
            "robot_config": Check(_existing_file),
            "domain_file": Check(_existing_file, required=False),
            "reachability_service": Check(_topic),
            "heuristic": Check(),
            "time_budget": Check(),
            "frame_id": Check(_frame),
        },
        # velocity_limits.<joint> / acceleration_limits.<joint>: checked against the robot in _check_limits
        _COMMON,
    ),
    "executor": _node_keys(
        EXECUTOR_PARAMETERS,
        {
            **_CONTROLLER_TOPICS,
            **{
                name: Check()
                for name in (
                    "base_joints",
                    "arm_joints",
                    "gripper_joint",
                    "max_base_error",
                    "max_yaw_error",
                    "max_arm_error",
                    "joint_state_timeout",
                    "start_delay",
                    "timeout_margin",
                    "feedback_rate",
                    "check_gripper",
                )
            },
        },
        _COMMON,
    ),
    "sim_robot": _node_keys(
        SIM_PARAMETERS,
        {
            "robot_config": Check(_existing_file),
            "world_file": Check(_existing_file),
            "physics_rate": Check(),
            "publish_rate": Check(),
            "real_time_factor": Check(),
            **_CONTROLLER_TOPICS,
            "wheel_odom_topic": Check(_topic),
            "sim_state_topic": Check(_topic, required=False),
            "odom_frame": Check(_frame),
            "base_frame": Check(_frame),
            "snapshot_dir": Check(_directory),
        },
        {
            "camera_eye": Key("double_array", _xyz, required=False),
            "camera_target": Key("double_array", _xyz, required=False),
            **_COMMON,
        },
    ),
}
LIMIT_GROUPS = ("velocity_limits", "acceleration_limits")  # nested maps joint -> limit in the planner's section


def flatten(parameters: dict, prefix: str = "") -> dict[str, Any]:
    """Nested maps as ROS reads them from a parameters file: {a: {b: 1}} is the parameter a.b."""
    flat = {}
    for name, value in parameters.items():
        if isinstance(value, dict):
            flat.update(flatten(value, f"{prefix}{name}."))
        else:
            flat[f"{prefix}{name}"] = value
    return flat


@dataclass(frozen=True)
class BringupConfig:
    """A validated bringup file: the parameters of each node as written (nested) and flattened (ROS names)."""

    source: Path
    config_root: Path
    sections: dict[str, dict[str, Any]]  # node -> ros__parameters as written

    def parameters(self, node: str) -> dict[str, Any]:
        return flatten(self.sections[node])

    def flat(self) -> dict[str, Any]:
        """Every parameter as 'node.name' -> value, for comparing two files."""
        return {f"{node}.{name}": value for node in self.sections for name, value in self.parameters(node).items()}

    @property
    def robot_path(self) -> Path:
        return self.config_root / self.sections["planner"]["robot_config"]

    def robot(self) -> RobotConfig:
        return RobotConfig.from_yaml(self.robot_path)

    def robot_with_limits(self) -> dict[str, Any]:
        """The robot config's content with the planner section's limits and its own paths made absolute."""
        data = read_yaml(self.robot_path, "robot config")
        data["urdf"] = _absolute_from(self.robot_path, data["urdf"])
        if "package_dirs" in data:
            data["package_dirs"] = [_absolute_from(self.robot_path, entry) for entry in data["package_dirs"]]
        planner = self.parameters("planner")
        for group in LIMIT_GROUPS:
            data[group] = {key.split(".", 1)[1]: value for key, value in planner.items() if key.startswith(group + ".")}
        return data

    def resolved(self, robot_config: Path, namespace: str = "") -> dict[str, Any]:
        """The file's content as the nodes read it: every robot_config is `robot_config` (robot_with_limits written
        out), other files absolute, ~ expanded, the limits left out, sections under /namespace/node if given."""
        if namespace and not (namespace.startswith("/") and is_valid_topic_name(namespace)):
            raise ConfigError(f"namespace {namespace!r} must be an absolute ROS name such as /rlgp")
        document = {}
        for node, section in self.sections.items():
            section = {key: value for key, value in section.items() if key not in LIMIT_GROUPS}
            for key in FILE_KEYS:
                if key in section:
                    path = robot_config if key == "robot_config" else (self.config_root / section[key]).resolve()
                    section[key] = str(path)
            for key in DIRECTORY_KEYS:
                if section.get(key):
                    section[key] = str(Path(section[key]).expanduser())
            document[f"{namespace}/{node}" if namespace else node] = {PARAMETERS: section}
        return document


def _absolute_from(config_path: Path, text: str) -> str:
    """A path of a robot config as the config's own loader reads it, but valid from anywhere."""
    if "{" in text or Path(text).is_absolute():  # {example_robot_data} placeholders expand at load time
        return text
    return str((config_path.parent / text).resolve())


def diff(first: BringupConfig, second: BringupConfig) -> dict[str, tuple[Any, Any]]:
    """'node.name' -> (value in first, value in second) for every parameter that differs or is in one file only."""
    a, b = first.flat(), second.flat()
    missing = object()
    return {
        key: (a.get(key), b.get(key)) for key in sorted(set(a) | set(b)) if a.get(key, missing) != b.get(key, missing)
    }


# ----- validation ----------------------------------------------------------------------------------------------
class _Problems:
    """Collects what is wrong, so one run reports every mistake in a file."""

    def __init__(self, source: Path):
        self.source = source
        self.items: list[str] = []

    def add(self, node: str, key: str | None, text: str) -> None:
        where = f"node '{node}'" + (f", key '{key}'" if key else "")
        self.items.append(f"{self.source}: {where}: {text}")

    def raise_if_any(self) -> None:
        if self.items:
            count = len(self.items)
            raise ConfigError(
                "\n".join(self.items)
                if count == 1
                else f"{count} problems in bringup file {self.source}:\n  " + "\n  ".join(self.items)
            )


def _check_section(node: str, parameters: dict[str, Any], config_root: Path, problems: _Problems) -> None:
    keys = NODE_KEYS[node]
    for key in sorted(keys):
        if keys[key].required and key not in parameters:
            problems.add(node, key, f"missing ({keys[key].kind})")
    for key, value in sorted(parameters.items()):
        spec = keys.get(key)
        if spec is None:
            if not (node == "planner" and key.split(".")[0] in LIMIT_GROUPS):
                guess = difflib.get_close_matches(key, keys, n=1)
                hint = f"did you mean '{guess[0]}'? " if guess else ""
                problems.add(
                    node, key, f"unknown key, which the node would silently ignore; {hint}valid keys: {sorted(keys)}"
                )
            continue
        problem = (
            _type_problem(spec.kind, value) or _range_problem(spec.declared, value) or spec.rule(value, config_root)
        )
        if problem:
            problems.add(node, key, f"{problem}; got {value!r}")


def _check_with_parameter_class(node: str, build: Callable[[], Any], problems: _Problems) -> None:
    """Ranges the core's own parameter classes enforce (their messages name the parameter)."""
    try:
        build()
    except ConfigError as error:
        problems.add(node, None, str(error))


def _check_limits(parameters: dict[str, Any], robot: RobotConfig, problems: _Problems) -> None:
    joints = (*robot.base_joints, *robot.arm_joints)
    for group in LIMIT_GROUPS:
        given = {key.split(".", 1)[1]: value for key, value in parameters.items() if key.startswith(group + ".")}
        for joint in joints:
            key = f"{group}.{joint}"
            if joint not in given:
                problems.add("planner", key, f"missing: {group} needs every planning joint {list(joints)}")
                continue
            value = given[joint]
            if _type_problem("double", value):
                problems.add("planner", key, f"{_type_problem('double', value)}; got {value!r}")
            elif value <= 0:
                problems.add("planner", key, f"must be positive; got {value!r}")
            elif group == "velocity_limits" and joint not in HSR_MAX_VELOCITY:
                problems.add(
                    "planner", key, f"no hardware maximum is known for '{joint}' (known: {sorted(HSR_MAX_VELOCITY)})"
                )
            elif group == "velocity_limits" and value > HSR_MAX_VELOCITY[joint]:
                problems.add("planner", key, f"{value} is above the HSR's hardware maximum {HSR_MAX_VELOCITY[joint]}")
        for joint in sorted(set(given) - set(joints)):
            problems.add(
                "planner", f"{group}.{joint}", f"not a planning joint of robot '{robot.name}'; joints: {list(joints)}"
            )


def _check_agreement(config: BringupConfig, problems: _Problems) -> None:
    """The nodes must talk about the same robot, world, joints and topics."""
    for key in ("robot_config", "world_file"):
        values = {node: config.sections[node][key] for node in config.sections if key in config.sections[node]}
        if len(set(values.values())) > 1:
            problems.add("planner", key, f"nodes name different files: {values}")
    try:
        robot = config.robot()
    except ConfigError as error:
        problems.add("planner", "robot_config", str(error))
        return
    _check_limits(config.parameters("planner"), robot, problems)
    executor = config.parameters("executor")
    expected = {
        "base_joints": list(robot.base_joints),
        "arm_joints": list(robot.arm_joints),
        "gripper_joint": robot.gripper_joint,
    }
    for key, value in expected.items():
        if executor[key] != value:
            problems.add(
                "executor",
                key,
                f"must be {value!r}, the joints of robot '{robot.name}' ({robot.source}); got {executor[key]!r}",
            )
    if "sim_robot" in config.sections:
        sim = config.parameters("sim_robot")
        for key in ("base_topic", "arm_topic", "gripper_topic", "joint_states_topic"):
            if sim[key] != executor[key]:
                problems.add("executor", key, f"{executor[key]!r} is not the simulator's {sim[key]!r}")
        if executor["odom_topic"] not in (sim["odom_topic"], sim["wheel_odom_topic"]):
            problems.add(
                "executor",
                "odom_topic",
                f"{executor['odom_topic']!r} is neither of the simulator's odometry "
                f"topics {sim['odom_topic']!r}, {sim['wheel_odom_topic']!r}",
            )


def _read_sections(path: Path) -> dict[str, dict[str, Any]]:
    document = read_yaml(path, "bringup file")
    valid_nodes = [*REQUIRED_NODES, *OPTIONAL_NODES]
    if not isinstance(document, dict):
        raise ConfigError(f"bringup file {path}: expected node sections {valid_nodes} at the top level")
    problems = _Problems(path)
    sections = {}
    for node, section in document.items():
        if node not in valid_nodes:
            renamed = RENAMED_NODES.get(node)
            hint = f"the node was renamed: rename the section to '{renamed}'; " if renamed else ""
            problems.add(str(node), None, f"unknown node; {hint}valid nodes: {valid_nodes}")
        elif not (isinstance(section, dict) and set(section) == {PARAMETERS} and isinstance(section[PARAMETERS], dict)):
            problems.add(node, None, f"must hold exactly one mapping '{PARAMETERS}' (the ROS 2 parameters-file format)")
        else:
            sections[node] = section[PARAMETERS]
    for node in REQUIRED_NODES:
        if node not in document:
            problems.add(node, None, "missing node section")
    problems.raise_if_any()
    return sections


def load_bringup(path: str | Path, config_root: str | Path | None = None) -> BringupConfig:
    """Reads and validates a bringup file; ConfigError lists every problem with file, node and key."""
    path = Path(path)
    root = Path(config_root) if config_root is not None else config_dir()
    sections = _read_sections(path)
    problems = _Problems(path)
    for node, section in sections.items():
        _check_section(node, flatten(section), root, problems)
    problems.raise_if_any()
    service, planner = flatten(sections["reachability_service"]), flatten(sections["planner"])
    graph_fields = {field.name for field in dataclasses.fields(GraphParams)}
    planner_fields = {field.name for field in dataclasses.fields(PlannerParams)}
    _check_with_parameter_class(
        "reachability_service",
        lambda: GraphParams(**{key: value for key, value in service.items() if key in graph_fields}),
        problems,
    )
    _check_with_parameter_class(
        "planner",
        lambda: PlannerParams(**{key: value for key, value in planner.items() if key in planner_fields}),
        problems,
    )
    problems.raise_if_any()
    config = BringupConfig(path, root, sections)
    _check_agreement(config, problems)
    problems.raise_if_any()
    return config


def bundled_file(name_or_path: str) -> Path:
    """A path as given, or the name of a file in config/bringup (real_hsr, sim_hsr)."""
    path = Path(name_or_path)
    if path.exists() or "/" in name_or_path:
        return path
    return config_dir() / "bringup" / f"{path.stem}.yaml"


def write_resolved(config: BringupConfig, output: str | Path, namespace: str = "") -> Path:
    """Writes the parameters file the nodes read (output) and the robot config it names (output's *.robot.yaml)."""
    output = Path(output).resolve()
    robot_config = output.with_suffix(".robot.yaml")
    output.parent.mkdir(parents=True, exist_ok=True)
    header = f"# Resolved from {config.source} by rlgp_bringup_scripts.bringup_config; do not edit.\n"
    document = config.resolved(robot_config, namespace)  # checks the namespace before anything is written
    robot_config.write_text(
        header
        + f"# The robot config {config.robot_path} with the bringup file's limits.\n"
        + yaml.safe_dump(config.robot_with_limits(), sort_keys=False)
    )
    output.write_text(header + yaml.safe_dump(document, sort_keys=False))
    return output


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Check or resolve an R-LGP bringup parameters file.")
    commands = parser.add_subparsers(dest="command", required=True)
    check = commands.add_parser("check", help="validate; exit code 1 with the problems on stderr")
    resolve = commands.add_parser("resolve", help="validate, write a copy with absolute paths, print its path")
    for command in (check, resolve):
        command.add_argument("file", help="a bringup file, or the name of one in config/bringup (real_hsr, sim_hsr)")
    resolve.add_argument("--output", help="where to write (default: <tmp>/rlgp_params/<name>.yaml)")
    resolve.add_argument("--namespace", default="", help="put the node sections under this namespace, e.g. /rlgp")
    args = parser.parse_args(argv)
    path = bundled_file(args.file)
    try:
        config = load_bringup(path)
        if args.command == "check":
            print(f"{path}: ok ({', '.join(config.sections)})")
        else:
            output = args.output or Path(tempfile.gettempdir()) / "rlgp_params" / f"{path.stem}.yaml"
            print(write_resolved(config, output, args.namespace))
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
