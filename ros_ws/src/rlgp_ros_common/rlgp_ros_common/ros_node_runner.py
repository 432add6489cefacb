"""The main loop every R-LGP node shares: spin until Ctrl-C or SIGTERM, then stop the node's work cleanly.

rclpy's own signal handler would shut the context down at once, under a running plan or execution; here a
KeyboardInterrupt reaches the loop instead, the node's stop() ends its work (an executor publishes its holds, the
service saves its graph), and only then does rclpy shut down. Both signals are installed explicitly: a process
started in the background of a shell script inherits SIGINT ignored.

Nodes with more than one thread spin a CallbackPool instead of rclpy's MultiThreadedExecutor: see its docstring.

A serving node also offers a liveliness topic (liveliness_qos): DDS itself asserts it, from its own threads, so a
node busy in Python stays alive, while one that is killed or frozen lapses after LIVELINESS_LEASE. Without it a
client learns of a killed server only when DDS drops the dead participant, 20 s later with Fast DDS's defaults.
"""

from __future__ import annotations

import signal
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import rclpy
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import (
    ConditionReachedException,
    Executor,
    ExternalShutdownException,
    ShutdownException,
    SingleThreadedExecutor,
    TimeoutException,
)
from rclpy.node import Node
from rclpy.qos import QoSLivelinessPolicy, QoSProfile
from rclpy.signals import SignalHandlerOptions

from rlgp_core.errors import ConfigError, RlgpError
from rlgp_core.input_files import bounded

EXECUTOR_SHUTDOWN_WAIT = 15.0  # s for callbacks still running when the node stops
HANDOVER_WAIT = 0.01  # s the spinning thread waits for a pool thread to take up (or finish) a callback
LIVELINESS_LEASE = 1.0  # s after which a killed or frozen server's liveliness topic lapses
ALIVE_TOPIC = "alive"  # under the serving node's name; std_msgs/Empty, never published


def liveliness_qos() -> QoSProfile:
    """Both ends of an ALIVE_TOPIC: liveliness asserted by DDS itself, lapsing after LIVELINESS_LEASE."""
    return QoSProfile(
        depth=1, liveliness=QoSLivelinessPolicy.AUTOMATIC, liveliness_lease_duration=Duration(seconds=LIVELINESS_LEASE)
    )


class CallbackPool(Executor):
    """Runs ready callbacks in a pool of threads, each queued callback once.

    rclpy's (Jazzy) executor yields a callback's task again on every wake-up until a thread starts it, and its
    MultiThreadedExecutor queues every such yield. While one callback runs long (an action goal), a burst of 100 Hz
    sensor messages then piles thousands of copies into the pool's queue and its list of futures, the spinning thread
    spends its time walking that list, and the sensor callbacks wait seconds behind it (measured: joint-state gaps of
    0.5-2.6 s in the executor node on an idle machine). Here a task already queued is not queued again, and the
    spinning thread waits for a submitted task to start (or, when all threads are busy, for one to finish) before it
    looks for more work, instead of yielding the same task thousands of times a second.

    Upstream: ros2/rclpy#1452, fixed on rolling by ros2/rclpy#1547 (rclpy 10.0.4); Jazzy's rclpy 7.1.6, which this
    project installs, does not have it. test_callback_pool's canary fails once the installed rclpy submits each
    task once; then this class can go, after the 100 Hz test passes with rclpy's executor."""

    def __init__(self, num_threads: int, *, context=None):
        super().__init__(context=context)
        self._pool = ThreadPoolExecutor(num_threads, thread_name_prefix="rlgp_callback")
        self._queued: set = set()
        self._lock = threading.Lock()
        self._errors: list[BaseException] = []
        self._finished = threading.Event()

    def spin_once(self, timeout_sec: float | None = None) -> None:
        try:
            task, _, _ = self.wait_for_ready_callbacks(timeout_sec=timeout_sec)
        except (TimeoutException, ShutdownException, ExternalShutdownException, ConditionReachedException):
            task = None
        if task is not None:
            with self._lock:
                fresh = task not in self._queued
                self._queued.add(task)
            if fresh:
                started = threading.Event()
                self._pool.submit(self._run, task, started)
                started.wait(HANDOVER_WAIT)
            else:
                self._finished.wait(HANDOVER_WAIT)
                self._finished.clear()
        with self._lock:
            error = self._errors.pop(0) if self._errors else None
        if error is not None:
            raise error  # as rclpy's executors do: a callback's exception ends the spin

    def _run(self, task, started: threading.Event) -> None:
        started.set()
        try:
            task()
        finally:
            with self._lock:
                self._queued.discard(task)
                if task.done() and task.exception() is not None:
                    self._errors.append(task.exception())
            self._finished.set()

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        finished = super().shutdown(timeout_sec)
        self._pool.shutdown(wait=True, cancel_futures=True)
        return finished


@dataclass(frozen=True)
class NodeParameter:
    """A parameter a node declares: its default (whose type is the ROS type: 1.0 a double, 1 an integer), what it
    means, and the inclusive range of a number. Every node reads its parameters once, at start-up, so all are
    read-only: `ros2 param set` is refused instead of silently changing nothing, and ROS itself refuses a value
    outside the range (at start-up: the node exits with code 2 and one line naming it)."""

    default: Any
    description: str
    low: float | None = None
    high: float | None = None

    def descriptor(self, name: str) -> ParameterDescriptor:
        descriptor = ParameterDescriptor(name=name, description=self.description, read_only=True)
        if self.low is None and self.high is None:
            return descriptor
        if isinstance(self.default, float):
            low = -sys.float_info.max if self.low is None else float(self.low)
            high = sys.float_info.max if self.high is None else float(self.high)
            descriptor.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
        elif isinstance(self.default, int) and not isinstance(self.default, bool):
            low = -(2**63) if self.low is None else int(self.low)
            high = 2**63 - 1 if self.high is None else int(self.high)
            descriptor.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
        return descriptor

    def accepts(self, value: Any) -> bool:
        """Whether a number lies in the range (what ROS checks; the bringup checker asks the same)."""
        return (self.low is None or value >= self.low) and (self.high is None or value <= self.high)


def declare_parameters(node: Node, parameters: Mapping[str, NodeParameter]) -> dict[str, Any]:
    """Declares each parameter with its descriptor; their values, by name."""
    for name, parameter in parameters.items():
        node.declare_parameter(name, parameter.default, parameter.descriptor(name))
    return {name: node.get_parameter(name).value for name in parameters}


DESCRIPTION_PACKAGE = "rlgp_description"


def packaged_config(*parts: str) -> Path | None:
    """A path in rlgp_description's installed config folder (found through the ament index); None when that package
    is not installed."""
    try:
        return Path(get_package_share_directory(DESCRIPTION_PACKAGE), "config", *parts)
    except PackageNotFoundError:
        return None


def default_file(parameter: str, parts: tuple[str, ...]) -> str:
    """The packaged default of a file parameter that was not given, or a ConfigError saying how to give it."""
    path = packaged_config(*parts)
    if path is None or not path.is_file():
        raise ConfigError(
            f"parameter '{parameter}' is not set and its packaged default {'/'.join(parts)} was not "
            "found (rlgp_description is not installed): give it, e.g. -p "
            f"{parameter}:=/path/to/{parts[-1]}"
        )
    return str(path)


def run_node(make_node: Callable[[], Node], name: str, args: list[str] | None = None, threads: int = 4) -> int:
    """Exit code: 0 after a clean stop, 2 when the node refused its start-up parameters (one line on stderr)."""
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    for stop_signal in (signal.SIGINT, signal.SIGTERM):
        signal.signal(stop_signal, signal.default_int_handler)
    node = executor = None
    try:
        node = make_node()
        executor = CallbackPool(threads) if threads > 1 else SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)  # returns often, so a KeyboardInterrupt gets through
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (RlgpError, InvalidParameterTypeException, InvalidParameterValueException) as error:
        # one line: a parameter given with the wrong type (-p period:=abc) is refused by rclpy while declaring it
        print(bounded(f"{name}: {' '.join(str(error).split())}"), file=sys.stderr)
        return 2
    finally:
        if node is not None and hasattr(node, "stop"):
            node.stop()
        if executor is not None:
            executor.shutdown(timeout_sec=EXECUTOR_SHUTDOWN_WAIT)
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
