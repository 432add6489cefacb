"""LGP level 3: full-path optimisation between keyframes (paper Alg. 1, PathOptimization), and its exact check.

Phase k runs from keyframe k-1 (the start configuration for k = 0) to keyframe k; both ends are fixed (the switch
constraints hold there). Each phase is one CasADi/IPOPT NLP over q_1 .. q_{T-1} at a fixed step time dt:

    min  sum_t |q_{t+1} - q_t|_W^2 / dt + w_acc sum_t |q_{t+1} - 2 q_t + q_{t-1}|_W^2 / dt^3   (W: base weighted)
    s.t. joint limits, |q_{t+1} - q_t| <= v_max dt,
         sd(sphere centre, obstacle) - radius >= margin for the active sphere-obstacle pairs (planar discs of the
         base: their separation from the obstacle's upright prism; clearance.Margins: the base margin for the
         discs, the arm margin for the arm and hand, the same as level 2's), at the steps and at the points
         between steps where an earlier round collided,
         near a switch the palm on its approach / retreat line (a grasp is entered along the palm axis, a placed
         object is lowered onto its support, a released hand backs out); a held drawer keeps the palm on its axis.

T follows from the length of the initial guess (about one step per step_translation of a prismatic joint or
step_rotation of a revolute one, between `steps` and `max_steps`), so a long drive gets more steps than a lift.
The active set holds the pairs nearer than `activation_distance` somewhere along the initial guess; when the exact
coal check of the solution (each pair padded by its margin, every sweep_step of motion: FurnitureClearance)
finds a collision, the pairs near the solution are added, at the steps and at the
colliding points between them (the motion between two steps is the straight line in joint space, which is what
coal checks), and the phase is solved again from the last answer within a trust region.
The initial guess is either the reachability graph's joint-space path ('waypoints', the paper's getWaypoints)
resampled evenly in the time it takes at the velocity limits, or the straight line between the keyframes
('linear', the RHH-LGP-style baseline); a held drawer's phase starts from the straight line of the hand.
The graph's path runs between IK solutions for the bare end-effector points, not the keyframes: it is shortcut
where the base can drive straight (FloorMap) and, where it still cannot, replaced by a grid route around the
furniture. A guess that already meets every constraint (limits, coal, approach lines) is kept without an NLP.
dt follows from the guess and the velocity limits, so |dq| <= v_max dt is satisfiable by the guess itself.

The NLP (path_program.PathRows) is a few batched calls of functions shared by every phase of the robot, with its
Jacobian and Hessian assembled from derivative functions generated once per robot and sphere set, so building
IPOPT for a phase costs milliseconds instead of as much as the solve.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from enum import StrEnum
from typing import NamedTuple, Sequence

import numpy as np
from pinocchio import log3 as pin_log3

from rlgp_core.errors import QueryError
from rlgp_core.robot_model import CollisionChecker, RobotModel
from rlgp_core.world import World

from .clearance import Margins, is_prismatic
from .collision_model import (
    CollisionModel,
    FurnitureClearance,
    Held,
    Obstacle,
    PhaseScene,
    SphereSet,
    clearances,
    clearances_along,
    pair_margins,
    planar_discs,
)
from .floor_map import FloorMap
from .grasp_geometry import displaced_configuration, pose_configuration
from .nlp import StopCondition
from .path_program import DrawerMotion, Line, PathRows, Phase, axis_of, perpendicular_basis
from .switch_optimiser import Keyframe, phase_scenes
from .trajectory import Trajectory

DETOUR = 0.1  # m of base travel that tells a way round from the straight drive


def _base_length(rows: Sequence[np.ndarray]) -> float:
    return float(np.sum(np.linalg.norm(np.diff(np.asarray(rows)[:, :2], axis=0), axis=1)))


class PathInit(StrEnum):
    """How level 3 starts a phase."""

    WAYPOINTS = "waypoints"  # through the reachability graph's joint-space waypoints
    LINEAR = "linear"  # a straight line in joint space


@dataclass(frozen=True)
class PathParams:
    steps: int = 12  # fewest steps T per phase
    max_steps: int = 40
    step_translation: float = 0.1  # m a prismatic joint moves per step of the guess (sets T)
    step_rotation: float = 0.25  # rad, the same for revolute joints
    window_steps: int = 4  # steps on the approach / retreat line at each switch
    approach_distance: float = 0.1  # m the palm travels on that line
    line_tolerance: float = 0.005  # m, palm distance from the line
    drawer_line_tolerance: float = 0.002  # m, palm distance from the drawer axis (the drawer has 5 mm play)
    orientation_tolerance: float = 0.1  # rad, palm z on an approach line; 0.1 x this for a held drawer
    margins: Margins = field(default_factory=Margins)  # robot to furniture, as level 2 (KeyframeParams.margins)
    step_slack: float = 0.01  # m the NLP keeps beyond each furniture margin at its steps: the motion between
    # steps, which coal checks finely, passes nearer (it cuts corners)
    activation_distance: float = 0.1  # m; a pair the trust region lets a round come nearer than this is added
    # by the next round when coal finds the collision
    trust_translation: float = 0.15  # m a prismatic joint may move away from the guess (or the last round's answer)
    trust_rotation: float = 0.3  # rad, the same for revolute joints: the solution stays where the active set
    # was taken, instead of cutting corners through obstacles it does not see
    linear_trust_factor: float = 5.0  # the trust region around a straight-line guess is this much wider: the line
    # misses the approach lines and crosses furniture by more than the graph does
    reach_radius: float = 1.5  # m, obstacles farther from every guess base position are left out
    base_weight: float = 4.0  # smoothness weight of base x, y (the arm moves before the base does)
    yaw_weight: float = 1.0
    acceleration_weight: float = 0.5
    time_slack: float = 1.5  # dt = time_slack x the least dt at which the guess keeps the velocity limits
    min_step_time: float = 0.05  # s
    switch_duration: float = 1.0  # s the robot stands still while the gripper closes or opens
    max_cpu_time: float = 5.0  # s per IPOPT call
    max_iterations: int = 300  # IPOPT iterations per call
    max_rounds: int = 4
    accept_valid_guess: bool = True  # a guess that already meets the phase's constraints is kept as it is
    constraint_tolerance: float = 1e-4
    hessian: str = "exact"

    def __post_init__(self) -> None:
        if not (isinstance(self.steps, int) and self.steps >= 4):
            raise QueryError(f"PathParams.steps must be an integer >= 4, got {self.steps!r}")
        if not (isinstance(self.max_steps, int) and self.max_steps >= self.steps):
            raise QueryError(f"PathParams.max_steps must be an integer >= steps ({self.steps}), got {self.max_steps!r}")
        if not (isinstance(self.window_steps, int) and 1 <= self.window_steps <= (self.steps - 2) // 2):
            raise QueryError(
                f"PathParams.window_steps must be an integer in 1 .. (steps - 2) / 2 = "
                f"{(self.steps - 2) // 2}, got {self.window_steps!r}"
            )
        for name in (
            "step_translation",
            "step_rotation",
            "approach_distance",
            "line_tolerance",
            "drawer_line_tolerance",
            "orientation_tolerance",
            "activation_distance",
            "trust_translation",
            "trust_rotation",
            "linear_trust_factor",
            "reach_radius",
            "time_slack",
            "min_step_time",
            "max_cpu_time",
            "constraint_tolerance",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise QueryError(f"PathParams.{name} must be a finite number > 0, got {value!r}")
        for name in ("base_weight", "yaw_weight", "acceleration_weight", "switch_duration", "step_slack"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise QueryError(f"PathParams.{name} must be a finite number >= 0, got {value!r}")
        if self.time_slack < 1.0:
            raise QueryError(
                f"PathParams.time_slack must be >= 1 (the guess must keep the velocity limits), got {self.time_slack}"
            )
        if self.max_rounds < 1 or self.max_iterations < 1:
            raise QueryError(
                f"PathParams.max_rounds and max_iterations must be >= 1, got {self.max_rounds} and "
                f"{self.max_iterations}"
            )
        if self.hessian not in ("exact", "limited-memory"):
            raise QueryError(f"PathParams.hessian must be 'exact' or 'limited-memory', got {self.hessian!r}")
        if not isinstance(self.margins, Margins):
            raise QueryError(f"PathParams.margins must be a clearance.Margins, got {self.margins!r}")


class Verification(NamedTuple):
    ok: bool
    time: float | None  # first colliding time stamp (s), None when free
    pairs: list[tuple[str, str]]  # colliding geometry names there
    phase: int | None


@dataclass(frozen=True)
class PhaseReport:
    index: int
    step_time: float
    seconds: float  # IPOPT time over all rounds
    rounds: int
    constraints: int  # rows of the last NLP
    status: str
    steps: int = 0  # T of the phase
    cached: bool = False  # the same phase was solved for an earlier candidate


class PhaseOutcome(NamedTuple):
    path: np.ndarray  # (T+1) x nq
    step_time: float
    report: PhaseReport
    failure: str | None = None  # why the phase has no path; None when it has one


@dataclass(frozen=True, eq=False)
class PathResult:
    success: bool
    reason: str
    trajectory: Trajectory | None  # on failure: the phases up to the failing one, for inspection
    phases: tuple[PhaseReport, ...]
    verification: Verification | None
    seconds: float
    failed_phase: int | None = None  # the phase that failed (it ends at keyframe failed_phase)


PhaseCache = dict
"""Solved phases, keyed by what determines them (start, both keyframes, guidance, initialisation): pass the same
dict to several PathOptimiser.solve calls on one world so candidates with a common prefix solve it once."""


# ----------------------------------------------------------------------------------------------- verification


def prismatic_mask(robot: RobotModel) -> np.ndarray:
    """Which planning joints are prismatic (their resolution is in metres, the others' in radians)."""
    return np.array([is_prismatic(robot, name) for name in robot.joint_names])


def _colliding_points(
    clearance: FurnitureClearance, scene: PhaseScene, checker, path: np.ndarray, every: bool
) -> list[tuple[int, float]]:
    """(k, s): configurations path[k] + s (path[k+1] - path[k]) that collide, checked every sweep_step of motion
    (clearance.sweep_checks); the first collision of each segment when `every`, else only the first of all.
    (0, 0.0) is path[0] itself."""
    robot, gripper = clearance.robot, scene.gripper(clearance.robot)
    if checker.in_collision(path[0], gripper):
        return [(0, 0.0)]
    hits = []
    for k in range(len(path) - 1):
        delta = robot.difference(path[k], path[k + 1])
        count = clearance.checks(scene, path[k], path[k + 1])
        for j in range(1, count + 1):
            if checker.in_collision(path[k] + (j / count) * delta, gripper):
                hits.append((k, j / count))
                break
        if hits and not every:
            break
    return hits


def verify_trajectory(
    robot: RobotModel, scenes: Sequence[PhaseScene], trajectory: Trajectory, margins: Margins = Margins()
) -> Verification:
    """Exact coal check of the whole motion against the margins (FurnitureClearance): between samples,
    configurations are interpolated so that no point of the robot moves more than margins.sweep_step between
    checks, so the motion keeps at least half of each margin everywhere. The motion into sample k is checked in
    scenes[phase_index[k]]: that phase's world (objects where they are then) with its held object attached and the
    fingers at its gripper value."""
    if trajectory.q.shape[1] != robot.nq:
        raise QueryError(
            f"verify_trajectory: the trajectory has {trajectory.q.shape[1]} joints, robot "
            f"{robot.config.name} has {robot.nq}"
        )
    if trajectory.num_phases > len(scenes):
        raise QueryError(
            f"verify_trajectory: the trajectory has phases 0 .. {trajectory.num_phases - 1} but only "
            f"{len(scenes)} scenes were given (one per phase)"
        )
    clearance = FurnitureClearance(robot, margins, planar_discs(robot, 0.03)[1])
    checkers: dict[int, CollisionChecker] = {}

    def colliding(phase: int, q: np.ndarray) -> bool:
        if phase not in checkers:
            checkers[phase] = clearance.checker(scenes[phase])
        return checkers[phase].in_collision(q, scenes[phase].gripper(robot))

    def found(phase: int, q: np.ndarray, when: float) -> Verification:
        return Verification(False, when, checkers[phase].colliding_pairs(q, scenes[phase].gripper(robot)), phase)

    times, q, phases = trajectory.times, trajectory.q, trajectory.phase_index
    if colliding(int(phases[0]), q[0]):
        return found(int(phases[0]), q[0], float(times[0]))
    for k in range(len(times) - 1):
        phase = int(phases[k + 1])
        delta = robot.difference(q[k], q[k + 1])
        count = clearance.checks(scenes[phase], q[k], q[k + 1])
        for j in range(1, count + 1):
            s = j / count
            if colliding(phase, q[k] + s * delta):
                return found(phase, q[k] + s * delta, float(times[k] + s * (times[k + 1] - times[k])))
    return Verification(True, None, [], None)


# ----------------------------------------------------------------------------------------------- guesses


def resample_by_time(robot: RobotModel, path: np.ndarray, steps: int) -> np.ndarray:
    """steps + 1 configurations along the polyline `path` (rows; continuous joints already unwrapped), equally
    spaced in the least time each segment needs at the velocity limits (max_i |dq_i| / v_max,i)."""
    path = np.asarray(path, float)
    segment = np.max(np.abs(np.diff(path, axis=0)) / robot.velocity_limits, axis=1)
    arc = np.concatenate([[0.0], np.cumsum(segment)])
    if arc[-1] <= 0:
        return np.repeat(path[:1], steps + 1, axis=0)
    samples = np.linspace(0.0, arc[-1], steps + 1)
    return np.column_stack([np.interp(samples, arc, column) for column in path.T])


def unwrap_path(robot: RobotModel, path: Sequence[np.ndarray]) -> np.ndarray:
    """Rows with the continuous joints (yaw) accumulated along the path, so consecutive rows never jump by 2 pi."""
    rows = [np.asarray(path[0], float)]
    for q in path[1:]:
        rows.append(rows[-1] + robot.difference(rows[-1], np.asarray(q, float)))
    return np.array(rows)


# ----------------------------------------------------------------------------------------------- the optimiser


class PathOptimiser:
    """Build once per robot (it shares the sphere model with the switch optimiser), then `solve` plans."""

    def __init__(
        self, robot: RobotModel, params: PathParams = PathParams(), collision_model: CollisionModel | None = None
    ):
        self.robot, self.params = robot, params
        self.model = collision_model if collision_model is not None else CollisionModel(robot)
        weights = np.ones(robot.nq)
        weights[:2], weights[2] = params.base_weight, params.yaw_weight
        self._weights = weights
        self._prismatic = prismatic_mask(robot)
        self._trust = np.where(self._prismatic, params.trust_translation, params.trust_rotation)
        self._step_length = np.where(self._prismatic, params.step_translation, params.step_rotation)
        self.clearance = FurnitureClearance(robot, params.margins, self.model.planar_geometries)
        self.rows = PathRows(self.model, weights, params.acceleration_weight)

    def solve(
        self,
        world: World,
        q_start: np.ndarray,
        keyframes: Sequence[Keyframe],
        guidance: Sequence[np.ndarray | None] | None = None,
        init: PathInit = PathInit.WAYPOINTS,
        held: Held | None = None,
        cache: PhaseCache | None = None,
        deadline: float | None = None,
        should_stop: StopCondition | None = None,
    ) -> PathResult:
        """Optimise every phase of a plan; `guidance[k]` holds configurations between the ends of phase k (the
        reachability graph's path; None: straight line); `held` is carried from the start. Every phase is verified
        with coal in its scene of switch_optimiser.phase_scenes. `cache` (see PhaseCache) reuses phases solved before;
        `deadline` (time.monotonic()) stops before a phase or round that would start after it; `should_stop` is asked
        at every IPOPT iteration and raises Cancelled once true (caching nothing)."""
        start_time = time.perf_counter()
        robot = self.robot
        try:
            init = PathInit(init)
        except ValueError:
            raise QueryError(
                f"path optimisation: init must be one of {[str(i) for i in PathInit]}, got {init!r}"
            ) from None
        q_start = np.asarray(q_start, float)
        if q_start.shape != (robot.nq,) or not np.all(np.isfinite(q_start)):
            raise QueryError(f"path optimisation: q_start must be {robot.nq} finite numbers, got {q_start.tolist()}")
        if not keyframes:
            raise QueryError("path optimisation: no keyframes (a plan needs at least one switch)")
        guidance = list(guidance) if guidance is not None else [None] * len(keyframes)
        if len(guidance) != len(keyframes):
            raise QueryError(f"path optimisation: {len(guidance)} guidance paths for {len(keyframes)} phases")
        checked = []
        for index, path_guidance in enumerate(guidance):
            if path_guidance is not None:
                path_guidance = np.atleast_2d(np.asarray(path_guidance, float))
                if path_guidance.shape[1] != robot.nq or not np.all(np.isfinite(path_guidance)):
                    raise QueryError(
                        f"path optimisation: guidance[{index}] must be rows of {robot.nq} finite numbers, "
                        f"got shape {path_guidance.shape}"
                    )
            checked.append(path_guidance)
        scenes = phase_scenes(world, keyframes, held)
        blocks, reports = [], []
        q_from = q_start
        failure, failed = None, None
        for index, keyframe in enumerate(keyframes):
            previous = keyframes[index - 1] if index > 0 else None
            checked_q = checked[index]
            key = (
                np.round(q_from, 9).tobytes(),
                previous,
                keyframe,
                None if checked_q is None else np.round(checked_q, 9).tobytes(),
                init,
            )
            if cache is not None and key in cache:
                Q, dt, report, failure = cache[key]
                report = dataclasses.replace(report, cached=True)
            else:
                if deadline is not None and time.monotonic() > deadline:
                    failure = f"phase {index} (-> {_describe(keyframe)}): the time budget ran out"
                    failed = index
                    break
                Q, dt, report, failure = self._solve_phase(
                    index, scenes[index], q_from, previous, keyframe, checked[index], init, deadline, should_stop
                )
                time_left = deadline is None or time.monotonic() < deadline
                if failure is not None and init == PathInit.WAYPOINTS and time_left:
                    # the graph's guidance can lead IPOPT into a corner a straight start avoids (measured: the drop
                    # into an open drawer in 5 of 100 generated table-clearing worlds); only this phase starts over
                    Q_line, dt_line, report_line, failure_line = self._solve_phase(
                        index, scenes[index], q_from, previous, keyframe, None, PathInit.LINEAR, deadline, should_stop
                    )
                    if failure_line is None:
                        status = f"{report_line.status} (straight start after: {failure})"
                        Q, dt, report, failure = Q_line, dt_line, dataclasses.replace(report_line, status=status), None
                if cache is not None:
                    cache[key] = PhaseOutcome(Q, dt, report, failure)
            blocks.append((Q, dt))
            reports.append(report)
            if failure is not None:
                failed = index
                break
            q_from = Q[-1]
        # the budget may run out before the first phase: then there is nothing to show
        trajectory = self._assemble(blocks, scenes) if blocks else None
        if failure is not None:
            return PathResult(
                False, failure, trajectory, tuple(reports), None, time.perf_counter() - start_time, failed
            )
        # every phase passed the same check in its own scene (the switch samples stand still at a keyframe, which
        # level 2 checked in both scenes)
        return PathResult(
            True, "", trajectory, tuple(reports), Verification(True, None, [], None), time.perf_counter() - start_time
        )

    # ----- one phase --------------------------------------------------------------------------------------
    def _solve_phase(
        self,
        index: int,
        scene: PhaseScene,
        q_from: np.ndarray,
        previous: Keyframe | None,
        keyframe: Keyframe,
        guidance: np.ndarray | None,
        init: PathInit,
        deadline: float | None,
        should_stop: StopCondition | None,
    ):
        """The phase's path (T+1) x nq, its step time and report, and why it failed (None when it did not)."""
        robot, params = self.robot, self.params
        held = scene.held
        drawer_phase = held is not None and held.kind == "drawer"
        via = [] if guidance is None or drawer_phase else list(guidance)
        passage = ""
        if init == PathInit.WAYPOINTS and not drawer_phase:
            via, passage = self._repaired(scene, q_from, via, keyframe.q)
        q_to = unwrap_path(robot, [q_from] + via + [keyframe.q])[-1]  # the guidance decides which way the yaw turns
        spheres = self.model.sphere_set(scene.gripper(robot), None if drawer_phase else held)
        # a held drawer moves on its axis instead: no approach or retreat lines
        retreat = previous.retreat_W if previous is not None and not drawer_phase else None
        approach = None if drawer_phase else keyframe.approach_W
        if drawer_phase:
            guess = self._drawer_guess(q_from, q_to, params.steps)
        else:
            guess = self._guess(q_from, q_to, retreat, approach, via, init)
        T = len(guess) - 1
        dt = max(
            params.time_slack * float(np.max(np.abs(np.diff(guess, axis=0)) / robot.velocity_limits)),
            params.min_step_time,
        )
        obstacles = self.model.obstacles_near(
            scene.world, guess[:, :2], params.reach_radius, held.bodies if held is not None else ()
        )
        margins = pair_margins(spheres, obstacles, scene.world, params.margins, params.step_slack)
        lines = self._lines(spheres, obstacles, margins, q_from, q_to, retreat, approach, T)
        drawer = None
        if drawer_phase:
            X_from, X_to = robot.frame_pose(q_from), robot.frame_pose(q_to)
            drawer = DrawerMotion(
                X_from[:3, 3],
                X_to[:3, 3],
                X_from[:3, :3],
                params.drawer_line_tolerance,
                0.1 * params.orientation_tolerance,
            )
        phase = Phase(
            q_from,
            q_to,
            T,
            dt,
            spheres,
            obstacles,
            self._near_pairs(spheres, obstacles, guess, range(T + 1), lines),
            {},
            lines,
            drawer,
            margins,
            pair_margins(spheres, obstacles, scene.world, params.margins),
        )
        checker = self.clearance.checker(scene)
        gripper = scene.gripper(robot)
        where = f"phase {index} (-> {_describe(keyframe)})" + (f" [{passage}]" if passage else "")
        if params.accept_valid_guess and self._acceptable(phase, guess, scene, checker):
            return PhaseOutcome(guess, dt, PhaseReport(index, dt, 0.0, 0, 0, "guess accepted", T))
        trust_region = self._trust * (params.linear_trust_factor if init == PathInit.LINEAR else 1.0)
        lower, upper, trust = (np.tile(v, T - 1) for v in (robot.lower, robot.upper, trust_region))
        x0 = guess[1:-1].ravel()
        seconds = 0.0
        path, report = guess, PhaseReport(index, dt, 0.0, 0, 0, "not solved", T)
        hits: list[tuple[int, float]] = []
        for round_index in range(params.max_rounds):
            budget = params.max_cpu_time if deadline is None else min(params.max_cpu_time, deadline - time.monotonic())
            if budget <= 0:
                return PhaseOutcome(path, dt, report, f"{where}: the time budget ran out after {round_index} rounds")
            X, program, objective, derivatives = self.rows.program(phase)
            solution = program.solve(
                objective,
                x0,
                np.maximum(lower, x0 - trust),
                np.minimum(upper, x0 + trust),
                max_cpu_time=budget,
                hessian=params.hessian,
                tolerance=params.constraint_tolerance,
                max_iter=params.max_iterations,
                warm=init == PathInit.WAYPOINTS,
                should_stop=should_stop,
                derivatives=derivatives,
            )
            seconds += solution.seconds
            path = np.vstack([q_from, solution.x.reshape(T - 1, robot.nq), q_to])
            report = PhaseReport(index, dt, seconds, round_index + 1, program.num_constraints, solution.status, T)
            if not solution.success:
                return PhaseOutcome(
                    path,
                    dt,
                    report,
                    (f"{where}: IPOPT {solution.status}, constraint violation {solution.violation:.2g}"),
                )
            hits = _colliding_points(self.clearance, scene, checker, path, every=True)
            if not hits:
                return PhaseOutcome(path, dt, report)
            if not self._refine(phase, path, hits):
                k, s = hits[0]
                pairs = checker.colliding_pairs(path[k] + s * (path[min(k + 1, T)] - path[k]), gripper)
                return PhaseOutcome(
                    path,
                    dt,
                    report,
                    (f"{where}: coal finds {pairs[:3]} at t = {(k + s) * dt:.2f} s that the sphere model does not see"),
                )
            x0 = solution.x
        k, s = hits[0]
        pairs = checker.colliding_pairs(path[k] + s * (path[min(k + 1, T)] - path[k]), gripper)
        return PhaseOutcome(
            path,
            dt,
            report,
            (
                f"{where}: still colliding after {params.max_rounds} active-set rounds "
                f"({pairs[:3]} at t = {(k + s) * dt:.2f} s)"
            ),
        )

    def _acceptable(self, phase: Phase, path: np.ndarray, scene: PhaseScene, checker) -> bool:
        """Whether a path already meets the constraints of the phase NLP: joint limits, every sphere-obstacle pair
        (not only the active ones) at least its margin apart at every step, the palm on its approach and
        retreat lines and on the drawer's axis (the velocity limits hold by the choice of dt); and coal finds it
        free between the steps too."""
        robot = self.robot
        finite = np.isfinite(robot.lower)
        if np.any(path[:, finite] < robot.lower[finite] - 1e-9) or np.any(path[:, finite] > robot.upper[finite] + 1e-9):
            return False
        along = clearances_along(phase.spheres, phase.obstacles, path)
        for t in range(1, phase.steps):
            apart = along[t] >= phase.kept
            for line in phase.lines:
                if t in line.steps:
                    for j, i in line.excluded:
                        apart[j, i] = True
            if not apart.all():
                return False
        for line in phase.lines:
            if not line.distance:
                continue
            basis = perpendicular_basis(line.direction)
            for t in line.steps:
                X = robot.frame_pose(path[t])
                offset = X[:3, 3] - line.origin
                if (
                    np.any(np.abs(basis @ offset) > line.tolerance)
                    or X[:3, 2] @ line.palm_z < math.cos(line.angle)
                    or offset @ line.direction < (line.distance if t == line.far_step else 0.0) - 1e-9
                ):
                    return False
        if phase.drawer is not None:
            drawer = phase.drawer
            direction, length = axis_of(drawer)
            for q in path[1:-1]:
                X = robot.frame_pose(q)
                offset = X[:3, 3] - drawer.start
                along = offset @ direction
                off_axis = np.linalg.norm(offset - along * direction)
                if (
                    off_axis > drawer.tolerance
                    or not -1e-9 <= along <= length + 1e-9
                    or np.linalg.norm(pin_log3(drawer.R_WE.T @ X[:3, :3])) > drawer.angle
                ):
                    return False
        return not _colliding_points(self.clearance, scene, checker, path, every=False)

    def _repaired(
        self, scene: PhaseScene, q_from: np.ndarray, via: list[np.ndarray], q_to: np.ndarray
    ) -> tuple[list[np.ndarray], str]:
        """The guidance shortcut (FloorMap.shortcut: the graph's path runs between IK solutions for the bare
        end-effector points, which may stand on another side of a table than the keyframes do, so this drops the
        detour to the graph's ends and the graph's zig-zags but keeps its way around furniture); where the base
        still cannot drive straight from one row to the next (the graph's path ends on another side of the
        furniture than the keyframe), a grid route around the furniture instead, if there is one. Also a note
        naming the passage when no grid route keeps the base margin (for the failure message, should the NLP not
        find a way either)."""
        floor = FloorMap(
            self.model, scene.world, scene.held.bodies if scene.held is not None else (), self.params.margins.base
        )
        via = floor.shortcut(q_from, via, q_to)
        rows = [q_from] + via + [q_to]
        if all(floor.free(a, b) for a, b in zip(rows[:-1], rows[1:])):
            # the graph's way round may be the long way (sorting seed 13: 3.59 m where 2.63 m did): when it is more
            # than a step longer than the straight drive, a grid route shorter by more than a step is taken
            if _base_length(rows) < _base_length([q_from, q_to]) + DETOUR:
                return via, ""
            route = floor.route(q_from, q_to)
            if route is not None and _base_length([q_from, *route, q_to]) < _base_length(rows) - DETOUR:
                return route, ""
            return via, ""
        route = floor.route(q_from, q_to)
        if route is not None:
            return route, ""
        bodies = floor.narrow_passage(q_from, q_to)
        where = f"between {', '.join(repr(b) for b in bodies)}" if bodies else "(the base does not fit through at all)"
        return via, (
            f"the floor map has no route from base {np.round(q_from[:2], 2).tolist()} to "
            f"{np.round(q_to[:2], 2).tolist()} that keeps the base margin {self.params.margins.base} m: "
            f"the passage {where} is too narrow"
        )

    def _refine(self, phase: Phase, path: np.ndarray, hits: list[tuple[int, float]]) -> bool:
        """Adds the pairs near the solution at every step and at the colliding points between steps; False when
        nothing new was added (coal sees a collision the spheres cannot)."""
        added = False
        T = phase.steps
        inner = range(1, T)
        for t, more in zip(inner, self._near_pairs(phase.spheres, phase.obstacles, path[1:T], inner, phase.lines)):
            if not more <= phase.step_pairs[t]:
                phase.step_pairs[t] |= more
                added = True
        point_set: set[tuple[int, float]] = set()
        for k, s in hits:
            if (k == 0 and s == 0.0) or (k == T - 1 and s == 1.0):
                continue  # a fixed end collides: no variable to move
            # the solution moves the cut to the next segment otherwise (a base rounding a table corner): the
            # neighbouring segments' midpoints are held too
            point_set.add((k, s))
            point_set.update((j, 0.5) for j in range(max(k - 2, 0), min(k + 3, T)))
        points = sorted(point_set)
        between = np.array([path[k] + s * (path[k + 1] - path[k]) for k, s in points]).reshape(-1, self.robot.nq)
        # a point inside a switch's window keeps the window's allowed contacts
        nearest_steps = [k if s < 0.5 else k + 1 for k, s in points]
        for (k, s), more in zip(
            points, self._near_pairs(phase.spheres, phase.obstacles, between, nearest_steps, phase.lines)
        ):
            known = phase.between.setdefault((k, s), set())
            if not more <= known:
                known |= more
                added = True
        return added

    def _guess(
        self,
        q_from: np.ndarray,
        q_to: np.ndarray,
        retreat: np.ndarray | None,
        approach: np.ndarray | None,
        via: list[np.ndarray],
        init: PathInit,
    ) -> np.ndarray:
        """(T+1) x nq initial path: 'linear' the straight line; 'waypoints' out along the retreat line, through the
        guidance (resampled by time), in along the approach line. T from the path's length (see PathParams)."""
        robot, params = self.robot, self.params
        window, d = params.window_steps, params.approach_distance
        if init == PathInit.LINEAR:
            return robot.interpolate(
                q_from, q_to, self._step_count(np.vstack([q_from, q_to]), params.steps, params.max_steps)
            )
        q_after = displaced_configuration(robot, q_from, d * retreat) if retreat is not None else q_from
        q_before = displaced_configuration(robot, q_to, -d * approach) if approach is not None else q_to
        start_steps = window if retreat is not None else 0
        end_steps = window if approach is not None else 0
        middle = unwrap_path(robot, [q_after] + via + [q_before])
        middle[-1] = q_to + robot.difference(q_to, q_before)  # the same turn as q_to's unwrapping
        middle_steps = self._step_count(
            middle, max(params.steps - start_steps - end_steps, 2), params.max_steps - start_steps - end_steps
        )
        middle = resample_by_time(robot, middle, middle_steps)
        parts = [robot.interpolate(q_from, middle[0], start_steps)[:-1]] if start_steps else []
        parts.append(middle)
        if end_steps:
            parts.append(robot.interpolate(middle[-1], q_to, end_steps)[1:])
        guess = np.vstack(parts)
        guess[0], guess[-1] = q_from, q_to
        return guess

    def _drawer_guess(self, q_from: np.ndarray, q_to: np.ndarray, T: int) -> np.ndarray:
        """The hand on the straight line from its start to its end, orientation kept, each step solved from the
        last (the graph's path knows nothing of the drawer)."""
        robot = self.robot
        X_from, X_to = robot.frame_pose(q_from), robot.frame_pose(q_to)
        rows = [q_from]
        for t in range(1, T):
            X = X_from.copy()
            X[:3, 3] += (t / T) * (X_to[:3, 3] - X_from[:3, 3])
            rows.append(pose_configuration(robot, rows[-1], X, iterations=20))
        rows.append(q_to)
        return unwrap_path(robot, rows)

    def _step_count(self, polyline: np.ndarray, fewest: int, most: int) -> int:
        """Steps for a polyline: one per step_translation / step_rotation its longest-moving joint travels."""
        length = np.sum(np.abs(np.diff(polyline, axis=0)), axis=0)
        return int(np.clip(math.ceil(float(np.max(length / self._step_length))), fewest, most))

    def _lines(
        self,
        spheres: SphereSet,
        obstacles: Sequence[Obstacle],
        margins: np.ndarray,
        q_from: np.ndarray,
        q_to: np.ndarray,
        retreat: np.ndarray | None,
        approach: np.ndarray | None,
        T: int,
    ) -> list[Line]:
        """The retreat window after the start switch and the approach window before the end switch. Hand and held
        pairs nearer than their margin at a switch (fingers around the object, the object on its support, the
        fingers at a knob) are free in its window: the line keeps that motion straight instead; the keyframe keeps
        every other pair apart by the same margins."""
        params = self.params
        window = params.window_steps
        lines = []
        # (window steps, the step farthest from the switch, the switch configuration, direction away from it)
        for steps, far, q_end, direction in (
            (range(1, window + 1), window, q_from, retreat),
            (range(T - window, T), T - window, q_to, None if approach is None else -approach),
        ):
            # contact by design: only the hand and what it holds come near things at a switch
            touching = (clearances(spheres, obstacles, q_end) < margins) & np.isin(spheres.kinds, ("hand", "held"))
            in_contact = np.nonzero(touching)
            X_end = self.robot.frame_pose(q_end)
            lines.append(
                Line(
                    tuple(steps),
                    far,
                    X_end[:3, 3],
                    direction if direction is not None else np.zeros(3),
                    params.approach_distance if direction is not None else 0.0,
                    X_end[:3, 2],
                    params.line_tolerance,
                    params.orientation_tolerance,
                    frozenset((int(j), int(i)) for j, i in zip(*in_contact)),
                )
            )
        return lines

    def _near_pairs(
        self,
        spheres: SphereSet,
        obstacles: Sequence[Obstacle],
        configurations: np.ndarray,
        steps: Sequence[int],
        lines: list[Line],
    ) -> list[set[tuple[int, int]]]:
        """For each configuration, the pairs nearer than the activation distance, less those the lines of its step
        exempt."""
        near = clearances_along(spheres, obstacles, configurations) < self.params.activation_distance
        found = []
        for step, close in zip(steps, near):
            pairs = {(int(j), int(i)) for j, i in zip(*np.nonzero(close))}
            for line in lines:
                if step in line.steps:
                    pairs -= line.excluded
            found.append(pairs)
        return found

    # ----- the trajectory ---------------------------------------------------------------------------------
    def _assemble(self, blocks: list[tuple[np.ndarray, float]], scenes: Sequence[PhaseScene]) -> Trajectory:
        """Phases back to back; after each switch the robot stands still for switch_duration while the gripper
        command changes (that sample belongs to the next phase)."""
        config = self.robot.config
        command = [config.gripper_closed if scene.held is not None else config.gripper_open for scene in scenes]
        times, rows, gripper, phase = [0.0], [blocks[0][0][0]], [command[0]], [0]
        for index, (path, dt) in enumerate(blocks):
            for q in path[1:]:
                times.append(times[-1] + dt)
                rows.append(q)
                gripper.append(command[index])
                phase.append(index)
            if index + 1 < len(scenes):
                times.append(
                    times[-1] + self.params.switch_duration
                    if self.params.switch_duration > 0
                    else times[-1] + self.params.min_step_time
                )
                rows.append(path[-1])
                gripper.append(command[index + 1])
                phase.append(index + 1)
        return Trajectory(np.array(times), np.array(rows), np.array(gripper), np.array(phase, dtype=int))


def _describe(keyframe: Keyframe) -> str:
    switch = keyframe.switch
    return f"{switch.kind} {switch.object}" + (f" -> {switch.target}" if switch.target else "")
