"""The benchmark suite's machinery: every run is recorded (failures too), outputs are consistent, re-rendering
is deterministic. Budgets are tiny here: this checks the suite, not the planner."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

from rlgp_bringup_scripts import bench_scaling, benchmark
from rlgp_core import scenes

REPO = Path(__file__).resolve().parents[1]


def run_benchmark(out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rlgp_bringup_scripts.benchmark", "--out", str(out), *extra],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=REPO,
    )


def test_a_small_run_writes_every_output_with_consistent_counts_and_rerenders_identically(tmp_path):
    out = tmp_path / "bench"
    done = run_benchmark(out, "--runs", "1", "--workers", "2", "--budget", "3")
    assert done.returncode == 0, done.stderr[-3000:]
    rows = benchmark.load_results(out)
    assert len(rows) == 3 * 3  # tasks x variants x seeds, none dropped
    assert {(r["task"], r["variant"]) for r in rows} == {(t, v) for t in benchmark.TASKS for v in benchmark.VARIANTS}
    assert all(set(r) == set(benchmark.RESULT_FIELDS) for r in rows)
    assert all(r["success"] or r["failure"] for r in rows)  # a failure always says why
    summary = (out / "summary.md").read_text()
    assert (out / "benchmark.png").stat().st_size > 10_000
    for task in benchmark.TASKS:
        for variant in benchmark.VARIANTS:
            assert f"| {task} | {variant} | 1 |" in summary
    failures = [r for r in rows if not r["success"]]
    assert summary.count("\n| ") - 2 * (len(failures) > 0) - 1 >= len(failures)  # header rows aside
    # every failure falls in one category, and the category table counts each group's failures
    assert all(benchmark.failure_category(r) in benchmark.FAILURE_CATEGORIES for r in failures)
    for task, variant in {(r["task"], r["variant"]) for r in failures}:
        lost = [r for r in failures if (r["task"], r["variant"]) == (task, variant)]
        assert f"| {task} | {variant} | 1 | {len(lost)} | " in summary
    benchmark.render(out)
    assert (out / "summary.md").read_text() == summary


def test_a_report_without_failures_says_so_once(tmp_path):
    rows = [
        asdict(benchmark.RunResult(task, 0, "R-LGP", success=True, planning_time=1.0, num_steps=4))
        for task in ("sorting", "pick_and_place")
    ]
    (tmp_path / "results.jsonl").write_text("".join(json.dumps(row) + "\n" for row in rows))
    summary = benchmark.render(tmp_path)
    assert summary.count("No failed runs.") == 1 and "| category |" not in summary


def test_runs_that_raise_or_time_out_are_recorded_as_failures(tmp_path):
    out = tmp_path / "bench"
    done = run_benchmark(
        out,
        "--runs",
        "2",
        "--tasks",
        "pick_and_place",
        "--variants",
        "LGP",
        "--workers",
        "1",
        "--budget",
        "20",
        "--hard-limit",
        "0.5",
    )
    assert done.returncode == 0, done.stderr[-3000:]
    rows = benchmark.load_results(out)
    assert len(rows) == 2 and not any(r["success"] for r in rows)
    assert any(r["failure"].startswith("timeout") for r in rows)
    assert all(benchmark.failure_category(r) == "budget" for r in rows if r["failure"].startswith("timeout"))
    # a run that raises inside the worker: an unknown task kind
    benchmark._worker_init(str(REPO / "ros_ws/src/rlgp_description/config/robots/hsrb.yaml"), str(tmp_path), 1.0)
    row = benchmark.run_one("no_such_task", 0, "LGP")
    assert not row["success"] and "no_such_task" in row["failure"]
    assert benchmark.failure_category(row) == "crash"
    json.dumps(row)  # rows stay serialisable


@pytest.mark.parametrize(
    ("row", "category"),
    [
        # the planner's messages (lgp.py), as the study's baseline rows hold them
        (
            {
                "failure": "time budget of 30.0 s used up after 11 replans; last failure: full-path optimisation: "
                "phase 5 (-> place box3 -> table2): the time budget ran out"
            },
            "budget",
        ),
        (
            {
                "failure": "no feasible action sequence (exhausted) after 6 replans; last failure: full-path "
                "optimisation: phase 1 (-> place box3 -> table2): IPOPT Infeasible_Problem_Detected, constraint "
                "violation 0.062"
            },
            "level 3",
        ),
        (
            {
                "failure": "no feasible action sequence (exhausted) after 2 replans; last failure: switch 8 (grasp "
                "box_green3) is infeasible: switch 8 (grasp box_green3), top grasp: IPOPT Infeasible_Problem_Detected"
            },
            "level 2",
        ),
        ({"failure": "every action sequence has an unreachable step (infinite heuristic cost)"}, "level 1"),
        ({"failure": "task not understood: world 'w': unknown object 'box9'"}, "level 1"),
        # a plan came back: plan_check's problems, or the simulator's
        (
            {
                "failure": "robot link 'base_link' comes within 0.0040 m short of half its margin of 'table1' "
                "at t = 3.10 s",
                "num_steps": 8,
            },
            "not verified",
        ),
        ({"failure": "2 furniture contact events in simulation", "num_steps": 8, "executed": True}, "execution"),
        ({"failure": "worker crashed: BrokenProcessPool()"}, "crash"),
        ({"failure": "", "success": True}, ""),
    ],
)
def test_failure_categories_follow_the_level_that_stopped_the_run(row, category):
    assert benchmark.failure_category({"success": False, "num_steps": 0, "executed": False, **row}) == category


def test_the_scaling_benchmark_records_both_sweeps_and_rerenders_identically(tmp_path):
    out = tmp_path / "scaling"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "rlgp_bringup_scripts.bench_scaling",
            "--out",
            str(out),
            "--n-min",
            "2",
            "--n-max",
            "3",
            "--seeds",
            "1",
            "--budget",
            "5",
            "--workers",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=REPO,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    rows = benchmark.load_results(out)
    symbolic = [r for r in rows if r["sweep"] == "symbolic"]
    full = [r for r in rows if r["sweep"] == "full"]
    assert len(symbolic) == 2 * 2 * 3 and len(full) == 2  # N x providers x modes; N x 1 variant
    assert all(r["success"] or r["failure"] for r in rows)
    assert all(r["minimal_steps"] == 2 * r["n_objects"] for r in rows)
    for r in symbolic:
        assert r["success"] and r["num_steps"] == r["minimal_steps"]
        if r["variant"].startswith("none/"):
            # with free moves the bound is exact: the search walks straight to the goal, one expansion per action
            assert r["nodes_expanded"] == r["num_steps"]
    summary = (out / "summary.md").read_text()
    assert (out / "scaling.png").stat().st_size > 10_000
    assert "| sorting | R-LGP | 2 | 1 |" in summary and "| sorting | euclidean/exact | 3 | 1 |" in summary
    bench_scaling.render(out)
    assert (out / "summary.md").read_text() == summary


def test_minimal_action_counts_follow_the_goal():
    from rlgp_planner.lgp import problem_for_world
    from rlgp_planner.pddl_model import load_domain

    domain = load_domain(REPO / "ros_ws/src/rlgp_description/config/tasks/domain.pddl")
    for n in (1, 2, 3):  # take_knob, open_drawer, a pick and a drop per object, take_knob, close_drawer
        world = bench_scaling.scaled_world("table_clearing", n, 4)
        assert bench_scaling.minimal_actions(problem_for_world(world, domain)) == 2 * n + 4
    world = bench_scaling.scaled_world("sorting", 7, 4)
    assert len(world.trays()) == 4 and bench_scaling.minimal_actions(problem_for_world(world, domain)) == 14


def test_resume_keeps_the_finished_rows_and_runs_only_the_missing_ones(tmp_path):
    """A study stopped halfway (one row written, the next cut off mid-line) goes on with --resume: the finished row
    is kept as it was, the cut-off run is made again, and nothing runs twice."""
    out = tmp_path / "bench"
    options = ("--runs", "2", "--tasks", "pick_and_place", "--variants", "LGP", "--workers", "1", "--budget", "3")
    done = run_benchmark(out, *options)
    assert done.returncode == 0, done.stderr[-3000:]
    first, second = benchmark.load_results(out)
    kept = dict(first, failure="kept from the first run")  # marks the row: a re-run would not say this
    (out / "results.jsonl").write_text(json.dumps(kept) + "\n" + json.dumps(second)[:40])
    done = run_benchmark(out, *options, "--resume")
    assert done.returncode == 0, done.stderr[-3000:]
    assert "resuming: 1 rows already" in done.stdout
    rows = benchmark.load_results(out)
    assert [(r["task"], r["seed"], r["variant"]) for r in rows] == [
        ("pick_and_place", 0, "LGP"),
        ("pick_and_place", 1, "LGP"),
    ]
    assert rows[0] == kept and rows[1]["failure"] != "kept from the first run"
    # without --resume the file starts over
    done = run_benchmark(out, *options)
    assert [r["failure"] for r in benchmark.load_results(out)].count("kept from the first run") == 0


def test_resume_keeps_rows_an_earlier_version_wrote_and_counts_what_it_leaves_out(tmp_path):
    """Rows written before the clearance and execution fields existed are kept, with those fields at their defaults
    (the 2026-12-12 study's rows were dropped by the first --resume); a line of another kind and a cut-off line are
    left out and counted."""
    old_fields = benchmark.RESULT_FIELDS[: benchmark.RESULT_FIELDS.index("plan_min_clearance")]
    old_row = asdict(benchmark.RunResult("sorting", 7, "LGP"))
    old_row = {field: old_row[field] for field in old_fields} | {"success": True, "planning_time": 4.5}
    foreign = dict(old_row, sweep="symbolic")
    results = tmp_path / "results.jsonl"
    results.write_text("\n".join([json.dumps(old_row), json.dumps(foreign), "", json.dumps(old_row)[:30]]) + "\n")
    rows, left_out = benchmark.resumed_rows(results)
    assert left_out == 2
    assert len(rows) == 1 and set(rows[0]) == set(benchmark.RESULT_FIELDS)
    assert rows[0]["success"] and rows[0]["planning_time"] == 4.5 and rows[0]["seed"] == 7
    assert not rows[0]["executed"] and rows[0]["contact_events"] == 0 and math.isnan(rows[0]["plan_min_clearance"])
    assert benchmark.resumed_rows(tmp_path / "absent.jsonl") == ([], 0)


TIMINGS = ("planning_time", "symbolic_time", "switch_time", "path_time", "wall_time", "graph_build_time")


def test_the_ray_backend_gives_the_process_pool_s_rows_on_a_local_instance(tmp_path):
    """The same jobs as Ray tasks on a local 2-CPU instance: the same rows, field by field, timings aside."""
    pytest.importorskip("ray")
    options = ("--runs", "2", "--tasks", "pick_and_place", "--variants", "R-LGP", "--workers", "2", "--budget", "60")
    rows = {}
    for backend in ("process", "ray"):
        done = run_benchmark(tmp_path / backend, *options, "--backend", backend)
        assert done.returncode == 0, done.stderr[-3000:]
        rows[backend] = benchmark.load_results(tmp_path / backend)
    assert len(rows["ray"]) == len(rows["process"]) == 2
    assert all(row["success"] for row in rows["process"]), [row["failure"] for row in rows["process"]]
    for pool_row, ray_row in zip(rows["process"], rows["ray"]):
        for field in benchmark.RESULT_FIELDS:
            if field in TIMINGS:
                continue
            if isinstance(pool_row[field], float):
                assert ray_row[field] == pytest.approx(pool_row[field], rel=1e-9, nan_ok=True), field
            else:
                assert ray_row[field] == pool_row[field], field


def test_robot_is_a_config_file_or_a_packaged_name_and_the_pr2_has_its_own_pick_and_place_scenes(capsys):
    with pytest.raises(SystemExit) as stopped:
        benchmark.main(["--robot", "no_such_robot", "--runs", "1"])
    assert stopped.value.code == 2
    assert "no_such_robot: no such file, nor a packaged robot config" in capsys.readouterr().err
    assert benchmark.ROBOT_SCENES[("pr2", "pick_and_place")] in scenes.GENERATORS
