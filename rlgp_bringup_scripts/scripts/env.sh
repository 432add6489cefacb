# shellcheck shell=bash
# Source (bash) to load R-LGP's environment made by setup_env.sh: the venv, the venv as ROS prefix,
# and the ros_ws overlay (generated interfaces, installed console scripts, package share folders).
# RLGP_VENV chooses the venv (default <repo>/.venv), as for setup_env.sh.

_rlgp_repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
_rlgp_venv=${RLGP_VENV:-$_rlgp_repo/.venv}
if [[ ! -f $_rlgp_venv/bin/activate || ! -f $_rlgp_repo/ros_ws/install/setup.bash ]]; then
    echo "[env] error: no venv at $_rlgp_venv or no build in $_rlgp_repo/ros_ws/install;" \
        "run bash rlgp_bringup_scripts/scripts/setup_env.sh first" >&2
    unset _rlgp_repo _rlgp_venv
    return 1
fi
# activate and colcon's setup.bash read variables that may be unset; a caller's `set -u` would stop them.
case $- in *u*) _rlgp_nounset=1; set +u ;; *) _rlgp_nounset=0 ;; esac
# shellcheck disable=SC1091  # made by setup_env.sh
source "$_rlgp_venv/bin/activate"
export AMENT_PREFIX_PATH=$_rlgp_venv CMAKE_PREFIX_PATH=$_rlgp_venv
# shellcheck disable=SC1091  # made by colcon build
source "$_rlgp_repo/ros_ws/install/setup.bash"
((_rlgp_nounset)) && set -u
unset _rlgp_repo _rlgp_venv _rlgp_nounset
