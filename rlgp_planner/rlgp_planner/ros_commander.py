"""A blocking Python facade over the planner's and the executor's actions, in the style of nav2_simple_commander.

    commander = PlannerCommander()
    commander.wait_until_ready(timeout=30.0)
    result = commander.plan("/path/to/pick_and_place.yaml", time_budget=60.0)   # PlanTask.Result
    if result.success:
        commander.execute(result.plan)                                          # ExecutePlan.Result
    commander.destroy()

plan() and execute() block until the result comes (wait=False: return at once after sending; then poll
is_task_complete(), read feedback(), cancel(), and take result()). One task at a time per commander. A goal the server
rejects or that gets no result in time comes back as a result with success=false and a message, like a failed plan.
The commander is an rclpy Node; it calls rclpy.init() itself when rclpy is not initialised yet (and shuts it down in
destroy()), and it spins only while one of its methods runs.
"""

from __future__ import annotations

import math
from typing import Any

import rclpy
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rclpy.action.client import ClientGoalHandle
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future

from rlgp_core.errors import QueryError
from rlgp_interfaces.action import ExecutePlan, PlanTask
from rlgp_interfaces.msg import Plan
from rlgp_ros_common.messages import stamp_seconds

NODE_DEFAULT_BUDGET = 60.0  # s: the planner node's default time_budget, assumed when a goal leaves it to the node
RESULT_MARGIN = 120.0  # s on top of the budget or plan duration: world loading, a last candidate, start-up
SEND_TIMEOUT = 10.0  # s for the server to accept or reject a goal
POLL_PERIOD = 0.1  # s is_task_complete() spins for


class PlannerCommander(Node):
    def __init__(
        self,
        node_name: str = "planner_commander",
        plan_action: str = "/planner/plan_task",
        execute_action: str = "/executor/execute_plan",
    ):
        self._owns_rclpy = not rclpy.ok()
        if self._owns_rclpy:
            rclpy.init()
        super().__init__(node_name)
        self._action_names = {PlanTask: plan_action, ExecutePlan: execute_action}
        self._actions = {kind: ActionClient(self, kind, name) for kind, name in self._action_names.items()}
        self._spinner = SingleThreadedExecutor(context=self.context)
        self._spinner.add_node(self)
        self._goal_handle: ClientGoalHandle | None = None
        self._result_future: Future | None = None
        self._feedback: Any = None  # the running action's Feedback message
        self._result: Any = None  # the action's Result message
        self._status: int | None = None

    # ----- readiness -------------------------------------------------------------------------------------------
    def wait_until_ready(self, timeout: float = 30.0, executor: bool = False) -> bool:
        """True when the planner's action server (and, with executor=True, the executor's) is up within timeout s."""
        kinds = [PlanTask] + ([ExecutePlan] if executor else [])
        missing = [self._action_names[k] for k in kinds if not self._actions[k].wait_for_server(timeout_sec=timeout)]
        if missing:
            self.get_logger().warning(f"not ready within {timeout:.1f} s: {missing}")
        return not missing

    # ----- tasks -----------------------------------------------------------------------------------------------
    def plan(
        self,
        world_file: str,
        task_file: str = "",
        heuristic: str = "reachability",
        time_budget: float = 60.0,
        seed: int = 0,
        wait: bool = True,
        timeout: float | None = None,
    ) -> PlanTask.Result | None:
        """Plans a task on the planner node. An empty heuristic, a zero budget or a zero seed take the node's
        defaults. timeout None: the budget (the node's default assumed for 0) plus RESULT_MARGIN."""
        goal = PlanTask.Goal(
            world_file=str(world_file),
            task_file=str(task_file),
            heuristic=heuristic,
            time_budget=float(time_budget),
            seed=int(seed),
        )
        if timeout is None:
            budget = time_budget if math.isfinite(time_budget) and time_budget > 0 else NODE_DEFAULT_BUDGET
            timeout = budget + RESULT_MARGIN
        return self._run(PlanTask, goal, wait, timeout)

    def execute(self, plan: Plan, wait: bool = True, timeout: float | None = None) -> ExecutePlan.Result | None:
        """Executes a Plan message on the executor node. timeout None: the plan's duration plus RESULT_MARGIN."""
        if timeout is None:
            points = plan.trajectory.points
            last = points[-1].time_from_start if points else None
            timeout = (stamp_seconds(last) if last else 0.0) + RESULT_MARGIN
        return self._run(ExecutePlan, ExecutePlan.Goal(plan=plan), wait, timeout)

    def is_task_complete(self) -> bool:
        """True when no task runs (any more); spins for up to POLL_PERIOD to find out."""
        if self._result_future is None:
            return True
        self._spinner.spin_until_future_complete(self._result_future, timeout_sec=POLL_PERIOD)
        return self._collect()

    def feedback(self):
        """The latest feedback of the running or last task (PlanTask.Feedback or ExecutePlan.Feedback), or None."""
        if self._result_future is not None:
            self._spinner.spin_until_future_complete(self._result_future, timeout_sec=0.0)
            self._collect()
        return self._feedback

    def result(self):
        """The result of the last finished task (PlanTask.Result or ExecutePlan.Result), None while one runs."""
        return self._result

    def status(self) -> int | None:
        """action_msgs GoalStatus of the last finished task (STATUS_SUCCEEDED, _ABORTED, _CANCELED), or None."""
        return self._status

    def cancel(self, timeout: float = 30.0) -> bool:
        """Cancels the running task and waits up to timeout s for its final result; True if the server accepted."""
        result_future = self._result_future  # None: _collect() would say the task is over
        if self._goal_handle is None or result_future is None or self._collect():
            return False
        future = self._goal_handle.cancel_goal_async()
        self._spinner.spin_until_future_complete(future, timeout_sec=min(timeout, SEND_TIMEOUT))
        accepted = future.done() and len(future.result().goals_canceling) > 0
        self._spinner.spin_until_future_complete(result_future, timeout_sec=timeout)
        self._collect()
        return accepted

    def destroy(self) -> None:
        """Cancels a running task, destroys the node and shuts rclpy down if this commander started it."""
        if self._goal_handle is not None and not self._collect():
            self.cancel(timeout=2.0)
        for client in self._actions.values():
            client.destroy()
        self._spinner.remove_node(self)
        self._spinner.shutdown()
        self.destroy_node()
        if self._owns_rclpy and rclpy.ok():
            rclpy.shutdown()

    # ----- plumbing --------------------------------------------------------------------------------------------
    def _run(self, kind: type[Any], goal, wait: bool, timeout: float):
        if not self._collect():
            raise QueryError("PlannerCommander: a task is still running; wait for is_task_complete() or cancel() it")
        client, name = self._actions[kind], self._action_names[kind]
        self._feedback, self._result, self._status = None, None, None
        if not client.wait_for_server(timeout_sec=SEND_TIMEOUT):
            return self._fail(kind, f"action server {name} is not available (is its node running?)", wait)
        sent = client.send_goal_async(goal, feedback_callback=self._on_feedback)
        self._spinner.spin_until_future_complete(sent, timeout_sec=SEND_TIMEOUT)
        if not sent.done():
            return self._fail(kind, f"{name} did not answer the goal within {SEND_TIMEOUT:.0f} s", wait)
        handle = sent.result()
        if not handle.accepted:
            return self._fail(
                kind, f"{name} rejected the goal: it serves one goal at a time, is another one running?", wait
            )
        result_future: Future = handle.get_result_async()
        self._goal_handle, self._result_future = handle, result_future
        if not wait:
            return None
        self._spinner.spin_until_future_complete(result_future, timeout_sec=timeout)
        if not self._collect():
            self.cancel(timeout=SEND_TIMEOUT)
            result = self.result()  # what cancel() collected, if anything
            final = f" (its final result: {result.message})" if result is not None else ""
            self._fail(kind, f"{name}: no result within {timeout:.1f} s; the goal was cancelled{final}", wait)
        return self._result

    def _fail(self, kind: type[Any], message: str, wait: bool):
        self.get_logger().warning(message)
        self._result, self._status = kind.Result(success=False, message=message), GoalStatus.STATUS_UNKNOWN
        return self._result if wait else None

    def _on_feedback(self, message) -> None:
        self._feedback = message.feedback

    def _collect(self) -> bool:
        """Takes the result when it has come; True when no task is running any more."""
        if self._result_future is None:
            return True
        if not self._result_future.done():
            return False
        response = self._result_future.result()
        self._result, self._status = response.result, response.status
        self._goal_handle = self._result_future = None
        return True
