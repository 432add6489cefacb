"""Records ROS 2 topics into an MCAP file, rosbag2's default storage format, as the messages go over DDS.

Each message is stored as the CDR bytes it arrived in (a raw subscription: nothing is decoded or re-encoded), on a
channel whose schema is its type's full .msg definition with every type it uses (the "ros2msg" schema encoding that
rosbag2 writes), so `ros2 bag info` / `ros2 bag play` on a full ROS 2 install and Foxglove open the file. This is the
PyPI install's recorder; with rosbag2 installed, `ros2 bag record -s mcap` does the same.

    python -m rlgp_bringup_scripts.recorder --output run.mcap                      # every topic, as it appears
    python -m rlgp_bringup_scripts.recorder --output run.mcap --topics /joint_states /odom

Topics are looked for every 0.2 s. A subscription takes the publishers' QoS: transient local when all of them are
(so a latched plan or marker array is recorded although it was published before the recorder came), best effort
when any of them is. Ctrl-C or SIGTERM finishes the file (summary and index); a killed recorder leaves a file that
mcap's reader still reads up to the last complete chunk.

No executor: rclpy's rebuilt its wait set and ran a task per message, most of the recorder's CPU time at the demo's
300 messages/s. One loop waits on a wait set of every subscription, lets messages pile up for GATHER_PERIOD, takes
what each subscription holds, and looks for topics between waits. A message's log time is when DDS received it, its
publish time when its publisher sent it. On a topic with several publishers (/rosout) the file can hold messages a
few ms out of log-time order; readers order them by log time.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import re
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Sequence

import rclpy
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.type_description_service import START_TYPE_DESCRIPTION_SERVICE_PARAM

from rlgp_core.errors import ConfigError

DISCOVERY_PERIOD = 0.2  # s between looks for new topics
# s the loop lets messages pile up after the first: a wake-up per message took twice the CPU time (300 messages/s
# for 15 s: 1.1 s against 0.5 s); QUEUE_DEPTH holds a burst of that many on one topic in the meantime
GATHER_PERIOD = 0.05
QUEUE_DEPTH = 1000
SEPARATOR = "=" * 80
PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
              "int64", "uint64", "string", "wstring"}  # fmt: skip
_FIELD = re.compile(r"^\s*([A-Za-z0-9_/]+)(?:<=\d+)?(?:\[[^\]]*\])?\s+\w+")


def message_class(type_name: str) -> type:
    """The Python class of a type 'pkg/msg/Name'."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def _msg_file(type_name: str) -> Path:
    package, _, name = type_name.split("/")
    try:
        return Path(get_package_share_directory(package)) / "msg" / f"{name}.msg"
    except PackageNotFoundError as error:
        raise ConfigError(f"recorder: no package '{package}' installed for message type {type_name}") from error


def message_definition(type_name: str) -> str:
    """The ros2msg schema of a type ('pkg/msg/Name'): its .msg text, then each type it uses, recursively, after a
    separator line and 'MSG: pkg/msg/Name'."""
    seen, order, pending = set(), [], [type_name]
    while pending:
        current = pending.pop(0)
        if current in seen:
            continue
        seen.add(current)
        text = _msg_file(current).read_text()
        order.append((current, text))
        package = current.split("/")[0]
        for line in text.splitlines():
            match = _FIELD.match(line.split("#", 1)[0])
            if match is None or "=" in line.split("#", 1)[0] or match.group(1) in PRIMITIVES:
                continue
            used = match.group(1)
            parts = used.split("/")
            pending.append(f"{package}/msg/{used}" if len(parts) == 1 else f"{parts[0]}/msg/{parts[-1]}")
    main, *dependencies = order
    return "\n".join([main[1].rstrip()] + [f"{SEPARATOR}\nMSG: {name}\n{text.rstrip()}" for name, text in dependencies])


def _matching_qos(publishers) -> QoSProfile:
    profiles = [info.qos_profile for info in publishers]
    latched = bool(profiles) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    best_effort = any(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in profiles)
    return QoSProfile(
        depth=QUEUE_DEPTH,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
    )


class McapRecorder(Node):
    """Subscribes to topics as they appear and writes every message to one MCAP file while spin() runs; stop()
    finishes the file."""

    def __init__(self, output: Path, topics: Sequence[str] = (), name: str = "rlgp_recorder"):
        from mcap.writer import CompressionType, Writer  # the PyPI install's; rosbag2 needs none of this

        # no parameter or type description services: without an executor nothing would answer them
        no_type_descriptions = Parameter(START_TYPE_DESCRIPTION_SERVICE_PARAM, value=False)
        super().__init__(name, start_parameter_services=False, parameter_overrides=[no_type_descriptions])
        self.output = Path(output)
        self.output.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.output.open("wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="rlgp_bringup_scripts.recorder")
        self._wanted = set(topics)
        self._lock = threading.Lock()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._skipped: set[str] = set()
        self._recorded: list[Subscription] = []
        self._wait_set = None
        self.counts: dict[str, int] = {}
        self._finished = False
        self._discover()

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._channels or topic in self._skipped or (self._wanted and topic not in self._wanted):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # only subscribers so far: the QoS to match is not known yet
            type_name = types[0]
            try:
                message_type = message_class(type_name)
                schema = message_definition(type_name)
            except (ConfigError, OSError, AttributeError, ModuleNotFoundError, ValueError) as error:
                self.get_logger().warning(f"not recording {topic} ({type_name}): {error}")
                self._skipped.add(topic)
                continue
            with self._lock:
                if type_name not in self._schemas:
                    self._schemas[type_name] = self._writer.register_schema(type_name, "ros2msg", schema.encode())
                self._channels[topic] = self._writer.register_channel(topic, "cdr", self._schemas[type_name])
                self.counts[topic] = 0
            # no QoS event handlers: no executor would ever run them
            self._recorded.append(self.create_subscription(
                message_type, topic, functools.partial(self._write, topic), _matching_qos(publishers), raw=True,
                event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False),
            ))  # fmt: skip
            self._wait_set = _rclpy.WaitSet(len(self._recorded), 0, 0, 0, 0, 0, self.context.handle)

    def spin(self, stopping: Callable[[], bool] = lambda: False) -> None:
        """Records until stop() or stopping() (asked at least every DISCOVERY_PERIOD) or the context's shutdown."""
        next_discovery = time.monotonic() + DISCOVERY_PERIOD
        while not (self._finished or stopping()) and self.context.ok():
            wait = next_discovery - time.monotonic()
            if wait > 0:
                self.spin_once(wait)
            else:
                self._discover()
                next_discovery = time.monotonic() + DISCOVERY_PERIOD

    def spin_once(self, timeout_sec: float) -> None:
        """Waits up to timeout_sec for a message, lets more arrive for GATHER_PERIOD, then writes all that the
        subscriptions hold."""
        if self._wait_set is None:
            time.sleep(timeout_sec)
            return
        self._wait_set.clear_entities()
        for subscription in self._recorded:
            self._wait_set.add_subscription(subscription.handle)
        self._wait_set.wait(int(timeout_sec * 1e9))
        if not self._wait_set.get_ready_entities("subscription"):
            return
        time.sleep(GATHER_PERIOD)
        for subscription in self._recorded:
            while (taken := subscription.handle.take_message(subscription.msg_type, True)) is not None:
                subscription.callback(*taken)

    def _write(self, topic: str, data: bytes, info: dict) -> None:
        with self._lock:
            if self._finished:
                return
            self._writer.add_message(self._channels[topic], log_time=info["received_timestamp"], data=data,
                                     publish_time=info["source_timestamp"], sequence=self.counts[topic])  # fmt: skip
            self.counts[topic] += 1

    def stop(self) -> None:
        with self._lock:
            if self._finished:
                return
            self._finished = True
            self._writer.finish()
            self._file.close()
        self.get_logger().info(f"recorded {sum(self.counts.values())} messages on {len(self.counts)} topics in "
                               f"{self.output}")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    from rclpy.utilities import remove_ros_args

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", required=True, help="the .mcap file to write")
    parser.add_argument("--topics", nargs="*", default=[], help="topics to record (default: every topic)")
    args = parser.parse_args(remove_ros_args(sys.argv)[1:] if argv is None else argv)
    rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    # a flag, not an exception: one raised in the middle of a write would leave the file unfinishable
    stopping = threading.Event()
    for stop_signal in (signal.SIGINT, signal.SIGTERM):
        signal.signal(stop_signal, lambda *_: stopping.set())
    recorder = None
    try:
        recorder = McapRecorder(Path(args.output), args.topics)
        recorder.spin(stopping.is_set)
    finally:
        if recorder is not None:
            recorder.stop()
            recorder.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
