"""Benchmark suite after the paper's Sec. V: randomised runs of each task for each planner variant, same seeds.

    python -m rlgp_bringup_scripts.benchmark --runs 100 --out out/benchmark          # run, then write the report
    python -m rlgp_bringup_scripts.benchmark --render out/benchmark                   # re-render from saved results
    python -m rlgp_bringup_scripts.benchmark --execute --runs 10 --variants R-LGP     # also run each plan in pybullet

Variants: R-LGP (reachability heuristic + waypoint-guided full path), RHH-LGP-style (Euclidean heuristic, linear
initialisation) and LGP without heuristic (linear initialisation). A run succeeds only if the planner returns a plan
that reaches the goal (effects replayed), keeps the limits and keeps at least half of each robot-furniture margin
under pybullet (plan_check.py). With --execute each verified plan is also run on the pybullet simulator core as the
executor streams it (sim_execute.py): the run then succeeds only if every goal holds in the simulation and the robot
makes no furniture contact; the least clearance seen in the simulation is recorded. A run that raises, crashes its
worker or overruns its budget is recorded as a failure, never dropped.
Planning time excludes building the reachability graph (built once per world, as in the paper); the build time is
recorded per run.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import statistics
import sys
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

TASKS = {
    "pick_and_place": {"n_objects": 3},
    "sorting": {"n_colours": 2, "n_objects": 2},
    "table_clearing": {"n_objects": 1},
}
# a robot's own scene generator for a task (scenes.GENERATORS); other tasks use the task's (HSR) scenes
ROBOT_SCENES = {("pr2", "pick_and_place"): "pr2_pick_and_place"}
# PlannerParams fields by their values (strings), validated there
VARIANTS: dict[str, dict[str, Any]] = {
    "R-LGP": {"heuristic": "reachability", "init": "waypoints"},
    "RHH-LGP": {"heuristic": "euclidean", "init": "linear"},
    "LGP": {"heuristic": "none", "init": "linear"},
}
Job = tuple[str, int, str]  # (task, seed, variant): RunResult's first fields
PAPER = {  # published figures (paper Sec. V) shown next to ours
    ("sorting", "R-LGP"): "2 s planning, 100% success",
    ("sorting", "RHH-LGP"): "about 50% success",
    ("table_clearing", "R-LGP"): "17 s for 6 steps (real HSR), 9 m base travel",
    ("pick_and_place", "R-LGP"): "100% success",
}
RESULT_FIELDS = (
    "task",
    "seed",
    "variant",
    "success",
    "failure",
    "planning_time",
    "symbolic_time",
    "switch_time",
    "path_time",
    "base_path_length",
    "num_steps",
    "nodes_expanded",
    "replans",
    "graph_build_time",
    "wall_time",
    "plan_min_clearance",
    "plan_min_clearance_where",
    "executed",
    "sim_goal_met",
    "contact_events",
    "sim_min_clearance",
    "sim_min_clearance_where",
)


@dataclass
class RunResult:
    task: str
    seed: int
    variant: str
    success: bool = False
    failure: str = ""
    planning_time: float = math.nan
    symbolic_time: float = math.nan
    switch_time: float = math.nan
    path_time: float = math.nan
    base_path_length: float = math.nan
    num_steps: int = 0
    nodes_expanded: int = 0
    replans: int = 0
    graph_build_time: float = math.nan
    wall_time: float = math.nan
    plan_min_clearance: float = math.nan  # m, pybullet's least robot-furniture distance along the plan
    plan_min_clearance_where: str = ""  # "t = .. s, <robot link> - <furniture body>"
    executed: bool = False  # run on the simulator core (--execute)
    sim_goal_met: bool = False
    contact_events: int = 0
    sim_min_clearance: float = math.nan  # m, least robot-furniture distance in the simulation
    sim_min_clearance_where: str = ""


# ----- worker side ----------------------------------------------------------------------------------------
_WORKER: dict = {}


def _worker_init(robot_config: str, cache_dir: str, budget: float, execute: bool = False) -> None:
    from rlgp_planner.pddl_model import load_domain
    from rlgp_reachability_srv.reachability_graph import GraphParams
    from rlgp_reachability_srv.reachability_service import ReachabilityService, ServiceSettings

    from .paths import config_dir

    service = ReachabilityService(
        ServiceSettings(Path(robot_config), None, Path(cache_dir), GraphParams()), log=lambda text: None
    )
    _WORKER.update(
        service=service,
        domain=load_domain(config_dir() / "tasks" / "domain.pddl"),
        budget=budget,
        planners={},
        cache_dir=Path(cache_dir),
        execute=execute,
    )


def _planner(variant: str):
    from rlgp_planner.lgp import LgpPlanner, PlannerParams

    if variant not in _WORKER["planners"]:
        params = PlannerParams(time_budget=_WORKER["budget"], **VARIANTS[variant])
        _WORKER["planners"][variant] = LgpPlanner(
            _WORKER["service"].robot, _WORKER["domain"], params, _WORKER["service"]
        )
    return _WORKER["planners"][variant]


def run_one(task: str, seed: int, variant: str) -> dict:
    """One planning run in a worker; any exception becomes a failure row."""
    from rlgp_core.scenes import generate
    from rlgp_core.world import save_world
    from rlgp_planner.lgp import problem_for_world

    from .plan_check import check_plan
    from .sim_execute import execute_in_sim

    result = RunResult(task, seed, variant)
    started = time.perf_counter()
    try:
        service = _WORKER["service"]
        kind = ROBOT_SCENES.get((service.robot.config.name, task), task)
        world_file = _WORKER["cache_dir"] / f"{kind}-{seed}.yaml"
        if not world_file.exists():
            save_world(generate(kind, seed, **TASKS[task]), world_file)
        report = service.load_world(world_file)
        result.graph_build_time = report.build_time
        world = service.world
        plan = _planner(variant).plan(world)
        metrics = plan.metrics
        result.planning_time, result.symbolic_time = metrics.planning_time, metrics.symbolic_time
        result.switch_time, result.path_time = metrics.switch_time, metrics.path_time
        result.nodes_expanded, result.replans = metrics.nodes_expanded, metrics.replans
        if not plan.success:
            result.failure = plan.message
        else:
            check = check_plan(service.robot, world, problem_for_world(world, _WORKER["domain"]), plan)
            result.base_path_length, result.num_steps = metrics.base_path_length, metrics.num_steps
            result.success = check.ok
            result.failure = "; ".join(check.problems)
            least = check.clearance
            result.plan_min_clearance = least.distance
            result.plan_min_clearance_where = f"t = {least.time:.2f} s, {least.link} - {least.body}"
            if check.ok and _WORKER["execute"]:
                run = execute_in_sim(service.robot, world, plan.trajectory)
                result.executed, result.sim_goal_met, result.contact_events = True, run.goal_met, run.contact_events
                result.sim_min_clearance = run.min_clearance
                result.sim_min_clearance_where = (
                    f"t = {run.min_clearance_time:.2f} s, {run.min_clearance_link} - {run.min_clearance_body}"
                )
                result.success = run.ok
                missed = [what for what, met, _ in run.goals if not met]
                result.failure = "; ".join(
                    ([f"{run.contact_events} furniture contact events in simulation"] if run.contact_events else [])
                    + ([f"goal not met in simulation: {', '.join(missed)}"] if missed else [])
                )
    except Exception as error:  # recorded, never dropped
        result.failure = f"{type(error).__name__}: {error} | {traceback.format_exc(limit=3)}"
    result.wall_time = time.perf_counter() - started
    return asdict(result)


# ----- driver side ----------------------------------------------------------------------------------------
def run_suite(args) -> list[dict]:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cache = out / "cache"
    cache.mkdir(exist_ok=True)
    jobs: list[Job] = [
        (task, seed, variant)
        for task in args.tasks
        for seed in range(args.seed0, args.seed0 + args.runs)
        for variant in args.variants
    ]
    results_file = out / "results.jsonl"
    done, left_out = resumed_rows(results_file) if args.resume else ([], 0)
    if args.execute:  # a plan verified without the simulator is not a finished row of an --execute study
        done = [row for row in done if row["executed"] or not row["success"]]
    # the rows kept, without a line a stopped run left half written
    results_file.write_text("".join(json.dumps(row) + "\n" for row in done))
    finished = {(row["task"], row["seed"], row["variant"]) for row in done}
    jobs = [job for job in jobs if job not in finished]
    if args.resume:
        print(
            f"resuming: {len(done)} rows already in {results_file}, {left_out} lines left out, {len(jobs)} runs to go",
            flush=True,
        )
    hard_limit = args.hard_limit or args.budget * 2 + 120  # a run past this is recorded as a timeout
    init_args = (args.robot, str(cache), args.budget, args.execute)
    rows: list[dict] = list(done)
    runs = _ray_rows if args.backend == "ray" else _pool_rows
    for index, row in enumerate(runs(jobs, init_args, args, hard_limit), len(done) + 1):
        rows.append(row)
        with results_file.open("a") as stream:
            stream.write(json.dumps(row) + "\n")
        status = "ok  " if row["success"] else "FAIL"
        print(
            f"[{index:4d}/{len(jobs) + len(done)}] {status} {row['task']:15s} seed {row['seed']:3d} "
            f"{row['variant']:8s} {row['planning_time']:7.2f} s  {row['failure'][:90]}",
            flush=True,
        )
    return rows


def _pool_rows(jobs: list[Job], init_args: tuple, args, hard_limit: float):
    """The rows of the jobs on this machine's process pool, in job order; a timeout or a dead worker is a row."""
    pool = multiprocessing.get_context("spawn").Pool(
        args.workers, initializer=_worker_init, initargs=init_args, maxtasksperchild=None
    )
    try:
        pending = [(job, pool.apply_async(run_one, job)) for job in jobs]
        for job, future in pending:
            try:
                yield future.get(timeout=hard_limit)
            except multiprocessing.TimeoutError:
                yield asdict(RunResult(*job, failure=f"timeout: no answer within {hard_limit:.0f} s"))
            except Exception as error:  # a worker that died
                yield asdict(RunResult(*job, failure=f"worker crashed: {error!r}"))
    finally:
        pool.terminate()
        pool.join()


def _ray_run(job: Job, init_args: tuple) -> dict:
    """One run as a Ray task: a Ray worker process is reused across tasks, so it sets up once per configuration."""
    if _WORKER.get("init_args") != init_args:
        _worker_init(*init_args)
        _WORKER["init_args"] = init_args
    return run_one(*job)


def _ray_rows(jobs: list[Job], init_args: tuple, args, hard_limit: float):
    """The same rows as _pool_rows, from Ray tasks: on a local Ray instance of `workers` CPUs, or on the cluster at
    `address`. A task past the hard limit is cancelled and recorded as a timeout; one whose worker died, as a
    crash."""
    import ray
    from ray.exceptions import GetTimeoutError

    ray.init(
        address=args.address,
        num_cpus=None if args.address else args.workers,
        include_dashboard=False,
        log_to_driver=False,
        ignore_reinit_error=True,
    )
    task = ray.remote(num_cpus=1, max_retries=0)(_ray_run)
    try:
        pending = [(job, task.remote(job, init_args)) for job in jobs]
        for job, reference in pending:
            try:
                yield ray.get(reference, timeout=hard_limit)
            except GetTimeoutError:
                ray.cancel(reference, force=True)
                yield asdict(RunResult(*job, failure=f"timeout: no answer within {hard_limit:.0f} s"))
            except Exception as error:  # the task's worker died
                yield asdict(RunResult(*job, failure=f"worker crashed: {error!r}"))
    finally:
        ray.shutdown()


def resumed_rows(results_file: Path) -> tuple[list[dict], int]:
    """The complete rows of an earlier run's results.jsonl (none when there is no file), and how many lines were
    left out: a last line cut off by a stopped run, so that run is made again, or a line that is not a row of this
    benchmark. A row written before a field existed gets that field's default (not executed, no clearance
    measured), so a study made by an earlier version goes on instead of starting over."""
    if not results_file.exists():
        return [], 0
    defaults = asdict(RunResult("", 0, ""))
    rows, left_out = [], 0
    for line in results_file.read_text().splitlines():
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            left_out += 1
            continue
        if isinstance(row, dict) and {"task", "seed", "variant"} <= set(row) <= set(RESULT_FIELDS):
            rows.append({**defaults, **row})
        else:
            left_out += 1
    return rows, left_out


def load_results(directory: Path) -> list[dict]:
    return [json.loads(line) for line in (directory / "results.jsonl").read_text().splitlines() if line.strip()]


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else math.nan


def _least(rows: list[dict], key: str) -> float:
    values = [r[key] for r in rows if isinstance(r.get(key), (int, float)) and not math.isnan(r[key])]
    return min(values) if values else math.nan


def summary_table(rows: list[dict]) -> str:
    lines = [
        "| task | planner | runs | success | planning time median / mean (s) | base path (m) | steps | "
        "nodes expanded | graph build (s) | least plan clearance (m) | executed | goal met in sim | "
        "contact events | least sim clearance (m) | paper |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    for task in tasks:
        for variant in variants:
            group = [r for r in rows if r["task"] == task and r["variant"] == variant]
            if not group:
                continue
            ok = [r for r in group if r["success"]]
            times = [r["planning_time"] for r in ok]
            paths = [r["base_path_length"] for r in ok]
            steps = [r["num_steps"] for r in ok]
            builds = [r["graph_build_time"] for r in group if not math.isnan(r["graph_build_time"])]
            executed = [r for r in group if r.get("executed")]
            lines.append(
                f"| {task} | {variant} | {len(group)} | {100 * len(ok) / len(group):.0f}% | "
                f"{_median(times):.2f} / {statistics.fmean(times) if times else math.nan:.2f} | "
                f"{statistics.fmean(paths) if paths else math.nan:.2f} | "
                f"{statistics.fmean(steps) if steps else math.nan:.1f} | "
                f"{_median([r['nodes_expanded'] for r in group]):.0f} | {_median(builds):.2f} | "
                f"{_least(group, 'plan_min_clearance'):.4f} | {len(executed)} | "
                f"{sum(bool(r.get('sim_goal_met')) for r in executed)} | "
                f"{sum(r.get('contact_events', 0) for r in executed)} | {_least(executed, 'sim_min_clearance'):.4f} | "
                f"{PAPER.get((task, variant), '')} |"
            )
    return "\n".join(lines)


# What stopped a failed run, from its row alone (rows written before this field existed included):
FAILURE_CATEGORIES = {
    "budget": "the time budget ran out (or the worker gave no answer within the hard limit)",
    "level 3": "the search ran out of candidates, the last failing the full-path optimisation (no collision-free path)",
    "level 2": "the search ran out of candidates, the last failing a keyframe",
    "level 1": "the symbolic search found no candidate (or the task was refused)",
    "not verified": "a plan came back, but plan_check refused it",
    "execution": "a verified plan failed in the simulator (contact or goal not met)",
    "crash": "an exception or a crashed worker",
}


def failure_category(row: dict) -> str:
    """The FAILURE_CATEGORIES key of a failed row ("" for a success). A run out of budget is "budget" whatever
    level its last candidate failed at; otherwise the planner's message names the level of its last failure."""
    if row["success"]:
        return ""
    failure = row["failure"]
    if failure.startswith("worker crashed") or " | Traceback" in failure:
        return "crash"
    if row.get("executed"):
        return "execution"
    if row.get("num_steps", 0) > 0:  # only a plan the planner returned has steps
        return "not verified"
    if failure.startswith(("timeout:", "time budget of")):
        return "budget"
    if "full-path optimisation" in failure:
        return "level 3"
    if " is infeasible: " in failure:
        return "level 2"
    return "level 1"


def failure_category_table(rows: list[dict]) -> str:
    """Failed runs per task and planner, counted by failure_category, with what each category means."""
    failed = [r for r in rows if not r["success"]]
    if not failed:
        return "No failed runs."
    categories = [c for c in FAILURE_CATEGORIES if any(failure_category(r) == c for r in failed)]
    lines = [
        "| task | planner | runs | failed | " + " | ".join(categories) + " |",
        "|---|---|---|---|" + "---|" * len(categories),
    ]
    for task in dict.fromkeys(r["task"] for r in rows):
        for variant in dict.fromkeys(r["variant"] for r in rows):
            group = [r for r in rows if r["task"] == task and r["variant"] == variant]
            lost = [failure_category(r) for r in group if not r["success"]]
            if lost:
                counts = " | ".join(str(lost.count(c)) for c in categories)
                lines.append(f"| {task} | {variant} | {len(group)} | {len(lost)} | {counts} |")
    lines.append("")
    lines += [f"- {c}: {FAILURE_CATEGORIES[c]}" for c in categories]
    return "\n".join(lines)


def failure_table(
    rows: list[dict],
    columns: tuple[tuple[str, str], ...] = (("task", "task"), ("seed", "seed"), ("planner", "variant")),
) -> str:
    """A markdown row per failed run: the (header, key) columns, its failure_category, then the failure's first
    160 characters."""
    failed = [r for r in rows if not r["success"]]
    if not failed:
        return "No failed runs."
    headers = [header for header, _ in columns] + ["category", "reason"]
    lines = ["| " + " | ".join(headers) + " |", "|---" * len(headers) + "|"]
    for r in failed:
        cells = [str(r[key]) for _, key in columns] + [failure_category(r), r["failure"][:160].replace("|", "/")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def render(directory: Path) -> str:
    """summary.md and the bar plots (as the paper's Fig. 3 and 4) from results.jsonl; returns the Markdown."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = load_results(directory)
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    measures = [
        ("success rate (%)", lambda g, ok: 100 * len(ok) / len(g) if g else math.nan),
        ("planning time, median (s)", lambda g, ok: _median([r["planning_time"] for r in ok])),
        (
            "base path length, mean (m)",
            lambda g, ok: statistics.fmean([r["base_path_length"] for r in ok]) if ok else math.nan,
        ),
        ("steps, mean", lambda g, ok: statistics.fmean([r["num_steps"] for r in ok]) if ok else math.nan),
    ]
    figure, axes = plt.subplots(1, len(measures), figsize=(4.2 * len(measures), 3.6))
    width = 0.8 / max(1, len(variants))
    for axis, (label, measure) in zip(axes, measures):
        for k, variant in enumerate(variants):
            values = []
            for task in tasks:
                group = [r for r in rows if r["task"] == task and r["variant"] == variant]
                values.append(measure(group, [r for r in group if r["success"]]))
            axis.bar([i + k * width for i in range(len(tasks))], values, width, label=variant)
        axis.set_xticks([i + width * (len(variants) - 1) / 2 for i in range(len(tasks))])
        axis.set_xticklabels([t.replace("_", "\n") for t in tasks], fontsize=8)
        axis.set_title(label, fontsize=9)
    axes[0].legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(directory / "benchmark.png", dpi=120)
    plt.close(figure)
    failures = (
        f"{failure_category_table(rows)}\n\n{failure_table(rows)}"
        if any(not row["success"] for row in rows)
        else "No failed runs."
    )
    text = (
        f"# Benchmark results\n\n{len(rows)} runs; success = verified plan (goal replayed, limits, pybullet "
        f"clearance of at least half the margin) and, for executed runs, every goal met in the simulation with no "
        f"furniture contact.\n\n{summary_table(rows)}\n\n![bar plots](benchmark.png)\n\n## Failed runs\n\n"
        f"{failures}\n"
    )
    (directory / "summary.md").write_text(text)
    return text


def main(argv: list[str] | None = None) -> int:
    from .paths import config_dir

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100, help="seeds per task (the paper uses 100)")
    parser.add_argument("--seed0", type=int, default=0)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--budget", type=float, default=60.0, help="planning time budget per run (s)")
    parser.add_argument(
        "--hard-limit",
        type=float,
        default=0.0,
        help="seconds to wait for one run's answer before recording a timeout (0: 2 x budget + 120)",
    )
    parser.add_argument(
        "--robot",
        default="hsrb",
        help="a robot config file, or the name of a packaged one (hsrb, pr2; the PR2 has its own pick-and-place "
        "scenes)",
    )
    parser.add_argument("--out", default="out/benchmark")
    parser.add_argument("--render", metavar="DIR", help="only re-render the report from DIR/results.jsonl")
    parser.add_argument(
        "--execute",
        action="store_true",
        help="run each verified plan on the pybullet simulator core as the executor streams it; a "
        "furniture contact or a goal not met there fails the run",
    )
    parser.add_argument(
        "--backend",
        choices=("process", "ray"),
        default="process",
        help="process: a process pool on this machine; ray: Ray tasks (a local instance of --workers CPUs, or the "
        "cluster at --address)",
    )
    parser.add_argument("--address", help="a running Ray cluster's address (ray start --head prints it)")
    parser.add_argument(
        "--resume",
        action="store_true",
        help="keep the rows already in OUT/results.jsonl and run only the (task, seed, variant) runs it lacks",
    )
    args = parser.parse_args(argv)
    packaged = config_dir() / "robots" / f"{args.robot}.yaml"
    if not Path(args.robot).exists() and packaged.is_file():
        args.robot = str(packaged)
    if not Path(args.robot).is_file():
        parser.error(f"--robot {args.robot}: no such file, nor a packaged robot config (hsrb, pr2)")
    if args.render:
        print(render(Path(args.render)))
        return 0
    rows = run_suite(args)
    print(render(Path(args.out)))
    return 0 if rows else 1


if __name__ == "__main__":
    sys.exit(main())
