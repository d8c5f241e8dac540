"""Lines of action and their crossings with surface primitives (Wang et al. 2025, §1 and §4).

Every function here is batched over M lines: a point on each line ``p0``
(M, 3) and its unit direction ``e`` (M, 3), expressed in the primitive's own
frame. Axial primitives (cylinder, capsule) run along that frame's z from
``-length/2`` to ``+length/2`` (URDF's convention; the paper puts the axis on
the link's x from ``l_b`` to ``l_t``, which is the same after a rotation and a
shift). A line meets a convex solid in one interval ``[h_in, h_out]`` of its
parameter ``h`` (``r(h) = p0 + h e``); a `Crossing` holds that interval, the
entry and exit points' outward normals, and for the cylinder which of the
nine scenarios the line falls into.

The paper's Table 2 with its nine pictures was lost in extraction; the nine
cases below are ours, from its text: the sign of the discriminant ``Δ``,
whether ``a = 0`` (line parallel to the axis), and where the crossings fall
against the end discs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

EPS = 1e-12

# The nine cylinder scenarios (Wang et al. 2025, §4), in the order the code tells them apart.
CYLINDER_CASES = (
    "side-side",        # Δ > 0: in and out through the side surface
    "side-bottom",      # one crossing on the side, the other on the bottom disc (z = -L/2)
    "side-top",         # one on the side, the other on the top disc (z = +L/2)
    "bottom-top",       # steep line: both side crossings lie beyond the ends; through both discs
    "axial",            # a = 0, inside the radius: parallel to the axis, through both discs
    "tangent",          # Δ = 0 within the length: touches the side along one point
    "miss-beyond-ends",  # Δ > 0 but the crossings of the infinite cylinder lie beyond the ends
    "miss-parallel",    # a = 0 outside the radius
    "miss",             # Δ < 0: the line passes beside the cylinder
)


@dataclass(frozen=True)
class Line:
    """Lines of action in some frame: a point on each (the one closest to the origin), unit direction."""

    point: np.ndarray  # (M, 3)
    direction: np.ndarray  # (M, 3)
    magnitude: np.ndarray  # (M,) |F|, N
    pitch: np.ndarray  # (M,) λ = F·M / |F|², m


def line_of_action(force: np.ndarray, moment: np.ndarray) -> Line:
    """The line of action of wrenches (M, 3) + (M, 3), moments about the frame's origin.

    Wang et al. 2025, §1: ``e = F/|F|``, ``r0 = (F × M)/|F|²`` (the point of the line
    nearest the origin) and the pitch ``λ = F·M/|F|²``, zero for a pure force.
    """
    force = np.atleast_2d(np.asarray(force, dtype=float))
    moment = np.atleast_2d(np.asarray(moment, dtype=float))
    f2 = np.einsum("ij,ij->i", force, force)
    mag = np.sqrt(f2)
    safe = np.where(f2 > 0, f2, 1.0)
    e = force / np.where(mag > 0, mag, 1.0)[:, None]
    r0 = np.cross(force, moment) / safe[:, None]
    pitch = np.einsum("ij,ij->i", force, moment) / safe
    return Line(r0, e, mag, pitch)


@dataclass(frozen=True)
class Crossing:
    """Where M lines meet one solid primitive (NaN where a line misses)."""

    hit: np.ndarray  # (M,) bool
    h_in: np.ndarray  # (M,)
    h_out: np.ndarray  # (M,)
    normal_in: np.ndarray  # (M, 3) outward normal at the entry point
    normal_out: np.ndarray  # (M, 3) outward normal at the exit point
    case: np.ndarray  # (M,) str

    def point_in(self, p0: np.ndarray, e: np.ndarray) -> np.ndarray:
        return p0 + self.h_in[:, None] * e

    def point_out(self, p0: np.ndarray, e: np.ndarray) -> np.ndarray:
        return p0 + self.h_out[:, None] * e


def _nan3(M: int) -> np.ndarray:
    return np.full((M, 3), np.nan)


def _slab_z(p0, e, z_lo, z_hi):
    """Parameter interval where each line is between the planes z = z_lo and z = z_hi."""
    ez = e[:, 2]
    flat = np.abs(ez) < EPS
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        a = (z_lo - p0[:, 2]) / ez
        b = (z_hi - p0[:, 2]) / ez
    lo = np.where(flat, np.where((p0[:, 2] >= z_lo) & (p0[:, 2] <= z_hi), -np.inf, np.inf), np.minimum(a, b))
    hi = np.where(flat, np.where((p0[:, 2] >= z_lo) & (p0[:, 2] <= z_hi), np.inf, -np.inf), np.maximum(a, b))
    # which disc the line enters through: the bottom when it climbs (ez > 0)
    enters_bottom = ez > 0
    return lo, hi, enters_bottom


def intersect_cylinder(p0: np.ndarray, e: np.ndarray, radius: float, length: float) -> Crossing:
    """Solid cylinder of ``radius`` along z, from ``-length/2`` to ``+length/2`` (Wang et al. 2025, §4, eq. 39–50).

    Substituting the line into ``x² + y² = r²`` gives ``a h² + b h + c = 0``
    with ``a = e_x² + e_y²``, ``b = 2 (x0 e_x + y0 e_y)``, ``c = x0² + y0² − r²``
    and ``Δ = b² − 4ac``; the side crossings are then clipped to the end discs.
    """
    p0 = np.atleast_2d(p0)
    e = np.atleast_2d(e)
    M = p0.shape[0]
    half = 0.5 * length
    a = e[:, 0] ** 2 + e[:, 1] ** 2
    b = 2.0 * (p0[:, 0] * e[:, 0] + p0[:, 1] * e[:, 1])
    c = p0[:, 0] ** 2 + p0[:, 1] ** 2 - radius**2
    parallel = a < EPS
    delta = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(np.maximum(delta, 0.0))
        h1 = np.where(parallel, np.where(c <= 0, -np.inf, np.inf), (-b - root) / (2.0 * a))
        h2 = np.where(parallel, np.where(c <= 0, np.inf, -np.inf), (-b + root) / (2.0 * a))
    z_lo, z_hi, enters_bottom = _slab_z(p0, e, -half, half)
    h_in = np.maximum(h1, z_lo)
    h_out = np.minimum(h2, z_hi)
    tangent_tol = 1e-9 * max(radius, 1.0)
    side_in = h1 >= z_lo
    side_out = h2 <= z_hi
    hit = (~parallel & (delta >= 0) | parallel & (c <= 0)) & (h_out >= h_in - tangent_tol) & np.isfinite(h_in)
    tangent = hit & ~parallel & (np.abs(h2 - h1) <= tangent_tol)

    case = np.full(M, "miss", dtype=object)
    case[~parallel & (delta >= 0) & ~hit] = "miss-beyond-ends"
    case[parallel & (c > 0)] = "miss-parallel"
    case[parallel & (c <= 0) & hit] = "axial"
    body = hit & ~parallel & ~tangent
    case[body & side_in & side_out] = "side-side"
    # one crossing on the side, the other on a disc: which disc depends on the direction
    on_bottom_in = enters_bottom
    one_side = body & (side_in ^ side_out)
    disc_is_bottom = np.where(side_in, ~on_bottom_in, on_bottom_in)  # the disc crossing's disc
    case[one_side & disc_is_bottom] = "side-bottom"
    case[one_side & ~disc_is_bottom] = "side-top"
    case[body & ~side_in & ~side_out] = "bottom-top"
    case[tangent] = "tangent"

    def normals(h, on_side, entering):
        pts = p0 + np.where(np.isfinite(h), h, 0.0)[:, None] * e
        side_n = np.column_stack([pts[:, 0], pts[:, 1], np.zeros(M)]) / radius
        # entering through a disc: the bottom (−z) when climbing; leaving: the other one
        bottom = on_bottom_in if entering else ~on_bottom_in
        disc_n = np.column_stack([np.zeros(M), np.zeros(M), np.where(bottom, -1.0, 1.0)])
        return np.where(on_side[:, None], side_n, disc_n)

    n_in = normals(h_in, side_in & ~parallel, True)
    n_out = normals(h_out, side_out & ~parallel, False)
    return _finish(hit, h_in, h_out, n_in, n_out, case)


def _finish(hit, h_in, h_out, n_in, n_out, case) -> Crossing:
    M = hit.shape[0]
    h_in = np.where(hit, h_in, np.nan)
    h_out = np.where(hit, np.maximum(h_out, h_in), np.nan)
    n_in = np.where(hit[:, None], n_in, _nan3(M))
    n_out = np.where(hit[:, None], n_out, _nan3(M))
    return Crossing(hit, h_in, h_out, n_in, n_out, np.asarray(case, dtype=object))


def intersect_sphere(p0: np.ndarray, e: np.ndarray, radius: float, centre=(0.0, 0.0, 0.0)) -> Crossing:
    """Solid sphere: ``|p0 + h e − c|² = r²`` (e unit)."""
    p0 = np.atleast_2d(p0) - np.asarray(centre, dtype=float)
    e = np.atleast_2d(e)
    b = np.einsum("ij,ij->i", p0, e)
    c = np.einsum("ij,ij->i", p0, p0) - radius**2
    disc = b * b - c
    hit = disc >= 0
    root = np.sqrt(np.maximum(disc, 0.0))
    h_in, h_out = -b - root, -b + root
    n_in = (p0 + h_in[:, None] * e) / radius
    n_out = (p0 + h_out[:, None] * e) / radius
    case = np.where(hit, "sphere", "miss")
    return _finish(hit, h_in, h_out, n_in, n_out, case)


def intersect_capsule(p0: np.ndarray, e: np.ndarray, radius: float, length: float) -> Crossing:
    """Solid capsule: a cylinder of ``length`` along z with hemispherical caps (a convex union)."""
    p0 = np.atleast_2d(p0)
    e = np.atleast_2d(e)
    half = 0.5 * length
    parts = [intersect_cylinder(p0, e, radius, length),
             intersect_sphere(p0, e, radius, (0.0, 0.0, -half)),
             intersect_sphere(p0, e, radius, (0.0, 0.0, half))]
    hits = np.stack([p.hit for p in parts])
    h_in = np.stack([np.where(p.hit, p.h_in, np.inf) for p in parts])
    h_out = np.stack([np.where(p.hit, p.h_out, -np.inf) for p in parts])
    first = np.argmin(h_in, axis=0)
    last = np.argmax(h_out, axis=0)
    idx = np.arange(p0.shape[0])
    n_in = np.stack([p.normal_in for p in parts])[first, idx]
    n_out = np.stack([p.normal_out for p in parts])[last, idx]
    hit = hits.any(axis=0)
    labels = np.array(["capsule-side", "capsule-cap", "capsule-cap"], dtype=object)
    case = np.where(hit, labels[first], "miss")
    return _finish(hit, h_in[first, idx], h_out[last, idx], n_in, n_out, case)


def intersect_box(p0: np.ndarray, e: np.ndarray, size) -> Crossing:
    """Solid box of full extent ``size`` centred on the origin (slab method)."""
    p0 = np.atleast_2d(p0)
    e = np.atleast_2d(e)
    M = p0.shape[0]
    half = 0.5 * np.asarray(size, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t1 = (-half - p0) / e
        t2 = (half - p0) / e
    flat = np.abs(e) < EPS
    inside = np.abs(p0) <= half
    lo = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    hi = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    axis_in = np.argmax(lo, axis=1)
    axis_out = np.argmin(hi, axis=1)
    h_in = lo[np.arange(M), axis_in]
    h_out = hi[np.arange(M), axis_out]
    hit = (h_out >= h_in) & np.isfinite(h_in) & np.isfinite(h_out)
    n_in = np.zeros((M, 3))
    n_out = np.zeros((M, 3))
    n_in[np.arange(M), axis_in] = -np.sign(e[np.arange(M), axis_in])
    n_out[np.arange(M), axis_out] = np.sign(e[np.arange(M), axis_out])
    case = np.where(hit, "box", "miss")
    return _finish(hit, h_in, h_out, n_in, n_out, case)


def intersect(kind: str, p0, e, radius: float = 0.0, length: float = 0.0, size=(0, 0, 0)) -> Crossing:
    """Dispatch on the primitive's kind (see `ftcollide.robot.model.Surface`)."""
    if kind == "cylinder":
        return intersect_cylinder(p0, e, radius, length)
    if kind == "capsule":
        return intersect_capsule(p0, e, radius, length)
    if kind == "sphere":
        return intersect_sphere(p0, e, radius)
    if kind == "box":
        return intersect_box(p0, e, size)
    raise ValueError(f"unknown surface kind {kind!r}")


# ---------------------------------------------------------------------------
# distances, for lines that miss every surface
# ---------------------------------------------------------------------------
def line_distance(point: np.ndarray, force: np.ndarray, moment: np.ndarray) -> float:
    """How far ``point`` is from the line of action of the wrench ``(force, moment)`` (moment about the frame's
    origin; Wang et al. 2025, eq. 1): a contact's force passes through its point. Infinite for no force."""
    f = np.asarray(force, dtype=float)
    norm = float(np.linalg.norm(f))
    if norm < 1e-9:
        return float("inf")
    through = np.cross(f, np.asarray(moment, dtype=float)) / norm**2
    return float(np.linalg.norm(np.cross(np.asarray(point, dtype=float) - through, f / norm)))


def signed_distance(kind: str, points: np.ndarray, radius: float = 0.0, length: float = 0.0,
                    size=(0, 0, 0)) -> np.ndarray:
    """Signed distance (m, negative inside) from points (..., 3) to a primitive in its frame."""
    p = np.asarray(points, dtype=float)
    if kind == "sphere":
        return np.linalg.norm(p, axis=-1) - radius
    if kind == "capsule":
        z = np.clip(p[..., 2], -0.5 * length, 0.5 * length)
        q = p.copy()
        q[..., 2] -= z
        return np.linalg.norm(q, axis=-1) - radius
    if kind == "cylinder":
        d_r = np.hypot(p[..., 0], p[..., 1]) - radius
        d_z = np.abs(p[..., 2]) - 0.5 * length
        outside = np.hypot(np.maximum(d_r, 0.0), np.maximum(d_z, 0.0))
        return outside + np.minimum(np.maximum(d_r, d_z), 0.0)
    if kind == "box":
        d = np.abs(p) - 0.5 * np.asarray(size, dtype=float)
        outside = np.linalg.norm(np.maximum(d, 0.0), axis=-1)
        return outside + np.minimum(d.max(axis=-1), 0.0)
    raise ValueError(f"unknown surface kind {kind!r}")


def closest_surface_point(kind: str, points: np.ndarray, **params) -> tuple[np.ndarray, np.ndarray]:
    """The nearest surface point to each outside point (M, 3), and its outward normal."""
    p = np.atleast_2d(points).astype(float)
    if kind == "sphere":
        n = p / np.linalg.norm(p, axis=1, keepdims=True)
        return n * params["radius"], n
    if kind == "capsule":
        half = 0.5 * params["length"]
        axis_pt = np.zeros_like(p)
        axis_pt[:, 2] = np.clip(p[:, 2], -half, half)
        n = p - axis_pt
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        return axis_pt + params["radius"] * n, n
    if kind == "cylinder":
        r, half = params["radius"], 0.5 * params["length"]
        rho = np.hypot(p[:, 0], p[:, 1])
        safe = np.where(rho > 0, rho, 1.0)
        radial = np.column_stack([p[:, 0] / safe, p[:, 1] / safe, np.zeros(len(p))])
        q = np.column_stack([radial[:, 0] * np.minimum(rho, r), radial[:, 1] * np.minimum(rho, r),
                             np.clip(p[:, 2], -half, half)])
        beyond_side = rho > r
        beyond_end = np.abs(p[:, 2]) > half
        n = np.where(beyond_side[:, None], radial, 0.0)
        n[:, 2] = np.where(beyond_end, np.sign(p[:, 2]), 0.0)
        # outside both: the normal points from the rim to the point
        rim = beyond_side & beyond_end
        n[rim] = (p[rim] - q[rim]) / np.linalg.norm(p[rim] - q[rim], axis=1, keepdims=True)
        return q, n
    if kind == "box":
        half = 0.5 * np.asarray(params["size"], dtype=float)
        q = np.clip(p, -half, half)
        d = p - q
        n = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        return q, n
    raise ValueError(f"unknown surface kind {kind!r}")


def nearest_approach(kind: str, p0: np.ndarray, e: np.ndarray, reach: float, iterations: int = 80,
                     **params) -> tuple[np.ndarray, np.ndarray]:
    """Parameter ``h`` in [-reach, reach] where each line comes nearest a convex primitive, and the distance.

    The signed distance of a convex solid is convex, so along a line it has
    one minimum: golden-section search, batched over the lines.
    """
    p0 = np.atleast_2d(p0)
    e = np.atleast_2d(e)
    lo = np.full(p0.shape[0], -reach)
    hi = np.full(p0.shape[0], reach)
    g = (np.sqrt(5.0) - 1.0) / 2.0

    def f(h):
        return signed_distance(kind, p0 + h[:, None] * e, **params)

    x1 = hi - g * (hi - lo)
    x2 = lo + g * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(iterations):
        left = f1 < f2  # the minimum lies in [lo, x2]; otherwise in [x1, hi]
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x1_new = np.where(left, hi - g * (hi - lo), x2)
        x2_new = np.where(left, x1, lo + g * (hi - lo))
        f_new = f(np.where(left, x1_new, x2_new))  # (each line's one new point: a line's distance is its own)
        f1_new = np.where(left, f_new, f2)
        f2_new = np.where(left, f1, f_new)
        x1, x2, f1, f2 = x1_new, x2_new, f1_new, f2_new
    h = 0.5 * (lo + hi)
    return h, f(h)
