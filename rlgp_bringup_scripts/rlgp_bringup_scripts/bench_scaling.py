"""Scaling benchmark: how planning grows with the number of objects (issue 10, "symbolic search that scales").

    python -m rlgp_bringup_scripts.bench_scaling --out out/bench_scaling                     # N = 2..8, 10 seeds
    python -m rlgp_bringup_scripts.bench_scaling --sweeps symbolic --seeds 3                 # level 1 only, cheap
    python -m rlgp_bringup_scripts.bench_scaling --render out/bench_scaling                  # re-render the report

Two sweeps over N objects per generated world, same seeds:
- full: the whole planner (benchmark.py's variants, R-LGP by default) on each world, each plan verified by
  plan_check as in benchmark.py. Records success, planning time by level, expansions, actions against the minimal
  count and the base path.
- symbolic: level 1 alone on the same worlds, no geometry: the NoHeuristic and EuclideanHeuristic providers, in the
  planner's default mode (weight and patience of PlannerParams beyond its exact_search_goals), exact (weight 1) and
  with each fixed --weights value, each with the planner's node budget. Shows how expansions grow with N, at no
  geometric cost.
Sorting worlds get ceil(N / 2) colours (2 to 4), so that colours have several boxes each.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import statistics
import sys
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path

from . import benchmark

SCALED_TASKS = ("sorting", "pick_and_place", "table_clearing")
SWEEPS = ("full", "symbolic")
SYMBOLIC_PROVIDERS = ("none", "euclidean")
# Expansions before the informed bound (issue 10, R-LGP on generated sorting worlds); 6 objects hit the 50,000 cap.
BEFORE_EXPANSIONS = {2: 15, 3: 280, 4: 4587}


def scaled_world(task: str, n_objects: int, seed: int):
    """The generated world of `task` with n_objects objects (sorting: ceil(n / 2) colours, 2 to 4)."""
    from rlgp_core.scenes import generate

    if task == "sorting":
        return generate(task, seed, n_colours=min(4, max(2, math.ceil(n_objects / 2))), n_objects=n_objects)
    return generate(task, seed, n_objects=n_objects)


def minimal_actions(problem) -> int:
    """The fewest actions the goal allows: a pick and a placement per misplaced object, and per drawer that
    receives an object while closed take_knob + open_drawer, then take_knob + close_drawer if it must end closed."""
    misplaced = [atom for atom in problem.goal_pos - problem.init if atom[0] in ("on", "in")]
    drawers = {atom[2] for atom in misplaced if atom[0] == "in" and ("closed", atom[2]) in problem.init}
    closing = {d for d in drawers if ("closed", d) in problem.goal_pos}
    return 2 * len(misplaced) + 2 * len(drawers) + 2 * len(closing)


@dataclass
class ScalingRow:
    sweep: str
    task: str
    n_objects: int
    seed: int
    variant: str  # planner variant (full) or provider and mode (symbolic)
    success: bool = False
    failure: str = ""
    planning_time: float = math.nan
    symbolic_time: float = math.nan
    switch_time: float = math.nan
    path_time: float = math.nan
    nodes_expanded: int = 0
    replans: int = 0
    num_steps: int = 0
    minimal_steps: int = 0
    cost: float = math.nan
    suboptimality_bound: float = math.nan
    base_path_length: float = math.nan
    graph_build_time: float = math.nan
    wall_time: float = math.nan


# ----- full planner, in benchmark.py's workers ---------------------------------------------------------------
def run_full(task: str, n_objects: int, seed: int, variant: str) -> dict:
    """One planning run in a benchmark worker; any exception becomes a failure row."""
    from rlgp_core.world import save_world
    from rlgp_planner.lgp import problem_for_world

    from .plan_check import check_plan

    row = ScalingRow("full", task, n_objects, seed, variant)
    started = time.perf_counter()
    try:
        service, domain = benchmark._WORKER["service"], benchmark._WORKER["domain"]
        world_file = benchmark._WORKER["cache_dir"] / f"{task}-n{n_objects}-{seed}.yaml"
        if not world_file.exists():
            save_world(scaled_world(task, n_objects, seed), world_file)
        row.graph_build_time = service.load_world(world_file).build_time
        world = service.world
        problem = problem_for_world(world, domain)
        row.minimal_steps = minimal_actions(problem)
        plan = benchmark._planner(variant).plan(world, problem)
        metrics = plan.metrics
        row.planning_time, row.symbolic_time = metrics.planning_time, metrics.symbolic_time
        row.switch_time, row.path_time = metrics.switch_time, metrics.path_time
        row.nodes_expanded, row.replans = metrics.nodes_expanded, metrics.replans
        row.suboptimality_bound = metrics.suboptimality_bound
        if not plan.success:
            row.failure = plan.message
        else:
            check = check_plan(service.robot, world, problem, plan)
            row.num_steps, row.cost, row.base_path_length = metrics.num_steps, metrics.cost, metrics.base_path_length
            row.success = check.ok
            row.failure = "; ".join(check.problems)
    except Exception as error:  # recorded, never dropped
        row.failure = f"{type(error).__name__}: {error} | {traceback.format_exc(limit=3)}"
    row.wall_time = time.perf_counter() - started
    return asdict(row)


def full_sweep(args, emit) -> None:
    cache = Path(args.out) / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    jobs = [
        (task, n, seed, variant)
        for task in args.tasks
        for n in task_sizes(task, args)
        for seed in range(args.seed0, args.seed0 + args.seeds)
        for variant in args.variants
    ]
    hard_limit = args.hard_limit or args.budget * 2 + 120  # a run past this is recorded as a timeout
    pool = multiprocessing.get_context("spawn").Pool(
        args.workers, initializer=benchmark._worker_init, initargs=(args.robot, str(cache), args.budget)
    )
    try:
        pending = [(job, pool.apply_async(run_full, job)) for job in jobs]
        for job, future in pending:
            try:
                emit(future.get(timeout=hard_limit))
            except multiprocessing.TimeoutError:
                emit(asdict(ScalingRow("full", *job, failure=f"timeout: no answer within {hard_limit:.0f} s")))
            except Exception as error:  # a worker that died
                emit(asdict(ScalingRow("full", *job, failure=f"worker crashed: {error!r}")))
    finally:
        pool.terminate()
        pool.join()


# ----- level 1 alone -----------------------------------------------------------------------------------------
def symbolic_sweep(args, emit) -> None:

    from rlgp_core.robot_model import load_robot
    from rlgp_planner.heuristics import CachedProvider, EuclideanHeuristic, NoHeuristic
    from rlgp_planner.lgp import EndEffectorTargets, PlannerParams, problem_for_world
    from rlgp_planner.pddl_model import load_domain
    from rlgp_planner.symbolic_search import SymbolicSearch

    from .paths import config_dir

    defaults = PlannerParams()
    domain = load_domain(config_dir() / "tasks" / "domain.pddl")
    robot = load_robot(Path(args.robot))
    for task in args.tasks:
        for n in task_sizes(task, args):
            for seed in range(args.seed0, args.seed0 + args.seeds):
                world = scaled_world(task, n, seed)
                problem = problem_for_world(world, domain)
                q_start = robot.home.copy()
                q_start[:3] = world.robot_start  # where LgpPlanner starts the robot
                goals = len(problem.goal_pos) + len(problem.goal_neg)
                default_weight = 1.0 if goals <= defaults.exact_search_goals else defaults.search_weight
                modes = [("default", default_weight), ("exact", 1.0)] + [(f"w{w:g}", w) for w in args.weights]
                for provider_name in SYMBOLIC_PROVIDERS:
                    for mode, weight in modes:
                        row = ScalingRow(
                            "symbolic",
                            task,
                            n,
                            seed,
                            f"{provider_name}/{mode}",
                            minimal_steps=minimal_actions(problem),
                            suboptimality_bound=weight,
                        )
                        provider = EuclideanHeuristic() if provider_name == "euclidean" else NoHeuristic()
                        search = SymbolicSearch(
                            problem,
                            CachedProvider(provider),
                            EndEffectorTargets(world),
                            robot.ee_position(q_start),
                            action_cost=defaults.action_cost,
                            node_budget=args.symbolic_budget,
                            weight=weight,
                            patience=defaults.search_patience if mode == "default" else None,
                        )
                        started = time.perf_counter()
                        plan = search.next_plan()
                        row.planning_time = row.symbolic_time = time.perf_counter() - started
                        row.wall_time = row.planning_time
                        row.nodes_expanded, row.suboptimality_bound = search.nodes_expanded, search.weight
                        if plan is None:
                            row.failure = f"no action sequence ({search.status.value})"
                        else:
                            row.success, row.num_steps, row.cost = True, len(plan.actions), plan.estimated_cost
                        emit(asdict(row))


def task_sizes(task: str, args) -> list[int]:
    from rlgp_core.scenes import MAX_DRAWER_OBJECTS

    top = min(args.n_max, MAX_DRAWER_OBJECTS) if task == "table_clearing" else args.n_max
    return list(range(args.n_min, top + 1))


# ----- report ------------------------------------------------------------------------------------------------
_median = benchmark._median


def _mean(values: list[float]) -> float:
    return statistics.fmean(values) if values else math.nan


def _groups(rows: list[dict], sweep: str):
    keys = dict.fromkeys((r["task"], r["variant"], r["n_objects"]) for r in rows if r["sweep"] == sweep)
    for task, variant, n in sorted(keys, key=lambda k: (k[0], k[1], k[2])):
        group = [
            r for r in rows if r["sweep"] == sweep and (r["task"], r["variant"], r["n_objects"]) == (task, variant, n)
        ]
        yield task, variant, n, group, [r for r in group if r["success"]]


def full_table(rows: list[dict]) -> str:
    lines = [
        "| task | planner | N | runs | success | planning time median (s) | symbolic / switch / path median (s) | "
        "expansions median (max) | actions / minimal (mean) | optimal count | base path mean (m) | bound |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for task, variant, n, group, ok in _groups(rows, "full"):
        at_minimum = sum(r["num_steps"] == r["minimal_steps"] for r in ok)
        lines.append(
            f"| {task} | {variant} | {n} | {len(group)} | {len(ok)}/{len(group)} | "
            f"{_median([r['planning_time'] for r in ok]):.2f} | "
            f"{_median([r['symbolic_time'] for r in ok]):.2f} / {_median([r['switch_time'] for r in ok]):.2f} / "
            f"{_median([r['path_time'] for r in ok]):.2f} | "
            f"{_median([r['nodes_expanded'] for r in group]):.0f} ({max(r['nodes_expanded'] for r in group)}) | "
            f"{_mean([r['num_steps'] for r in ok]):.1f} / {_mean([r['minimal_steps'] for r in group]):.1f} | "
            f"{at_minimum}/{len(ok)} | {_mean([r['base_path_length'] for r in ok]):.2f} | "
            f"{_median([r['suboptimality_bound'] for r in group]):g} |"
        )
    return "\n".join(lines)


FAILURE_COLUMNS = (("sweep", "sweep"), ("task", "task"), ("N", "n_objects"), ("seed", "seed"), ("variant", "variant"))


def symbolic_table(rows: list[dict]) -> str:
    lines = [
        "| task | provider / mode | N | runs | solved | expansions median (max) | time median (s) | "
        "cost over exact, mean |",
        "|---|---|---|---|---|---|---|---|",
    ]
    exact = {
        (r["task"], r["variant"].split("/")[0], r["n_objects"], r["seed"]): r["cost"]
        for r in rows
        if r["sweep"] == "symbolic" and r["variant"].endswith("/exact") and r["success"]
    }
    for task, variant, n, group, ok in _groups(rows, "symbolic"):
        ratios = [
            r["cost"] / exact[key]
            for r in ok
            if (key := (task, variant.split("/")[0], n, r["seed"])) in exact and exact[key] > 0
        ]
        lines.append(
            f"| {task} | {variant} | {n} | {len(group)} | {len(ok)}/{len(group)} | "
            f"{_median([r['nodes_expanded'] for r in group]):.0f} ({max(r['nodes_expanded'] for r in group)}) | "
            f"{_median([r['symbolic_time'] for r in ok]):.3f} | "
            f"{_mean(ratios):.4f} |"
        )
    return "\n".join(lines)


def render(directory: Path) -> str:
    """summary.md and scaling.png (time and expansions against N, log scale) from results.jsonl."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = benchmark.load_results(directory)
    figure, (time_axis, expansion_axis) = plt.subplots(1, 2, figsize=(11, 4.2))
    series: dict[tuple[str, str, str], list[tuple[int, list[dict], list[dict]]]] = {}
    for sweep in SWEEPS:
        for task, variant, n, group, ok in _groups(rows, sweep):
            series.setdefault((sweep, task, variant), []).append((n, group, ok))
    for (sweep, task, variant), points in series.items():
        ns = [n for n, _, _ in points]
        label = f"{task} {variant}" + (" (level 1 only)" if sweep == "symbolic" else "")
        expansion_axis.plot(
            ns,
            [_median([r["nodes_expanded"] for r in group]) for _, group, _ in points],
            "o-" if sweep == "full" else ".--",
            label=label,
        )
        if sweep == "full":
            for level, style in (
                ("planning_time", "o-"),
                ("symbolic_time", "s:"),
                ("switch_time", "^:"),
                ("path_time", "v:"),
            ):
                time_axis.plot(
                    ns,
                    [_median([r[level] for r in ok]) for _, _, ok in points],
                    style,
                    label=f"{task} {variant}: {level.replace('_time', '')}",
                )
    expansion_axis.plot(
        list(BEFORE_EXPANSIONS), list(BEFORE_EXPANSIONS.values()), "kx-", label="sorting R-LGP before (issue 10)"
    )
    for axis, title in ((time_axis, "planning time, median of solved (s)"), (expansion_axis, "expansions, median")):
        axis.set_yscale("log")
        axis.set_xlabel("objects N")
        axis.set_title(title, fontsize=10)
        axis.grid(True, which="both", alpha=0.3)
        if axis.lines:
            axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(directory / "scaling.png", dpi=120)
    plt.close(figure)
    text = (
        f"# Scaling benchmark\n\n{len(rows)} runs. Full: verified plans (plan_check). Symbolic: level 1 alone, "
        f"no geometry.\n\n## Full planner\n\n{full_table(rows)}\n\n## Level 1 alone\n\n{symbolic_table(rows)}\n\n"
        f"![time and expansions against N](scaling.png)\n\n## Failed runs\n\n"
        f"{benchmark.failure_table(rows, FAILURE_COLUMNS)}\n"
    )
    (directory / "summary.md").write_text(text)
    return text


def main(argv: list[str] | None = None) -> int:
    from .paths import config_dir

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["sorting"], choices=SCALED_TASKS)
    parser.add_argument("--n-min", type=int, default=2)
    parser.add_argument("--n-max", type=int, default=8)
    parser.add_argument("--seeds", type=int, default=10, help="seeds per task and N")
    parser.add_argument("--seed0", type=int, default=0)
    parser.add_argument("--sweeps", nargs="+", default=list(SWEEPS), choices=SWEEPS)
    parser.add_argument("--variants", nargs="+", default=["R-LGP"], choices=list(benchmark.VARIANTS))
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--budget", type=float, default=60.0, help="planning time budget per full run (s)")
    parser.add_argument(
        "--hard-limit",
        type=float,
        default=0.0,
        help="seconds to wait for one full run before recording a timeout (0: 2 x budget + 120)",
    )
    parser.add_argument("--symbolic-budget", type=int, default=50000, help="node budget of each level-1-only run")
    parser.add_argument(
        "--weights",
        type=float,
        nargs="*",
        default=[1.5],
        help="search weights the level-1-only sweep runs besides the default and exact modes",
    )
    parser.add_argument("--robot", default=str(config_dir() / "robots" / "hsrb.yaml"))
    parser.add_argument("--out", default="out/bench_scaling")
    parser.add_argument("--render", metavar="DIR", help="only re-render the report from DIR/results.jsonl")
    args = parser.parse_args(argv)
    if args.render:
        print(render(Path(args.render)))
        return 0
    if not 1 <= args.n_min <= args.n_max:
        parser.error(f"need 1 <= --n-min <= --n-max, got {args.n_min} and {args.n_max}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = out / "results.jsonl"
    results.write_text("")
    count = 0

    def emit(row: dict) -> None:
        nonlocal count
        count += 1
        with results.open("a") as stream:
            stream.write(json.dumps(row) + "\n")
        print(
            f"[{count:4d}] {'ok  ' if row['success'] else 'FAIL'} {row['sweep']:8s} {row['task']:14s} "
            f"N {row['n_objects']} seed {row['seed']:3d} {row['variant']:18s} {row['planning_time']:8.3f} s "
            f"{row['nodes_expanded']:7d} exp  {row['failure'][:80]}",
            flush=True,
        )

    if "symbolic" in args.sweeps:
        symbolic_sweep(args, emit)
    if "full" in args.sweeps:
        full_sweep(args, emit)
    print(render(out))
    return 0 if count else 1


if __name__ == "__main__":
    sys.exit(main())
