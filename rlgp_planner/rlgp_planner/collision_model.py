"""The robot and the world as the NLPs of levels 2 and 3 see them, and coal's check of the same margins.

Obstacles (a world box or cylinder, and its outline seen from above, as the numbers pair_row reads), what the hand holds
(Held) and the scene of a phase (PhaseScene); the robot's collision model (CollisionModel): upright discs for the parts
only the base moves in the plane (PlanarDisc, planar_discs) and spheres for the arm, the hand and a held object
(SphereSet); the sphere-obstacle pairs an NLP keeps apart (PairRules, active_pairs), their margins (pair_margins) and
constraint rows (pair_row, pair_tables); and FurnitureClearance, the exact (coal) side of those margins.

sphere_model holds the primitives this is built from (spheres covering one collision geometry, signed distances to a
box or cylinder); this module puts them together into one robot in one world. Shared by switch_optimiser (level 2),
path_optimisation (level 3) and floor_map.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import coal
import numpy as np
import pinocchio as pin

from rlgp_core.errors import ConfigError, QueryError
from rlgp_core.robot_model import CollisionChecker, RobotModel
from rlgp_core.world import World, WorldGeometry

from .casadi_kinematics import SymbolicKinematics
from .clearance import Margins, bounding_radius, lever_arms, sweep_checks
from .sphere_model import (
    CASADI_OPS,
    NUMPY_OPS,
    PRIMITIVE_PARAMETERS,
    ElementwiseOps,
    Sphere,
    SphereModel,
    cover_geometry,
    mesh_arrays,
    primitive_parameters,
    sd_points_primitives,
)

E_Z = np.array([0.0, 0.0, 1.0])
HELD_OBJECT_SPHERES = 8  # covering budget of a held object (it is small)
HELD_OBJECT_OVERSHOOT = 0.02  # m
PAIR_PARAMETERS = PRIMITIVE_PARAMETERS + 6  # + planar flag, z_low, z_high, half height, radius, margin
_FAR = 1e6  # the height range of a spatial pair: its vertical gap never decides


# ----------------------------------------------------------------------------------------------- obstacles


def half_extent(geometry, R_WG: np.ndarray, direction: np.ndarray) -> float:
    """Half extent of a box or cylinder along a world direction (a mesh: the farthest vertex from its origin along
    it, either way)."""
    local = R_WG.T @ direction
    if isinstance(geometry, coal.BVHModelBase):
        return float(np.max(np.abs(mesh_arrays(geometry)[0] @ local)))
    if isinstance(geometry, coal.Box):
        return float(np.abs(local) @ np.asarray(geometry.halfSide))
    axial = abs(local[2])
    return float(axial * geometry.halfLength + geometry.radius * math.sqrt(max(0.0, 1.0 - axial**2)))


def footprint(geometry, X_WG: np.ndarray) -> tuple[np.ndarray, np.ndarray, float | None]:
    """The outline of a box, cylinder or mesh seen from above: (X_WF, half_xy, radius); a disc when radius is not
    None, else the rectangle of half extents half_xy in frame F (z up). Exact for an upright box or cylinder, the
    bounding rectangle of the projection otherwise (a mesh: of its vertices, F at the middle of their box)."""
    R_WG, centre = X_WG[:3, :3], X_WG[:3, 3]
    X_WF = np.eye(4)
    X_WF[:3, 3] = centre
    if isinstance(geometry, coal.Cylinder) and abs(R_WG[2, 2]) > 1 - 1e-9:
        return X_WF, np.zeros(2), float(geometry.radius)
    if isinstance(geometry, coal.BVHModelBase):  # the vertices' bounding rectangle, centred on it
        vertices_W = mesh_arrays(geometry)[0] @ R_WG.T + centre
        low, high = vertices_W.min(axis=0), vertices_W.max(axis=0)
        X_WF[:3, 3] = (low + high) / 2
        return X_WF, (high - low)[:2] / 2, None
    if isinstance(geometry, coal.Box):
        upright = [k for k in range(3) if abs(R_WG[2, k]) > 1 - 1e-9]
        if upright:
            a, b = (k for k in range(3) if k != upright[0])
            u = R_WG[:, a] / np.linalg.norm(R_WG[:, a])
            X_WF[:3, :3] = np.column_stack([u, np.cross(E_Z, u), E_Z])
            half = np.asarray(geometry.halfSide, float)
            return X_WF, np.array([half[a], half[b]]), None
    return X_WF, np.array([half_extent(geometry, R_WG, axis) for axis in np.eye(3)[:2]]), None


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A world box or cylinder as pair_row sees it: `spatial` the primitive (sphere_model.primitive_parameters),
    `planar` its outline seen from above as an upright prism, evaluated at the prism's own height (planar[11]),
    which is what a planar disc of the robot keeps off when the heights overlap; the obstacle spans world heights
    z_low .. z_high."""

    name: str
    body: str
    X_WG: np.ndarray
    z_low: float
    z_high: float
    spatial: np.ndarray
    planar: np.ndarray

    @classmethod
    def from_geometry(cls, item: WorldGeometry) -> Obstacle:
        geometry, X_WG = item.geometry, np.asarray(item.X_WG, float)
        if isinstance(geometry, coal.Box):
            spatial = primitive_parameters(X_WG, np.asarray(geometry.halfSide, float))
        else:
            spatial = primitive_parameters(X_WG, cylinder=(float(geometry.radius), float(geometry.halfLength)))
        X_WF, half_xy, radius = footprint(geometry, X_WG)
        if radius is not None:
            planar = primitive_parameters(X_WF, cylinder=(radius, 1.0))
        else:
            planar = primitive_parameters(X_WF, np.append(half_xy, 1.0))
        vertical = half_extent(geometry, X_WG[:3, :3], E_Z)
        return cls(
            item.name,
            item.body,
            X_WG,
            float(X_WG[2, 3] - vertical),
            float(X_WG[2, 3] + vertical),
            spatial,
            planar,
        )


def _bounding_radius(item: WorldGeometry) -> float:
    geometry = item.geometry
    if isinstance(geometry, (coal.Box, coal.Cylinder)):
        return bounding_radius(geometry)
    raise QueryError(
        f"obstacle '{item.name}': only coal Box and Cylinder world geometries are supported, got "
        f"{type(geometry).__name__}"
    )


# ----------------------------------------------------------------------------------------------- what the hand holds


@dataclass(frozen=True, eq=False)
class Held:
    """What rides on the end effector between two switches.

    `X_EO`: pose of the held body's frame (object centre, or drawer frame D) in the end-effector frame E.
    `parts`: (name, coal geometry, X_EG) for the CollisionChecker's `attached=`; `bodies`: world bodies that move
    with the hand (left out of the world while held); `gripper`: gripper joint value with the fingers on it.
    """

    name: str
    kind: str  # "object" or "drawer"
    grasp: str  # "top", "side" or "knob"
    X_EO: np.ndarray
    gripper: float
    parts: tuple[tuple[str, object, np.ndarray], ...]
    bodies: tuple[str, ...]
    up_axis_O: np.ndarray = field(default_factory=lambda: E_Z.copy())  # object axis that points up when upright
    half_height: float = 0.0  # object half extent along up_axis_O
    footprint_O: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # xy outline corners (cylinder: none)
    footprint_radius: float = 0.0  # cylinder radius (0 for boxes: their corners are used)


@dataclass(frozen=True, eq=False)
class PhaseScene:
    """The world during one phase (objects where they are then), what the hand holds, and the geometries (or
    bodies) the hand may touch in it: in a path phase the knob it takes or lets go of (grasp_geometry.knob_geometry);
    at a knob switch itself, the drawer. switch_optimiser.phase_scenes makes them from a plan's keyframes."""

    world: World
    held: Held | None
    contact: frozenset[str] = frozenset()

    def gripper(self, robot: RobotModel) -> float:
        return self.held.gripper if self.held is not None else robot.config.gripper_open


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
    data, kinematics = pin.GeometryData(geometry_model), robot.new_data()
    low = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    high = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    samples = [low + f * (high - low) for f in (0.0, 0.3, 0.7, 1.0)] + [robot.home.copy()]
    for q in samples:
        q[:3] = 0.0  # the base at the origin
    placements = []
    for q in samples:
        pin.updateGeometryPlacements(robot.model, kinematics, geometry_model, data, robot.full_configuration(q))
        placements.append([data.oMg[k].homogeneous.copy() for k in range(len(geometry_model.geometryObjects))])
    discs, names = [], set()
    for k, item in enumerate(geometry_model.geometryObjects):
        X_BG = placements[-1][k]
        if not all(
            np.allclose(X[k][:3, :3], X_BG[:3, :3], atol=1e-9) and np.allclose(X[k][:2, 3], X_BG[:2, 3], atol=1e-9)
            for X in placements
        ):
            continue
        X_BF, half_xy, radius = footprint(item.geometry, X_BG)
        if radius is not None:
            centres_F, disc_radius = np.zeros((1, 2)), radius
        else:
            centres_F, disc_radius = _cover_rectangle(half_xy, max_overshoot)
        link = robot.model.frames[item.parentFrame].name
        X_LB = np.linalg.inv(robot.frame_pose(samples[-1], link))
        half_height = half_extent(item.geometry, X_BG[:3, :3], E_Z)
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

    def __init__(self, robot: RobotModel):
        self.robot = robot
        hand_overshoot, arm_overshoot, planar_overshoot = robot.config.sphere_overshoot
        self.planar, planar_geometries = planar_discs(robot, planar_overshoot)
        self.planar_geometries = planar_geometries
        hand = hand_links(robot)
        links = {
            robot.model.frames[o.parentFrame].name
            for o in robot.geometry_model.geometryObjects
            if o.name not in planar_geometries
        }
        partial = sorted(
            link
            for link in links
            if any(
                o.name in planar_geometries
                for o in robot.geometry_model.geometryObjects
                if robot.model.frames[o.parentFrame].name == link
            )
        )
        if partial:
            raise ConfigError(
                f"collision model of robot {robot.config.name}: links {partial} have geometries that "
                f"move with the arm and others that do not; split them into separate links"
            )
        spheres: list[Sphere] = []
        overshoots: dict[str, float] = {}
        for selection, overshoot in ((sorted(links & hand), hand_overshoot), (sorted(links - hand), arm_overshoot)):
            if selection:
                part = SphereModel.from_robot(robot, 32, overshoot, links=selection)
                spheres.extend(part.spheres)
                overshoots.update(part.overshoot)
        self.spheres = SphereModel(tuple(spheres), overshoots)
        self.radii = np.concatenate([self.spheres.radii, [d.radius for d in self.planar]])
        self.is_hand = np.concatenate(
            [[s.link in hand for s in self.spheres.spheres], np.zeros(len(self.planar))]
        ).astype(bool)
        self.is_planar = np.arange(len(self.radii)) >= len(self.spheres.spheres)
        self.half_heights = np.concatenate([np.zeros(len(self.spheres.spheres)), [d.half_height for d in self.planar]])
        self._kinematics: dict[float, tuple[SymbolicKinematics, ca.Function]] = {}
        self._sets: dict[tuple[float, Held | None, bool], SphereSet] = {}
        self._obstacles: dict[tuple, Obstacle] = {}
        hand_frame = robot.model.frames[robot.ee_frame_id].name
        self.ee_pose = self._cached(robot.config.gripper_open)[0].pose_function(hand_frame)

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
        self._sets[key] = SphereSet(
            ca.Function("centres", [q], [ca.horzcat(*blocks)]),
            np.concatenate(radii),
            np.concatenate(kinds),
            np.concatenate(planar),
            np.concatenate(half_heights),
        )
        return self._sets[key]

    def obstacles_near(
        self, world: World, base_xy: np.ndarray, reach: float, exclude: Sequence[str] = ()
    ) -> list[Obstacle]:
        """World geometries within `reach` (horizontally) of any of the base positions (rows of base_xy), minus the
        excluded bodies."""
        base_xy = np.atleast_2d(base_xy)
        result = []
        for item in world.collision_geometries(exclude=exclude):
            gap = np.min(np.linalg.norm(base_xy - item.X_WG[:2, 3], axis=1)) - _bounding_radius(item)
            if gap <= reach:
                # the same name and pose may be another shape in another world
                key = (
                    item.name,
                    np.round(np.asarray(item.X_WG, float), 9).tobytes(),
                    item.primitive.shape,
                    tuple(np.round(item.primitive.size, 9)),
                )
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
            return None  # self-collision or a held part
        name = other[len("world/") :]
        body = name.split("/")[0]
        hand = self._link[robot_geometry] in self._hand
        if body in world.bodies and world.bodies[body].movable:
            return None if hand else 0.0
        if hand and (name in contact or body in contact):
            return None
        return self.margins.base if robot_geometry in self._planar else self.margins.arm

    def checker(self, scene: PhaseScene) -> CollisionChecker:
        held = scene.held
        checker = self.robot.collision_checker(
            scene.world.collision_geometries(exclude=held.bodies if held is not None else ()),
            attached=held.parts if held is not None else (),
            padding=-self.margins.contact_tolerance,
        )
        checker.pad_pairs(lambda first, second: self.padding(scene.world, scene.contact, first, second))
        return checker

    def checks(self, scene: PhaseScene, q_a: np.ndarray, q_b: np.ndarray) -> int:
        """Sub-steps of the joint-space segment q_a -> q_b in this scene (its held part moves with the hand)."""
        if scene.held not in self._lever:
            self._lever[scene.held] = lever_arms(self.robot, scene.held.parts if scene.held is not None else ())
        return sweep_checks(self._lever[scene.held], self.robot.difference(q_a, q_b), self.margins.sweep_step)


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

    all_spheres: frozenset[str] = frozenset()  # obstacles no sphere is kept off
    hand: frozenset[str] = frozenset()  # obstacles the hand spheres may touch
    held: frozenset[str] = frozenset()  # obstacles the held object may touch

    def allowed(self, kind: str, obstacle: Obstacle) -> bool:
        def listed(names: frozenset[str]) -> bool:
            return obstacle.body in names or obstacle.name in names

        return not (
            listed(self.all_spheres) or (kind == "hand" and listed(self.hand)) or (kind == "held" and listed(self.held))
        )


@functools.cache
def pair_row() -> ca.Function:
    """(sphere centre 3, pair_tables column) -> sd(centre, obstacle) - radius - margin, a planar disc's being its
    separation from the obstacle's upright prism, max(distance in the plane - radius, vertical gap) - margin, which
    is >= 0 exactly when the upright cylinder and the prism are apart. One function for every pair of every
    robot and world; a 3 x n and a PAIR_PARAMETERS x n argument evaluate n pairs in one call."""
    point, table = ca.SX.sym("point", 3), ca.SX.sym("pair", PAIR_PARAMETERS)
    return ca.Function("pair_row", [point, table], [pair_values(point, table, CASADI_OPS)])


def pair_values(points, tables, ops: ElementwiseOps):
    """pair_row's formula for columns of points and pair_tables (CasADi), or arrays 3 x ... and
    PAIR_PARAMETERS x ... that broadcast (numpy)."""
    primitive = tables[:PRIMITIVE_PARAMETERS, :]
    planar, z_low, z_high, half_height, radius, margin = (tables[PRIMITIVE_PARAMETERS + k, :] for k in range(6))
    x, y, z = (points[a, :] for a in range(3))
    # a planar disc is measured against its outline at the outline's own height
    level = ops.stack([x, y, z + planar * (primitive[11, :] - z)])
    gap = ops.fmax(z_low - (z + half_height), z - half_height - z_high)
    return ops.fmax(sd_points_primitives(level, primitive, ops) - radius, gap) - margin


@functools.cache
def pair_curvature_functions(nq: int) -> tuple[ca.Function, ca.Function, ca.Function]:
    """For an NLP that assembles its own derivatives, with g and H the row's gradient and Hessian in the centre
    and J (3 x nq) the centre's Jacobian: (centre, table, J) -> (row, g^T J); (centre, table, weight) ->
    (weight x g, weight x H), summed per sphere before (J, sum of weight x H) -> J^T (sum) J, so the nq x nq product
    is taken once per sphere instead of once per pair."""
    point, table = ca.SX.sym("point", 3), ca.SX.sym("pair", PAIR_PARAMETERS)
    jacobian, weight, curvature_sum = ca.SX.sym("jacobian", 3, nq), ca.SX.sym("weight"), ca.SX.sym("curvature", 3, 3)
    row = pair_row()(point, table)
    curvature, gradient = ca.hessian(row, point)
    return (
        ca.Function("pair_jacobian", [point, table, jacobian], [row, ca.mtimes(gradient.T, jacobian)]),
        ca.Function("pair_curvature", [point, table, weight], [weight * gradient, ca.vec(weight * curvature)]),
        ca.Function(
            "sphere_curvature", [jacobian, curvature_sum], [ca.mtimes(ca.mtimes(jacobian.T, curvature_sum), jacobian)]
        ),
    )


def pair_tables(
    spheres: SphereSet, obstacles: Sequence[Obstacle], obstacle_of: np.ndarray, sphere_of: np.ndarray, margins
) -> np.ndarray:
    """PAIR_PARAMETERS x n: the numbers of pairs (obstacles[obstacle_of[k]], sphere sphere_of[k]) for pair_row: the
    obstacle's primitive (its outline for a planar disc), whether the sphere is a planar disc, the heights the
    disc's vertical gap is taken against, its half height, the sphere's radius and the pair's margin."""
    obstacle_of, sphere_of = np.asarray(obstacle_of, int), np.asarray(sphere_of, int)
    planar = spheres.is_planar[sphere_of]
    spatial_table = np.array([o.spatial for o in obstacles]).reshape(-1, PRIMITIVE_PARAMETERS)[obstacle_of]
    planar_table = np.array([o.planar for o in obstacles]).reshape(-1, PRIMITIVE_PARAMETERS)[obstacle_of]
    low = np.array([o.z_low for o in obstacles])[obstacle_of]
    high = np.array([o.z_high for o in obstacles])[obstacle_of]
    return np.column_stack(
        [
            np.where(planar[:, None], planar_table, spatial_table),
            planar.astype(float),
            np.where(planar, low, -_FAR),
            np.where(planar, high, _FAR),
            spheres.half_heights[sphere_of],
            spheres.radii[sphere_of],
            np.broadcast_to(np.asarray(margins, float), planar.shape),
        ]
    ).T


def clearances(spheres: SphereSet, obstacles: Sequence[Obstacle], q: np.ndarray) -> np.ndarray:
    """(obstacles x spheres) matrix of sd(centre, obstacle) - radius at a numeric q (planar discs: their
    separation from the obstacle's upright prism)."""
    return clearances_along(spheres, obstacles, np.atleast_2d(q))[0]


def clearances_along(spheres: SphereSet, obstacles: Sequence[Obstacle], qs: np.ndarray) -> np.ndarray:
    """clearances at each row of qs (k x nq): k x obstacles x spheres. One call of the centres function mapped over
    the k configurations, then pair_row's formula in numpy over every configuration, obstacle and sphere at once
    (CasADi calls per configuration and obstacle cost more in overhead than in arithmetic)."""
    qs = np.asarray(qs, float)
    count, n_obstacles, n_spheres = len(qs), len(obstacles), len(spheres.radii)
    if not obstacles or count == 0:
        return np.zeros((count, n_obstacles, n_spheres))
    centres = np.asarray(spheres.centres.map(count)(qs.T) if count > 1 else spheres.centres(qs[0]))
    obstacle_of, sphere_of = (
        v.ravel() for v in np.meshgrid(np.arange(n_obstacles), np.arange(n_spheres), indexing="ij")
    )
    tables = pair_tables(spheres, obstacles, obstacle_of, sphere_of, 0.0)[:, None, :]  # broadcast over the k
    points = centres.reshape(3, count, n_spheres)[:, :, sphere_of]  # 3 x k x (obstacle, sphere)
    return pair_values(points, tables, NUMPY_OPS).reshape(count, n_obstacles, n_spheres)


def active_pairs(
    spheres: SphereSet,
    obstacles: Sequence[Obstacle],
    guesses: Sequence[np.ndarray],
    activation: float,
    rules: PairRules,
) -> set[tuple[int, int]]:
    """(obstacle, sphere) pairs that come nearer than `activation` at any guess and are not left out by the rules."""
    kinds = spheres.kinds
    allowed = np.ones((len(obstacles), len(kinds)), dtype=bool)
    for j, obstacle in enumerate(obstacles):
        for kind in ("hand", "body", "held"):
            if not rules.allowed(kind, obstacle):
                allowed[j, kinds == kind] = False
    near = np.any(clearances_along(spheres, obstacles, np.asarray(guesses, float)) < activation, axis=0)
    return {(int(j), int(i)) for j, i in zip(*np.nonzero(near & allowed))}


def pair_margins(
    spheres: SphereSet, obstacles: Sequence[Obstacle], world: World, margins: Margins, slack: float = 0.0
) -> np.ndarray:
    """obstacles x spheres: the clearance each pair keeps (furniture: Margins.of the sphere plus `slack`; a movable
    object: Margins.objects from the robot, Margins.carried plus `slack` from what the hand holds)."""
    result = np.tile(margins.of(spheres.is_planar) + slack, (len(obstacles), 1))
    held = spheres.kinds == "held"
    for j, obstacle in enumerate(obstacles):
        if obstacle.body in world.bodies and world.bodies[obstacle.body].movable:
            result[j] = np.where(held, margins.carried + slack, margins.objects)
    return result
