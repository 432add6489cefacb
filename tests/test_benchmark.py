"""The benchmark suite's machinery: every run is recorded (failures too), outputs are consistent, re-rendering
is deterministic. Budgets are tiny here: this checks the suite, not the planner."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from rlgp_bringup_scripts import benchmark

REPO = Path(__file__).resolve().parents[1]


def run_benchmark(out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rlgp_bringup_scripts.benchmark", "--out", str(out), *extra],
                          capture_output=True, text=True, timeout=600, cwd=REPO)


def test_a_small_run_writes_every_output_with_consistent_counts_and_rerenders_identically(tmp_path):
    out = tmp_path / "bench"
    done = run_benchmark(out, "--runs", "1", "--workers", "2", "--budget", "3")
    assert done.returncode == 0, done.stderr[-3000:]
    rows = benchmark.load_results(out)
    assert len(rows) == 3 * 3                                     # tasks x variants x seeds, none dropped
    assert {(r["task"], r["variant"]) for r in rows} == {(t, v) for t in benchmark.TASKS for v in benchmark.VARIANTS}
    assert all(set(r) == set(benchmark.RESULT_FIELDS) for r in rows)
    assert all(r["success"] or r["failure"] for r in rows)        # a failure always says why
    summary = (out / "summary.md").read_text()
    assert (out / "benchmark.png").stat().st_size > 10_000
    for task in benchmark.TASKS:
        for variant in benchmark.VARIANTS:
            assert f"| {task} | {variant} | 1 |" in summary
    failures = [r for r in rows if not r["success"]]
    assert summary.count("\n| ") - 2 * (len(failures) > 0) - 1 >= len(failures)   # header rows aside
    benchmark.render(out)
    assert (out / "summary.md").read_text() == summary


def test_runs_that_raise_or_time_out_are_recorded_as_failures(tmp_path):
    out = tmp_path / "bench"
    done = run_benchmark(out, "--runs", "2", "--tasks", "pick_and_place", "--variants", "LGP", "--workers", "1",
                         "--budget", "20", "--hard-limit", "0.5")
    assert done.returncode == 0, done.stderr[-3000:]
    rows = benchmark.load_results(out)
    assert len(rows) == 2 and not any(r["success"] for r in rows)
    assert any(r["failure"].startswith("timeout") for r in rows)
    # a run that raises inside the worker: an unknown task kind
    benchmark._worker_init(str(REPO / "rlgp_bringup_scripts/config/robots/hsrb.yaml"), str(tmp_path), 1.0)
    row = benchmark.run_one("no_such_task", 0, "LGP")
    assert not row["success"] and "no_such_task" in row["failure"]
    json.dumps(row)                                              # rows stay serialisable
