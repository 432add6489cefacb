"""LGP level 2: switch (keyframe) optimisation (paper Alg. 1, SwitchOptimization).

For a sequence of kinematic switches (grasp, place, drop, grasp_knob, open_drawer, close_drawer) one configuration
per switch is found by a small NLP in CasADi/IPOPT:

    min_q  sum_i w_i (q_i - q_seed,i)^2 + w_posture |q_arm - q_home,arm|^2
    s.t.   joint limits, the switch's pose constraints, sd(sphere centre, obstacle) - radius >= margin

with the robot (and a held object) covered by spheres (sphere_model) and obstacles within reach of the seed. Pairs
far from the initial guess are left out (an active set); after IPOPT the keyframe is checked exactly with coal
(world + held object attached): the sphere model is conservative, coal is the judge, and a coal collision adds the
pairs near the solution and solves again.

Grasping fixes X_EO (the grasped body in the palm frame E); every later switch of that body keeps it (kinematic
consistency: X_WO = X_WE(q) X_EO). The NLP building blocks (obstacles, sphere sets, active pairs, the IPOPT
program) are shared with level 3 (path_optimisation).
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import casadi as ca
import coal
import numpy as np
import pinocchio as pin

from rlgp_reachability_srv.errors import QueryError
from rlgp_reachability_srv.ik import IkParams, WholeBodyIk
from rlgp_reachability_srv.robot_model import MimicRule, RobotModel
from rlgp_reachability_srv.world import Body, Drawer, World, WorldGeometry

from .casadi_kinematics import SymbolicKinematics
from .pddl_model import Switch
from .sphere_model import SphereModel, cover_geometry, sd_point_box, sd_point_cylinder

E_Z = np.array([0.0, 0.0, 1.0])
HELD_OBJECT_SPHERES = 8          # covering budget of a held object (it is small)
HELD_OBJECT_OVERSHOOT = 0.02     # m


@dataclass(frozen=True)
class KeyframeParams:
    grasp_approaches: tuple[str, ...] = ("top", "side")  # tried in turn; the cheaper feasible grasp is kept
    grasp_depth: float = 0.08          # m, palm -> object centre along the approach (centre between the fingers)
    palm_clearance: float = 0.01       # m, palm face to the object (tall objects are grasped nearer the top)
    fingertip_length: float = 0.094    # m, fingertips along palm +z
    finger_clearance: float = 0.01     # m per side between an object and the open fingers
    approach_tolerance: float = 0.08   # rad, palm z vs the approach direction (and finger axis vs an object face)
    side_cone: float = 1.05            # rad, a side approach points within this of the robot -> object direction
    upright_tolerance: float = 0.03    # rad, a placed object's tilt
    drop_tilt_tolerance: float = 0.17  # rad
    place_lift: float = 0.005          # m, object bottom above the surface when it is released
    support_margin: float = 0.01       # m, object footprint inside the support's inner region
    drop_height: tuple[float, float] = (0.02, 0.15)  # m, object bottom above the drawer floor
    collision_margin: float = 0.005    # m, sphere surface to obstacle
    contact_tolerance: float = 1e-3    # m, interpenetration coal accepts as touching (as the world's layout check)
    pre_distance: float = 0.1          # m, IK seeds also try the palm this far back along the approach
    reach_radius: float = 1.5          # m, obstacles farther than this from the seed's base are left out
    activation_distance: float = 0.15  # m, sphere-obstacle pairs nearer than this at a guess enter the NLP
    base_weight: float = 1.0           # per m^2 of base translation away from the seed
    yaw_weight: float = 0.3            # per rad^2
    arm_weight: float = 0.1            # per rad^2 (m^2): the arm adjusts before the base does
    posture_weight: float = 0.01       # towards the home posture: keeps the arm away from odd elbow flips
    max_cpu_time: float = 1.0          # s per IPOPT call
    max_rounds: int = 3                # active-set rounds after a coal collision
    constraint_tolerance: float = 1e-4
    hessian: str = "limited-memory"    # keyframe NLPs are small: building an exact Hessian costs more than it saves

    def __post_init__(self) -> None:
        for name in ("grasp_depth", "fingertip_length", "approach_tolerance", "side_cone", "upright_tolerance",
                     "drop_tilt_tolerance", "reach_radius", "activation_distance", "max_cpu_time",
                     "constraint_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise QueryError(f"KeyframeParams.{name} must be a finite number > 0, got {value!r}")
        for name in ("palm_clearance", "finger_clearance", "place_lift", "support_margin", "collision_margin",
                     "contact_tolerance", "pre_distance",
                     "base_weight", "yaw_weight", "arm_weight", "posture_weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise QueryError(f"KeyframeParams.{name} must be a finite number >= 0, got {value!r}")
        low, high = self.drop_height
        if not (0 <= low < high):
            raise QueryError(f"KeyframeParams.drop_height must be (low, high) with 0 <= low < high, got "
                             f"{self.drop_height}")
        if self.max_rounds < 1:
            raise QueryError(f"KeyframeParams.max_rounds must be >= 1, got {self.max_rounds}")
        if not self.grasp_approaches or not set(self.grasp_approaches) <= {"top", "side"}:
            raise QueryError(f"KeyframeParams.grasp_approaches must be a non-empty selection of 'top' and 'side', "
                             f"got {self.grasp_approaches!r}")
        if self.hessian not in ("exact", "limited-memory"):
            raise QueryError(f"KeyframeParams.hessian must be 'exact' or 'limited-memory', got {self.hessian!r}")


# ----------------------------------------------------------------------------------------------- obstacles

@dataclass(frozen=True, eq=False)
class Obstacle:
    """A world box or cylinder with its signed-distance function sd(p) (3x1 -> 1; a 3xn argument maps over columns)."""
    name: str
    body: str
    X_WG: np.ndarray
    sd: ca.Function

    @classmethod
    def from_geometry(cls, item: WorldGeometry) -> Obstacle:
        p = ca.SX.sym("p", 3)
        geometry = item.geometry
        if isinstance(geometry, coal.Box):
            expression = sd_point_box(p, item.X_WG, np.asarray(geometry.halfSide, float))
        else:
            expression = sd_point_cylinder(p, item.X_WG, float(geometry.radius), float(geometry.halfLength))
        return cls(item.name, item.body, np.asarray(item.X_WG, float), ca.Function("sd", [p], [expression]))


def _bounding_radius(item: WorldGeometry) -> float:
    geometry = item.geometry
    if isinstance(geometry, coal.Box):
        return float(np.linalg.norm(geometry.halfSide))
    if isinstance(geometry, coal.Cylinder):
        return math.hypot(float(geometry.radius), float(geometry.halfLength))
    raise QueryError(f"obstacle '{item.name}': only coal Box and Cylinder world geometries are supported, got "
                     f"{type(geometry).__name__}")


def obstacles_near(world: World, base_xy: np.ndarray, reach: float, exclude: Sequence[str] = ()) -> list[Obstacle]:
    """World geometries within `reach` (horizontally) of any of the base positions (rows of base_xy), minus the
    excluded bodies."""
    base_xy = np.atleast_2d(base_xy)
    result = []
    for item in world.collision_geometries(exclude=exclude):
        gap = np.min(np.linalg.norm(base_xy - item.X_WG[:2, 3], axis=1)) - _bounding_radius(item)
        if gap <= reach:
            result.append(Obstacle.from_geometry(item))
    return result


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
    """The world during one phase (objects where they are then) and what the hand holds."""
    world: World
    held: Held | None

    def checker(self, robot: RobotModel, contact_tolerance: float):
        """coal checker of this scene; touching contact up to `contact_tolerance` (m) is no collision: a grasped
        object still stands on its support."""
        exclude = self.held.bodies if self.held is not None else ()
        attached = self.held.parts if self.held is not None else ()
        return robot.collision_checker(self.world.collision_geometries(exclude=exclude), attached=attached,
                                       padding=-contact_tolerance)

    def gripper(self, robot: RobotModel) -> float:
        return self.held.gripper if self.held is not None else robot.config.gripper_open


# ----------------------------------------------------------------------------------------------- gripper geometry

def is_prismatic(robot: RobotModel, joint: str) -> bool:
    model = robot.model
    kind = model.joints[model.getJointId(joint)].shortname()
    return kind in ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")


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

class CollisionModel:
    """The robot's sphere model and CasADi kinematics, shared by all keyframe and path NLPs of one robot.

    Finger spheres depend on the gripper value, so kinematics are built (and cached) per gripper value.
    """

    def __init__(self, robot: RobotModel, spheres: SphereModel | None = None):
        self.robot = robot
        # 5 cm overshoot halves the sphere count of the default covering (most of it on the base and torso)
        self.spheres = spheres if spheres is not None else SphereModel.from_robot(robot, 32, 0.05)
        self.radii = self.spheres.radii
        hand = hand_links(robot)
        self.is_hand = np.array([s.link in hand for s in self.spheres.spheres])
        self._kinematics: dict[float, tuple[SymbolicKinematics, ca.Function]] = {}
        self.ee_pose = self._cached(robot.config.gripper_open)[0].pose_function(robot.config.end_effector_frame)

    def _cached(self, gripper: float) -> tuple[SymbolicKinematics, ca.Function]:
        key = round(float(gripper), 6)
        if key not in self._kinematics:
            kin = SymbolicKinematics(self.robot, gripper=key)
            self._kinematics[key] = (kin, self.spheres.centres_function(kin))
        return self._kinematics[key]

    def sphere_set(self, gripper: float, held: Held | None) -> SphereSet:
        """Robot spheres at this gripper value, plus a held object's spheres (a held drawer has none: it moves on
        the line the drawer constraint keeps the hand on)."""
        _, centres = self._cached(gripper)
        held_centres_E = np.zeros((0, 3))
        held_radii = np.zeros(0)
        if held is not None and held.kind == "object":
            blocks = []
            for name, geometry, X_EG in held.parts:
                covering = cover_geometry(geometry, HELD_OBJECT_SPHERES, HELD_OBJECT_OVERSHOOT, name)
                blocks.append((covering.centres @ X_EG[:3, :3].T + X_EG[:3, 3], covering.radii))
            held_centres_E = np.vstack([c for c, _ in blocks])
            held_radii = np.concatenate([r for _, r in blocks])
        return SphereSet(self, centres, held_centres_E, held_radii, held.name if held is not None else "")


@dataclass(frozen=True, eq=False)
class SphereSet:
    """Spheres of one NLP: robot spheres (kind 'hand' or 'body') then held-object spheres (kind 'held')."""
    model: CollisionModel
    robot_centres: ca.Function
    held_centres_E: np.ndarray
    held_radii: np.ndarray
    held_name: str

    @property
    def radii(self) -> np.ndarray:
        return np.concatenate([self.model.radii, self.held_radii])

    @property
    def kinds(self) -> np.ndarray:
        robot_kinds = np.where(self.model.is_hand, "hand", "body")
        return np.concatenate([robot_kinds, np.full(len(self.held_radii), "held")])

    def centres(self, q):
        """3 x n centres for q (numeric or symbolic)."""
        robot_part = self.robot_centres(q)
        if len(self.held_radii) == 0:
            return robot_part
        R_WE, p_WE = self.model.ee_pose(q)
        held_part = ca.mtimes(R_WE, ca.DM(self.held_centres_E.T)) + ca.repmat(p_WE, 1, len(self.held_radii))
        return ca.horzcat(robot_part, held_part)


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


def clearances(spheres: SphereSet, obstacles: Sequence[Obstacle], q: np.ndarray) -> np.ndarray:
    """(obstacles x spheres) matrix of sd(centre, obstacle) - radius at a numeric q."""
    centres = ca.DM(spheres.centres(ca.DM(q)))
    radii = spheres.radii
    if not obstacles:
        return np.zeros((0, len(radii)))
    return np.array([np.asarray(o.sd(centres)).ravel() for o in obstacles]) - radii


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


def collision_rows(spheres: SphereSet, obstacles: Sequence[Obstacle], centres: ca.SX,
                   pairs: set[tuple[int, int]]) -> ca.SX:
    """sd - radius for the given pairs, as one column (grouped by obstacle so each sd function maps once)."""
    radii = spheres.radii
    rows = []
    for j, obstacle in enumerate(obstacles):
        indices = sorted(i for (k, i) in pairs if k == j)
        if indices:
            rows.append(ca.vec(obstacle.sd(centres[:, indices])) - ca.DM(radii[indices]))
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
              hessian: str, tolerance: float, max_iter: int = 500) -> NlpSolution:
        g, lbg, ubg = self.stacked()
        options = {"print_time": False,
                   "ipopt": {"print_level": 0, "sb": "yes", "max_cpu_time": max_cpu_time, "max_iter": max_iter,
                             "hessian_approximation": hessian, "tol": 1e-6, "constr_viol_tol": tolerance / 10}}
        solver = ca.nlpsol("nlp", "ipopt", {"x": self.x, "f": objective, "g": g}, options)
        start = time.perf_counter()
        result = solver(x0=np.clip(x0, lbx, ubx), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        seconds = time.perf_counter() - start
        x = np.asarray(result["x"]).ravel()
        values = np.asarray(result["g"]).ravel()
        violation = float(max(np.max(lbg - values, initial=0.0), np.max(values - ubg, initial=0.0),
                              np.max(lbx - x, initial=0.0), np.max(x - ubx, initial=0.0)))
        status = str(solver.stats()["return_status"])
        success = status in ("Solve_Succeeded", "Solved_To_Acceptable_Level") and violation <= tolerance
        return NlpSolution(x, success, status, seconds, violation, float(result["f"]))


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
    cost: float
    held: Held | None          # carried in the phase after the switch (None after a release)
    world_after: World
    grasp: str | None          # "top", "side" or "knob" for grasps
    X_EO: np.ndarray | None    # grasps: the grasped body in the palm frame
    approach_W: np.ndarray
    retreat_W: np.ndarray
    seconds: float


@dataclass(frozen=True, eq=False)
class SwitchResult:
    success: bool
    keyframes: tuple[Keyframe, ...]   # the feasible prefix when a switch failed
    failed_index: int | None          # the switch that is infeasible: prune switches[:failed_index + 1]
    reason: str
    seconds: float


def phase_scenes(world: World, keyframes: Sequence[Keyframe], held: Held | None = None) -> list[PhaseScene]:
    """Scene of each phase: phase k ends at keyframe k (phase 0 starts in `world` holding `held`); one more scene
    follows the last switch."""
    return [PhaseScene(world, held)] + [PhaseScene(k.world_after, k.held) for k in keyframes]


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


class SwitchOptimiser:
    """Build once per robot (sphere model, symbolic kinematics), then `solve` switch sequences in any world."""

    def __init__(self, robot: RobotModel, params: KeyframeParams = KeyframeParams(),
                 collision_model: CollisionModel | None = None, ik_params: IkParams = IkParams()):
        self.robot, self.params = robot, params
        self.model = collision_model if collision_model is not None else CollisionModel(robot)
        self.ik_params = ik_params
        self._gap_open = finger_gap(robot, robot.config.gripper_open)
        self._arm = slice(3, robot.nq)
        weights = np.full(robot.nq, params.arm_weight)
        weights[:2], weights[2] = params.base_weight, params.yaw_weight
        self._weights = weights

    # ----- public -----------------------------------------------------------------------------------------
    def solve(self, world: World, switches: Sequence[Switch], q_start: np.ndarray, rng: np.random.Generator,
              seeds: Sequence[np.ndarray | None] | None = None, held: Held | None = None) -> SwitchResult:
        """One keyframe per switch, in order; stops at the first infeasible switch (failed_index names it).

        seeds[k] (optional) is a configuration near switch k's end-effector point (the reachability graph's node);
        without one, WholeBodyIk provides it. `held` is what the hand carries before the first switch.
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
            try:
                problems = self._problems(world, switch, held, label, seed if seed is not None else q_previous)
                outcome = self._solve_best(switch, problems, seed, q_previous, rng)
            except _Infeasible as failure:
                outcome = str(failure)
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
                  q_near: np.ndarray) -> list[_SwitchProblem]:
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
            return [self._grasp_problem(world, body, approach, label, q_near) for approach in approaches]
        if kind in ("place", "drop"):
            if switch.target is None:
                wanted = "a drawer" if kind == "drop" else "a tray or table"
                raise QueryError(f"{label}: a {kind} needs a target ({wanted})")
            if kind == "drop":
                self._drawer(world, switch.target, label)
            return [self._release_problem(world, held, switch.target, kind, label, q_near)]
        if kind == "grasp_knob":
            drawer = self._drawer(world, switch.object, label)
            return [self._knob_problem(world, drawer, label)]
        if kind in ("open_drawer", "close_drawer"):
            drawer = self._drawer(world, switch.object, label)
            opening = drawer.max_opening if kind == "open_drawer" else 0.0
            return [self._drawer_problem(world, held, drawer, opening, label)]
        raise QueryError(f"{label}: unknown switch kind '{kind}'; valid: grasp, place, drop, grasp_knob, "
                         f"open_drawer, close_drawer")

    # ----- grasp ------------------------------------------------------------------------------------------
    def _grasp_problem(self, world: World, body: Body, approach: str, label: str, q_near: np.ndarray) -> _SwitchProblem:
        """Palm z along the approach (top: down; side: horizontal, away from the robot), the object centre `depth`
        along it (between the fingers), the fingers closing across a face that fits the open gripper."""
        params, robot = self.params, self.robot
        tolerance = params.contact_tolerance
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
            direction, extent = -E_Z, half_height
        else:
            horizontal_axes = [R_WO[:, k] for k in range(3) if k != up_index]
            direction, extent = u, max(_half_extent(geometry, R_WO, axis) for axis in horizontal_axes)
        depth = max(params.grasp_depth, extent + params.palm_clearance)
        cos_tol, sin_tol = math.cos(params.approach_tolerance), math.sin(params.approach_tolerance)

        def pose_constraints(R_WE, p_WE):
            rows = [(p_WE + depth * R_WE[:, 2] - ca.DM(c_WO), 0.0, 0.0)]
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
            free = PhaseScene(world, None).checker(robot, tolerance).colliding_pairs(q, robot.config.gripper_open)
            return free + PhaseScene(world, held).checker(robot, tolerance).colliding_pairs(q, held.gripper)

        return _SwitchProblem(f"{label}, {approach} grasp", world, (), PairRules(all_spheres=frozenset({body.name})),
                              robot.config.gripper_open, None, pose_constraints, c_WO - depth * direction, direction,
                              check, finish)

    # ----- place / drop -----------------------------------------------------------------------------------
    def _release_problem(self, world: World, held: Held, target: str, kind: str, label: str,
                         q_near: np.ndarray) -> _SwitchProblem:
        """The held object (X_WO = X_WE(q) X_EO) upright on the target surface (place) or over the drawer floor
        (drop), its footprint inside the region; the target itself is not an obstacle of the held object."""
        params, robot = self.params, self.robot
        tolerance = params.contact_tolerance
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
            holding = PhaseScene(world, held).checker(robot, tolerance).colliding_pairs(q, held.gripper)
            released = PhaseScene(finish(q)[1], None).checker(robot, tolerance).colliding_pairs(
                q, robot.config.gripper_open)
            return holding + released

        centre_target = X_WS[:3, 3] + E_Z * (0.5 * sum(bottom_range) - surface + held.half_height)
        # the object stays above the surface, so nothing below it (the table under a tray) can touch it
        below = frozenset(g.name for g in world.collision_geometries(exclude=held.bodies)
                          if g.X_WG[2, 3] + _half_extent(g.geometry, g.X_WG[:3, :3], E_Z) <= surface + 1e-6)
        return _SwitchProblem(label, world, held.bodies, PairRules(held=below | {target}), held.gripper, held,
                              pose_constraints, centre_target - _palm_to_object(held, centre_target, q_near), -E_Z,
                              check, finish)

    # ----- drawers ----------------------------------------------------------------------------------------
    def _knob_problem(self, world: World, drawer: Drawer, label: str) -> _SwitchProblem:
        """Palm z against the drawer axis, the knob centre between the fingers, fingertips short of the front."""
        params, robot = self.params, self.robot
        tolerance = params.contact_tolerance
        knob = drawer.primitives[-1]
        radius, length = knob.size
        knob_W = world.knob_position(drawer.name)
        axis = np.asarray(drawer.axis_W, float)
        depth = max(params.grasp_depth, length / 2 + params.palm_clearance,
                    params.fingertip_length + params.palm_clearance - length / 2)
        cos_tol = math.cos(params.approach_tolerance)
        if 2 * radius + 2 * params.finger_clearance > self._gap_open:
            raise _Infeasible(f"the knob of '{drawer.name}' is wider than the open gripper")

        def pose_constraints(R_WE, p_WE):
            return [(p_WE + depth * R_WE[:, 2] - ca.DM(knob_W), 0.0, 0.0),
                    (ca.dot(R_WE[:, 2], ca.DM(-axis)), cos_tol, 1.0)]

        def finish(q):
            X_WE = robot.frame_pose(q)
            held = self._held_drawer(world, drawer.name, X_WE, gripper_for_gap(robot, 2 * radius))
            return held, world, "knob", held.X_EO, X_WE[:3, 2].copy(), axis.copy()

        def check(q):
            free = PhaseScene(world, None).checker(robot, tolerance).colliding_pairs(q, robot.config.gripper_open)
            held = finish(q)[0]
            return free + PhaseScene(world, held).checker(robot, tolerance).colliding_pairs(q, held.gripper)

        return _SwitchProblem(label, world, (), PairRules(hand=frozenset({drawer.name})), robot.config.gripper_open,
                              None, pose_constraints, knob_W + depth * axis, -axis, check, finish)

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
        robot, tolerance = self.robot, self.params.contact_tolerance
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
            holding = PhaseScene(world_after, moved).checker(robot, tolerance).colliding_pairs(q, held.gripper)
            released = PhaseScene(world_after, None).checker(robot, tolerance).colliding_pairs(
                q, robot.config.gripper_open)
            return holding + released

        return _SwitchProblem(label, world_after, (), PairRules(hand=frozenset({drawer.name})), held.gripper, None,
                              pose_constraints, X_WE_target[:3, 3], -np.asarray(drawer.axis_W, float), check, finish,
                              from_previous=lambda q: displaced_configuration(
                                  robot, q, X_WE_target[:3, 3] - robot.frame_pose(q)[:3, 3]))

    # ----- solving ----------------------------------------------------------------------------------------
    def _solve_best(self, switch: Switch, problems: list[_SwitchProblem], seed: np.ndarray | None,
                    q_previous: np.ndarray, rng: np.random.Generator) -> Keyframe | str:
        """The cheapest feasible keyframe over the problem variants (e.g. top and side grasp), or why none is."""
        best: Keyframe | None = None
        reasons = []
        start = time.perf_counter()
        for problem in problems:
            try:
                outcome = self._solve_problem(problem, seed, q_previous, rng)
            except _Infeasible as failure:
                outcome = str(failure)
            if isinstance(outcome, str):
                reasons.append(f"{problem.label}: {outcome}")
                continue
            q, cost = outcome
            if best is None or cost < best.cost:
                held, world_after, grasp, X_EO, approach_W, retreat_W = problem.finish(q)
                best = Keyframe(switch, q, cost, held, world_after, grasp, X_EO, approach_W, retreat_W, 0.0)
        if best is None:
            return "; ".join(reasons)
        return dataclasses.replace(best, seconds=time.perf_counter() - start)

    def _guesses(self, problem: _SwitchProblem, seed: np.ndarray | None, q_previous: np.ndarray,
                 rng: np.random.Generator) -> tuple[np.ndarray | None, list[np.ndarray], str]:
        """(reference for the objective, initial guesses, why IK failed)."""
        robot = self.robot
        checker = robot.collision_checker(problem.world.collision_geometries(exclude=problem.exclude))

        def static_obstacle(x: np.ndarray) -> str | None:
            return problem.world.point_in_obstacle(x, exclude=problem.exclude)

        ik = WholeBodyIk(robot, checker, static_obstacle, self.ik_params)
        hint = seed if seed is not None else q_previous
        # IPOPT's answer depends on its start: IK at the palm target and backed off along the approach (where the
        # palm is free of what it grasps) give two different starts
        solutions, reasons = [], []
        for target in (problem.palm_target, problem.palm_target - self.params.pre_distance * problem.approach_W):
            result = ik.solve(target, rng, q_hint=hint)
            if result.ok:
                solutions.append(result.q)
            reasons.append(result.reason)
        moved = problem.from_previous(q_previous) if problem.from_previous is not None else None
        guesses = [g for g in (seed, moved) if g is not None] + solutions
        reference = guesses[0] if guesses else None
        return reference, guesses, "; ".join(r for r in reasons if r)

    def _solve_problem(self, problem: _SwitchProblem, seed: np.ndarray | None, q_previous: np.ndarray,
                       rng: np.random.Generator):
        params, robot = self.params, self.robot
        reference, guesses, ik_reason = self._guesses(problem, seed, q_previous, rng)
        if reference is None:
            return f"no seed given and the whole-body IK found none ({ik_reason})"
        spheres = self.model.sphere_set(problem.gripper, problem.held)
        obstacles = obstacles_near(problem.world, np.array([g[:2] for g in guesses]), params.reach_radius,
                                   problem.exclude)
        q = ca.SX.sym("q", robot.nq)
        R_WE, p_WE = self.model.ee_pose(q)
        pose_rows = problem.pose_constraints(R_WE, p_WE)
        centres = spheres.centres(q)
        weights = ca.DM(self._weights)
        home_arm = ca.DM(robot.home[self._arm])
        objective = ca.sum1(weights * (q - ca.DM(reference)) ** 2) \
            + params.posture_weight * ca.sumsqr(q[self._arm] - home_arm)
        lbx, ubx = robot.lower.copy(), robot.upper.copy()
        failures = []
        for guess in guesses:
            guess = _unwrapped_near(robot, guess, reference)
            pairs = active_pairs(spheres, obstacles, [guess], params.activation_distance, problem.rules)
            x0 = guess
            for _ in range(params.max_rounds):
                program = NlpProgram(q)
                for expression, lower, upper in pose_rows:
                    program.constrain(expression, lower, upper)
                program.constrain(collision_rows(spheres, obstacles, centres, pairs), params.collision_margin, np.inf)
                solution = program.solve(objective, x0, lbx, ubx, max_cpu_time=params.max_cpu_time,
                                         hessian=params.hessian, tolerance=params.constraint_tolerance)
                if not solution.success:
                    failures.append(f"IPOPT {solution.status} (constraint violation {solution.violation:.2g})")
                    break
                q_found = solution.x.copy()
                q_found[robot.continuous] = (q_found[robot.continuous] + np.pi) % (2 * np.pi) - np.pi
                colliding = problem.check(q_found)
                if not colliding:
                    return q_found, solution.cost
                more = active_pairs(spheres, obstacles, [q_found], params.activation_distance, problem.rules)
                if more <= pairs:
                    failures.append(f"coal finds collisions {colliding[:3]} that the sphere model does not see")
                    break
                pairs |= more
                x0 = q_found
            else:
                failures.append(f"still colliding after {params.max_rounds} active-set rounds")
        return "; ".join(failures)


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


def _palm_to_object(held: Held, centre_W: np.ndarray, q_near: np.ndarray) -> np.ndarray:
    """Object centre minus palm position for an upright carry, to seed the IK of a release: a top grasp holds the
    object below the palm, a side grasp beside it, on the far side from the robot."""
    depth = float(np.linalg.norm(held.X_EO[:3, 3]))
    if held.grasp == "top":
        return -E_Z * depth
    towards = centre_W[:2] - q_near[:2]
    return np.append(towards / max(float(np.linalg.norm(towards)), 1e-9), 0.0) * depth


def displaced_configuration(robot: RobotModel, q: np.ndarray, delta_W: np.ndarray, iterations: int = 30,
                            base_weight: float = 10.0) -> np.ndarray:
    """A configuration whose end effector is translated by delta_W with the same orientation (damped least squares
    on pinocchio's Jacobian; the base moves only when the arm cannot): a pre-pose, or where a drawer pull ends."""
    target = robot.frame_pose(q)
    target[:3, 3] += delta_W
    inverse_weights = np.ones(robot.nq)
    inverse_weights[:3] = 1.0 / base_weight
    q = np.asarray(q, float).copy()
    for _ in range(iterations):
        current = robot.frame_pose(q)
        error = np.concatenate([target[:3, 3] - current[:3, 3], pin.log3(target[:3, :3] @ current[:3, :3].T)])
        if np.linalg.norm(error) < 1e-5:
            break
        jacobian = robot.frame_jacobian(q)
        weighted = inverse_weights[:, None] * jacobian.T
        step = weighted @ np.linalg.solve(jacobian @ weighted + 1e-4 * np.eye(6), error)
        q = robot.clip(q + step)
    return q


def _unwrapped_near(robot: RobotModel, q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """q with its continuous joints moved by whole turns to lie within pi of the reference."""
    q = np.asarray(q, float).copy()
    q[robot.continuous] = reference[robot.continuous] + robot.difference(reference, q)[robot.continuous]
    return q
