#!/usr/bin/env bash
# Runs R-LGP's tests: sets up the environment if needed, isolates ROS discovery, then pytest.
# Arguments go to pytest, e.g. run_tests.sh -k "interfaces or packaging". Exit code: pytest's.
set -euo pipefail
scripts_dir=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
repo=$(cd "$scripts_dir/../.." && pwd)

bash "$scripts_dir/setup_env.sh"
# shellcheck source=env.sh
source "$scripts_dir/env.sh"

# Parallel runs on one machine must not discover each other's nodes.
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$((RANDOM % 100 + 1))}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST

cd "$repo"
test_dirs=()
for candidate in tests rlgp_*/test; do
    if [[ -d $candidate ]]; then
        test_dirs+=("$candidate")
    fi
done
echo "[run_tests] ROS_DOMAIN_ID=$ROS_DOMAIN_ID, testing ${test_dirs[*]}"
exec python -m pytest -q -rfERs --timeout=600 "${test_dirs[@]}" "$@"
