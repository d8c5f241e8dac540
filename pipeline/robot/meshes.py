"""Collision meshes of a URDF: finding and reading them, their box tree, and their bounding primitive.

Most vendors' URDFs describe collision geometry as ``<mesh>`` files only.
Localization meets lines of action with the mesh's own triangles, through
the box tree of `ftcollide.robot.bvh`. Each mesh also gets the capsule or
cylinder of least volume, along one of its principal axes, that holds every
vertex (`bounding_primitive`), with its gap to the mesh (`PrimitiveFit`):
`collide model` shows it, and it tells how far a primitive stand-in for the
mesh would be off.

Reading is trimesh's (STL, OBJ, and Collada through pycollada, its units
applied; the scene graph of a Collada file is flattened with its node
transforms). A prepared mesh (triangles, box tree, bounding primitive) is
cached by the file's content and scale under `ftcollide.base.cache.cache_dir`, so
a cached load neither parses the file nor imports trimesh.

A mesh file is found from ``package://PKG/rest`` by looking for a folder
named PKG above the URDF, then in ``$ROS_PACKAGE_PATH`` and
``$COLLIDE_PACKAGE_PATH`` (each a ``:``-separated list of folders that hold
packages), then under ``share/PKG`` of each prefix in ``$AMENT_PREFIX_PATH``
(a sourced ROS 2 workspace), and finally for ``rest`` beside the URDF's folder; ``file://`` and
relative names are taken as paths (relative to the URDF's folder).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..base.cache import cache_dir
from .bvh import Bvh, build_bvh

SURFACE_SAMPLES = 4000  # points on the primitive for its gap to the mesh
NEAREST = 32  # mesh samples whose triangles are measured exactly, per point
CACHE_VERSION = "2"  # part of the cache key: change it when the preparation changes
FORMATS = (".stl", ".obj", ".dae")


class MeshError(ValueError):
    """A mesh file that cannot be used: its message says what was expected."""


def resolve_mesh(filename: str, urdf_path: Path) -> Path | None:
    """The mesh file a URDF ``filename`` names, or None when it is nowhere to be found."""
    base = urdf_path.resolve().parent
    if filename.startswith("file://"):
        candidates = [Path(filename[len("file://"):])]
    elif filename.startswith("package://"):
        package, _, rest = filename[len("package://"):].partition("/")
        candidates = [d / rest for d in (base, *base.parents) if d.name == package]
        for var in ("ROS_PACKAGE_PATH", "COLLIDE_PACKAGE_PATH"):
            candidates += [Path(d) / package / rest for d in os.environ.get(var, "").split(os.pathsep) if d]
        # a sourced ROS 2 workspace: each prefix installs its packages' files under share/PKG
        candidates += [Path(d) / "share" / package / rest
                       for d in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if d]
        candidates += [base.parent / rest, base / rest]
    else:
        candidates = [Path(filename) if Path(filename).is_absolute() else base / filename]
    return next((c for c in candidates if c.is_file()), None)


def read_mesh(path: Path) -> np.ndarray:
    """Triangles of an STL, OBJ or Collada file, (m, 3, 3), in metres for Collada (its ``<unit>``), else as stored.

    Raises:
        MeshError: an unsupported format, or a file that is not a mesh of that format.
    """
    suffix = _supported(path)
    import trimesh

    try:
        loaded: Any = trimesh.load(str(path), file_type=suffix[1:], force="scene")  # a Scene, force= says
    except Exception as exc:  # trimesh raises what its parsers raise: every one means "not such a mesh"
        raise MeshError(f"a readable {suffix[1:].upper()} mesh ({exc.__class__.__name__})") from None
    units = getattr(loaded, "units", None)
    if suffix == ".dae" and units not in (None, "meters", "m"):
        try:
            loaded = loaded.convert_units("meters")
        except Exception:
            raise MeshError(f"a Collada unit collide can convert to metres, got {units!r}") from None
    parts = [g.triangles @ T[:3, :3].T + T[:3, 3] for name in loaded.graph.nodes_geometry
             for T, g in [(loaded.graph[name][0], loaded.geometry[loaded.graph[name][1]])]
             if hasattr(g, "triangles")]
    tris = np.concatenate(parts).astype(float) if parts else np.zeros((0, 3, 3))
    if tris.shape[0] == 0:
        raise MeshError("a mesh with at least one triangle")
    if not np.all(np.isfinite(tris)):
        raise MeshError("finite vertex coordinates")
    return tris


def _supported(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise MeshError(f"an STL, OBJ or Collada (.dae) mesh, got {suffix or 'no suffix'} (convert it, e.g. with "
                        "meshlab)")
    return suffix


@dataclass(frozen=True, eq=False)
class CollisionMesh:
    """A mesh ready for localization, in its own frame (scale applied): box tree and bounding primitive."""

    bvh: Bvh
    bound: PrimitiveFit

    @property
    def triangles(self) -> np.ndarray:
        return self.bvh.triangles


def load_collision_mesh(path: Path, scale=(1.0, 1.0, 1.0)) -> CollisionMesh:
    """A mesh file, scaled, with its box tree and bounding primitive; cached by content and scale.

    Raises:
        MeshError, OSError: the file cannot be used.
    """
    _supported(path)
    data = path.read_bytes()
    scale = np.asarray(scale, dtype=float)
    key = hashlib.sha256(CACHE_VERSION.encode() + path.suffix.lower().encode() + data + scale.tobytes()
                         ).hexdigest()[:24]
    cached = _cache_folder() / f"{key}.npz"
    try:
        with np.load(cached) as z:
            bvh = Bvh(**{k: z[k] for k in ("triangles", "lo", "hi", "left", "right", "start", "count")})
            bound = PrimitiveFit(str(z["kind"]), z["pose"], *map(float, z["fit"]))
        return CollisionMesh(bvh, bound)
    except (OSError, ValueError, KeyError, TypeError):
        pass
    triangles = read_mesh(path) * scale
    mesh = CollisionMesh(build_bvh(triangles), bounding_primitive(triangles))
    b = mesh.bound
    try:
        fd, tmp = tempfile.mkstemp(dir=cached.parent, suffix=".npz.tmp")
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **mesh.bvh.arrays(), kind=b.kind, pose=b.pose,  # type: ignore[arg-type]  # numpy's stub
                     fit=np.array([b.radius, b.length, b.gap_median, b.gap_p95]))
        os.replace(tmp, cached)
    except OSError:  # a read-only cache: prepare it again next time
        pass
    return mesh


def _cache_folder() -> Path:
    folder = cache_dir() / "meshes"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        folder = Path(tempfile.gettempdir()) / "collide-meshes"
        folder.mkdir(parents=True, exist_ok=True)
    return folder


def decimate(triangles: np.ndarray, cell_m: float) -> np.ndarray:
    """A light copy of a mesh for drawing: vertices clustered on a ``cell_m`` grid, collapsed and repeated
    triangles dropped, the rest keeping their winding (so their normals still face out)."""
    v = triangles.reshape(-1, 3)
    keys = np.floor(v / cell_m).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    centre = np.zeros((inverse.max() + 1, 3))
    np.add.at(centre, inverse, v)
    centre /= np.bincount(inverse)[:, None]
    f = inverse.reshape(-1, 3)
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[keep]
    _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    return centre[f[np.sort(first)]]


@dataclass(frozen=True)
class PrimitiveFit:
    """A bounding primitive of a mesh: kind, pose (z along the axis), radius and length, and its gap."""

    kind: str  # "capsule" or "cylinder"
    pose: np.ndarray
    radius: float
    length: float
    gap_median: float  # m: distance from the primitive's surface to the mesh's, median over the surface
    gap_p95: float


def bounding_primitive(triangles: np.ndarray) -> PrimitiveFit:
    """The smallest capsule or cylinder along one of the mesh's principal axes that holds every vertex.

    Each of the three principal axes (a squat link's axis need not be the
    longest) gives a bounding capsule and a bounding cylinder, centred on the
    vertices' extent; the one of least volume is kept.
    """
    triangles = np.asarray(triangles, dtype=float).reshape(-1, 3, 3)
    v = np.unique(triangles.reshape(-1, 3), axis=0)
    mean = v.mean(axis=0)
    _, _, axes = np.linalg.svd(v - mean, full_matrices=False)
    best = None
    for axis in axes:
        a = (v - mean) @ axis
        mid = 0.5 * (a.max() + a.min())
        centre = mean + mid * axis
        a = a - mid
        radial = np.linalg.norm((v - centre) - np.outer(a, axis), axis=1)
        radius = max(float(radial.max()), 1e-6)
        # a vertex at (a, r) is inside a capsule whose segment reaches |a| - sqrt(R² - r²)
        half = max(float(np.max(np.abs(a) - np.sqrt(np.maximum(radius**2 - radial**2, 0.0)))), 0.0)
        length = float(2.0 * np.abs(a).max())
        for kind, straight, volume in (("capsule", 2.0 * half, np.pi * radius**2 * (2.0 * half + 4.0 / 3.0 * radius)),
                                       ("cylinder", length, np.pi * radius**2 * length)):
            if best is None or volume < best[0]:
                best = (volume, kind, axis, centre, radius, straight)
    assert best is not None  # three axes were tried
    _, kind, axis, centre, radius, straight = best
    pose = np.eye(4)
    pose[:3, :3] = _frame_with_z(axis)
    pose[:3, 3] = centre
    gaps = _gap(triangles, pose, radius, straight, caps=kind == "capsule")
    return PrimitiveFit(kind, pose, radius, straight, float(np.median(gaps)), float(np.percentile(gaps, 95)))


def _frame_with_z(z: np.ndarray) -> np.ndarray:
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _surface_points(triangles: np.ndarray, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points spread over the triangles by area, and every vertex; with the triangle each lies on."""
    area = 0.5 * np.linalg.norm(np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]), axis=1)
    pick = rng.choice(len(triangles), size=n, p=area / area.sum()) if area.sum() > 0 else np.zeros(0, int)
    u, w = rng.uniform(size=(2, pick.size))
    flip = u + w > 1.0
    u, w = np.where(flip, 1.0 - u, u), np.where(flip, 1.0 - w, w)
    t = triangles[pick]
    inside = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + w[:, None] * (t[:, 2] - t[:, 0])
    owner = np.concatenate([pick, np.repeat(np.arange(len(triangles)), 3)])
    return np.concatenate([inside, triangles.reshape(-1, 3)]), owner


def _distance_to_triangles(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance from each point ``p`` (..., 3) to its triangle ``tri`` (..., 3, 3) (Ericson's closest point)."""
    a, b, c = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    bp, cp = p - b, p - c
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v_in, w_in = vb / denom, vc / denom
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    closest = a + v_in[..., None] * ab + w_in[..., None] * ac  # inside the face
    regions = [  # later entries win: edges over the face, vertices over edges
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + t_ab[..., None] * ab),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + t_ac[..., None] * ac),
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + t_bc[..., None] * (c - b)),
        ((d1 <= 0) & (d2 <= 0), a),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d6 >= 0) & (d5 <= d6), c),
    ]
    for where, q in regions:
        closest = np.where(where[..., None], q, closest)
    closest = np.where(np.isfinite(closest), closest, a)  # a degenerate (zero-area) triangle: its first vertex
    return np.linalg.norm(p - closest, axis=-1)


def _gap(triangles: np.ndarray, pose: np.ndarray, radius: float, length: float, caps: bool) -> np.ndarray:
    """Distances from points spread over a capsule's (or cylinder's) surface to the nearest point of the mesh."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    mesh_points, owner = _surface_points(triangles, 5 * SURFACE_SAMPLES, rng)
    n = SURFACE_SAMPLES
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    flat = d[:, :2] / np.maximum(np.linalg.norm(d[:, :2], axis=1, keepdims=True), 1e-12)
    sides = np.column_stack([radius * flat, rng.uniform(-0.5, 0.5, n) * length])
    if caps:  # hemispheres beyond the straight part
        ends = d * radius + np.outer(np.sign(d[:, 2]), [0.0, 0.0, 0.5 * length])
        end_area = 4.0 * np.pi * radius**2
    else:  # flat discs
        rho = radius * np.sqrt(rng.uniform(size=n))
        ends = np.column_stack([rho[:, None] * flat, np.sign(d[:, 2]) * 0.5 * length])
        end_area = 2.0 * np.pi * radius**2
    side_area = 2.0 * np.pi * radius * length
    on_side = rng.uniform(size=n) < side_area / (side_area + end_area)
    local = np.where(on_side[:, None], sides, ends)
    points = local @ pose[:3, :3].T + pose[:3, 3]
    # exact distances to the triangles under the nearest surface samples
    _, near = cKDTree(mesh_points).query(points, k=min(NEAREST, len(mesh_points)))
    near = np.atleast_2d(near.T).T
    return _distance_to_triangles(points[:, None, :], triangles[owner[near]]).min(axis=1)
