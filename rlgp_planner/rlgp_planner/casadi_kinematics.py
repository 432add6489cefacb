"""Symbolic forward kinematics in CasADi, built from a pinocchio model, as a function of the PLANNING q.

The pin wheel has no `pinocchio.casadi`, so the chain is rebuilt here from the model's joint placements, joint types
and frame placements. The argument is the planning state q = [x, y, yaw, arm...] (paper Eq. 1): a continuous joint
enters as an angle (its cos/sin are taken inside the expression), mimic joints follow their source, and every other
joint is the constant RobotModel.full_configuration gives it. The expressions are SX and shared between frames, so
the ca.Functions built on them are fast to evaluate and differentiate.

`IpoptPositionIk` solves position-only IK with IPOPT on these expressions: the reference the lead's benchmark
compares the numeric IK (rlgp_reachability_srv.ik) against.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence, TypeVar

import casadi as ca
import numpy as np

from rlgp_core.errors import ConfigError, QueryError
from rlgp_core.robot_model import RobotModel

Expression = ca.SX | ca.MX
# One of the two kinds, the same throughout a signature: casadi's stubs type each operation per kind, not for the union
SymbolicT = TypeVar("SymbolicT", ca.SX, ca.MX)

_AXIS_OF_SUFFIX = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}
_SUPPORTED_JOINTS = (
    "JointModelPX/PY/PZ",
    "JointModelRX/RY/RZ",
    "JointModelRUBX/RUBY/RUBZ",
    "JointModelRevoluteUnaligned",
    "JointModelPrismaticUnaligned",
)


@dataclass(frozen=True)
class _JointMotion:
    """How one pinocchio joint moves: its kind, axis in its own frame, and its value as an SX expression."""

    kind: str  # "prismatic" or "revolute"
    axis: np.ndarray
    cos_sin: tuple[ca.SX, ca.SX] | None = None  # revolute
    offset: ca.SX | None = None  # prismatic


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _function_name(prefix: str, frame: str) -> str:
    # CasADi function names must be identifiers
    return f"{prefix}_{re.sub(r'[^0-9A-Za-z_]', '_', frame)}"


class SymbolicKinematics:
    """Frame poses of a RobotModel as CasADi expressions of the planning q.

    `gripper` fixes the gripper joint (and the fingers that mimic it) as RobotModel.full_configuration(q, gripper)
    does; None keeps the config's fixed value, the same default the CollisionChecker uses.
    """

    def __init__(self, robot: RobotModel, gripper: float | None = None):
        self.robot = robot
        self.nq = robot.nq
        self.q = ca.SX.sym("q", robot.nq)
        # the values of all joints that do not depend on q (held joints and mimics of held joints)
        self._q_full_constant = robot.full_configuration(robot.home, gripper)
        self._joint_poses: dict[int, tuple[ca.SX, ca.SX]] = {}
        self._position_functions: dict[str, ca.Function] = {}
        self._pose_functions: dict[str, ca.Function] = {}

    # ----- symbolic chain -----------------------------------------------------------------------------------
    def _joint_motion(self, joint_id: int) -> _JointMotion:
        model = self.robot.model
        joint = model.joints[joint_id]
        kind_name = joint.shortname()
        value, cos_sin = self._joint_value(joint_id)
        if kind_name in ("JointModelPX", "JointModelPY", "JointModelPZ"):
            return _JointMotion("prismatic", _AXIS_OF_SUFFIX[kind_name[-1]], offset=value)
        if kind_name == "JointModelPrismaticUnaligned":
            return _JointMotion("prismatic", np.asarray(joint.extract().axis, float), offset=value)
        if kind_name in (
            "JointModelRX",
            "JointModelRY",
            "JointModelRZ",
            "JointModelRUBX",
            "JointModelRUBY",
            "JointModelRUBZ",
        ):
            return _JointMotion("revolute", _AXIS_OF_SUFFIX[kind_name[-1]], cos_sin=cos_sin)
        if kind_name == "JointModelRevoluteUnaligned":
            return _JointMotion("revolute", np.asarray(joint.extract().axis, float), cos_sin=cos_sin)
        raise ConfigError(
            f"symbolic kinematics of robot {self.robot.config.name}: joint '{model.names[joint_id]}' has "
            f"type {kind_name}; supported: {', '.join(_SUPPORTED_JOINTS)}"
        )

    def _joint_value(self, joint_id: int) -> tuple[ca.SX, tuple[ca.SX, ca.SX]]:
        """(value, (cos, sin)) of a joint in terms of self.q, mirroring RobotModel.full_configuration."""
        robot, model = self.robot, self.robot.model
        name = model.names[joint_id]
        joint = model.joints[joint_id]
        rule = next((r for r in robot.structure.mimics if r.joint == name), None)
        # full_configuration writes mimics last: a mimic of a planning joint follows it, any other mimic is constant
        if rule is not None and rule.source in robot.joint_names:
            value = rule.multiplier * self.q[robot.joint_names.index(rule.source)] + rule.offset
            return value, (ca.cos(value), ca.sin(value))
        if rule is None and name in robot.joint_names:
            value = self.q[robot.joint_names.index(name)]
            return value, (ca.cos(value), ca.sin(value))
        constant = self._q_full_constant[joint.idx_q : joint.idx_q + joint.nq]
        if joint.nq == 2:
            return ca.SX(float(np.arctan2(constant[1], constant[0]))), (ca.SX(constant[0]), ca.SX(constant[1]))
        return ca.SX(float(constant[0])), (ca.SX(np.cos(constant[0])), ca.SX(np.sin(constant[0])))

    def _joint_pose(self, joint_id: int) -> tuple[ca.SX, ca.SX]:
        """(R, p) of joint frame `joint_id` in the world, built (and cached) along the chain from the root."""
        if joint_id == 0:
            return ca.SX.eye(3), ca.SX.zeros(3, 1)
        if joint_id in self._joint_poses:
            return self._joint_poses[joint_id]
        model = self.robot.model
        R_WP, p_WP = self._joint_pose(model.parents[joint_id])
        placement = model.jointPlacements[joint_id]
        R_WJ0 = ca.mtimes(R_WP, ca.DM(placement.rotation))
        p_WJ0 = p_WP + ca.mtimes(R_WP, ca.DM(placement.translation))
        motion = self._joint_motion(joint_id)
        if motion.kind == "prismatic":
            if motion.offset is None:  # _joint_motion gives every prismatic joint its offset
                raise RuntimeError(f"symbolic kinematics: prismatic joint {joint_id} without its offset")
            R_WJ, p_WJ = R_WJ0, p_WJ0 + ca.mtimes(R_WJ0, ca.DM(motion.axis)) * motion.offset
        else:
            if motion.cos_sin is None:  # and every revolute joint its cos and sin
                raise RuntimeError(f"symbolic kinematics: revolute joint {joint_id} without its cos and sin")
            c, s = motion.cos_sin
            axis = motion.axis
            # Rodrigues: R = c I + s [a]x + (1 - c) a a^T
            R_joint = c * ca.DM.eye(3) + s * ca.DM(_skew(axis)) + (1 - c) * ca.DM(np.outer(axis, axis))
            R_WJ, p_WJ = ca.mtimes(R_WJ0, R_joint), p_WJ0
        self._joint_poses[joint_id] = (R_WJ, p_WJ)
        return R_WJ, p_WJ

    def _frame_pose_expression(self, frame: str) -> tuple[ca.SX, ca.SX]:
        frame_data = self.robot.model.frames[self.robot.frame_id(frame)]
        R_WJ, p_WJ = self._joint_pose(frame_data.parentJoint)
        placement = frame_data.placement
        return ca.mtimes(R_WJ, ca.DM(placement.rotation)), p_WJ + ca.mtimes(R_WJ, ca.DM(placement.translation))

    # ----- public API ---------------------------------------------------------------------------------------
    def pose_function(self, frame: str) -> ca.Function:
        """ca.Function('pose_<frame>', [q], [R_WF (3x3), p_WF (3x1)]), cached."""
        if frame not in self._pose_functions:
            R_WF, p_WF = self._frame_pose_expression(frame)
            self._pose_functions[frame] = ca.Function(
                _function_name("pose", frame), [self.q], [R_WF, p_WF], ["q"], ["R", "p"]
            )
        return self._pose_functions[frame]

    def position_function(self, frame: str) -> ca.Function:
        """ca.Function('fk_<frame>', [q], [p_WF (3x1)]), cached."""
        if frame not in self._position_functions:
            _, p_WF = self._frame_pose_expression(frame)
            self._position_functions[frame] = ca.Function(_function_name("fk", frame), [self.q], [p_WF], ["q"], ["p"])
        return self._position_functions[frame]

    def frame_pose(self, q_sym: SymbolicT, frame: str) -> tuple[SymbolicT, SymbolicT]:
        """(R_WF 3x3, p_WF 3x1) of `frame` as expressions of q_sym (SX inlines the chain; MX calls the function)."""
        if not isinstance(q_sym, (ca.SX, ca.MX)) or q_sym.shape != (self.nq, 1):
            raise QueryError(
                f"frame_pose of robot {self.robot.config.name}: q_sym must be a {self.nq}x1 ca.SX or "
                f"ca.MX (planning joints {list(self.robot.joint_names)}), got {type(q_sym).__name__} "
                f"{getattr(q_sym, 'shape', '')}"
            )
        R_WF, p_WF = self.pose_function(frame)(q_sym)
        return R_WF, p_WF


@dataclass(frozen=True)
class IkConstraint:
    """lower <= expression(q, x0) <= upper, added to the IPOPT IK (e.g. keep the base away from the target)."""

    expression: Callable[[ca.SX, ca.SX], ca.SX]
    lower: float | np.ndarray
    upper: float | np.ndarray


class IpoptPositionIk:
    """Position IK as an NLP, built once and solved per target:

    min_q |q - q_init|^2   s.t.  fk_frame(q) = x0,  lower <= q <= upper,  extra constraints.
    """

    def __init__(
        self,
        kin: SymbolicKinematics,
        extra_constraints: Sequence[IkConstraint] | None = None,
        frame: str | None = None,
        position_tolerance: float = 1e-4,
        max_iterations: int = 200,
    ):
        robot = kin.robot
        self.kin = kin
        self.position_tolerance = position_tolerance
        self.frame = frame or robot.model.frames[robot.ee_frame_id].name
        self._fk = kin.position_function(self.frame)
        q = ca.SX.sym("q", robot.nq)
        x0 = ca.SX.sym("x0", 3)
        q_init = ca.SX.sym("q_init", robot.nq)
        constraints, lower, upper = [self._fk(q) - x0], [np.zeros(3)], [np.zeros(3)]
        for constraint in extra_constraints or ():
            g = ca.SX(constraint.expression(q, x0))
            constraints.append(ca.vec(g))
            lower.append(np.broadcast_to(np.asarray(constraint.lower, float), (g.numel(),)))
            upper.append(np.broadcast_to(np.asarray(constraint.upper, float), (g.numel(),)))
        nlp = {"x": q, "p": ca.vertcat(x0, q_init), "f": ca.sumsqr(q - q_init), "g": ca.vertcat(*constraints)}
        options: dict[str, Any] = {
            "print_time": False,
            "ipopt": {"print_level": 0, "sb": "yes", "max_iter": max_iterations},
        }
        self._solver = ca.nlpsol(_function_name("ik", self.frame), "ipopt", nlp, options)
        self._lbg, self._ubg = np.concatenate(lower), np.concatenate(upper)
        self._lbx, self._ubx = robot.lower, robot.upper

    def solve(self, x0: np.ndarray, q_init: np.ndarray) -> tuple[np.ndarray, bool, float]:
        """(q, success, seconds of the IPOPT call). Success: IPOPT converged and |fk(q) - x0| < position_tolerance."""
        x0, q_init = np.asarray(x0, float), np.asarray(q_init, float)
        robot = self.kin.robot
        if x0.shape != (3,) or not np.all(np.isfinite(x0)):
            raise QueryError(f"IPOPT IK: target x0 must be 3 finite numbers, got {x0!r}")
        if q_init.shape != (robot.nq,) or not np.all(np.isfinite(q_init)):
            raise QueryError(
                f"IPOPT IK: q_init must be {robot.nq} finite numbers ({list(robot.joint_names)}), got {q_init!r}"
            )
        start = time.perf_counter()
        solution = self._solver(
            x0=robot.clip(q_init),
            p=np.concatenate([x0, q_init]),
            lbx=self._lbx,
            ubx=self._ubx,
            lbg=self._lbg,
            ubg=self._ubg,
        )
        seconds = time.perf_counter() - start
        q = np.asarray(solution["x"]).ravel()
        residual = float(np.linalg.norm(np.asarray(self._fk(q)).ravel() - x0))
        success = bool(self._solver.stats()["success"]) and residual < self.position_tolerance
        return q, success, seconds


def solve_position_ik_ipopt(
    robot: RobotModel,
    kin: SymbolicKinematics,
    x0: np.ndarray,
    q_init: np.ndarray,
    extra_constraints: Sequence[IkConstraint] | None = None,
) -> tuple[np.ndarray, bool, float]:
    """One-shot IPOPT position IK of the end effector; `seconds` times the solve only, not the NLP build.
    For many targets build an IpoptPositionIk once and call .solve()."""
    if kin.robot is not robot:
        raise QueryError(
            f"solve_position_ik_ipopt: kin was built for robot {kin.robot.config.name}, "
            f"not for the RobotModel given ({robot.config.name})"
        )
    return IpoptPositionIk(kin, extra_constraints).solve(x0, q_init)
