"""Seeded scene generators for the paper's three tasks (Sec. V), scaled for the HSR.

Every generator draws only from np.random.default_rng(seed) and returns a validated World, so a seed
names a scene. Layout rules: the robot starts at the origin facing +x; tables and the cabinet keep
CORRIDOR metres of free floor around them (to each other and to the workspace boundary) so the
robot can drive around; an object is reachable from a table side when its centre lies between
EDGE_MARGIN and REACH_FROM_EDGE inside that edge (less on the cabinet's steps, least on its low ones).

Regenerate the shipped files with
    python -m rlgp_core.scenes ros_ws/src/rlgp_description/config/worlds
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .errors import ConfigError
from .world import DRAWER_CLEARANCE, Body, World, save_world, world_from_dict

REACH_FROM_EDGE = 0.35  # m: HSR hand reach beyond the base edge at table heights, with margin
# m: the same on the cabinet's steps, where the arm reaches down (below LOW_STEP) or forward: in 41 generated worlds
# R-LGP and level 2 alone failed to grasp boxes 0.19-0.24 m in on steps up to 0.40 m high; 0.31 m in defeated both
# of level 2's grasps even on a 0.33 m step
STEP_REACH_FROM_EDGE = 0.25
LOW_STEP = 0.45
LOW_STEP_REACH_FROM_EDGE = 0.17
# m: an object closer than DRAWER_SIDE_CLEARANCE (sideways) to the open drawer's side, where the base must stand off
# to the side, stays within BESIDE_DRAWER_REACH of the front: 0.15-0.16 m in beside the drawer failed twice in 55 worlds
DRAWER_SIDE_CLEARANCE = 0.25
BESIDE_DRAWER_REACH = 0.10
# m: an object centre nearer the open drawer's side than this cannot be grasped past it with the arm margin (the open
# fingers come within 2 cm of its wall). A box turned 0.9 rad on the low step: 0.081 m failed at depths 0.06-0.10 m,
# 0.085 m and more planned at 0.10 m
DRAWER_SIDE_GAP = 0.09
EDGE_MARGIN = 0.06  # m: an object centre at least this far inside an edge stands safely on the table
BASE_FOOTPRINT_RADIUS = 0.30  # m: HSR base radius 0.22 plus the navigation margin
CORRIDOR = 0.9  # m: free floor kept around tables and cabinets
WORKSPACE_MARGIN = 1.0  # m: workspace boundary distance from any furniture (> CORRIDOR)
WORKSPACE_HEIGHT = 1.6  # m: the HSR hand tops out near 1.5 m
OBJECT_BOX = (0.05, 0.05, 0.10)
OBJECT_CAN = (0.03, 0.10)  # radius, height
OBJECT_SPACING = 0.12  # m: centre distance that leaves room for the fingers between objects
TRAY_SIZE = (0.27, 0.27, 0.04)
TRAY_HOLDS = 3  # objects on a TRAY_SIZE tray: the paper's pick-and-place puts 3 boxes on it
# m a tray grows by this, both ways, per TRAY_HOLDS more objects: level 2 releases an object at least 0.08 m from
# those already there, and the open fingers need room beside it
TRAY_PITCH = 0.1
TRAY_WALL = 0.01
PR2_TABLE_HEIGHT = (0.6, 0.75)  # m
MAX_OBJECTS = 8  # pick-and-place and sorting
MAX_DRAWER_OBJECTS = 3  # table clearing
TRAY_FROM_EDGE = 0.2  # m: tray centre distance from the table edge facing the robot
CABINET_DEPTH = 0.45
DRAWER_WALL = 0.01
DRAWER_MAX_OPENING = 0.28  # of a 0.35 m deep drawer: 7 cm stay in the housing
KNOB_RADIUS = 0.015
KNOB_LENGTH = 0.04
TABLE_TOP = 0.05
TABLE_LEG = 0.05
REGION_CLEARANCE = (0.02, 0.35)  # m: sampled end-effector heights above a support surface
# A thin layer at carrying height over the whole floor: graph nodes where the robot drives between furniture,
# without which k-nearest edges between two sides of a table would all pass through it.
TRANSIT_HEIGHT = (0.9, 0.95)
TRANSIT_MARGIN = 0.3  # m kept from the workspace border
SORTING_COLOURS = ("red", "green", "blue", "yellow")
OBJECT_COLOURS = ("red", "green", "blue", "yellow", "orange", "purple")
SIDES = ("+x", "-x", "+y", "-y")  # table edges, named by their outward normal in the table frame
_DECIMALS = 6  # scene files hold micrometres, enough for contact to stay within the overlap tolerance
_MAX_TRIES = 10_000


# ----------------------------------------------------------------------------- reach geometry


def _top_half_extents(table: Body) -> np.ndarray:
    return np.array(table.primitives[0].size[:2]) / 2  # the table top comes first


def _in_table_frame(table: Body, x_W) -> np.ndarray:
    X_BW = np.linalg.inv(table.X_WB)
    return (
        (X_BW[:3, :3] @ np.asarray(x_W, dtype=float)[:3] + X_BW[:3, 3])[:2]
        if len(x_W) == 3
        else (X_BW[:2, :2] @ np.asarray(x_W, dtype=float) + X_BW[:2, 3])
    )


def reachable_sides(table: Body, x_W) -> tuple[str, ...]:
    """Sides of an upright table from which a point on its top is reachable (empty if none or off the table)."""
    u, v = _in_table_frame(table, x_W)
    hx, hy = _top_half_extents(table)
    if abs(u) > hx - EDGE_MARGIN or abs(v) > hy - EDGE_MARGIN:
        return ()
    inset = {"+x": hx - u, "-x": hx + u, "+y": hy - v, "-y": hy + v}
    return tuple(side for side in SIDES if inset[side] <= REACH_FROM_EDGE)


def facing_side(table: Body, xy) -> str:
    """The table side a floor point (e.g. the robot start) looks at: the edge it lies furthest beyond."""
    u, v = _in_table_frame(table, xy[:2])
    hx, hy = _top_half_extents(table)
    beyond = {"+x": u - hx, "-x": -u - hx, "+y": v - hy, "-y": -v - hy}
    return max(SIDES, key=beyond.__getitem__)


# ----------------------------------------------------------------------------- sampling helpers


def _uniform(rng: np.random.Generator, lo: float, hi: float, decimals: int = 3) -> float:
    return round(float(rng.uniform(lo, hi)), decimals)


def _band_point(rng: np.random.Generator, half: np.ndarray, side: str) -> np.ndarray:
    """Point (table frame) in the reach band of one side: EDGE_MARGIN .. REACH_FROM_EDGE inside its edge."""
    axis = 0 if side[1] == "x" else 1
    sign = 1.0 if side[0] == "+" else -1.0
    point = np.array(
        [
            rng.uniform(-half[0] + EDGE_MARGIN, half[0] - EDGE_MARGIN),
            rng.uniform(-half[1] + EDGE_MARGIN, half[1] - EDGE_MARGIN),
        ]
    )
    point[axis] = sign * (half[axis] - rng.uniform(EDGE_MARGIN, REACH_FROM_EDGE))
    return point


def _place_apart(
    rng: np.random.Generator, sample: Callable[[], np.ndarray], placed: list[np.ndarray], what: str
) -> np.ndarray:
    for _ in range(_MAX_TRIES):
        candidate = sample()
        if all(np.linalg.norm(candidate - other) >= OBJECT_SPACING for other in placed):
            placed.append(candidate)
            return candidate
    raise ConfigError(f"scene generator: no room left for {what} after {_MAX_TRIES} tries; use fewer objects")


def _pose(xyz, yaw: float = 0.0) -> dict:
    return {"xyz": [float(v) for v in xyz], "rpy": [0.0, 0.0, float(yaw)]}


def _table(name: str, xy, size, yaw: float = 0.0) -> dict:
    return {
        "name": name,
        "kind": "table",
        "pose": _pose((xy[0], xy[1], 0.0), yaw),
        "size": list(size),
        "top_thickness": TABLE_TOP,
        "leg_size": TABLE_LEG,
        "colour": "grey",
    }


def tray_size(n_held: int) -> tuple[float, float, float]:
    """A square tray big enough for n_held objects side by side."""
    side = TRAY_SIZE[0] + TRAY_PITCH * math.ceil(max(n_held - TRAY_HOLDS, 0) / TRAY_HOLDS)
    return side, side, TRAY_SIZE[2]


def _tray(name: str, xyz, colour: str, n_held: int = 1) -> dict:
    return {
        "name": name,
        "kind": "tray",
        "pose": _pose(xyz),
        "size": list(tray_size(n_held)),
        "wall_thickness": TRAY_WALL,
        "colour": colour,
    }


def _box_object(name: str, xyz, yaw: float, colour: str) -> dict:
    return {
        "name": name,
        "kind": "object",
        "shape": "box",
        "pose": _pose(xyz, yaw),
        "size": list(OBJECT_BOX),
        "colour": colour,
    }


def _can_object(name: str, xyz, colour: str) -> dict:
    return {
        "name": name,
        "kind": "object",
        "shape": "cylinder",
        "pose": _pose(xyz),
        "radius": OBJECT_CAN[0],
        "height": OBJECT_CAN[1],
        "colour": colour,
    }


def _region_above(name: str, centre_xy, half_xy, surface_z: float) -> dict:
    lo, hi = REGION_CLEARANCE
    return {
        "name": f"above_{name}",
        "min": [centre_xy[0] - half_xy[0], centre_xy[1] - half_xy[1], surface_z + lo],
        "max": [centre_xy[0] + half_xy[0], centre_xy[1] + half_xy[1], surface_z + hi],
    }


def _rounded(value: Any) -> Any:
    if isinstance(value, float):
        return round(value, _DECIMALS) + 0.0  # + 0.0 turns -0.0 into 0.0
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    return value


def _finish(
    name: str, bodies: list[dict], regions: list[dict], goal: list[list[str]], source: str, furniture_lo, furniture_hi
) -> World:
    """Workspace = furniture bounds and the robot start grown by WORKSPACE_MARGIN, rounded out to 0.1 m."""
    lo = np.minimum(furniture_lo, -BASE_FOOTPRINT_RADIUS) - WORKSPACE_MARGIN
    hi = np.maximum(furniture_hi, BASE_FOOTPRINT_RADIUS) + WORKSPACE_MARGIN
    regions = regions + [
        {
            "name": "transit",
            "min": [lo[0] + TRANSIT_MARGIN, lo[1] + TRANSIT_MARGIN, TRANSIT_HEIGHT[0]],
            "max": [hi[0] - TRANSIT_MARGIN, hi[1] - TRANSIT_MARGIN, TRANSIT_HEIGHT[1]],
        }
    ]
    data = {
        "name": name,
        "workspace": {
            "min": [math.floor(lo[0] * 10) / 10, math.floor(lo[1] * 10) / 10, 0.0],
            "max": [math.ceil(hi[0] * 10) / 10, math.ceil(hi[1] * 10) / 10, WORKSPACE_HEIGHT],
        },
        "robot_start": {"x": 0.0, "y": 0.0, "yaw": 0.0},
        "regions": regions,
        "bodies": bodies,
        "goal": goal,
    }
    return world_from_dict(_rounded(data), source)


def _check_count(generator: str, what: str, value: Any, lo: int, hi: int) -> int:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or not lo <= value <= hi:
        raise ConfigError(f"{generator}: {what} must be an integer in {lo}..{hi}, got {value!r}")
    return int(value)


# ----------------------------------------------------------------------------- generators


def generate_pick_and_place(seed: int, n_objects: int = 3) -> World:
    """The paper's PR2 pick-and-place scene scaled for the HSR: boxes on a table in front of the robot, all
    reachable from the side it faces, and a tray on a second table beside the robot; goal: every box on the tray."""
    return _pick_and_place("pick_and_place", seed, n_objects, (0.55, 0.75))


def generate_pr2_pick_and_place(seed: int, n_objects: int = 3) -> World:
    """The same task for the PR2 (after PDDLStream's PR2 examples and the paper's Sec. V-A): its tables 0.6-0.75 m
    high (the lineage's 0.6 m, PDDLStream's 0.73 m). The HSR's layout already suits it: its reach at table height
    is longer than the HSR's, and its 0.67 m square base fits the floor the corridors keep."""
    return _pick_and_place("pr2_pick_and_place", seed, n_objects, PR2_TABLE_HEIGHT)


def _pick_and_place(name: str, seed: int, n_objects: int, table_height: tuple[float, float]) -> World:
    source = f"generate_{name}(seed={seed})"
    n_objects = _check_count(f"generate_{name}", "n_objects", n_objects, 1, MAX_OBJECTS)
    rng = np.random.default_rng(seed)
    size1 = (0.6, 1.2, _uniform(rng, *table_height, 2))
    centre1 = (_uniform(rng, 0.6, 0.75) + size1[0] / 2, _uniform(rng, -0.1, 0.1))
    side = 1.0 if rng.random() < 0.5 else -1.0  # tray table to the robot's left or right
    size2 = (1.2, 0.6, _uniform(rng, *table_height, 2))
    centre2 = (_uniform(rng, -0.1, 0.3), side * (size1[1] / 2 + abs(centre1[1]) + CORRIDOR + size2[1] / 2 + 0.05))
    table1, table2 = _table("table1", centre1, size1), _table("table2", centre2, size2)
    half1, half2 = np.array(size1[:2]) / 2, np.array(size2[:2]) / 2
    tray_half = np.array(tray_size(n_objects)[:2]) / 2
    # a tray bigger than the one-object tray keeps its near edge where that tray's edge was, still within reach
    from_edge = TRAY_FROM_EDGE + tray_half[1] - TRAY_SIZE[1] / 2
    tray_xy = (
        centre2[0] + _uniform(rng, -half2[0] + from_edge, half2[0] - from_edge),
        centre2[1] - side * (half2[1] - from_edge),
    )
    tray_colour = str(rng.choice(OBJECT_COLOURS))
    bodies = [table1, table2, _tray("tray", (tray_xy[0], tray_xy[1], size2[2]), tray_colour, n_objects)]
    placed: list[np.ndarray] = []
    colours = [c for c in OBJECT_COLOURS if c != tray_colour]
    for i in range(n_objects):
        uv = _place_apart(rng, lambda: _band_point(rng, half1, "-x"), placed, f"object {i}")
        xyz = (centre1[0] + uv[0], centre1[1] + uv[1], size1[2] + OBJECT_BOX[2] / 2)
        bodies.append(
            _box_object(f"box{i + 1}", xyz, _uniform(rng, -math.pi / 2, math.pi / 2), colours[i % len(colours)])
        )
    regions = [
        _region_above("table1", centre1, half1, size1[2]),
        _region_above("tray", tray_xy, tray_half, size2[2] + TRAY_WALL),
    ]
    goal = [["on", f"box{i + 1}", "tray"] for i in range(n_objects)]
    corners = np.array(
        [np.subtract(centre1, half1), np.add(centre1, half1), np.subtract(centre2, half2), np.add(centre2, half2)]
    )
    return _finish(name, bodies, regions, goal, source, corners.min(axis=0), corners.max(axis=0))


def generate_sorting(seed: int, n_colours: int | None = None, n_objects: int | None = None) -> World:
    """Sorting after the paper: boxes of 2-4 colours on a large table, at least one of them out of reach from the
    side the robot starts on (but reachable from another side), and trays of those colours on a second table, each
    big enough for all the boxes of its colour (n_objects up to MAX_OBJECTS; each colour has at least one box)."""
    source = f"generate_sorting(seed={seed})"
    rng = np.random.default_rng(seed)
    n_colours = (
        int(rng.integers(2, 5))
        if n_colours is None
        else _check_count("generate_sorting", "n_colours", n_colours, 2, len(SORTING_COLOURS))
    )
    n_objects = (
        n_colours
        if n_objects is None
        else _check_count("generate_sorting", "n_objects", n_objects, n_colours, MAX_OBJECTS)
    )
    colours = [str(c) for c in rng.permutation(SORTING_COLOURS)[:n_colours]]
    size1 = (_uniform(rng, 1.1, 1.3, 2), _uniform(rng, 1.8, 2.2, 2), _uniform(rng, 0.55, 0.75, 2))
    centre1 = (_uniform(rng, 0.6, 0.75) + size1[0] / 2, _uniform(rng, -0.2, 0.2))
    half1 = np.array(size1[:2]) / 2
    side = 1.0 if rng.random() < 0.5 else -1.0
    object_colours = colours + [str(rng.choice(colours)) for _ in range(n_objects - n_colours)]
    tray_sizes = {c: tray_size(object_colours.count(c)) for c in colours}
    # trays side by side along table2 with 0.08 m between them, as the 0.27 m trays had
    size2 = (max(0.9, sum(size[0] + 0.08 for size in tray_sizes.values()) + 0.1), 0.6, _uniform(rng, 0.55, 0.75, 2))
    half2 = np.array(size2[:2]) / 2
    centre2 = (centre1[0] + _uniform(rng, -0.2, 0.2), centre1[1] + side * (half1[1] + CORRIDOR + half2[1] + 0.05))
    bodies = [_table("table1", centre1, size1), _table("table2", centre2, size2)]
    regions = [_region_above("table1", centre1, half1, size1[2])]
    order = [str(c) for c in rng.permutation(colours)]
    # each tray gets a share of table2's length in proportion to its size (equal shares when all hold one box)
    shares = np.array([tray_sizes[c][0] + 0.08 for c in order])
    starts = np.concatenate([[0.0], np.cumsum(shares)[:-1]]) * size2[0] / shares.sum()
    for colour, start, share in zip(order, starts, shares * size2[0] / shares.sum()):
        tray_half = np.array(tray_sizes[colour][:2]) / 2
        from_edge = TRAY_FROM_EDGE + tray_half[1] - TRAY_SIZE[1] / 2
        tray_xy = (centre2[0] - half2[0] + start + share / 2, centre2[1] - side * (half2[1] - from_edge))
        bodies.append(_tray(f"tray_{colour}", (tray_xy[0], tray_xy[1], size2[2]), colour, object_colours.count(colour)))
        regions.append(_region_above(f"tray_{colour}", tray_xy, tray_half, size2[2] + TRAY_WALL))
    # reach bands are weighted by their length so objects spread evenly over the reachable ring
    band_length = {s: 2 * (half1[1] if s[1] == "x" else half1[0]) for s in SIDES}
    start_side = "-x"  # the robot starts at the origin, in front of the table's -x edge

    def anywhere() -> np.ndarray:
        weights = np.array([band_length[s] for s in SIDES])
        return _band_point(rng, half1, str(rng.choice(SIDES, p=weights / weights.sum())))

    def out_of_start_reach() -> np.ndarray:
        others = [s for s in SIDES if s != start_side]
        weights = np.array([band_length[s] for s in others])
        for _ in range(_MAX_TRIES):
            uv = _band_point(rng, half1, str(rng.choice(others, p=weights / weights.sum())))
            if half1[0] + uv[0] > REACH_FROM_EDGE:
                return uv
        raise ConfigError(f"{source}: table too small to hold an object out of reach from the start side")

    placed: list[np.ndarray] = []
    goal = []
    for i, colour in enumerate(object_colours):
        uv = _place_apart(rng, out_of_start_reach if i == 0 else anywhere, placed, f"object {i}")
        xyz = (centre1[0] + uv[0], centre1[1] + uv[1], size1[2] + OBJECT_BOX[2] / 2)
        name = f"box_{colour}{i + 1}"
        bodies.append(_box_object(name, xyz, _uniform(rng, -math.pi / 2, math.pi / 2), colour))
        goal.append(["on", name, f"tray_{colour}"])
    corners = np.array(
        [np.subtract(centre1, half1), np.add(centre1, half1), np.subtract(centre2, half2), np.add(centre2, half2)]
    )
    return _finish("sorting", bodies, regions, goal, source, corners.min(axis=0), corners.max(axis=0))


def generate_table_clearing(seed: int, n_objects: int = 1) -> World:
    """Table clearing after the paper's real-robot trial: a stair-like cabinet (2-3 steps of 0.3-0.9 m) with
    objects on its steps and a drawer with a knob in its front; goal: objects in the drawer, drawer closed.
    Objects go to distinct steps while there are steps left (up to MAX_DRAWER_OBJECTS objects).

    Cabinet steps[0] is the plinth under the drawer's housing; steps[1:] are the stairs objects stand on."""
    source = f"generate_table_clearing(seed={seed})"
    n_objects = _check_count("generate_table_clearing", "n_objects", n_objects, 1, MAX_DRAWER_OBJECTS)
    rng = np.random.default_rng(seed)
    width, depth, height = _uniform(rng, 0.3, 0.36, 2), 0.35, 0.15  # drawer; depth along its axis
    drawer_z = _uniform(rng, 0.25, 0.37, 2)  # drawer bottom: puts the knob at 0.33 .. 0.45 m
    column = width + 2 * (DRAWER_CLEARANCE + DRAWER_WALL)  # the housing's outer width
    n_steps = int(rng.integers(2, 4))
    heights = [_uniform(rng, 0.3, 0.45, 2)]
    for _ in range(n_steps - 1):
        heights.append(round(heights[-1] + _uniform(rng, 0.12, 0.22, 2), 2))
    widths = [_uniform(rng, 0.3, 0.4, 2) for _ in range(n_steps)]
    # cabinet frame: front face at u = 0 facing the robot, body at u in [-CABINET_DEPTH, 0], columns along v
    direction = 1.0 if rng.random() < 0.5 else -1.0  # stairs rise to the cabinet's left or right
    total = column + sum(widths)
    column_edges = -direction * total / 2 + direction * np.cumsum([0.0, column] + widths)
    centres = (column_edges[:-1] + column_edges[1:]) / 2
    drawer_v, step_v = float(centres[0]), [float(v) for v in centres[1:]]
    housing_depth = depth + DRAWER_CLEARANCE + DRAWER_WALL  # the plinth carries exactly the drawer housing
    steps = [
        {
            "size": [housing_depth, column, drawer_z - DRAWER_CLEARANCE - DRAWER_WALL],
            "offset": [-housing_depth / 2, drawer_v, 0.0],
        }
    ]
    steps += [
        {"size": [CABINET_DEPTH, w, h], "offset": [-CABINET_DEPTH / 2, v, 0.0]}
        for v, w, h in zip(step_v, widths, heights)
    ]
    drawer = {
        "name": "drawer",
        "size": [width, depth, height],
        "offset": [-depth / 2, drawer_v, drawer_z],
        "axis": [1.0, 0.0, 0.0],
        "max_opening": DRAWER_MAX_OPENING,
        "opening": 0.0,
        "wall_thickness": DRAWER_WALL,
        "colour": "white",
        "knob": {"name": "knob", "radius": KNOB_RADIUS, "length": KNOB_LENGTH},
    }
    front_x = _uniform(rng, 1.0, 1.2)  # leaves room for the opened drawer between robot and cabinet
    bodies: list[dict] = [
        {
            "name": "cabinet",
            "kind": "cabinet",
            "pose": _pose((front_x, 0.0, 0.0), math.pi),
            "steps": steps,
            "colour": "brown",
            "drawer": drawer,
        }
    ]

    def to_world(u: float, v: float) -> np.ndarray:
        return np.array([front_x - u, -v])  # cabinet yaw pi

    def world_box(name: str, u: tuple[float, float], v: tuple[float, float], z: tuple[float, float]) -> dict:
        corners = np.array([to_world(u[0], v[0]), to_world(u[1], v[1])])
        return {"name": name, "min": [*corners.min(axis=0), z[0]], "max": [*corners.max(axis=0), z[1]]}

    regions = [
        world_box(
            f"above_step{i + 1}",
            (-CABINET_DEPTH, 0.0),
            (v - w / 2, v + w / 2),
            (h + REGION_CLEARANCE[0], h + REGION_CLEARANCE[1]),
        )
        for i, (v, w, h) in enumerate(zip(step_v, widths, heights))
    ]
    floor = drawer_z + DRAWER_WALL
    inner = width / 2 - DRAWER_WALL
    # drops go into the part of the drawer that is out of the housing when fully open
    regions.append(
        world_box(
            "drawer_interior",
            (0.0, DRAWER_MAX_OPENING - DRAWER_WALL),
            (drawer_v - inner, drawer_v + inner),
            (floor + REGION_CLEARANCE[0], floor + REGION_CLEARANCE[1]),
        )
    )
    knob_u, knob_z = KNOB_LENGTH / 2, drawer_z + height / 2
    regions.append(
        world_box(
            "knob_path",
            (knob_u - 0.05, knob_u + DRAWER_MAX_OPENING + 0.05),
            (drawer_v - 0.05, drawer_v + 0.05),
            (knob_z - 0.05, knob_z + 0.05),
        )
    )
    placed: list[np.ndarray] = []
    goal: list[list[str]] = []
    drawer_side = drawer_v + direction * width / 2  # the open drawer's side towards the stairs
    if n_objects <= n_steps:
        object_steps = rng.choice(n_steps, size=n_objects, replace=False)
    else:  # every step gets one, the rest share steps (OBJECT_SPACING apart)
        object_steps = np.concatenate([rng.permutation(n_steps), rng.choice(n_steps, size=n_objects - n_steps)])
    for i, step in enumerate(object_steps):
        v, w, h = step_v[step], widths[step], heights[step]

        def on_step() -> np.ndarray:
            v_object = v + rng.uniform(-w / 2 + EDGE_MARGIN, w / 2 - EDGE_MARGIN)
            while abs(v_object - drawer_side) < DRAWER_SIDE_GAP:  # redrawn: other seeds keep their worlds
                v_object = v + rng.uniform(-w / 2 + EDGE_MARGIN, w / 2 - EDGE_MARGIN)
            reach = LOW_STEP_REACH_FROM_EDGE if h < LOW_STEP else STEP_REACH_FROM_EDGE
            # the drawer is open while the robot picks: beside it the base cannot stand square to the cabinet
            if abs(v_object - drawer_side) < DRAWER_SIDE_CLEARANCE:
                reach = min(reach, BESIDE_DRAWER_REACH)
            return np.array([-rng.uniform(EDGE_MARGIN, reach), v_object])

        x, y = to_world(*_place_apart(rng, on_step, placed, f"object {i}"))
        colour = str(rng.choice(OBJECT_COLOURS))
        if rng.random() < 0.5:
            bodies.append(
                _box_object(
                    f"box{i + 1}", (x, y, h + OBJECT_BOX[2] / 2), _uniform(rng, -math.pi / 2, math.pi / 2), colour
                )
            )
        else:
            bodies.append(_can_object(f"can{i + 1}", (x, y, h + OBJECT_CAN[1] / 2), colour))
        goal.append(["in", bodies[-1]["name"], "drawer"])
    goal.append(["closed", "drawer"])
    corners = np.array([to_world(0.0, -total / 2), to_world(-CABINET_DEPTH, total / 2)])
    return _finish("table_clearing", bodies, regions, goal, source, corners.min(axis=0), corners.max(axis=0))


GENERATORS: dict[str, Callable[..., World]] = {
    "pick_and_place": generate_pick_and_place,
    "sorting": generate_sorting,
    "table_clearing": generate_table_clearing,
    "pr2_pick_and_place": generate_pr2_pick_and_place,
}


def generate(kind: str, seed: int, **kw: Any) -> World:
    if kind not in GENERATORS:
        raise ConfigError(f"unknown scene kind {kind!r}; valid: {', '.join(GENERATORS)}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ConfigError(f"generate({kind!r}): seed must be an integer >= 0, got {seed!r}")
    return GENERATORS[kind](int(seed), **kw)


def write_default_worlds(directory: str | Path, seed: int = 0) -> list[Path]:
    """Write one scene of each kind as <directory>/<kind>.yaml."""
    paths = []
    for kind in GENERATORS:
        path = Path(directory) / f"{kind}.yaml"
        save_world(generate(kind, seed), path)
        paths.append(path)
    return paths


if __name__ == "__main__":
    for written in write_default_worlds(sys.argv[1] if len(sys.argv) > 1 else "."):
        print(written)
