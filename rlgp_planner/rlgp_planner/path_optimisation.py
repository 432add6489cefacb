"""LGP level 3: full-path optimisation between keyframes (paper Alg. 1, PathOptimization), and its exact check.

Phase k runs from keyframe k-1 (the start configuration for k = 0) to keyframe k; both ends are fixed (the switch
constraints hold there). Each phase is one CasADi/IPOPT NLP over q_1 .. q_{T-1} at a fixed step time dt:

    min  sum_t |q_{t+1} - q_t|_W^2 / dt + w_acc sum_t |q_{t+1} - 2 q_t + q_{t-1}|_W^2 / dt^3   (W: base weighted)
    s.t. joint limits, |q_{t+1} - q_t| <= v_max dt,
         sd(sphere centre, obstacle) - radius >= margin for the active sphere-obstacle pairs,
         near a switch the palm on its approach / retreat line (a grasp is entered along the palm axis, a placed
         object is lowered onto its support, a released hand backs out); a held drawer keeps the palm on its axis.

The active set holds the pairs nearer than `activation_distance` somewhere along the initial guess; when the exact
coal check of the solution finds a collision, pairs near the solution are added and the phase is solved again.
The initial guess is either the reachability graph's joint-space path ('waypoints', the paper's getWaypoints)
resampled evenly in the time it takes at the velocity limits, or the straight line between the keyframes
('linear', the RHH-LGP-style baseline).
dt follows from the guess and the velocity limits, so |dq| <= v_max dt is satisfiable by the guess itself.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import casadi as ca
import numpy as np

from rlgp_reachability_srv.errors import QueryError
from rlgp_reachability_srv.robot_model import RobotModel
from rlgp_reachability_srv.world import World

from .keyframes import (CollisionModel, Held, Keyframe, NlpProgram, Obstacle, PairRules, PhaseScene, SphereSet,
                        active_pairs, clearances, collision_rows, displaced_configuration, is_prismatic, obstacles_near,
                        phase_scenes)
from .trajectory import Trajectory

INITIALISATIONS = ("waypoints", "linear")


@dataclass(frozen=True)
class PathParams:
    steps: int = 20                    # T per phase
    window_steps: int = 4              # steps on the approach / retreat line at each switch
    approach_distance: float = 0.1     # m the palm travels on that line
    line_tolerance: float = 0.005      # m, palm distance from the line
    drawer_line_tolerance: float = 0.002  # m, palm distance from the drawer axis (the drawer has 5 mm play)
    orientation_tolerance: float = 0.1    # rad, palm z on an approach line; 0.1 x this for a held drawer
    collision_margin: float = 0.01     # m, sphere surface to obstacle
    activation_distance: float = 0.2   # m (the trust region keeps a round within 0.15 m of where pairs were taken)
    trust_translation: float = 0.15    # m a prismatic joint may move away from the guess (or the last round's answer)
    trust_rotation: float = 0.3        # rad, the same for revolute joints: the solution stays where the active set
                                       # was taken, instead of cutting corners through obstacles it does not see
    reach_radius: float = 1.5          # m, obstacles farther from every guess base position are left out
    base_weight: float = 4.0           # smoothness weight of base x, y (the arm moves before the base does)
    yaw_weight: float = 1.0
    acceleration_weight: float = 0.5
    time_slack: float = 1.5            # dt = time_slack x the least dt at which the guess keeps the velocity limits
    min_step_time: float = 0.05        # s
    switch_duration: float = 1.0       # s the robot stands still while the gripper closes or opens
    max_cpu_time: float = 20.0         # s per IPOPT call
    max_rounds: int = 3
    constraint_tolerance: float = 1e-4
    hessian: str = "exact"
    position_resolution: float = 0.01  # m, verification step of prismatic joints
    angle_resolution: float = 0.02     # rad, verification step of revolute joints
    contact_tolerance: float = 1e-3    # m, interpenetration coal accepts as touching

    def __post_init__(self) -> None:
        if not (isinstance(self.steps, int) and self.steps >= 4):
            raise QueryError(f"PathParams.steps must be an integer >= 4, got {self.steps!r}")
        if not (isinstance(self.window_steps, int) and 1 <= self.window_steps <= (self.steps - 2) // 2):
            raise QueryError(f"PathParams.window_steps must be an integer in 1 .. (steps - 2) / 2 = "
                             f"{(self.steps - 2) // 2}, got {self.window_steps!r}")
        for name in ("approach_distance", "line_tolerance", "drawer_line_tolerance", "orientation_tolerance",
                     "activation_distance", "trust_translation", "trust_rotation", "reach_radius", "time_slack",
                     "min_step_time", "max_cpu_time",
                     "constraint_tolerance", "position_resolution", "angle_resolution"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise QueryError(f"PathParams.{name} must be a finite number > 0, got {value!r}")
        for name in ("collision_margin", "base_weight", "yaw_weight", "acceleration_weight", "switch_duration",
                     "contact_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise QueryError(f"PathParams.{name} must be a finite number >= 0, got {value!r}")
        if self.time_slack < 1.0:
            raise QueryError(f"PathParams.time_slack must be >= 1 (the guess must keep the velocity limits), got "
                             f"{self.time_slack}")
        if self.max_rounds < 1:
            raise QueryError(f"PathParams.max_rounds must be >= 1, got {self.max_rounds}")
        if self.hessian not in ("exact", "limited-memory"):
            raise QueryError(f"PathParams.hessian must be 'exact' or 'limited-memory', got {self.hessian!r}")


class Verification(NamedTuple):
    ok: bool
    time: float | None                 # first colliding time stamp (s), None when free
    pairs: list[tuple[str, str]]       # colliding geometry names there
    phase: int | None


@dataclass(frozen=True)
class PhaseReport:
    index: int
    step_time: float
    seconds: float           # IPOPT time over all rounds
    rounds: int
    constraints: int         # rows of the last NLP
    status: str


@dataclass(frozen=True, eq=False)
class PathResult:
    success: bool
    reason: str
    trajectory: Trajectory | None     # on failure: the phases up to the failing one, for inspection
    phases: tuple[PhaseReport, ...]
    verification: Verification | None
    seconds: float


# ----------------------------------------------------------------------------------------------- verification

def prismatic_mask(robot: RobotModel) -> np.ndarray:
    """Which planning joints are prismatic (their resolution is in metres, the others' in radians)."""
    return np.array([is_prismatic(robot, name) for name in robot.joint_names])


def verify_trajectory(robot: RobotModel, scenes: Sequence[PhaseScene], trajectory: Trajectory,
                      position_resolution: float = 0.01, angle_resolution: float = 0.02,
                      contact_tolerance: float = 1e-3) -> Verification:
    """Exact coal check of the whole motion: between samples, configurations are interpolated so that no prismatic
    joint moves more than position_resolution (m) and no revolute joint more than angle_resolution (rad) between
    checks. The motion into sample k is checked in scenes[phase_index[k]]: that phase's world (objects where they
    are then) with its held object attached and the fingers at its gripper value."""
    if trajectory.q.shape[1] != robot.nq:
        raise QueryError(f"verify_trajectory: the trajectory has {trajectory.q.shape[1]} joints, robot "
                         f"{robot.config.name} has {robot.nq}")
    if trajectory.num_phases > len(scenes):
        raise QueryError(f"verify_trajectory: the trajectory has phases 0 .. {trajectory.num_phases - 1} but only "
                         f"{len(scenes)} scenes were given (one per phase)")
    for name, value in (("position_resolution", position_resolution), ("angle_resolution", angle_resolution)):
        if not (math.isfinite(value) and value > 0):
            raise QueryError(f"verify_trajectory: {name} must be a number > 0, got {value!r}")
    resolution = np.where(prismatic_mask(robot), position_resolution, angle_resolution)
    checkers: dict[int, object] = {}

    def colliding(phase: int, q: np.ndarray) -> list[tuple[str, str]]:
        if phase not in checkers:
            checkers[phase] = scenes[phase].checker(robot, contact_tolerance)
        return checkers[phase].colliding_pairs(q, scenes[phase].gripper(robot))

    times, q, phases = trajectory.times, trajectory.q, trajectory.phase_index
    pairs = colliding(int(phases[0]), q[0])
    if pairs:
        return Verification(False, float(times[0]), pairs, int(phases[0]))
    for k in range(len(times) - 1):
        phase = int(phases[k + 1])
        delta = robot.difference(q[k], q[k + 1])
        count = max(1, int(math.ceil(float(np.max(np.abs(delta) / resolution)))))
        for j in range(1, count + 1):
            s = j / count
            pairs = colliding(phase, q[k] + s * delta)
            if pairs:
                return Verification(False, float(times[k] + s * (times[k + 1] - times[k])), pairs, phase)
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

@dataclass(frozen=True)
class _Line:
    """The palm stays within `tolerance` of the line through `origin` along `direction` at the given steps, at
    least `distance` out at `far_step`, with its z axis within `angle` of `palm_z`."""
    steps: tuple[int, ...]
    far_step: int
    origin: np.ndarray
    direction: np.ndarray
    distance: float
    palm_z: np.ndarray
    tolerance: float
    angle: float
    excluded: frozenset[tuple[int, int]]   # (obstacle, sphere) pairs in contact at the switch: free on the line


@dataclass(frozen=True)
class _DrawerMotion:
    """A held drawer: the palm on the segment start -> end, orientation fixed."""
    start: np.ndarray
    end: np.ndarray
    R_WE: np.ndarray
    tolerance: float
    angle: float


class PathOptimiser:
    """Build once per robot (it shares the sphere model with the switch optimiser), then `solve` plans."""

    def __init__(self, robot: RobotModel, params: PathParams = PathParams(),
                 collision_model: CollisionModel | None = None):
        self.robot, self.params = robot, params
        self.model = collision_model if collision_model is not None else CollisionModel(robot)
        weights = np.ones(robot.nq)
        weights[:2], weights[2] = params.base_weight, params.yaw_weight
        self._weights = weights
        self._trust = np.where(prismatic_mask(robot), params.trust_translation, params.trust_rotation)

    def solve(self, world: World, q_start: np.ndarray, keyframes: Sequence[Keyframe],
              guidance: Sequence[np.ndarray | None] | None = None, init: str = "waypoints",
              held: Held | None = None) -> PathResult:
        """Optimise every phase of a plan; `guidance[k]` holds configurations between the ends of phase k (the
        reachability graph's path; None: straight line); `held` is carried from the start. The result's
        trajectory is verified with coal in the scenes of keyframes.phase_scenes."""
        start_time = time.perf_counter()
        robot, params = self.robot, self.params
        if init not in INITIALISATIONS:
            raise QueryError(f"path optimisation: init must be one of {INITIALISATIONS}, got {init!r}")
        q_start = np.asarray(q_start, float)
        if q_start.shape != (robot.nq,) or not np.all(np.isfinite(q_start)):
            raise QueryError(f"path optimisation: q_start must be {robot.nq} finite numbers, got {q_start.tolist()}")
        if not keyframes:
            raise QueryError("path optimisation: no keyframes (a plan needs at least one switch)")
        guidance = list(guidance) if guidance is not None else [None] * len(keyframes)
        if len(guidance) != len(keyframes):
            raise QueryError(f"path optimisation: {len(guidance)} guidance paths for {len(keyframes)} phases")
        scenes = phase_scenes(world, keyframes, held)
        blocks, reports = [], []
        q_from = q_start
        failure = ""
        for index, keyframe in enumerate(keyframes):
            previous = keyframes[index - 1] if index > 0 else None
            path_guidance = guidance[index]
            if path_guidance is not None:
                path_guidance = np.atleast_2d(np.asarray(path_guidance, float))
                if path_guidance.shape[1] != robot.nq or not np.all(np.isfinite(path_guidance)):
                    raise QueryError(f"path optimisation: guidance[{index}] must be rows of {robot.nq} finite numbers, "
                                     f"got shape {path_guidance.shape}")
            Q, dt, report, failure = self._solve_phase(index, scenes[index], q_from, previous, keyframe,
                                                      path_guidance, init)
            blocks.append((Q, dt))
            reports.append(report)
            if failure:
                break
            q_from = Q[-1]
        trajectory = self._assemble(blocks, scenes)
        if failure:
            return PathResult(False, failure, trajectory, tuple(reports), None, time.perf_counter() - start_time)
        verification = verify_trajectory(robot, scenes, trajectory, params.position_resolution,
                                         params.angle_resolution, params.contact_tolerance)
        reason = "" if verification.ok else (f"the trajectory collides at t = {verification.time:.2f} s (phase "
                                             f"{verification.phase}): {verification.pairs[:3]}")
        return PathResult(verification.ok, reason, trajectory, tuple(reports), verification,
                          time.perf_counter() - start_time)

    # ----- one phase --------------------------------------------------------------------------------------
    def _solve_phase(self, index: int, scene: PhaseScene, q_from: np.ndarray, previous: Keyframe | None,
                     keyframe: Keyframe, guidance: np.ndarray | None, init: str):
        """(path (T+1) x nq, dt, report, failure reason or "")."""
        robot, params = self.robot, self.params
        T = params.steps
        held = scene.held
        drawer_phase = held is not None and held.kind == "drawer"
        via = [] if guidance is None else list(guidance)
        q_to = unwrap_path(robot, [q_from] + via + [keyframe.q])[-1]  # the guidance decides which way the yaw turns
        spheres = self.model.sphere_set(scene.gripper(robot), None if drawer_phase else held)
        # a held drawer moves on its axis instead: no approach or retreat lines
        retreat = previous.retreat_W if previous is not None and not drawer_phase else None
        approach = None if drawer_phase else keyframe.approach_W
        guess = self._guess(q_from, q_to, retreat, approach, via, init)
        dt = max(params.time_slack * float(np.max(np.abs(np.diff(guess, axis=0)) / robot.velocity_limits)),
                 params.min_step_time)
        obstacles = obstacles_near(scene.world, guess[:, :2], params.reach_radius,
                                   held.bodies if held is not None else ())
        lines = self._lines(spheres, obstacles, q_from, q_to, retreat, approach)
        drawer = None
        if drawer_phase:
            X_from, X_to = robot.frame_pose(q_from), robot.frame_pose(q_to)
            drawer = _DrawerMotion(X_from[:3, 3], X_to[:3, 3], X_from[:3, :3], params.drawer_line_tolerance,
                                   0.1 * params.orientation_tolerance)
        step_pairs = [self._near_pairs(spheres, obstacles, guess[t], t, lines) for t in range(T + 1)]

        X = ca.MX.sym("q", robot.nq, T - 1)
        Q = ca.horzcat(ca.DM(q_from), X, ca.DM(q_to))
        objective = self._smoothness(Q, dt)
        lower, upper, trust = (np.tile(v, T - 1) for v in (robot.lower, robot.upper, self._trust))
        x0 = guess[1:-1].ravel()
        seconds = 0.0
        where = f"phase {index} (-> {_describe(keyframe)})"
        for round_index in range(params.max_rounds):
            program = self._program(X, Q, dt, spheres, obstacles, step_pairs, lines, drawer)
            solution = program.solve(objective, x0, np.maximum(lower, x0 - trust), np.minimum(upper, x0 + trust),
                                     max_cpu_time=params.max_cpu_time, hessian=params.hessian,
                                     tolerance=params.constraint_tolerance)
            seconds += solution.seconds
            path = np.vstack([q_from, solution.x.reshape(T - 1, robot.nq), q_to])
            report = PhaseReport(index, dt, seconds, round_index + 1, program.num_constraints, solution.status)
            if not solution.success:
                return path, dt, report, (f"{where}: IPOPT {solution.status}, constraint violation "
                                          f"{solution.violation:.2g}")
            phase_only = Trajectory(dt * np.arange(T + 1), path, np.zeros(T + 1), np.zeros(T + 1, int))
            verification = verify_trajectory(robot, [scene], phase_only, params.position_resolution,
                                             params.angle_resolution, params.contact_tolerance)
            if verification.ok:
                return path, dt, report, ""
            added = False
            for t in range(1, T):
                more = self._near_pairs(spheres, obstacles, path[t], t, lines)
                if not more <= step_pairs[t]:
                    step_pairs[t] |= more
                    added = True
            if not added:
                return path, dt, report, (f"{where}: coal finds {verification.pairs[:3]} at t = "
                                          f"{verification.time:.2f} s that the sphere model does not see")
            x0 = solution.x
        return path, dt, report, (f"{where}: still colliding after {params.max_rounds} active-set rounds "
                                  f"({verification.pairs[:3]} at t = {verification.time:.2f} s)")

    def _guess(self, q_from: np.ndarray, q_to: np.ndarray, retreat: np.ndarray | None, approach: np.ndarray | None,
               via: list[np.ndarray], init: str) -> np.ndarray:
        """(T+1) x nq initial path: 'linear' the straight line; 'waypoints' out along the retreat line, through the
        guidance (resampled by time), in along the approach line."""
        robot, params = self.robot, self.params
        T, window, d = params.steps, params.window_steps, params.approach_distance
        if init == "linear":
            return robot.interpolate(q_from, q_to, T)
        q_after = displaced_configuration(robot, q_from, d * retreat) if retreat is not None else q_from
        q_before = displaced_configuration(robot, q_to, -d * approach) if approach is not None else q_to
        start_steps = window if retreat is not None else 0
        end_steps = window if approach is not None else 0
        middle = unwrap_path(robot, [q_after] + via + [q_before])
        middle[-1] = q_to + robot.difference(q_to, q_before)  # the same turn as q_to's unwrapping
        middle = resample_by_time(robot, middle, T - start_steps - end_steps)
        parts = [robot.interpolate(q_from, middle[0], start_steps)[:-1]] if start_steps else []
        parts.append(middle)
        if end_steps:
            parts.append(robot.interpolate(middle[-1], q_to, end_steps)[1:])
        guess = np.vstack(parts)
        guess[0], guess[-1] = q_from, q_to
        return guess

    def _lines(self, spheres: SphereSet, obstacles: Sequence[Obstacle], q_from: np.ndarray, q_to: np.ndarray,
               retreat: np.ndarray | None, approach: np.ndarray | None) -> list[_Line]:
        """The retreat window after the start switch and the approach window before the end switch. Pairs in
        contact at a switch (fingers around the object, the object on its support) are free in its window: the
        line keeps that motion straight instead."""
        params = self.params
        T, window = params.steps, params.window_steps
        lines = []
        # (window steps, the step farthest from the switch, the switch configuration, direction away from it)
        for steps, far, q_end, direction in ((range(1, window + 1), window, q_from, retreat),
                                             (range(T - window, T), T - window, q_to,
                                              None if approach is None else -approach)):
            in_contact = np.nonzero(clearances(spheres, obstacles, q_end) < params.collision_margin)
            X_end = self.robot.frame_pose(q_end)
            lines.append(_Line(tuple(steps), far, X_end[:3, 3],
                               direction if direction is not None else np.zeros(3),
                               params.approach_distance if direction is not None else 0.0, X_end[:3, 2],
                               params.line_tolerance, params.orientation_tolerance,
                               frozenset((int(j), int(i)) for j, i in zip(*in_contact))))
        return lines

    def _near_pairs(self, spheres: SphereSet, obstacles: Sequence[Obstacle], q: np.ndarray, step: int,
                    lines: list[_Line]) -> set[tuple[int, int]]:
        pairs = active_pairs(spheres, obstacles, [q], self.params.activation_distance, PairRules())
        for line in lines:
            if step in line.steps:
                pairs -= line.excluded
        return pairs

    def _smoothness(self, Q: ca.MX, dt: float) -> ca.MX:
        weights = ca.DM(self._weights)
        velocity = Q[:, 1:] - Q[:, :-1]
        acceleration = Q[:, 2:] - 2 * Q[:, 1:-1] + Q[:, :-2]
        return (ca.sum2(ca.sum1(weights * velocity ** 2)) / dt
                + self.params.acceleration_weight * ca.sum2(ca.sum1(weights * acceleration ** 2)) / dt ** 3)

    def _program(self, X: ca.MX, Q: ca.MX, dt: float, spheres: SphereSet, obstacles, step_pairs,
                 lines: list[_Line], drawer: _DrawerMotion | None) -> NlpProgram:
        """Velocity limits on the MX path; each step's collision and line rows as one small SX function of q_t, so
        CasADi differentiates 8-variable functions instead of one expression graph over the whole path."""
        robot, params = self.robot, self.params
        T = params.steps
        program = NlpProgram(ca.vec(X))
        step_limit = robot.velocity_limits * dt
        for t in range(T):
            program.constrain(Q[:, t + 1] - Q[:, t], -step_limit, step_limit)
        for t in range(1, T):
            q = ca.SX.sym("q", robot.nq)
            rows = NlpProgram(q)
            rows.constrain(collision_rows(spheres, obstacles, spheres.centres(q), step_pairs[t]),
                           params.collision_margin, np.inf)
            for line in lines:
                if line.distance and t in line.steps:
                    self._line_rows(rows, q, line, t)
            if drawer is not None:
                self._drawer_rows(rows, q, drawer)
            expression, lower, upper = rows.stacked()
            if lower.size:
                program.constrain(ca.Function(f"step{t}", [q], [expression])(Q[:, t]), lower, upper)
        return program

    def _line_rows(self, rows: NlpProgram, q: ca.SX, line: _Line, t: int) -> None:
        R_WE, p_WE = self.model.ee_pose(q)
        offset = p_WE - ca.DM(line.origin)
        rows.constrain(ca.mtimes(ca.DM(_perpendicular_basis(line.direction)), offset), -line.tolerance, line.tolerance)
        rows.constrain(ca.dot(offset, ca.DM(line.direction)), line.distance if t == line.far_step else 0.0, np.inf)
        rows.constrain(ca.dot(R_WE[:, 2], ca.DM(line.palm_z)), math.cos(line.angle), 1.0)

    def _drawer_rows(self, rows: NlpProgram, q: ca.SX, drawer: _DrawerMotion) -> None:
        axis = drawer.end - drawer.start
        length = float(np.linalg.norm(axis))
        direction = axis / length if length > 1e-9 else np.array([1.0, 0.0, 0.0])
        R_WE, p_WE = self.model.ee_pose(q)
        offset = p_WE - ca.DM(drawer.start)
        rows.constrain(ca.mtimes(ca.DM(_perpendicular_basis(direction)), offset), -drawer.tolerance, drawer.tolerance)
        rows.constrain(ca.dot(offset, ca.DM(direction)), 0.0, length)
        error = ca.mtimes(ca.DM(drawer.R_WE.T), R_WE)
        skew = 0.5 * ca.vertcat(error[2, 1] - error[1, 2], error[0, 2] - error[2, 0], error[1, 0] - error[0, 1])
        rows.constrain(skew, -drawer.angle, drawer.angle)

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
                times.append(times[-1] + self.params.switch_duration if self.params.switch_duration > 0
                             else times[-1] + self.params.min_step_time)
                rows.append(path[-1])
                gripper.append(command[index + 1])
                phase.append(index + 1)
        return Trajectory(np.array(times), np.array(rows), np.array(gripper), np.array(phase, dtype=int))


def _perpendicular_basis(direction: np.ndarray) -> np.ndarray:
    """2 x 3: two unit vectors orthogonal to `direction` and to each other."""
    direction = direction / np.linalg.norm(direction)
    helper = np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    first = np.cross(direction, helper)
    first /= np.linalg.norm(first)
    return np.vstack([first, np.cross(direction, first)])


def _describe(keyframe: Keyframe) -> str:
    switch = keyframe.switch
    return f"{switch.kind} {switch.object}" + (f" -> {switch.target}" if switch.target else "")
