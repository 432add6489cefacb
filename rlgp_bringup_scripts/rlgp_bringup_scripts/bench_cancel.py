"""Cancel-to-end over ROS: how long a plan goal takes to end after a cancel request, at each planner level.

Starts the reachability service and the planner node as processes, sends plan goals for a world and cancels each one
once the planner's feedback reports the level under test (plus a random delay, so that the cancel lands inside the
level's work rather than at its start). The figure is the time from sending the cancel request until the goal's
final result arrives, median and maximum per level. A trial whose goal ended before the cancel, or that had left
the level by the time of the cancel, is counted apart.

    python -m rlgp_bringup_scripts.bench_cancel --trials 5
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .paths import config_dir

LEVELS = ("symbolic", "switch", "path")
START_TIMEOUT = 180.0  # s for the service to build its graph and the planner to come up


def _start(module: str, namespace: str, parameters: list[str], log: Path) -> subprocess.Popen:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    arguments = [item for parameter in parameters for item in ("-p", parameter)]
    with log.open("w") as output:
        return subprocess.Popen(
            [sys.executable, "-m", module, "--ros-args", "-r", f"__ns:={namespace}", *arguments],
            env=env,
            stdout=output,
            stderr=subprocess.STDOUT,
        )


def _wait_for_level(commander, level: str, timeout: float) -> str | None:
    """The level the planner reports once it reaches `level` (None if the goal ended or time ran out first)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if commander.is_task_complete():
            return None
        feedback = commander.feedback()
        if feedback is not None and LEVELS.index(feedback.level) >= LEVELS.index(level):
            return feedback.level
    return None


def run(world_file: Path, robot_file: Path, trials: int, max_delay: float, seed: int) -> dict[str, list[float]]:
    from rlgp_planner.ros_commander import PlannerCommander

    namespace = "/cancel_bench"
    logs = Path(tempfile.mkdtemp(prefix="bench_cancel_"))
    service = _start(
        "rlgp_reachability_srv.service_node",
        namespace,
        [f"robot_config:={robot_file}", f"world_file:={world_file}"],
        logs / "service.log",
    )
    planner = _start(
        "rlgp_planner.planner_node",
        namespace,
        [f"robot_config:={robot_file}", f"reachability_service:={namespace}/reachability_service"],
        logs / "planner.log",
    )
    commander = PlannerCommander("bench_cancel_commander", plan_action=f"{namespace}/planner/plan_task")
    rng = random.Random(seed)
    ends: dict[str, list[float]] = {level: [] for level in LEVELS}
    try:
        if not commander.wait_until_ready(timeout=START_TIMEOUT):
            raise SystemExit(f"the planner did not come up within {START_TIMEOUT:.0f} s; logs in {logs}")
        # the first goal waits for the service's graph; it is not a trial
        commander.plan(str(world_file), time_budget=1e-3, timeout=START_TIMEOUT)
        for trial in range(trials):
            for level in LEVELS:
                commander.plan(str(world_file), time_budget=120.0, seed=trial + 1, wait=False)
                reached = _wait_for_level(commander, level, timeout=120.0)
                if reached is None:
                    print(f"  trial {trial} {level}: the goal ended before reaching the level")
                    continue
                time.sleep(rng.uniform(0.0, max_delay))
                before = commander.feedback().level
                started = time.perf_counter()
                commander.cancel(timeout=60.0)
                seconds = time.perf_counter() - started
                message = commander.result().message if commander.result() is not None else "no result"
                if before != level or "cancel" not in message:
                    print(f"  trial {trial} {level}: not counted (level {before} at the cancel; result: {message})")
                    continue
                ends[level].append(seconds)
                print(f"  trial {trial} {level}: ended {seconds:.3f} s after the cancel")
    finally:
        commander.destroy()
        for process in (planner, service):
            process.terminate()
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
    return ends


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default=str(config_dir() / "worlds" / "sorting.yaml"))
    parser.add_argument("--robot", default=str(config_dir() / "robots" / "hsrb.yaml"))
    parser.add_argument("--trials", type=int, default=5, help="cancels per level")
    parser.add_argument(
        "--max-delay", type=float, default=0.3, help="most seconds to wait after the level starts before cancelling"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    ends = run(Path(args.world).resolve(), Path(args.robot).resolve(), args.trials, args.max_delay, args.seed)
    print(f"cancel-to-end over ROS, {Path(args.world).name}:")
    for level, seconds in ends.items():
        if seconds:
            print(
                f"  {level:8s}: median {statistics.median(seconds):.3f} s, max {max(seconds):.3f} s "
                f"({len(seconds)}/{args.trials} counted)"
            )
        else:
            print(f"  {level:8s}: no trial counted")
    return 0


if __name__ == "__main__":
    sys.exit(main())
