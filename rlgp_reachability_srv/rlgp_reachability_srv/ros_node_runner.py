"""The main loop every R-LGP node shares: spin until Ctrl-C or SIGTERM, then stop the node's work cleanly.

rclpy's own signal handler would shut the context down at once, under a running plan or execution; here a
KeyboardInterrupt reaches the loop instead, the node's stop() ends its work (an executor publishes its holds, the
service saves its graph), and only then does rclpy shut down. Both signals are installed explicitly: a process
started in the background of a shell script inherits SIGINT ignored.
"""
from __future__ import annotations

import signal
import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .errors import RlgpError

EXECUTOR_SHUTDOWN_WAIT = 15.0   # s for callbacks still running when the node stops


def run_node(make_node: Callable[[], Node], name: str, args: list[str] | None = None, threads: int = 4) -> int:
    """Exit code: 0 after a clean stop, 2 when the node refused its start-up parameters (message on stderr)."""
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    for stop_signal in (signal.SIGINT, signal.SIGTERM):
        signal.signal(stop_signal, signal.default_int_handler)
    node = executor = None
    try:
        node = make_node()
        executor = MultiThreadedExecutor(num_threads=threads) if threads > 1 else SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)     # returns often, so a KeyboardInterrupt gets through
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RlgpError as error:
        print(f"{name}: {error}", file=sys.stderr)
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
