"""The CallbackPool executor every multi-threaded R-LGP node spins (ros_node_runner.py): sensor callbacks keep their
rate while another callback blocks, each ready callback runs once, coroutine callbacks that await a service work, and
a callback's exception ends the spin as with rclpy's executors. Real rclpy nodes in one process over DDS."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")

pytest.importorskip("rlgp_interfaces", reason="run rlgp_bringup_scripts/scripts/setup_env.sh to build the interfaces")

from rclpy.action import ActionClient, ActionServer  # noqa: E402
from rclpy.callback_groups import ReentrantCallbackGroup  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from rlgp_interfaces.action import ExecutePlan  # noqa: E402
from rlgp_ros_common.ros_node_runner import CallbackPool  # noqa: E402

pytestmark = pytest.mark.integration

RATE = 100.0  # Hz, as the HSR's joint states and odometry
BLOCK = 2.0  # s a callback holds its thread
SENSOR_TOPICS = ("/pool_test/joint_states", "/pool_test/odometry")
SENSOR_PUBLISHER = f"""
import time, rclpy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("pool_test_sensors")
publishers = [node.create_publisher(JointState, topic, 10) for topic in {SENSOR_TOPICS!r}]
try:
    while True:
        for publisher in publishers:
            publisher.publish(JointState(name=["arm_lift_joint"], position=[0.0]))
        time.sleep({1.0 / RATE})
except KeyboardInterrupt:
    pass
"""


@pytest.fixture
def context():
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    yield context
    rclpy.shutdown(context=context)


class Spinner:
    """A node on a CallbackPool spun by a background thread (as run_node does, in short spin_once calls)."""

    def __init__(self, context, threads: int = 4):
        self.node = rclpy.create_node("callback_pool_test", context=context)
        self.pool = CallbackPool(threads, context=context)
        self.pool.add_node(self.node)
        self.errors: list[BaseException] = []
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.pool.spin_once(timeout_sec=0.1)
            except Exception as error:  # noqa: BLE001 - the test looks at what the spin raised
                self.errors.append(error)

    def __enter__(self) -> "Spinner":
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self.thread.join(timeout=5.0)
        self.pool.shutdown(timeout_sec=5.0)
        self.node.destroy_node()


def test_a_running_action_goal_does_not_delay_a_100_hz_subscription(context):
    """The executor node's situation: an action goal's execute callback holds a thread for the whole execution,
    sending feedback at 10 Hz, while joint states arrive at 100 Hz."""
    with Spinner(context) as spinner:
        node = spinner.node
        group = ReentrantCallbackGroup()
        received: dict[str, list[float]] = {topic: [] for topic in SENSOR_TOPICS}
        for topic in SENSOR_TOPICS:
            node.create_subscription(
                JointState,
                topic,
                lambda m, topic=topic: received[topic].append(time.monotonic()),
                qos_profile_sensor_data,
                callback_group=group,
            )
        started = threading.Event()

        def execute(goal_handle):
            started.set()
            end = time.monotonic() + BLOCK
            while time.monotonic() < end:
                goal_handle.publish_feedback(ExecutePlan.Feedback(progress=0.5))
                time.sleep(0.1)
            goal_handle.succeed()
            return ExecutePlan.Result(success=True, message="held")

        ActionServer(node, ExecutePlan, "/pool_test/execute", execute, callback_group=group)
        client = ActionClient(node, ExecutePlan, "/pool_test/execute", callback_group=group)
        assert client.wait_for_server(timeout_sec=10.0)
        publisher = subprocess.Popen([sys.executable, "-c", SENSOR_PUBLISHER], env=dict(os.environ))
        try:
            deadline = time.monotonic() + 20.0
            while not all(received.values()) and time.monotonic() < deadline:
                time.sleep(0.01)
            assert all(received.values()), "the subscriptions never received a message"
            sent = client.send_goal_async(ExecutePlan.Goal())
            assert started.wait(5.0), "the goal did not start"
            start = time.monotonic()
            while not sent.done() and time.monotonic() < start + 5.0:
                time.sleep(0.01)
            assert sent.done() and sent.result().accepted, "the goal was not accepted"
            result = sent.result().get_result_async()
            while not result.done() and time.monotonic() < start + 10.0:
                time.sleep(0.01)
        finally:
            publisher.terminate()
            publisher.wait(timeout=10.0)
        assert result.done() and result.result().result.success
        for topic, times in received.items():
            during = [t for t in times if start <= t <= start + BLOCK]
            gaps = [b - a for a, b in zip(during, during[1:])]
            # 2 s at 100 Hz: about 200 messages; under rclpy's MultiThreadedExecutor gaps of 0.5-2.6 s opened here
            assert len(during) > 0.5 * RATE * BLOCK, f"only {len(during)} messages on {topic} while a goal ran"
            assert max(gaps) < 0.25, f"largest gap between callbacks on {topic}: {max(gaps):.3f} s"
        assert not spinner.errors


def test_every_ready_message_is_handled_once(context):
    with Spinner(context) as spinner:
        node = spinner.node
        seen: list[int] = []
        node.create_subscription(
            JointState,
            "/pool_test/count",
            lambda m: seen.append(int(m.position[0])),
            100,
            callback_group=ReentrantCallbackGroup(),
        )
        publisher = node.create_publisher(JointState, "/pool_test/count", 100)
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)  # discovery of both ends
        for k in range(300):
            publisher.publish(JointState(name=["k"], position=[float(k)]))
            time.sleep(0.001)
        deadline = time.monotonic() + 10.0
        while len(seen) < 300 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.2)
        assert sorted(seen) == list(range(300)), f"{len(seen)} callbacks for 300 messages"


def test_a_coroutine_callback_awaits_a_service_in_the_same_pool(context):
    with Spinner(context, threads=2) as spinner:
        node = spinner.node
        group = ReentrantCallbackGroup()
        node.create_service(
            Trigger,
            "/pool_test/inner",
            lambda request, response: Trigger.Response(success=True, message="inner"),
            callback_group=group,
        )
        inner = node.create_client(Trigger, "/pool_test/inner", callback_group=group)

        async def outer(request, response):
            answer = await inner.call_async(Trigger.Request())
            response.success, response.message = answer.success, f"outer saw {answer.message}"
            return response

        node.create_service(Trigger, "/pool_test/outer", outer, callback_group=group)
        client = node.create_client(Trigger, "/pool_test/outer", callback_group=group)
        assert client.wait_for_service(timeout_sec=10.0) and inner.wait_for_service(timeout_sec=10.0)
        future = client.call_async(Trigger.Request())
        deadline = time.monotonic() + 10.0
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert future.done(), "the nested service call never completed"
        assert future.result().message == "outer saw inner"


def test_a_callback_exception_ends_the_spin_with_that_exception(context):
    with Spinner(context) as spinner:

        def fail() -> None:
            raise ValueError("callback broke")

        timer = spinner.node.create_timer(0.05, fail)
        deadline = time.monotonic() + 5.0
        while not spinner.errors and time.monotonic() < deadline:
            time.sleep(0.01)
        timer.cancel()
        assert spinner.errors and isinstance(spinner.errors[0], ValueError)
        assert str(spinner.errors[0]) == "callback broke"


def test_the_rclpy_defect_the_pool_works_around_is_still_there(context):
    """Canary for ros2/rclpy#1452 (fixed on rolling by #1547, rclpy 10.0.4; not in Jazzy's 7.1.6 that this project
    installs): rclpy's MultiThreadedExecutor hands a task that waits for a free thread to its thread pool again on
    every wake-up. When this test fails, the installed rclpy submits each task once: check that
    test_a_running_action_goal_does_not_delay_a_100_hz_subscription passes with rclpy's executor (bench_executor
    compares both), then CallbackPool can go."""
    from collections import Counter

    from rclpy.executors import MultiThreadedExecutor

    node = rclpy.create_node("callback_pool_canary", context=context)
    executor = MultiThreadedExecutor(num_threads=2, context=context)
    executor.add_node(node)
    thread_pool = getattr(executor, "_executor", None)
    assert thread_pool is not None, "rclpy's MultiThreadedExecutor has no _executor pool any more: see the docstring"
    submits: Counter[int] = Counter()
    submit = thread_pool.submit

    def counting_submit(task, *args, **kwargs):
        submits[id(task)] += 1
        return submit(task, *args, **kwargs)

    thread_pool.submit = counting_submit
    node.create_subscription(
        JointState, "/pool_canary/slow", lambda m: time.sleep(0.3), 100, callback_group=ReentrantCallbackGroup()
    )
    publisher = node.create_publisher(JointState, "/pool_canary/slow", 100)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)  # discovery of both ends
        for _ in range(10):  # two threads, each callback 0.3 s: most tasks wait for a thread
            publisher.publish(JointState(name=["k"], position=[0.0]))
            time.sleep(0.01)
        time.sleep(2.0)
    finally:
        stop.set()
        spinner.join(timeout=5.0)
        executor.shutdown(timeout_sec=5.0)
        node.destroy_node()
    assert submits, "no callback ran: the test did not exercise the executor"
    assert max(submits.values()) > 1, (
        f"every task was submitted once ({len(submits)} tasks): the upstream fix is installed, see the docstring"
    )
