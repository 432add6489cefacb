"""The reachability service node (and sim_robot) in processes of their own, over DDS, against the inputs of issue 13:
bad world files, bad parameters, a bare start, cache trouble, a build that cannot finish, and the short fuzzer."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from robot_helpers import node_env

pytest.importorskip("rlgp_interfaces", reason="run rlgp_bringup_scripts/scripts/setup_env.sh to build the interfaces")

from geometry_msgs.msg import Point  # noqa: E402

from rlgp_bringup_scripts.fuzz_services import Caller, ServiceProcess, bad_world_files  # noqa: E402
from rlgp_interfaces.srv import GraphStats, HeuristicCostBatch, LoadWorld  # noqa: E402

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[1]
ROBOT = REPO / "ros_ws/src/rlgp_description/config/robots/hsrb.yaml"
WORLD = REPO / "ros_ws/src/rlgp_description/config/worlds/pick_and_place.yaml"
SERVICE = "rlgp_reachability_srv.service_node"
START = 120.0  # s for a node to come up (it builds its graph first)
HANG = 10.0  # s: an answer later than this is a hang


STARTED: list[ServiceProcess] = []


def node(module: str, parameters: dict, log_file: Path, namespace: str) -> ServiceProcess:
    process = ServiceProcess(module, parameters, log_file, namespace)
    STARTED.append(process)
    return process


@pytest.fixture(scope="module", autouse=True)
def source_tree_packages():
    """The nodes started here import this worktree's packages; a node a failed test left running is stopped."""
    saved = dict(os.environ)
    os.environ.update(node_env())
    yield
    for process in STARTED:
        if process.alive():
            process.stop(timeout=10.0)
    os.environ.clear()
    os.environ.update(saved)


@pytest.fixture(scope="module")
def caller():
    client = Caller(f"test_robustness_{os.getpid()}")
    yield client
    client.close()


def start(tmp_path: Path, name: str, **parameters) -> tuple[ServiceProcess, str]:
    """A service under namespace /<name>; (process, its service prefix)."""
    process = node(
        SERVICE,
        {"robot_config": ROBOT, "world_file": WORLD, "n_nodes": 40, **parameters},
        tmp_path / f"{name}.log",
        f"/{name}",
    )
    return process, f"/{name}/reachability_service"


def wait_ready(caller: Caller, prefix: str, process: ServiceProcess) -> None:
    assert caller.wait_for(GraphStats, f"{prefix}/graph_stats", START), f"not up:\n{process.output()}"


def stop_cleanly(process: ServiceProcess) -> str:
    code = process.stop()
    output = process.output()
    assert code == 0, f"exit code {code}:\n{output}"
    assert "Traceback" not in output, output
    return output


def load(caller: Caller, prefix: str, world_file: str, rebuild: bool = False, timeout: float = HANG):
    answer = caller.call(
        LoadWorld, f"{prefix}/load_world", LoadWorld.Request(world_file=world_file, rebuild=rebuild), timeout
    )
    assert answer is not None, f"load_world({world_file[:100]!r}) not answered within {timeout} s"
    return answer


def stats(caller: Caller, prefix: str):
    answer = caller.call(GraphStats, f"{prefix}/graph_stats", GraphStats.Request())
    assert answer is not None and answer.success, "graph_stats not answered"
    return answer


# ----------------------------------------------------------------------------- bad world files, one service


@pytest.fixture(scope="module")
def served(tmp_path_factory, caller):
    """One service whose allow-list holds a folder of bad world files, started on a cache with two temporaries."""
    root = tmp_path_factory.mktemp("served")
    cache = root / "cache"
    cache.mkdir()
    orphan, fresh = cache / ".hsrb-pick_and_place-0123.npz.k3j2.tmp", cache / ".hsrb-other-4567.npz.a1b2.tmp"
    orphan.write_bytes(b"half a graph")
    os.utime(orphan, (time.time() - 3600, time.time() - 3600))  # a save killed an hour ago
    fresh.write_bytes(b"being written by another service now")
    bad_dir = root / "worlds"
    files = bad_world_files(bad_dir, WORLD)
    process, prefix = start(root, "served", cache_dir=cache, world_dirs=f"[{bad_dir}]", max_batch_pairs=50)
    wait_ready(caller, prefix, process)
    yield {"prefix": prefix, "files": files, "process": process, "orphan": orphan, "fresh": fresh, "root": root}
    stop_cleanly(process)


def assert_refused(answer, *fragments: str) -> None:
    assert not answer.success
    assert all(fragment in answer.message for fragment in fragments), answer.message


def test_fifo_world_files_do_not_block_the_service(caller, served):
    """Old: each FIFO request blocked a service thread on open(); after 4 of them graph_stats went unanswered
    (defect 5)."""
    for _ in range(6):
        assert_refused(load(caller, served["prefix"], served["files"]["fifo"]), "a FIFO", "regular files")
    assert stats(caller, served["prefix"]).world == "pick_and_place"


def test_a_non_utf8_world_is_refused_and_the_node_keeps_serving(caller, served):
    """Old: UnicodeDecodeError was not caught; the service node exited 1 (defect 1)."""
    assert_refused(load(caller, served["prefix"], served["files"]["not_utf8"]), "not UTF-8")
    assert_refused(load(caller, served["prefix"], served["files"]["binary"]), "UTF-8")
    assert served["process"].alive()
    assert stats(caller, served["prefix"]).world == "pick_and_place"


def test_an_alias_bomb_gets_a_short_answer(caller, served):
    """Old: a 1.7 KB file gave a 15.3 MB error message (defect 3)."""
    answer = load(caller, served["prefix"], served["files"]["alias_bomb"])
    assert_refused(answer, "aliases")
    assert len(answer.message) < 1000


def test_files_outside_the_allow_list_are_not_read_and_content_never_comes_back(caller, served):
    """Old: any readable path was read, and a text file's content came back in the message (defect 4)."""
    valid_elsewhere = served["root"] / "elsewhere.yaml"
    shutil.copy(WORLD, valid_elsewhere)
    for path in (str(valid_elsewhere), "/etc/passwd", served["files"]["outside_via_dotdot"]):
        assert_refused(load(caller, served["prefix"], path), "outside the allowed directories")
    answer = load(caller, served["prefix"], served["files"]["plain_text"])
    assert_refused(answer, "expected a mapping")
    assert "fuzz-secret" not in answer.message and "root:x" not in answer.message


def test_a_huge_world_file_and_an_oversize_batch_are_refused(caller, served):
    """Old: no bounds; a 32 MB world was parsed for 25 s, a 10^5-pair batch answered in 7-12 s (defect 6)."""
    assert_refused(load(caller, served["prefix"], served["files"]["huge"]), "the limit is")
    many = [Point(x=0.9, y=0.0, z=0.8)] * 51
    answer = caller.call(
        HeuristicCostBatch,
        f"{served['prefix']}/heuristic_cost_batch",
        HeuristicCostBatch.Request(starts=many, goals=many),
    )
    assert answer is not None
    assert_refused(answer, "51 pairs", "limit is 50", "max_batch_pairs")


def test_orphan_temporaries_of_a_killed_save_are_removed_at_start(served):
    """Old: a kill during save left `.<name>.npz.*.tmp` in the cache forever (defect 12). A fresh one may belong
    to another service's save in progress and stays."""
    assert not served["orphan"].exists()
    assert served["fresh"].exists()


# ----------------------------------------------------------------------------- start-up parameters


def run_to_exit(arguments: list[str], env: dict | None = None, timeout: float = 90.0) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(
            [sys.executable, "-m", SERVICE, "--ros-args", *arguments],
            env=env or node_env(),
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired as expired:
        raise AssertionError(f"the node kept running with {arguments}: it accepted them") from expired


@pytest.mark.parametrize("value", ["nan", "1e308", "-0.5", "0.0", "abc"])
def test_a_bad_waypoint_period_stops_the_start_with_one_line(value):
    """Old: never checked; NaN or 1e308 killed the node at its first get_waypoints, -0.5 gave success with times 0,
    -0.5, -1.0 (defect 2); a string was a traceback from rclpy."""
    done = run_to_exit(["-r", "__ns:=/period", "-p", f"robot_config:={ROBOT}", "-p", f"waypoint_period:={value}"])
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert "waypoint_period" in lines[-1] and "Traceback" not in done.stderr, done.stderr


def test_without_the_packaged_defaults_a_bare_start_names_the_missing_parameter():
    """Exit 2 and one line, not a traceback (old: IsADirectoryError: '.' for the empty robot_config; defect 14)."""
    env = node_env()
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(
        p for p in env["AMENT_PREFIX_PATH"].split(os.pathsep) if not p.rstrip("/").endswith("rlgp_description")
    )
    done = run_to_exit(["-r", "__ns:=/nodefaults"], env=env)
    assert done.returncode == 2, done.stderr
    assert "parameter 'robot_config' is not set" in done.stderr.strip().splitlines()[-1], done.stderr
    assert "Traceback" not in done.stderr


def test_a_bare_service_serves_the_packaged_hsr_and_world(tmp_path, caller):
    """Old: started with no parameters (as `ros2 run` does) it died with IsADirectoryError: '.' (defect 14)."""
    process = node(SERVICE, {}, tmp_path / "bare.log", "/bare")
    wait_ready(caller, "/bare/reachability_service", process)
    answer = stats(caller, "/bare/reachability_service")
    assert answer.robot == "hsrb" and answer.world == "pick_and_place"
    stop_cleanly(process)


def test_a_bare_sim_robot_simulates_the_packaged_hsr(tmp_path, caller):
    """Old: sim_robot refused to start: "parameter 'robot_config' is required" (defect 14)."""
    from sensor_msgs.msg import JointState

    received = []
    subscription = caller.node.create_subscription(JointState, "/bare_sim/joint_states", received.append, 10)
    process = node(
        "rlgp_bringup_scripts.sim_robot_node",
        {"joint_states_topic": "/bare_sim/joint_states"},
        tmp_path / "sim.log",
        "/bare_sim",
    )
    try:
        deadline = time.monotonic() + START
        while not received and process.alive() and time.monotonic() < deadline:
            caller.executor.spin_once(timeout_sec=0.2)
        assert received, f"no joint states from a bare sim_robot:\n{process.output()}"
        assert "arm_lift_joint" in received[-1].name
    finally:
        caller.node.destroy_subscription(subscription)
        stop_cleanly(process)


# ----------------------------------------------------------------------------- cache trouble


def test_a_cache_dir_that_cannot_be_created_means_serving_without_persistence(tmp_path, caller):
    """Old: the node died at start with a traceback (defect 10)."""
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    process, prefix = start(tmp_path, "nocache", cache_dir=blocker / "graphs")
    wait_ready(caller, prefix, process)
    assert stats(caller, prefix).cache_file == ""
    output = stop_cleanly(process)
    assert any("[WARN]" in line and "cannot be created" in line for line in output.splitlines()), output


def test_a_save_that_fails_is_a_warning_and_the_node_still_exits_cleanly(tmp_path, caller):
    """Old: saving at shutdown raised (traceback, exit 1), and 'could not save' was logged at INFO (defect 11)."""
    cache = tmp_path / "cache"
    process, prefix = start(tmp_path, "rocache", cache_dir=cache)
    wait_ready(caller, prefix, process)
    shutil.rmtree(cache)
    cache.write_text("the cache's place is taken: every save fails")
    answer = load(caller, prefix, str(WORLD), rebuild=True, timeout=START)
    assert answer.success and "could not save" in answer.message, answer.message
    output = stop_cleanly(process)
    # the failed save after the build and the one at shutdown
    warnings = [line for line in output.splitlines() if "[WARN]" in line and "could not save" in line]
    assert len(warnings) == 2, output


# ----------------------------------------------------------------------------- a build that cannot finish


@pytest.fixture
def unreachable_world(tmp_path) -> Path:
    """pick_and_place with its only sampling region inside table1's top: no sample ever validates."""
    data = yaml.safe_load(WORLD.read_text())
    data["regions"] = [{"name": "inside_table1", "min": [0.8, -0.3, 0.64], "max": [1.0, 0.1, 0.67]}]
    path = tmp_path / "unreachable.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_build_ends_at_its_deadline_and_the_service_answers_meanwhile(tmp_path, caller, unreachable_world):
    """Old: the build ran until max_sample_attempts (1,095 s for one such world) and its load_world held a thread
    (defect 6)."""
    process, prefix = start(
        tmp_path, "deadline", world_dirs=f"[{tmp_path}]", build_timeout=4.0, max_sample_attempts=1_000_000_000
    )
    wait_ready(caller, prefix, process)
    client = caller.client(LoadWorld, f"{prefix}/load_world")
    pending = client.call_async(LoadWorld.Request(world_file=str(unreachable_world)))
    time.sleep(1.0)
    assert stats(caller, prefix).world == "pick_and_place"  # answered while the build runs
    busy = load(caller, prefix, str(WORLD))
    assert_refused(busy, "another world is being loaded")
    caller.executor.spin_until_future_complete(pending, timeout_sec=60.0)
    assert pending.done(), "the build did not end at its deadline"
    assert_refused(pending.result(), "deadline", "build_timeout")
    assert stats(caller, prefix).world == "pick_and_place"  # the old world stays
    stop_cleanly(process)


def test_ctrl_c_during_a_build_stops_the_node(tmp_path, caller, unreachable_world):
    """Old: SIGINT did not stop the node while a build ran (defect 6)."""
    process, prefix = start(tmp_path, "interrupt", world_dirs=f"[{tmp_path}]", max_sample_attempts=1_000_000_000)
    wait_ready(caller, prefix, process)
    caller.client(LoadWorld, f"{prefix}/load_world").call_async(LoadWorld.Request(world_file=str(unreachable_world)))
    time.sleep(2.0)
    assert process.alive()
    stop_cleanly(process)


# ----------------------------------------------------------------------------- the planner's file reading


def test_a_binary_world_or_task_file_fails_the_plan_goal_with_a_message(tmp_path, caller):
    """Old: UnicodeDecodeError is no RlgpError, so it escaped the goal's checks; the goal aborted with an EMPTY
    message ("Error raised in execute callback" in the log; defect 7)."""
    from rlgp_planner.ros_commander import PlannerCommander

    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)) * 16)
    planner = node("rlgp_planner.planner_node", {}, tmp_path / "planner.log", "/")
    commander = PlannerCommander(f"test_robustness_commander_{os.getpid()}")
    try:
        assert commander.wait_until_ready(timeout=START), f"no planner:\n{planner.output()}"
        for goal in (
            dict(world_file=str(binary)),
            dict(world_file=str(WORLD), heuristic="none", task_file=str(binary)),
        ):
            result = commander.plan(**goal, timeout=60.0)
            assert not result.success and "binary.yaml" in result.message and "UTF-8" in result.message, (
                goal,
                result.message,
            )
        assert planner.alive()
    finally:
        commander.destroy()
        stop_cleanly(planner)


# ----------------------------------------------------------------------------- the fuzzer


def test_the_short_fuzz_finds_no_crash_hang_or_wrong_answer():
    """The short form of the fuzzer (docs/BENCHMARKS.md has the 10,000-request run), plan goals included."""
    done = subprocess.run(
        [sys.executable, "-m", "rlgp_bringup_scripts.fuzz_services", "--requests", "300", "--seed", "1", "--planner"],
        env=node_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    summary = json.loads(done.stdout[done.stdout.index("{") :])
    assert done.returncode == 0, summary
    assert summary["requests"] >= 300 and summary["crashes"] == summary["hangs"] == summary["wrong_answers"] == 0
    assert any(kind.startswith("plan_goal_") for kind in summary["by_kind"])
