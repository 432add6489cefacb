"""LGP level 2: switch (keyframe) optimisation (paper Alg. 1, SwitchOptimization).

For a sequence of kinematic switches (grasp, place, drop, grasp_knob, open_drawer, close_drawer) one configuration
per switch is found by a small NLP in CasADi/IPOPT:

    min_q  sum_i w_i (q_i - q_seed,i)^2 + w_posture |q_arm - q_home,arm|^2
    s.t.   joint limits, the switch's pose constraints, sd(sphere centre, obstacle) - radius >= margin
           (clearance.Margins: the base margin for the planar discs, the arm margin for the arm and hand)

The robot is its collision model (CollisionModel): the parts only the base moves in the plane (base, column,
shoulder, torso, head) as upright cylinders kept off each obstacle's upright prism (exact for the base cylinder,
so the base gets as close to a table as it really can), the arm and hand (finely) and a held object as spheres
(sphere_model). Pairs far from the initial guess are left out (an active set); after IPOPT the keyframe is checked
exactly with coal (world + held object attached, each pair padded by its margin: FurnitureClearance): the models
are conservative, coal is the judge, and a coal collision adds the pairs near the solution and solves again.

Starts: whole-body position IK (Eq. 2) at the palm target from the previous keyframe and from base placements
around it, the solutions that move least first, each also moved onto the switch's ideal palm poses (palm down or
level along a face for grasps, the object upright on a free spot of the support with room for the opening fingers
for releases), so IPOPT starts with the pose constraints met. Variants of a switch (top, then side grasp) are tried
in turn; the first feasible one is kept. A cache shared across calls (KeyframeCache) answers a switch met again in
the same situation at once, feasible or not.

Grasping fixes X_EO (the grasped body in the palm frame E); every later switch of that body keeps it (kinematic
consistency: X_WO = X_WE(q) X_EO). The NLP building blocks (obstacles, sphere sets, active pairs, the IPOPT
program) are shared with level 3 (path_optimisation).
"""
from __future__ import annotations

import dataclasses
import heapq
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import casadi as ca
import coal
import numpy as np
import pinocchio as pin

from rlgp_reachability_srv.errors import ConfigError, QueryError
from rlgp_reachability_srv.ik import IkParams, WholeBodyIk
from rlgp_reachability_srv.robot_model import MimicRule, RobotModel
from rlgp_reachability_srv.world import Body, Drawer, World, WorldGeometry

from .casadi_kinematics import SymbolicKinematics
from .clearance import Margins, bounding_radius, is_prismatic, lever_arms, sweep_checks
from .pddl_model import Switch
from .sphere_model import SphereModel, cover_geometry, sd_point_box, sd_point_cylinder

E_Z = np.array([0.0, 0.0, 1.0])
HELD_OBJECT_SPHERES = 8          # covering budget of a held object (it is small)
HELD_OBJECT_OVERSHOOT = 0.02     # m


@dataclass(frozen=True)
class KeyframeParams:
    grasp_approaches: tuple[str, ...] = ("top", "side")  # tried in turn; the first feasible grasp is kept
    grasp_depth: float = 0.08          # m, palm -> object centre along the approach (centre between the fingers)
    palm_clearance: float = 0.01       # m, palm face to the object (tall objects are grasped nearer the top)
    fingertip_length: float = 0.094    # m, fingertips along palm +z
    finger_clearance: float = 0.01     # m per side between an object and the open fingers
    approach_tolerance: float = 0.25   # rad, palm z vs the approach direction (and finger axis vs an object face)
    knob_alignment: float = 0.05       # rad, palm z vs the drawer axis (a tilted hand's fingertips reach the front)
    knob_standoff: float = 0.025       # m, fingertips short of the drawer front (beyond the finger spheres' reach)
    side_grasp_from_top: float = 0.025  # m from an object's top down to the palm axis of a side grasp (the wrist
                                        # stays clear of the support)
    side_cone: float = 1.05            # rad, a side approach points within this of the robot -> object direction
    upright_tolerance: float = 0.03    # rad, a placed object's tilt
    drop_tilt_tolerance: float = 0.17  # rad
    place_lift: float = 0.005          # m, object bottom above the surface when it is released
    support_margin: float = 0.01       # m, object footprint inside the support's inner region
    drop_height: tuple[float, float] = (0.02, 0.15)  # m, object bottom above the drawer floor
    margins: Margins = field(default_factory=Margins)  # robot to furniture, kept by the NLP and checked by coal
    pre_distance: float = 0.1          # m, IK seeds also try the palm this far back along the approach
    ik_candidates: int = 2             # IK solutions (distinct base positions) per IK target that seed the NLP
    reach_radius: float = 1.5          # m, obstacles farther than this from the seed's base are left out
    activation_distance: float = 0.15  # m, sphere-obstacle pairs nearer than this at a guess enter the NLP
    base_weight: float = 1.0           # per m^2 of base translation away from the seed
    yaw_weight: float = 0.3            # per rad^2
    arm_weight: float = 0.1            # per rad^2 (m^2): the arm adjusts before the base does
    posture_weight: float = 0.001      # towards the home posture: keeps the arm away from odd elbow flips
    max_cpu_time: float = 1.0          # s per IPOPT call
    max_rounds: int = 3                # active-set rounds after a coal collision
    constraint_tolerance: float = 1e-4
    hessian: str = "exact"             # quasi-Newton needs hundreds of iterations between crowded obstacles
    max_iterations: int = 150          # IPOPT iterations per call: a start that needs more rarely converges

    def __post_init__(self) -> None:
        for name in ("grasp_depth", "fingertip_length", "approach_tolerance", "knob_alignment", "side_cone",
                     "upright_tolerance",
                     "drop_tilt_tolerance", "reach_radius", "activation_distance", "max_cpu_time",
                     "constraint_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise QueryError(f"KeyframeParams.{name} must be a finite number > 0, got {value!r}")
        for name in ("palm_clearance", "finger_clearance", "knob_standoff", "side_grasp_from_top", "place_lift",
                     "support_margin", "pre_distance",
                     "base_weight", "yaw_weight", "arm_weight", "posture_weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise QueryError(f"KeyframeParams.{name} must be a finite number >= 0, got {value!r}")
        low, high = self.drop_height
        if not (0 <= low < high):
            raise QueryError(f"KeyframeParams.drop_height must be (low, high) with 0 <= low < high, got "
                             f"{self.drop_height}")
        if self.max_rounds < 1 or self.max_iterations < 1 or self.ik_candidates < 1:
            raise QueryError(f"KeyframeParams.max_rounds, max_iterations and ik_candidates must be >= 1, got "
                             f"{self.max_rounds}, {self.max_iterations} and {self.ik_candidates}")
        if not self.grasp_approaches or not set(self.grasp_approaches) <= {"top", "side"}:
            raise QueryError(f"KeyframeParams.grasp_approaches must be a non-empty selection of 'top' and 'side', "
                             f"got {self.grasp_approaches!r}")
        if self.hessian not in ("exact", "limited-memory"):
            raise QueryError(f"KeyframeParams.hessian must be 'exact' or 'limited-memory', got {self.hessian!r}")
        if not isinstance(self.margins, Margins):
            raise QueryError(f"KeyframeParams.margins must be a clearance.Margins, got {self.margins!r}")


# ----------------------------------------------------------------------------------------------- obstacles

def _footprint(geometry, X_WG: np.ndarray) -> tuple[np.ndarray, np.ndarray, float | None]:
    """The outline of a box or cylinder seen from above: (X_WF, half_xy, radius); a disc when radius is not None,
    else the rectangle of half extents half_xy in frame F (z up). Exact for an upright box or cylinder, the
    bounding rectangle of the projection otherwise."""
    R_WG, centre = X_WG[:3, :3], X_WG[:3, 3]
    X_WF = np.eye(4)
    X_WF[:3, 3] = centre
    if isinstance(geometry, coal.Cylinder) and abs(R_WG[2, 2]) > 1 - 1e-9:
        return X_WF, np.zeros(2), float(geometry.radius)
    if isinstance(geometry, coal.Box):
        upright = [k for k in range(3) if abs(R_WG[2, k]) > 1 - 1e-9]
        if upright:
            a, b = (k for k in range(3) if k != upright[0])
            u = R_WG[:, a] / np.linalg.norm(R_WG[:, a])
            X_WF[:3, :3] = np.column_stack([u, np.cross(E_Z, u), E_Z])
            half = np.asarray(geometry.halfSide, float)
            return X_WF, np.array([half[a], half[b]]), None
    return X_WF, np.array([_half_extent(geometry, R_WG, axis) for axis in np.eye(3)[:2]]), None


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A world box or cylinder: `sd(p)` its signed distance (3x1 -> 1; a 3xn argument maps over columns), `prism(p)`
    the signed distance in the plane to its outline seen from above (p's z is ignored), which is what a planar
    disc of the robot keeps off when the heights overlap; the obstacle spans world heights z_low .. z_high."""
    name: str
    body: str
    X_WG: np.ndarray
    sd: ca.Function
    prism: ca.Function
    z_low: float
    z_high: float

    @classmethod
    def from_geometry(cls, item: WorldGeometry) -> Obstacle:
        p = ca.SX.sym("p", 3)
        geometry, X_WG = item.geometry, np.asarray(item.X_WG, float)
        if isinstance(geometry, coal.Box):
            expression = sd_point_box(p, X_WG, np.asarray(geometry.halfSide, float))
        else:
            expression = sd_point_cylinder(p, X_WG, float(geometry.radius), float(geometry.halfLength))
        # the plane distance is the distance to an upright prism, evaluated at the prism's own mid height
        X_WF, half_xy, radius = _footprint(geometry, X_WG)
        level = ca.vertcat(p[0], p[1], X_WF[2, 3])
        planar = sd_point_cylinder(level, X_WF, radius, 1.0) if radius is not None else \
            sd_point_box(level, X_WF, np.append(half_xy, 1.0))
        vertical = _half_extent(geometry, X_WG[:3, :3], E_Z)
        return cls(item.name, item.body, X_WG, ca.Function("sd", [p], [expression]),
                   ca.Function("prism", [p], [planar]), float(X_WG[2, 3] - vertical), float(X_WG[2, 3] + vertical))


def _bounding_radius(item: WorldGeometry) -> float:
    geometry = item.geometry
    if isinstance(geometry, (coal.Box, coal.Cylinder)):
        return bounding_radius(geometry)
    raise QueryError(f"obstacle '{item.name}': only coal Box and Cylinder world geometries are supported, got "
                     f"{type(geometry).__name__}")


# ----------------------------------------------------------------------------------------------- what the hand holds

@dataclass(frozen=True, eq=False)
class Held:
    """What rides on the end effector between two switches.

    `X_EO`: pose of the held body's frame (object centre, or drawer frame D) in the end-effector frame E.
    `parts`: (name, coal geometry, X_EG) for the CollisionChecker's `attached=`; `bodies`: world bodies that move
    with the hand (left out of the world while held); `gripper`: gripper joint value with the fingers on it.
    """
    name: str
    kind: str                     # "object" or "drawer"
    grasp: str                    # "top", "side" or "knob"
    X_EO: np.ndarray
    gripper: float
    parts: tuple[tuple[str, object, np.ndarray], ...]
    bodies: tuple[str, ...]
    up_axis_O: np.ndarray = field(default_factory=lambda: E_Z.copy())  # object axis that points up when upright
    half_height: float = 0.0      # object half extent along up_axis_O
    footprint_O: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # xy outline corners (cylinder: none)
    footprint_radius: float = 0.0  # cylinder radius (0 for boxes: their corners are used)


@dataclass(frozen=True, eq=False)
class PhaseScene:
    """The world during one phase (objects where they are then), what the hand holds, and the geometries (or
    bodies) the hand may touch in it: in a path phase the knob it takes or lets go of (knob_geometry); at a knob
    switch itself, the drawer."""
    world: World
    held: Held | None
    contact: frozenset[str] = frozenset()

    def gripper(self, robot: RobotModel) -> float:
        return self.held.gripper if self.held is not None else robot.config.gripper_open


# ----------------------------------------------------------------------------------------------- gripper geometry

def _finger_rules(robot: RobotModel) -> list[MimicRule]:
    return [rule for rule in robot.structure.mimics
            if rule.source == robot.config.gripper_joint and robot.model.existJointName(rule.joint)
            and is_prismatic(robot, rule.joint)]


def finger_gap(robot: RobotModel, gripper: float) -> float:
    """Distance between the finger inner faces at a gripper joint value: the sum of the prismatic finger joints that
    mimic the gripper joint (HSR: 2 x (0.0022 + 0.05435 hand_motor)); without such joints the gripper joint is the
    gap itself (PR2's r_gripper_joint)."""
    rules = _finger_rules(robot)
    if not rules:
        return float(gripper)
    return float(sum(rule.multiplier * gripper + rule.offset for rule in rules))


def gripper_for_gap(robot: RobotModel, gap: float) -> float:
    """Inverse of finger_gap: the gripper value whose fingers touch an object of width `gap`."""
    rules = _finger_rules(robot)
    if not rules:
        return float(gap)
    slope = sum(rule.multiplier for rule in rules)
    return float((gap - sum(rule.offset for rule in rules)) / slope)


def hand_links(robot: RobotModel) -> frozenset[str]:
    """Links carried by the end-effector's joint or a joint below it (palm, fingers, the wrist link they sit on)."""
    model = robot.model
    ee_joint = model.frames[robot.ee_frame_id].parentJoint

    def below(joint: int) -> bool:
        while joint > 0:
            if joint == ee_joint:
                return True
            joint = model.parents[joint]
        return False

    return frozenset(frame.name for frame in model.frames if below(frame.parentJoint))


# ----------------------------------------------------------------------------------------------- spheres

@dataclass(frozen=True)
class PlanarDisc:
    """Part of a robot link that only turns about the vertical (HSR: base, column, shoulder, torso, head): an upright
    cylinder of `radius` over its outline seen from above, `half_height` up and down from its centre `centre_L`
    (link frame). Against an obstacle's upright prism the separation is max(distance in the plane - radius, vertical
    gap): exact in the plane for the base cylinder, so the base comes as close to a table as it really can (a sphere
    cover keeps it several cm further off), and a part above a table top (the shoulder) is free of it."""
    link: str
    centre_L: np.ndarray
    radius: float
    half_height: float


def _cover_rectangle(half: np.ndarray, max_overshoot: float, max_discs: int = 16) -> tuple[np.ndarray, float]:
    """(centres n x 2, radius): an n1 x n2 grid of equal cells, each inside its circumscribed disc; the fewest discs
    that reach at most max_overshoot beyond the rectangle, else the least overshoot within max_discs."""
    options = []
    for n1 in range(1, max_discs + 1):
        for n2 in range(1, max_discs // n1 + 1):
            cell = half / (n1, n2)
            overshoot = float(np.linalg.norm(cell) - cell.min())
            rank = (0, n1 * n2, overshoot) if overshoot <= max_overshoot else (1, overshoot, n1 * n2)
            options.append((rank, (n1, n2)))
    n1, n2 = min(options)[1]
    cell = half / (n1, n2)
    axes = [np.linspace(-half[k] + cell[k], half[k] - cell[k], n) for k, n in ((0, n1), (1, n2))]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2), float(np.linalg.norm(cell))


def planar_discs(robot: RobotModel, max_overshoot: float) -> tuple[tuple[PlanarDisc, ...], frozenset[str]]:
    """Upright cylinders covering the collision geometries that keep their orientation and place in the plane of
    the base frame over the arm's whole range (tested at the joint limits and between them; they may move up and
    down), and those geometries' names."""
    geometry_model = robot.geometry_model
    data = pin.GeometryData(geometry_model)
    low = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    high = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    samples = [low + f * (high - low) for f in (0.0, 0.3, 0.7, 1.0)] + [robot.home.copy()]
    for q in samples:
        q[:3] = 0.0                  # the base at the origin
    placements = []
    for q in samples:
        pin.updateGeometryPlacements(robot.model, robot.data, geometry_model, data, robot.full_configuration(q))
        placements.append([data.oMg[k].homogeneous.copy() for k in range(len(geometry_model.geometryObjects))])
    discs, names = [], set()
    for k, item in enumerate(geometry_model.geometryObjects):
        X_BG = placements[-1][k]
        if not all(np.allclose(X[k][:3, :3], X_BG[:3, :3], atol=1e-9)
                   and np.allclose(X[k][:2, 3], X_BG[:2, 3], atol=1e-9) for X in placements):
            continue
        X_BF, half_xy, radius = _footprint(item.geometry, X_BG)
        if radius is not None:
            centres_F, disc_radius = np.zeros((1, 2)), radius
        else:
            centres_F, disc_radius = _cover_rectangle(half_xy, max_overshoot)
        link = robot.model.frames[item.parentFrame].name
        X_LB = np.linalg.inv(robot.frame_pose(samples[-1], link))
        half_height = _half_extent(item.geometry, X_BG[:3, :3], E_Z)
        for centre in centres_F:
            centre_B = X_BF[:3, :3] @ np.array([centre[0], centre[1], 0.0]) + X_BF[:3, 3]
            discs.append(PlanarDisc(link, X_LB[:3, :3] @ centre_B + X_LB[:3, 3], disc_radius, half_height))
        names.add(item.name)
    return tuple(discs), frozenset(names)


class CollisionModel:
    """The robot for the NLPs, shared by all keyframe and path NLPs of one robot: planar discs for the parts only
    the base moves horizontally, spheres (sphere_model) for the arm and hand, and the CasADi kinematics.

    The hand is covered finely (it works next to what it grasps), the rest of the arm coarsely. Finger spheres
    depend on the gripper value, so kinematics are built (and cached) per gripper value; obstacles and the sphere
    sets of held objects are cached too, so NLPs of the same scene share their CasADi functions and derivatives.
    """

    def __init__(self, robot: RobotModel, hand_overshoot: float = 0.02, arm_overshoot: float = 0.05,
                 planar_overshoot: float = 0.03):
        self.robot = robot
        self.planar, planar_geometries = planar_discs(robot, planar_overshoot)
        self.planar_geometries = planar_geometries
        hand = hand_links(robot)
        links = {robot.model.frames[o.parentFrame].name for o in robot.geometry_model.geometryObjects
                 if o.name not in planar_geometries}
        partial = sorted(link for link in links if any(
            o.name in planar_geometries for o in robot.geometry_model.geometryObjects
            if robot.model.frames[o.parentFrame].name == link))
        if partial:
            raise ConfigError(f"collision model of robot {robot.config.name}: links {partial} have geometries that "
                             f"move with the arm and others that do not; split them into separate links")
        spheres, overshoots = [], {}
        for selection, overshoot in ((sorted(links & hand), hand_overshoot), (sorted(links - hand), arm_overshoot)):
            if selection:
                part = SphereModel.from_robot(robot, 32, overshoot, links=selection)
                spheres.extend(part.spheres)
                overshoots.update(part.overshoot)
        self.spheres = SphereModel(tuple(spheres), overshoots)
        self.radii = np.concatenate([self.spheres.radii, [d.radius for d in self.planar]])
        self.is_hand = np.concatenate([[s.link in hand for s in self.spheres.spheres], np.zeros(len(self.planar))]
                                      ).astype(bool)
        self.is_planar = np.arange(len(self.radii)) >= len(self.spheres.spheres)
        self.half_heights = np.concatenate([np.zeros(len(self.spheres.spheres)),
                                            [d.half_height for d in self.planar]])
        self._kinematics: dict[float, tuple[SymbolicKinematics, ca.Function]] = {}
        self._sets: dict[tuple[float, Held | None, bool], SphereSet] = {}
        self._obstacles: dict[tuple, Obstacle] = {}
        self.ee_pose = self._cached(robot.config.gripper_open)[0].pose_function(robot.config.end_effector_frame)

    def _cached(self, gripper: float) -> tuple[SymbolicKinematics, ca.Function]:
        key = round(float(gripper), 6)
        if key not in self._kinematics:
            kin = SymbolicKinematics(self.robot, gripper=key)
            columns = [c for c, _, _ in self.spheres.sphere_centres(kin, kin.q)]
            for disc in self.planar:
                R_WL, p_WL = kin.frame_pose(kin.q, disc.link)
                columns.append(p_WL + ca.mtimes(R_WL, ca.DM(disc.centre_L)))
            self._kinematics[key] = (kin, ca.Function("robot_centres", [kin.q], [ca.horzcat(*columns)]))
        return self._kinematics[key]

    def sphere_set(self, gripper: float, held: Held | None, release: bool = False) -> SphereSet:
        """Robot spheres at this gripper value, plus a held object's spheres (a held drawer has none: it moves on
        the line the drawer constraint keeps the hand on); `release` adds the hand's spheres with the gripper open
        (a release keyframe must leave room for the fingers to open)."""
        held = held if held is not None and held.kind == "object" else None
        key = (round(float(gripper), 6), held, release)
        if key in self._sets:
            return self._sets[key]
        _, robot_centres = self._cached(gripper)
        q = ca.SX.sym("q", self.robot.nq)
        blocks = [robot_centres(q)]
        radii, kinds = [self.radii], [np.where(self.is_hand, "hand", "body")]
        planar, half_heights = [self.is_planar], [self.half_heights]
        if release:
            hand = np.flatnonzero(self.is_hand)
            blocks.append(self._cached(self.robot.config.gripper_open)[1](q)[:, hand])
            radii.append(self.radii[hand])
            kinds.append(np.full(len(hand), "hand"))
            planar.append(np.zeros(len(hand), bool))
            half_heights.append(np.zeros(len(hand)))
        if held is not None:
            for name, geometry, X_EG in held.parts:
                covering = cover_geometry(geometry, HELD_OBJECT_SPHERES, HELD_OBJECT_OVERSHOOT, name)
                centres_E = covering.centres @ X_EG[:3, :3].T + X_EG[:3, 3]
                R_WE, p_WE = self.ee_pose(q)
                blocks.append(ca.mtimes(R_WE, ca.DM(centres_E.T)) + ca.repmat(p_WE, 1, len(centres_E)))
                radii.append(covering.radii)
                kinds.append(np.full(len(centres_E), "held"))
                planar.append(np.zeros(len(centres_E), bool))
                half_heights.append(np.zeros(len(centres_E)))
        self._sets[key] = SphereSet(ca.Function("centres", [q], [ca.horzcat(*blocks)]), np.concatenate(radii),
                                    np.concatenate(kinds), np.concatenate(planar), np.concatenate(half_heights))
        return self._sets[key]

    def obstacles_near(self, world: World, base_xy: np.ndarray, reach: float,
                       exclude: Sequence[str] = ()) -> list[Obstacle]:
        """World geometries within `reach` (horizontally) of any of the base positions (rows of base_xy), minus the
        excluded bodies."""
        base_xy = np.atleast_2d(base_xy)
        result = []
        for item in world.collision_geometries(exclude=exclude):
            gap = np.min(np.linalg.norm(base_xy - item.X_WG[:2, 3], axis=1)) - _bounding_radius(item)
            if gap <= reach:
                # the same name and pose may be another shape in another world
                key = (item.name, np.round(np.asarray(item.X_WG, float), 9).tobytes(), item.primitive.shape,
                       tuple(np.round(item.primitive.size, 9)))
                if key not in self._obstacles:
                    self._obstacles[key] = Obstacle.from_geometry(item)
                result.append(self._obstacles[key])
        return result


class FurnitureClearance:
    """The exact (coal) side of the margins: a checker per phase scene whose robot-furniture pairs collide below
    their margin (planar parts: base; arm and hand: arm), and how many checks a motion needs so nothing passes
    between them (clearance.sweep_checks). Contact by design keeps -contact_tolerance: a held part against
    anything (it stands on its support at the switch; the NLP keeps its spheres off furniture by the arm margin),
    the hand against movable objects and against the scene's `contact` (a knob; at a knob switch, its drawer);
    self-collision too.
    The rest of the robot against a movable object: 0 (no contact)."""

    def __init__(self, robot: RobotModel, margins: Margins, planar_geometries: frozenset[str]):
        self.robot, self.margins = robot, margins
        self._planar = planar_geometries
        self._link = {o.name: robot.model.frames[o.parentFrame].name for o in robot.geometry_model.geometryObjects}
        self._hand = hand_links(robot)
        self._lever: dict[Held | None, np.ndarray] = {}

    def padding(self, world: World, contact: frozenset[str], robot_geometry: str, other: str) -> float | None:
        """Security margin of a checked pair (None: the checker's default, -contact_tolerance)."""
        if robot_geometry not in self._link or not other.startswith("world/"):
            return None                          # self-collision or a held part
        name = other[len("world/"):]
        body = name.split("/")[0]
        hand = self._link[robot_geometry] in self._hand
        if body in world.bodies and world.bodies[body].movable:
            return None if hand else 0.0
        if hand and (name in contact or body in contact):
            return None
        return self.margins.base if robot_geometry in self._planar else self.margins.arm

    def checker(self, scene: PhaseScene):
        held = scene.held
        checker = self.robot.collision_checker(
            scene.world.collision_geometries(exclude=held.bodies if held is not None else ()),
            attached=held.parts if held is not None else (), padding=-self.margins.contact_tolerance)
        checker.pad_pairs(lambda first, second: self.padding(scene.world, scene.contact, first, second))
        return checker

    def checks(self, scene: PhaseScene, q_a: np.ndarray, q_b: np.ndarray) -> int:
        """Sub-steps of the joint-space segment q_a -> q_b in this scene (its held part moves with the hand)."""
        if scene.held not in self._lever:
            self._lever[scene.held] = lever_arms(self.robot, scene.held.parts if scene.held is not None else ())
        return sweep_checks(self._lever[scene.held], self.robot.difference(q_a, q_b), self.margins.sweep_step)


class FloorMap:
    """The obstacles' outlines seen from above against the robot's planar discs (base, column, shoulder, torso,
    head at the home posture's heights): a quick test of whether the base can drive straight from one configuration
    to another, the arm aside (the path NLP moves it), and a grid search for a way around furniture when it
    cannot; both keep the discs `margin` (m) off the outlines."""

    def __init__(self, model: CollisionModel, world: World, exclude: Sequence[str] = (), margin: float = 0.0):
        robot = model.robot
        self.robot, self.world, self.margin = robot, world, margin
        q = robot.home.copy()
        q[:3] = 0.0
        planar = model.is_planar
        centres = np.asarray(model.sphere_set(robot.config.gripper_open, None).centres(q))[:, planar]
        self._centres_B = centres[:2].T
        self._radii = model.radii[planar]
        z_low, z_high = centres[2] - model.half_heights[planar], centres[2] + model.half_heights[planar]
        self._outlines, self._bodies = [], []
        for item in world.collision_geometries(exclude=exclude):
            X_WF, half_xy, radius = _footprint(item.geometry, np.asarray(item.X_WG, float))
            vertical = _half_extent(item.geometry, item.X_WG[:3, :3], E_Z)
            overlap = (z_low < item.X_WG[2, 3] + vertical) & (z_high > item.X_WG[2, 3] - vertical)
            if overlap.any():
                self._outlines.append((X_WF[:2, :2], X_WF[:2, 3], half_xy, radius, overlap))
                self._bodies.append(item.body)

    def free(self, q_a: np.ndarray, q_b: np.ndarray, step: float = 0.05, turn: float = 0.1) -> bool:
        """True when every planar disc stays off every outline it shares heights with while the base moves on the
        straight line from q_a to q_b (checked every `step` m and `turn` rad)."""
        dx, dy = q_b[0] - q_a[0], q_b[1] - q_a[1]
        dyaw = math.remainder(q_b[2] - q_a[2], 2 * math.pi)
        count = max(1, math.ceil(math.hypot(dx, dy) / step), math.ceil(abs(dyaw) / turn))
        s = np.linspace(0.0, 1.0, count + 1)
        yaw = q_a[2] + s * dyaw
        cos, sin = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        x = q_a[0] + s[:, None] * dx + cos * self._centres_B[:, 0] - sin * self._centres_B[:, 1]
        y = q_a[1] + s[:, None] * dy + sin * self._centres_B[:, 0] + cos * self._centres_B[:, 1]
        for R_WF, centre, half_xy, radius, overlap in self._outlines:
            px, py = x[:, overlap] - centre[0], y[:, overlap] - centre[1]
            if radius is not None:
                distance = np.hypot(px, py) - radius
            else:
                u, v = np.abs(R_WF[0, 0] * px + R_WF[1, 0] * py) - half_xy[0], \
                    np.abs(R_WF[0, 1] * px + R_WF[1, 1] * py) - half_xy[1]
                distance = np.hypot(np.maximum(u, 0.0), np.maximum(v, 0.0)) + np.minimum(np.maximum(u, v), 0.0)
            if np.any(distance < self._radii[overlap] + self.margin):
                return False
        return True

    def _outline_distances(self, points: np.ndarray) -> np.ndarray:
        """Distance in the plane from each point (n x 2) to each outline any planar disc shares heights with."""
        columns = [np.full(len(points), np.inf)]
        for R_WF, centre, half_xy, radius, _ in self._outlines:
            offset = points - centre
            if radius is not None:
                distance = np.linalg.norm(offset, axis=1) - radius
            else:
                local = np.abs(offset @ R_WF) - half_xy
                distance = np.linalg.norm(np.maximum(local, 0.0), axis=1) + np.minimum(local.max(axis=1), 0.0)
            columns.append(distance)
        return np.column_stack(columns)[:, 1:]

    @property
    def _reach(self) -> float:
        """The base's outline radius: the farthest any planar disc reaches from the base axis."""
        return float(np.max(np.linalg.norm(self._centres_B, axis=1) + self._radii))

    def _grid_route(self, q_from: np.ndarray, q_to: np.ndarray, cell: float, exit_radius: float,
                    margin: float) -> np.ndarray | None:
        """Cell centres (n x 2) of a shortest 8-connected grid path whose cells keep the outline radius plus
        `margin` off every outline, except within exit_radius of either end; None when there is none."""
        lo, hi = self.world.workspace_lo[:2], self.world.workspace_hi[:2]
        shape = np.maximum(np.ceil((hi - lo) / cell).astype(int), 1)
        u, v = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
        centres = lo + (np.column_stack([u.ravel(), v.ravel()]) + 0.5) * cell
        start, goal = (np.clip(((np.asarray(q[:2]) - lo) / cell).astype(int), 0, shape - 1) for q in (q_from, q_to))
        near_end = np.minimum(np.linalg.norm(centres - q_from[:2], axis=1), np.linalg.norm(centres - q_to[:2], axis=1))
        nearest = self._outline_distances(centres).min(axis=1, initial=np.inf)
        free = ((nearest >= self._reach + margin) | (near_end <= exit_radius)).reshape(shape)
        cells = _grid_path(free, tuple(start), tuple(goal))
        return None if cells is None else lo + (np.array(cells, float) + 0.5) * cell

    def narrow_passage(self, q_from: np.ndarray, q_to: np.ndarray, cell: float = 0.05,
                       exit_radius: float = 0.2) -> list[str]:
        """When no grid route keeps the margin: the bodies the shortest route without the margin passes nearer than
        the margin (plus a cell) to, away from the ends: what the passage is between; empty when the base cannot
        get through even touching."""
        points = self._grid_route(q_from, q_to, cell, exit_radius, 0.0)
        if points is None:
            return []
        away = np.minimum(np.linalg.norm(points - q_from[:2], axis=1),
                          np.linalg.norm(points - q_to[:2], axis=1)) > exit_radius
        # a cell's width of slack: the grid route may run a cell off the passage's middle
        tight = self._outline_distances(points[away]) < self._reach + self.margin + cell
        return sorted({self._bodies[j] for j in np.flatnonzero(tight.any(axis=0))})

    def route(self, q_from: np.ndarray, q_to: np.ndarray, cell: float = 0.05, exit_radius: float = 0.2,
              posture: np.ndarray | None = None) -> list[np.ndarray] | None:
        """Configurations (the arm in `posture`, default the home posture; yaw blended from q_from's to q_to's)
        along a shortest 8-connected grid path between the two base positions that keeps the base's outline radius
        plus the margin off every outline, except within exit_radius of either end (keyframes stand close to
        furniture); simplified to the rows the base cannot drive straight between. None when the grid has no such
        path."""
        points = self._grid_route(q_from, q_to, cell, exit_radius, self.margin)
        if points is None:
            return None
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
        turn = self.robot.difference(q_from, q_to)[2]
        rows = []
        for point, length in zip(points[1:-1], arc[1:-1]):
            q = self.robot.home.copy() if posture is None else np.asarray(posture, float).copy()
            q[:2] = point
            q[2] = q_from[2] + turn * length / max(arc[-1], 1e-9)
            rows.append(q)
        return self.shortcut(q_from, rows, q_to)

    def shortcut(self, q_from: np.ndarray, via: Sequence[np.ndarray], q_to: np.ndarray) -> list[np.ndarray]:
        """The rows of `via` that remain when, from each row (starting at q_from), the base drives straight to the
        farthest later row (or q_to) it can reach without touching furniture."""
        path = [q_from] + list(via) + [q_to]
        kept, current = [], 0
        while current < len(path) - 1:
            reach = next((j for j in range(len(path) - 1, current, -1) if self.free(path[current], path[j])),
                         current + 1)
            if reach < len(path) - 1:
                kept.append(path[reach])
            current = reach
        return kept


def _grid_path(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]] | None:
    """A* over the free cells of a 2-D grid (8-connected, Euclidean costs), start and goal included."""
    if not (free[start] and free[goal]):
        return None
    steps = [(di, dj, math.hypot(di, dj)) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
    best = {start: 0.0}
    parent: dict[tuple[int, int], tuple[int, int]] = {}
    queue = [(math.dist(start, goal), start)]
    while queue:
        _, node = heapq.heappop(queue)
        if node == goal:
            cells = [node]
            while cells[-1] in parent:
                cells.append(parent[cells[-1]])
            return cells[::-1]
        for di, dj, length in steps:
            other = (node[0] + di, node[1] + dj)
            if not (0 <= other[0] < free.shape[0] and 0 <= other[1] < free.shape[1]) or not free[other]:
                continue
            cost = best[node] + length
            if cost < best.get(other, math.inf):
                best[other] = cost
                parent[other] = node
                heapq.heappush(queue, (cost + math.dist(other, goal), other))
    return None


@dataclass(frozen=True, eq=False)
class SphereSet:
    """Spheres of one NLP: `centres(q)` 3 x n (numeric or symbolic; a planar disc's centre for a disc), with each
    one's radius, kind ('hand' or 'body' for the robot, planar discs being 'body'; 'held' for a held object), whether
    it is a planar disc and that disc's half height."""
    centres: ca.Function
    radii: np.ndarray
    kinds: np.ndarray
    is_planar: np.ndarray
    half_heights: np.ndarray


@dataclass(frozen=True)
class PairRules:
    """Sphere-obstacle pairs an NLP leaves out: contact the switch makes on purpose (fingers around the object,
    the held object on its support), which the pose constraints or an approach line handle instead.
    Entries are body names or geometry names ('table/top')."""
    all_spheres: frozenset[str] = frozenset()   # obstacles no sphere is kept off
    hand: frozenset[str] = frozenset()          # obstacles the hand spheres may touch
    held: frozenset[str] = frozenset()          # obstacles the held object may touch

    def allowed(self, kind: str, obstacle: Obstacle) -> bool:
        def listed(names: frozenset[str]) -> bool:
            return obstacle.body in names or obstacle.name in names
        return not (listed(self.all_spheres) or (kind == "hand" and listed(self.hand))
                    or (kind == "held" and listed(self.held)))


def _separation(obstacle: Obstacle, centres, radii, half_heights):
    """Planar discs: max(distance in the plane - radius, vertical gap); >= 0 exactly when the upright cylinder and
    the obstacle's upright prism are apart (numeric or symbolic centres, 3 x n)."""
    plane = obstacle.prism(centres)
    z = centres[2, :]
    if isinstance(plane, ca.DM):
        plane, z = np.asarray(plane).ravel(), np.asarray(z).ravel()
        return np.maximum(plane - radii,
                          np.maximum(obstacle.z_low - (z + half_heights), z - half_heights - obstacle.z_high))
    return ca.fmax(ca.vec(plane) - ca.DM(radii), ca.fmax(obstacle.z_low - (ca.vec(z) + ca.DM(half_heights)),
                                                         ca.vec(z) - ca.DM(half_heights) - obstacle.z_high))


def clearances(spheres: SphereSet, obstacles: Sequence[Obstacle], q: np.ndarray) -> np.ndarray:
    """(obstacles x spheres) matrix of sd(centre, obstacle) - radius at a numeric q (planar discs: their
    separation from the obstacle's upright prism)."""
    radii = spheres.radii
    if not obstacles:
        return np.zeros((0, len(radii)))
    centres = spheres.centres(q)
    planar, half_heights = spheres.is_planar, spheres.half_heights
    return np.array([np.where(planar, _separation(o, centres, radii, half_heights),
                              np.asarray(o.sd(centres)).ravel() - radii) for o in obstacles])


def active_pairs(spheres: SphereSet, obstacles: Sequence[Obstacle], guesses: Sequence[np.ndarray],
                 activation: float, rules: PairRules) -> set[tuple[int, int]]:
    """(obstacle, sphere) pairs that come nearer than `activation` at any guess and are not left out by the rules."""
    kinds = spheres.kinds
    allowed = np.ones((len(obstacles), len(kinds)), dtype=bool)
    for j, obstacle in enumerate(obstacles):
        for kind in ("hand", "body", "held"):
            if not rules.allowed(kind, obstacle):
                allowed[j, kinds == kind] = False
    near = np.zeros_like(allowed)
    for q in guesses:
        near |= clearances(spheres, obstacles, q) < activation
    return {(int(j), int(i)) for j, i in zip(*np.nonzero(near & allowed))}


def pair_margins(spheres: SphereSet, obstacles: Sequence[Obstacle], world: World, margins: Margins,
                 slack: float = 0.0) -> np.ndarray:
    """obstacles x spheres: the clearance each pair keeps (furniture: Margins.of the sphere plus `slack`; a movable
    object: Margins.objects)."""
    result = np.tile(margins.of(spheres.is_planar) + slack, (len(obstacles), 1))
    for j, obstacle in enumerate(obstacles):
        if obstacle.body in world.bodies and world.bodies[obstacle.body].movable:
            result[j] = margins.objects
    return result


def collision_rows(spheres: SphereSet, obstacles: Sequence[Obstacle], centres, pairs: set[tuple[int, int]],
                   margins: np.ndarray):
    """sd - radius - margin (planar discs: the separation - margin) for the given pairs, as one column that must be
    >= 0, grouped by obstacle so each sd function maps once. `centres`: spheres.centres of a symbolic q; `margins`:
    obstacles x spheres (pair_margins)."""
    radii, planar, half_heights = spheres.radii, spheres.is_planar, spheres.half_heights
    rows = []
    for j, obstacle in enumerate(obstacles):
        indices = sorted(i for (k, i) in pairs if k == j)
        spatial = [i for i in indices if not planar[i]]
        flat = [i for i in indices if planar[i]]
        if spatial:
            rows.append(ca.vec(obstacle.sd(centres[:, spatial])) - ca.DM(radii[spatial] + margins[j, spatial]))
        if flat:
            rows.append(_separation(obstacle, centres[:, flat], radii[flat], half_heights[flat])
                        - ca.DM(margins[j, flat]))
    return ca.vertcat(*rows) if rows else type(centres)(0, 1)


# ----------------------------------------------------------------------------------------------- the IPOPT program

@dataclass
class NlpSolution:
    x: np.ndarray
    success: bool
    status: str
    seconds: float
    violation: float
    cost: float
    iterations: int


class NlpProgram:
    """min f(x) s.t. lower <= g(x) <= upper, bounds on x: rows are collected, then built once and solved."""

    def __init__(self, x: ca.SX | ca.MX):
        self.x = x
        self._symbol = type(x)
        self._rows: list[ca.SX | ca.MX] = []
        self._lower: list[np.ndarray] = []
        self._upper: list[np.ndarray] = []

    def constrain(self, expression, lower, upper) -> None:
        expression = ca.vec(self._symbol(expression))
        count = expression.numel()
        if count == 0:
            return
        self._rows.append(expression)
        self._lower.append(np.broadcast_to(np.asarray(lower, float), (count,)).copy())
        self._upper.append(np.broadcast_to(np.asarray(upper, float), (count,)).copy())

    @property
    def num_constraints(self) -> int:
        return int(sum(len(lower) for lower in self._lower))

    def stacked(self) -> tuple[ca.SX | ca.MX, np.ndarray, np.ndarray]:
        """(g, lower, upper) of all rows so far."""
        g = ca.vertcat(*self._rows) if self._rows else self._symbol(0, 1)
        lbg = np.concatenate(self._lower) if self._lower else np.zeros(0)
        ubg = np.concatenate(self._upper) if self._upper else np.zeros(0)
        return g, lbg, ubg

    def solve(self, objective, x0: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, *, max_cpu_time: float,
              hessian: str, tolerance: float, max_iter: int = 500, warm: bool = False) -> NlpSolution:
        """`warm`: x0 is nearly the answer (a feasible-looking path): start IPOPT's barrier small and x0 close to
        the bounds it sits at, which saves about a third of the iterations."""
        g, lbg, ubg = self.stacked()
        ipopt = {"print_level": 0, "sb": "yes", "max_cpu_time": max_cpu_time, "max_iter": max_iter,
                 "hessian_approximation": hessian, "tol": 1e-6, "constr_viol_tol": tolerance / 10}
        if warm:
            ipopt.update(mu_init=1e-4, warm_start_init_point="yes", warm_start_bound_push=1e-6,
                         warm_start_mult_bound_push=1e-6)
        options = {"print_time": False, "ipopt": ipopt}
        solver = ca.nlpsol("nlp", "ipopt", {"x": self.x, "f": objective, "g": g}, options)
        start = time.perf_counter()
        result = solver(x0=np.clip(x0, lbx, ubx), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        seconds = time.perf_counter() - start
        x = np.asarray(result["x"]).ravel()
        values = np.asarray(result["g"]).ravel()
        violation = float(max(np.max(lbg - values, initial=0.0), np.max(values - ubg, initial=0.0),
                              np.max(lbx - x, initial=0.0), np.max(x - ubx, initial=0.0)))
        stats = solver.stats()
        status = str(stats["return_status"])
        success = status in ("Solve_Succeeded", "Solved_To_Acceptable_Level") and violation <= tolerance
        return NlpSolution(x, success, status, seconds, violation, float(result["f"]), int(stats["iter_count"]))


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
            raise QueryError(f"world '{world.name}': '{target}' is no support: valid targets are tables "
                             f"{[b.name for b in world.tables()]}, trays {[b.name for b in world.trays()]}, drawers "
                             f"{list(world.drawers)} or a box geometry name like 'cabinet/step1'")
        X_WS = np.asarray(boxes[0].X_WG, float)
        half = np.asarray(boxes[0].geometry.halfSide, float)[:2]
    X_WS = X_WS.copy()
    X_WS[:3, 3] += X_WS[:3, 2] * (world.surface_height(target) - X_WS[2, 3]) / X_WS[2, 2]
    return X_WS, half


def _half_extent(geometry, R_WG: np.ndarray, direction: np.ndarray) -> float:
    """Half extent of a box or cylinder along a world direction."""
    local = R_WG.T @ direction
    if isinstance(geometry, coal.Box):
        return float(np.abs(local) @ np.asarray(geometry.halfSide))
    axial = abs(local[2])
    return float(axial * geometry.halfLength + geometry.radius * math.sqrt(max(0.0, 1.0 - axial ** 2)))


# ----------------------------------------------------------------------------------------------- results

@dataclass(frozen=True, eq=False)
class Keyframe:
    """The configuration of one switch and what it changes.

    `approach_W`: direction the palm travels at the end of the phase into this keyframe; `retreat_W`: direction it
    leaves in at the start of the next phase (level 3 keeps the palm on these lines near the switch).
    """
    switch: Switch
    q: np.ndarray
    cost: float                # weighted squared motion from the previous keyframe (base first)
    held: Held | None          # carried in the phase after the switch (None after a release)
    world_after: World
    grasp: str | None          # "top", "side" or "knob" for grasps
    X_EO: np.ndarray | None    # grasps: the grasped body in the palm frame
    approach_W: np.ndarray
    retreat_W: np.ndarray
    seconds: float


KeyframeCache = dict
"""Keyframes (or why a switch is infeasible) keyed by the switch and its situation (objects, drawers, what the hand
holds, the previous keyframe): pass the same dict to several SwitchOptimiser.solve calls on one world so candidate
plans with a common prefix solve it once, and a switch found infeasible fails at once."""


@dataclass(frozen=True, eq=False)
class SwitchResult:
    success: bool
    keyframes: tuple[Keyframe, ...]   # the feasible prefix when a switch failed
    failed_index: int | None          # the switch that is infeasible: prune switches[:failed_index + 1]
    reason: str
    seconds: float


KNOB_TAKING = ("grasp_knob",)                    # the hand comes to a knob at this switch
KNOB_RELEASING = ("open_drawer", "close_drawer")  # ... and leaves it after this one


def knob_geometry(drawer: Drawer) -> str:
    """World geometry name of a drawer's knob (world.py puts the knob last)."""
    return f"{drawer.name}/{drawer.primitives[-1].name}"


def phase_scenes(world: World, keyframes: Sequence[Keyframe], held: Held | None = None) -> list[PhaseScene]:
    """Scene of each phase: phase k ends at keyframe k (phase 0 starts in `world` holding `held`); one more scene
    follows the last switch. A phase that ends at a knob grasp or starts at a drawer release lets the hand touch
    that drawer's knob."""
    worlds = [world] + [k.world_after for k in keyframes]
    helds = [held] + [k.held for k in keyframes]
    scenes = []
    for index in range(len(worlds)):
        ending = keyframes[index].switch if index < len(keyframes) else None
        starting = keyframes[index - 1].switch if index > 0 else None
        contact = {knob_geometry(worlds[index].drawers[s.object])
                   for s, kinds in ((ending, KNOB_TAKING), (starting, KNOB_RELEASING)) if s is not None and s.kind in kinds}
        scenes.append(PhaseScene(worlds[index], helds[index], frozenset(contact)))
    return scenes


# ----------------------------------------------------------------------------------------------- switch problems

@dataclass
class _SwitchProblem:
    """One switch as an NLP recipe: obstacles, pose constraints, the IK target for seeding, the exact check."""
    label: str
    world: World                  # world state the keyframe lives in (obstacles)
    exclude: tuple[str, ...]      # bodies that are not obstacles at all (they ride on the hand)
    rules: PairRules
    gripper: float                # gripper value of the robot spheres
    held: Held | None             # held-object spheres
    pose_constraints: Callable[[ca.SX, ca.SX], list[tuple[ca.SX, object, object]]]  # (R_WE, p_WE) -> rows
    palm_target: np.ndarray
    approach_W: np.ndarray        # the palm comes in along this: IK seeds also try palm_target - pre_distance * it
    check: Callable[[np.ndarray], list[tuple[str, str]]]
    finish: Callable[[np.ndarray], tuple[Held | None, World, str | None, np.ndarray | None, np.ndarray, np.ndarray]]
    # a guess made from the previous keyframe (a drawer moves the hand a few cm from where it grasped the knob)
    from_previous: Callable[[np.ndarray], np.ndarray] | None = None
    release: bool = False         # the gripper opens at this switch: its open fingers must be free too
    # ideal palm poses for a seed configuration, best first: a seed moved onto one satisfies the pose constraints
    palm_poses: Callable[[np.ndarray], list[np.ndarray]] = lambda q: []


class SwitchOptimiser:
    """Build once per robot (sphere model, symbolic kinematics), then `solve` switch sequences in any world."""

    def __init__(self, robot: RobotModel, params: KeyframeParams = KeyframeParams(),
                 collision_model: CollisionModel | None = None, ik_params: IkParams = IkParams()):
        self.robot, self.params = robot, params
        self.model = collision_model if collision_model is not None else CollisionModel(robot)
        self.clearance = FurnitureClearance(robot, params.margins, self.model.planar_geometries)
        self.ik_params = ik_params
        self._gap_open = finger_gap(robot, robot.config.gripper_open)
        self._arm = slice(3, robot.nq)
        weights = np.full(robot.nq, params.arm_weight)
        weights[:2], weights[2] = params.base_weight, params.yaw_weight
        self._weights = weights

    # ----- public -----------------------------------------------------------------------------------------
    def solve(self, world: World, switches: Sequence[Switch], q_start: np.ndarray, rng: np.random.Generator,
              seeds: Sequence[np.ndarray | None] | None = None, held: Held | None = None,
              cache: KeyframeCache | None = None) -> SwitchResult:
        """One keyframe per switch, in order; stops at the first infeasible switch (failed_index names it).

        seeds[k] (optional) is a configuration near switch k's end-effector point (the reachability graph's node);
        without one, WholeBodyIk provides it. `held` is what the hand carries before the first switch. `cache`
        (see KeyframeCache) returns the answer of an earlier call for the same switch in the same situation.
        """
        start = time.perf_counter()
        q_start = self._checked_q(q_start, "q_start")
        seeds = list(seeds) if seeds is not None else [None] * len(switches)
        if len(seeds) != len(switches):
            raise QueryError(f"switch optimisation: got {len(seeds)} seeds for {len(switches)} switches")
        keyframes: list[Keyframe] = []
        q_previous = q_start
        for index, switch in enumerate(switches):
            seed = None if seeds[index] is None else self._checked_q(seeds[index], f"seeds[{index}]")
            target = f" -> {switch.target}" if switch.target else ""
            label = f"switch {index} ({switch.kind} {switch.object}{target})"
            key = (switch, _state_key(world), held, None if seed is None else seed.tobytes(),
                   np.round(q_previous, 9).tobytes())
            if cache is not None and key in cache:
                outcome = cache[key]
            else:
                try:
                    problems = self._problems(world, switch, held, label, seed if seed is not None else q_previous,
                                              rng)
                    outcome = self._solve_best(switch, problems, seed, q_previous, rng)
                except _Infeasible as failure:
                    outcome = str(failure)
                if cache is not None:
                    cache[key] = outcome
            if isinstance(outcome, str):
                return SwitchResult(False, tuple(keyframes), index, f"{label} is infeasible: {outcome}",
                                    time.perf_counter() - start)
            keyframes.append(outcome)
            world, held, q_previous = outcome.world_after, outcome.held, outcome.q
        return SwitchResult(True, tuple(keyframes), None, "", time.perf_counter() - start)

    # ----- input checks -----------------------------------------------------------------------------------
    def _checked_q(self, q, what: str) -> np.ndarray:
        q = np.asarray(q, float)
        if q.shape != (self.robot.nq,) or not np.all(np.isfinite(q)):
            raise QueryError(f"switch optimisation: {what} must be {self.robot.nq} finite numbers "
                             f"({list(self.robot.joint_names)}), got {np.ravel(q).tolist()}")
        return q

    def _object(self, world: World, name: str, label: str) -> Body:
        if name not in world.bodies or not world.bodies[name].movable:
            raise QueryError(f"{label}: '{name}' is not a movable object of world '{world.name}'; objects: "
                             f"{[b.name for b in world.objects()]}")
        return world.bodies[name]

    def _drawer(self, world: World, name: str, label: str) -> Drawer:
        if name not in world.drawers:
            raise QueryError(f"{label}: '{name}' is not a drawer of world '{world.name}'; drawers: "
                             f"{list(world.drawers)}")
        return world.drawers[name]

    # ----- dispatch ---------------------------------------------------------------------------------------
    def _problems(self, world: World, switch: Switch, held: Held | None, label: str,
                  q_near: np.ndarray, rng: np.random.Generator) -> list[Callable[[], _SwitchProblem]]:
        """The switch's problem variants, in the order to try them, each built only when it is tried."""
        kind = switch.kind
        approaches = self.params.grasp_approaches
        if kind in ("grasp", "grasp_knob") and held is not None:
            raise QueryError(f"{label}: the hand already holds '{held.name}'; a grasp needs an empty hand")
        if kind in ("place", "drop", "open_drawer", "close_drawer"):
            if held is None or held.name != switch.object:
                holding = f"'{held.name}'" if held is not None else "nothing"
                raise QueryError(f"{label}: needs '{switch.object}' in the hand, but the hand holds {holding}")
        if kind == "grasp":
            body = self._object(world, switch.object, label)

            def grasp(approach: str) -> Callable[[], _SwitchProblem]:
                def make() -> _SwitchProblem:
                    q_stand = q_near
                    if approach == "side":
                        # a side grasp comes from where the robot can stand to reach the object, not from where
                        # it is now
                        above = body.X_WB[:3, 3] + E_Z * 0.15
                        standing = self._ik_solutions(self._ik(world, ()), above, rng, q_near, q_near)[0]
                        q_stand = standing[0] if standing else q_near
                    return self._grasp_problem(world, body, approach, label, q_stand)
                return make

            return [grasp(approach) for approach in approaches]
        if kind in ("place", "drop"):
            if switch.target is None:
                wanted = "a drawer" if kind == "drop" else "a tray or table"
                raise QueryError(f"{label}: a {kind} needs a target ({wanted})")
            if kind == "drop":
                self._drawer(world, switch.target, label)
            return [lambda: self._release_problem(world, held, switch.target, kind, label, q_near)]
        if kind == "grasp_knob":
            drawer = self._drawer(world, switch.object, label)
            return [lambda: self._knob_problem(world, drawer, label)]
        if kind in ("open_drawer", "close_drawer"):
            drawer = self._drawer(world, switch.object, label)
            opening = drawer.max_opening if kind == "open_drawer" else 0.0
            return [lambda: self._drawer_problem(world, held, drawer, opening, label)]
        raise QueryError(f"{label}: unknown switch kind '{kind}'; valid: grasp, place, drop, grasp_knob, "
                         f"open_drawer, close_drawer")

    # ----- grasp ------------------------------------------------------------------------------------------
    def _grasp_problem(self, world: World, body: Body, approach: str, label: str, q_near: np.ndarray) -> _SwitchProblem:
        """Palm z along the approach (top: down; side: horizontal, away from the robot), the object centre `depth`
        along it (between the fingers), the fingers closing across a face that fits the open gripper."""
        params, robot = self.params, self.robot
        item = next(g for g in world.collision_geometries() if g.body == body.name)
        geometry, R_WO, c_WO = item.geometry, body.X_WB[:3, :3], body.X_WB[:3, 3]
        up_index = int(np.argmax(np.abs(R_WO[2])))  # the object axis nearest to vertical
        up_axis_O = np.eye(3)[up_index] * np.sign(R_WO[2, up_index])
        room = self._gap_open - 2 * params.finger_clearance
        if isinstance(geometry, coal.Box):
            a, b = (k for k in range(3) if k != up_index)
            half = np.asarray(geometry.halfSide, float)
            fits = {a: 2 * half[a] <= room, b: 2 * half[b] <= room}
            # top: the fingers (palm y) close along a fitting axis; side: the palm z meets the face whose
            # perpendicular horizontal axis fits
            aligned_axes = [R_WO[:, k] for k, other in ((a, b), (b, a)) if fits[k if approach == "top" else other]]
            footprint_O = np.array([sa * half[a] * np.eye(3)[a] + sb * half[b] * np.eye(3)[b]
                                    for sa in (-1, 1) for sb in (-1, 1)])
            footprint_radius = 0.0
            feasible = bool(aligned_axes)
        else:
            aligned_axes, footprint_O, footprint_radius = [], np.zeros((0, 3)), float(geometry.radius)
            feasible = 2 * float(geometry.radius) <= room
        if not feasible:
            raise _Infeasible(f"'{body.name}' is wider than the open gripper ({self._gap_open:.3f} m, "
                              f"{params.finger_clearance} m clearance per side)")
        half_height = _half_extent(geometry, R_WO, E_Z)
        towards = c_WO[:2] - q_near[:2]
        u = np.append(towards / max(float(np.linalg.norm(towards)), 1e-9), 0.0)
        if approach == "top":
            direction, extent, grasp_point = -E_Z, half_height, c_WO
        else:
            horizontal_axes = [R_WO[:, k] for k in range(3) if k != up_index]
            direction, extent = u, max(_half_extent(geometry, R_WO, axis) for axis in horizontal_axes)
            grasp_point = c_WO + E_Z * max(0.0, half_height - params.side_grasp_from_top)
        depth = max(params.grasp_depth, extent + params.palm_clearance)
        cos_tol, sin_tol = math.cos(params.approach_tolerance), math.sin(params.approach_tolerance)

        def palm_poses(q_seed):
            """Palm z along the approach, the fingers across a face that fits (either sign; nearest to the seed)."""
            R_seed = robot.frame_pose(q_seed)[:3, :3]
            if approach == "top":
                closing = aligned_axes or [np.cross(E_Z, u)]
                frames = [(-E_Z, sign * axis) for axis in closing for sign in (1, -1)]
            else:
                faces = [sign * axis for axis in aligned_axes for sign in (1, -1)] or [u]
                frames = [(n, np.cross(n, E_Z)) for n in faces if n @ u >= math.cos(params.side_cone)]
            return _palm_poses_nearest_first(R_seed, [(z_axis, y_axis - (y_axis @ z_axis) * z_axis)
                                                      for z_axis, y_axis in frames], grasp_point, depth)

        def pose_constraints(R_WE, p_WE):
            rows = [(p_WE + depth * R_WE[:, 2] - ca.DM(grasp_point), 0.0, 0.0)]
            if approach == "top":
                rows.append((ca.dot(R_WE[:, 2], ca.DM(-E_Z)), cos_tol, 1.0))
                aligned = R_WE[:, 1]
            else:
                rows += [(R_WE[2, 2], -sin_tol, sin_tol),  # palm z horizontal
                         (R_WE[2, 1], -sin_tol, sin_tol),  # the fingers close horizontally
                         (ca.dot(R_WE[:, 2], ca.DM(u)), math.cos(params.side_cone), 1.0)]
                aligned = R_WE[:, 2]
            if aligned_axes:
                rows.append(_alignment(aligned, aligned_axes, params.approach_tolerance))
            return rows

        def finish(q):
            X_WE = robot.frame_pose(q)
            X_EW = np.linalg.inv(X_WE)
            width = 2 * _half_extent(geometry, R_WO, X_WE[:3, 1])  # across the fingers
            held = Held(body.name, "object", approach, X_EW @ body.X_WB, gripper_for_gap(robot, width),
                        ((body.name, geometry, X_EW @ item.X_WG),), (body.name,), up_axis_O, half_height,
                        footprint_O, footprint_radius)
            return held, world, approach, held.X_EO, X_WE[:3, 2].copy(), E_Z.copy()

        def check(q):
            held = finish(q)[0]
            free = self.clearance.checker(PhaseScene(world, None)).colliding_pairs(q, robot.config.gripper_open)
            return free + self.clearance.checker(PhaseScene(world, held)).colliding_pairs(q, held.gripper)

        return _SwitchProblem(f"{label}, {approach} grasp", world, (), PairRules(all_spheres=frozenset({body.name})),
                              robot.config.gripper_open, None, pose_constraints, grasp_point - depth * direction,
                              direction, check, finish, palm_poses=palm_poses)

    # ----- place / drop -----------------------------------------------------------------------------------
    def _release_problem(self, world: World, held: Held, target: str, kind: str, label: str,
                         q_near: np.ndarray) -> _SwitchProblem:
        """The held object (X_WO = X_WE(q) X_EO) upright on the target surface (place) or over the drawer floor
        (drop), its footprint inside the region; the target itself is not an obstacle of the held object."""
        params, robot = self.params, self.robot
        X_WS, half = support_region(world, target)
        half_inner = half - params.support_margin - held.footprint_radius
        if np.any(half_inner <= 0):
            raise _Infeasible(f"'{held.name}' does not fit on '{target}' (region half extents "
                              f"{np.round(half, 3).tolist()})")
        surface = float(X_WS[2, 3])
        X_EO = held.X_EO
        tilt = params.upright_tolerance if kind == "place" else params.drop_tilt_tolerance
        if kind == "place":
            bottom_range = (surface + params.place_lift, surface + params.place_lift)
        else:
            bottom_range = (surface + params.drop_height[0], surface + params.drop_height[1])
        R_SW = X_WS[:3, :3].T

        def pose_constraints(R_WE, p_WE):
            R_WO = ca.mtimes(R_WE, ca.DM(X_EO[:3, :3]))
            p_WO = p_WE + ca.mtimes(R_WE, ca.DM(X_EO[:3, 3]))
            rows = [(ca.dot(ca.mtimes(R_WO, ca.DM(held.up_axis_O)), ca.DM(E_Z)), math.cos(tilt), 1.0),
                    (p_WO[2] - held.half_height, *bottom_range)]
            points = [p_WO] if len(held.footprint_O) == 0 else \
                [p_WO + ca.mtimes(R_WO, ca.DM(corner)) for corner in held.footprint_O]
            for point in points:
                local = ca.mtimes(ca.DM(R_SW), point - ca.DM(X_WS[:3, 3]))
                rows.append((local[:2], -half_inner, half_inner))
            return rows

        def finish(q):
            X_WE = robot.frame_pose(q)
            X_WO = X_WE @ X_EO
            settled = _settled_pose(X_WO, held, surface)
            world_after = world.with_object_pose(held.name, settled)
            return None, world_after, None, None, -E_Z.copy(), -X_WE[:3, 2]

        def check(q):
            holding = self.clearance.checker(PhaseScene(world, held)).colliding_pairs(q, held.gripper)
            released = self.clearance.checker(PhaseScene(finish(q)[1], None)).colliding_pairs(
                q, robot.config.gripper_open)
            return holding + released

        centre_height = 0.5 * sum(bottom_range) - surface + held.half_height
        finger_reach = self._gap_open / 2 + params.finger_clearance

        def palm_poses(q_seed):
            """The object upright on a free spot, turned about the vertical by quarter turns from how the seed holds
            it, with room for the open fingers (see _release_poses)."""
            X_WO = _settled_pose(robot.frame_pose(q_seed) @ X_EO, held, 0.0)
            return _release_poses(world, held, X_WS, half, half_inner, X_WO, centre_height, finger_reach)

        centre_target = palm_poses(q_near)[0] @ X_EO @ np.array([0.0, 0.0, 0.0, 1.0])
        # the object stays above the surface, so nothing below it (the table under a tray) can touch it
        below = frozenset(g.name for g in world.collision_geometries(exclude=held.bodies)
                          if g.X_WG[2, 3] + _half_extent(g.geometry, g.X_WG[:3, :3], E_Z) <= surface + 1e-6)
        return _SwitchProblem(label, world, held.bodies, PairRules(held=below | {target}), held.gripper, held,
                              pose_constraints, centre_target[:3] - _palm_to_object(held, centre_target[:3], q_near),
                              -E_Z,
                              check, finish, release=True, palm_poses=palm_poses)

    # ----- drawers ----------------------------------------------------------------------------------------
    def _knob_problem(self, world: World, drawer: Drawer, label: str) -> _SwitchProblem:
        """Palm z against the drawer axis, the knob on it between the fingers, the fingertips knob_standoff short of
        the drawer front."""
        params, robot = self.params, self.robot
        knob = drawer.primitives[-1]
        radius, length = knob.size
        knob_W = world.knob_position(drawer.name)
        axis = np.asarray(drawer.axis_W, float)
        depth = max(params.grasp_depth, length / 2 + params.palm_clearance,
                    params.fingertip_length + params.knob_standoff - length / 2)
        cos_tol = math.cos(params.knob_alignment)
        if 2 * radius + 2 * params.finger_clearance > self._gap_open:
            raise _Infeasible(f"the knob of '{drawer.name}' is wider than the open gripper")

        def palm_poses(q_seed):
            """Palm z into the drawer, the fingers closing across the knob horizontally or vertically (nearest to
            the seed first)."""
            R_seed = robot.frame_pose(q_seed)[:3, :3]
            z_axis = -axis
            across = np.cross(z_axis, E_Z)
            return _palm_poses_nearest_first(R_seed, [(z_axis, y_axis) for y_axis in (across, -across, E_Z, -E_Z)],
                                             knob_W, depth)

        def pose_constraints(R_WE, p_WE):
            return [(p_WE + depth * R_WE[:, 2] - ca.DM(knob_W), 0.0, 0.0),
                    (ca.dot(R_WE[:, 2], ca.DM(-axis)), cos_tol, 1.0)]

        def finish(q):
            X_WE = robot.frame_pose(q)
            held = self._held_drawer(world, drawer.name, X_WE, gripper_for_gap(robot, 2 * radius))
            return held, world, "knob", held.X_EO, X_WE[:3, 2].copy(), axis.copy()

        def check(q):
            # the fingers close around the knob, knob_standoff short of the front: the hand may come nearer the
            # drawer than the arm margin at this switch (the path's windows around it keep the motion straight)
            touching = frozenset({drawer.name})
            free = self.clearance.checker(PhaseScene(world, None, touching)).colliding_pairs(
                q, robot.config.gripper_open)
            held = finish(q)[0]
            return free + self.clearance.checker(PhaseScene(world, held, touching)).colliding_pairs(q, held.gripper)

        return _SwitchProblem(label, world, (), PairRules(hand=frozenset({knob_geometry(drawer)})),
                              robot.config.gripper_open,
                              None, pose_constraints, knob_W + depth * axis, -axis, check, finish,
                              palm_poses=palm_poses)

    def _held_drawer(self, world: World, name: str, X_WE: np.ndarray, gripper: float) -> Held:
        """The drawer and the objects resting in it, as parts riding on the hand."""
        drawer = world.drawers[name]
        probe = world.with_drawer_opening(name, drawer.max_opening if drawer.opening < drawer.max_opening / 2 else 0.0)
        riding = tuple(b for b in world.objects() if not np.allclose(probe.bodies[b.name].X_WB, b.X_WB))
        riders = {b.name for b in riding}
        X_EW = np.linalg.inv(X_WE)
        parts = tuple((g.name, g.geometry, X_EW @ g.X_WG) for g in world.collision_geometries()
                      if g.body == name or g.body in riders)
        return Held(name, "drawer", "knob", X_EW @ drawer.X_WD, gripper, parts, (name,) + tuple(sorted(riders)))

    def _drawer_problem(self, world: World, held: Held, drawer: Drawer, opening: float, label: str) -> _SwitchProblem:
        """The hand where the knob is at the new opening, in the same orientation (the drawer moved with it)."""
        robot = self.robot
        world_after = world.with_drawer_opening(drawer.name, opening)
        X_WE_target = world_after.drawers[drawer.name].X_WD @ np.linalg.inv(held.X_EO)

        def pose_constraints(R_WE, p_WE):
            error = ca.mtimes(ca.DM(X_WE_target[:3, :3].T), R_WE)
            skew = ca.vertcat(error[2, 1] - error[1, 2], error[0, 2] - error[2, 0], error[1, 0] - error[0, 1])
            return [(p_WE - ca.DM(X_WE_target[:3, 3]), 0.0, 0.0), (skew, 0.0, 0.0),
                    (ca.trace(error), 2.0, 3.0)]  # trace > 1 rules out the half-turn that also zeroes the skew part

        def finish(q):
            X_WE = robot.frame_pose(q)
            return None, world_after, None, None, -X_WE[:3, 2], -X_WE[:3, 2]

        def check(q):
            X_WE = robot.frame_pose(q)
            moved = self._held_drawer(world_after, drawer.name, X_WE, held.gripper)
            holding = self.clearance.checker(PhaseScene(world_after, moved)).colliding_pairs(q, held.gripper)
            released = self.clearance.checker(PhaseScene(world_after, None, frozenset({drawer.name}))).colliding_pairs(
                q, robot.config.gripper_open)
            return holding + released

        return _SwitchProblem(label, world_after, (), PairRules(hand=frozenset({drawer.name})), held.gripper, None,
                              pose_constraints, X_WE_target[:3, 3], -np.asarray(drawer.axis_W, float), check, finish,
                              from_previous=lambda q: displaced_configuration(
                                  robot, q, X_WE_target[:3, 3] - robot.frame_pose(q)[:3, 3]))

    # ----- solving ----------------------------------------------------------------------------------------
    def _ik(self, world: World, exclude: tuple[str, ...]) -> WholeBodyIk:
        """Whole-body position IK (Eq. 2) against the world minus the excluded bodies."""
        checker = self.robot.collision_checker(world.collision_geometries(exclude=exclude))

        def static_obstacle(x: np.ndarray) -> str | None:
            return world.point_in_obstacle(x, exclude=exclude)

        return WholeBodyIk(self.robot, checker, static_obstacle, self.ik_params)

    def _solve_best(self, switch: Switch, problems: list[Callable[[], _SwitchProblem]], seed: np.ndarray | None,
                    q_previous: np.ndarray, rng: np.random.Generator) -> Keyframe | str:
        """The keyframe of the first feasible problem variant (e.g. top, then side grasp), or why none is."""
        best: Keyframe | None = None
        reasons = []
        start = time.perf_counter()
        for make in problems:
            try:
                problem = make()
            except _Infeasible as failure:
                reasons.append(str(failure))
                continue
            outcome = self._solve_problem(problem, seed, q_previous, rng)
            if isinstance(outcome, str):
                reasons.append(f"{problem.label}: {outcome}")
                continue
            held, world_after, grasp, X_EO, approach_W, retreat_W = problem.finish(outcome)
            best = Keyframe(switch, outcome, self._motion_cost(outcome, q_previous), held, world_after, grasp, X_EO,
                            approach_W, retreat_W, 0.0)
            break
        if best is None:
            return "; ".join(reasons)
        return dataclasses.replace(best, seconds=time.perf_counter() - start)

    def _motion_cost(self, q: np.ndarray, q_previous: np.ndarray) -> float:
        """Weighted squared motion from the previous keyframe (base first): how a keyframe is chosen."""
        return float(self._weights @ self.robot.difference(q_previous, q) ** 2)

    def _ik_solutions(self, ik: WholeBodyIk, target: np.ndarray, rng: np.random.Generator, hint: np.ndarray,
                      q_previous: np.ndarray) -> tuple[list[np.ndarray], str]:
        """Collision-free IK solutions from the hint and from base placements around the target, the ones that move
        least from the previous keyframe first (at most ik_candidates), or why there is none. Trying every
        placement instead of taking the first success keeps the robot on the near side of a table."""
        obstacle = ik.point_in_obstacle(target)
        if obstacle is not None:
            return [], f"target {np.round(target, 3).tolist()} is inside obstacle '{obstacle}'"
        found, converged = [], False
        for start in ik.seeds(target, rng, hint):
            q, error = ik.descend(start, target)
            if error > ik.params.position_tolerance:
                continue
            converged = True
            if not ik.checker.in_collision(q):
                found.append(q)
        if not found:
            what = "every IK solution collides" if converged else "out of reach (IK did not converge)"
            return [], f"target {np.round(target, 3).tolist()}: {what}"
        found.sort(key=lambda q: self._motion_cost(q, q_previous))
        kept: list[np.ndarray] = []
        for q in found:
            if all(np.linalg.norm(q[:2] - other[:2]) > 0.1 for other in kept):
                kept.append(q)
        return kept[:self.params.ik_candidates], ""

    def _guesses(self, problem: _SwitchProblem, seed: np.ndarray | None, q_previous: np.ndarray,
                 rng: np.random.Generator) -> tuple[np.ndarray | None, list[np.ndarray], str]:
        """(reference for the objective, initial guesses, why IK failed)."""
        robot = self.robot
        ik = self._ik(problem.world, problem.exclude)
        hint = seed if seed is not None else q_previous
        # IPOPT's answer depends on its start: IK at the palm target and backed off along the approach (where the
        # palm is free of what it grasps) give different starts
        solutions, reasons = [], []
        for target in (problem.palm_target, problem.palm_target - self.params.pre_distance * problem.approach_W):
            found, reason = self._ik_solutions(ik, target, rng, hint, q_previous)
            solutions += found
            reasons.append(reason)
        moved = problem.from_previous(q_previous) if problem.from_previous is not None else None
        # an IK solution moved onto an ideal palm pose satisfies the pose constraints: IPOPT only has collisions
        # left to fix from there
        posed = [pose_configuration(robot, q, X) for q in solutions for X in problem.palm_poses(q)[:2]]
        guesses = []
        for guess in [g for g in (seed, moved) if g is not None] + posed + solutions:
            if all(robot.distance(guess, other) > 1e-3 for other in guesses):
                guesses.append(guess)
        reference = guesses[0] if guesses else None
        return reference, guesses, "; ".join(r for r in reasons if r)

    def _solve_problem(self, problem: _SwitchProblem, seed: np.ndarray | None, q_previous: np.ndarray,
                       rng: np.random.Generator):
        params, robot = self.params, self.robot
        reference, guesses, ik_reason = self._guesses(problem, seed, q_previous, rng)
        if reference is None:
            return f"no seed given and the whole-body IK found none ({ik_reason})"
        spheres = self.model.sphere_set(problem.gripper, problem.held, problem.release)
        obstacles = self.model.obstacles_near(problem.world, np.array([g[:2] for g in guesses]), params.reach_radius,
                                              problem.exclude)
        # MX calls of the collision model's functions: their derivatives are built once, not per NLP
        q = ca.MX.sym("q", robot.nq)
        R_WE, p_WE = self.model.ee_pose(q)
        pose_rows = problem.pose_constraints(R_WE, p_WE)
        centres = spheres.centres(q)
        weights = ca.DM(self._weights)
        home_arm = ca.DM(robot.home[self._arm])
        objective = ca.sum1(weights * (q - ca.DM(reference)) ** 2) \
            + params.posture_weight * ca.sumsqr(q[self._arm] - home_arm)
        lbx, ubx = robot.lower.copy(), robot.upper.copy()
        margins = pair_margins(spheres, obstacles, problem.world, params.margins)
        failures = []
        for guess in guesses:
            guess = _unwrapped_near(robot, guess, reference)
            pairs = active_pairs(spheres, obstacles, [guess], params.activation_distance, problem.rules)
            x0 = guess
            for _ in range(params.max_rounds):
                program = NlpProgram(q)
                for expression, lower, upper in pose_rows:
                    program.constrain(expression, lower, upper)
                program.constrain(collision_rows(spheres, obstacles, centres, pairs, margins), 0.0, np.inf)
                solution = program.solve(objective, x0, lbx, ubx, max_cpu_time=params.max_cpu_time,
                                         hessian=params.hessian, tolerance=params.constraint_tolerance,
                                         max_iter=params.max_iterations)
                if not solution.success:
                    failures.append(f"IPOPT {solution.status} (constraint violation {solution.violation:.2g})")
                    break
                q_found = solution.x.copy()
                q_found[robot.continuous] = (q_found[robot.continuous] + np.pi) % (2 * np.pi) - np.pi
                colliding = problem.check(q_found)
                if not colliding:
                    return q_found
                more = active_pairs(spheres, obstacles, [q_found], params.activation_distance, problem.rules)
                if more <= pairs:
                    failures.append(f"coal finds collisions {colliding[:3]} that the sphere model does not see")
                    break
                pairs |= more
                x0 = q_found
            else:
                failures.append(f"still colliding after {params.max_rounds} active-set rounds")
        return "; ".join(failures)


def _state_key(world: World) -> tuple:
    """What a keyframe depends on besides the switch: where the objects are and how far the drawers are open."""
    return (tuple((body.name, np.round(body.X_WB, 9).tobytes()) for body in world.objects()),
            tuple((name, round(drawer.opening, 9)) for name, drawer in world.drawers.items()))


class _Infeasible(Exception):
    """A switch that cannot exist geometrically: reported in the SwitchResult, not raised to the caller."""


def _alignment(v: ca.SX, axes: Sequence[np.ndarray], tolerance: float) -> tuple[ca.SX, float, float]:
    """v parallel (either sign) to one axis, or - for two orthogonal axes - to either of them."""
    if len(axes) == 1:
        return ca.dot(v, ca.DM(axes[0])) ** 2, math.cos(tolerance) ** 2, 1.0
    c1, c2 = ca.dot(v, ca.DM(axes[0])), ca.dot(v, ca.DM(axes[1]))
    # for a unit v in the plane of the axes, c1^2 - c2^2 = cos(2 angle): +-1 exactly when aligned with one
    return (c1 ** 2 - c2 ** 2) ** 2, math.cos(2 * tolerance) ** 2, 1.0


def _settled_pose(X_WO: np.ndarray, held: Held, surface: float) -> np.ndarray:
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


def _release_poses(world: World, held: Held, X_WS: np.ndarray, half: np.ndarray, half_inner: np.ndarray,
                   X_WO_carried: np.ndarray, centre_height: float, finger_reach: float, spacing: float = 0.08,
                   grid: int = 9, central: float = 0.15) -> list[np.ndarray]:
    """Palm poses for releasing `held` on a support, best first: the object upright at a spot of a grid over the
    region's central part, turned about the vertical by 0, 1, 2 or 3 quarter turns from how it is carried. A spot
    should keep `spacing` from the objects already there and leave room inside the region for the open fingertips
    (finger_reach either side of the object along the palm y axis), so that a tray fills up in a row beside its
    first object instead of the next object being aimed at it; among those, the nearest to the centre with the least
    turning wins."""
    X_SW = np.linalg.inv(X_WS)
    reach = max((float(np.linalg.norm(corner[:2])) for corner in held.footprint_O), default=held.footprint_radius)
    room = np.minimum(np.maximum(half_inner - reach + held.footprint_radius, 0.0), central)
    others = []
    for body in world.objects():
        local = X_SW[:3, :3] @ body.X_WB[:3, 3] + X_SW[:3, 3]
        if body.name not in held.bodies and np.all(np.abs(local[:2]) <= half) and 0 < local[2] < 0.3:
            others.append(local[:2])
    others = np.array(others).reshape(-1, 2)
    u, v = np.meshgrid(np.linspace(-room[0], room[0], grid), np.linspace(-room[1], room[1], grid), indexing="ij")
    spots = np.column_stack([u.ravel(), v.ravel()])
    gap = np.min(np.linalg.norm(spots[:, None] - others[None], axis=2), axis=1) if len(others) \
        else np.full(len(spots), 1.0)
    X_EO_inverse = np.linalg.inv(held.X_EO)
    options = []
    for turns in range(4):
        angle = turns * math.pi / 2
        R_turn = np.array([[math.cos(angle), -math.sin(angle), 0.0], [math.sin(angle), math.cos(angle), 0.0],
                           [0.0, 0.0, 1.0]])
        X_WO = X_WO_carried.copy()
        X_WO[:3, :3] = R_turn @ X_WO_carried[:3, :3]
        palm_y_S = (X_SW[:3, :3] @ (X_WO @ X_EO_inverse)[:3, :3][:, 1])[:2]
        tips = [spots + sign * finger_reach * palm_y_S for sign in (1, -1)]
        fingers_inside = np.all([np.all(np.abs(t) <= half, axis=1) for t in tips], axis=0)
        fingers_apart = np.all([np.min(np.linalg.norm(t[:, None] - others[None], axis=2), axis=1) >= spacing / 2
                                for t in tips], axis=0) if len(others) else np.ones(len(spots), bool)
        score = np.where(fingers_inside & fingers_apart & (gap >= spacing), 0.0, -1.0) + np.minimum(gap, spacing) \
            - 0.1 * np.linalg.norm(spots, axis=1) - 0.01 * min(turns, 4 - turns)
        for k in np.argsort(-score)[:1]:
            X = X_WO.copy()
            X[:3, 3] = X_WS[:3, :3] @ np.array([spots[k, 0], spots[k, 1], centre_height]) + X_WS[:3, 3]
            options.append((float(score[k]), X @ X_EO_inverse))
    return [X for _, X in sorted(options, key=lambda item: -item[0])]


def _palm_to_object(held: Held, centre_W: np.ndarray, q_near: np.ndarray) -> np.ndarray:
    """Object centre minus palm position for an upright carry, to seed the IK of a release: a top grasp holds the
    object below the palm, a side grasp beside it, on the far side from the robot."""
    depth = float(np.linalg.norm(held.X_EO[:3, 3]))
    if held.grasp == "top":
        return -E_Z * depth
    towards = centre_W[:2] - q_near[:2]
    return np.append(towards / max(float(np.linalg.norm(towards)), 1e-9), 0.0) * depth


def pose_configuration(robot: RobotModel, q: np.ndarray, X_WE: np.ndarray, iterations: int = 60,
                       base_weight: float = 10.0, step_limit: float = 0.3) -> np.ndarray:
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


def displaced_configuration(robot: RobotModel, q: np.ndarray, delta_W: np.ndarray, iterations: int = 30,
                            base_weight: float = 10.0) -> np.ndarray:
    """A configuration whose end effector is translated by delta_W with the same orientation: a pre-pose, or where
    a drawer pull ends."""
    target = robot.frame_pose(q)
    target[:3, 3] += delta_W
    return pose_configuration(robot, q, target, iterations, base_weight)


def _rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(R_a.T @ R_b)))


def _palm_poses_nearest_first(R_seed: np.ndarray, axes: Sequence[tuple[np.ndarray, np.ndarray]], point: np.ndarray,
                              depth: float) -> list[np.ndarray]:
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


def _unwrapped_near(robot: RobotModel, q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """q with its continuous joints moved by whole turns to lie within pi of the reference."""
    q = np.asarray(q, float).copy()
    q[robot.continuous] = reference[robot.continuous] + robot.difference(reference, q)[robot.continuous]
    return q
