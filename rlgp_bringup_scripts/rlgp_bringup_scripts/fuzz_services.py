"""Fuzzer of the reachability service over DDS: malformed and valid requests mixed, from a client in this process.

    python -m rlgp_bringup_scripts.fuzz_services --requests 10000 [--seed 0] [--n-nodes 60] [--planner]

It starts the service node as a process of its own (under a namespace of its own, in the caller's ROS_DOMAIN_ID),
asks every valid request of its set once for a baseline, then sends --requests requests drawn at random: NaN, inf,
huge and out-of-workspace points; empty, mismatched and oversize batches; world files that are missing, a directory,
a FIFO, binary, not UTF-8, oversize, an alias bomb, nested without end, plain text, outside the allow-list; and the
valid requests again. With --planner, a planner node joins (it uses the fuzzed service) and gets malformed plan
goals too: the bad world files, binary task files, NaN, negative and infinite budgets, unknown heuristics.
Reported, and a non-zero exit on any: crashes (the process ended), hangs (no answer in 10 s),
wrong answers (a valid request answered otherwise than at the start), success=true on invalid input, failures
without a message.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import rclpy
from geometry_msgs.msg import Point
from rclpy.executors import SingleThreadedExecutor

from rlgp_core.world import World, load_world
from rlgp_interfaces.srv import GetWaypoints, GraphStats, HeuristicCost, HeuristicCostBatch, LoadWorld
from rlgp_planner.ros_commander import PlannerCommander

from .paths import config_dir

ANSWER_TIMEOUT = 10.0  # s: a request unanswered for longer is a hang
START_TIMEOUT = 120.0  # s for the service to build its graph and come up
MAX_BATCH_PAIRS = 200  # the service's max_batch_pairs in the fuzz run
PROGRESS_EVERY = 1000  # requests between progress lines on stderr
MAX_HANGS = 20  # a node this stuck answers nothing more: the run ends instead of waiting out every request


class ServiceProcess:
    """A node started with `python -m <module> --ros-args ...` under its own namespace, its output in a log file."""

    def __init__(self, module: str, parameters: dict[str, Any], log_file: Path, namespace: str):
        self.namespace, self.log_file = namespace, log_file
        arguments = [f"{name}:={value}" for name, value in parameters.items()]
        command = [sys.executable, "-m", module, "--ros-args", "-r", f"__ns:={namespace}"]
        for argument in arguments:
            command += ["-p", argument]
        self._log = log_file.open("w")
        self.process = subprocess.Popen(
            command, stdout=self._log, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"}
        )

    def alive(self) -> bool:
        return self.process.poll() is None

    def output(self) -> str:
        return self.log_file.read_text(errors="replace")

    def stop(self, timeout: float = 60.0) -> int | None:
        """Ctrl-C, as an operator stops it; the exit code, None if it did not end in time (it is killed then)."""
        if self.alive():
            self.process.send_signal(signal.SIGINT)
        try:
            code = self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            code = None
        self._log.close()
        return code


class Caller:
    """Blocking service calls from one rclpy node; None when no answer came within the timeout."""

    def __init__(self, name: str):
        self._owns_context = not rclpy.ok()
        if self._owns_context:
            rclpy.init()
        self.node = rclpy.create_node(name)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._clients: dict[str, Any] = {}

    def client(self, kind, service: str):
        if service not in self._clients:
            self._clients[service] = self.node.create_client(kind, service)
        return self._clients[service]

    def wait_for(self, kind, service: str, timeout: float) -> bool:
        return self.client(kind, service).wait_for_service(timeout_sec=timeout)

    def call(self, kind, service: str, request, timeout: float = ANSWER_TIMEOUT):
        client = self.client(kind, service)
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            client.remove_pending_request(future)
            return None
        return future.result()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        if self._owns_context and rclpy.ok():  # Ctrl-C may have shut the context down already
            rclpy.shutdown()


def point(xyz) -> Point:
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def valid_pairs(world: World) -> list[tuple[list[float], list[float]]]:
    """Object to object and object to tray: the queries a plan of this world asks."""
    objects = [body.X_WB[:3, 3].tolist() for body in world.objects()]
    tray = world.trays()[0]
    above_tray = tray.X_WB[:3, 3].tolist()
    above_tray[2] = world.surface_height(tray.name) + 0.1
    return [(objects[0], above_tray), (objects[1], objects[0]), (objects[0], objects[1]), (objects[2], above_tray)]


def bad_world_files(directory: Path, world_file: Path) -> dict[str, str]:
    """name -> path of a world file load_world must refuse; all inside `directory` (allowed) unless named outside."""
    directory.mkdir(parents=True, exist_ok=True)
    text = world_file.read_text()
    files: dict[str, Path | str] = {"missing": directory / "missing.yaml", "directory": directory}
    fifo = directory / "world.fifo"
    os.mkfifo(fifo)
    files["fifo"] = fifo
    (directory / "binary.yaml").write_bytes(bytes(range(256)) * 64)
    files["binary"] = directory / "binary.yaml"
    (directory / "latin1.yaml").write_bytes(text.replace("pick_and_place", "pick_\xe9_place").encode("latin-1"))
    files["not_utf8"] = directory / "latin1.yaml"
    (directory / "huge.yaml").write_text(text + "# padding\n" * 300_000)
    files["huge"] = directory / "huge.yaml"
    bomb = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    bomb += [f"a{k}: &a{k} [{', '.join([f'*a{k - 1}'] * 10)}]" for k in range(1, 9)]
    (directory / "bomb.yaml").write_text("\n".join(bomb) + "\n")
    files["alias_bomb"] = directory / "bomb.yaml"
    (directory / "deep.yaml").write_text("[" * 50_000)
    files["deep"] = directory / "deep.yaml"
    (directory / "notes.txt").write_text("root:x:0:0:fuzz-secret:/root:/bin/bash\n")
    files["plain_text"] = directory / "notes.txt"
    files["outside_allow_list"] = Path("/etc/hostname")
    files["outside_via_dotdot"] = directory / ".." / ".." / "etc" / "hostname"
    files["nul_in_path"] = f"{directory}/a\0b.yaml"
    files["long_path"] = "/" + "x" * 100_000
    files["empty"] = ""
    return {name: str(path) for name, path in files.items()}


BAD_NUMBERS = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e20, 50.0, -50.0]


@dataclass
class Tally:
    sent: Counter = field(default_factory=Counter)
    crashes: int = 0
    hangs: list[str] = field(default_factory=list)
    wrong: list[str] = field(default_factory=list)
    accepted_invalid: list[str] = field(default_factory=list)
    no_message: list[str] = field(default_factory=list)
    slowest: float = 0.0
    slowest_kind: str = ""

    def answered(self, label: str, seconds: float) -> None:
        self.sent[label] += 1
        if seconds > self.slowest:
            self.slowest, self.slowest_kind = seconds, label

    def faults(self) -> int:
        return self.crashes + len(self.hangs) + len(self.wrong) + len(self.accepted_invalid) + len(self.no_message)

    def summary(self) -> dict:
        return {
            "requests": sum(self.sent.values()),
            "by_kind": dict(sorted(self.sent.items())),
            "crashes": self.crashes,
            "hangs": len(self.hangs),
            "wrong_answers": len(self.wrong),
            "success_on_invalid": len(self.accepted_invalid),
            "failures_without_message": len(self.no_message),
            "slowest_answer_s": round(self.slowest, 3),
            "slowest_kind": self.slowest_kind,
            "examples": (self.hangs + self.wrong + self.accepted_invalid + self.no_message)[:10],
        }


BAD_GOALS: dict[str, dict[str, Any]] = {
    "nan_budget": dict(time_budget=math.nan),
    "negative_budget": dict(time_budget=-1.0),
    "infinite_budget": dict(time_budget=math.inf),
    "unknown_heuristic": dict(heuristic="dijkstra"),
}


class Fuzzer:
    def __init__(
        self,
        caller: Caller,
        prefix: str,
        world: World,
        bad_files: dict[str, str],
        seed: int,
        commander: PlannerCommander | None = None,
        world_file: str = "",
    ):
        self.caller, self.prefix, self.rng = caller, prefix, np.random.default_rng(seed)
        self.commander, self.world_file = commander, world_file
        self.pairs, self.bad_files, self.world_name = valid_pairs(world), bad_files, world.name
        self.tally = Tally()
        self.baseline: dict[str, Any] = {}

    def ask(self, label: str, kind, name: str, request):
        started = time.perf_counter()
        answer = self.caller.call(kind, f"{self.prefix}/{name}", request)
        self.tally.answered(label, time.perf_counter() - started)
        if answer is None:
            self.tally.hangs.append(f"{label}: no answer in {ANSWER_TIMEOUT:g} s")
        return answer

    def refused(self, label: str, answer, what: str) -> None:
        if answer is None:
            return
        if answer.success:
            self.tally.accepted_invalid.append(f"{label}: success=true for {what}")
        elif not answer.message:
            self.tally.no_message.append(f"{label}: failed without a message for {what}")

    # ----- valid requests: answered as at the start
    def single(self, index: int):
        a, b = self.pairs[index]
        answer = self.ask(
            "valid_single", HeuristicCost, "heuristic_cost", HeuristicCost.Request(start=point(a), goal=point(b))
        )
        return None if answer is None else (answer.success, answer.cost)

    def waypoints(self, index: int):
        a, b = self.pairs[index]
        answer = self.ask(
            "valid_waypoints", GetWaypoints, "get_waypoints", GetWaypoints.Request(start=point(a), goal=point(b))
        )
        return (
            None
            if answer is None
            else (answer.success, answer.cost, [list(p.positions) for p in answer.waypoints.points])
        )

    def batch(self):
        answer = self.ask(
            "valid_batch",
            HeuristicCostBatch,
            "heuristic_cost_batch",
            HeuristicCostBatch.Request(
                starts=[point(a) for a, _ in self.pairs], goals=[point(b) for _, b in self.pairs]
            ),
        )
        return None if answer is None else (answer.success, list(answer.costs))

    def stats(self):
        answer = self.ask("graph_stats", GraphStats, "graph_stats", GraphStats.Request())
        return None if answer is None else (answer.success, answer.world)

    def valid(self) -> dict[str, Callable[[], Any]]:
        checks: dict[str, Callable[[], Any]] = {
            f"single_{k}": functools.partial(self.single, k) for k in range(len(self.pairs))
        }
        checks.update({f"waypoints_{k}": functools.partial(self.waypoints, k) for k in range(len(self.pairs))})
        checks.update(batch=self.batch, stats=self.stats)
        return checks

    def take_baseline(self) -> None:
        for name, check in self.valid().items():
            answer = check()
            if answer is None or not answer[0]:
                raise SystemExit(f"fuzz_services: the valid request {name} failed before fuzzing: {answer}")
            self.baseline[name] = answer

    def check_valid(self) -> None:
        name, check = list(self.valid().items())[self.rng.integers(len(self.baseline))]
        answer = check()
        if answer is not None and answer != self.baseline[name]:
            self.tally.wrong.append(f"{name}: {str(answer)[:200]} (at the start: {str(self.baseline[name])[:200]})")

    # ----- invalid requests: refused with a message
    def bad_point(self) -> list[float]:
        xyz = list(self.pairs[self.rng.integers(len(self.pairs))][0])
        xyz[self.rng.integers(3)] = float(self.rng.choice(BAD_NUMBERS))
        return xyz

    def bad_single(self) -> None:
        a, b = self.bad_point(), list(self.pairs[0][1])
        if self.rng.random() < 0.5:
            a, b = b, a
        answer = self.ask(
            "bad_single", HeuristicCost, "heuristic_cost", HeuristicCost.Request(start=point(a), goal=point(b))
        )
        self.refused("bad_single", answer, f"{a} -> {b}")

    def bad_waypoints(self) -> None:
        a = self.bad_point()
        answer = self.ask(
            "bad_waypoints",
            GetWaypoints,
            "get_waypoints",
            GetWaypoints.Request(start=point(a), goal=point(self.pairs[0][1])),
        )
        self.refused("bad_waypoints", answer, f"{a}")

    def bad_batch(self) -> None:
        shape = self.rng.choice(["mismatched", "oversize", "mixed"])
        good = [point(a) for a, _ in self.pairs]
        if shape == "mismatched":
            request = HeuristicCostBatch.Request(starts=good, goals=good[:-1])
        elif shape == "oversize":
            many = [good[0]] * (MAX_BATCH_PAIRS + 1 + int(self.rng.integers(5000)))
            request = HeuristicCostBatch.Request(starts=many, goals=many)
        else:
            request = HeuristicCostBatch.Request(
                starts=good + [point(self.bad_point())], goals=[point(b) for _, b in self.pairs] + [good[0]]
            )
        answer = self.ask(f"bad_batch_{shape}", HeuristicCostBatch, "heuristic_cost_batch", request)
        self.refused(f"bad_batch_{shape}", answer, f"a {shape} batch")
        if (
            answer is not None
            and shape == "mixed"
            and (len(answer.reachable) != len(request.starts) or answer.reachable[-1] or not answer.messages[-1])
        ):
            self.tally.wrong.append("bad_batch_mixed: the bad pair is not the one refused, or has no message")

    def empty_batch(self) -> None:
        answer = self.ask("empty_batch", HeuristicCostBatch, "heuristic_cost_batch", HeuristicCostBatch.Request())
        if answer is not None and not (answer.success and len(answer.costs) == 0):
            self.tally.wrong.append(f"empty_batch: {answer.success}, {answer.message!r}, {len(answer.costs)} costs")

    def bad_world(self) -> None:
        name = list(self.bad_files)[self.rng.integers(len(self.bad_files))]
        answer = self.ask(
            f"load_world_{name}",
            LoadWorld,
            "load_world",
            LoadWorld.Request(world_file=self.bad_files[name], rebuild=bool(self.rng.random() < 0.2)),
        )
        self.refused(f"load_world_{name}", answer, f"world file {name}")
        if answer is not None and len(answer.message) > 1000:
            self.tally.wrong.append(f"load_world_{name}: a message of {len(answer.message)} characters")
        if answer is not None and "fuzz-secret" in answer.message:
            self.tally.wrong.append(f"load_world_{name}: the message carries the file's content")

    def bad_goal(self) -> None:
        """A plan goal the planner must refuse: a bad world or task file, or a bad budget or heuristic."""
        files = list(self.bad_files)
        choice = list(BAD_GOALS) + [f"world_{name}" for name in files] + [f"task_{name}" for name in files]
        name = choice[self.rng.integers(len(choice))]
        goal: dict[str, Any]
        if name in BAD_GOALS:
            goal = {"world_file": self.world_file, "heuristic": "none", **BAD_GOALS[name]}
        elif name.startswith("world_"):
            goal = dict(world_file=self.bad_files[name[len("world_") :]], heuristic="none")
        else:
            goal = dict(world_file=self.world_file, heuristic="none", task_file=self.bad_files[name[len("task_") :]])
        if name == "task_empty":
            return  # an empty task_file means the world's own goal: a valid goal
        label = f"plan_goal_{name}"
        if self.commander is None:  # run() asks for bad goals only with a commander
            raise RuntimeError("bad_goal: no planner commander")
        started = time.perf_counter()
        answer = self.commander.plan(**goal, timeout=ANSWER_TIMEOUT)
        elapsed = time.perf_counter() - started
        self.tally.answered(label, elapsed)
        if elapsed >= ANSWER_TIMEOUT:  # the commander fabricates a failed result when none came
            self.tally.hangs.append(f"{label}: no result in {ANSWER_TIMEOUT:g} s")
        else:
            self.refused(label, answer, f"plan goal {name}")

    def run(self, requests: int, alive: Callable[[], bool]) -> None:
        kinds = [
            (self.check_valid, 0.3),
            (self.bad_single, 0.2),
            (self.bad_waypoints, 0.1),
            (self.bad_batch, 0.1),
            (self.empty_batch, 0.05),
            (self.bad_world, 0.25),
        ]
        if self.commander is not None:
            kinds.append((self.bad_goal, 0.1))
        actions, weights = zip(*kinds)
        started, reported = time.perf_counter(), 0
        while (sent := sum(self.tally.sent.values())) < requests:
            if sent >= reported + PROGRESS_EVERY:
                reported = sent
                print(
                    f"fuzz_services: {sent} requests, {self.tally.faults()} faults, "
                    f"{time.perf_counter() - started:.0f} s",
                    file=sys.stderr,
                    flush=True,
                )
            actions[self.rng.choice(len(actions), p=np.asarray(weights) / sum(weights))]()
            if not alive():
                self.tally.crashes += 1
                break
            if len(self.tally.hangs) >= MAX_HANGS:
                break
        if alive():
            for name in self.baseline:  # every valid request once more at the end
                self.check_valid_named(name)

    def check_valid_named(self, name: str) -> None:
        answer = self.valid()[name]()
        if answer is not None and answer != self.baseline[name]:
            self.tally.wrong.append(f"{name} at the end: {str(answer)[:200]}")


def fuzz(requests: int, seed: int, n_nodes: int, work_dir: Path, with_planner: bool = False) -> dict:
    world_file = config_dir() / "worlds" / "pick_and_place.yaml"
    world = load_world(world_file)
    bad_dir = work_dir / "worlds"
    bad_files = bad_world_files(bad_dir, world_file)
    namespace = f"/fuzz_{os.getpid()}"
    service = ServiceProcess(
        "rlgp_reachability_srv.service_node",
        {
            "robot_config": config_dir() / "robots" / "hsrb.yaml",
            "world_file": world_file,
            "cache_dir": work_dir / "cache",
            "n_nodes": n_nodes,
            "max_batch_pairs": MAX_BATCH_PAIRS,
            "world_dirs": f"[{bad_dir}]",
        },
        work_dir / "service.log",
        namespace,
    )
    nodes = {"service": service}
    if with_planner:
        nodes["planner"] = ServiceProcess("rlgp_planner.planner_node", {}, work_dir / "planner.log", namespace)
    caller = Caller(f"fuzz_client_{os.getpid()}")
    commander = (
        PlannerCommander(f"fuzz_commander_{os.getpid()}", plan_action=f"{namespace}/planner/plan_task")
        if with_planner
        else None
    )
    prefix = f"{namespace}/reachability_service"
    try:
        if not caller.wait_for(GraphStats, f"{prefix}/graph_stats", START_TIMEOUT):
            raise SystemExit(f"fuzz_services: the service did not come up:\n{service.output()[-3000:]}")
        if commander is not None and not commander.wait_until_ready(START_TIMEOUT):
            raise SystemExit(f"fuzz_services: the planner did not come up:\n{nodes['planner'].output()[-3000:]}")
        fuzzer = Fuzzer(caller, prefix, world, bad_files, seed, commander, str(world_file))
        fuzzer.take_baseline()
        started = time.perf_counter()
        interrupted = False
        try:
            fuzzer.run(requests, lambda: all(node.alive() for node in nodes.values()))
        except KeyboardInterrupt:  # Ctrl-C: the figures so far
            interrupted = True
        elapsed = time.perf_counter() - started
    finally:
        codes = {name: node.stop() for name, node in reversed(nodes.items())}
        if commander is not None:
            commander.destroy()
        caller.close()
    summary = fuzzer.tally.summary()
    summary.update(seconds=round(elapsed, 1), exit_codes=codes, interrupted=interrupted)
    # a node crashed during the run, or its stop was not the clean Ctrl-C exit
    crashed = {
        name: node.output()[-2000:] for name, node in nodes.items() if codes[name] != 0 or "Traceback" in node.output()
    }
    summary["crashes"] = max(fuzzer.tally.crashes, len(crashed))
    if crashed:
        summary["log_tails"] = crashed
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--requests", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-nodes", type=int, default=60, help="graph size of the fuzzed service")
    parser.add_argument("--planner", action="store_true", help="fuzz a planner node's plan goals too")
    parser.add_argument("--keep", action="store_true", help="keep the working folder (node logs, files)")
    args = parser.parse_args(argv)
    work_dir = Path(tempfile.mkdtemp(prefix="rlgp_fuzz_"))
    try:
        summary = fuzz(args.requests, args.seed, args.n_nodes, work_dir, args.planner)
    finally:
        if not args.keep:
            shutil.rmtree(work_dir, ignore_errors=True)
    print(json.dumps(summary, indent=2))
    faults = (
        summary["crashes"]
        + summary["hangs"]
        + summary["wrong_answers"]
        + summary["success_on_invalid"]
        + summary["failures_without_message"]
    )
    return 1 if faults else 0


if __name__ == "__main__":
    sys.exit(main())
