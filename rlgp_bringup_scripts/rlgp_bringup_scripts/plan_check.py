"""Independent checks of a plan: the symbolic goal by replaying effects, limits from the time stamps, and
robot-furniture clearance in pybullet (not coal, which the planner itself uses) at fine resolution."""
from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p

from rlgp_reachability_srv.robot_model import RobotModel
from rlgp_reachability_srv.world import World, load_into_pybullet

KNOB_SWITCHES = ("grasp_knob", "open_drawer", "close_drawer")


@dataclass(frozen=True)
class PlanCheck:
    goal_reached: bool
    within_position_limits: bool
    max_velocity_ratio: float          # <= 1 when the velocity limits hold
    min_clearance: float               # m, smallest robot-furniture signed distance found by pybullet
    min_clearance_time: float          # s, where
    problems: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.problems


def replay(problem, actions):
    """The state after applying every action's effects from the problem's initial state (raises if one is
    not applicable)."""
    state = problem.init
    for action in actions:
        state = action.apply(state)
    return state


def pybullet_clearance(robot: RobotModel, world: World, trajectory, action_kinds: list[str],
                       resolution: float = 0.01) -> tuple[float, float]:
    """Smallest robot-furniture distance along the trajectory, interpolated so no joint moves more than
    `resolution` (m or rad) between checks. Movable objects are left out (the hand grasps them), and so is the
    drawer in the phases that end or start at a knob switch, where the hand holds its knob by design."""
    client = p.connect(p.DIRECT)
    try:
        with tempfile.TemporaryDirectory() as scratch:
            urdf = Path(scratch) / "robot.urdf"
            urdf.write_text(robot.urdf_text)
            body = p.loadURDF(str(urdf), useFixedBase=True, flags=p.URDF_USE_IMPLICIT_CYLINDER, physicsClientId=client)
        joints = {p.getJointInfo(body, j, physicsClientId=client)[1].decode(): j
                  for j in range(p.getNumJoints(body, physicsClientId=client))}
        scene = load_into_pybullet(world, client)
        furniture = [(body_id, -1) for name, body_id in scene.body_ids.items() if not world.bodies[name].movable]
        drawer_links = sorted(set(scene.drawer_joint.values()))
        for body_id, joint in drawer_links:
            furniture += [(body_id, j) for j in range(p.getNumJoints(body_id, physicsClientId=client))
                          if (body_id, j) not in drawer_links]
        worst, worst_time = math.inf, 0.0
        for k in range(len(trajectory.times) - 1):
            phase = int(trajectory.phase_index[k + 1])
            near_knob = any(0 <= i < len(action_kinds) and action_kinds[i] in KNOB_SWITCHES for i in (phase, phase - 1))
            pairs = furniture + ([] if near_knob else drawer_links)
            q1, q2 = trajectory.q[k], trajectory.q[k + 1]
            steps = max(1, int(np.ceil(np.max(np.abs(robot.difference(q1, q2))) / resolution)))
            for q in robot.interpolate(q1, q2, steps):
                for name, value in robot.full_joint_values(q, float(trajectory.gripper[k])).items():
                    p.resetJointState(body, joints[name], value, physicsClientId=client)
                for body_id, link in pairs:
                    for point in p.getClosestPoints(body, body_id, 0.05, linkIndexB=link, physicsClientId=client):
                        if point[8] < worst:
                            worst, worst_time = point[8], float(trajectory.times[k])
        return worst, worst_time
    finally:
        p.disconnect(client)


def check_plan(robot: RobotModel, world: World, problem, plan, contact_tolerance: float = 3e-3) -> PlanCheck:
    problems = []
    try:
        goal_reached = problem.is_goal(replay(problem, plan.actions))
    except Exception as error:          # an inapplicable action is a failed plan, reported, not raised
        goal_reached = False
        problems.append(f"actions do not replay: {error}")
    if not goal_reached:
        problems.append("the actions do not reach the goal")
    trajectory = plan.trajectory
    q, times = trajectory.q, trajectory.times
    finite = np.isfinite(robot.lower)
    within = bool(np.all(q[:, finite] >= robot.lower[finite] - 1e-6) and np.all(q[:, finite] <= robot.upper[finite] + 1e-6))
    if not within:
        problems.append("joint position limits violated")
    if not np.all(np.diff(times) > 0):
        problems.append("time stamps are not increasing")
        ratio = math.inf
    else:
        velocity = np.abs(np.diff(q, axis=0)) / np.diff(times)[:, None]
        ratio = float(np.max(velocity / robot.velocity_limits))
    if ratio > 1 + 1e-3:
        problems.append(f"velocity limits exceeded ({ratio:.3f} x the limit)")
    clearance, when = pybullet_clearance(robot, world, trajectory, [a.switch.kind for a in plan.actions])
    if clearance < -contact_tolerance:
        problems.append(f"robot penetrates furniture by {-clearance:.4f} m at t = {when:.2f} s (pybullet)")
    return PlanCheck(goal_reached, within, ratio, clearance, when, tuple(problems))
