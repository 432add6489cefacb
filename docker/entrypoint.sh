#!/bin/bash
# Entry point of the R-LGP image: loads ROS 2 Jazzy and the workspace, then either runs one node of the suite with
# a checked bringup file, or any other command (bash, ros2 topic list, ...):
#   entrypoint.sh reachability_service|planner|executor|sim_robot [--ros-args ...]
#   entrypoint.sh COMMAND [ARGS...]
# RLGP_BRINGUP: a file in ros_ws/src/rlgp_description/config/bringup (real_hsr, sim_hsr) or a path; default sim_hsr.
# RLGP_NAMESPACE: optional ROS namespace of the nodes, e.g. /rlgp.
# RLGP_ROS_SETUP / RLGP_WORKSPACE_SETUP: the setup files to source (defaults: the image's).
set -eo pipefail   # no -u: the ROS setup files read unset variables

# shellcheck disable=SC1090  # chosen at run time
source "${RLGP_ROS_SETUP:-/opt/ros/${ROS_DISTRO:-jazzy}/setup.bash}"
# shellcheck disable=SC1090
source "${RLGP_WORKSPACE_SETUP:-/opt/rlgp_ws/install/setup.bash}"

declare -A executables=(
    [reachability_service]="rlgp_reachability_srv reachability_service"
    [planner]="rlgp_planner planner_node"
    [executor]="rlgp_planner executor_node"
    [sim_robot]="rlgp_bringup_scripts sim_robot"
    [sim_hsr]="rlgp_bringup_scripts sim_robot" # the old name, kept as an alias
)

if [[ $# -gt 0 && -n ${executables[$1]:-} ]]; then
    read -r package executable <<<"${executables[$1]}"
    shift
    bringup=${RLGP_BRINGUP:-sim_hsr}
    # Fails here, with the file, node and key, rather than in a node on the robot.
    params=$(python3 -m rlgp_bringup_scripts.bringup_config resolve "$bringup" --namespace "${RLGP_NAMESPACE:-}" \
        --output "${TMPDIR:-/tmp}/rlgp_params/$(basename "$bringup" .yaml).$package.$executable.yaml")
    # where `ros2 run` would look: the package's prefix in the ament index
    prefix=$(python3 -c 'import sys; from ament_index_python.packages import get_package_prefix as prefix
print(prefix(sys.argv[1]))' "$package")
    namespace_args=()
    if [[ -n ${RLGP_NAMESPACE:-} ]]; then
        namespace_args=(-r "__ns:=$RLGP_NAMESPACE")
    fi
    # exec the node itself (what `ros2 run` starts as a child), so the container's stop signal reaches it
    exec "$prefix/lib/$package/$executable" --ros-args --params-file "$params" "${namespace_args[@]}" "$@"
fi
exec "$@"
