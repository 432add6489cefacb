"""What the MCAP recording costs: the demo's total CPU time (its own and every node's, recorder included) with and
without recording, runs alternating, and the messages the recording holds per topic.

    python -m rlgp_bringup_scripts.bench_recording --pairs 3 [--world FILE] [--out DIR]

CPU time, not wall time: the demo executes in real time, so its wall time is fixed by the plan's duration. The
demo waits for its node processes and this script for the demo, so the children's resource usage counts them all.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from .paths import config_dir


def children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_demo(world: Path, out: Path, record: bool) -> tuple[float, int, Path | None]:
    """(CPU seconds, exit code, recording)."""
    recording = out / "run.mcap"
    command = [sys.executable, "-m", "rlgp_bringup_scripts.demo", "--world", str(world), "--out", str(out),
               "--record", str(recording) if record else "none", "--gif", "none"]  # fmt: skip
    before = children_cpu()
    code = subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode
    return children_cpu() - before, code, recording if record else None


def topic_counts(recording: Path) -> Counter:
    from mcap.reader import make_reader

    with recording.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    if summary is None or summary.statistics is None:  # the recorder closes its file with both
        raise ValueError(f"{recording}: no summary with message statistics (was the recording cut short?)")
    return Counter({summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=3, help="runs with and without recording, alternating")
    parser.add_argument("--world", default=str(config_dir() / "worlds" / "sorting.yaml"))
    parser.add_argument("--out", default=None, help="folder for the runs' outputs (default: a temporary one)")
    args = parser.parse_args(argv)
    out = Path(args.out or tempfile.mkdtemp(prefix="bench_recording_"))
    cpu: dict[bool, list[float]] = {False: [], True: []}
    for pair in range(args.pairs):
        for record in (False, True):
            started = time.monotonic()
            seconds, code, recording = run_demo(Path(args.world), out / f"{pair}-{'record' if record else 'plain'}",
                                                record)  # fmt: skip
            cpu[record].append(seconds)
            line = f"pair {pair} {'recording' if record else 'plain    '}: exit {code}, CPU {seconds:7.1f} s, wall "
            line += f"{time.monotonic() - started:6.1f} s"
            if recording is not None and recording.exists():
                counts = topic_counts(recording)
                line += f", {sum(counts.values())} messages: {dict(sorted(counts.items()))}"
            print(line, flush=True)
    plain, recorded = statistics.median(cpu[False]), statistics.median(cpu[True])
    print(f"median CPU: plain {plain:.1f} s, recording {recorded:.1f} s, ratio {recorded / plain:.3f} "
          f"({100 * (recorded / plain - 1):+.1f} %)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
