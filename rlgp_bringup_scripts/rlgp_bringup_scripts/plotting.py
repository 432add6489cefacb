"""Top-down plots of a World (matplotlib, Agg canvas: no display needed)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon, Rectangle

from rlgp_core.world import Primitive, World

HSR_BASE_RADIUS = 0.22  # drawn robot footprint, m
_CIRCLE_POINTS = 32


def _turn(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """z of (a - o) x (b - o): > 0 for a left turn."""
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain; the footprint of a tilted primitive is the hull of its projected outline."""
    points = np.unique(np.round(points, 9), axis=0)
    if len(points) < 3:
        return points
    points = points[np.lexsort((points[:, 1], points[:, 0]))]

    def half(sequence: np.ndarray) -> list[np.ndarray]:
        chain: list[np.ndarray] = []
        for p in sequence:
            while len(chain) >= 2 and _turn(chain[-2], chain[-1], p) <= 0:
                chain.pop()
            chain.append(p)
        return chain

    lower, upper = half(points), half(points[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _outline_G(primitive: Primitive) -> np.ndarray:
    """Points on the primitive's surface (geometry frame) whose hull is its silhouette from any direction."""
    if primitive.shape == "box":
        half = np.array(primitive.size) / 2
        return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    radius, height = primitive.size
    angles = np.linspace(0.0, 2 * math.pi, _CIRCLE_POINTS, endpoint=False)
    rim = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1)
    return np.vstack([np.column_stack([rim, np.full(len(rim), z)]) for z in (-height / 2, height / 2)])


def _footprints(world: World) -> list[tuple[float, str, np.ndarray, tuple[float, float, float, float]]]:
    """(top z, owner, xy polygon, rgba) per primitive, drawers at their current opening."""
    shapes = []
    for geometry in world.collision_geometries():
        points_W = _outline_G(geometry.primitive) @ geometry.X_WG[:3, :3].T + geometry.X_WG[:3, 3]
        shapes.append(
            (float(points_W[:, 2].max()), geometry.body, _convex_hull(points_W[:, :2]), geometry.primitive.rgba)
        )
    return shapes


def _label(ax: Axes, world: World, shapes) -> None:
    """Furniture names above their top-left corner (tables with their height), cabinet steps with their height,
    tray names alternately above and below, object names just above the object."""
    outlines: dict[str, np.ndarray] = {}
    for _, owner, polygon, _ in shapes:
        outlines[owner] = np.vstack([outlines[owner], polygon]) if owner in outlines else polygon
    text_box = {"boxstyle": "round,pad=0.15", "facecolor": "white", "alpha": 0.75, "linewidth": 0}
    n_trays = 0
    for owner, points in outlines.items():
        lo, hi = points.min(axis=0), points.max(axis=0)
        kind = world.bodies[owner].kind if owner in world.bodies else "drawer"
        if kind in ("table", "wall", "cabinet"):
            text = f"{owner} ({world.surface_height(owner):.2f} m)" if kind == "table" else owner
            ax.annotate(
                text,
                (lo[0], hi[1]),
                xytext=(0, 3),
                textcoords="offset points",
                ha="left",
                va="bottom",
                fontsize=7,
                zorder=10,
                bbox=text_box,
            )
            continue
        offset = {"object": (0, 9), "drawer": (0, 0)}.get(kind, (0, 16 if n_trays % 2 == 0 else -16))
        n_trays += kind == "tray"
        ax.annotate(
            owner,
            (lo + hi) / 2,
            xytext=offset,
            textcoords="offset points",
            ha="center",
            va="center",
            fontsize=6,
            zorder=10,
            bbox=text_box,
        )
    for geometry in world.collision_geometries():
        body = world.bodies.get(geometry.body)
        if body is None or body.kind != "cabinet" or not geometry.name.split("/")[1].startswith("step"):
            continue
        top = world.surface_height(geometry.name)
        # near the step's back edge (cabinet -x), away from objects, which stand near the front
        at = (geometry.X_WG @ np.array([-0.35 * geometry.primitive.size[0], 0.0, 0.0, 1.0]))[:3]
        if world.point_in_obstacle((at[0], at[1], top + 0.005)) is None:  # skip steps covered by other parts
            ax.annotate(f"{top:.2f} m", tuple(at[:2]), ha="center", va="center", fontsize=6, style="italic", zorder=9)


def plot_world_top_down(
    ax: Axes, world: World, *, robot_xy_yaw: Sequence[float] | None = None, alpha: float = 1.0
) -> None:
    """Draw every primitive as seen from above (higher ones on top), body names, regions, workspace and robot."""
    lo, hi = world.workspace_lo, world.workspace_hi
    ax.add_patch(
        Rectangle(
            tuple(lo[:2]),
            *(hi[:2] - lo[:2]),
            fill=False,
            linestyle="--",
            edgecolor="0.4",
            linewidth=1.0,
            label="workspace",
        )
    )
    for region in world.regions:
        ax.add_patch(
            Rectangle(
                tuple(region.lo[:2]),
                *(region.hi[:2] - region.lo[:2]),
                fill=False,
                linestyle=":",
                edgecolor="tab:cyan",
                linewidth=0.8,
            )
        )
    shapes = sorted(_footprints(world), key=lambda shape: shape[0])
    for top_z, _, polygon, rgba in shapes:
        ax.add_patch(
            Polygon(
                polygon, closed=True, facecolor=rgba, edgecolor="0.15", linewidth=0.5, alpha=alpha, zorder=2 + top_z
            )
        )
    _label(ax, world, shapes)
    x, y, yaw = world.robot_start if robot_xy_yaw is None else robot_xy_yaw
    ax.add_patch(Circle((x, y), HSR_BASE_RADIUS, facecolor="0.85", edgecolor="black", linewidth=1.0, zorder=9))
    ax.plot(
        [x, x + HSR_BASE_RADIUS * math.cos(yaw)],
        [y, y + HSR_BASE_RADIUS * math.sin(yaw)],
        color="black",
        linewidth=1.5,
        zorder=9,
    )
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, linewidth=0.3, alpha=0.5)


def save_top_down(
    world: World, path: str | Path, title: str | None = None, extra: Callable[[Axes], None] | None = None
) -> None:
    """Write a top-down PNG of the world; `extra(ax)` draws on top (e.g. base path, reachability graph)."""
    span = world.workspace_hi[:2] - world.workspace_lo[:2]
    figure = Figure(figsize=(7.0, 7.0 * span[1] / span[0] + 0.6), dpi=130)
    FigureCanvasAgg(figure)
    ax = figure.add_subplot()
    plot_world_top_down(ax, world)
    if extra is not None:
        extra(ax)
    ax.set_title(title if title is not None else f"{world.name} ({world.source})", fontsize=9)
    figure.tight_layout()
    figure.savefig(path)
