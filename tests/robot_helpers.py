"""Shared helpers for the robot-model and IK tests.

pybullet serves as the independent second implementation: it loads the same URDF text and answers forward
kinematics and collision queries with its own code (Bullet), so agreement with pinocchio + coal means something.
Obstacles are described once as coal primitives and built identically in pybullet from those numbers.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import coal
import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from rlgp_core.robot_model import RobotModel

REPO = Path(__file__).resolve().parents[1]
ROBOT_CONFIGS = REPO / "ros_ws" / "src" / "rlgp_description" / "config" / "robots"
HSRB_CONFIG = ROBOT_CONFIGS / "hsrb.yaml"
PR2_CONFIG = ROBOT_CONFIGS / "pr2.yaml"
SOURCE_PATH = os.pathsep.join(
    str(REPO / p)
    for p in (
        "ros_ws/src/rlgp_core",
        "ros_ws/src/rlgp_ros_common",
        "rlgp_reachability_srv",
        "rlgp_planner",
        "rlgp_bringup_scripts",
    )
)


def write_robot_config(source: Path, directory: Path, **changes) -> Path:
    """The robot config at source with some fields replaced (a value of None deletes the field), written into
    directory; a relative URDF path made absolute so the copy loads from there."""
    import yaml

    data = yaml.safe_load(source.read_text())
    if not data["urdf"].startswith("{") and not Path(data["urdf"]).is_absolute():
        data["urdf"] = str((source.parent / data["urdf"]).resolve())
    for key, value in changes.items():
        if value is None:
            data.pop(key)
        else:
            data[key] = value
    path = directory / source.name
    path.write_text(yaml.safe_dump(data))
    return path


def node_env() -> dict:
    """The environment for a node (or ROS client) process started by a test: the packages from the source tree,
    discovery kept on this machine, output unbuffered so a log shows what happened up to a hang."""
    env = dict(os.environ)
    env["PYTHONPATH"] = SOURCE_PATH + os.pathsep + env.get("PYTHONPATH", "")
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env


# Bullet's and coal's robot-obstacle distances agreed within 0.84 mm near contact (1000 samples, see
# test_robot_model); a disagreement on collision / no collision within this distance is a tie, not an error
CONTACT_TOLERANCE = 3e-3

# HSR_FACTS.md, kinematic chain table: hardware position limits and maximum velocities of the planning joints
HSR_POSITION_LIMITS = {
    "arm_lift_joint": (0.0, 0.69),
    "arm_flex_joint": (-2.62, 0.0),
    "arm_roll_joint": (-2.09, 3.84),
    "wrist_flex_joint": (-1.92, 1.22),
    "wrist_roll_joint": (-1.92, 3.67),
}
HSR_HARDWARE_VELOCITY = {
    "odom_x": 0.2,
    "odom_y": 0.2,
    "odom_t": 1.0,
    "arm_lift_joint": 0.2,
    "arm_flex_joint": 1.2,
    "arm_roll_joint": 2.0,
    "wrist_flex_joint": 1.5,
    "wrist_roll_joint": 1.5,
}
# HSR_FACTS.md, "Limits Toyota's own planners use"
HSR_PLANNER_VELOCITY = {
    "odom_x": 0.2,
    "odom_y": 0.2,
    "odom_t": 1.0,
    "arm_lift_joint": 0.15,
    "arm_flex_joint": 1.0,
    "arm_roll_joint": 1.0,
    "wrist_flex_joint": 1.0,
    "wrist_roll_joint": 1.0,
}
HSR_PLANNER_ACCELERATION = {
    "odom_x": 0.05,
    "odom_y": 0.05,
    "arm_lift_joint": 0.15,
    "arm_flex_joint": 1.0,
    "arm_roll_joint": 1.0,
    "wrist_flex_joint": 1.0,
    "wrist_roll_joint": 1.0,
}


@dataclass(frozen=True)
class WorldGeometry:
    """A world obstacle as the robot model's collision checker takes it."""

    name: str
    geometry: coal.CollisionGeometry
    X_WG: np.ndarray


def pose(xyz: Iterable[float], rpy: Iterable[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """4x4 transform from a translation and URDF-style roll, pitch, yaw (fixed axes x, y, z)."""
    X = np.eye(4)
    X[:3, :3] = Rotation.from_euler("xyz", list(rpy)).as_matrix()
    X[:3, 3] = list(xyz)
    return X


def box(name: str, size: Iterable[float], X_WG: np.ndarray) -> WorldGeometry:
    sx, sy, sz = size
    return WorldGeometry(name, coal.Box(sx, sy, sz), X_WG)


def cylinder(name: str, radius: float, length: float, X_WG: np.ndarray) -> WorldGeometry:
    return WorldGeometry(name, coal.Cylinder(radius, length), X_WG)


def point_in_boxes(boxes: Iterable[WorldGeometry]) -> Callable[[np.ndarray], str | None]:
    """The IK precondition g_prec: the name of the box that contains the point, None when it is in free space."""
    boxes = list(boxes)

    def inside(point: np.ndarray) -> str | None:
        for item in boxes:
            X_GW = np.linalg.inv(item.X_WG)
            local = X_GW[:3, :3] @ point + X_GW[:3, 3]
            if np.all(np.abs(local) <= item.geometry.halfSide):
                return item.name
        return None

    return inside


def geometry_links(robot: RobotModel) -> dict[str, str]:
    """Collision geometry name -> the URDF link that carries it."""
    return {obj.name: robot.model.frames[obj.parentFrame].name for obj in robot.geometry_model.geometryObjects}


def checked_link_pairs(robot: RobotModel) -> list[tuple[str, str]]:
    """Every pair of links with geometry that self-collision checking must look at (not adjacent, not ignored)."""
    links = sorted(set(geometry_links(robot).values()))
    allowed = robot.allowed_link_pairs()
    return [(a, b) for i, a in enumerate(links) for b in links[i + 1 :] if frozenset((a, b)) not in allowed]


def _transform(position, quaternion) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = np.reshape(p.getMatrixFromQuaternion(quaternion), (3, 3))
    X[:3, 3] = position
    return X


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle (rad) of the rotation that takes R_a to R_b."""
    return float(Rotation.from_matrix(R_a.T @ R_b).magnitude())


@dataclass
class PybulletRobot:
    """A robot loaded in its own pybullet DIRECT client (fixed base: the planar base joints are URDF joints)."""

    client: int
    body: int
    joint_index: dict[str, int]
    link_index: dict[str, int]  # URDF link name -> pybullet link index (root link: -1)

    def set_joints(self, values: dict[str, float]) -> None:
        for name, value in values.items():
            p.resetJointState(self.body, self.joint_index[name], value, physicsClientId=self.client)

    def link_pose(self, link: str) -> np.ndarray:
        """X_WL of the URDF link frame (worldLinkFrame, not the inertial frame)."""
        index = self.link_index[link]
        if index == -1:
            return _transform(*p.getBasePositionAndOrientation(self.body, physicsClientId=self.client))
        state = p.getLinkState(self.body, index, computeForwardKinematics=True, physicsClientId=self.client)
        return _transform(state[4], state[5])

    def add_obstacle(self, item: WorldGeometry) -> int:
        """The same primitive as the coal geometry, as a static pybullet body."""
        geometry = item.geometry
        if isinstance(geometry, coal.Box):
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(geometry.halfSide), physicsClientId=self.client)
        elif isinstance(geometry, coal.Cylinder):
            shape = p.createCollisionShape(
                p.GEOM_CYLINDER, radius=geometry.radius, height=2 * geometry.halfLength, physicsClientId=self.client
            )
        else:
            raise TypeError(f"obstacle '{item.name}': only coal.Box and coal.Cylinder have a pybullet twin here")
        quaternion = Rotation.from_matrix(item.X_WG[:3, :3]).as_quat()  # x, y, z, w: pybullet's order
        return p.createMultiBody(
            baseMass=0,
            baseCollisionShapeIndex=shape,
            basePosition=list(item.X_WG[:3, 3]),
            baseOrientation=list(quaternion),
            physicsClientId=self.client,
        )

    def world_distance(self, obstacles: Iterable[int], max_distance: float) -> float:
        """Smallest signed distance robot-obstacle Bullet finds within max_distance (inf when nothing is that close)."""
        distances = [
            point[8]
            for obstacle in obstacles
            for point in p.getClosestPoints(self.body, obstacle, max_distance, physicsClientId=self.client)
        ]
        return min(distances, default=math.inf)

    def link_pair_distance(self, link_a: str, link_b: str, max_distance: float) -> float:
        points = p.getClosestPoints(
            self.body,
            self.body,
            max_distance,
            self.link_index[link_a],
            self.link_index[link_b],
            physicsClientId=self.client,
        )
        return min((point[8] for point in points), default=math.inf)

    def self_penetrations(self, checked_pairs: Iterable[tuple[str, str]], depth: float) -> list[tuple[str, str, float]]:
        """Link pairs among checked_pairs that Bullet finds interpenetrating by more than depth."""
        result = []
        for a, b in checked_pairs:
            # a positive query range: with exactly 0 Bullet returned no point for a deep overlap (seen: base/torso)
            distance = self.link_pair_distance(a, b, 0.05)
            if distance < -depth:
                result.append((a, b, distance))
        return result

    def close(self) -> None:
        p.disconnect(self.client)


def _link_mesh_packages(robot: RobotModel, scratch_dir: Path) -> None:
    """Bullet looks up `package://<pkg>/...` meshes next to the URDF file (its search path is not consulted for a
    URDF outside it), so each package the URDF names gets a symlink beside the scratch copy."""
    for package in sorted(set(re.findall(r"package://([^/\"]+)/", robot.urdf_text))):
        candidates = [Path(d) / package for d in robot.config.package_dirs if (Path(d) / package).is_dir()]
        if not candidates:
            raise FileNotFoundError(f"mesh package '{package}' is in none of {robot.config.package_dirs}")
        link = scratch_dir / package
        if not link.exists():
            link.symlink_to(candidates[0], target_is_directory=True)


def load_in_pybullet(robot: RobotModel, scratch_dir: Path) -> PybulletRobot:
    """Loads the robot's URDF text (with the planar base the model added, if any) into a new DIRECT client."""
    client = p.connect(p.DIRECT)
    urdf_file = scratch_dir / f"{robot.config.name}_loaded.urdf"
    urdf_file.write_text(robot.urdf_text)
    _link_mesh_packages(robot, scratch_dir)
    # implicit cylinders: Bullet otherwise replaces URDF cylinders by a tessellated hull, which coal does not
    body = p.loadURDF(str(urdf_file), useFixedBase=True, flags=p.URDF_USE_IMPLICIT_CYLINDER, physicsClientId=client)
    root_link = p.getBodyInfo(body, physicsClientId=client)[0].decode()
    joint_index, link_index = {}, {root_link: -1}
    for index in range(p.getNumJoints(body, physicsClientId=client)):
        info = p.getJointInfo(body, index, physicsClientId=client)
        joint_index[info[1].decode()] = index
        link_index[info[12].decode()] = index
    return PybulletRobot(client, body, joint_index, link_index)


def random_configuration(robot: RobotModel, rng: np.random.Generator, base_extent: float = 2.0) -> np.ndarray:
    """Uniform in the joint limits; base x, y in +-base_extent, yaw in [-pi, pi)."""
    lower = np.where(np.isfinite(robot.lower), robot.lower, -math.pi)
    upper = np.where(np.isfinite(robot.upper), robot.upper, math.pi)
    lower[:2], upper[:2] = -base_extent, base_extent
    return rng.uniform(lower, upper)
