"""Where the configs (robots, worlds, tasks, bringup files) live: rlgp_description's installed share folder."""

from __future__ import annotations

import os
from pathlib import Path

from rlgp_core.errors import ConfigError
from rlgp_ros_common.ros_node_runner import DESCRIPTION_PACKAGE, packaged_config


def config_dir() -> Path:
    path = packaged_config()
    if path is None:
        raise ConfigError(
            f"{DESCRIPTION_PACKAGE} is not installed: build the workspace "
            "(bash rlgp_bringup_scripts/scripts/setup_env.sh) and source rlgp_bringup_scripts/scripts/env.sh"
        )
    return path


def default_output_dir() -> Path:
    """RLGP_OUTPUT_DIR, else ./out in the working directory."""
    return Path(os.environ.get("RLGP_OUTPUT_DIR", "out")).resolve()
