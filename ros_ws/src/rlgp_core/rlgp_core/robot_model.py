"""Robot model of a mobile manipulator on pinocchio + coal (paper Eq. 1: q = [x, y, yaw, q_1 .. q_m]).

Robot-specific facts (which joints form the planar base, the arm, the end-effector frame, collision pairs to
ignore) come from a YAML robot config, so another robot loads without code changes. The pairs to ignore may come
from an SRDF (MoveIt's `<disable_collisions>` entries, the config's `srdf` key) and the config's own
`ignore_collision_pairs` list, which adds to them. The planning state `q` holds
only the base and arm joints; every other URDF joint is held at a fixed value or follows a mimic rule.
"""

from __future__ import annotations

import math
import threading
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Protocol, Sequence

import coal
import numpy as np
import pinocchio as pin

from .errors import ConfigError
from .input_files import MAX_URDF_BYTES, bounded, read_text, read_yaml, shown_path

DEFAULT_SPHERE_OVERSHOOT = (0.02, 0.05, 0.03)  # m: hand, arm, planar discs (the HSR's)


@dataclass(frozen=True)
class RobotConfig:
    name: str
    urdf_path: Path
    package_dirs: tuple[Path, ...]
    base_joints: tuple[str, str, str]
    base_link: str
    add_planar_base: bool
    arm_joints: tuple[str, ...]
    end_effector_frame: str
    gripper_joint: str | None
    gripper_open: float
    gripper_closed: float
    fixed_joint_values: dict[str, float]
    home: dict[str, float]
    ik_seeds: tuple[dict[str, float], ...]
    ignore_pairs: tuple[tuple[str, str], ...]
    velocity_limits: dict[str, float]
    acceleration_limits: dict[str, float]
    base_limits: tuple[float, float]
    source: str = ""
    srdf_path: Path | None = None  # MoveIt SRDF whose <disable_collisions> pairs are never checked
    # the hand as the planner sees it (config 'grasp:'): the hand frame's rotation (rpy) in end_effector_frame, so that
    # its z points along the approach and its y across the fingers; palm -> object centre in a top grasp; fingertips
    # along z. Defaults: the HSR's (its hand_palm_link is such a frame)
    hand_rpy: tuple[float, float, float] | None = None
    grasp_depth: float = 0.08
    fingertip_length: float = 0.094
    # how far the spheres levels 2 and 3 see the robot as may reach beyond its collision geometry (config
    # 'collision_spheres:'): the hand, the rest of the arm, the discs of what only the base moves; coarser is fewer
    # spheres and lighter NLPs, finer lets the robot come closer to furniture
    sphere_overshoot: tuple[float, float, float] = DEFAULT_SPHERE_OVERSHOOT

    @classmethod
    def from_yaml(cls, path: str | Path) -> "RobotConfig":
        path = Path(path)
        data = read_yaml(path, "robot config")
        if not isinstance(data, dict):
            raise ConfigError(f"robot config {path}: expected a mapping at the top level")
        return cls.from_dict(data, path)

    @classmethod
    def from_dict(cls, data: dict, path: Path) -> "RobotConfig":
        def need(key: str, kind: type | tuple[type, ...]):
            if key not in data:
                raise ConfigError(f"robot config {path}: missing field '{key}'")
            value = data[key]
            if not isinstance(value, kind):
                raise ConfigError(f"robot config {path}: field '{key}' must be {kind}, got {value!r}")
            return value

        base = need("planar_base", dict)
        base_joints = tuple(base.get("joints", ()))
        if len(base_joints) != 3:
            raise ConfigError(
                f"robot config {path}: field 'planar_base.joints' needs 3 names [x, y, yaw], got {base_joints}"
            )
        package_dirs = tuple(_resolve(path, _expand_package_dir(p)) for p in data.get("package_dirs", []))
        pairs = tuple(tuple(p) for p in data.get("ignore_collision_pairs", []))
        for pair in pairs:
            if len(pair) != 2:
                raise ConfigError(
                    f"robot config {path}: field 'ignore_collision_pairs': each entry needs 2 link names, got {pair}"
                )
        gripper = data.get("gripper") or {}
        base_limits = tuple(base.get("xy_limits", (-10.0, 10.0)))
        srdf = data.get("srdf")
        if srdf is not None and not isinstance(srdf, str):
            raise ConfigError(f"robot config {path}: field 'srdf' must be a path (a string), got {srdf!r}")
        grasp = data.get("grasp") or {}
        if not isinstance(grasp, dict) or set(grasp) - {"hand_rpy", "depth", "fingertip_length"}:
            raise ConfigError(
                f"robot config {path}: field 'grasp' must be a mapping of hand_rpy, depth and "
                f"fingertip_length, got {grasp!r}"
            )
        try:
            hand_rpy = None if grasp.get("hand_rpy") is None else tuple(float(v) for v in grasp["hand_rpy"])
            depth, fingertip = float(grasp.get("depth", 0.08)), float(grasp.get("fingertip_length", 0.094))
        except (TypeError, ValueError):
            raise ConfigError(f"robot config {path}: field 'grasp' needs numbers, got {grasp!r}") from None
        if (hand_rpy is not None and len(hand_rpy) != 3) or not (0 < depth < 1 and 0 < fingertip < 1):
            raise ConfigError(
                f"robot config {path}: field 'grasp': hand_rpy needs 3 angles, depth and "
                f"fingertip_length metres in (0, 1), got {grasp!r}"
            )
        spheres = data.get("collision_spheres") or {}
        keys = ("hand_overshoot", "arm_overshoot", "planar_overshoot")
        if not isinstance(spheres, dict) or set(spheres) - set(keys):
            raise ConfigError(
                f"robot config {path}: field 'collision_spheres' must be a mapping of {', '.join(keys)}, "
                f"got {spheres!r}"
            )
        try:
            overshoot = tuple(float(spheres.get(key, default)) for key, default in zip(keys, DEFAULT_SPHERE_OVERSHOOT))
        except (TypeError, ValueError):
            raise ConfigError(
                f"robot config {path}: field 'collision_spheres' needs numbers, got {spheres!r}"
            ) from None
        if not all(0 < value < 0.5 for value in overshoot):
            raise ConfigError(
                f"robot config {path}: field 'collision_spheres': overshoots are metres in (0, 0.5), got {spheres!r}"
            )
        return cls(
            name=need("name", str),
            urdf_path=_resolve(path, _expand_package_dir(need("urdf", str))),
            package_dirs=package_dirs,
            base_joints=base_joints,
            base_link=str(base.get("base_link", "base_footprint")),
            add_planar_base=bool(base.get("add_to_urdf", False)),
            arm_joints=tuple(need("arm_joints", list)),
            end_effector_frame=need("end_effector_frame", str),
            gripper_joint=gripper.get("joint"),
            gripper_open=float(gripper.get("open", 0.0)),
            gripper_closed=float(gripper.get("closed", 0.0)),
            fixed_joint_values={str(k): float(v) for k, v in (data.get("fixed_joint_values") or {}).items()},
            home={str(k): float(v) for k, v in (data.get("home") or {}).items()},
            ik_seeds=tuple(
                {str(k): float(v) for k, v in posture.items()}
                for posture in (data.get("ik_seed_postures") or [data.get("home") or {}])
            ),
            ignore_pairs=pairs,
            velocity_limits={str(k): float(v) for k, v in (data.get("velocity_limits") or {}).items()},
            acceleration_limits={str(k): float(v) for k, v in (data.get("acceleration_limits") or {}).items()},
            base_limits=(float(base_limits[0]), float(base_limits[1])),
            source=str(path),
            srdf_path=_resolve(path, _expand_package_dir(srdf)) if srdf else None,
            hand_rpy=hand_rpy,
            grasp_depth=depth,
            fingertip_length=fingertip,
            sphere_overshoot=(overshoot[0], overshoot[1], overshoot[2]),
        )


def _expand_package_dir(text: str) -> str:
    """`{example_robot_data}` names the share folder of the example-robot-data wheel (data only, no module)."""
    if "{example_robot_data}" in text:
        text = text.replace("{example_robot_data}", str(example_robot_data_share()))
    return text


def example_robot_data_share() -> Path:
    import sysconfig

    for key in ("purelib", "platlib"):
        candidate = Path(sysconfig.get_paths()[key]) / "cmeel.prefix" / "share"
        if (candidate / "example-robot-data").is_dir():
            return candidate
    raise ConfigError("example-robot-data is not installed (pip install example-robot-data): needed for the PR2 model")


def _resolve(config_path: Path, text: str) -> Path:
    candidate = Path(text)
    return candidate if candidate.is_absolute() else (config_path.parent / candidate).resolve()


def add_planar_base(urdf_text: str, base_link: str, joint_names: Sequence[str], xy_limit: float = 10.0) -> str:
    """Puts a virtual x / y / yaw chain (prismatic, prismatic, continuous) under `base_link`, as HSR's odom joints."""
    root = ET.fromstring(urdf_text)
    if root.find(f"./link[@name='{base_link}']") is None:
        raise ConfigError(f"planar base: link '{base_link}' is not in the URDF")
    names = ["planar_base_origin", f"{joint_names[0]}_link", f"{joint_names[1]}_link"]
    for name in names:
        link = ET.SubElement(root, "link", name=name)
        if name != names[0]:
            inertial = ET.SubElement(link, "inertial")
            ET.SubElement(inertial, "mass", value="0.01")
            ET.SubElement(inertial, "inertia", ixx="1e-5", ixy="0", ixz="0", iyy="1e-5", iyz="0", izz="1e-5")
    chain = [
        (joint_names[0], "prismatic", names[0], names[1], "1 0 0"),
        (joint_names[1], "prismatic", names[1], names[2], "0 1 0"),
        (joint_names[2], "continuous", names[2], base_link, "0 0 1"),
    ]
    for name, kind, parent, child, axis in chain:
        joint = ET.SubElement(root, "joint", name=name, type=kind)
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=child)
        ET.SubElement(joint, "origin", xyz="0 0 0", rpy="0 0 0")
        ET.SubElement(joint, "axis", xyz=axis)
        limits = {"effort": "1000", "velocity": "1.0"}
        if kind == "prismatic":
            limits.update(lower=str(-xy_limit), upper=str(xy_limit))
        ET.SubElement(joint, "limit", limits)
    return ET.tostring(root, encoding="unicode")


def resolve_mesh_paths(urdf_text: str, urdf_dir: Path, package_dirs: Sequence[Path], source: str = "URDF") -> str:
    """The URDF with every mesh filename made an absolute path, found as pinocchio finds it: `package://<pkg>/<rest>`
    as `<dir>/<pkg>/<rest>` in the first of package_dirs that has it, `file://<path>` as that path, and a relative
    path from the URDF's folder. For a reader that knows no package search path (pybullet loads a copy of the text
    from elsewhere). ConfigError naming the mesh and the folders searched when one is missing."""
    root = ET.fromstring(urdf_text)
    meshes = root.findall(".//mesh[@filename]")
    if not meshes:
        return urdf_text
    for mesh in meshes:
        filename = mesh.attrib["filename"]  # there: the XPath selects meshes with a filename
        if filename.startswith("package://"):
            relative = filename[len("package://") :]
            candidates = [Path(directory) / relative for directory in package_dirs]
        elif filename.startswith("file://"):
            candidates = [Path(filename[len("file://") :])]
        else:
            candidates = [Path(filename) if Path(filename).is_absolute() else urdf_dir / filename]
        found = next((c for c in candidates if c.is_file()), None)
        if found is None:
            searched = [str(d) for d in package_dirs] if filename.startswith("package://") else [str(urdf_dir)]
            raise ConfigError(
                bounded(
                    f"{source}: mesh '{shown_path(filename)}' not found (searched {searched}; "
                    f"a package:// mesh is looked up in the robot config's package_dirs)"
                )
            )
        mesh.set("filename", str(found.resolve()))
    return ET.tostring(root, encoding="unicode")


def read_srdf_disabled_pairs(srdf_path: Path, links: set[str], config_source: str) -> tuple[tuple[str, str], ...]:
    """The link pairs of an SRDF's `<disable_collisions link1=.. link2=..>` entries (MoveIt's format; the same
    entries pinocchio's removeCollisionPairs reads). ConfigError naming the file and the problem for a file that
    cannot be read, is not XML, is not an SRDF (`<robot>` root), has an entry without both links, or names links
    the URDF does not have."""
    what = f"robot config {config_source}: SRDF"
    text = read_text(srdf_path, what)
    name = f"{what} {shown_path(srdf_path)}"
    try:
        root = ET.fromstring(text)
    except ET.ParseError as error:
        line, column = error.position
        raise ConfigError(f"{name}: not valid XML: line {line}, column {column + 1}") from None
    if root.tag != "robot":
        raise ConfigError(f"{name}: not an SRDF: the root element is <{bounded(root.tag, 40)}>, expected <robot>")
    pairs: list[tuple[str, str]] = []
    unknown: set[str] = set()
    for index, entry in enumerate(root.iter("disable_collisions")):
        link1, link2 = entry.get("link1"), entry.get("link2")
        if not link1 or not link2:  # missing (None) or empty
            raise ConfigError(f"{name}: <disable_collisions> entry {index + 1} needs both link1 and link2")
        pair = (link1, link2)
        unknown.update(link for link in pair if link not in links)
        pairs.append(pair)
    if unknown:
        listed = sorted(unknown)
        raise ConfigError(
            bounded(
                f"{name}: <disable_collisions> names {len(listed)} links the URDF does not have: "
                f"{listed[:5]}{' ...' if len(listed) > 5 else ''}"
            )
        )
    return tuple(pairs)


@dataclass(frozen=True)
class MimicRule:
    joint: str
    source: str
    multiplier: float
    offset: float


@dataclass(frozen=True)
class UrdfStructure:
    """What pinocchio does not keep from the URDF: mimic rules and the link tree."""

    mimics: tuple[MimicRule, ...]
    link_parent: dict[str, str] = field(default_factory=dict)

    @classmethod
    def parse(cls, urdf_text: str) -> "UrdfStructure":
        root = ET.fromstring(urdf_text)
        mimics: list[MimicRule] = []
        link_parent: dict[str, str] = {}
        for joint in root.findall("joint"):
            name = _urdf_attribute(joint, "name", "a <joint>")
            link_parent[_urdf_attribute(joint.find("child"), "link", f"joint '{name}': <child>")] = _urdf_attribute(
                joint.find("parent"), "link", f"joint '{name}': <parent>"
            )
            mimic = joint.find("mimic")
            if mimic is not None:
                mimics.append(
                    MimicRule(
                        name,
                        _urdf_attribute(mimic, "joint", f"joint '{name}': <mimic>"),
                        float(mimic.get("multiplier", 1.0)),
                        float(mimic.get("offset", 0.0)),
                    )
                )
        return cls(tuple(mimics), link_parent)


def _urdf_attribute(element: ET.Element | None, key: str, what: str) -> str:
    """The attribute `key` of a URDF element; ConfigError when the element or the attribute is missing (pinocchio,
    which reads the URDF after UrdfStructure.parse, rejects such a file too)."""
    value = None if element is None else element.get(key)
    if value is None:
        raise ConfigError(f"URDF: {what} needs a '{key}' attribute" if element is not None else f"URDF: {what} missing")
    return value


class WorldGeometryLike(Protocol):
    # read-only, so that frozen dataclasses (world.WorldGeometry) match
    @property
    def name(self) -> str: ...
    @property
    def geometry(self) -> object: ...  # coal.CollisionGeometry
    @property
    def X_WG(self) -> np.ndarray: ...


def _is_mesh(geometry: object) -> bool:
    return isinstance(geometry, coal.BVHModelBase)


class RobotModel:
    """Immutable robot description (pinocchio Model + collision GeometryModel) and planning-state conversions.

    Pinocchio's pattern, one Data per user: the kinematics here (frame_pose, ee_position, frame_jacobian) write into
    a Data of the calling thread, made on its first call, so one RobotModel serves every thread; each
    CollisionChecker owns its Data and GeometryData (a checker is one user: do not share one between threads);
    other code that runs pinocchio's algorithms makes its own with new_data().
    """

    def __init__(self, config: RobotConfig):
        self.config = config
        urdf_text = read_text(config.urdf_path, f"robot config {config.source}: URDF", MAX_URDF_BYTES)
        if config.add_planar_base:
            urdf_text = add_planar_base(urdf_text, config.base_link, config.base_joints, config.base_limits[1])
        self.urdf_text = urdf_text
        self.structure = UrdfStructure.parse(urdf_text)
        self.model = pin.buildModelFromXML(urdf_text)
        self._per_thread = threading.local()  # .data: that thread's pinocchio Data (see _data)
        package_dirs = [str(p) for p in config.package_dirs]
        self.geometry_model = pin.buildGeomFromUrdfString(
            self.model, urdf_text, pin.GeometryType.COLLISION, package_dirs=package_dirs
        )
        self._index_joints()
        self.srdf_pairs: tuple[tuple[str, str], ...] = ()
        if config.srdf_path is not None:
            links = {f.name for f in self.model.frames if f.type == pin.FrameType.BODY}
            self.srdf_pairs = read_srdf_disabled_pairs(config.srdf_path, links, config.source)
        self._q_default_full = self._default_full_configuration()

    # ----- joints and limits -------------------------------------------------------------------------------
    def _index_joints(self) -> None:
        model, config = self.model, self.config
        self.joint_names: tuple[str, ...] = tuple(config.base_joints) + tuple(config.arm_joints)
        missing = [n for n in self.joint_names if not model.existJointName(n)]
        if missing:
            raise ConfigError(
                f"robot config {config.source}: joints {missing} are not in the URDF (it has {list(model.names)[1:]})"
            )
        self.nq = len(self.joint_names)
        ids = [model.getJointId(n) for n in self.joint_names]
        self._idx_q = np.array([model.joints[i].idx_q for i in ids])
        self._idx_v = np.array([model.joints[i].idx_v for i in ids])
        self.continuous = np.array([model.joints[i].nq == 2 for i in ids])
        lower = np.array(
            [model.lowerPositionLimit[k] if not c else -np.inf for k, c in zip(self._idx_q, self.continuous)]
        )
        upper = np.array(
            [model.upperPositionLimit[k] if not c else np.inf for k, c in zip(self._idx_q, self.continuous)]
        )
        lower[:2] = np.maximum(lower[:2], config.base_limits[0])
        upper[:2] = np.minimum(upper[:2], config.base_limits[1])
        self.lower, self.upper = lower, upper
        urdf_velocity = np.array([model.velocityLimit[v] for v in self._idx_v])
        self._check_planning_joint_names()
        self.velocity_limits = np.array(
            [config.velocity_limits.get(n, urdf_velocity[k]) for k, n in enumerate(self.joint_names)]
        )
        self.acceleration_limits = np.array([config.acceleration_limits.get(n, np.inf) for n in self.joint_names])
        self.home = np.array([config.home.get(n, 0.0) for n in self.joint_names])
        self.ik_seeds = [np.array([posture.get(n, 0.0) for n in self.joint_names]) for posture in config.ik_seeds]
        self._mimic_rows = []
        for rule in self.structure.mimics:
            if not model.existJointName(rule.joint):
                continue
            target = model.joints[model.getJointId(rule.joint)]
            source_plan = self.joint_names.index(rule.source) if rule.source in self.joint_names else -1
            source_full = model.joints[model.getJointId(rule.source)].idx_q
            self._mimic_rows.append(
                (target.idx_q, target.idx_v, source_plan, source_full, rule.multiplier, rule.offset)
            )
        if not model.existFrame(config.end_effector_frame):
            raise ConfigError(
                f"robot config {config.source}: field 'end_effector_frame': '{config.end_effector_frame}' "
                f"is not a frame of the URDF"
            )
        self.ee_frame_id = self.frame_id(config.end_effector_frame)
        if config.hand_rpy is not None:  # the planner's hand frame, turned in the end-effector frame
            link = model.frames[self.ee_frame_id]
            turned = link.placement * pin.SE3(pin.rpy.rpyToMatrix(*config.hand_rpy), np.zeros(3))
            self.ee_frame_id = model.addFrame(
                pin.Frame(
                    f"{config.end_effector_frame}_hand",
                    link.parentJoint,
                    self.ee_frame_id,
                    turned,
                    pin.FrameType.OP_FRAME,
                )
            )
        self.gripper_index_q = None
        if config.gripper_joint:
            if not model.existJointName(config.gripper_joint):
                raise ConfigError(
                    f"robot config {config.source}: gripper joint '{config.gripper_joint}' is not in the URDF"
                )
            self.gripper_index_q = model.joints[model.getJointId(config.gripper_joint)].idx_q

    def _check_planning_joint_names(self) -> None:
        """Every joint a per-joint field names is a planning joint; limits are positive; ignored links exist."""
        config = self.config
        for field_name in ("home", "velocity_limits", "acceleration_limits"):
            values = getattr(config, field_name)
            unknown = sorted(set(values) - set(self.joint_names))
            if unknown:
                raise ConfigError(
                    f"robot config {config.source}: field '{field_name}' names {unknown}, which are not "
                    f"planning joints (valid: {list(self.joint_names)})"
                )
            if field_name != "home":
                bad = {n: v for n, v in values.items() if not v > 0}
                if bad:
                    raise ConfigError(
                        f"robot config {config.source}: field '{field_name}': limits must be > 0, got {bad}"
                    )
        for posture in config.ik_seeds:
            unknown = sorted(set(posture) - set(self.joint_names))
            if unknown:
                raise ConfigError(
                    f"robot config {config.source}: field 'ik_seed_postures' names {unknown}, which are not "
                    f"planning joints (valid: {list(self.joint_names)})"
                )
        links = {f.name for f in self.model.frames if f.type == pin.FrameType.BODY}
        for pair in config.ignore_pairs:
            unknown = [link for link in pair if link not in links]
            if unknown:
                raise ConfigError(
                    f"robot config {config.source}: field 'ignore_collision_pairs' names unknown links {unknown}"
                )

    def _default_full_configuration(self) -> np.ndarray:
        q = pin.neutral(self.model)
        for name, value in self.config.fixed_joint_values.items():
            if not self.model.existJointName(name):
                raise ConfigError(f"robot config {self.config.source}: fixed_joint_values names unknown joint '{name}'")
            self._write_joint(q, self.model.joints[self.model.getJointId(name)], value)
        return q

    @staticmethod
    def _write_joint(q_full: np.ndarray, joint, value: float) -> None:
        if joint.nq == 2:
            q_full[joint.idx_q], q_full[joint.idx_q + 1] = math.cos(value), math.sin(value)
        else:
            q_full[joint.idx_q] = value

    def urdf_text_for_loading_elsewhere(self) -> str:
        """urdf_text with absolute mesh paths (resolve_mesh_paths): what a simulator loads from a copy of the file."""
        config = self.config
        return resolve_mesh_paths(
            self.urdf_text,
            config.urdf_path.parent,
            config.package_dirs,
            f"robot config {config.source}: URDF {shown_path(config.urdf_path)}",
        )

    def frame_id(self, name: str) -> int:
        if not self.model.existFrame(name):
            raise ConfigError(f"robot {self.config.name}: unknown frame '{name}'")
        return self.model.getFrameId(name)

    def moved_by_gripper(self, joint: int) -> bool:
        """Whether the gripper joint, or a joint mimicking it, is this pinocchio joint or one it hangs below."""
        gripper = self.config.gripper_joint
        if not gripper:
            return False
        driven = {gripper} | {rule.joint for rule in self.structure.mimics if rule.source == gripper}
        while joint > 0:
            if self.model.names[joint] in driven:
                return True
            joint = self.model.parents[joint]
        return False

    def fingertip_joints(self) -> tuple[str, ...]:
        """The joints that move the fingertips: moved by the gripper, their link carries collision geometry with no
        other such link below it (HSR: the two prismatic fingers; PR2: the two finger tips, not the proximal
        fingers or the geometry-less parallel links)."""
        model = self.model
        fingers = {o.parentJoint for o in self.geometry_model.geometryObjects if self.moved_by_gripper(o.parentJoint)}

        def below(joint: int, ancestor: int) -> bool:
            while joint > 0:
                joint = model.parents[joint]
                if joint == ancestor:
                    return True
            return False

        return tuple(
            model.names[j] for j in sorted(fingers) if not any(below(other, j) for other in fingers if other != j)
        )

    def fingertip_geometries(self) -> list[int]:
        """Indices in the geometry model of the collision geometries on the fingertip joints."""
        tips = {self.model.getJointId(name) for name in self.fingertip_joints()}
        return [k for k, o in enumerate(self.geometry_model.geometryObjects) if o.parentJoint in tips]

    def full_configuration(self, q: np.ndarray, gripper: float | None = None) -> np.ndarray:
        """Planning q -> pinocchio configuration (continuous joints as cos/sin, mimics applied)."""
        q_full = self._q_default_full.copy()
        scalar = ~self.continuous
        q_full[self._idx_q[scalar]] = q[scalar]
        if self.continuous.any():
            angles = q[self.continuous]
            q_full[self._idx_q[self.continuous]] = np.cos(angles)
            q_full[self._idx_q[self.continuous] + 1] = np.sin(angles)
        if gripper is not None and self.gripper_index_q is not None:
            q_full[self.gripper_index_q] = gripper
        for target_q, _, source_plan, source_full, multiplier, offset in self._mimic_rows:
            source = q[source_plan] if source_plan >= 0 else q_full[source_full]
            q_full[target_q] = multiplier * source + offset
        return q_full

    def full_joint_values(self, q: np.ndarray, gripper: float | None = None) -> dict[str, float]:
        """Every 1-DoF joint value by URDF name (continuous joints as angles): what a simulator sets."""
        q_full = self.full_configuration(q, gripper)
        values = {}
        for joint_id in range(1, self.model.njoints):
            joint = self.model.joints[joint_id]
            if joint.nq == 2:
                values[self.model.names[joint_id]] = math.atan2(q_full[joint.idx_q + 1], q_full[joint.idx_q])
            elif joint.nq == 1:
                values[self.model.names[joint_id]] = float(q_full[joint.idx_q])
        return values

    # ----- kinematics --------------------------------------------------------------------------------------
    def new_data(self) -> pin.Data:
        """A pinocchio Data of this model for one user: the scratch memory every algorithm writes."""
        return self.model.createData()

    @property
    def _data(self) -> pin.Data:
        data = getattr(self._per_thread, "data", None)
        if data is None:
            data = self._per_thread.data = self.new_data()
        return data

    def frame_pose(self, q: np.ndarray, frame: str | int | None = None) -> np.ndarray:
        """X_WF (4x4) of a frame (default: the end effector)."""
        frame_id = self.ee_frame_id if frame is None else (frame if isinstance(frame, int) else self.frame_id(frame))
        data = self._data
        pin.framesForwardKinematics(self.model, data, self.full_configuration(q))
        return data.oMf[frame_id].homogeneous.copy()

    def ee_position(self, q: np.ndarray) -> np.ndarray:
        data = self._data
        pin.forwardKinematics(self.model, data, self.full_configuration(q))
        return pin.updateFramePlacement(self.model, data, self.ee_frame_id).translation.copy()

    def frame_jacobian(self, q: np.ndarray, frame: str | int | None = None) -> np.ndarray:
        """6 x nq Jacobian (linear; angular) of a frame in the world-aligned frame, w.r.t. the planning joints."""
        frame_id = self.ee_frame_id if frame is None else (frame if isinstance(frame, int) else self.frame_id(frame))
        q_full = self.full_configuration(q)
        jacobian_full = pin.computeFrameJacobian(self.model, self._data, q_full, frame_id, pin.LOCAL_WORLD_ALIGNED)
        jacobian = jacobian_full[:, self._idx_v].copy()
        for _, target_v, source_plan, _, multiplier, _ in self._mimic_rows:
            if source_plan >= 0:
                jacobian[:, source_plan] += multiplier * jacobian_full[:, target_v]
        return jacobian

    def ee_position_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        jacobian = self.frame_jacobian(q)  # leaves the frame placements of q in this thread's Data
        return self._data.oMf[self.ee_frame_id].translation.copy(), jacobian[:3]

    # ----- configuration space -----------------------------------------------------------------------------
    def difference(self, q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
        """q2 - q1 with continuous joints (the yaw) taking the short way round."""
        delta = np.asarray(q2, float) - np.asarray(q1, float)
        delta[self.continuous] = (delta[self.continuous] + np.pi) % (2 * np.pi) - np.pi
        return delta

    def distance(self, q1: np.ndarray, q2: np.ndarray) -> float:
        return float(np.linalg.norm(self.difference(q1, q2)))

    def interpolate(self, q1: np.ndarray, q2: np.ndarray, steps: int) -> np.ndarray:
        """(steps + 1) x nq configurations from q1 to q2 inclusive, yaw along the short arc."""
        s = np.linspace(0.0, 1.0, steps + 1)[:, None]
        path = np.asarray(q1, float) + s * self.difference(q1, q2)
        # q1 + (q2 - q1) need not round back to q2: end on the node itself (the yaw stays on the continuous arc)
        path[-1, ~self.continuous] = np.asarray(q2, float)[~self.continuous]
        return path

    def within_limits(self, q: np.ndarray, tolerance: float = 1e-9) -> bool:
        return bool(np.all(q >= self.lower - tolerance) and np.all(q <= self.upper + tolerance))

    def clip(self, q: np.ndarray) -> np.ndarray:
        return np.clip(q, self.lower, self.upper)

    def base_pose(self, q: np.ndarray) -> tuple[float, float, float]:
        return float(q[0]), float(q[1]), float(q[2])

    # ----- collision ---------------------------------------------------------------------------------------
    def allowed_link_pairs(self) -> set[frozenset[str]]:
        """Link pairs never checked: parent-child links (through geometry-less links), the SRDF's disabled pairs
        and the config's list."""
        links_with_geometry = {self.model.frames[g.parentFrame].name for g in self.geometry_model.geometryObjects}
        parent = self.structure.link_parent

        def nearest_geometry_ancestor(link: str) -> str | None:
            ancestor = parent.get(link)
            while ancestor is not None and ancestor not in links_with_geometry:
                ancestor = parent.get(ancestor)
            return ancestor

        allowed = {
            frozenset((link, ancestor))
            for link in links_with_geometry
            if (ancestor := nearest_geometry_ancestor(link)) is not None
        }
        for a, b in self.srdf_pairs + self.config.ignore_pairs:
            allowed.add(frozenset((a, b)))
        return allowed

    def collision_checker(
        self,
        world: Iterable[WorldGeometryLike] = (),
        *,
        padding: float = 0.0,
        attached: Iterable[tuple[str, object, np.ndarray]] = (),
        self_collision: bool = True,
    ) -> "CollisionChecker":
        return CollisionChecker(
            self, list(world), padding=padding, attached=list(attached), self_collision=self_collision
        )


class CollisionChecker:
    """Robot-vs-world and self-collision on one pinocchio GeometryModel (robot, attached and world geometries).

    Built once per world state (the world changes at kinematic switches, not per check), so each check is a single
    call into coal. `attached` objects ride on the end-effector frame (pose X_EG in that frame): a held object.
    """

    def __init__(
        self,
        robot: RobotModel,
        world: list[WorldGeometryLike],
        *,
        padding: float,
        attached: list[tuple[str, object, np.ndarray]],
        self_collision: bool,
    ):
        self.robot = robot
        self.padding = padding
        model = robot.model
        geometry_model = pin.GeometryModel()
        robot_ids, link_of = [], {}
        for obj in robot.geometry_model.geometryObjects:
            index = geometry_model.addGeometryObject(pin.GeometryObject(obj))
            robot_ids.append(index)
            link_of[index] = model.frames[obj.parentFrame].name
        ee_frame = model.frames[robot.ee_frame_id]
        attached_ids = []
        for name, geometry, X_EG in attached:
            placement = ee_frame.placement * pin.SE3(np.asarray(X_EG))
            index = geometry_model.addGeometryObject(
                pin.GeometryObject(f"attached/{name}", ee_frame.parentJoint, robot.ee_frame_id, placement, geometry)
            )
            attached_ids.append(index)
        world_ids = []
        for item in world:
            index = geometry_model.addGeometryObject(
                pin.GeometryObject(f"world/{item.name}", 0, 0, pin.SE3(np.asarray(item.X_WG)), item.geometry)
            )
            world_ids.append(index)
        allowed = robot.allowed_link_pairs()
        hand_links = self._hand_links(robot)
        pairs = []
        if self_collision:
            for i, a in enumerate(robot_ids):
                for b in robot_ids[i + 1 :]:
                    if link_of[a] != link_of[b] and frozenset((link_of[a], link_of[b])) not in allowed:
                        pairs.append((a, b))
        for body in robot_ids + attached_ids:
            for obstacle in world_ids:
                pairs.append((body, obstacle))
        for held in attached_ids:
            pairs.extend((held, a) for a in robot_ids if link_of[a] not in hand_links)
        for a, b in pairs:
            geometry_model.addCollisionPair(pin.CollisionPair(a, b))
        self.geometry_model = geometry_model
        self.data = robot.new_data()  # this checker's own: checkers of one robot run in several threads
        self.geometry_data = pin.GeometryData(geometry_model)
        self._mesh_pair = [
            _is_mesh(geometry_model.geometryObjects[p.first].geometry)
            or _is_mesh(geometry_model.geometryObjects[p.second].geometry)
            for p in geometry_model.collisionPairs
        ]
        for k, request in enumerate(self.geometry_data.collisionRequests):
            request.security_margin = self._margin(k, padding)
        self.num_world = len(world_ids)
        self._names = [o.name for o in geometry_model.geometryObjects]

    def pad_pairs(self, padding_of: Callable[[str, str], float | None]) -> None:
        """Per-pair security margins: padding_of(first, second geometry name) for each checked pair (robot
        geometries by name, 'attached/<name>', 'world/<name>'); None keeps the checker's padding. A pair collides
        when its distance is below its margin."""
        for k, pair in enumerate(self.geometry_model.collisionPairs):
            value = padding_of(self._names[pair.first], self._names[pair.second])
            if value is not None:
                self.geometry_data.collisionRequests[k].security_margin = self._margin(k, value)

    def _margin(self, pair: int, value: float) -> float:
        """coal takes no negative security margin (allowed penetration) with a mesh (BVH) in the pair: there
        touching counts as collision (0)."""
        return max(value, 0.0) if self._mesh_pair[pair] else value

    @staticmethod
    def _hand_links(robot: RobotModel) -> set[str]:
        """Links that may touch a held object: the end-effector link and everything below it (fingers)."""
        ee_link = robot.config.end_effector_frame  # the link (the planner's hand frame may be turned in it)
        parent = robot.structure.link_parent
        hand = {ee_link}
        for link in parent:
            ancestor = link
            while ancestor in parent:
                ancestor = parent[ancestor]
                if ancestor == ee_link:
                    hand.add(link)
                    break
        # the wrist link that carries the palm also touches what the hand holds
        if ee_link in parent:
            hand.add(parent[ee_link])
        return hand

    def _update(self, q: np.ndarray, gripper: float | None) -> None:
        pin.updateGeometryPlacements(
            self.robot.model,
            self.data,
            self.geometry_model,
            self.geometry_data,
            self.robot.full_configuration(q, gripper),
        )

    def in_collision(self, q: np.ndarray, gripper: float | None = None) -> bool:
        self._update(q, gripper)
        return bool(pin.computeCollisions(self.geometry_model, self.geometry_data, True))

    def colliding_pairs(self, q: np.ndarray, gripper: float | None = None) -> list[tuple[str, str]]:
        self._update(q, gripper)
        pin.computeCollisions(self.geometry_model, self.geometry_data, False)
        result = []
        for k, pair in enumerate(self.geometry_model.collisionPairs):
            if self.geometry_data.collisionResults[k].isCollision():
                result.append((self._names[pair.first], self._names[pair.second]))
        return result

    def min_distance(self, q: np.ndarray, gripper: float | None = None) -> tuple[float, tuple[str, str]]:
        """Smallest signed distance over all checked pairs (negative: penetration) and the pair."""
        self._update(q, gripper)
        pin.computeDistances(self.geometry_model, self.geometry_data)
        distances = [r.min_distance for r in self.geometry_data.distanceResults]
        k = int(np.argmin(distances))
        pair = self.geometry_model.collisionPairs[k]
        return float(distances[k]), (self._names[pair.first], self._names[pair.second])

    def path_free(self, q1: np.ndarray, q2: np.ndarray, steps: int) -> bool:
        """True when every one of the steps + 1 interpolated configurations is collision-free (midpoints first)."""
        configurations = self.robot.interpolate(q1, q2, steps)
        for index in _bisection_order(len(configurations)):
            if self.in_collision(configurations[index]):
                return False
        return True


def _bisection_order(count: int) -> list[int]:
    """Indices 0..count-1 ordered coarse-to-fine, so a colliding edge is usually found after a few checks."""
    order, seen = [], set()
    stride = 1
    while stride < count:
        stride *= 2
    while stride >= 1:
        for index in range(0, count, stride):
            if index not in seen:
                seen.add(index)
                order.append(index)
        stride //= 2
    # the ends are known to be valid nodes most of the time: check them last
    order.sort(key=lambda i: (i in (0, count - 1),))
    return order


def load_robot(config_path: str | Path) -> RobotModel:
    return RobotModel(RobotConfig.from_yaml(config_path))
