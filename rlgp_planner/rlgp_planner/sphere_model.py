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

A mesh (coal BVHModel, e.g. the PR2's links) is covered by a fit, not a grid (cover_mesh): its surface is sampled
so finely that every surface point is within `gap` of a sample (and, for a closed mesh, its inside on a grid), the
samples are clustered (k-means, farthest-point seeds), each cluster's sphere is its smallest enclosing ball grown
by `gap`, and the fewest spheres within `max_overshoot` are kept (overshoot measured at points on each sphere's
surface: how far outside the mesh they are). Every vertex and every surface point lies inside some sphere. Fits are
slow (tenths of a second per link), so SphereModel.from_robot keeps them in a cache file per robot (sphere_cache).
"""

from __future__ import annotations

import enum
import hashlib
import math
import os
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Final, Literal, Sequence, TypeVar

import casadi as ca
import coal
import numpy as np

from rlgp_core.errors import ConfigError, QueryError
from rlgp_core.robot_model import RobotModel

from .casadi_kinematics import SymbolicKinematics, SymbolicT

_Candidate = TypeVar("_Candidate")
# a CasADi value of one kind throughout a signature (casadi's stubs type each operation per kind, not for the union)
_Value = TypeVar("_Value", ca.SX, ca.MX, ca.DM)

# bounds of the cylinder layout search (a robot link's cylinder needs far fewer)
_MAX_RINGS = 8
_MAX_SECTORS = 64


@dataclass(frozen=True)
class Sphere:
    link: str  # frame the centre is expressed in
    centre: np.ndarray  # p_LS, metres
    radius: float
    geometry: str  # the collision geometry it helps cover


@dataclass(frozen=True)
class Covering:
    """Spheres covering one primitive, in the primitive's own frame."""

    centres: np.ndarray  # N x 3
    radii: np.ndarray  # N
    overshoot: float  # farthest any sphere reaches beyond the primitive


# ----- coverings of primitives (in their own frame) ---------------------------------------------------------
def _validate_budget(max_spheres: int, max_overshoot: float) -> None:
    if not (isinstance(max_spheres, (int, np.integer)) and max_spheres >= 1):
        raise ConfigError(f"sphere model: max_spheres_per_geometry must be an integer >= 1, got {max_spheres!r}")
    if not (math.isfinite(max_overshoot) and max_overshoot > 0):
        raise ConfigError(f"sphere model: max_overshoot must be a finite number > 0 (metres), got {max_overshoot!r}")


def _pick(candidates: Sequence[tuple[int, float, _Candidate]], max_overshoot: float) -> _Candidate:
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


def _cylinder_layout(
    radius: float, half_length: float, slabs: int, rings: int, max_overshoot: float, max_sectors: int
) -> tuple[int, float, list[tuple[int, float, float]]]:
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
                break  # more sectors only cost more spheres
        sectors, rho_c, r, reach = _pick(options, max_overshoot)
        layout.append((sectors, rho_c, r))
        overshoot = max(overshoot, reach)
    return slabs * sum(sectors for sectors, _, _ in layout), overshoot, layout


def cover_cylinder(radius: float, half_length: float, max_spheres: int, max_overshoot: float) -> Covering:
    """z-axis cylinder: slabs along z; in each, concentric rings cut into annular sectors."""
    _validate_budget(max_spheres, max_overshoot)
    if not (math.isfinite(radius) and radius > 0 and math.isfinite(half_length) and half_length > 0):
        raise ConfigError(
            f"sphere model: cylinder radius and half length must be finite and > 0, got {radius!r}, {half_length!r}"
        )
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


# ----- coverings of meshes ----------------------------------------------------------------------------------
MESH_FIT_VERSION = 1  # part of the cache key: bump when the fit changes
_SPHERE_DIRECTIONS = 48  # points per sphere surface where the overshoot is measured
_SURFACE_POINTS = 2000  # about this many surface samples per mesh (more when the overshoot bound needs it)
_SURFACE_CANDIDATE_STRIDE = 3  # every third surface sample is a candidate centre too
_INTERIOR_POINTS = 800  # grid points in a closed mesh's bounding box (candidate centres)


def mesh_arrays(geometry: coal.BVHModelBase) -> tuple[np.ndarray, np.ndarray]:
    """(vertices n x 3, triangles m x 3 vertex indices) of a coal BVH mesh, in its own frame (scale applied)."""
    vertices = np.array(geometry.vertices(), float).reshape(-1, 3)
    triangles = np.array(
        [[t[0], t[1], t[2]] for t in (geometry.tri_indices(k) for k in range(geometry.num_tris))], int
    ).reshape(-1, 3)
    return vertices, triangles


def _is_closed(triangles: np.ndarray) -> bool:
    """Every edge shared by exactly two triangles."""
    edges = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return len(counts) > 0 and bool(np.all(counts == 2))


def _surface_samples(vertices: np.ndarray, triangles: np.ndarray, spacing: float) -> tuple[np.ndarray, float]:
    """(points, gap): barycentric grids on the triangles, every surface point within `gap` of one of them.

    A triangle cut into n^2 similar ones of longest edge e/n: each point of one is within (e/n)/sqrt(3) of its
    corners (its circumradius if acute, half its longest edge if not)."""
    points, gap = [vertices], 0.0
    for a, b, c in vertices[triangles]:
        longest = max(float(np.linalg.norm(b - a)), float(np.linalg.norm(c - b)), float(np.linalg.norm(a - c)))
        n = max(1, math.ceil(longest / spacing))
        gap = max(gap, longest / n / math.sqrt(3.0))
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        u, v = i[keep] / n, j[keep] / n
        points.append(a + np.outer(u, b - a) + np.outer(v, c - a))
    return np.unique(np.round(np.concatenate(points), 12), axis=0), gap


def _inside(points: np.ndarray, vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Ray parity (Moeller-Trumbore) along a fixed oblique direction: True inside a closed mesh."""
    direction = np.array([0.5773, 0.5774, 0.5775])
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    e1, e2 = b - a, c - a
    h = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-15
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = points[:, None, :] - a[None]
    u = np.einsum("pij,ij->pi", s, h) * inv
    q = np.cross(s, e1[None])
    v = np.einsum("k,pik->pi", direction, q) * inv
    t = np.einsum("ij,pij->pi", e2, q) * inv
    hits = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    return (hits.sum(axis=1) % 2) == 1


def distance_to_triangles(points: np.ndarray, vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unsigned distance of each point to the nearest triangle (closest point on a triangle, Ericson 5.1.5)."""
    a, b, c = (vertices[triangles[:, k]][None] for k in range(3))
    p = points[:, None, :]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (
        np.einsum("pik,pik->pi", np.broadcast_to(ab, ap.shape), ap),
        np.einsum("pik,pik->pi", np.broadcast_to(ac, ap.shape), ap),
    )
    bp, cp = p - b, p - c
    d3, d4 = (
        np.einsum("pik,pik->pi", np.broadcast_to(ab, bp.shape), bp),
        np.einsum("pik,pik->pi", np.broadcast_to(ac, bp.shape), bp),
    )
    d5, d6 = (
        np.einsum("pik,pik->pi", np.broadcast_to(ab, cp.shape), cp),
        np.einsum("pik,pik->pi", np.broadcast_to(ac, cp.shape), cp),
    )
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    total = va + vb + vc
    safe = np.where(np.abs(total) > 1e-300, total, 1.0)
    v, w = vb / safe, vc / safe
    closest = a + ab * v[..., None] + ac * w[..., None]  # interior of the face

    def ratio(num, den):
        return np.clip(num / np.where(np.abs(den) > 1e-300, den, 1.0), 0.0, 1.0)[..., None]

    regions = [  # (condition, closest point), later ones take precedence only where earlier ones did not hold
        ((d1 <= 0) & (d2 <= 0), np.broadcast_to(a, p.shape[:1] + a.shape[1:])),
        ((d3 >= 0) & (d4 <= d3), np.broadcast_to(b, p.shape[:1] + b.shape[1:])),
        ((d6 >= 0) & (d5 <= d6), np.broadcast_to(c, p.shape[:1] + c.shape[1:])),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * ratio(d1, d1 - d3)),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * ratio(d2, d2 - d6)),
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + (c - b) * ratio(d4 - d3, (d4 - d3) + (d5 - d6))),
    ]
    decided = np.zeros(d1.shape, bool)
    result = closest.copy()
    for condition, point in regions:
        take = condition & ~decided
        result[take] = point[take]
        decided |= take
    return np.min(np.linalg.norm(p - result, axis=2), axis=1)


def _fibonacci_directions(n: int) -> np.ndarray:
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    angle = math.pi * (1 + math.sqrt(5.0)) * k
    rho = np.sqrt(1 - z * z)
    return np.column_stack([rho * np.cos(angle), rho * np.sin(angle), z])


def mesh_overshoot(
    centres: np.ndarray,
    radii: np.ndarray,
    vertices: np.ndarray,
    triangles: np.ndarray,
    closed: bool,
    directions: int = _SPHERE_DIRECTIONS,
) -> float:
    """Farthest that points on the spheres' surfaces lie outside the mesh (a closed mesh's inside counts 0)."""
    probes = (centres[:, None, :] + radii[:, None, None] * _fibonacci_directions(directions)[None]).reshape(-1, 3)
    distance = distance_to_triangles(probes, vertices, triangles)
    if closed:
        distance[_inside(probes, vertices, triangles)] = 0.0
    return float(distance.max())


def _greedy_cover(
    samples: np.ndarray, gap: float, candidates: np.ndarray, depth: np.ndarray, reach: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """Greedy set cover of the samples by balls B(c_j, depth_j + reach) (each within `reach` of the solid, which
    holds B(c_j, depth_j)), a sample counting as covered with `gap` to spare; then each ball shrunk to the samples
    it was picked for. (centres, radii), or None if some sample is out of every ball."""
    radius = depth + reach
    covers = np.zeros((len(candidates), len(samples)), bool)
    for chunk in range(0, len(candidates), 256):
        d = np.linalg.norm(candidates[chunk : chunk + 256, None, :] - samples[None], axis=2)
        covers[chunk : chunk + 256] = d + gap <= radius[chunk : chunk + 256, None]
    if not covers.any(axis=0).all():
        return None
    counts = covers.sum(axis=1)
    uncovered = np.ones(len(samples), bool)
    centres, radii = [], []
    while uncovered.any():
        j = int(np.argmax(counts))
        newly = covers[j] & uncovered
        uncovered &= ~newly
        counts -= covers[:, newly].sum(axis=1)
        centres.append(candidates[j])
        radii.append(float(np.max(np.linalg.norm(samples[newly] - candidates[j], axis=1))) + gap)
    return np.array(centres), np.array(radii)


def cover_mesh(vertices: np.ndarray, triangles: np.ndarray, max_spheres: int, max_overshoot: float) -> Covering:
    """Spheres holding every vertex and every surface point of a triangle mesh: the fewest a greedy cover finds
    within max_overshoot, or, when that takes more than max_spheres, the least overshoot (bisected) within them.

    Candidate centres are the surface samples (depth 0) and, for a closed mesh, grid points inside it (depth: the
    distance to its surface). A sphere of radius depth + reach about such a centre reaches at most `reach` beyond the
    mesh (every point of it is within reach of the inscribed ball), so the overshoot is a bound, not an estimate."""
    _validate_budget(max_spheres, max_overshoot)
    vertices = np.asarray(vertices, float)
    triangles = np.asarray(triangles, int)
    if (
        vertices.ndim != 2
        or vertices.shape[1] != 3
        or len(vertices) == 0
        or not np.all(np.isfinite(vertices))
        or triangles.ndim != 2
        or triangles.shape[1] != 3
        or len(triangles) == 0
        or triangles.min() < 0
        or triangles.max() >= len(vertices)
    ):
        raise ConfigError(
            f"sphere model: a mesh needs finite n x 3 vertices and m x 3 triangle indices into them, "
            f"got shapes {vertices.shape} and {triangles.shape}"
        )
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    extent = float(np.linalg.norm(high - low))
    # about _SURFACE_POINTS samples; the gap (at most 0.58 spacing) stays below the overshoot bound
    spacing = min(max_overshoot, max(math.sqrt(_mesh_area(vertices, triangles) / _SURFACE_POINTS), 0.003))
    samples, gap = _surface_samples(vertices, triangles, spacing)
    candidates = samples[::_SURFACE_CANDIDATE_STRIDE]
    depth = np.zeros(len(candidates))
    if _is_closed(triangles):
        step = max(float(np.prod(high - low) / _INTERIOR_POINTS) ** (1 / 3), 1e-4)
        axes = [np.arange(low[i] + step / 2, high[i], step) for i in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        grid = grid[_inside(grid, vertices, triangles)] if len(grid) else grid
        if len(grid):
            candidates = np.concatenate([grid, candidates])
            depth = np.concatenate([distance_to_triangles(grid, vertices, triangles), depth])

    def covering(reach: float) -> Covering | None:
        found = _greedy_cover(samples, gap, candidates, depth, reach)
        if found is None:
            return None
        centres, radii = found
        depths = depth[[int(np.flatnonzero((candidates == c).all(axis=1))[0]) for c in centres]]
        return Covering(centres, radii, float(np.max(np.maximum(radii - depths, 0.0))))

    reach = max_overshoot
    best = covering(reach)
    if best is not None and len(best.radii) <= max_spheres:
        return best
    low_reach, high_reach = reach, max(reach, extent)
    best = covering(high_reach)
    for _ in range(6):  # reach within 1.6 % of the interval
        middle = (low_reach + high_reach) / 2
        found = covering(middle)
        if found is not None and len(found.radii) <= max_spheres:
            best, high_reach = found, middle
        else:
            low_reach = middle
    if best is None:  # the widest reach (the mesh's extent) left a sample outside every ball
        raise ConfigError(f"sphere model: no covering of the mesh found, even reaching {high_reach:.3f} m beyond it")
    return best


def _mesh_area(vertices: np.ndarray, triangles: np.ndarray) -> float:
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    return float(0.5 * np.sum(np.linalg.norm(np.cross(b - a, c - a), axis=1)))


# ----- the cache of mesh fits ----------------------------------------------------------------------------------
def sphere_cache_dir() -> Path:
    """$RLGP_SPHERE_CACHE, else $XDG_CACHE_HOME/rlgp/spheres (~/.cache/rlgp/spheres)."""
    if os.environ.get("RLGP_SPHERE_CACHE"):
        return Path(os.environ["RLGP_SPHERE_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rlgp" / "spheres"


def _mesh_key(vertices: np.ndarray, triangles: np.ndarray, max_spheres: int, max_overshoot: float) -> str:
    """Digest of the mesh as loaded (file contents and scale) and the fit's parameters and version."""
    digest = hashlib.sha256(f"mesh-fit v{MESH_FIT_VERSION} {int(max_spheres)} {float(max_overshoot)!r}".encode())
    digest.update(np.ascontiguousarray(vertices, "<f8").tobytes())
    digest.update(np.ascontiguousarray(triangles, "<i8").tobytes())
    return digest.hexdigest()


def _load_cached(path: Path, key: str) -> Covering | None:
    """The stored covering, or None if the file is missing, unreadable, for another key or not a valid covering."""
    try:
        with np.load(path, allow_pickle=False) as data:
            stored_key = str(data["key"])
            centres, radii, overshoot = (
                np.array(data["centres"], float),
                np.array(data["radii"], float),
                float(data["overshoot"]),
            )
    except Exception:  # a truncated or foreign file: rebuilt, never trusted
        return None
    if (
        stored_key != key
        or centres.ndim != 2
        or centres.shape[1:] != (3,)
        or radii.shape != (len(centres),)
        or len(centres) == 0
        or not (
            np.all(np.isfinite(centres))
            and np.all(np.isfinite(radii))
            and np.all(radii > 0)
            and math.isfinite(overshoot)
        )
    ):
        return None
    return Covering(centres, radii, overshoot)


def _store(path: Path, key: str, covering: Covering) -> None:
    """Atomically (a temporary in the same folder, then os.replace); a cache that cannot be written is skipped."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError:
        return
    try:
        with os.fdopen(descriptor, "wb") as stream:
            np.savez(
                stream,
                key=np.array(key),
                centres=covering.centres,
                radii=covering.radii,
                overshoot=np.array(covering.overshoot),
            )
        os.replace(temporary, path)
    except OSError:
        if os.path.exists(temporary):
            os.unlink(temporary)


def cover_mesh_cached(
    vertices: np.ndarray, triangles: np.ndarray, max_spheres: int, max_overshoot: float, cache_dir: Path | None
) -> Covering:
    """cover_mesh, kept in cache_dir/mesh-<key>.npz (None: no cache)."""
    if cache_dir is None:
        return cover_mesh(vertices, triangles, max_spheres, max_overshoot)
    key = _mesh_key(vertices, triangles, max_spheres, max_overshoot)
    path = Path(cache_dir) / f"mesh-{key[:32]}.npz"
    covering = _load_cached(path, key)
    if covering is None:
        covering = cover_mesh(vertices, triangles, max_spheres, max_overshoot)
        _store(path, key, covering)
    return covering


class _Default(enum.Enum):
    """cover_geometry's default cache_dir (sphere_cache_dir()), told apart from None (no cache)."""

    CACHE = enum.auto()


_DEFAULT_CACHE: Final = _Default.CACHE


def cover_geometry(
    geometry: object,
    max_spheres: int,
    max_overshoot: float,
    name: str,
    cache_dir: Path | None | Literal[_Default.CACHE] = _DEFAULT_CACHE,
) -> Covering:
    """The covering of one coal geometry; a mesh's fit comes from (and goes to) cache_dir (default
    sphere_cache_dir(); None: fitted every time)."""
    if isinstance(geometry, coal.BVHModelBase):
        directory = sphere_cache_dir() if cache_dir is _DEFAULT_CACHE else cache_dir
        return cover_mesh_cached(*mesh_arrays(geometry), max_spheres, max_overshoot, directory)
    if isinstance(geometry, coal.Box):
        return cover_box(np.asarray(geometry.halfSide), max_spheres, max_overshoot)
    if isinstance(geometry, coal.Cylinder):
        return cover_cylinder(float(geometry.radius), float(geometry.halfLength), max_spheres, max_overshoot)
    if isinstance(geometry, coal.Sphere):
        return Covering(np.zeros((1, 3)), np.array([float(geometry.radius)]), 0.0)
    raise ConfigError(
        f"sphere model: collision geometry '{name}' is a {type(geometry).__name__}; only coal Box, "
        f"Cylinder, Sphere and BVH meshes can be covered (leave its link out with links=...)"
    )


# ----- the robot's sphere model --------------------------------------------------------------------------------
@dataclass(frozen=True)
class SphereModel:
    spheres: tuple[Sphere, ...]
    overshoot: dict[str, float]  # per collision geometry name

    @classmethod
    def from_robot(
        cls,
        robot: RobotModel,
        max_spheres_per_geometry: int = 64,
        max_overshoot: float = 0.035,
        links: Iterable[str] | None = None,
        cache_dir: Path | None | Literal[_Default.CACHE] = _DEFAULT_CACHE,
    ) -> "SphereModel":
        """Covers the collision geometries of `links` (default: all links with geometry); mesh fits are cached in
        cache_dir (see cover_geometry)."""
        model = robot.model
        objects = list(robot.geometry_model.geometryObjects)
        links_with_geometry = sorted({model.frames[o.parentFrame].name for o in objects})
        wanted = set(links_with_geometry if links is None else links)
        unknown = wanted - set(links_with_geometry)
        if unknown:
            raise ConfigError(
                f"sphere model of robot {robot.config.name}: links {sorted(unknown)} have no collision "
                f"geometry; links with geometry: {links_with_geometry}"
            )
        spheres: list[Sphere] = []
        overshoot: dict[str, float] = {}
        for obj in objects:
            frame = model.frames[obj.parentFrame]
            if frame.name not in wanted:
                continue
            covering = cover_geometry(obj.geometry, max_spheres_per_geometry, max_overshoot, obj.name, cache_dir)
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

    def sphere_centres(self, kin: SymbolicKinematics, q_sym: SymbolicT) -> list[tuple[SymbolicT, float, str]]:
        """(p_WS 3x1 expression, radius, link) per sphere; each link's pose is built once."""
        poses = {link: kin.frame_pose(q_sym, link) for link in self.links}
        result: list[tuple[SymbolicT, float, str]] = []
        for sphere in self.spheres:
            R_WL, p_WL = poses[sphere.link]
            result.append((p_WL + ca.mtimes(R_WL, ca.DM(sphere.centre)), sphere.radius, sphere.link))
        return result

    def centres_function(self, kin: SymbolicKinematics) -> ca.Function:
        """ca.Function('sphere_centres', [q], [3 x N]): all centres at once, column k is spheres[k]."""
        centres = [c for c, _, _ in self.sphere_centres(kin, kin.q)]
        return ca.Function("sphere_centres", [kin.q], [ca.horzcat(*centres)], ["q"], ["centres"])


# ----- signed distances (CasADi expressions) ---------------------------------------------------------------------
@dataclass(frozen=True)
class ElementwiseOps:
    """The elementwise operations the batched distances use, so one formula serves CasADi (symbolic, for the
    NLPs) and numpy (numeric, for clearances over many configurations at once, where CasADi's per-call cost of
    converting arrays is what counts)."""

    fabs: Callable[..., Any]
    fmax: Callable[..., Any]
    fmin: Callable[..., Any]
    sqrt: Callable[..., Any]
    if_else: Callable[..., Any]
    stack: Callable[..., Any]  # rows on top of each other


CASADI_OPS = ElementwiseOps(ca.fabs, ca.fmax, ca.fmin, ca.sqrt, ca.if_else, lambda rows: ca.vertcat(*rows))
NUMPY_OPS = ElementwiseOps(np.abs, np.maximum, np.minimum, np.sqrt, np.where, np.stack)


def _guarded_sqrt(squared, ops: ElementwiseOps):
    """sqrt(squared) whose derivative is 0, not NaN, at 0."""
    positive = squared > 0
    return ops.if_else(positive, ops.sqrt(ops.if_else(positive, squared, 1.0)), 0.0)


def _guarded_norm(v: _Value) -> _Value:
    """|v| whose derivative is 0, not NaN, at v = 0."""
    return _guarded_sqrt(ca.sumsqr(v), CASADI_OPS)


def _as_point(p: _Value | np.ndarray, who: str) -> _Value | ca.DM:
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


def _signed_from_excess(excess: _Value) -> _Value:
    """Signed distance from per-axis excesses over a convex product shape (box faces; cylinder side and caps)."""
    outside = _guarded_norm(ca.fmax(excess, 0.0))
    inside = ca.fmin(ca.mmax(excess), 0.0)
    return outside + inside


def sd_point_box(p: _Value | np.ndarray, X_WB: np.ndarray, half_extents: np.ndarray) -> _Value | ca.DM:
    """Exact signed distance of point p (world) to the box of half extents (a, b, c) centred at pose X_WB."""
    who = "sd_point_box"
    R_WB, p_WB = _as_pose(X_WB, who)
    h = np.asarray(half_extents, float)
    if h.shape != (3,):
        raise QueryError(f"{who}: half_extents must be 3 numbers, got {half_extents!r}")
    h = np.array([_positive_size(v, f"half_extents[{i}]", who) for i, v in enumerate(h)])
    p_B = ca.mtimes(ca.DM(R_WB.T), _as_point(p, who) - ca.DM(p_WB))
    return _signed_from_excess(ca.fabs(p_B) - ca.DM(h))


def sd_point_cylinder(p: _Value | np.ndarray, X_WC: np.ndarray, radius: float, half_length: float) -> _Value | ca.DM:
    """Exact signed distance of point p (world) to the cylinder along the z axis of X_WC, centred at its origin."""
    who = "sd_point_cylinder"
    R_WC, p_WC = _as_pose(X_WC, who)
    radius = _positive_size(radius, "radius", who)
    half_length = _positive_size(half_length, "half_length", who)
    p_C = ca.mtimes(ca.DM(R_WC.T), _as_point(p, who) - ca.DM(p_WC))
    excess = ca.vertcat(_guarded_norm(p_C[:2]) - radius, ca.fabs(p_C[2]) - half_length)
    return _signed_from_excess(excess)


# ----- the same signed distances with the primitive as numbers (one function for every obstacle of every world) --
PRIMITIVE_PARAMETERS = 16  # R_WG column-major (9), p_WG (3), half extents (3), cylinder flag (1)
_ABSENT_AXIS = -1e3  # the cylinder's third excess: below every real one, so it never decides the distance


def primitive_parameters(X_WG: np.ndarray, half_extents: np.ndarray | None = None, cylinder: tuple | None = None):
    """The 16 numbers sd_points_primitives reads for a box (half_extents) or a cylinder ((radius, half_length))."""
    X_WG = np.asarray(X_WG, float)
    if (half_extents is None) == (cylinder is None):
        raise QueryError("primitive_parameters: give either half_extents (a box) or cylinder=(radius, half_length)")
    if cylinder is not None:
        size, flag = np.array([cylinder[0], 0.0, cylinder[1]], float), 1.0
    else:
        size, flag = np.asarray(half_extents, float), 0.0
    return np.concatenate([X_WG[:3, :3].ravel(order="F"), X_WG[:3, 3], size, [flag]])


def sd_points_primitives(points, parameters, ops: ElementwiseOps = CASADI_OPS):
    """1 x K: the signed distance of point k (column of 3 x K `points`) to primitive k (column of 16 x K
    `parameters`, primitive_parameters), the same value as sd_point_box / sd_point_cylinder. With NUMPY_OPS the
    arguments may be arrays of 3 x ... and 16 x ... that broadcast."""
    # [k, :] is row k of a CasADi matrix and the k-th slice of an array (a CasADi [k] would be its k-th element)
    R = [parameters[index, :] for index in range(9)]
    offset = [points[a, :] - parameters[9 + a, :] for a in range(3)]
    local = [R[3 * b] * offset[0] + R[3 * b + 1] * offset[1] + R[3 * b + 2] * offset[2] for b in range(3)]
    size, cylinder = [parameters[12 + b, :] for b in range(3)], parameters[15, :]
    radial = _guarded_sqrt(local[0] ** 2 + local[1] ** 2, ops)
    box = [ops.fabs(local[b]) - size[b] for b in range(3)]
    round_ = [radial - size[0], ops.fabs(local[2]) - size[2], _ABSENT_AXIS]
    excess = [(1 - cylinder) * box[b] + cylinder * round_[b] for b in range(3)]
    outside = _guarded_sqrt(sum(ops.fmax(e, 0.0) ** 2 for e in excess), ops)
    inside = ops.fmin(ops.fmax(excess[0], ops.fmax(excess[1], excess[2])), 0.0)
    return outside + inside
