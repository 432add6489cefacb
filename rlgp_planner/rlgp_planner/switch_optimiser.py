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
consistency: X_WO = X_WE(q) X_EO). The NLP building blocks are shared with level 3 (path_optimisation): the
collision model (obstacles, sphere sets, active pairs) in collision_model, the IPOPT program in nlp; the geometry of
grasps and releases (finger gaps, support regions, ideal palm poses) is in grasp_geometry.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import casadi as ca
import coal
import numpy as np

from rlgp_core.errors import QueryError
from rlgp_core.robot_model import RobotModel
from rlgp_core.world import Body, Drawer, World
from rlgp_reachability_srv.ik import IkParams, WholeBodyIk

from .assembled_nlp import AssembledNlp, RowFunctions
from .clearance import Margins
from .collision_model import (
    E_Z,
    CollisionModel,
    FurnitureClearance,
    Held,
    Obstacle,
    PairRules,
    PhaseScene,
    SphereSet,
    active_pairs,
    clearances_along,
    half_extent,
    pair_margins,
)
from .grasp_geometry import (
    alignment,
    displaced_configuration,
    finger_gap,
    gripper_for_gap,
    knob_geometry,
    palm_face,
    palm_poses_nearest_first,
    palm_to_object,
    pose_configuration,
    release_poses,
    settled_pose,
    support_region,
    unwrapped_near,
)
from .nlp import StopCondition
from .pddl_model import Switch

# switches whose keyframe level 3 enters along an approach line (a held drawer moves on its axis instead)
APPROACHED_SWITCHES = ("grasp", "place", "drop", "grasp_knob")


@dataclass(frozen=True)
class KeyframeParams:
    grasp_approaches: tuple[str, ...] = ("top", "side")  # tried in turn; the first feasible grasp is kept
    grasp_depth: float | None = None  # m, palm -> object centre along the approach (centre between the fingers);
    # None: the robot config's grasp.depth (HSR 0.08)
    palm_clearance: float = 0.01  # m, palm face to the object (tall objects are grasped nearer the top)
    fingertip_length: float | None = None  # m, fingertips along palm +z; None: the config's (HSR 0.094)
    finger_clearance: float = 0.01  # m per side between an object and the open fingers
    approach_tolerance: float = 0.25  # rad, palm z vs the approach direction (and finger axis vs an object face)
    knob_alignment: float = 0.05  # rad, palm z vs the drawer axis (a tilted hand's fingertips reach the front)
    knob_standoff: float = 0.028  # m, fingertips short of the drawer front: at 0.025 the finger spheres sat 1.8 mm
    # inside the arm margin of the front with the palm square to it, so IPOPT failed from most starts (10 of 12)
    side_grasp_from_top: float = 0.025  # m from an object's top down to the palm axis of a side grasp (the wrist
    # stays clear of the support)
    side_cone: float = 1.05  # rad, a side approach points within this of the robot -> object direction
    upright_tolerance: float = 0.03  # rad, a placed object's tilt
    drop_tilt_tolerance: float = 0.17  # rad
    place_lift: float = 0.005  # m, object bottom above the surface when it is released
    support_margin: float = 0.01  # m, object footprint inside the support's inner region
    drop_height: tuple[float, float] = (0.02, 0.15)  # m, object bottom above the drawer floor
    margins: Margins = field(default_factory=Margins)  # robot to furniture, kept by the NLP and checked by coal
    margin_slack: float = 2e-4  # m the NLP keeps beyond each margin, 20x IPOPT's constraint tolerance: a keyframe
    # IPOPT leaves on its margin is in collision for coal at that margin, and costs another round or start (1 mm
    # cost crowded trays their last place: 8-object sorting seeds 4 and 9 replanned 10 and 3 times)
    pre_distance: float = 0.1  # m, IK seeds also try the palm this far back along the approach, and the hand
    # must be free there (level 3 enters along that line: PathParams.approach_distance)
    approach_slack: float = 0.005  # m the hand there may fall short of its margins (PathParams.line_tolerance)
    ik_candidates: int = 2  # IK solutions (distinct base positions) per IK target that seed the NLP
    reach_radius: float = 1.5  # m, obstacles farther than this from the seed's base are left out
    activation_distance: float = 0.15  # m, sphere-obstacle pairs nearer than this at a guess enter the NLP
    base_weight: float = 1.0  # per m^2 of base translation away from the seed
    yaw_weight: float = 0.3  # per rad^2
    arm_weight: float = 0.1  # per rad^2 (m^2): the arm adjusts before the base does
    posture_weight: float = 0.001  # towards the home posture: keeps the arm away from odd elbow flips
    max_cpu_time: float = 3.0  # s per IPOPT call; max_iterations is what ends a hopeless start on the HSR (0.6 s
    # at 150 iterations). The PR2's keyframe NLPs (1,000-1,500 pair rows, 25 ms an iteration) stopped at 1 s a few
    # iterations short of converging (violation 1e-7): 3-object seed 0 used up its budget in level 2
    max_rounds: int = 3  # active-set rounds after a coal collision
    constraint_tolerance: float = 1e-4
    hessian: str = "exact"  # quasi-Newton needs hundreds of iterations between crowded obstacles
    max_iterations: int = 150  # IPOPT iterations per call: a start that needs more rarely converges

    def __post_init__(self) -> None:
        for name in (
            "grasp_depth",
            "fingertip_length",
            "approach_tolerance",
            "knob_alignment",
            "side_cone",
            "upright_tolerance",
            "drop_tilt_tolerance",
            "reach_radius",
            "activation_distance",
            "max_cpu_time",
            "constraint_tolerance",
            "approach_slack",
        ):
            value = getattr(self, name)
            if value is None and name in ("grasp_depth", "fingertip_length"):
                continue
            if not (math.isfinite(value) and value > 0):
                raise QueryError(f"KeyframeParams.{name} must be a finite number > 0, got {value!r}")
        for name in (
            "palm_clearance",
            "finger_clearance",
            "knob_standoff",
            "side_grasp_from_top",
            "place_lift",
            "support_margin",
            "pre_distance",
            "margin_slack",
            "base_weight",
            "yaw_weight",
            "arm_weight",
            "posture_weight",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise QueryError(f"KeyframeParams.{name} must be a finite number >= 0, got {value!r}")
        low, high = self.drop_height
        if not (0 <= low < high):
            raise QueryError(
                f"KeyframeParams.drop_height must be (low, high) with 0 <= low < high, got {self.drop_height}"
            )
        if self.max_rounds < 1 or self.max_iterations < 1 or self.ik_candidates < 1:
            raise QueryError(
                f"KeyframeParams.max_rounds, max_iterations and ik_candidates must be >= 1, got "
                f"{self.max_rounds}, {self.max_iterations} and {self.ik_candidates}"
            )
        if not self.grasp_approaches or not set(self.grasp_approaches) <= {"top", "side"}:
            raise QueryError(
                f"KeyframeParams.grasp_approaches must be a non-empty selection of 'top' and 'side', "
                f"got {self.grasp_approaches!r}"
            )
        if self.hessian not in ("exact", "limited-memory"):
            raise QueryError(f"KeyframeParams.hessian must be 'exact' or 'limited-memory', got {self.hessian!r}")
        if not isinstance(self.margins, Margins):
            raise QueryError(f"KeyframeParams.margins must be a clearance.Margins, got {self.margins!r}")


# ----------------------------------------------------------------------------------------------- results


@dataclass(frozen=True, eq=False)
class Keyframe:
    """The configuration of one switch and what it changes.

    `approach_W`: direction the palm travels at the end of the phase into this keyframe; `retreat_W`: direction it
    leaves in at the start of the next phase (level 3 keeps the palm on these lines near the switch).
    """

    switch: Switch
    q: np.ndarray
    cost: float  # weighted squared motion from the previous keyframe (base first)
    held: Held | None  # carried in the phase after the switch (None after a release)
    world_after: World
    grasp: str | None  # "top", "side" or "knob" for grasps
    X_EO: np.ndarray | None  # grasps: the grasped body in the palm frame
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
    keyframes: tuple[Keyframe, ...]  # the feasible prefix when a switch failed
    failed_index: int | None  # the switch that is infeasible: prune switches[:failed_index + 1]
    reason: str
    seconds: float


KNOB_TAKING = ("grasp_knob",)  # the hand comes to a knob at this switch


KNOB_RELEASING = ("open_drawer", "close_drawer")  # ... and leaves it after this one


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
        contact = {
            knob_geometry(worlds[index].drawers[s.object])
            for s, kinds in ((ending, KNOB_TAKING), (starting, KNOB_RELEASING))
            if s is not None and s.kind in kinds
        }
        scenes.append(PhaseScene(worlds[index], helds[index], frozenset(contact)))
    return scenes


# ----------------------------------------------------------------------------------------------- switch problems


@dataclass
class _SwitchProblem:
    """One switch as an NLP recipe: obstacles, pose constraints, the IK target for seeding, the exact check."""

    label: str
    world: World  # world state the keyframe lives in (obstacles)
    exclude: tuple[str, ...]  # bodies that are not obstacles at all (they ride on the hand)
    rules: PairRules
    gripper: float  # gripper value of the robot spheres
    held: Held | None  # held-object spheres
    pose_constraints: Callable[[ca.SX, ca.SX], list[tuple[ca.SX, object, object]]]  # (R_WE, p_WE) -> rows
    palm_target: np.ndarray
    approach_W: np.ndarray  # the palm comes in along this: IK seeds also try palm_target - pre_distance * it
    check: Callable[[np.ndarray], list[tuple[str, str]]]
    finish: Callable[[np.ndarray], tuple[Held | None, World, str | None, np.ndarray | None, np.ndarray, np.ndarray]]
    # a guess made from the previous keyframe (a drawer moves the hand a few cm from where it grasped the knob)
    from_previous: Callable[[np.ndarray], np.ndarray] | None = None
    release: bool = False  # the gripper opens at this switch: its open fingers must be free too
    # ideal palm poses for a seed configuration, best first: a seed moved onto one satisfies the pose constraints
    palm_poses: Callable[[np.ndarray], list[np.ndarray]] = lambda q: []
    # the direction the palm comes in along, from its rotation (finish's approach_W), symbolic or numeric
    approach_of: Callable[[Any], Any] = lambda R_WE: R_WE[:, 2]  # (SX or numpy) -> (SX, DM or numpy)


@dataclass(frozen=True, eq=False)
class _StartRounds:
    """What every start of one problem's obstacle batch shares: the NLP's variable, obstacles and pose rows, the
    objective about the first start, and what the approach check of a solved keyframe needs."""

    problem: _SwitchProblem
    spheres: SphereSet
    obstacles: list[Obstacle]
    margins: np.ndarray
    q: ca.MX
    pose_expression: ca.MX
    pose_lower: np.ndarray
    pose_upper: np.ndarray
    objective: ca.MX
    objective_hessian: np.ndarray
    q_previous: np.ndarray
    rng: np.random.Generator
    should_stop: StopCondition | None
    check_approach: bool


class SwitchOptimiser:
    """Build once per robot (sphere model, symbolic kinematics), then `solve` switch sequences in any world."""

    def __init__(
        self,
        robot: RobotModel,
        params: KeyframeParams = KeyframeParams(),
        collision_model: CollisionModel | None = None,
        ik_params: IkParams = IkParams(),
    ):
        self.robot, self.params = robot, params
        self.model = collision_model if collision_model is not None else CollisionModel(robot)
        self.functions = RowFunctions.for_model(self.model)
        self.clearance = FurnitureClearance(robot, params.margins, self.model.planar_geometries)
        self.ik_params = ik_params
        self._gap_open = finger_gap(robot, robot.config.gripper_open)
        self._palm_face = palm_face(robot)
        self._grasp_depth = robot.config.grasp_depth if params.grasp_depth is None else params.grasp_depth
        self._fingertip_length = (
            robot.config.fingertip_length if params.fingertip_length is None else params.fingertip_length
        )
        self._arm = slice(3, robot.nq)
        weights = np.full(robot.nq, params.arm_weight)
        weights[:2], weights[2] = params.base_weight, params.yaw_weight
        self._weights = weights

    # ----- public -----------------------------------------------------------------------------------------
    def solve(
        self,
        world: World,
        switches: Sequence[Switch],
        q_start: np.ndarray,
        rng: np.random.Generator,
        seeds: Sequence[np.ndarray | None] | None = None,
        held: Held | None = None,
        cache: KeyframeCache | None = None,
        should_stop: StopCondition | None = None,
    ) -> SwitchResult:
        """One keyframe per switch, in order; stops at the first infeasible switch (failed_index names it).

        seeds[k] (optional) is a configuration near switch k's end-effector point (the reachability graph's node);
        without one, WholeBodyIk provides it. `held` is what the hand carries before the first switch. `cache`
        (see KeyframeCache) returns the answer of an earlier call for the same switch in the same situation.
        `should_stop` is asked at every IPOPT iteration: once true, solve raises Cancelled and caches nothing.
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
            key = (
                switch,
                _state_key(world),
                held,
                None if seed is None else seed.tobytes(),
                np.round(q_previous, 9).tobytes(),
            )
            if cache is not None and key in cache:
                outcome = cache[key]
            else:
                try:
                    problems = self._problems(world, switch, held, label, seed if seed is not None else q_previous, rng)
                    outcome = self._solve_best(switch, problems, seed, q_previous, rng, should_stop)
                except _Infeasible as failure:
                    outcome = str(failure)
                if cache is not None:
                    cache[key] = outcome
            if isinstance(outcome, str):
                return SwitchResult(
                    False, tuple(keyframes), index, f"{label} is infeasible: {outcome}", time.perf_counter() - start
                )
            keyframes.append(outcome)
            world, held, q_previous = outcome.world_after, outcome.held, outcome.q
        return SwitchResult(True, tuple(keyframes), None, "", time.perf_counter() - start)

    # ----- input checks -----------------------------------------------------------------------------------
    def _checked_q(self, q, what: str) -> np.ndarray:
        q = np.asarray(q, float)
        if q.shape != (self.robot.nq,) or not np.all(np.isfinite(q)):
            raise QueryError(
                f"switch optimisation: {what} must be {self.robot.nq} finite numbers "
                f"({list(self.robot.joint_names)}), got {np.ravel(q).tolist()}"
            )
        return q

    def _object(self, world: World, name: str, label: str) -> Body:
        if name not in world.bodies or not world.bodies[name].movable:
            raise QueryError(
                f"{label}: '{name}' is not a movable object of world '{world.name}'; objects: "
                f"{[b.name for b in world.objects()]}"
            )
        return world.bodies[name]

    def _drawer(self, world: World, name: str, label: str) -> Drawer:
        if name not in world.drawers:
            raise QueryError(
                f"{label}: '{name}' is not a drawer of world '{world.name}'; drawers: {list(world.drawers)}"
            )
        return world.drawers[name]

    # ----- dispatch ---------------------------------------------------------------------------------------
    def _problems(
        self, world: World, switch: Switch, held: Held | None, label: str, q_near: np.ndarray, rng: np.random.Generator
    ) -> list[Callable[[], _SwitchProblem]]:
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
            if held is None:  # refused above: a place or a drop needs the object in the hand
                raise QueryError(f"{label}: needs '{switch.object}' in the hand, but the hand holds nothing")
            target = switch.target
            return [lambda: self._release_problem(world, held, target, kind, label, q_near)]
        if kind == "grasp_knob":
            drawer = self._drawer(world, switch.object, label)
            return [lambda: self._knob_problem(world, drawer, label)]
        if kind in ("open_drawer", "close_drawer"):
            drawer = self._drawer(world, switch.object, label)
            opening = drawer.max_opening if kind == "open_drawer" else 0.0
            if held is None:  # refused above: moving a drawer needs its knob in the hand
                raise QueryError(f"{label}: needs '{switch.object}' in the hand, but the hand holds nothing")
            return [lambda: self._drawer_problem(world, held, drawer, opening, label)]
        raise QueryError(
            f"{label}: unknown switch kind '{kind}'; valid: grasp, place, drop, grasp_knob, open_drawer, close_drawer"
        )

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
            footprint_O = np.array(
                [sa * half[a] * np.eye(3)[a] + sb * half[b] * np.eye(3)[b] for sa in (-1, 1) for sb in (-1, 1)]
            )
            footprint_radius = 0.0
            feasible = bool(aligned_axes)
        else:
            aligned_axes, footprint_O, footprint_radius = [], np.zeros((0, 3)), float(geometry.radius)
            feasible = 2 * float(geometry.radius) <= room
        if not feasible:
            raise _Infeasible(
                f"'{body.name}' is wider than the open gripper ({self._gap_open:.3f} m, "
                f"{params.finger_clearance} m clearance per side)"
            )
        half_height = half_extent(geometry, R_WO, E_Z)
        towards = c_WO[:2] - q_near[:2]
        u = np.append(towards / max(float(np.linalg.norm(towards)), 1e-9), 0.0)
        if approach == "top":
            direction, extent, grasp_point = -E_Z, half_height, c_WO
        else:
            horizontal_axes = [R_WO[:, k] for k in range(3) if k != up_index]
            direction, extent = u, max(half_extent(geometry, R_WO, axis) for axis in horizontal_axes)
            grasp_point = c_WO + E_Z * max(0.0, half_height - params.side_grasp_from_top)
        depth = max(self._grasp_depth, self._palm_face + extent + params.palm_clearance)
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
            return palm_poses_nearest_first(
                R_seed, [(z_axis, y_axis - (y_axis @ z_axis) * z_axis) for z_axis, y_axis in frames], grasp_point, depth
            )

        def pose_constraints(R_WE, p_WE):
            rows = [(p_WE + depth * R_WE[:, 2] - ca.DM(grasp_point), 0.0, 0.0)]
            if approach == "top":
                rows.append((ca.dot(R_WE[:, 2], ca.DM(-E_Z)), cos_tol, 1.0))
                aligned = R_WE[:, 1]
            else:
                rows += [
                    (R_WE[2, 2], -sin_tol, sin_tol),  # palm z horizontal
                    (R_WE[2, 1], -sin_tol, sin_tol),  # the fingers close horizontally
                    (ca.dot(R_WE[:, 2], ca.DM(u)), math.cos(params.side_cone), 1.0),
                ]
                aligned = R_WE[:, 2]
            if aligned_axes:
                rows.append(alignment(aligned, aligned_axes, params.approach_tolerance))
            return rows

        def finish(q):
            X_WE = robot.frame_pose(q)
            X_EW = np.linalg.inv(X_WE)
            width = 2 * half_extent(geometry, R_WO, X_WE[:3, 1])  # across the fingers
            held = Held(
                body.name,
                "object",
                approach,
                X_EW @ body.X_WB,
                gripper_for_gap(robot, width),
                ((body.name, geometry, X_EW @ item.X_WG),),
                (body.name,),
                up_axis_O,
                half_height,
                footprint_O,
                footprint_radius,
            )
            return held, world, approach, held.X_EO, X_WE[:3, 2].copy(), E_Z.copy()

        def check(q):
            held = finish(q)[0]
            free = self.clearance.checker(PhaseScene(world, None)).colliding_pairs(q, robot.config.gripper_open)
            return free + self.clearance.checker(PhaseScene(world, held)).colliding_pairs(q, held.gripper)

        return _SwitchProblem(
            f"{label}, {approach} grasp",
            world,
            (),
            PairRules(all_spheres=frozenset({body.name})),
            robot.config.gripper_open,
            None,
            pose_constraints,
            grasp_point - depth * direction,
            direction,
            check,
            finish,
            palm_poses=palm_poses,
        )

    # ----- place / drop -----------------------------------------------------------------------------------
    def _release_problem(
        self, world: World, held: Held, target: str, kind: str, label: str, q_near: np.ndarray
    ) -> _SwitchProblem:
        """The held object (X_WO = X_WE(q) X_EO) upright on the target surface (place) or over the drawer floor
        (drop), its footprint inside the region; the target itself is not an obstacle of the held object."""
        params, robot = self.params, self.robot
        X_WS, half = support_region(world, target)
        half_inner = half - params.support_margin - held.footprint_radius
        if np.any(half_inner <= 0):
            raise _Infeasible(
                f"'{held.name}' does not fit on '{target}' (region half extents {np.round(half, 3).tolist()})"
            )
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
            rows: list[tuple[ca.SX, object, object]] = [  # (expression, lower, upper) as _SwitchProblem's
                (ca.dot(ca.mtimes(R_WO, ca.DM(held.up_axis_O)), ca.DM(E_Z)), math.cos(tilt), 1.0),
                (p_WO[2] - held.half_height, *bottom_range),
            ]
            points = (
                [p_WO]
                if len(held.footprint_O) == 0
                else [p_WO + ca.mtimes(R_WO, ca.DM(corner)) for corner in held.footprint_O]
            )
            for point in points:
                local = ca.mtimes(ca.DM(R_SW), point - ca.DM(X_WS[:3, 3]))
                rows.append((local[:2], -half_inner, half_inner))
            return rows

        def finish(q):
            X_WE = robot.frame_pose(q)
            X_WO = X_WE @ X_EO
            settled = settled_pose(X_WO, held, surface)
            world_after = world.with_object_pose(held.name, settled)
            return None, world_after, None, None, -E_Z.copy(), -X_WE[:3, 2]

        def check(q):
            holding = self.clearance.checker(PhaseScene(world, held)).colliding_pairs(q, held.gripper)
            released = self.clearance.checker(PhaseScene(finish(q)[1], None)).colliding_pairs(
                q, robot.config.gripper_open
            )
            return holding + released

        centre_height = 0.5 * sum(bottom_range) - surface + held.half_height
        finger_reach = self._gap_open / 2 + params.finger_clearance

        def palm_poses(q_seed):
            """The object upright on a free spot, turned about the vertical by quarter turns from how the seed holds
            it, with room for the open fingers (see release_poses)."""
            X_WO = settled_pose(robot.frame_pose(q_seed) @ X_EO, held, 0.0)
            return release_poses(world, held, X_WS, half, half_inner, X_WO, centre_height, finger_reach)

        centre_target = palm_poses(q_near)[0] @ X_EO @ np.array([0.0, 0.0, 0.0, 1.0])
        # the object stays above the surface, so nothing below it (the table under a tray) can touch it
        below = frozenset(
            g.name
            for g in world.collision_geometries(exclude=held.bodies)
            if g.X_WG[2, 3] + half_extent(g.geometry, g.X_WG[:3, :3], E_Z) <= surface + 1e-6
        )
        return _SwitchProblem(
            label,
            world,
            held.bodies,
            PairRules(held=below | {target}),
            held.gripper,
            held,
            pose_constraints,
            centre_target[:3] - palm_to_object(held, centre_target[:3], q_near),
            -E_Z,
            check,
            finish,
            release=True,
            palm_poses=palm_poses,
            approach_of=lambda R_WE: ca.DM(-E_Z),
        )

    # ----- drawers ----------------------------------------------------------------------------------------
    def _knob_problem(self, world: World, drawer: Drawer, label: str) -> _SwitchProblem:
        """Palm z against the drawer axis, the knob on it between the fingers, the fingertips knob_standoff short of
        the drawer front."""
        params, robot = self.params, self.robot
        knob = drawer.primitives[-1]
        radius, length = knob.size
        knob_W = world.knob_position(drawer.name)
        axis = np.asarray(drawer.axis_W, float)
        depth = max(
            self._grasp_depth,
            self._palm_face + length / 2 + params.palm_clearance,
            self._fingertip_length + params.knob_standoff - length / 2,
        )
        cos_tol = math.cos(params.knob_alignment)
        if 2 * radius + 2 * params.finger_clearance > self._gap_open:
            raise _Infeasible(f"the knob of '{drawer.name}' is wider than the open gripper")

        def palm_poses(q_seed):
            """Palm z into the drawer, the fingers closing across the knob horizontally or vertically (nearest to
            the seed first)."""
            R_seed = robot.frame_pose(q_seed)[:3, :3]
            z_axis = -axis
            across = np.cross(z_axis, E_Z)
            return palm_poses_nearest_first(
                R_seed, [(z_axis, y_axis) for y_axis in (across, -across, E_Z, -E_Z)], knob_W, depth
            )

        def pose_constraints(R_WE, p_WE):
            return [
                (p_WE + depth * R_WE[:, 2] - ca.DM(knob_W), 0.0, 0.0),
                (ca.dot(R_WE[:, 2], ca.DM(-axis)), cos_tol, 1.0),
            ]

        def finish(q):
            X_WE = robot.frame_pose(q)
            held = self._held_drawer(world, drawer.name, X_WE, gripper_for_gap(robot, 2 * radius))
            return held, world, "knob", held.X_EO, X_WE[:3, 2].copy(), axis.copy()

        def check(q):
            # the fingers close around the knob, knob_standoff short of the front: the hand may come nearer the
            # drawer than the arm margin at this switch (the path's windows around it keep the motion straight)
            touching = frozenset({drawer.name})
            free = self.clearance.checker(PhaseScene(world, None, touching)).colliding_pairs(
                q, robot.config.gripper_open
            )
            held = finish(q)[0]
            return free + self.clearance.checker(PhaseScene(world, held, touching)).colliding_pairs(q, held.gripper)

        return _SwitchProblem(
            label,
            world,
            (),
            PairRules(hand=frozenset({knob_geometry(drawer)})),
            robot.config.gripper_open,
            None,
            pose_constraints,
            knob_W + depth * axis,
            -axis,
            check,
            finish,
            palm_poses=palm_poses,
        )

    def _held_drawer(self, world: World, name: str, X_WE: np.ndarray, gripper: float) -> Held:
        """The drawer and the objects resting in it, as parts riding on the hand."""
        drawer = world.drawers[name]
        probe = world.with_drawer_opening(name, drawer.max_opening if drawer.opening < drawer.max_opening / 2 else 0.0)
        riding = tuple(b for b in world.objects() if not np.allclose(probe.bodies[b.name].X_WB, b.X_WB))
        riders = {b.name for b in riding}
        X_EW = np.linalg.inv(X_WE)
        parts = tuple(
            (g.name, g.geometry, X_EW @ g.X_WG)
            for g in world.collision_geometries()
            if g.body == name or g.body in riders
        )
        return Held(name, "drawer", "knob", X_EW @ drawer.X_WD, gripper, parts, (name,) + tuple(sorted(riders)))

    def _drawer_problem(self, world: World, held: Held, drawer: Drawer, opening: float, label: str) -> _SwitchProblem:
        """The hand where the knob is at the new opening, in the same orientation (the drawer moved with it)."""
        robot = self.robot
        world_after = world.with_drawer_opening(drawer.name, opening)
        X_WE_target = world_after.drawers[drawer.name].X_WD @ np.linalg.inv(held.X_EO)

        def pose_constraints(R_WE, p_WE):
            error = ca.mtimes(ca.DM(X_WE_target[:3, :3].T), R_WE)
            skew = ca.vertcat(error[2, 1] - error[1, 2], error[0, 2] - error[2, 0], error[1, 0] - error[0, 1])
            return [
                (p_WE - ca.DM(X_WE_target[:3, 3]), 0.0, 0.0),
                (skew, 0.0, 0.0),
                (ca.trace(error), 2.0, 3.0),
            ]  # trace > 1 rules out the half-turn that also zeroes the skew part

        def finish(q):
            X_WE = robot.frame_pose(q)
            return None, world_after, None, None, -X_WE[:3, 2], -X_WE[:3, 2]

        def check(q):
            X_WE = robot.frame_pose(q)
            moved = self._held_drawer(world_after, drawer.name, X_WE, held.gripper)
            holding = self.clearance.checker(PhaseScene(world_after, moved)).colliding_pairs(q, held.gripper)
            released = self.clearance.checker(PhaseScene(world_after, None, frozenset({drawer.name}))).colliding_pairs(
                q, robot.config.gripper_open
            )
            return holding + released

        return _SwitchProblem(
            label,
            world_after,
            (),
            PairRules(hand=frozenset({drawer.name})),
            held.gripper,
            None,
            pose_constraints,
            X_WE_target[:3, 3],
            -np.asarray(drawer.axis_W, float),
            check,
            finish,
            from_previous=lambda q: displaced_configuration(robot, q, X_WE_target[:3, 3] - robot.frame_pose(q)[:3, 3]),
        )

    # ----- solving ----------------------------------------------------------------------------------------
    def _ik(self, world: World, exclude: tuple[str, ...]) -> WholeBodyIk:
        """Whole-body position IK (Eq. 2) against the world minus the excluded bodies."""
        checker = self.robot.collision_checker(world.collision_geometries(exclude=exclude))

        def static_obstacle(x: np.ndarray) -> str | None:
            return world.point_in_obstacle(x, exclude=exclude)

        return WholeBodyIk(self.robot, checker, static_obstacle, self.ik_params)

    def _solve_best(
        self,
        switch: Switch,
        problems: list[Callable[[], _SwitchProblem]],
        seed: np.ndarray | None,
        q_previous: np.ndarray,
        rng: np.random.Generator,
        should_stop: StopCondition | None,
    ) -> Keyframe | str:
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
            outcome = self._solve_problem(
                problem, seed, q_previous, rng, should_stop, check_approach=switch.kind in APPROACHED_SWITCHES
            )
            if isinstance(outcome, str):
                reasons.append(f"{problem.label}: {outcome}")
                continue
            held, world_after, grasp, X_EO, approach_W, retreat_W = problem.finish(outcome)
            best = Keyframe(
                switch,
                outcome,
                self._motion_cost(outcome, q_previous),
                held,
                world_after,
                grasp,
                X_EO,
                approach_W,
                retreat_W,
                0.0,
            )
            break
        if best is None:
            return "; ".join(reasons)
        return dataclasses.replace(best, seconds=time.perf_counter() - start)

    def _motion_cost(self, q: np.ndarray, q_previous: np.ndarray) -> float:
        """Weighted squared motion from the previous keyframe (base first): how a keyframe is chosen."""
        return float(self._weights @ self.robot.difference(q_previous, q) ** 2)

    def _ik_solutions(
        self, ik: WholeBodyIk, target: np.ndarray, rng: np.random.Generator, hint: np.ndarray, q_previous: np.ndarray
    ) -> tuple[list[np.ndarray], str]:
        """Collision-free IK solutions from the hint and from base placements around the target, the ones that move
        least from the previous keyframe first (at most ik_candidates), or why there is none. Trying every
        placement instead of taking the first success keeps the robot on the near side of a table. When none is
        free, the starts whose descent ended with the base in furniture descend again with the base kept out of it
        (WholeBodyIk.descend)."""
        obstacle = ik.point_in_obstacle(target)
        if obstacle is not None:
            return [], f"target {np.round(target, 3).tolist()} is inside obstacle '{obstacle}'"
        found, converged, base_in_furniture = [], False, []
        for start in ik.seeds(target, rng, hint):
            q, error = ik.descend(start, target)
            if error > ik.params.position_tolerance:
                continue
            converged = True
            if not ik.checker.in_collision(q):
                found.append(q)
            elif not ik.base_free(q):
                base_in_furniture.append(start)
        for start in base_in_furniture if not found else ():
            q, error = ik.descend(start, target, keep_base_free=True)
            if error <= ik.params.position_tolerance and not ik.checker.in_collision(q):
                found.append(q)
        if not found:
            what = "every IK solution collides" if converged else "out of reach (IK did not converge)"
            return [], f"target {np.round(target, 3).tolist()}: {what}"
        found.sort(key=lambda q: self._motion_cost(q, q_previous))
        kept: list[np.ndarray] = []
        for q in found:
            if all(np.linalg.norm(q[:2] - other[:2]) > 0.1 for other in kept):
                kept.append(q)
        return kept[: self.params.ik_candidates], ""

    def _given_starts(
        self, problem: _SwitchProblem, seed: np.ndarray | None, q_previous: np.ndarray
    ) -> list[np.ndarray]:
        """The NLP's first starts, at no IK cost: the graph's configuration near the target and the previous
        keyframe moved onto it (when the problem can)."""
        moved = problem.from_previous(q_previous) if problem.from_previous is not None else None
        return self._distinct([g for g in (seed, moved) if g is not None], [])

    def _ik_starts(
        self, problem: _SwitchProblem, seed: np.ndarray | None, q_previous: np.ndarray, rng: np.random.Generator
    ) -> tuple[list[np.ndarray], str]:
        """(more starts, why IK found none): IK at the palm target and backed off along the approach (where the
        palm is free of what it grasps), each also moved onto the problem's ideal palm poses. IPOPT's answer
        depends on its start, and these give different ones."""
        ik = self._ik(problem.world, problem.exclude)
        hint = seed if seed is not None else q_previous
        solutions, reasons = [], []
        for target in (problem.palm_target, problem.palm_target - self.params.pre_distance * problem.approach_W):
            found, reason = self._ik_solutions(ik, target, rng, hint, q_previous)
            solutions += found
            reasons.append(reason)
        # an IK solution moved onto an ideal palm pose satisfies the pose constraints: IPOPT only has collisions
        # left to fix from there
        posed = [pose_configuration(self.robot, q, X) for q in solutions for X in problem.palm_poses(q)[:2]]
        return posed + solutions, "; ".join(r for r in reasons if r)

    def _distinct(self, candidates: list[np.ndarray], known: list[np.ndarray]) -> list[np.ndarray]:
        """The candidates farther than 1 mm (joint space) from the known starts and from each other."""
        kept: list[np.ndarray] = []
        for guess in candidates:
            if all(self.robot.distance(guess, other) > 1e-3 for other in known + kept):
                kept.append(guess)
        return kept

    def _solve_problem(
        self,
        problem: _SwitchProblem,
        seed: np.ndarray | None,
        q_previous: np.ndarray,
        rng: np.random.Generator,
        should_stop: StopCondition | None,
        check_approach: bool = False,
        ik_starts: bool = True,
    ):
        """The keyframe of one problem variant, or why it has none. The given starts come first; the IK starts,
        which cost about as much as an NLP, are computed only when those fail (most keyframes come from the first
        start; not at all without `ik_starts`). The first start is also the objective's reference."""
        params, robot = self.params, self.robot
        spheres = self.model.sphere_set(problem.gripper, problem.held, problem.release)
        # the collision rows' derivatives come from functions generated once (assembled_nlp), not per NLP;
        # the pose rows as one SX function: CasADi differentiates it once, as one call, for every NLP of the problem
        q_pose = ca.SX.sym("q", robot.nq)
        pose_rows = [
            (ca.vec(e), lower, upper) for e, lower, upper in problem.pose_constraints(*self.model.ee_pose(q_pose))
        ]
        pose_function = ca.Function("pose_rows", [q_pose], [ca.vertcat(*[e for e, _, _ in pose_rows])])
        pose_lower, pose_upper = (
            np.concatenate([np.broadcast_to(np.asarray(row[k], float), (row[0].numel(),)) for row in pose_rows])
            for k in (1, 2)
        )
        q = ca.MX.sym("q", robot.nq)
        pose_expression = pose_function(q)
        objective_hessian = np.diag(2 * self._weights)
        objective_hessian[self._arm, self._arm] += 2 * params.posture_weight * np.eye(robot.nq - 3)
        failures: list[str] = []
        tried: list[np.ndarray] = []
        reference, objective, ik_reason = None, None, ""
        for batch in ("given", "ik") if ik_starts else ("given",):
            if batch == "given":
                starts = self._given_starts(problem, seed, q_previous)
            else:
                more, ik_reason = self._ik_starts(problem, seed, q_previous, rng)
                starts = self._distinct(more, tried)
            if not starts:
                continue
            if reference is None:
                reference = starts[0]
                objective = ca.sum1(ca.DM(self._weights) * (q - ca.DM(reference)) ** 2) + (
                    params.posture_weight * ca.sumsqr(q[self._arm] - ca.DM(robot.home[self._arm]))
                )
            obstacles = self.model.obstacles_near(
                problem.world, np.array([g[:2] for g in tried + starts]), params.reach_radius, problem.exclude
            )
            margins = pair_margins(spheres, obstacles, problem.world, params.margins, params.margin_slack)
            rounds = _StartRounds(
                problem,
                spheres,
                obstacles,
                margins,
                q,
                pose_expression,
                pose_lower,
                pose_upper,
                objective,
                objective_hessian,
                q_previous,
                rng,
                should_stop,
                check_approach,
            )
            for guess in starts:
                outcome = self._solve_start(rounds, unwrapped_near(robot, guess, reference))
                if not isinstance(outcome, str):
                    return outcome
                failures.append(outcome)
            tried += starts
        if reference is None:
            return f"no seed given and the whole-body IK found none ({ik_reason})"
        return "; ".join(failures)

    def _solve_start(self, rounds: _StartRounds, guess: np.ndarray) -> np.ndarray | str:
        """The keyframe from one start, or why it has none: IPOPT with the pairs active at the start, then again
        with the pairs coal's check brings near, up to max_rounds."""
        params, robot, problem = self.params, self.robot, rounds.problem
        spheres, obstacles, margins = rounds.spheres, rounds.obstacles, rounds.margins
        pairs = active_pairs(spheres, obstacles, [guess], params.activation_distance, problem.rules)
        x0 = guess
        for _ in range(params.max_rounds):
            nlp = AssembledNlp(self.functions, rounds.q, rounds.q, lambda column: 0)
            nlp.general(rounds.pose_expression, rounds.pose_lower, rounds.pose_upper)
            nlp.pairs(spheres, obstacles, margins, [((0, 1.0),)], [pairs])
            program, round_objective, derivatives = nlp.finish(rounds.objective, rounds.objective_hessian)
            solution = program.solve(
                round_objective,
                x0,
                robot.lower,
                robot.upper,
                max_cpu_time=params.max_cpu_time,
                hessian=params.hessian,
                tolerance=params.constraint_tolerance,
                max_iter=params.max_iterations,
                should_stop=rounds.should_stop,
                derivatives=derivatives,
            )
            if not solution.success:
                return f"IPOPT {solution.status} (constraint violation {solution.violation:.2g})"
            q_found = solution.x.copy()
            q_found[robot.continuous] = (q_found[robot.continuous] + np.pi) % (2 * np.pi) - np.pi
            colliding = problem.check(q_found)
            if not colliding:
                if not rounds.check_approach:
                    return q_found
                return self._approached(
                    problem, spheres, obstacles, margins, q_found, rounds.q_previous, rounds.rng, rounds.should_stop
                )
            more_pairs = active_pairs(spheres, obstacles, [q_found], params.activation_distance, problem.rules)
            if more_pairs <= pairs:
                return f"coal finds collisions {colliding[:3]} that the sphere model does not see"
            pairs |= more_pairs
            x0 = q_found
        return f"still colliding after {params.max_rounds} active-set rounds"

    def _along_approach(self, problem: _SwitchProblem, q: np.ndarray, sign: float) -> tuple[np.ndarray, bool]:
        """(a configuration near q with the palm pre_distance along the approach (sign +1) or back along it (-1),
        orientation kept; whether the palm got there: damped least squares stops at the joint limits)."""
        offset = sign * self.params.pre_distance * problem.finish(q)[4]
        moved = unwrapped_near(self.robot, displaced_configuration(self.robot, q, offset), q)
        reached = self.robot.ee_position(moved) - self.robot.ee_position(q)
        return moved, bool(np.linalg.norm(reached - offset) <= self.params.approach_slack)

    def _backed_off(self, problem: _SwitchProblem) -> _SwitchProblem:
        """The switch's problem with the palm pre_distance back along its approach: where level 3's line starts.
        The pairs in contact at the switch stay free (the rules), as on level 3's line; coal judges the keyframe
        reached from here, and level 3 the line."""
        d = self.params.pre_distance

        def back(X: np.ndarray) -> np.ndarray:
            X = X.copy()
            X[:3, 3] -= d * np.asarray(ca.DM(problem.approach_of(X[:3, :3]))).ravel()
            return X

        return dataclasses.replace(
            problem,
            label=f"{problem.label}, {d} m back",
            pose_constraints=lambda R_WE, p_WE: problem.pose_constraints(R_WE, p_WE + d * problem.approach_of(R_WE)),
            palm_target=problem.palm_target - d * problem.approach_W,
            check=lambda q: [],
            release=False,  # the gripper opens or closes at the switch, not on the way to it
            palm_poses=lambda q: [back(X) for X in problem.palm_poses(q)],
        )

    def _approached(
        self,
        problem: _SwitchProblem,
        spheres: SphereSet,
        obstacles: Sequence[Obstacle],
        margins: np.ndarray,
        q: np.ndarray,
        q_previous: np.ndarray,
        rng: np.random.Generator,
        should_stop: StopCondition | None,
    ) -> np.ndarray | str:
        """The keyframe with a free approach line level 3 can enter it along, or why there is none: q itself when
        the palm can back off from it; otherwise the keyframe reached along the line from a pre-pose solved as its
        own NLP. A keyframe moves least from the previous one, so it lies at the edge of the reach, where backing
        off can be out of reach (the PR2 placing: torso and shoulder lift at their limits, 0.1 m up unreachable);
        from a pre-pose at that edge the palm moves on towards the switch within reach."""
        q_pre, reached = self._along_approach(problem, q, -1.0)
        if not reached:
            q_pre = self._solve_problem(self._backed_off(problem), q_pre, q_previous, rng, should_stop)
            if isinstance(q_pre, str):
                return f"the palm cannot back off along the approach, and no pre-pose was found ({q_pre})"
            q_in, reached = self._along_approach(problem, q_pre, 1.0)
            if not reached:
                return "the palm cannot come in along the approach from the pre-pose"
            # the arm came in as damped least squares moved it (the torso down, say, and the tucked arm into the
            # table): the keyframe NLP repairs that, kept near q_in
            repaired = self._solve_problem(problem, q_in, q_previous, rng, should_stop, ik_starts=False)
            if isinstance(repaired, str):
                return f"the keyframe reached from the pre-pose is infeasible ({repaired})"
            q = repaired
            q_pre, reached = self._along_approach(problem, q, -1.0)
            if not reached:
                return "the palm cannot back off along the approach, even from a keyframe reached from a pre-pose"
        blocked = self._approach_blocked(problem, spheres, obstacles, margins, q, q_pre)
        return blocked if blocked else q

    def _approach_blocked(
        self,
        problem: _SwitchProblem,
        spheres: SphereSet,
        obstacles: Sequence[Obstacle],
        margins: np.ndarray,
        q: np.ndarray,
        q_pre: np.ndarray,
    ) -> str:
        """Why the hand cannot be at q_pre, pre_distance back along the keyframe's approach, or "". Level 3 enters
        the keyframe along that line; a keyframe whose line runs into a neighbouring object failed there, after the
        plan's other phases were solved (sorting, 6 objects: a side grasp that came in past the next box). Only the
        hand and what it holds are checked, since the palm pose fixes them; pairs in contact at the keyframe are
        free on the line, as in level 3."""
        if not obstacles:
            return ""
        at_switch, back = clearances_along(spheres, obstacles, np.array([q, q_pre]))  # one mapped call for both
        moving = np.isin(spheres.kinds, ("hand", "held"))
        shortfall = np.where(moving & (at_switch >= margins), margins - back, -np.inf)
        j, i = np.unravel_index(int(np.argmax(shortfall)), shortfall.shape)
        if shortfall[j, i] <= self.params.approach_slack:
            return ""
        return (
            f"the approach line is blocked: {self.params.pre_distance} m back along it a {spheres.kinds[i]} "
            f"sphere is {shortfall[j, i]:.3f} m inside its margin of '{obstacles[int(j)].name}'"
        )


def _state_key(world: World) -> tuple:
    """What a keyframe depends on besides the switch: where the objects are and how far the drawers are open."""
    return (
        tuple((body.name, np.round(body.X_WB, 9).tobytes()) for body in world.objects()),
        tuple((name, round(drawer.opening, 9)) for name, drawer in world.drawers.items()),
    )


class _Infeasible(Exception):
    """A switch that cannot exist geometrically: reported in the SwitchResult, not raised to the caller."""
