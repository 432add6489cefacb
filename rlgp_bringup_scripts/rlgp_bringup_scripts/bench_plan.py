"""Planning time of one world, in process: a fresh reachability service (graph built, not timed) and a fresh planner
per run, so every run pays what a user's first plan pays (CasADi functions generated, nothing cached).

    python -m rlgp_bringup_scripts.bench_plan [--world FILE] [--runs 5]

Prints each run's planning time, its split over the three levels, actions and base path, then the medians. Run it
with PYTHONPATH on another checkout's packages to compare commits back to back.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

from .paths import config_dir


def main(argv: list[str] | None = None) -> int:
    from rlgp_planner.lgp import LgpPlanner, PlannerParams
    from rlgp_planner.pddl_model import load_domain
    from rlgp_reachability_srv.reachability_graph import GraphParams
    from rlgp_reachability_srv.reachability_service import ReachabilityService, ServiceSettings

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--world", default=str(config_dir() / "worlds" / "sorting.yaml"))
    parser.add_argument("--robot", default=str(config_dir() / "robots" / "hsrb.yaml"))
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--budget", type=float, default=60.0)
    args = parser.parse_args(argv)
    domain = load_domain(config_dir() / "tasks" / "domain.pddl")
    times = []
    for run in range(args.runs):
        with tempfile.TemporaryDirectory() as cache:
            service = ReachabilityService(
                ServiceSettings(Path(args.robot), None, Path(cache), GraphParams()), log=lambda text: None
            )
            service.load_world(Path(args.world))
            if service.world is None:  # load_world returned, so the service holds the world
                raise RuntimeError(f"{args.world}: loaded, but the service holds no world")
            planner = LgpPlanner(service.robot, domain, PlannerParams(time_budget=args.budget), service)
            plan = planner.plan(service.world)
        m = plan.metrics
        times.append(m.planning_time)
        print(
            f"run {run}: {'ok' if plan.success else 'FAILED'} {m.planning_time:.2f} s (symbolic {m.symbolic_time:.2f},"
            f" switches {m.switch_time:.2f}, full path {m.path_time:.2f}), {len(plan.actions)} actions, base path "
            f"{m.base_path_length:.2f} m" + ("" if plan.success else f": {plan.message}"),
            flush=True,
        )
    print(f"median planning time over {args.runs} runs: {statistics.median(times):.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
