"""Starts the R-LGP node suite as separate processes with one bringup file, forwards their logs, and shuts them
all down on Ctrl-C, on SIGTERM, or as soon as one of them dies (no orphans).

    python -m rlgp_bringup_scripts.bringup                                   # sim_hsr.yaml: all four nodes
    python -m rlgp_bringup_scripts.bringup --config real_hsr --nodes reachability_service planner executor
    python -m rlgp_bringup_scripts.bringup --world ros_ws/src/rlgp_description/config/worlds/sorting.yaml
    python -m rlgp_bringup_scripts.bringup --record run.mcap        # every topic into an MCAP file (recorder.py)
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable, Sequence

from rlgp_core.errors import ConfigError

from .bringup_config import bundled_file, load_bringup, write_resolved

NODE_MODULES = {
    "reachability_service": "rlgp_reachability_srv.service_node",
    "planner": "rlgp_planner.planner_node",
    "executor": "rlgp_planner.executor_node",
    "sim_robot": "rlgp_bringup_scripts.sim_robot_node",
}
WORLD_NODES = ("reachability_service", "sim_robot")
RECORDER_MODULE = "rlgp_bringup_scripts.recorder"


class Bringup:
    """The node processes of one bringup file; a context manager that always stops what it started."""

    def __init__(
        self,
        config: str = "sim_hsr",
        nodes: Sequence[str] = tuple(NODE_MODULES),
        world: str | None = None,
        log: Callable[[str], None] = print,
        env: dict | None = None,
        overrides: dict[str, dict] | None = None,
        record: str | Path | None = None,
    ):
        """overrides: {node: {parameter: value}} on top of the file (e.g. the simulator's snapshot_dir); record:
        an MCAP file that a recorder process (recorder.py), started before the nodes, writes every topic to."""
        unknown = [n for n in nodes if n not in NODE_MODULES]
        if unknown:
            raise ConfigError(f"bringup: unknown nodes {unknown}; valid: {list(NODE_MODULES)}")
        bringup = load_bringup(bundled_file(config))
        missing = [n for n in nodes if n not in bringup.sections]
        if missing:
            raise ConfigError(f"bringup file {bringup.source} has no section for {missing}")
        if world is not None:
            world_path = Path(world).resolve()
            if not world_path.is_file():
                raise ConfigError(f"bringup: world file {world_path} does not exist")
            for node in WORLD_NODES:
                if node in bringup.sections:
                    bringup.sections[node]["world_file"] = str(world_path)
        for node, values in (overrides or {}).items():
            if node not in bringup.sections:
                raise ConfigError(f"bringup: override for unknown node {node!r}; nodes: {list(bringup.sections)}")
            bringup.sections[node].update(values)
        self._scratch = tempfile.TemporaryDirectory(prefix="rlgp_bringup_")
        self.params_file = write_resolved(bringup, Path(self._scratch.name) / "params.yaml")
        self.nodes = list(nodes)
        self.record = None if record is None else Path(record).resolve()
        self.log = log
        self.env = dict(os.environ if env is None else env)
        self.processes: dict[str, subprocess.Popen] = {}
        self._readers: list[threading.Thread] = []
        self.exit_codes: dict[str, int] = {}

    def start(self) -> "Bringup":
        commands = {}
        if self.record is not None:  # first, so that it is listening when the nodes start
            commands["recorder"] = [sys.executable, "-m", RECORDER_MODULE, "--output", str(self.record)]
        for name in self.nodes:
            commands[name] = [sys.executable, "-m", NODE_MODULES[name], "--ros-args", "--params-file",
                              str(self.params_file)]  # fmt: skip
        for name, command in commands.items():
            # a session of its own: the terminal's Ctrl-C reaches only us, and we stop the nodes in order
            process = subprocess.Popen(
                command,
                env=self.env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                bufsize=1,
                start_new_session=True,
            )
            self.processes[name] = process
            reader = threading.Thread(target=self._forward, args=(name, process), daemon=True)
            reader.start()
            self._readers.append(reader)
        return self

    def _forward(self, name: str, process: subprocess.Popen) -> None:
        if process.stdout is None:  # start() opens every node with stdout=PIPE
            raise RuntimeError(f"node {name}: no output pipe to forward")
        for line in process.stdout:
            self.log(f"[{name}] {line.rstrip()}")

    def first_exited(self) -> str | None:
        for name, process in self.processes.items():
            if process.poll() is not None:
                return name
        return None

    def stop(self, grace: float = 15.0) -> dict[str, int]:
        """SIGINT to every node, then SIGTERM, then SIGKILL for what is still running, and the same to the recorder
        afterwards (it records what the nodes send while they stop); returns the exit codes."""
        nodes = [p for name, p in self.processes.items() if name != "recorder"]
        for group in (nodes, [p for name, p in self.processes.items() if name == "recorder"]):
            _stop_processes(group, grace)
        for reader in self._readers:
            reader.join(timeout=2.0)
        self.exit_codes = {name: p.returncode for name, p in self.processes.items()}
        self._scratch.cleanup()
        return self.exit_codes

    def __enter__(self) -> "Bringup":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def _stop_processes(processes: list[subprocess.Popen], grace: float) -> None:
    for signal_number, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        running = [p for p in processes if p.poll() is None]
        if not running:
            break
        for process in running:
            try:
                os.killpg(process.pid, signal_number)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + wait
        for process in running:
            try:
                process.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="sim_hsr", help="bringup file: sim_hsr, real_hsr or a path")
    parser.add_argument("--nodes", nargs="+", default=list(NODE_MODULES), choices=list(NODE_MODULES))
    parser.add_argument("--world", help="world file for the reachability service and the simulator")
    parser.add_argument("--record", metavar="FILE", help="record every topic into this MCAP file")
    args = parser.parse_args(argv)
    try:
        bringup = Bringup(args.config, args.nodes, args.world, record=args.record)
    except ConfigError as error:
        print(f"bringup: {error}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for signal_number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signal_number, lambda *_: stop.set())
    bringup.start()
    print(f"bringup: started {', '.join(bringup.nodes)} (parameters {bringup.params_file}); Ctrl-C stops them")
    failed = None
    while not stop.wait(0.2):
        failed = bringup.first_exited()
        if failed is not None:
            print(
                f"bringup: {failed} exited with code {bringup.processes[failed].returncode}; stopping the others",
                file=sys.stderr,
            )
            break
    codes = bringup.stop()
    print(f"bringup: stopped; exit codes {codes}")
    return 1 if failed is not None or any(code != 0 for code in codes.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
