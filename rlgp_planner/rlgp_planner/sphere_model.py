"""The robot approximated by spheres, and signed distances to boxes and cylinders, for CasADi collision constraints.

Each collision primitive (coal Box, Cylinder, Sphere) of the robot's GeometryModel is covered conservatively: every
point of the primitive lies inside some sphere, so "every sphere clear of an obstacle" implies "the primitive clear".
A covering is a grid of cells (box: a 3-D grid; cylinder: slabs x rings x annular sectors), each cell inside its
circumscribed sphere; the grid is the one with the fewest spheres that reach at most `max_overshoot` beyond the
primitive (or, when the budget `max_spheres_per_geometry` does not allow that, the one that reaches least far).
A sphere centred inside the primitive reaches farthest along a face normal (box: |c_i| + r - a_i; cylinder:
rho_c + r - R radially, |z_c| + r - L axially), so `overshoot` is exact, not an estimate.

Signed distances are exact (no smoothing): outside, the Euclidean distance to the solid; inside, minus the distance
to the nearest face. Outside they are C1 (distance to a convex set), which is where a collision constraint is active;
inside, the gradient jumps across the medial surfaces. Norms are guarded so that no gradient is NaN at the surface
or on a cylinder's axis.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import casadi as ca
import coal
import numpy as np

from rlgp_reachability_srv.errors import ConfigError, QueryError
from rlgp_reachability_srv.robot_model import RobotModel

from .casadi_kinematics import Expression, SymbolicKinematics

# bounds of the cylinder layout search (a robot link's cylinder needs far fewer)
_MAX_RINGS = 8
_MAX_SECTORS = 64


@dataclass(frozen=True)
class Sphere:
    link: str                 # frame the centre is expressed in
    centre: np.ndarray        # p_LS, metres
    radius: float
    geometry: str             # the collision geometry it helps cover


@dataclass(frozen=True)
class Covering:
    """Spheres covering one primitive, in the primitive's own frame."""
    centres: np.ndarray       # N x 3
    radii: np.ndarray         # N
    overshoot: float          # farthest any sphere reaches beyond the primitive


# ----- coverings of primitives (in their own frame) ---------------------------------------------------------
def _validate_budget(max_spheres: int, max_overshoot: float) -> None:
    if not (isinstance(max_spheres, (int, np.integer)) and max_spheres >= 1):
        raise ConfigError(f"sphere model: max_spheres_per_geometry must be an integer >= 1, got {max_spheres!r}")
    if not (math.isfinite(max_overshoot) and max_overshoot > 0):
        raise ConfigError(f"sphere model: max_overshoot must be a finite number > 0 (metres), got {max_overshoot!r}")


def _pick(candidates: list[tuple[int, float, object]], max_overshoot: float) -> object:
    """The fewest spheres within the overshoot bound, else the least overshoot; candidates are (count, overshoot, x)."""
    within = [c for c in candidates if c[1] <= max_overshoot]
    if within:
        return min(within, key=lambda c: (c[0], c[1]))[2]
    return min(candidates, key=lambda c: (c[1], c[0]))[2]


def cover_box(half_extents: np.ndarray, max_spheres: int, max_overshoot: float) -> Covering:
    """n1 x n2 x n3 grid of equal cells, each inside its circumscribed sphere (overshoot |h| - min h)."""
    _validate_budget(max_spheres, max_overshoot)
    a = np.asarray(half_extents, float)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ConfigError(f"sphere model: box half extents must be 3 finite numbers > 0, got {half_extents!r}")
    candidates = []
    for n1 in range(1, max_spheres + 1):
        for n2 in range(1, max_spheres // n1 + 1):
            for n3 in range(1, max_spheres // (n1 * n2) + 1):
                h = a / (n1, n2, n3)
                candidates.append((n1 * n2 * n3, float(np.linalg.norm(h) - h.min()), (n1, n2, n3)))
    counts = np.array(_pick(candidates, max_overshoot))
    h = a / counts
    axes = [np.linspace(-a[i] + h[i], a[i] - h[i], counts[i]) for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    radius = float(np.linalg.norm(h))
    return Covering(centres, np.full(len(centres), radius), radius - float(h.min()))


def _sector_circle(rho0: float, rho1: float, sectors: int) -> tuple[float, float]:
    """(rho_c, r): smallest circle centred on the bisector of the annular sector rho0..rho1, +-pi/sectors."""
    if sectors == 1:
        return 0.0, rho1
    half_angle = math.pi / sectors
    cos_half = math.cos(half_angle)
    # on the bisector the farthest points of the sector are its corners; try each branch's minimiser
    candidates = [0.0, rho0 * cos_half, rho1 * cos_half]
    if cos_half > 0:
        candidates.append((rho0 + rho1) / (2 * cos_half))

    def radius(rho_c: float) -> float:
        return max(math.sqrt(max(rho * rho + rho_c * rho_c - 2 * rho * rho_c * cos_half, 0.0)) for rho in (rho0, rho1))

    rho_c = min((min(max(c, 0.0), rho1) for c in candidates), key=radius)
    return rho_c, radius(rho_c)


def _cylinder_layout(radius: float, half_length: float, slabs: int, rings: int, max_overshoot: float,
                     max_sectors: int) -> tuple[int, float, list[tuple[int, float, float]]]:
    """(count, overshoot, per ring (sectors, rho_c, r)), each ring's sector count chosen for the bound."""
    half_height = half_length / slabs
    width = radius / rings
    layout, overshoot = [], 0.0
    for ring in range(rings):
        options = []
        for sectors in range(1, max_sectors + 1):
            rho_c, r2d = _sector_circle(ring * width, (ring + 1) * width, sectors)
            r = math.hypot(r2d, half_height)
            # an end slab reaches r - h beyond the cap; the outer ring rho_c + r - R beyond the side
            reach = max(rho_c + r - radius, r - half_height)
            options.append((sectors, reach, (sectors, rho_c, r, reach)))
            if reach <= max_overshoot:
                break   # more sectors only cost more spheres
        sectors, rho_c, r, reach = _pick(options, max_overshoot)
        layout.append((sectors, rho_c, r))
        overshoot = max(overshoot, reach)
    return slabs * sum(sectors for sectors, _, _ in layout), overshoot, layout


def cover_cylinder(radius: float, half_length: float, max_spheres: int, max_overshoot: float) -> Covering:
    """z-axis cylinder: slabs along z; in each, concentric rings cut into annular sectors."""
    _validate_budget(max_spheres, max_overshoot)
    if not (math.isfinite(radius) and radius > 0 and math.isfinite(half_length) and half_length > 0):
        raise ConfigError(f"sphere model: cylinder radius and half length must be finite and > 0, "
                          f"got {radius!r}, {half_length!r}")
    candidates = []
    for rings in range(1, _MAX_RINGS + 1):
        for slabs in range(1, max_spheres // rings + 1):
            max_sectors = min(_MAX_SECTORS, max_spheres // slabs)
            count, overshoot, layout = _cylinder_layout(radius, half_length, slabs, rings, max_overshoot, max_sectors)
            if count > max_spheres:
                break
            candidates.append((count, overshoot, (slabs, overshoot, layout)))
    # one slab with one ring is a single sphere, so there is always a candidate
    slabs, overshoot, layout = _pick(candidates, max_overshoot)
    half_height = half_length / slabs
    centres, radii = [], []
    for z in np.linspace(-half_length + half_height, half_length - half_height, slabs):
        for sectors, rho_c, r in layout:
            for angle in 2 * np.pi * np.arange(sectors) / sectors:
                centres.append((rho_c * math.cos(angle), rho_c * math.sin(angle), z))
                radii.append(r)
    return Covering(np.array(centres), np.array(radii), overshoot)


def cover_geometry(geometry: object, max_spheres: int, max_overshoot: float, name: str) -> Covering:
    if isinstance(geometry, coal.Box):
        return cover_box(np.asarray(geometry.halfSide), max_spheres, max_overshoot)
    if isinstance(geometry, coal.Cylinder):
        return cover_cylinder(float(geometry.radius), float(geometry.halfLength), max_spheres, max_overshoot)
    if isinstance(geometry, coal.Sphere):
        return Covering(np.zeros((1, 3)), np.array([float(geometry.radius)]), 0.0)
    raise ConfigError(f"sphere model: collision geometry '{name}' is a {type(geometry).__name__}; only coal Box, "
                      f"Cylinder and Sphere can be covered (leave its link out with links=...)")


# ----- the robot's sphere model --------------------------------------------------------------------------------
@dataclass(frozen=True)
class SphereModel:
    spheres: tuple[Sphere, ...]
    overshoot: dict[str, float]      # per collision geometry name

    @classmethod
    def from_robot(cls, robot: RobotModel, max_spheres_per_geometry: int = 64, max_overshoot: float = 0.035,
                   links: Iterable[str] | None = None) -> "SphereModel":
        """Covers the collision geometries of `links` (default: all links with geometry)."""
        model = robot.model
        objects = list(robot.geometry_model.geometryObjects)
        links_with_geometry = sorted({model.frames[o.parentFrame].name for o in objects})
        wanted = set(links_with_geometry if links is None else links)
        unknown = wanted - set(links_with_geometry)
        if unknown:
            raise ConfigError(f"sphere model of robot {robot.config.name}: links {sorted(unknown)} have no collision "
                              f"geometry; links with geometry: {links_with_geometry}")
        spheres, overshoot = [], {}
        for obj in objects:
            frame = model.frames[obj.parentFrame]
            if frame.name not in wanted:
                continue
            covering = cover_geometry(obj.geometry, max_spheres_per_geometry, max_overshoot, obj.name)
            # geometry and frame placements are both given in the parent joint's frame
            X_LG = frame.placement.inverse() * obj.placement
            centres_L = covering.centres @ X_LG.rotation.T + X_LG.translation
            spheres.extend(Sphere(frame.name, c, float(r), obj.name) for c, r in zip(centres_L, covering.radii))
            overshoot[obj.name] = covering.overshoot
        return cls(tuple(spheres), overshoot)

    @property
    def links(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(s.link for s in self.spheres))

    @property
    def radii(self) -> np.ndarray:
        return np.array([s.radius for s in self.spheres])

    def sphere_centres(self, kin: SymbolicKinematics, q_sym: Expression) -> list[tuple[Expression, float, str]]:
        """(p_WS 3x1 expression, radius, link) per sphere; each link's pose is built once."""
        poses = {link: kin.frame_pose(q_sym, link) for link in self.links}
        result = []
        for sphere in self.spheres:
            R_WL, p_WL = poses[sphere.link]
            result.append((p_WL + ca.mtimes(R_WL, ca.DM(sphere.centre)), sphere.radius, sphere.link))
        return result

    def centres_function(self, kin: SymbolicKinematics) -> ca.Function:
        """ca.Function('sphere_centres', [q], [3 x N]): all centres at once, column k is spheres[k]."""
        centres = [c for c, _, _ in self.sphere_centres(kin, kin.q)]
        return ca.Function("sphere_centres", [kin.q], [ca.horzcat(*centres)], ["q"], ["centres"])


# ----- signed distances (CasADi expressions) ---------------------------------------------------------------------
def _guarded_norm(v: Expression) -> Expression:
    """|v| whose derivative is 0, not NaN, at v = 0."""
    squared = ca.sumsqr(v)
    positive = squared > 0
    return ca.if_else(positive, ca.sqrt(ca.if_else(positive, squared, 1.0)), 0.0)


def _as_point(p: Expression | np.ndarray, who: str) -> Expression:
    if isinstance(p, (ca.SX, ca.MX, ca.DM)):
        if p.shape != (3, 1):
            raise QueryError(f"{who}: point p must be 3x1, got shape {p.shape}")
        return p
    array = np.asarray(p, float).reshape(-1)
    if array.shape != (3,) or not np.all(np.isfinite(array)):
        raise QueryError(f"{who}: point p must be 3 finite numbers, got {p!r}")
    return ca.DM(array)


def _as_pose(X: np.ndarray, who: str) -> tuple[np.ndarray, np.ndarray]:
    X = np.asarray(X, float)
    if X.shape != (4, 4) or not np.all(np.isfinite(X)):
        raise QueryError(f"{who}: pose must be a finite 4x4 homogeneous matrix, got {X!r}")
    return X[:3, :3], X[:3, 3]


def _positive_size(value: float, what: str, who: str) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise QueryError(f"{who}: {what} must be a finite number > 0, got {value!r}")
    return value


def _signed_from_excess(excess: Expression) -> Expression:
    """Signed distance from per-axis excesses over a convex product shape (box faces; cylinder side and caps)."""
    outside = _guarded_norm(ca.fmax(excess, 0.0))
    inside = ca.fmin(ca.mmax(excess), 0.0)
    return outside + inside


def sd_point_box(p: Expression | np.ndarray, X_WB: np.ndarray, half_extents: np.ndarray) -> Expression:
    """Exact signed distance of point p (world) to the box of half extents (a, b, c) centred at pose X_WB."""
    who = "sd_point_box"
    R_WB, p_WB = _as_pose(X_WB, who)
    h = np.asarray(half_extents, float)
    if h.shape != (3,):
        raise QueryError(f"{who}: half_extents must be 3 numbers, got {half_extents!r}")
    h = np.array([_positive_size(v, f"half_extents[{i}]", who) for i, v in enumerate(h)])
    p_B = ca.mtimes(ca.DM(R_WB.T), _as_point(p, who) - ca.DM(p_WB))
    return _signed_from_excess(ca.fabs(p_B) - ca.DM(h))


def sd_point_cylinder(p: Expression | np.ndarray, X_WC: np.ndarray, radius: float, half_length: float) -> Expression:
    """Exact signed distance of point p (world) to the cylinder along the z axis of X_WC, centred at its origin."""
    who = "sd_point_cylinder"
    R_WC, p_WC = _as_pose(X_WC, who)
    radius = _positive_size(radius, "radius", who)
    half_length = _positive_size(half_length, "half_length", who)
    p_C = ca.mtimes(ca.DM(R_WC.T), _as_point(p, who) - ca.DM(p_WC))
    excess = ca.vertcat(_guarded_norm(p_C[:2]) - radius, ca.fabs(p_C[2]) - half_length)
    return _signed_from_excess(excess)
