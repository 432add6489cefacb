"""Independent checks of a plan: the symbolic goal by replaying effects, limits from the time stamps, and
robot-furniture clearance in pybullet (not coal, which the planner itself uses) at fine resolution: every link keeps
at least half its margin (clearance.Margins), so a trajectory that touches or penetrates furniture fails."""

from __future__ import annotations

import dataclasses
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p

from rlgp_core.robot_model import RobotModel
from rlgp_core.world import World
from rlgp_planner.clearance import Margins, lever_arms, sweep_checks
from rlgp_planner.collision_model import planar_discs

from .pybullet_scene import load_into_pybullet

KNOB_SWITCHES = ("grasp_knob", "open_drawer", "close_drawer")


@dataclass(frozen=True)
class Clearance:
    """The least robot-furniture signed distance pybullet finds along a trajectory, and where: the time, the robot
    link and the furniture body (a drawer by its name); `shortfall` is the worst (required - clearance) over all
    pairs (> 0: a pair came nearer than half its margin), with its own time, link and body."""

    distance: float = math.inf
    time: float = 0.0
    link: str = ""
    body: str = ""
    shortfall: float = -math.inf
    shortfall_time: float = 0.0
    shortfall_link: str = ""
    shortfall_body: str = ""


@dataclass(frozen=True)
class PlanCheck:
    goal_reached: bool
    within_position_limits: bool
    max_velocity_ratio: float  # <= 1 when the velocity limits hold
    clearance: Clearance  # pybullet's least robot-furniture distance, and where
    problems: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def min_clearance(self) -> float:
        return self.clearance.distance


def replay(problem, actions):
    """The state after applying every action's effects from the problem's initial state (raises if one is
    not applicable)."""
    state = problem.init
    for action in actions:
        state = action.apply(state)
    return state


def pybullet_clearance(
    robot: RobotModel, world: World, trajectory, action_kinds: list[str], margins: Margins = Margins()
) -> Clearance:
    """Robot-furniture distances along the trajectory, against half the margin of each link (planar parts: base,
    the rest: arm). Interpolated so that no robot point moves more than margins.sweep_step / 2 between checks (the
    planner's sweep bound at twice its resolution). Movable objects are left out (the hand grasps them), and so
    is the drawer in the phases that end or start at a knob switch, where the hand holds its knob by design."""
    planar_links = {
        robot.model.frames[o.parentFrame].name
        for o in robot.geometry_model.geometryObjects
        if o.name in planar_discs(robot, 0.03)[1]
    }
    lever = lever_arms(robot)
    reach = 2 * max(margins.base, margins.arm)  # the least clearance is reported up to here
    client = p.connect(p.DIRECT)
    try:
        with tempfile.TemporaryDirectory() as scratch:
            urdf = Path(scratch) / "robot.urdf"
            urdf.write_text(robot.urdf_text_for_loading_elsewhere())
            body = p.loadURDF(str(urdf), useFixedBase=True, flags=p.URDF_USE_IMPLICIT_CYLINDER, physicsClientId=client)
        joints = {
            p.getJointInfo(body, j, physicsClientId=client)[1].decode(): j
            for j in range(p.getNumJoints(body, physicsClientId=client))
        }
        link_names = {
            j: p.getJointInfo(body, j, physicsClientId=client)[12].decode()
            for j in range(p.getNumJoints(body, physicsClientId=client))
        }
        link_names[-1] = p.getBodyInfo(body, physicsClientId=client)[0].decode()
        required = {
            index: (margins.base if name in planar_links else margins.arm) / 2 for index, name in link_names.items()
        }
        scene = load_into_pybullet(world, client)
        names = {body_id: name for name, body_id in scene.body_ids.items()}
        furniture = [
            (body_id, -1, names[body_id]) for name, body_id in scene.body_ids.items() if not world.bodies[name].movable
        ]
        drawer_links = [(body_id, joint, drawer) for drawer, (body_id, joint) in sorted(scene.drawer_joint.items())]
        drawer_pairs = {(b, j) for b, j, _ in drawer_links}
        for body_id, joint, _ in drawer_links:
            furniture += [
                (body_id, j, names[body_id])
                for j in range(p.getNumJoints(body_id, physicsClientId=client))
                if (body_id, j) not in drawer_pairs
            ]
        least = Clearance()
        for k in range(len(trajectory.times) - 1):
            phase = int(trajectory.phase_index[k + 1])
            near_knob = any(0 <= i < len(action_kinds) and action_kinds[i] in KNOB_SWITCHES for i in (phase, phase - 1))
            pairs = furniture + ([] if near_knob else drawer_links)
            q1, q2 = trajectory.q[k], trajectory.q[k + 1]
            steps = 2 * sweep_checks(lever, robot.difference(q1, q2), margins.sweep_step)
            for s, q in zip(np.linspace(0.0, 1.0, steps + 1), robot.interpolate(q1, q2, steps)):
                when = float(trajectory.times[k] + s * (trajectory.times[k + 1] - trajectory.times[k]))
                for name, value in robot.full_joint_values(q, float(trajectory.gripper[k])).items():
                    p.resetJointState(body, joints[name], value, physicsClientId=client)
                for body_id, link, what in pairs:
                    for point in p.getClosestPoints(body, body_id, reach, linkIndexB=link, physicsClientId=client):
                        distance, robot_link = point[8], point[3]
                        if distance < least.distance:
                            least = dataclasses.replace(
                                least, distance=distance, time=when, link=link_names[robot_link], body=what
                            )
                        if required[robot_link] - distance > least.shortfall:
                            least = dataclasses.replace(
                                least,
                                shortfall=required[robot_link] - distance,
                                shortfall_time=when,
                                shortfall_link=link_names[robot_link],
                                shortfall_body=what,
                            )
        return least
    finally:
        p.disconnect(client)


def check_plan(robot: RobotModel, world: World, problem, plan, margins: Margins = Margins()) -> PlanCheck:
    """Goal, limits and clearance: every robot link keeps at least half its margin (Margins: base for the planar
    parts, arm for the rest) from furniture all along the trajectory; no penetration is accepted."""
    problems = []
    try:
        goal_reached = problem.is_goal(replay(problem, plan.actions))
    except Exception as error:  # an inapplicable action is a failed plan, reported, not raised
        goal_reached = False
        problems.append(f"actions do not replay: {error}")
    if not goal_reached:
        problems.append("the actions do not reach the goal")
    trajectory = plan.trajectory
    q, times = trajectory.q, trajectory.times
    finite = np.isfinite(robot.lower)
    within = bool(
        np.all(q[:, finite] >= robot.lower[finite] - 1e-6) and np.all(q[:, finite] <= robot.upper[finite] + 1e-6)
    )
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
    clearance = pybullet_clearance(robot, world, trajectory, [a.switch.kind for a in plan.actions], margins)
    if clearance.shortfall > 0:
        got = clearance.shortfall_link, clearance.shortfall_body, clearance.shortfall_time
        problems.append(
            f"robot link '{got[0]}' comes within {clearance.shortfall:.4f} m short of half its margin of "
            f"'{got[1]}' at t = {got[2]:.2f} s (least clearance {clearance.distance:.4f} m: "
            f"'{clearance.link}' to '{clearance.body}' at t = {clearance.time:.2f} s; pybullet)"
        )
    return PlanCheck(goal_reached, within, ratio, clearance, tuple(problems))
