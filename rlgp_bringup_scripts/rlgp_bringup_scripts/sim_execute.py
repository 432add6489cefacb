"""A planned trajectory run on the pybullet simulator core (SimRobot) as the executor node streams it, without ROS:
the same checked plan (execution.build_execution_plan), started from the measured state after the executor's
start delay, split into the base, arm and gripper streams on one stamp. Records whether the goal holds in the
simulation (objects where the goal says), the robot-furniture contact events and the least clearance seen."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pybullet as p

from rlgp_core.errors import ConfigError
from rlgp_core.robot_model import RobotModel
from rlgp_core.world import World
from rlgp_planner.execution import (
    JointGroups,
    RobotState,
    StartSpeeds,
    Tolerances,
    build_execution_plan,
    split_plan,
)
from rlgp_planner.grasp_geometry import support_region

from .sim_robot import SimRobot

START_DELAY = 0.5  # s, the executor node's default start_delay
SETTLE_TIME = 1.0  # s simulated after the last point (objects come to rest)
SAMPLE_PERIOD = 0.05  # s between clearance measurements (physics steps are counted for contacts anyway)
CLEARANCE_REACH = 0.1  # m, farther furniture is not measured
GOAL_HEIGHT = 0.15  # m, an object's centre at most this far above its support's surface (the tallest is 0.2 m)
CLOSED_OPENING = 0.01  # m, a drawer counts as closed up to this opening


@dataclass(frozen=True)
class SimExecution:
    goal_met: bool
    goals: tuple[tuple[str, bool, str], ...]  # (what, met, where the object is)
    contact_events: int  # robot-furniture contact episodes (SimRobot's count)
    min_clearance: float  # m, least robot-furniture distance measured (inf: none within reach)
    min_clearance_time: float  # s after the plan's start
    min_clearance_link: str
    min_clearance_body: str

    @property
    def ok(self) -> bool:
        return self.goal_met and self.contact_events == 0


def goal_report(
    world: World, positions: dict[str, np.ndarray], openings: dict[str, float] | None = None
) -> list[tuple[str, bool, str]]:
    """Each goal fact against the simulator's ground truth: 'on' / 'in' when the object's centre lies over the
    target's support region (a drawer's where the simulator left it) and 0 .. GOAL_HEIGHT above its surface;
    'open' / 'closed' from the drawer openings, when given."""
    openings = openings or {}
    current = world
    for name, opening in openings.items():
        current = current.with_drawer_opening(name, float(np.clip(opening, 0.0, world.drawers[name].max_opening)))
    report = []
    for fact in world.goal:
        if fact[0] in ("open", "closed"):
            if fact[1] not in openings:
                continue
            opening = openings[fact[1]]
            met = (
                opening <= CLOSED_OPENING if fact[0] == "closed" else opening >= world.drawers[fact[1]].max_opening / 2
            )
            report.append((f"{fact[1]} {fact[0]}", bool(met), f"opening {opening:.3f} m"))
            continue
        if fact[0] not in ("on", "in"):
            continue
        name, target = fact[1], fact[2]
        position = positions.get(name)
        if position is None:
            report.append((f"{name} {fact[0]} {target}", False, "no ground truth"))
            continue
        X_WS, half = support_region(current, target)
        local = np.linalg.inv(X_WS) @ np.r_[position, 1.0]
        inside = bool(np.all(np.abs(local[:2]) <= half) and 0.0 <= local[2] <= GOAL_HEIGHT)
        report.append((f"{name} {fact[0]} {target}", inside, f"at {np.round(position, 3).tolist()}"))
    return report


def _measured(sim: SimRobot, gripper_joint: str) -> RobotState:
    q = sim.planning_configuration()
    gripper = sim.state().joint_positions[gripper_joint]
    return RobotState(q[:3], q[3:], gripper)


def execute_in_sim(
    robot: RobotModel, world: World, trajectory, on_sample: Callable[[SimRobot, float], None] | None = None
) -> SimExecution:
    """`on_sample(sim, t)` is called every SAMPLE_PERIOD of simulated time, t from the plan's start (a video's
    frames)."""
    gripper_joint = robot.config.gripper_joint
    if gripper_joint is None:  # as SimRobot refuses it
        raise ConfigError(f"robot config {robot.config.source}: the simulator needs a gripper joint (field 'gripper')")
    names = list(robot.joint_names) + [gripper_joint]
    # the controllers of this robot, as an executor node configured for it streams them (the HSR's by default)
    groups = JointGroups(robot.config.base_joints, robot.config.arm_joints, gripper_joint)
    plan = build_execution_plan(names, trajectory.times, np.column_stack([trajectory.q, trajectory.gripper]), groups)
    with SimRobot(robot, world) as sim:
        # the executor node's default start check and start speeds
        plan = plan.starting_from(_measured(sim, gripper_joint), Tolerances(), StartSpeeds())
        start = sim.time + START_DELAY
        for stream in split_plan(plan):
            sim.command(stream.group, stream.joint_names, stream.times, stream.positions, start_time=start)
        link_names = {
            j: p.getJointInfo(sim.body, j, physicsClientId=sim.client)[12].decode()
            for j in range(p.getNumJoints(sim.body, physicsClientId=sim.client))
        }
        link_names[-1] = p.getBodyInfo(sim.body, physicsClientId=sim.client)[0].decode()
        furniture = {body_id: name for name, body_id in sim.scene.body_ids.items() if not world.bodies[name].movable}
        drawer_of = {key: name for name, key in sim.scene.drawer_joint.items()}
        least = (math.inf, 0.0, "", "")
        steps = max(1, int(round(SAMPLE_PERIOD / sim.dt)))
        while sim.time < start + plan.duration + SETTLE_TIME:
            sim.step(steps)
            if on_sample is not None:
                on_sample(sim, sim.time - start)
            state = sim.state()
            for body_id, name in furniture.items():
                for point in p.getClosestPoints(sim.body, body_id, CLEARANCE_REACH, physicsClientId=sim.client):
                    link = drawer_of.get((body_id, point[4]))
                    # the hand holds a knob by design: the drawer it holds is not furniture to keep off
                    if link is not None and world.drawers[link].knob_name == state.held_object:
                        continue
                    if point[8] < least[0]:
                        least = (point[8], sim.time - start, link_names[point[3]], link or name)
        final = sim.state()
        goals = goal_report(world, {name: X[:3, 3] for name, X in final.object_poses.items()}, final.drawer_openings)
        return SimExecution(all(met for _, met, _ in goals), tuple(goals), final.contact_events, *least)
