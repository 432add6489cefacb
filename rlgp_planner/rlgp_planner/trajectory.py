"""Whole-body trajectory: time-stamped planning configurations, gripper commands and the LGP phase of each sample.

Rows of `q` are continuous in time: the yaw is unwrapped (no 2 pi jumps between rows), so the straight line between
two rows in joint space is the commanded motion and linear interpolation resamples it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rlgp_core.errors import QueryError
from rlgp_core.robot_model import RobotModel


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Sample k: at `times[k]` seconds the robot is at `q[k]` with gripper command `gripper[k]`.

    `phase_index[k]` is the LGP phase (0: start -> switch 1, 1: switch 1 -> switch 2, ...) the motion that ends at
    sample k belongs to; the first sample carries the first phase.
    """

    times: np.ndarray  # (N,) strictly increasing
    q: np.ndarray  # (N, nq)
    gripper: np.ndarray  # (N,)
    phase_index: np.ndarray  # (N,) int, non-decreasing

    def __post_init__(self) -> None:
        times = np.asarray(self.times, float)
        q = np.asarray(self.q, float)
        gripper = np.asarray(self.gripper, float)
        phase = np.asarray(self.phase_index)
        count = len(times)
        if times.ndim != 1 or count < 2:
            raise QueryError(f"trajectory: times must be a 1-D array of at least 2 stamps, got shape {times.shape}")
        if q.ndim != 2 or q.shape[0] != count:
            raise QueryError(f"trajectory: q must be ({count}, nq) to match {count} time stamps, got shape {q.shape}")
        if gripper.shape != (count,) or phase.shape != (count,):
            raise QueryError(
                f"trajectory: gripper and phase_index must have shape ({count},), got {gripper.shape} and {phase.shape}"
            )
        for name, values in (("times", times), ("q", q), ("gripper", gripper)):
            if not np.all(np.isfinite(values)):
                raise QueryError(f"trajectory: {name} holds non-finite values")
        if not np.all(np.diff(times) > 0):
            bad = int(np.flatnonzero(np.diff(times) <= 0)[0])
            raise QueryError(
                f"trajectory: times must increase strictly, but times[{bad}] = {times[bad]} >= "
                f"times[{bad + 1}] = {times[bad + 1]}"
            )
        if not np.issubdtype(phase.dtype, np.integer) or np.any(np.diff(phase) < 0) or phase[0] < 0:
            raise QueryError(f"trajectory: phase_index must be non-negative, non-decreasing integers, got {phase}")
        for name, values in (("times", times), ("q", q), ("gripper", gripper), ("phase_index", phase)):
            values = values.copy()
            values.flags.writeable = False
            object.__setattr__(self, name, values)

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])

    @property
    def num_phases(self) -> int:
        return int(self.phase_index[-1]) + 1

    def phase_slice(self, phase: int) -> slice:
        """Samples of one phase, including the sample it starts from (the last sample of the phase before)."""
        indices = np.flatnonzero(self.phase_index == phase)
        if len(indices) == 0:
            raise QueryError(f"trajectory: no phase {phase}; phases 0 .. {self.num_phases - 1}")
        return slice(max(int(indices[0]) - 1, 0), int(indices[-1]) + 1)

    def base_path_length(self) -> float:
        """Distance the base travels in the plane (sum of xy displacements between samples), metres."""
        return float(np.sum(np.linalg.norm(np.diff(self.q[:, :2], axis=0), axis=1)))

    def max_velocity_ratio(self, robot: RobotModel) -> float:
        """Largest |dq/dt| / v_max over all joints and steps (<= 1: the velocity limits hold)."""
        self._check_robot(robot)
        steps = np.array([robot.difference(a, b) for a, b in zip(self.q[:-1], self.q[1:])])
        velocity = np.abs(steps) / np.diff(self.times)[:, None]
        return float(np.max(velocity / robot.velocity_limits))

    def resample(self, dt: float) -> Trajectory:
        """Samples every dt seconds from the first to the last stamp (the last stamp always kept), linear in q and
        gripper; a new sample belongs to the phase of the motion it lies on."""
        if not (np.isfinite(dt) and dt > 0):
            raise QueryError(f"trajectory.resample: dt must be a positive number of seconds, got {dt!r}")
        times = np.arange(self.times[0], self.times[-1], dt)
        if self.times[-1] - times[-1] < 1e-9:
            times = times[:-1]
        times = np.append(times, self.times[-1])
        q = np.column_stack([np.interp(times, self.times, column) for column in self.q.T])
        gripper = np.interp(times, self.times, self.gripper)
        segment_end = np.clip(np.searchsorted(self.times, times, side="left"), 0, len(self.times) - 1)
        return Trajectory(times, q, gripper, self.phase_index[segment_end])

    def _check_robot(self, robot: RobotModel) -> None:
        if robot.nq != self.q.shape[1]:
            raise QueryError(
                f"trajectory has {self.q.shape[1]} joints per sample, robot {robot.config.name} plans "
                f"with {robot.nq} ({list(robot.joint_names)})"
            )
