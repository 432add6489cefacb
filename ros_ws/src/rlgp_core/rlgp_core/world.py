"""World (scene) model: furniture, movable objects and drawers, read from and written to YAML.

A scene file is validated into a canonical spec (plain dicts, floats, lists); the World is built from
that spec, so `to_dict()`, `save_world()` and `fingerprint()` are exact and a kinematic switch
(`with_object_pose`, `with_drawer_opening`) is an edit of the spec followed by a rebuild.

Frames: furniture (table, wall, tray, cabinet) has its frame at the bottom centre of its footprint;
an object has its frame at its geometric centre; a drawer frame D sits at the bottom centre of the
drawer box with +x along the opening axis (the knob is on the +x face). Poses are xyz + rpy
(fixed axes, R = Rz(yaw) Ry(pitch) Rx(roll), the URDF convention). Lengths in metres.

Back ends: coal geometries (`World.collision_geometries`) for the robot's collision model, an exact
box/cylinder point test (`World.point_in_obstacle`); the simulator loads a World into pybullet
(rlgp_bringup_scripts/pybullet_scene.py).

Scene file (every field required unless marked optional; names: letters, digits, '_', '-'; unique):
    name: sorting
    workspace: {min: [x, y, z], max: [x, y, z]}      # holds every body, region and the robot start
    robot_start: {x: 0.0, y: 0.0, yaw: 0.0}
    regions: [{name, min: [3], max: [3]}]            # end-effector sampling boxes (paper Sec. IV-A)
    bodies:                                          # pose: {xyz: [3], rpy: [3]}; colour: a PALETTE name
      - {name, kind: table, pose, size: [sx, sy, top height], top_thickness, leg_size (top overhang), colour}
      - {name, kind: wall, pose, size: [sx, sy, sz], colour}
      - {name, kind: tray, pose, size: [sx, sy, rim height], wall_thickness, colour, capacity (optional)}
      - {name, kind: object, shape: box, pose, size: [sx, sy, sz], colour}
      - {name, kind: object, shape: cylinder, pose, radius, height, colour}
      - {name, kind: cabinet, pose, steps: [{size: [3], offset: [bottom centre, cabinet frame]}], colour,
         drawer (optional): {name, size: [width, depth, height], offset: [bottom centre], axis: [horizontal],
                             max_opening, opening, wall_thickness, colour, knob: {name, radius, length},
                             capacity (optional)}}
    goal: [[on, object, table|tray|cabinet], [in, object, drawer], [closed, drawer], [open, drawer]]
A cabinet builds an open-front housing ("carcass_*" parts) around its drawer with DRAWER_CLEARANCE.
capacity: the most objects a tray or drawer holds at once (an integer >= 1). Without it, a container holds as many
as the goal puts into it, at least one: a tray is sized for the objects meant for it, and an object parked in
another colour's tray on the way is a detour no one asked for (World.capacity).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Iterable, Mapping, Sequence

import coal
import numpy as np
import yaml
from numpy.typing import ArrayLike

from .errors import ConfigError, QueryError
from .input_files import NoAliasLoader, bounded, parse_yaml, read_text, shown_path

PALETTE: Mapping[str, tuple[float, float, float, float]] = MappingProxyType(
    {
        "red": (0.85, 0.15, 0.15, 1.0),
        "green": (0.20, 0.65, 0.25, 1.0),
        "blue": (0.15, 0.35, 0.85, 1.0),
        "yellow": (0.95, 0.85, 0.15, 1.0),
        "orange": (0.95, 0.55, 0.10, 1.0),
        "purple": (0.55, 0.25, 0.70, 1.0),
        "grey": (0.60, 0.60, 0.60, 1.0),
        "white": (0.95, 0.95, 0.95, 1.0),
        "brown": (0.55, 0.35, 0.20, 1.0),
        "black": (0.10, 0.10, 0.10, 1.0),
    }
)
BODY_KINDS = ("table", "wall", "tray", "object", "cabinet")
SHAPES = ("box", "cylinder")
# predicate -> kinds allowed for each argument ("drawer" is a cabinet's drawer, not a body kind)
GOAL_PREDICATES: Mapping[str, tuple[tuple[str, ...], ...]] = MappingProxyType(
    {
        "on": (("object",), ("table", "tray", "cabinet")),
        "in": (("object",), ("drawer",)),
        "closed": (("drawer",),),
        "open": (("drawer",),),
    }
)
OVERLAP_TOLERANCE = 1e-3  # a resting object touches its support; only deeper interpenetration is an error
DRAWER_CLEARANCE = 0.005  # gap between a drawer and the carcass the cabinet builds around it
KNOB_COLOUR = "black"
_NAME_PATTERN = re.compile(r"^[A-Za-z][A-Za-z0-9_\-]*$")
_SUPPORT_TOLERANCE = 0.005  # an object whose bottom is this close to a drawer floor rides with the drawer
_BOUNDS_TOLERANCE = 1e-6


# ----------------------------------------------------------------------------- poses


def rotation_from_rpy(rpy: Sequence[float]) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (URDF fixed-axis convention)."""
    roll, pitch, yaw = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rpy_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of rotation_from_rpy; at pitch = +-pi/2 only roll -+ yaw is defined, so yaw is set to 0."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) > 1e-9:
        return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])
    sign = 1.0 if R[2, 0] < 0.0 else -1.0
    return math.atan2(sign * R[0, 1], R[1, 1]), pitch, 0.0


def X_from_xyz_rpy(xyz: Sequence[float], rpy: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = rotation_from_rpy(rpy)
    X[:3, 3] = np.asarray(xyz, dtype=float)
    return X


def xyz_rpy_from_X(X: np.ndarray) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    return (float(X[0, 3]), float(X[1, 3]), float(X[2, 3])), rpy_from_rotation(X[:3, :3])


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.flags.writeable = False
    return array


# ----------------------------------------------------------------------------- value objects


@dataclass(frozen=True, eq=False)
class Primitive:
    """One box (size = full extents sx, sy, sz) or z-aligned cylinder (size = radius, height) of a body, in the body
    frame."""

    name: str
    shape: str
    size: tuple[float, ...]
    X_BP: np.ndarray
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True, eq=False)
class Body:
    name: str
    kind: str
    X_WB: np.ndarray
    primitives: tuple[Primitive, ...]
    colour: str
    movable: bool


@dataclass(frozen=True, eq=False)
class Drawer:
    """A drawer sliding out of its cabinet along axis_W; primitives are in the drawer frame D."""

    name: str
    cabinet: str
    axis_W: np.ndarray
    max_opening: float
    primitives: tuple[Primitive, ...]
    X_WD0: np.ndarray
    knob_name: str
    opening: float

    @property
    def X_WD(self) -> np.ndarray:
        """Drawer pose at its current opening."""
        X_WD = self.X_WD0.copy()
        X_WD[:3, 3] += self.opening * self.axis_W
        return X_WD


@dataclass(frozen=True, eq=False)
class Region:
    """Axis-aligned task-space box where the reachability graph samples end-effector positions."""

    name: str
    lo: np.ndarray
    hi: np.ndarray


@dataclass(frozen=True, eq=False)
class WorldGeometry:
    name: str  # '<body or drawer>/<primitive>', unique in the world
    body: str  # owning body, or drawer name for drawer parts
    geometry: coal.CollisionGeometry
    X_WG: np.ndarray
    primitive: Primitive  # shape, size and colour the geometry was built from


# ----------------------------------------------------------------------------- file parsing


def _config_error(source: str, owner: str, field: str, message: str) -> ConfigError:
    parts = [source] + ([owner] if owner else []) + ([f"field '{field}'"] if field else [])
    return ConfigError(": ".join(parts + [message]))


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class _Fields:
    """Typed reads from one mapping of a scene file; every error names the file, the owner and the field."""

    def __init__(self, data: Any, source: str, owner: str, path: str = ""):
        self.source, self.owner, self.path = source, owner, path
        if not isinstance(data, Mapping):
            raise _config_error(source, owner, path, f"expected a mapping, got {data!r}")
        self.data = data

    def field(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def fail(self, key: str, message: str) -> ConfigError:
        return _config_error(self.source, self.owner, self.field(key), message)

    def check_keys(self, required: Iterable[str], optional: Iterable[str] = ()) -> None:
        required, optional = tuple(required), tuple(optional)
        for key in required:
            if key not in self.data:
                raise self.fail(key, f"missing (required fields: {', '.join(required)})")
        for key in self.data:
            if key not in required and key not in optional:
                raise self.fail(str(key), f"unknown field; valid fields: {', '.join(required + optional)}")

    def number(self, key: str, *, positive: bool = False, nonnegative: bool = False) -> float:
        value = self.data[key]
        if (
            not _is_number(value)
            or not math.isfinite(value)
            or (positive and value <= 0)
            or (nonnegative and value < 0)
        ):
            wanted = "a positive number" if positive else "a number >= 0" if nonnegative else "a finite number"
            raise self.fail(key, f"expected {wanted}, got {value!r}")
        return float(value)

    def vector(self, key: str, length: int = 3, *, positive: bool = False) -> list[float]:
        value = self.data[key]
        if (
            not isinstance(value, (list, tuple))
            or len(value) != length
            or not all(_is_number(v) and math.isfinite(v) and (not positive or v > 0) for v in value)
        ):
            wanted = "positive" if positive else "finite"
            raise self.fail(key, f"expected {length} {wanted} numbers, got {value!r}")
        return [float(v) for v in value]

    def string(self, key: str, choices: Sequence[str] | None = None) -> str:
        value = self.data[key]
        if not isinstance(value, str) or (choices is not None and value not in choices):
            wanted = f"one of {', '.join(choices)}" if choices is not None else "a string"
            raise self.fail(key, f"expected {wanted}, got {value!r}")
        return value

    def name(self, key: str = "name") -> str:
        value = self.data[key]
        if not isinstance(value, str) or not _NAME_PATTERN.match(value):
            raise self.fail(
                key, f"expected a name of letters, digits, '_' or '-' starting with a letter, got {value!r}"
            )
        return value

    def mapping(self, key: str) -> _Fields:
        return _Fields(self.data[key], self.source, self.owner, self.field(key))

    def entries(self, key: str, *, min_length: int = 0) -> list:
        value = self.data[key]
        if not isinstance(value, list) or len(value) < min_length:
            raise self.fail(key, f"expected a list of at least {min_length} mappings, got {value!r}")
        return value

    def mapping_list(self, key: str, *, min_length: int = 0) -> list[_Fields]:
        return [
            _Fields(item, self.source, self.owner, f"{self.field(key)}[{i}]")
            for i, item in enumerate(self.entries(key, min_length=min_length))
        ]


def _parse_pose(fields: _Fields) -> dict:
    pose = fields.mapping("pose")
    pose.check_keys(("xyz", "rpy"))
    return {"xyz": pose.vector("xyz"), "rpy": pose.vector("rpy")}


def _parse_thickness(fields: _Fields, key: str, limit: float, limit_text: str) -> float:
    value = fields.number(key, positive=True)
    if value >= limit:
        raise fields.fail(key, f"expected a positive number below {limit_text} = {limit:g}, got {value!r}")
    return value


def _parse_body(fields: _Fields) -> dict:
    name = fields.name()
    if "kind" not in fields.data:
        raise fields.fail("kind", f"missing (one of {', '.join(BODY_KINDS)})")
    kind = fields.string("kind", BODY_KINDS)
    base = ("name", "kind", "pose")
    if kind == "object":
        shape = fields.string("shape", SHAPES)
        dims = ("size",) if shape == "box" else ("radius", "height")
        fields.check_keys(base + ("shape",) + dims + ("colour",))
    elif kind == "cabinet":
        fields.check_keys(base + ("steps", "colour"), optional=("drawer",))
    else:
        extra = {"table": ("size", "top_thickness", "leg_size"), "wall": ("size",), "tray": ("size", "wall_thickness")}[
            kind
        ]
        fields.check_keys(base + extra + ("colour",), optional=("capacity",) if kind == "tray" else ())
    spec: dict[str, Any] = {"name": name, "kind": kind}
    if kind == "object":
        spec["shape"] = shape
    spec["pose"] = _parse_pose(fields)
    if kind == "table":
        sx, sy, sz = spec["size"] = fields.vector("size", positive=True)
        spec["top_thickness"] = _parse_thickness(fields, "top_thickness", sz, "the table height size[2]")
        spec["leg_size"] = _parse_thickness(fields, "leg_size", min(sx, sy) / 2, "half the smaller footprint side")
    elif kind == "tray":
        sx, sy, sz = spec["size"] = fields.vector("size", positive=True)
        spec["wall_thickness"] = _parse_thickness(
            fields, "wall_thickness", min(sx / 2, sy / 2, sz), "min(size[0]/2, size[1]/2, size[2])"
        )
        _parse_capacity(fields, spec)
    elif kind == "wall" or (kind == "object" and spec["shape"] == "box"):
        spec["size"] = fields.vector("size", positive=True)
    elif kind == "object":
        spec["radius"] = fields.number("radius", positive=True)
        spec["height"] = fields.number("height", positive=True)
    else:
        spec["steps"] = []
        for step in fields.mapping_list("steps", min_length=1):
            step.check_keys(("size", "offset"))
            spec["steps"].append({"size": step.vector("size", positive=True), "offset": step.vector("offset")})
    spec["colour"] = fields.string("colour", tuple(PALETTE))
    if kind == "cabinet" and "drawer" in fields.data:
        spec["drawer"] = _parse_drawer(fields.mapping("drawer"))
    return spec


def _parse_drawer(fields: _Fields) -> dict:
    fields.check_keys(
        ("name", "size", "offset", "axis", "max_opening", "opening", "wall_thickness", "colour", "knob"),
        optional=("capacity",),
    )
    spec: dict[str, Any] = {"name": fields.name()}
    width, depth, height = spec["size"] = fields.vector("size", positive=True)
    spec["offset"] = fields.vector("offset")
    axis = fields.vector("axis")
    if abs(axis[2]) > 1e-9 or math.hypot(axis[0], axis[1]) < 1e-9:
        raise fields.fail("axis", f"expected a horizontal non-zero direction in the cabinet frame, got {axis!r}")
    spec["axis"] = axis
    spec["max_opening"] = max_opening = fields.number("max_opening", positive=True)
    if max_opening > depth:
        raise fields.fail("max_opening", f"expected at most the drawer depth size[1] = {depth:g}, got {max_opening!r}")
    spec["opening"] = opening = fields.number("opening", nonnegative=True)
    if opening > max_opening:
        raise fields.fail("opening", f"expected a number in [0, max_opening = {max_opening:g}], got {opening!r}")
    spec["wall_thickness"] = _parse_thickness(
        fields, "wall_thickness", min(width / 2, depth / 2, height), "min(size[0]/2, size[1]/2, size[2])"
    )
    spec["colour"] = fields.string("colour", tuple(PALETTE))
    knob = fields.mapping("knob")
    knob.check_keys(("name", "radius", "length"))
    spec["knob"] = {
        "name": knob.name(),
        "radius": knob.number("radius", positive=True),
        "length": knob.number("length", positive=True),
    }
    _parse_capacity(fields, spec)
    return spec


def _parse_capacity(fields: _Fields, spec: dict) -> None:
    """The optional capacity goes into the spec only when given, so worlds without one keep their fingerprint."""
    if "capacity" not in fields.data:
        return
    value = fields.data["capacity"]
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise fields.fail("capacity", f"expected an integer >= 1 (objects held at once), got {value!r}")
    spec["capacity"] = value


def _owned_fields(entry: Any, source: str, what: str, index: int) -> _Fields:
    """Fields of a named list entry, reported as e.g. "body 'table1'" (or "body #3" while the name is unusable)."""
    name = entry.get("name") if isinstance(entry, Mapping) else None
    fields = _Fields(entry, source, f"{what} '{name}'" if isinstance(name, str) else f"{what} #{index}")
    if "name" not in entry:
        raise fields.fail("name", f"missing (every {what} needs a name)")
    return fields


def _parse_region(entry: Any, source: str, index: int) -> dict:
    region = _owned_fields(entry, source, "region", index)
    region.check_keys(("name", "min", "max"))
    lo, hi = region.vector("min"), region.vector("max")
    if not all(a < b for a, b in zip(lo, hi)):
        raise region.fail("max", f"expected every component above min {lo!r}, got {hi!r}")
    return {"name": region.name(), "min": lo, "max": hi}


def _parse_world(data: Any, source: str) -> dict:
    top = _Fields(data, source, "")
    top.check_keys(("name", "workspace", "robot_start", "regions", "bodies", "goal"))
    spec: dict[str, Any] = {"name": top.name()}
    workspace = top.mapping("workspace")
    workspace.check_keys(("min", "max"))
    lo, hi = workspace.vector("min"), workspace.vector("max")
    if not all(a < b for a, b in zip(lo, hi)):
        raise workspace.fail("max", f"expected every component above min {lo!r}, got {hi!r}")
    spec["workspace"] = {"min": lo, "max": hi}
    start = top.mapping("robot_start")
    start.check_keys(("x", "y", "yaw"))
    spec["robot_start"] = {key: start.number(key) for key in ("x", "y", "yaw")}
    spec["regions"] = [_parse_region(entry, source, index) for index, entry in enumerate(top.entries("regions"))]
    spec["bodies"] = [
        _parse_body(_owned_fields(entry, source, "body", index))
        for index, entry in enumerate(top.entries("bodies", min_length=1))
    ]
    goal = data["goal"]
    if not isinstance(goal, list):
        raise _config_error(source, "", "goal", f"expected a list of facts like [on, box1, tray1], got {goal!r}")
    spec["goal"] = []
    for index, fact in enumerate(goal):
        if not isinstance(fact, list) or not fact or not all(isinstance(term, str) for term in fact):
            raise _config_error(source, f"goal[{index}]", "goal", f"expected a list of names, got {fact!r}")
        spec["goal"].append(list(fact))
    _check_names(spec, source)
    _check_goal(spec, source)
    return spec


def _check_names(spec: dict, source: str) -> None:
    seen: set[str] = set()

    def claim(name: str, owner: str, field: str) -> None:
        if name in seen:
            raise _config_error(source, owner, field, f"duplicate name {name!r}; names must be unique")
        seen.add(name)

    for body in spec["bodies"]:
        owner = f"body '{body['name']}'"
        claim(body["name"], owner, "name")
        if "drawer" in body:
            claim(body["drawer"]["name"], owner, "drawer.name")
            claim(body["drawer"]["knob"]["name"], owner, "drawer.knob.name")
    region_names: set[str] = set()
    for region in spec["regions"]:
        if region["name"] in region_names:
            raise _config_error(
                source, f"region '{region['name']}'", "name", f"duplicate name {region['name']!r}; names must be unique"
            )
        region_names.add(region["name"])


def _check_goal(spec: dict, source: str) -> None:
    kinds = {body["name"]: body["kind"] for body in spec["bodies"]}
    kinds.update({body["drawer"]["name"]: "drawer" for body in spec["bodies"] if "drawer" in body})
    for index, fact in enumerate(spec["goal"]):
        owner = f"goal[{index}] {fact!r}"
        predicate, arguments = fact[0], fact[1:]
        if predicate not in GOAL_PREDICATES:
            raise _config_error(
                source, owner, "goal", f"unknown predicate {predicate!r}; valid: {', '.join(GOAL_PREDICATES)}"
            )
        allowed = GOAL_PREDICATES[predicate]
        if len(arguments) != len(allowed):
            raise _config_error(
                source, owner, "goal", f"{predicate!r} takes {len(allowed)} names, got {len(arguments)}"
            )
        for argument, kinds_allowed in zip(arguments, allowed):
            if argument not in kinds:
                raise _config_error(source, owner, "goal", f"unknown body {argument!r}; known: {', '.join(kinds)}")
            if kinds[argument] not in kinds_allowed:
                raise _config_error(
                    source,
                    owner,
                    "goal",
                    f"body {argument!r} is a {kinds[argument]}, expected one of {', '.join(kinds_allowed)}",
                )
    containers = {body["name"]: body for body in spec["bodies"]}
    containers.update({body["drawer"]["name"]: body["drawer"] for body in spec["bodies"] if "drawer" in body})
    wanted = Counter(fact[2] for fact in spec["goal"] if fact[0] in ("on", "in"))
    for name, count in sorted(wanted.items()):
        capacity = containers[name].get("capacity")
        if capacity is not None and count > capacity:
            raise _config_error(
                source,
                "",
                "goal",
                f"puts {count} objects into {name!r}, whose capacity is "
                f"{capacity}; raise its capacity or change the goal",
            )


# ----------------------------------------------------------------------------- geometry construction


def _box(name: str, size: Sequence[float], xyz: Sequence[float], rgba, R: np.ndarray | None = None) -> Primitive:
    X = np.eye(4)
    X[:3, 3] = xyz
    if R is not None:
        X[:3, :3] = R
    return Primitive(name, "box", tuple(float(s) for s in size), _frozen(X), rgba)


def _table_primitives(spec: dict, rgba) -> tuple[Primitive, ...]:
    """The top slab on a closed base (the legs joined by an apron down to the floor), inset by leg_size.

    A closed base keeps the robot's wheel disc from sliding between legs under the top: planning stays
    conservative, and no thin leg can slip between the collision checks of a long edge or trajectory step.
    """
    (sx, sy, height), top, leg = spec["size"], spec["top_thickness"], spec["leg_size"]
    base = _box("base", (sx - 2 * leg, sy - 2 * leg, height - top), (0.0, 0.0, (height - top) / 2), rgba)
    return (_box("top", (sx, sy, top), (0.0, 0.0, height - top / 2), rgba), base)


def _open_box(sx: float, sy: float, sz: float, t: float, wall_names: tuple[str, str, str, str], rgba):
    """A floor and four walls of thickness t (walls at +x, -x, +y, -y, named in that order), the floor first."""
    wall_z = t + (sz - t) / 2
    px, nx, py, ny = wall_names
    return (
        _box("floor", (sx, sy, t), (0.0, 0.0, t / 2), rgba),
        _box(px, (t, sy, sz - t), ((sx - t) / 2, 0.0, wall_z), rgba),
        _box(nx, (t, sy, sz - t), (-(sx - t) / 2, 0.0, wall_z), rgba),
        _box(py, (sx - 2 * t, t, sz - t), (0.0, (sy - t) / 2, wall_z), rgba),
        _box(ny, (sx - 2 * t, t, sz - t), (0.0, -(sy - t) / 2, wall_z), rgba),
    )


def _tray_primitives(spec: dict, rgba) -> tuple[Primitive, ...]:
    (sx, sy, sz), t = spec["size"], spec["wall_thickness"]
    return _open_box(sx, sy, sz, t, ("rim_px", "rim_nx", "rim_py", "rim_ny"), rgba)


def _X_CD0(drawer: dict) -> np.ndarray:
    """Closed drawer pose in the cabinet frame: drawer +x along the opening axis."""
    ax, ay, _ = drawer["axis"]
    return X_from_xyz_rpy(drawer["offset"], (0.0, 0.0, math.atan2(ay, ax)))


def _drawer_primitives(drawer: dict, rgba) -> tuple[Primitive, ...]:
    (width, depth, height), t = drawer["size"], drawer["wall_thickness"]
    knob = drawer["knob"]
    knob_X = X_from_xyz_rpy((depth / 2 + knob["length"] / 2, 0.0, height / 2), (0.0, math.pi / 2, 0.0))
    return _open_box(depth, width, height, t, ("front", "back", "left", "right"), rgba) + (
        Primitive(knob["name"], "cylinder", (knob["radius"], knob["length"]), _frozen(knob_X), PALETTE[KNOB_COLOUR]),
    )


def _carcass_primitives(drawer: dict, rgba) -> tuple[Primitive, ...]:
    """Open-front housing around the closed drawer (bottom, top, sides, back), in the cabinet frame."""
    (width, depth, height), t, c = drawer["size"], drawer["wall_thickness"], DRAWER_CLEARANCE
    X_CD0 = _X_CD0(drawer)
    length, centre_x = depth + c + t, -(c + t) / 2
    parts_D = (
        ("carcass_bottom", (length, width + 2 * (c + t), t), (centre_x, 0.0, -c - t / 2)),
        ("carcass_top", (length, width + 2 * (c + t), t), (centre_x, 0.0, height + c + t / 2)),
        ("carcass_left", (length, t, height + 2 * c), (centre_x, width / 2 + c + t / 2, height / 2)),
        ("carcass_right", (length, t, height + 2 * c), (centre_x, -(width / 2 + c + t / 2), height / 2)),
        ("carcass_back", (t, width + 2 * c, height + 2 * c), (-(depth / 2 + c + t / 2), 0.0, height / 2)),
    )
    return tuple(
        _box(name, size, X_CD0[:3, :3] @ np.array(xyz) + X_CD0[:3, 3], rgba, X_CD0[:3, :3])
        for name, size, xyz in parts_D
    )


def _build_body(spec: dict) -> tuple[Body, Drawer | None]:
    kind, rgba = spec["kind"], PALETTE[spec["colour"]]
    X_WB = X_from_xyz_rpy(spec["pose"]["xyz"], spec["pose"]["rpy"])
    drawer = None
    if kind == "table":
        primitives = _table_primitives(spec, rgba)
    elif kind == "tray":
        primitives = _tray_primitives(spec, rgba)
    elif kind == "wall":
        primitives = (_box("panel", spec["size"], (0.0, 0.0, spec["size"][2] / 2), rgba),)
    elif kind == "object" and spec["shape"] == "box":
        primitives = (_box("shape", spec["size"], (0.0, 0.0, 0.0), rgba),)
    elif kind == "object":
        primitives = (Primitive("shape", "cylinder", (spec["radius"], spec["height"]), _frozen(np.eye(4)), rgba),)
    else:
        primitives = tuple(
            _box(f"step{i}", step["size"], np.add(step["offset"], (0.0, 0.0, step["size"][2] / 2)), rgba)
            for i, step in enumerate(spec["steps"])
        )
        if "drawer" in spec:
            d = spec["drawer"]
            primitives += _carcass_primitives(d, rgba)
            X_WD0 = X_WB @ _X_CD0(d)
            drawer = Drawer(
                d["name"],
                spec["name"],
                _frozen(X_WD0[:3, 0]),
                d["max_opening"],
                _drawer_primitives(d, PALETTE[d["colour"]]),
                _frozen(X_WD0),
                d["knob"]["name"],
                d["opening"],
            )
    body = Body(spec["name"], kind, _frozen(X_WB), primitives, spec["colour"], movable=kind == "object")
    return body, drawer


def _coal_geometry(primitive: Primitive) -> coal.CollisionGeometry:
    if primitive.shape == "box":
        return coal.Box(*primitive.size)
    return coal.Cylinder(*primitive.size)


def _aabb(primitive: Primitive, X_WG: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R, centre = X_WG[:3, :3], X_WG[:3, 3]
    if primitive.shape == "box":
        half = np.abs(R) @ (np.array(primitive.size) / 2)
    else:
        radius, height = primitive.size
        axis = R[:, 2]
        half = np.abs(axis) * height / 2 + radius * np.sqrt(np.clip(1.0 - axis**2, 0.0, 1.0))
    return centre - half, centre + half


class _SignedDistance:
    """Exact signed distance from a point to every box and cylinder of the world (negative inside)."""

    def __init__(self, geometries: Sequence[WorldGeometry]):
        self.owners = np.array([g.body for g in geometries], dtype=object)
        self.is_box = np.array([g.primitive.shape == "box" for g in geometries], dtype=bool)
        self.R_GW = np.array([g.X_WG[:3, :3].T for g in geometries]).reshape(-1, 3, 3)
        self.p_WG = np.array([g.X_WG[:3, 3] for g in geometries]).reshape(-1, 3)
        # boxes: half extents; cylinders: (radius, half height, unused)
        self.half = np.array(
            [
                np.array(g.primitive.size) / 2
                if g.primitive.shape == "box"
                else (g.primitive.size[0], g.primitive.size[1] / 2, 0.0)
                for g in geometries
            ]
        ).reshape(-1, 3)

    def __call__(self, x_W: np.ndarray, mask: np.ndarray) -> np.ndarray:
        p_G = np.einsum("nij,nj->ni", self.R_GW[mask], x_W - self.p_WG[mask])
        half, is_box = self.half[mask], self.is_box[mask]
        excess = np.where(
            is_box[:, None],
            np.abs(p_G) - half,
            np.stack(
                [
                    np.hypot(p_G[:, 0], p_G[:, 1]) - half[:, 0],
                    np.abs(p_G[:, 2]) - half[:, 1],
                    np.full(len(p_G), -np.inf),
                ],
                axis=1,
            ),
        )
        outside = np.linalg.norm(np.maximum(excess, 0.0), axis=1)
        return outside + np.minimum(excess.max(axis=1), 0.0)


# ----------------------------------------------------------------------------- the world


@dataclass(frozen=True, eq=False)
class World:
    """A validated scene. Build with load_world / world_from_dict; compare with == (content, not source)."""

    name: str
    source: str
    workspace_lo: np.ndarray
    workspace_hi: np.ndarray
    robot_start: tuple[float, float, float]  # x, y, yaw
    regions: tuple[Region, ...]
    bodies: Mapping[str, Body]
    drawers: Mapping[str, Drawer]
    goal: tuple[tuple[str, ...], ...]
    spec: Mapping[str, Any]  # canonical content; read it through to_dict()
    _geometries: tuple[WorldGeometry, ...]
    _signed_distance: _SignedDistance

    def __eq__(self, other: object) -> bool:
        return isinstance(other, World) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    def to_dict(self) -> dict:
        return copy.deepcopy(dict(self.spec))

    def fingerprint(self) -> str:
        canonical = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canonical.encode()).hexdigest()

    def static_bodies(self) -> list[Body]:
        return [body for body in self.bodies.values() if not body.movable]

    def objects(self) -> list[Body]:
        return [body for body in self.bodies.values() if body.movable]

    def trays(self) -> list[Body]:
        return [body for body in self.bodies.values() if body.kind == "tray"]

    def tables(self) -> list[Body]:
        return [body for body in self.bodies.values() if body.kind == "table"]

    def capacity(self, name: str) -> int | None:
        """The most objects tray or drawer `name` holds at once: its file's capacity, else as many as the goal puts
        into it (at least one); None for tables and cabinets, which hold any number."""
        if name in self.drawers:
            entry = next(body["drawer"] for body in self.spec["bodies"] if body.get("drawer", {}).get("name") == name)
        elif name in self.bodies and self.bodies[name].kind == "tray":
            entry = next(body for body in self.spec["bodies"] if body["name"] == name)
        elif name in self.bodies:
            return None
        else:
            raise QueryError(f"world '{self.name}': no body or drawer {name!r}")
        if "capacity" in entry:
            return int(entry["capacity"])
        return max(1, sum(1 for fact in self.goal if fact[0] in ("on", "in") and fact[2] == name))

    def _excluded_mask(self, include_objects: bool, exclude: Iterable[str]) -> np.ndarray:
        exclude = set(exclude)
        known = set(self.bodies) | set(self.drawers) | {g.name for g in self._geometries}
        unknown = exclude - known
        if unknown:
            raise QueryError(
                f"world '{self.name}': cannot exclude unknown names {sorted(unknown)}; valid: bodies "
                f"{list(self.bodies)}, drawers {list(self.drawers)} or geometry names like 'table1/top'"
            )
        return np.array(
            [
                not (
                    g.body in exclude
                    or g.name in exclude
                    or (not include_objects and g.body in self.bodies and self.bodies[g.body].movable)
                )
                for g in self._geometries
            ],
            dtype=bool,
        )

    def collision_geometries(self, include_objects: bool = True, exclude: Iterable[str] = ()) -> list[WorldGeometry]:
        """Every box/cylinder in world coordinates, drawers at their current opening.

        exclude holds body, drawer or geometry names (e.g. the object in the hand)."""
        mask = self._excluded_mask(include_objects, exclude)
        return [g for g, keep in zip(self._geometries, mask) if keep]

    def point_in_obstacle(
        self, x: ArrayLike, margin: float = 0.0, *, include_objects: bool = True, exclude: Iterable[str] = ()
    ) -> str | None:
        """Name of the body (or drawer) whose geometry, inflated by margin, contains x; None if x is free.

        With several, the one x is deepest in. Exact box/cylinder test, not a mesh approximation."""
        x_W = self._checked_point(x, "point_in_obstacle: x")
        if not (_is_number(margin) and math.isfinite(margin) and margin >= 0):
            raise QueryError(f"world '{self.name}': point_in_obstacle: margin must be a number >= 0, got {margin!r}")
        mask = self._excluded_mask(include_objects, exclude)
        if not mask.any():
            return None
        distances = self._signed_distance(x_W, mask)
        nearest = int(np.argmin(distances))
        return str(self._signed_distance.owners[mask][nearest]) if distances[nearest] <= margin else None

    def in_workspace(self, x: ArrayLike) -> bool:
        """True if x (x, y) or (x, y, z) lies inside the workspace box."""
        point = self._checked_point(x, "in_workspace: x", lengths=(2, 3))
        n = len(point)
        return bool(np.all(point >= self.workspace_lo[:n]) and np.all(point <= self.workspace_hi[:n]))

    def _checked_point(self, x: Any, what: str, lengths: tuple[int, ...] = (3,)) -> np.ndarray:
        try:
            point = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            point = None
        if point is None or point.ndim != 1 or len(point) not in lengths or not np.all(np.isfinite(point)):
            raise QueryError(
                f"world '{self.name}': {what} must be {' or '.join(map(str, lengths))} finite numbers, got {x!r}"
            )
        return point

    def _drawer(self, name: str) -> Drawer:
        if name not in self.drawers:
            raise QueryError(f"world '{self.name}': unknown drawer {name!r}; drawers: {list(self.drawers)}")
        return self.drawers[name]

    def surface_height(self, name: str) -> float:
        """World z of the surface objects rest on: table top, tray floor, drawer floor (at its opening),
        or the top face of a box geometry such as 'cabinet/step1'."""
        if name in self.drawers:
            drawer = self.drawers[name]
            floor = drawer.primitives[0]
            return float((drawer.X_WD @ floor.X_BP @ np.array([0.0, 0.0, floor.size[2] / 2, 1.0]))[2])
        if name in self.bodies and self.bodies[name].kind in ("table", "tray"):
            body = self.bodies[name]
            surface = body.primitives[0]  # the table top / tray floor comes first
            return float((body.X_WB @ surface.X_BP @ np.array([0.0, 0.0, surface.size[2] / 2, 1.0]))[2])
        for geometry in self._geometries:
            if geometry.name == name and geometry.primitive.shape == "box":
                return float((geometry.X_WG @ np.array([0.0, 0.0, geometry.primitive.size[2] / 2, 1.0]))[2])
        raise QueryError(
            f"world '{self.name}': {name!r} has no support surface; valid: tables and trays "
            f"{[b.name for b in self.tables() + self.trays()]}, drawers {list(self.drawers)} or a box "
            f"geometry name like 'cabinet/step0'"
        )

    def knob_position(self, drawer: str) -> np.ndarray:
        """World position of the knob's centre (the grasp point) at the drawer's current opening."""
        d = self._drawer(drawer)
        knob = d.primitives[-1]
        return (d.X_WD @ knob.X_BP)[:3, 3].copy()

    def with_object_pose(self, name: str, X_WB: np.ndarray) -> World:
        """Same world with movable object `name` at pose X_WB (not checked for overlaps: planner states may touch)."""
        if name not in self.bodies or not self.bodies[name].movable:
            raise QueryError(
                f"world '{self.name}': {name!r} is not a movable object; objects: {[b.name for b in self.objects()]}"
            )
        X_WB = np.asarray(X_WB, dtype=float)
        if (
            X_WB.shape != (4, 4)
            or not np.all(np.isfinite(X_WB))
            or not np.allclose(X_WB[3], (0, 0, 0, 1))
            or not np.allclose(X_WB[:3, :3] @ X_WB[:3, :3].T, np.eye(3), atol=1e-6)
            or np.linalg.det(X_WB[:3, :3]) <= 0
        ):
            raise QueryError(
                f"world '{self.name}': with_object_pose({name!r}): X_WB must be a finite 4x4 rigid "
                f"transform (orthonormal rotation, last row 0 0 0 1), got {X_WB.tolist()!r}"
            )
        spec = self.to_dict()
        xyz, rpy = xyz_rpy_from_X(X_WB)
        for body in spec["bodies"]:
            if body["name"] == name:
                body["pose"] = {"xyz": list(xyz), "rpy": list(rpy)}
        return _build_world(spec, self.source)

    def with_drawer_opening(self, name: str, opening: float) -> World:
        """Same world with the drawer pulled out by `opening` metres; objects resting in it move with it."""
        drawer = self._drawer(name)
        if not (_is_number(opening) and math.isfinite(opening) and 0.0 <= opening <= drawer.max_opening):
            raise QueryError(
                f"world '{self.name}': drawer {name!r}: opening must be in [0, {drawer.max_opening:g}], got {opening!r}"
            )
        shift = (float(opening) - drawer.opening) * drawer.axis_W
        riding = set(self._objects_in_drawer(drawer))
        spec = self.to_dict()
        for body in spec["bodies"]:
            if body["name"] == drawer.cabinet:
                body["drawer"]["opening"] = float(opening)
            elif body["name"] in riding:
                body["pose"]["xyz"] = [float(v) for v in np.add(body["pose"]["xyz"], shift)]
        return _build_world(spec, self.source)

    def _objects_in_drawer(self, drawer: Drawer) -> list[str]:
        floor_z = self.surface_height(drawer.name)
        floor = drawer.primitives[0]  # size: drawer depth, width, wall thickness
        inner = np.array(floor.size[:2]) / 2 - floor.size[2]
        X_DW = np.linalg.inv(drawer.X_WD)
        inside = []
        for body in self.objects():
            centre_D = X_DW[:3, :3] @ body.X_WB[:3, 3] + X_DW[:3, 3]
            bottom = min(_aabb(p, body.X_WB @ p.X_BP)[0][2] for p in body.primitives)
            if np.all(np.abs(centre_D[:2]) < inner) and abs(bottom - floor_z) <= _SUPPORT_TOLERANCE:
                inside.append(body.name)
        return inside


def _build_world(spec: dict, source: str) -> World:
    bodies: dict[str, Body] = {}
    drawers: dict[str, Drawer] = {}
    geometries: list[WorldGeometry] = []
    for body_spec in spec["bodies"]:
        body, drawer = _build_body(body_spec)
        bodies[body.name] = body
        geometries += [
            WorldGeometry(f"{body.name}/{p.name}", body.name, _coal_geometry(p), _frozen(body.X_WB @ p.X_BP), p)
            for p in body.primitives
        ]
        if drawer is not None:
            drawers[drawer.name] = drawer
            X_WD = drawer.X_WD
            geometries += [
                WorldGeometry(f"{drawer.name}/{p.name}", drawer.name, _coal_geometry(p), _frozen(X_WD @ p.X_BP), p)
                for p in drawer.primitives
            ]
    start = spec["robot_start"]
    return World(
        name=spec["name"],
        source=source,
        workspace_lo=_frozen(spec["workspace"]["min"]),
        workspace_hi=_frozen(spec["workspace"]["max"]),
        robot_start=(start["x"], start["y"], start["yaw"]),
        regions=tuple(Region(r["name"], _frozen(r["min"]), _frozen(r["max"])) for r in spec["regions"]),
        bodies=MappingProxyType(bodies),
        drawers=MappingProxyType(drawers),
        goal=tuple(tuple(fact) for fact in spec["goal"]),
        spec=MappingProxyType(copy.deepcopy(spec)),
        _geometries=tuple(geometries),
        _signed_distance=_SignedDistance(geometries),
    )


# ----------------------------------------------------------------------------- layout validation


def _owner_field(world: World, owner: str, drawer_field: str) -> tuple[str, str]:
    """(body, field) to blame for a geometry: drawer parts are the cabinet's 'drawer' entry."""
    if owner in world.drawers:
        return world.drawers[owner].cabinet, drawer_field
    return owner, "pose"


def _check_inside_workspace(
    world: World, geometries: Iterable[WorldGeometry], when: str = "", drawer_field: str = "drawer.offset"
) -> None:
    lo, hi = world.workspace_lo - _BOUNDS_TOLERANCE, world.workspace_hi + _BOUNDS_TOLERANCE
    for geometry in geometries:
        g_lo, g_hi = _aabb(geometry.primitive, geometry.X_WG)
        if np.any(g_lo < lo) or np.any(g_hi > hi):
            body, field = _owner_field(world, geometry.body, drawer_field)
            raise _config_error(
                world.source,
                f"body '{body}'",
                field,
                f"geometry '{geometry.name}'{when} spans {np.round(g_lo, 4).tolist()} .. "
                f"{np.round(g_hi, 4).tolist()}, outside the workspace "
                f"{world.workspace_lo.tolist()} .. {world.workspace_hi.tolist()}",
            )


def _penetration(ga: WorldGeometry, gb: WorldGeometry) -> float:
    """Penetration depth (> 0) of two geometries, 0 if they are apart; AABBs filter most pairs cheaply."""
    lo_a, hi_a = _aabb(ga.primitive, ga.X_WG)
    lo_b, hi_b = _aabb(gb.primitive, gb.X_WG)
    if np.any(lo_a > hi_b - OVERLAP_TOLERANCE) or np.any(lo_b > hi_a - OVERLAP_TOLERANCE):
        return 0.0
    distance = coal.distance(
        ga.geometry,
        coal.Transform3s(ga.X_WG[:3, :3], ga.X_WG[:3, 3]),
        gb.geometry,
        coal.Transform3s(gb.X_WG[:3, :3], gb.X_WG[:3, 3]),
        coal.DistanceRequest(),
        coal.DistanceResult(),
    )
    return max(0.0, -distance)


def _check_overlaps(
    world: World,
    first: Sequence[WorldGeometry],
    second: Sequence[WorldGeometry],
    when: str = "",
    drawer_field: str = "drawer.offset",
) -> None:
    for i, a in enumerate(first):
        for b in second[i + 1 :] if first is second else second:
            if a.body == b.body:
                continue
            depth = _penetration(a, b)
            if depth > OVERLAP_TOLERANCE:
                body, field = _owner_field(world, b.body, drawer_field)
                other, _ = _owner_field(world, a.body, drawer_field)
                raise _config_error(
                    world.source,
                    f"body '{body}'",
                    field,
                    f"geometry '{b.name}'{when} penetrates '{a.name}' of body '{other}' by "
                    f"{depth * 1000:.1f} mm; bodies may touch but not interpenetrate more than "
                    f"{OVERLAP_TOLERANCE * 1000:g} mm",
                )


def _check_layout(world: World) -> None:
    geometries = world._geometries
    _check_inside_workspace(world, geometries)
    x, y, _ = world.robot_start
    if not world.in_workspace((x, y)):
        raise _config_error(
            world.source,
            "",
            "robot_start",
            f"({x:g}, {y:g}) lies outside the workspace "
            f"{world.workspace_lo[:2].tolist()} .. "
            f"{world.workspace_hi[:2].tolist()}",
        )
    for region in world.regions:
        below = np.any(region.lo < world.workspace_lo - _BOUNDS_TOLERANCE)
        if below or np.any(region.hi > world.workspace_hi + _BOUNDS_TOLERANCE):
            raise _config_error(
                world.source,
                f"region '{region.name}'",
                "min" if below else "max",
                f"{region.lo.tolist()} .. {region.hi.tolist()} is not inside the workspace "
                f"{world.workspace_lo.tolist()} .. {world.workspace_hi.tolist()}",
            )
    # every pair of bodies (the later one in the file is named as the intruder), then each drawer fully open
    _check_overlaps(world, geometries, geometries)
    for drawer in world.drawers.values():
        opened = world.with_drawer_opening(drawer.name, drawer.max_opening)
        drawer_parts = [g for g in opened._geometries if g.body == drawer.name]
        others = [
            g
            for g in opened._geometries
            if g.body != drawer.cabinet and g.body in world.bodies and not world.bodies[g.body].movable
        ]
        when = f" (drawer '{drawer.name}' at max_opening {drawer.max_opening:g})"
        _check_inside_workspace(world, drawer_parts, when, "drawer.max_opening")
        _check_overlaps(world, others, drawer_parts, when, "drawer.max_opening")


# ----------------------------------------------------------------------------- files


class _SceneLoader(NoAliasLoader):
    """The shared alias-refusing SafeLoader with YAML 1.2 booleans: on/off/yes/no stay strings, so a goal fact
    [on, box1, tray] reads as written."""


_SceneLoader.yaml_implicit_resolvers = {
    first: [(tag, pattern) for tag, pattern in resolvers if tag != "tag:yaml.org,2002:bool"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_SceneLoader.add_implicit_resolver(
    "tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF")
)


def world_from_dict(data: Mapping, source: str) -> World:
    """Validate a scene (as read from YAML) and build it; ConfigError names source, body and field on any fault."""
    world = _build_world(_parse_world(data, source), source)
    _check_layout(world)
    return world


def load_world(path: str | Path) -> World:
    source = str(path)
    data = parse_yaml(read_text(path, "world file"), f"world file {source}", _SceneLoader)
    if not isinstance(data, Mapping):
        # the type only: a text file read as YAML is one string, and a message must not carry a file's content
        raise ConfigError(
            f"world file {shown_path(source)}: expected a mapping of the world's fields at the top "
            f"level, got {type(data).__name__}"
        )
    try:
        return world_from_dict(data, source)
    except ConfigError as error:
        raise ConfigError(bounded(str(error))) from None


def save_world(world: World, path: str | Path) -> None:
    header = f"# R-LGP world '{world.name}' (schema: rlgp_core/world.py)\n"
    Path(path).write_text(header + yaml.safe_dump(world.to_dict(), sort_keys=False, default_flow_style=None, width=120))
