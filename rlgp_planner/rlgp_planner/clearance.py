"""Robot-furniture clearance as a requirement: the margins levels 2 and 3 keep, and how finely a motion must be
checked so that nothing passes between two checked configurations.

Margins (defaults chosen for a real HSR, not the simulator):
- base 0.04 m for the parts only the base moves in the plane (base, column, shoulder, torso, head): the HSR's
  odometry drifts by a few cm over a room-sized drive and its bumper ring sticks out 8 mm past the 0.22 m base
  cylinder; Toyota's navigation footprint keeps 0.07 m, which would rule out standing at a table to pick.
- arm 0.02 m for the arm and the hand against furniture, the support under an object being grasped or placed
  included: a top grasp ends with the fingertips above the support, a side grasp holds the palm axis near the
  object's top, so the hand keeps this margin at every switch of the task worlds. The arm's joint encoders
  track within 1 mm; 2 cm leaves room for a table whose real position is off by a centimetre.
- movable objects are not furniture: the NLPs keep `objects` off them, and `carried` between what the hand holds
  and the others (it is carried past them; near a pick or a place the switch's straight line keeps the motion
  instead), coal requires no contact (the hand: the contact tolerance, its open fingers stand around what it
  grasps).
- contact by design keeps `contact_tolerance` only: what the hand holds against its support at the switch, the
  fingers around the knob of the drawer being opened or closed, the hand next to movable objects.

The exact check (coal) puts each margin on its pairs as a positive security margin. Between two checked
configurations no point of the robot moves more than the sweep bound sum_j L_j |dq_j| (L_j: 1 for a prismatic
joint; for a revolute one, a bound of the distance from its axis of any point it carries, held object included),
so checking at steps of at most `sweep_step` = min(base, arm) keeps every point within sweep_step / 2 of a checked
placement: a motion whose checked configurations keep margin m keeps m - sweep_step / 2 >= m / 2 > 0 everywhere.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from rlgp_core.errors import QueryError
from rlgp_core.robot_model import RobotModel


@dataclass(frozen=True)
class Margins:
    base: float = 0.04  # m, planar parts (base, column, shoulder, torso, head) to furniture
    arm: float = 0.02  # m, arm and hand to furniture
    objects: float = 0.005  # m, robot spheres to movable objects in the NLPs (objects stand close
    # together on a tray; coal only requires no contact)
    carried: float = 0.015  # m, what the hand holds to the other movable objects in the NLPs (with 5 mm, a
    # carried box grazed and tipped a box beside it in simulation)
    contact_tolerance: float = 1e-3  # m, interpenetration accepted only where contact is by design

    def __post_init__(self) -> None:
        for name in ("base", "arm", "objects", "carried"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise QueryError(f"Margins.{name} must be a finite number > 0 (metres), got {value!r}")
        if not (math.isfinite(self.contact_tolerance) and self.contact_tolerance >= 0):
            raise QueryError(
                f"Margins.contact_tolerance must be a finite number >= 0 (metres), got {self.contact_tolerance!r}"
            )

    @property
    def sweep_step(self) -> float:
        """Largest motion of any robot point between two exact checks (see the module docstring)."""
        return min(self.base, self.arm)

    def of(self, is_planar: np.ndarray) -> np.ndarray:
        """Per sphere or disc: the base margin for planar discs, the arm margin for the rest."""
        return np.where(np.asarray(is_planar, bool), self.base, self.arm)


def is_prismatic(robot: RobotModel, joint: str) -> bool:
    model = robot.model
    return _prismatic_kind(model.joints[model.getJointId(joint)].shortname())


def _prismatic_kind(shortname: str) -> bool:
    return shortname in ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")


def bounding_radius(geometry) -> float:
    """Radius of a ball about the geometry's own origin that holds it."""
    if isinstance(geometry, coal.Box):
        return float(np.linalg.norm(geometry.halfSide))
    if isinstance(geometry, coal.Cylinder):
        return math.hypot(float(geometry.radius), float(geometry.halfLength))
    if isinstance(geometry, coal.Sphere):
        return float(geometry.radius)
    geometry.computeLocalAABB()
    return float(np.linalg.norm(geometry.aabb_center) + geometry.aabb_radius)


def lever_arms(robot: RobotModel, attached: Iterable[tuple[str, object, np.ndarray]] = ()) -> np.ndarray:
    """Per planning joint: how far a point of the robot (or of `attached` parts on the end effector, poses X_EG)
    moves per unit of that joint. Prismatic: 1. Revolute: an upper bound of the distance from the joint's origin of
    any point it carries, the sum of the joint offsets down the chain (plus the travel of prismatic joints on it)
    and the geometry's bounding radius (triangle inequality)."""
    model = robot.model
    carried = [
        (o.parentJoint, float(np.linalg.norm(o.placement.translation)) + bounding_radius(o.geometry))
        for o in robot.geometry_model.geometryObjects
    ]
    ee = model.frames[robot.ee_frame_id]
    for _, geometry, X_EG in attached:
        offset = (ee.placement * pin.SE3(np.asarray(X_EG, float))).translation
        carried.append((ee.parentJoint, float(np.linalg.norm(offset)) + bounding_radius(geometry)))

    def travel(joint: int) -> float:
        if not _prismatic_kind(model.joints[joint].shortname()):
            return 0.0
        index = model.joints[joint].idx_q
        return float(max(abs(model.lowerPositionLimit[index]), abs(model.upperPositionLimit[index])))

    arms = []
    for name in robot.joint_names:
        joint = model.getJointId(name)
        if is_prismatic(robot, name):
            arms.append(1.0)
            continue
        bound = 0.0
        for parent_joint, extent in carried:
            chain, k = extent, parent_joint
            while k > 0 and k != joint:
                chain += float(np.linalg.norm(model.jointPlacements[k].translation)) + travel(k)
                k = model.parents[k]
            if k == joint:
                bound = max(bound, chain)
        arms.append(bound)
    return np.array(arms)


def sweep_checks(lever: np.ndarray, delta: np.ndarray, step: float) -> int:
    """Equal sub-steps of the joint-space segment `delta` such that no robot point moves more than `step` in one."""
    return max(1, int(math.ceil(float(lever @ np.abs(delta)) / step)))
