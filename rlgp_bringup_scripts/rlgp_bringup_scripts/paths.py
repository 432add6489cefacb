"""Where the configs (robots, worlds, tasks) live: the source tree, or the installed share folder."""

from __future__ import annotations

import os
from pathlib import Path

_SOURCE_PACKAGE = Path(__file__).resolve().parent.parent


def config_dir() -> Path:
    source = _SOURCE_PACKAGE / "config"
    if source.is_dir():
        return source
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("rlgp_bringup_scripts")) / "config"


def urdf_dir() -> Path:
    return config_dir().parent / "urdf"


def default_output_dir() -> Path:
    """RLGP_OUTPUT_DIR, else ./out in the working directory."""
    return Path(os.environ.get("RLGP_OUTPUT_DIR", "out")).resolve()
