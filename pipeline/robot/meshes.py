"""Mesh collision geometry of a URDF: reading it, and the bounding primitive localization uses.

Most vendors' URDFs describe collision geometry as ``<mesh>`` files only.
Localization intersects lines with primitives, so each readable mesh of a
link without primitives is replaced by the capsule or cylinder of least
volume, along one of the mesh's principal axes, that contains every vertex
(`bounding_primitive`). It is an outer approximation: a contact point found
on it lies off the mesh's surface by about the primitive's gap to the mesh,
which `PrimitiveFit` states. Fits are cached by content (`fit_mesh`).

Readers: STL (binary and ASCII) and Wavefront OBJ (``v`` and ``f`` lines).
A mesh file is found from ``package://PKG/rest`` by looking for a folder
named PKG above the URDF, then in ``$ROS_PACKAGE_PATH`` and
``$COLLIDE_PACKAGE_PATH`` (each a ``:``-separated list of folders that hold
packages), and finally for ``rest`` beside the URDF's folder; ``file://`` and
relative names are taken as paths (relative to the URDF's folder).
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cache import cache_dir

SURFACE_SAMPLES = 4000  # points on the primitive for its gap to the mesh
NEAREST = 32  # mesh samples whose triangles are measured exactly, per point
FIT_VERSION = "1"  # part of the fit cache's key: change it when the fit changes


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
        candidates += [base.parent / rest, base / rest]
    else:
        candidates = [Path(filename) if Path(filename).is_absolute() else base / filename]
    return next((c for c in candidates if c.is_file()), None)


def read_mesh(path: Path) -> np.ndarray:
    """Triangles of an STL or OBJ file, (m, 3, 3) in the file's units.

    Raises:
        MeshError: an unsupported format, or a file that is not a mesh of that format.
    """
    return _parse(_supported(path), path.read_bytes())


def _supported(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in (".stl", ".obj"):
        raise MeshError(f"an STL or OBJ mesh, got {suffix or 'no suffix'} (convert it, e.g. with meshlab)")
    return suffix


def _parse(suffix: str, data: bytes) -> np.ndarray:
    tris = _stl(data) if suffix == ".stl" else _obj(data.decode("utf-8", errors="replace"))
    if tris.shape[0] == 0:
        raise MeshError("a mesh with at least one triangle")
    if not np.all(np.isfinite(tris)):
        raise MeshError("finite vertex coordinates")
    return tris


def _stl(data: bytes) -> np.ndarray:
    if len(data) >= 84:
        (count,) = struct.unpack_from("<I", data, 80)
        if len(data) == 84 + 50 * count:  # binary: the size says so, whatever the header's first bytes
            rec = np.frombuffer(data, dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]),
                                count=count, offset=84)
            return rec["v"].astype(float)
    text = data.decode("ascii", errors="replace")
    if not text.lstrip().startswith("solid"):
        raise MeshError("a binary STL (84 + 50 bytes per triangle) or an ASCII STL ('solid ...')")
    coords = [line.split()[1:4] for line in text.splitlines() if line.strip().startswith("vertex")]
    try:
        v = np.array(coords, dtype=float)
    except ValueError:
        raise MeshError("three numbers on every ASCII STL 'vertex' line") from None
    if v.shape[0] % 3:
        raise MeshError("three vertices per ASCII STL facet")
    return v.reshape(-1, 3, 3)


def _obj(text: str) -> np.ndarray:
    vertices, faces = [], []
    for line in text.splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            vertices.append(parts[1:4])
        elif parts[0] == "f":
            idx = [int(p.split("/")[0]) for p in parts[1:]]
            faces += [(idx[0], idx[k], idx[k + 1]) for k in range(1, len(idx) - 1)]  # fan of a polygon
    try:
        v = np.array(vertices, dtype=float).reshape(-1, 3)
        f = np.array(faces, dtype=np.int64).reshape(-1, 3)
    except ValueError:
        raise MeshError("'v x y z' and 'f i j k' lines in the OBJ file") from None
    f = np.where(f < 0, f + len(v), f - 1)  # 1-based, negative counts from the end
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise MeshError("OBJ face indices within the vertex list")
    return v[f]


def fit_mesh(path: Path, scale, pose: np.ndarray) -> PrimitiveFit:
    """The bounding primitive of a mesh file, scaled then posed in its link's frame.

    Fits are cached by the file's content, the scale and the pose (under the
    cache folder of `pipeline.cache.cache_dir`), so a large mesh costs its
    fit once, not at every model load.

    Raises:
        MeshError, OSError: the file cannot be used.
    """
    import hashlib
    import json

    suffix = _supported(path)
    data = path.read_bytes()
    scale = np.asarray(scale, dtype=float)
    pose = np.asarray(pose, dtype=float)
    key = hashlib.sha256(FIT_VERSION.encode() + data + scale.tobytes() + pose.tobytes()).hexdigest()[:24]
    cached = _cache_folder() / f"{key}.json"
    try:
        d = json.loads(cached.read_text())
        return PrimitiveFit(d["kind"], np.array(d["pose"]), d["radius"], d["length"], d["gap_median"], d["gap_p95"])
    except (OSError, ValueError, KeyError):
        pass
    triangles = _parse(suffix, data) * scale
    fit = bounding_primitive(triangles @ pose[:3, :3].T + pose[:3, 3])
    doc = {"kind": fit.kind, "pose": fit.pose.tolist(), "radius": fit.radius, "length": fit.length,
           "gap_median": fit.gap_median, "gap_p95": fit.gap_p95}
    try:
        tmp = cached.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(doc))
        os.replace(tmp, cached)
    except OSError:  # a read-only cache: fit again next time
        pass
    return fit


def _cache_folder() -> Path:
    folder = cache_dir() / "meshes"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        pass
    return folder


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
