"""Pybullet stand-in for a robot (the Toyota HSR by default, or any robot config): follows joint trajectories like
ros2_control's joint_trajectory_controller, grasps with its fingers, and reports joint states, the base pose and
ground truth (object poses, contacts).

No ROS here: sim_robot_node.py turns messages into `SimRobot.command(...)` calls and `SimRobot.state()` into messages.

Model: the robot is a fixed-base multibody whose planar base is the URDF's odom_x / odom_y / odom_t joints (a
holonomic base). Every joint is position-controlled by a pybullet motor each physics step: base and arm with forces
far above gravity and inertia loads (so they track the command exactly in free space, yet furniture stops them),
the fingers with a gripper-like force, so they stop on what they close on. Mimic joints (torso, fingers) follow
their source joint's command; the other joints (head) hold their configured values.

Commands, per controller group (base, arm, gripper), follow the joint_trajectory_controller topic interface: a new
trajectory replaces the current one of its joints, starts at `start_time` (None = now), is interpolated linearly
from the current command to its first point and between points, and holds its last point; an empty trajectory
stops the joints where they are. The interpolated command is rate-limited to the joint velocity limits. A
continuous joint's trajectory (odom_t, possibly unwrapped) is shifted by whole turns to start next to the current
command, as the controller's angle wrap-around does.

Grasping: while the gripper command is below the close threshold and nothing is held, a movable object (or a
drawer knob) whose centre lies in the gap between the fingers, touched by both fingers, is attached to the palm
with a fixed constraint at its current relative pose; a gripper command above the open threshold removes it.

Contacts: after each step, the robot's contact points with world bodies (the floor and the held body aside) give
the bodies it touches; touching a piece of furniture (table, tray, wall, cabinet, drawer) again after CONTACT_GAP
without touching it counts as a new contact event. Touching an object is a contact but not an event.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin
import pybullet as p
from matplotlib.image import imsave
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from rlgp_core.errors import ConfigError, QueryError
from rlgp_core.robot_model import RobotModel
from rlgp_core.world import World

from .pybullet_scene import load_into_pybullet

GRAVITY = 9.81
BASE_FORCE = 5000.0  # N (N m for the yaw): far above what 30 kg at the velocity limits needs
ARM_FORCE = 500.0  # N / N m: far above the arm's gravity and inertia loads
FINGER_FORCE = 20.0  # N per finger at its tip, about what a parallel gripper of the HSR's size squeezes with
# a motor's force (N, or N m over a lever up to 1 m) is at least this many times the weight of the links it carries
LOAD_FACTOR = 4.0
HOLD_FORCE = 500.0  # N the grasp constraint may apply: a held object follows the hand, a pulled drawer slides
POSITION_GAIN = 1.0  # pybullet motor gain: reach the (rate-limited) command within one physics step
# Gripper command thresholds as fractions of the closed -> open range (HSR: below 0.30 closes, above 0.60 opens);
# the gap between them keeps a grasp from flickering while the command passes through
CLOSE_FRACTION = 0.28
OPEN_FRACTION = 0.52
GRASP_TOUCH_DISTANCE = 0.005  # m: a finger this close to a body touches it
GRASP_MARGIN = 0.02  # m: the centre of a grasped body may lie this far beyond the finger pads' edges
CONTACT_GAP = 0.1  # s without touching a body that end a contact episode
LIMIT_TOLERANCE = 1e-3  # commands this far beyond a joint limit are clipped, farther ones rejected
FLOOR_THICKNESS = 0.02
FLOOR_RGBA = (0.82, 0.82, 0.80, 1.0)


@dataclass(frozen=True)
class Camera:
    """A pinhole camera for snapshots: position, point looked at (world frame, metres), image size, field of view."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    width: int = 640
    height: int = 480
    fov_deg: float = 60.0

    def __post_init__(self) -> None:
        for name in ("eye", "target"):
            value = getattr(self, name)
            try:
                point = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                point = np.array([])
            if point.shape != (3,) or not np.all(np.isfinite(point)):
                raise ConfigError(f"camera: field '{name}' needs 3 finite numbers (x, y, z), got {value!r}")
        view = np.subtract(self.target, self.eye, dtype=float)
        if np.linalg.norm(view[:2]) < 1e-6 * max(1.0, float(np.linalg.norm(view))):
            raise ConfigError(
                f"camera: eye {self.eye!r} and target {self.target!r} must differ horizontally "
                f"(the image's up is the world z axis)"
            )
        if not (self.width > 0 and self.height > 0):
            raise ConfigError(f"camera: width and height must be > 0, got {self.width} x {self.height}")
        if not 0.0 < self.fov_deg < 180.0:
            raise ConfigError(f"camera: fov_deg must be in (0, 180), got {self.fov_deg}")

    @classmethod
    def overlooking(cls, world: World) -> "Camera":
        """A view of the whole workspace from above its low corner."""
        lo, hi = world.workspace_lo, world.workspace_hi
        span = float(max(hi[0] - lo[0], hi[1] - lo[1]))
        target = ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.4)
        eye = (lo[0] - 0.1 * span, lo[1] - 0.1 * span, 0.8 * span)
        return cls(
            eye=(float(eye[0]), float(eye[1]), float(eye[2])),
            target=(float(target[0]), float(target[1]), float(target[2])),
        )


@dataclass(frozen=True)
class SimState:
    """Simulated sensors and ground truth at `time` (s since the start of the simulation)."""

    time: float
    joint_positions: dict[str, float]  # every independent joint: base, arm, gripper (from the fingers), head
    joint_velocities: dict[str, float]
    X_WB: np.ndarray  # base_footprint in the world (odom) frame; yaw unwrapped in joint_positions
    object_poses: dict[str, np.ndarray]  # movable object -> X_WO
    held_object: str | None  # object or knob name
    robot_contacts: tuple[str, ...]  # bodies / drawers touched now, without the floor and the held object
    contact_events: int  # robot-vs-furniture contact episodes since the start
    drawer_openings: dict[str, float]


@dataclass(frozen=True)
class _Graspable:
    name: str
    body: int
    link: int  # -1: the base of a movable object; a cabinet's drawer link for a knob
    X_LK: np.ndarray | None = None  # knobs only: the knob's pose in the drawer link frame


@dataclass
class _JointCommand:
    """One joint's active trajectory (absolute sim times) and its current rate-limited command."""

    times: np.ndarray
    positions: np.ndarray
    value: float
    velocity_limit: float
    lower: float
    upper: float
    continuous: bool

    def desired(self, time: float) -> float:
        return float(np.interp(time, self.times, self.positions))


@dataclass
class _ContactLog:
    touching: tuple[str, ...] = ()
    events: int = 0
    last_touch: dict[str, float] = field(default_factory=dict)


def _pose_matrix(position: Sequence[float], quaternion: Sequence[float]) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = np.reshape(p.getMatrixFromQuaternion(quaternion), (3, 3))
    X[:3, 3] = position
    return X


class SimRobot:
    """The simulated robot in its world, in its own headless pybullet client. Not thread-safe: one caller at a time."""

    def __init__(self, robot: RobotModel, world: World, *, physics_rate: float = 240.0, camera: Camera | None = None):
        if not (math.isfinite(physics_rate) and physics_rate >= 100.0):
            raise ConfigError(f"sim_robot: physics_rate must be a finite rate >= 100 Hz, got {physics_rate!r}")
        config = robot.config
        if config.gripper_joint is None:
            raise ConfigError(f"robot config {config.source}: the simulator needs a gripper joint (field 'gripper')")
        self._gripper_joint: str = config.gripper_joint
        self.robot, self.world = robot, world
        self.camera = camera if camera is not None else Camera.overlooking(world)
        self.dt = 1.0 / physics_rate
        self.time = 0.0
        self.groups: dict[str, tuple[str, ...]] = {
            "base": tuple(config.base_joints),
            "arm": tuple(config.arm_joints),
            "gripper": (config.gripper_joint,),
        }
        self.client = p.connect(p.DIRECT)
        try:
            self._build()
        except BaseException:
            p.disconnect(self.client)
            raise

    # ----- set-up ------------------------------------------------------------------------------------------
    def _build(self) -> None:
        client, robot, config = self.client, self.robot, self.robot.config
        p.setGravity(0.0, 0.0, -GRAVITY, physicsClientId=client)
        p.setTimeStep(self.dt, physicsClientId=client)
        with tempfile.TemporaryDirectory(prefix="sim_robot_") as directory:
            urdf_file = Path(directory) / f"{config.name}.urdf"
            urdf_file.write_text(robot.urdf_text_for_loading_elsewhere())
            # implicit cylinders: Bullet otherwise replaces URDF cylinders by tessellated hulls
            self.body = p.loadURDF(
                str(urdf_file), useFixedBase=True, flags=p.URDF_USE_IMPLICIT_CYLINDER, physicsClientId=client
            )
        self.joint_index, self.link_index = {}, {}
        for index in range(p.getNumJoints(self.body, physicsClientId=client)):
            info = p.getJointInfo(self.body, index, physicsClientId=client)
            if info[2] != p.JOINT_FIXED:
                self.joint_index[info[1].decode()] = index
            self.link_index[info[12].decode()] = index
        self.scene = load_into_pybullet(self.world, client)
        self._add_floor()
        self._index_joints()
        self._index_graspables()
        start = self._start_configuration()
        for name, value in robot.full_joint_values(start, config.gripper_open).items():
            if name in self.joint_index:
                p.resetJointState(self.body, self.joint_index[name], value, physicsClientId=client)
        planning = dict(zip(robot.joint_names, start))
        planning[self._gripper_joint] = config.gripper_open
        self._commands = {name: self._hold_command(name, planning[name]) for name in planning}
        self._held: tuple[_Graspable, int] | None = None
        self._contacts = _ContactLog()
        self._apply_motor_targets()

    def _add_floor(self) -> None:
        lo, hi = self.world.workspace_lo, self.world.workspace_hi
        half = [1.5 * (hi[0] - lo[0]), 1.5 * (hi[1] - lo[1]), FLOOR_THICKNESS / 2]
        centre = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, -FLOOR_THICKNESS / 2]
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=self.client)
        visual = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=FLOOR_RGBA, physicsClientId=self.client)
        self.floor = p.createMultiBody(0.0, shape, visual, centre, physicsClientId=self.client)

    def _index_joints(self) -> None:
        robot, config = self.robot, self.robot.config
        model = robot.model
        missing = [n for n in (*robot.joint_names, config.gripper_joint) if n not in self.joint_index]
        if missing:
            raise ConfigError(f"robot config {config.source}: joints {missing} are not movable joints in pybullet")
        gripper_joint = model.joints[model.getJointId(config.gripper_joint)]
        self._gripper_velocity_limit = float(model.velocityLimit[gripper_joint.idx_v])
        self._gripper_limits = (
            float(model.lowerPositionLimit[gripper_joint.idx_q]),
            float(model.upperPositionLimit[gripper_joint.idx_q]),
        )
        self._mimics = {rule.joint: rule for rule in robot.structure.mimics if rule.joint in self.joint_index}
        self.finger_joints = robot.fingertip_joints()
        if len(self.finger_joints) != 2:
            raise ConfigError(
                f"robot config {config.source}: the simulator needs exactly 2 fingertip joints "
                f"('{config.gripper_joint}' or joints mimicking it, whose links carry collision geometry with no other "
                f"such link below them), the URDF has {list(self.finger_joints)}"
            )
        controlled = set(robot.joint_names) | {config.gripper_joint} | set(self._mimics)
        # other joints (the head) hold their configured value
        self._fixed_joints = {
            name: config.fixed_joint_values.get(name, 0.0) for name in self.joint_index if name not in controlled
        }
        self.reported_joints = (*robot.joint_names, config.gripper_joint, *self._fixed_joints)
        base, fingers = set(config.base_joints), self._finger_levers()
        self._motor_names = list(self.joint_index)
        self._motor_ids = [self.joint_index[n] for n in self._motor_names]
        # a heavy robot's joints carry more: the PR2's torso lifts 123 kg, which 500 N let sink to its stop
        subtree = model.createData()
        pin.computeSubtreeMasses(model, subtree)
        carried = {
            n: LOAD_FACTOR * GRAVITY * subtree.mass[model.getJointId(n)] if model.existJointName(n) else 0.0
            for n in self._motor_names
        }
        self._motor_forces = [
            FINGER_FORCE * fingers[n] if n in fingers else max(BASE_FORCE if n in base else ARM_FORCE, carried[n])
            for n in self._motor_names
        ]
        self.palm_link = self.link_index[config.end_effector_frame]
        # pybullet: a joint's index is its child link's index
        self.finger_links = tuple(self.joint_index[name] for name in self.finger_joints)

    def _finger_levers(self) -> dict[str, float]:
        """Per joint that moves a fingertip (the gripper's or one mimicking it): how far the fingertip geometry moves
        per unit of the joint (1 for a prismatic finger, the lever arm of a turning one), so that each squeezes with
        FINGER_FORCE at the fingertip. At arm torque the PR2's turning fingers closed through a held box."""
        robot = self.robot
        model, geometry_model = robot.model, robot.geometry_model
        tips = robot.fingertip_geometries()
        data, geometry_data = model.createData(), pin.GeometryData(geometry_model)
        q_home = robot.full_configuration(robot.home, robot.config.gripper_open)

        centres = []  # of each fingertip geometry's bounding box, in its frame: where the fingertip pushes
        for k in tips:
            geometry = geometry_model.geometryObjects[k].geometry
            geometry.computeLocalAABB()
            centres.append(np.asarray(geometry.aabb_center, float))

        def tip_positions(q_full: np.ndarray) -> np.ndarray:
            pin.updateGeometryPlacements(model, data, geometry_model, geometry_data, q_full)
            return np.array([geometry_data.oMg[k].act(centre) for k, centre in zip(tips, centres)])

        at_home, step, levers = tip_positions(q_home), 1e-4, {}
        for name in self.joint_index:
            if not model.existJointName(name) or not robot.moved_by_gripper(model.getJointId(name)):
                continue
            q_moved = q_home.copy()
            q_moved[model.joints[model.getJointId(name)].idx_q] += step
            lever = float(np.max(np.linalg.norm(tip_positions(q_moved) - at_home, axis=1))) / step
            if lever > 1e-6:  # a joint that moves fingertips only through mimics (the HSR's hand motor) keeps arm force
                levers[name] = lever
        return levers

    def _index_graspables(self) -> None:
        self._graspables = [_Graspable(body.name, self.scene.body_ids[body.name], -1) for body in self.world.objects()]
        self._body_names = {body_id: name for name, body_id in self.scene.body_ids.items()}
        self._drawer_links: dict[tuple[int, int], str] = {}
        for drawer in self.world.drawers.values():
            cabinet, link = self.scene.drawer_joint[drawer.name]
            self._drawer_links[(cabinet, link)] = drawer.name
            knob = drawer.primitives[-1]  # world.py puts the knob last
            self._graspables.append(_Graspable(drawer.knob_name, cabinet, link, np.asarray(knob.X_BP)))
        self._movable = {self.scene.body_ids[body.name] for body in self.world.objects()}

    def _start_configuration(self) -> np.ndarray:
        x, y, yaw = self.world.robot_start
        start = self.robot.home.copy()
        start[:3] = (x, y, yaw)
        return start

    def _hold_command(self, name: str, value: float) -> _JointCommand:
        robot = self.robot
        if name == robot.config.gripper_joint:
            lower, upper = self._gripper_limits
            return _JointCommand(
                np.array([self.time]), np.array([value]), value, self._gripper_velocity_limit, lower, upper, False
            )
        k = robot.joint_names.index(name)
        return _JointCommand(
            np.array([self.time]),
            np.array([value]),
            value,
            float(robot.velocity_limits[k]),
            float(robot.lower[k]),
            float(robot.upper[k]),
            bool(robot.continuous[k]),
        )

    # ----- commands ----------------------------------------------------------------------------------------
    def command(
        self,
        group: str,
        joint_names: Sequence[str],
        times_from_start: ArrayLike,
        positions: Sequence[Sequence[float]] | np.ndarray,
        start_time: float | None = None,
    ) -> None:
        """Replace the trajectory of `joint_names` (all of controller `group`, or some) with points
        `positions[k]` at `start_time + times_from_start[k]` (sim seconds; None: now). No points: stop there."""
        if group not in self.groups:
            raise QueryError(f"sim_robot: unknown controller group {group!r}; valid: {list(self.groups)}")
        names = list(joint_names)
        allowed = self.groups[group]
        unknown = [n for n in names if n not in allowed]
        if unknown or not names or len(set(names)) != len(names):
            raise QueryError(
                f"sim_robot: {group} trajectory: joint names {names} must be distinct names of "
                f"{list(allowed)} (unknown: {unknown})"
            )
        times = np.asarray(times_from_start, dtype=float).reshape(-1)
        rows = [list(row) for row in positions]
        if not rows and times.size == 0:
            measured, _ = self._measured()
            for name in names:
                self._commands[name] = self._hold_command(name, measured[name])
            return
        if len(rows) != times.size or any(len(row) != len(names) for row in rows):
            raise QueryError(
                f"sim_robot: {group} trajectory: every point needs {len(names)} positions (one per joint "
                f"{names}) and a time; got {[len(row) for row in rows]} positions for {times.size} times"
            )
        values = np.array(rows, dtype=float).reshape(times.size, len(names))
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(values))):
            raise QueryError(f"sim_robot: {group} trajectory: times and positions must be finite (no NaN or inf)")
        if times[0] < 0.0 or np.any(np.diff(times) <= 0.0):
            raise QueryError(
                f"sim_robot: {group} trajectory: times_from_start must be >= 0 and strictly increasing, "
                f"got {times.tolist()}"
            )
        if start_time is not None and not math.isfinite(start_time):
            raise QueryError(f"sim_robot: {group} trajectory: start time must be finite, got {start_time!r}")
        start = self.time if start_time is None else float(start_time)
        new_commands = {}
        for column, name in enumerate(names):
            current = self._commands[name]
            series = values[:, column].copy()
            if current.continuous:
                series += 2 * math.pi * round((current.value - series[0]) / (2 * math.pi))
            beyond = (series < current.lower - LIMIT_TOLERANCE) | (series > current.upper + LIMIT_TOLERANCE)
            if np.any(beyond):
                raise QueryError(
                    f"sim_robot: {group} trajectory: {name} = {series[beyond][0]!r} is outside its limits "
                    f"[{current.lower:g}, {current.upper:g}]"
                )
            series = np.clip(series, current.lower, current.upper)
            absolute = start + times
            anchor = max(self.time, start)
            if absolute[0] > anchor:
                absolute, series = np.r_[anchor, absolute], np.r_[current.value, series]
            new_commands[name] = _JointCommand(
                absolute,
                series,
                current.value,
                current.velocity_limit,
                current.lower,
                current.upper,
                current.continuous,
            )
        self._commands.update(new_commands)  # all or nothing: a rejected trajectory leaves every joint as it was

    def gripper_command(self) -> float:
        return self._commands[self._gripper_joint].value

    # ----- simulation --------------------------------------------------------------------------------------
    def step(self, count: int = 1) -> None:
        for _ in range(count):
            self._advance_commands(self.time + self.dt)
            self._apply_motor_targets()
            p.stepSimulation(physicsClientId=self.client)
            self.time += self.dt
            self._update_grasp()
            self._record_contacts()

    def run(self, duration: float) -> None:
        """Steps for `duration` sim seconds (rounded to whole steps)."""
        self.step(max(0, int(round(duration / self.dt))))

    def _advance_commands(self, time: float) -> None:
        for command in self._commands.values():
            limit = command.velocity_limit * self.dt
            command.value += float(np.clip(command.desired(time) - command.value, -limit, limit))

    def _apply_motor_targets(self) -> None:
        values = {name: command.value for name, command in self._commands.items()}
        values.update(self._fixed_joints)  # first: a mimic may follow a held joint (the PR2's left gripper)
        for name, rule in self._mimics.items():
            values[name] = rule.multiplier * values[rule.source] + rule.offset
        p.setJointMotorControlArray(
            self.body,
            self._motor_ids,
            p.POSITION_CONTROL,
            targetPositions=[values[n] for n in self._motor_names],
            targetVelocities=[0.0] * len(self._motor_ids),
            forces=self._motor_forces,
            positionGains=[POSITION_GAIN] * len(self._motor_ids),
            velocityGains=[1.0] * len(self._motor_ids),
            physicsClientId=self.client,
        )

    # ----- grasping ----------------------------------------------------------------------------------------
    def _gripper_thresholds(self) -> tuple[float, float]:
        closed, opened = self.robot.config.gripper_closed, self.robot.config.gripper_open
        return closed + CLOSE_FRACTION * (opened - closed), closed + OPEN_FRACTION * (opened - closed)

    def _update_grasp(self) -> None:
        close_below, open_above = self._gripper_thresholds()
        command = self.gripper_command()
        if self._held is not None and command > open_above:
            p.removeConstraint(self._held[1], physicsClientId=self.client)
            self._held = None
        elif self._held is None and command < close_below:
            graspable = self._graspable_between_fingers()
            if graspable is not None:
                self._held = (graspable, self._attach(graspable))

    def _link_com_pose(self, body: int, link: int) -> np.ndarray:
        if link == -1:
            return _pose_matrix(*p.getBasePositionAndOrientation(body, physicsClientId=self.client))
        state = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=self.client)
        return _pose_matrix(state[0], state[1])

    def _link_frame_pose(self, body: int, link: int) -> np.ndarray:
        if link == -1:
            return self._link_com_pose(body, link)
        state = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=self.client)
        return _pose_matrix(state[4], state[5])

    def _finger_gap(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The box between the finger pads in the palm frame: (X_PW, lo, hi), widened by GRASP_MARGIN along the pads."""
        X_PW = np.linalg.inv(self._link_frame_pose(self.body, self.palm_link))
        boxes = []
        for link in self.finger_links:
            ((_, _, shape, size, _, position, quaternion),) = p.getCollisionShapeData(
                self.body, link, physicsClientId=self.client
            )
            X_PC = X_PW @ self._link_com_pose(self.body, link)
            if shape == p.GEOM_MESH:  # a mesh's size is its scale: its vertices (the shape's frame applied) bound it
                _, vertices = p.getMeshData(self.body, link, physicsClientId=self.client)
                points = np.asarray(vertices) @ X_PC[:3, :3].T + X_PC[:3, 3]
                boxes.append((points.min(axis=0), points.max(axis=0)))
                continue
            X_PF = X_PC @ _pose_matrix(position, quaternion)
            half = np.abs(X_PF[:3, :3]) @ (np.asarray(size) / 2)
            boxes.append((X_PF[:3, 3] - half, X_PF[:3, 3] + half))
        (lo_a, hi_a), (lo_b, hi_b) = boxes
        across = int(np.argmax(np.abs((lo_a + hi_a) - (lo_b + hi_b))))  # the axis the fingers close along
        lo, hi = np.maximum(lo_a, lo_b) - GRASP_MARGIN, np.minimum(hi_a, hi_b) + GRASP_MARGIN
        lo[across], hi[across] = min(hi_a[across], hi_b[across]), max(lo_a[across], lo_b[across])
        return X_PW, lo, hi

    def _graspable_centre(self, graspable: _Graspable) -> np.ndarray:
        X_WL = self._link_frame_pose(graspable.body, graspable.link)
        return (X_WL @ graspable.X_LK)[:3, 3] if graspable.X_LK is not None else X_WL[:3, 3]

    def _graspable_between_fingers(self) -> _Graspable | None:
        X_PW, lo, hi = self._finger_gap()
        for graspable in self._graspables:
            centre_P = X_PW[:3, :3] @ self._graspable_centre(graspable) + X_PW[:3, 3]
            if not (np.all(centre_P >= lo) and np.all(centre_P <= hi)):
                continue
            if all(
                p.getClosestPoints(
                    self.body,
                    graspable.body,
                    GRASP_TOUCH_DISTANCE,
                    linkIndexA=finger,
                    linkIndexB=graspable.link,
                    physicsClientId=self.client,
                )
                for finger in self.finger_links
            ):
                return graspable
        return None

    def _attach(self, graspable: _Graspable) -> int:
        # pybullet constraint frames are relative to the links' centres of mass
        X_WP = self._link_com_pose(self.body, self.palm_link)
        X_WG = self._link_com_pose(graspable.body, graspable.link)
        X_PG = np.linalg.inv(X_WP) @ X_WG
        quaternion = Rotation.from_matrix(X_PG[:3, :3]).as_quat().tolist()  # x, y, z, w: pybullet's order
        constraint = p.createConstraint(
            self.body,
            self.palm_link,
            graspable.body,
            graspable.link,
            p.JOINT_FIXED,
            [0.0, 0.0, 0.0],
            X_PG[:3, 3].tolist(),
            [0.0, 0.0, 0.0],
            parentFrameOrientation=quaternion,
            physicsClientId=self.client,
        )
        p.changeConstraint(constraint, maxForce=HOLD_FORCE, physicsClientId=self.client)
        return constraint

    # ----- contacts ----------------------------------------------------------------------------------------
    def _contact_name(self, point) -> str | None:
        """World body (or drawer) a robot contact point touches; None for the floor and the held body."""
        _, _, body, _, link_other, _, _, _, distance = point[:9]
        if body == self.floor or distance > 0.0:
            return None
        if self._held is not None and (body, link_other) == (self._held[0].body, self._held[0].link):
            return None
        drawer = self._drawer_links.get((body, link_other))
        return drawer if drawer is not None else self._body_names.get(body)

    def _record_contacts(self) -> None:
        log = self._contacts
        touching = set()
        for point in p.getContactPoints(bodyA=self.body, physicsClientId=self.client):
            name = self._contact_name(point)
            if name is not None:
                touching.add(name)
                if point[2] not in self._movable:
                    if self.time - log.last_touch.get(name, -math.inf) > CONTACT_GAP:
                        log.events += 1
                    log.last_touch[name] = self.time
        log.touching = tuple(sorted(touching))

    # ----- state -------------------------------------------------------------------------------------------
    def _measured(self) -> tuple[dict[str, float], dict[str, float]]:
        states = p.getJointStates(self.body, self._motor_ids, physicsClientId=self.client)
        positions = {n: s[0] for n, s in zip(self._motor_names, states)}
        velocities = {n: s[1] for n, s in zip(self._motor_names, states)}
        # the gripper joint's position is where the fingers are (they stop on what they close on)
        gripper = self.robot.config.gripper_joint
        rules = [self._mimics[n] for n in self.finger_joints]
        positions[gripper] = float(np.mean([(positions[r.joint] - r.offset) / r.multiplier for r in rules]))
        velocities[gripper] = float(np.mean([velocities[r.joint] / r.multiplier for r in rules]))
        return positions, velocities

    def state(self) -> SimState:
        positions, velocities = self._measured()
        x, y, yaw = (positions[n] for n in self.groups["base"])
        X_WB = np.eye(4)
        X_WB[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
        X_WB[:3, 3] = (x, y, 0.0)
        objects = {
            body.name: self._link_frame_pose(self.scene.body_ids[body.name], -1) for body in self.world.objects()
        }
        openings = {
            name: p.getJointState(body, joint, physicsClientId=self.client)[0]
            for name, (body, joint) in self.scene.drawer_joint.items()
        }
        return SimState(
            time=self.time,
            joint_positions={n: positions[n] for n in self.reported_joints},
            joint_velocities={n: velocities[n] for n in self.reported_joints},
            X_WB=X_WB,
            object_poses=objects,
            held_object=self._held[0].name if self._held is not None else None,
            robot_contacts=self._contacts.touching,
            contact_events=self._contacts.events,
            drawer_openings=openings,
        )

    def planning_configuration(self) -> np.ndarray:
        """Measured q = [odom_x, odom_y, odom_t, arm joints] (yaw unwrapped)."""
        positions, _ = self._measured()
        return np.array([positions[n] for n in self.robot.joint_names])

    # ----- rendering ---------------------------------------------------------------------------------------
    def show(self, state: SimState) -> None:
        """Poses robot, objects and drawers as in `state` (another instance's), without physics: a render copy."""
        positions = state.joint_positions
        q = np.array([positions[n] for n in self.robot.joint_names])
        for name, value in self.robot.full_joint_values(q, positions[self._gripper_joint]).items():
            if name in self.joint_index:
                p.resetJointState(self.body, self.joint_index[name], value, physicsClientId=self.client)
        for name, X_WO in state.object_poses.items():
            quaternion = Rotation.from_matrix(X_WO[:3, :3]).as_quat()
            p.resetBasePositionAndOrientation(
                self.scene.body_ids[name], X_WO[:3, 3].tolist(), quaternion.tolist(), physicsClientId=self.client
            )
        for name, opening in state.drawer_openings.items():
            body, joint = self.scene.drawer_joint[name]
            p.resetJointState(body, joint, opening, physicsClientId=self.client)

    def render(self, camera: Camera | None = None) -> np.ndarray:
        """RGB image (height x width x 3, uint8) from pybullet's TinyRenderer (no display needed)."""
        camera = camera or self.camera
        view = p.computeViewMatrix(list(camera.eye), list(camera.target), [0.0, 0.0, 1.0], physicsClientId=self.client)
        projection = p.computeProjectionMatrixFOV(
            camera.fov_deg, camera.width / camera.height, 0.05, 30.0, physicsClientId=self.client
        )
        _, _, rgba, _, _ = p.getCameraImage(
            camera.width, camera.height, view, projection, renderer=p.ER_TINY_RENDERER, physicsClientId=self.client
        )
        return np.reshape(np.asarray(rgba, dtype=np.uint8), (camera.height, camera.width, 4))[:, :, :3].copy()

    def save_snapshot(self, path: str | Path, camera: Camera | None = None) -> Path:
        """Writes render() as a PNG (matplotlib hands it to Pillow; no GUI backend involved)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        imsave(path, self.render(camera))
        return path

    def close(self) -> None:
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None

    def __enter__(self) -> "SimRobot":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
