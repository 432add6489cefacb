#!/usr/bin/env bash
# Runs the R-LGP demo (rlgp_bringup_scripts.demo) after setting up the environment if needed.
# Arguments go to the demo.
set -euo pipefail
scripts_dir=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)

bash "$scripts_dir/setup_env.sh"
# shellcheck source=env.sh
source "$scripts_dir/env.sh"
exec python -m rlgp_bringup_scripts.demo "$@"
