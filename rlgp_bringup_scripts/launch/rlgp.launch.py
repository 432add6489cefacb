"""R-LGP on a full ROS 2 install: the node suite of one bringup file, the same files bringup.py reads.

    ros2 launch rlgp_bringup_scripts rlgp.launch.py                          # sim_hsr.yaml: all four nodes
    ros2 launch rlgp_bringup_scripts rlgp.launch.py bringup:=real_hsr        # the real HSR: no simulator
    ros2 launch rlgp_bringup_scripts rlgp.launch.py world:=/path/world.yaml record:=/tmp/run

The bringup file is checked and resolved when the launch starts (paths made absolute, the planner's limits folded
into a copy of the robot config), exactly as `python -m rlgp_bringup_scripts.bringup` does on a PyPI install; each
node gets the resolved file. record:=DIR also runs `ros2 bag record -s mcap --all` into DIR.
"""

import tempfile
from pathlib import Path

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

# node section of a bringup file -> (package, executable), as the docker entrypoint runs them
EXECUTABLES = {
    "reachability_service": ("rlgp_reachability_srv", "reachability_service"),
    "planner": ("rlgp_planner", "planner_node"),
    "executor": ("rlgp_planner", "executor_node"),
    "sim_robot": ("rlgp_bringup_scripts", "sim_robot"),
}
WORLD_NODES = ("reachability_service", "sim_robot")


def _nodes(context):
    from rlgp_bringup_scripts.bringup_config import bundled_file, load_bringup, write_resolved

    config = load_bringup(bundled_file(LaunchConfiguration("bringup").perform(context)))
    world = LaunchConfiguration("world").perform(context)
    if world:
        for node in WORLD_NODES:
            if node in config.sections:
                config.sections[node]["world_file"] = str(Path(world).resolve())
    params = write_resolved(config, Path(tempfile.mkdtemp(prefix="rlgp_launch_")) / "params.yaml")
    actions = [
        Node(package=package, executable=executable, name=node, parameters=[str(params)], output="screen")
        for node, (package, executable) in EXECUTABLES.items()
        if node in config.sections
    ]
    record = LaunchConfiguration("record").perform(context)
    if record:
        actions.append(
            ExecuteProcess(cmd=["ros2", "bag", "record", "-s", "mcap", "--all", "-o", record], output="screen")
        )
    return actions


def generate_launch_description():
    return LaunchDescription(
        [
            DeclareLaunchArgument("bringup", default_value="sim_hsr", description="sim_hsr, real_hsr or a path"),
            DeclareLaunchArgument("world", default_value="", description="world file for the service and simulator"),
            DeclareLaunchArgument("record", default_value="", description="folder of a rosbag2 MCAP recording"),
            OpaqueFunction(function=_nodes),
        ]
    )
