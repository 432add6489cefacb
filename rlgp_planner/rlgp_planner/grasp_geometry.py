"""Geometry of the hand at a switch, without an NLP: the finger gap of a gripper value and back (finger_gap,
gripper_for_gap), the region an object may be released in (support_region) and a drawer's knob (knob_geometry), the
palm poses a grasp or release aims at (palm_poses_nearest_first, release_poses, settled_pose, palm_to_object), and
configurations that put the palm on a pose (pose_configuration, displaced_configuration).

The switch optimiser (level 2) builds and seeds its problems from these; path optimisation (level 3) uses the pose
configurations for its initial guesses, and the simulator's execution and plan checks use support_region.
"""

from __future__ import annotations

import math
import weakref
from typing import Sequence

import casadi as ca
import coal
import numpy as np
import pinocchio as pin

from rlgp_core.errors import QueryError
from rlgp_core.robot_model import MimicRule, RobotModel
from rlgp_core.world import Drawer, World

from .clearance import is_prismatic
from .collision_model import E_Z, Held, half_extent, hand_links

# ----------------------------------------------------------------------------------------------- gripper geometry


def _finger_rules(robot: RobotModel) -> list[MimicRule]:
    return [
        rule
        for rule in robot.structure.mimics
        if rule.source == robot.config.gripper_joint
        and robot.model.existJointName(rule.joint)
        and is_prismatic(robot, rule.joint)
    ]


_GAP_SAMPLES = 65  # gripper values at which a geometric gap is tabulated (piecewise linear between them)
_gap_tables: weakref.WeakKeyDictionary[RobotModel, tuple[np.ndarray, np.ndarray]] = weakref.WeakKeyDictionary()


def _gap_table(robot: RobotModel) -> tuple[np.ndarray, np.ndarray] | None:
    """(gripper values, gaps): the least coal distance between the fingertip geometries on either side of the hand
    frame's y axis, from closed to open at the home posture; None without fingertips on both sides."""
    if robot in _gap_tables:
        return _gap_tables[robot]
    tips = robot.fingertip_geometries()
    if not tips:
        return None
    geometry_model = robot.geometry_model
    data, geometry_data = robot.new_data(), pin.GeometryData(geometry_model)
    values = np.linspace(robot.config.gripper_closed, robot.config.gripper_open, _GAP_SAMPLES)
    X_EW = np.linalg.inv(robot.frame_pose(robot.home))
    gaps = []
    for value in values:
        pin.updateGeometryPlacements(
            robot.model, data, geometry_model, geometry_data, robot.full_configuration(robot.home, value)
        )
        placements = {k: geometry_data.oMg[k].homogeneous for k in tips}
        side = {k: (X_EW @ placements[k])[1, 3] for k in tips}
        pairs = [(a, b) for a in tips for b in tips if side[a] > 0 > side[b]]
        if not pairs:
            return None
        gaps.append(
            min(
                coal.distance(
                    geometry_model.geometryObjects[a].geometry,
                    coal.Transform3s(placements[a][:3, :3], placements[a][:3, 3]),
                    geometry_model.geometryObjects[b].geometry,
                    coal.Transform3s(placements[b][:3, :3], placements[b][:3, 3]),
                    coal.DistanceRequest(),
                    coal.DistanceResult(),
                )
                for a, b in pairs
            )
        )
    order = np.argsort(gaps)
    table = (values[order], np.maximum(np.asarray(gaps)[order], 0.0))
    _gap_tables[robot] = table
    return table


def palm_face(robot: RobotModel) -> float:
    """How far the hand reaches along the hand frame's z (the approach), its fingers left out, at the home posture:
    the face an object must stay off (HSR 0, its hand frame is on the palm; PR2 0.125 m, its frame at the wrist)."""
    geometry_model = robot.geometry_model
    data, geometry_data = robot.new_data(), pin.GeometryData(geometry_model)
    q_full = robot.full_configuration(robot.home, robot.config.gripper_open)
    pin.updateGeometryPlacements(robot.model, data, geometry_model, geometry_data, q_full)
    X_EW = np.linalg.inv(robot.frame_pose(robot.home))
    hand = hand_links(robot)
    reach = 0.0
    for k, item in enumerate(geometry_model.geometryObjects):
        if robot.model.frames[item.parentFrame].name in hand and not robot.moved_by_gripper(item.parentJoint):
            X_EG = X_EW @ geometry_data.oMg[k].homogeneous
            reach = max(reach, X_EG[2, 3] + half_extent(item.geometry, X_EG[:3, :3], E_Z))
    return float(reach)


def finger_gap(robot: RobotModel, gripper: float) -> float:
    """Distance between the finger inner faces at a gripper joint value: the sum of the prismatic finger joints that
    mimic the gripper joint (HSR: 2 x (0.0022 + 0.05435 hand_motor)); for turning fingers, the distance between
    the fingertips' collision geometries (PR2: 0.092 m open at 0.548 rad); without either the gripper joint is the
    gap itself."""
    rules = _finger_rules(robot)
    if rules:
        return float(sum(rule.multiplier * gripper + rule.offset for rule in rules))
    table = _gap_table(robot)
    if table is None:
        return float(gripper)
    values, gaps = table
    by_value = np.argsort(values)
    return float(np.interp(gripper, values[by_value], gaps[by_value]))


def gripper_for_gap(robot: RobotModel, gap: float) -> float:
    """Inverse of finger_gap: the gripper value whose fingers touch an object of width `gap`."""
    rules = _finger_rules(robot)
    if rules:
        slope = sum(rule.multiplier for rule in rules)
        return float((gap - sum(rule.offset for rule in rules)) / slope)
    table = _gap_table(robot)
    if table is None:
        return float(gap)
    values, gaps = table
    return float(np.interp(gap, gaps, values))


# ----------------------------------------------------------------------------------------------- support regions


def support_region(world: World, target: str) -> tuple[np.ndarray, np.ndarray]:
    """(X_WS, half_xy): frame S at the centre of the surface an object may stand on (z up) and the half extents of
    the region its footprint must stay in (a tray or drawer floor inside its walls, a table top, a box's top)."""
    if target in world.drawers:
        drawer = world.drawers[target]
        floor, wall = drawer.primitives[0], drawer.primitives[1].size[0]  # floor, then the front wall
        X_WS = drawer.X_WD @ floor.X_BP
        half = np.array(floor.size[:2]) / 2 - wall
    elif target in world.bodies and world.bodies[target].kind in ("tray", "table"):
        body = world.bodies[target]
        surface = body.primitives[0]  # the tray floor / table top comes first
        X_WS = body.X_WB @ surface.X_BP
        half = np.array(surface.size[:2]) / 2
        if body.kind == "tray":
            half -= body.primitives[1].size[0]  # rim thickness
    else:
        boxes = [g for g in world.collision_geometries() if g.name == target and isinstance(g.geometry, coal.Box)]
        if not boxes:
            raise QueryError(
                f"world '{world.name}': '{target}' is no support: valid targets are tables "
                f"{[b.name for b in world.tables()]}, trays {[b.name for b in world.trays()]}, drawers "
                f"{list(world.drawers)} or a box geometry name like 'cabinet/step1'"
            )
        X_WS = np.asarray(boxes[0].X_WG, float)
        half = np.asarray(boxes[0].geometry.halfSide, float)[:2]
    X_WS = X_WS.copy()
    X_WS[:3, 3] += X_WS[:3, 2] * (world.surface_height(target) - X_WS[2, 3]) / X_WS[2, 2]
    return X_WS, half


def knob_geometry(drawer: Drawer) -> str:
    """World geometry name of a drawer's knob (world.py puts the knob last)."""
    return f"{drawer.name}/{drawer.primitives[-1].name}"


# ----------------------------------------------------------------------------------------------- palm poses


def alignment(v: ca.SX, axes: Sequence[np.ndarray], tolerance: float) -> tuple[ca.SX, float, float]:
    """v parallel (either sign) to one axis, or - for two orthogonal axes - to either of them."""
    if len(axes) == 1:
        return ca.dot(v, ca.DM(axes[0])) ** 2, math.cos(tolerance) ** 2, 1.0
    c1, c2 = ca.dot(v, ca.DM(axes[0])), ca.dot(v, ca.DM(axes[1]))
    # for a unit v in the plane of the axes, c1^2 - c2^2 = cos(2 angle): +-1 exactly when aligned with one
    return (c1**2 - c2**2) ** 2, math.cos(2 * tolerance) ** 2, 1.0


def settled_pose(X_WO: np.ndarray, held: Held, surface: float) -> np.ndarray:
    """Where a released object comes to rest: upright (its up axis on world z, heading kept), bottom on the
    surface below."""
    R_WO = X_WO[:3, :3]
    up_W = R_WO @ held.up_axis_O
    axis = np.cross(up_W, E_Z)
    sin_angle, cos_angle = np.linalg.norm(axis), float(np.dot(up_W, E_Z))
    R_fix = np.eye(3)
    if sin_angle > 1e-12:
        k = axis / sin_angle
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R_fix = np.eye(3) + sin_angle * K + (1 - cos_angle) * K @ K
    settled = np.eye(4)
    settled[:3, :3] = R_fix @ R_WO
    settled[:3, 3] = [X_WO[0, 3], X_WO[1, 3], surface + held.half_height]
    return settled


def release_poses(
    world: World,
    held: Held,
    X_WS: np.ndarray,
    half: np.ndarray,
    half_inner: np.ndarray,
    X_WO_carried: np.ndarray,
    centre_height: float,
    finger_reach: float,
    spacing: float = 0.08,
    grid: int = 9,
    central: float = 0.15,
) -> list[np.ndarray]:
    """Palm poses for releasing `held` on a support, best first: the object upright at a spot of a grid over the
    region's central part, a box square to the region's axes (turned about the vertical from how it is carried by
    the least turn that squares it, and by quarter turns from there). A spot should keep `spacing` from the
    objects already there and leave room inside the region for the open fingertips (finger_reach either side of
    the object along the palm y axis), so that a tray fills up in a row beside its first object instead of the
    next object being aimed at it; among those, the first object goes nearest to the centre and each later one
    nearest to `spacing` beside one already there along a region axis, with the least turning."""
    X_SW = np.linalg.inv(X_WS)
    reach = max((float(np.linalg.norm(corner[:2])) for corner in held.footprint_O), default=held.footprint_radius)
    room = np.minimum(np.maximum(half_inner - reach + held.footprint_radius, 0.0), central)
    other_points: list[np.ndarray] = []
    for body in world.objects():
        local = X_SW[:3, :3] @ body.X_WB[:3, 3] + X_SW[:3, 3]
        if body.name not in held.bodies and np.all(np.abs(local[:2]) <= half) and 0 < local[2] < 0.3:
            other_points.append(local[:2])
    others = np.array(other_points).reshape(-1, 2)
    u, v = np.meshgrid(np.linspace(-room[0], room[0], grid), np.linspace(-room[1], room[1], grid), indexing="ij")
    spots = np.column_stack([u.ravel(), v.ravel()])
    if len(others):
        gap = np.min(np.linalg.norm(spots[:, None] - others[None], axis=2), axis=1)
        # `spacing` beside an object along one of the region's axes: a diagonal neighbour of the first object (at
        # the centre) left no spot with room for the fingers to a third one (6-object sorting, 3 boxes a tray)
        beside = (others[:, None, :] + spacing * np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])).reshape(
            -1, 2
        )
        off_the_row = np.min(np.linalg.norm(spots[:, None] - beside[None], axis=2), axis=1)
    else:
        gap = np.full(len(spots), 1.0)
        off_the_row = np.linalg.norm(spots, axis=1)  # the first object at the centre
    X_EO_inverse = np.linalg.inv(held.X_EO)
    # a box is set down square to the region (a box at 45 degrees takes 1.4x the room): the turn that aligns its
    # footprint's edge with the region's axes, then quarter turns from there
    square = 0.0
    if len(held.footprint_O) == 4:
        edge_S = X_SW[:3, :3] @ X_WO_carried[:3, :3] @ (held.footprint_O[2] - held.footprint_O[0])
        square = -((math.atan2(edge_S[1], edge_S[0]) + math.pi / 4) % (math.pi / 2) - math.pi / 4)
    options = []
    for turns in range(4):
        angle = square + turns * math.pi / 2
        turning = abs((angle + math.pi) % (2 * math.pi) - math.pi) / (math.pi / 2)  # in quarter turns
        R_turn = np.array(
            [[math.cos(angle), -math.sin(angle), 0.0], [math.sin(angle), math.cos(angle), 0.0], [0.0, 0.0, 1.0]]
        )
        X_WO = X_WO_carried.copy()
        X_WO[:3, :3] = R_turn @ X_WO_carried[:3, :3]
        palm_y_S = (X_SW[:3, :3] @ (X_WO @ X_EO_inverse)[:3, :3][:, 1])[:2]
        tips = [spots + sign * finger_reach * palm_y_S for sign in (1, -1)]
        fingers_inside = np.all([np.all(np.abs(t) <= half, axis=1) for t in tips], axis=0)
        fingers_apart = (
            np.all(
                [np.min(np.linalg.norm(t[:, None] - others[None], axis=2), axis=1) >= spacing / 2 for t in tips], axis=0
            )
            if len(others)
            else np.ones(len(spots), bool)
        )
        score = (
            np.where(fingers_inside & fingers_apart & (gap >= spacing), 0.0, -1.0)
            + np.minimum(gap, spacing)
            - 0.1 * off_the_row
            - 0.01 * turning
        )
        for k in np.argsort(-score)[:1]:
            X = X_WO.copy()
            X[:3, 3] = X_WS[:3, :3] @ np.array([spots[k, 0], spots[k, 1], centre_height]) + X_WS[:3, 3]
            options.append((float(score[k]), X @ X_EO_inverse))
    return [X for _, X in sorted(options, key=lambda item: -item[0])]


def palm_to_object(held: Held, centre_W: np.ndarray, q_near: np.ndarray) -> np.ndarray:
    """Object centre minus palm position for an upright carry, to seed the IK of a release: a top grasp holds the
    object below the palm, a side grasp beside it, on the far side from the robot."""
    depth = float(np.linalg.norm(held.X_EO[:3, 3]))
    if held.grasp == "top":
        return -E_Z * depth
    towards = centre_W[:2] - q_near[:2]
    return np.append(towards / max(float(np.linalg.norm(towards)), 1e-9), 0.0) * depth


def pose_configuration(
    robot: RobotModel,
    q: np.ndarray,
    X_WE: np.ndarray,
    iterations: int = 60,
    base_weight: float = 10.0,
    step_limit: float = 0.3,
) -> np.ndarray:
    """A configuration near q whose end effector is at pose X_WE, as far as the joint limits allow (damped least
    squares on pinocchio's Jacobian, steps capped at step_limit; the base moves only when the arm cannot)."""
    weights = np.ones(robot.nq)
    weights[:3] = 1.0 / base_weight
    q = np.asarray(q, float).copy()
    for _ in range(iterations):
        current = robot.frame_pose(q)
        error = np.concatenate([X_WE[:3, 3] - current[:3, 3], pin.log3(X_WE[:3, :3] @ current[:3, :3].T)])
        if np.linalg.norm(error) < 1e-5:
            break
        jacobian = robot.frame_jacobian(q)
        inverse_weights = weights.copy()
        for _ in range(2):
            weighted = inverse_weights[:, None] * jacobian.T
            step = weighted @ np.linalg.solve(jacobian @ weighted + 1e-4 * np.eye(6), error)
            # a joint at its limit that the step pushes further out sits this iteration out, so the others take
            # over instead of the clipped step stalling
            blocked = ((q <= robot.lower + 1e-9) & (step < 0)) | ((q >= robot.upper - 1e-9) & (step > 0))
            if not blocked.any():
                break
            inverse_weights[blocked] = 0.0
        q = robot.clip(q + step * min(1.0, step_limit / max(float(np.max(np.abs(step))), 1e-12)))
    return q


def displaced_configuration(
    robot: RobotModel, q: np.ndarray, delta_W: np.ndarray, iterations: int = 30, base_weight: float = 10.0
) -> np.ndarray:
    """A configuration whose end effector is translated by delta_W with the same orientation: a pre-pose, or where
    a drawer pull ends."""
    target = robot.frame_pose(q)
    target[:3, 3] += delta_W
    return pose_configuration(robot, q, target, iterations, base_weight)


def _rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(R_a.T @ R_b)))


def palm_poses_nearest_first(
    R_seed: np.ndarray, axes: Sequence[tuple[np.ndarray, np.ndarray]], point: np.ndarray, depth: float
) -> list[np.ndarray]:
    """Palm poses with z along each pair's first axis and the fingers closing along its second (normalised),
    standing `depth` back from `point`, the one that turns least from R_seed first."""
    poses = []
    for z_axis, y_axis in axes:
        y_axis = y_axis / np.linalg.norm(y_axis)
        X = np.eye(4)
        X[:3, :3] = np.column_stack([np.cross(y_axis, z_axis), y_axis, z_axis])
        X[:3, 3] = point - depth * z_axis
        poses.append((_rotation_angle(R_seed, X[:3, :3]), X))
    return [X for _, X in sorted(poses, key=lambda item: item[0])]


def unwrapped_near(robot: RobotModel, q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """q with its continuous joints moved by whole turns to lie within pi of the reference."""
    q = np.asarray(q, float).copy()
    q[robot.continuous] = reference[robot.continuous] + robot.difference(reference, q)[robot.continuous]
    return q
