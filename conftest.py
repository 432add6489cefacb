"""Lets tests import the three ament_python packages straight from the source tree."""
import sys
from pathlib import Path

_ROOT = Path(__file__).resolve().parent
for _package in ("rlgp_reachability_srv", "rlgp_planner", "rlgp_bringup_scripts"):
    sys.path.insert(0, str(_ROOT / _package))
