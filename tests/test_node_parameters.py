"""The parameters every node declares: described, read-only, ranges that ROS itself enforces, and the bringup checker
reading the same declarations (rlgp_ros_common.ros_node_runner.NodeParameter)."""

from __future__ import annotations

import math

import pytest
import rclpy
import yaml
from rclpy.exceptions import InvalidParameterValueException
from rclpy.parameter import Parameter
from robot_helpers import REPO

from rlgp_bringup_scripts.bringup_config import NODE_KEYS, load_bringup
from rlgp_bringup_scripts.sim_robot_node import PARAMETERS as SIM_PARAMETERS
from rlgp_core.errors import ConfigError
from rlgp_planner.executor_node import PARAMETERS as EXECUTOR_PARAMETERS
from rlgp_planner.planner_node import PARAMETERS as PLANNER_PARAMETERS
from rlgp_reachability_srv.service_node import PARAMETERS as SERVICE_PARAMETERS
from rlgp_ros_common.ros_node_runner import declare_parameters

NODES = {
    "reachability_service": SERVICE_PARAMETERS,
    "planner": PLANNER_PARAMETERS,
    "executor": EXECUTOR_PARAMETERS,
    "sim_robot": SIM_PARAMETERS,
}


@pytest.fixture(scope="module")
def context():
    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    yield context
    rclpy.shutdown(context=context)


def outside(parameter):
    """A value just outside the declared range, of the declared type."""
    value = parameter.low - 1 if parameter.low is not None else parameter.high + 1
    return float(value) if isinstance(parameter.default, float) else int(value)


@pytest.mark.parametrize("node_name", sorted(NODES))
def test_every_parameter_is_described_read_only_and_defaults_inside_its_range(context, node_name):
    node = rclpy.create_node(f"described_{node_name}", context=context)
    try:
        values = declare_parameters(node, NODES[node_name])
        for name, parameter in NODES[node_name].items():
            descriptor = node.describe_parameter(name)
            assert descriptor.description == parameter.description and len(descriptor.description) > 10, name
            assert descriptor.read_only, name
            assert values[name] == parameter.default
            if parameter.low is not None or parameter.high is not None:
                assert parameter.accepts(parameter.default), name
        # read-only: ROS refuses a change instead of the node silently ignoring it
        name = next(iter(NODES[node_name]))
        result = node.set_parameters([Parameter(name, value=NODES[node_name][name].default)])[0]
        assert not result.successful and "read-only" in result.reason
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    "node_name, name",
    [
        (node, name)
        for node, table in sorted(NODES.items())
        for name, p in table.items()
        if p.low is not None or p.high is not None
    ],
)
def test_ros_refuses_a_value_outside_the_declared_range_and_nan(context, node_name, name):
    parameter = NODES[node_name][name]
    for bad in [outside(parameter)] + ([math.nan] if isinstance(parameter.default, float) else []):
        node = rclpy.create_node(
            f"ranged_{node_name}", context=context, parameter_overrides=[Parameter(name, value=bad)]
        )
        try:
            with pytest.raises(InvalidParameterValueException, match=name):
                declare_parameters(node, {name: parameter})
        finally:
            node.destroy_node()


def test_the_bringup_checker_types_and_ranges_are_the_nodes_declarations():
    for node_name, table in NODES.items():
        keys = NODE_KEYS[node_name]
        assert set(table) <= set(keys), node_name
        for name, parameter in table.items():
            assert keys[name].declared is parameter
            kind = {bool: "bool", int: "integer", float: "double", str: "string"}.get(type(parameter.default))
            assert keys[name].kind == (
                kind or ("string_array" if all(isinstance(v, str) for v in parameter.default) else "double_array")
            )


def test_the_bringup_checker_refuses_a_value_the_node_would_refuse(tmp_path):
    document = yaml.safe_load((REPO / "ros_ws/src/rlgp_description/config/bringup/real_hsr.yaml").read_text())
    document["planner"]["ros__parameters"]["base_margin"] = 0.8
    document["executor"]["ros__parameters"]["feedback_rate"] = -1.0
    path = tmp_path / "out_of_range.yaml"
    # relative file names in a bringup file are read from the packaged config folder
    path.write_text(yaml.safe_dump(document))
    with pytest.raises(ConfigError) as caught:
        load_bringup(path)
    message = str(caught.value)
    assert "key 'base_margin': must be at least 0 and at most 0.5" in message
    assert "key 'feedback_rate': must be at least 0.001" in message
