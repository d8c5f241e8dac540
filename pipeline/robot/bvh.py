"""Lines against triangle meshes: a bounding-volume hierarchy and the two queries localization needs.

A line of action ``r(h) = p0 + h e`` (``e`` unit, ``h`` over the whole real
line) is met against a mesh's triangles through an axis-aligned bounding-box
tree (median split on the triangles' centroids along the box's longest
axis, a few triangles per leaf). Two queries, batched over M lines:

- `line_crossings`: the first and the last crossing of each line with the
  mesh (smallest and largest ``h``) and the triangles crossed there. Which of
  them is an entry is told by the order along the line, not by the winding
  of the triangles, so meshes with inconsistent normals give the same points.
- `line_nearest`: for lines that cross nothing, the mesh point nearest to the
  line, within a tolerance (a line that misses a triangle comes nearest to it
  on one of its edges).

Nodes whose box the line does not reach, or that cannot improve the first or
last crossing found so far, are skipped, so a query costs about
``log(triangles)`` box tests per line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

LEAF_TRIANGLES = 4
INSIDE_EPS = 1e-9  # barycentric slack, so that a line through a shared edge does not slip between two triangles


@dataclass(frozen=True, eq=False)
class Bvh:
    """A flattened box tree over ``triangles`` (T, 3, 3), stored in the tree's order.

    Node ``k`` has the box ``lo[k]``–``hi[k]``; an inner node's children are
    ``left[k]`` and ``right[k]``; a leaf (``left[k] == -1``) holds triangles
    ``start[k]`` … ``start[k] + count[k] - 1``.
    """

    triangles: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    left: np.ndarray
    right: np.ndarray
    start: np.ndarray
    count: np.ndarray

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in ("triangles", "lo", "hi", "left", "right", "start", "count")}


def build_bvh(triangles: np.ndarray, leaf: int = LEAF_TRIANGLES) -> Bvh:
    """The box tree of ``triangles`` (T, 3, 3)."""
    tris = np.ascontiguousarray(triangles, dtype=float).reshape(-1, 3, 3)
    centroid = tris.mean(axis=1)
    tmin, tmax = tris.min(axis=1), tris.max(axis=1)
    order = np.arange(len(tris))
    lo, hi, left, right, start, count = [], [], [], [], [], []
    stack = [(0, len(tris), -1, False)]  # range of `order`, parent node, is the right child
    while stack:
        a, b, parent, is_right = stack.pop()
        k = len(lo)
        idx = order[a:b]
        lo.append(tmin[idx].min(axis=0))
        hi.append(tmax[idx].max(axis=0))
        left.append(-1)
        right.append(-1)
        start.append(a)
        count.append(b - a)
        if parent >= 0:
            (right if is_right else left)[parent] = k
        if b - a <= leaf:
            continue
        c = centroid[idx]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        mid = (b - a) // 2
        part = np.argpartition(c[:, axis], mid)
        order[a:b] = idx[part]
        count[k] = 0
        stack.append((a + mid, b, k, True))
        stack.append((a, a + mid, k, False))
    return Bvh(np.ascontiguousarray(tris[order]), np.array(lo), np.array(hi), np.array(left, dtype=np.int64),
               np.array(right, dtype=np.int64), np.array(start, dtype=np.int64), np.array(count, dtype=np.int64))


@njit(cache=True, inline="always")
def _slab(lo, hi, k, px, py, pz, ex, ey, ez, grow):  # pragma: no cover - compiled
    """The interval of h where the line is inside box k grown by ``grow`` (empty: lo > hi)."""
    t0, t1 = -np.inf, np.inf
    for ax in range(3):
        p = px if ax == 0 else (py if ax == 1 else pz)
        e = ex if ax == 0 else (ey if ax == 1 else ez)
        a, b = lo[k, ax] - grow, hi[k, ax] + grow
        if abs(e) < 1e-300:
            if p < a or p > b:
                return 1.0, -1.0
        else:
            u, v = (a - p) / e, (b - p) / e
            if u > v:
                u, v = v, u
            t0 = max(t0, u)
            t1 = min(t1, v)
            if t0 > t1:
                return 1.0, -1.0
    return t0, t1


@njit(cache=True)
def _crossings(tris, lo, hi, left, right, start, count, p0, e, h_first, t_first, h_last, t_last):  # pragma: no cover
    stack = np.empty(128, np.int64)
    for m in range(p0.shape[0]):
        px, py, pz = p0[m, 0], p0[m, 1], p0[m, 2]
        ex, ey, ez = e[m, 0], e[m, 1], e[m, 2]
        best_lo, best_hi = np.inf, -np.inf
        i_lo, i_hi = -1, -1
        top = 0
        stack[top] = 0
        top += 1
        while top > 0:
            top -= 1
            k = stack[top]
            a, b = _slab(lo, hi, k, px, py, pz, ex, ey, ez, 0.0)
            if a > b or (a >= best_lo and b <= best_hi):
                continue
            if left[k] >= 0:
                stack[top] = left[k]
                stack[top + 1] = right[k]
                top += 2
                continue
            for j in range(start[k], start[k] + count[k]):
                # Möller–Trumbore, two-sided, for a line
                ax_, ay_, az_ = tris[j, 0, 0], tris[j, 0, 1], tris[j, 0, 2]
                e1x, e1y, e1z = tris[j, 1, 0] - ax_, tris[j, 1, 1] - ay_, tris[j, 1, 2] - az_
                e2x, e2y, e2z = tris[j, 2, 0] - ax_, tris[j, 2, 1] - ay_, tris[j, 2, 2] - az_
                qx, qy, qz = ey * e2z - ez * e2y, ez * e2x - ex * e2z, ex * e2y - ey * e2x
                det = e1x * qx + e1y * qy + e1z * qz
                scale = abs(e1x) + abs(e1y) + abs(e1z) + abs(e2x) + abs(e2y) + abs(e2z)
                if abs(det) <= 1e-14 * scale * scale:
                    continue
                inv = 1.0 / det
                sx, sy, sz = px - ax_, py - ay_, pz - az_
                u = (sx * qx + sy * qy + sz * qz) * inv
                if u < -INSIDE_EPS or u > 1.0 + INSIDE_EPS:
                    continue
                rx, ry, rz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
                v = (ex * rx + ey * ry + ez * rz) * inv
                if v < -INSIDE_EPS or u + v > 1.0 + INSIDE_EPS:
                    continue
                h = (e2x * rx + e2y * ry + e2z * rz) * inv
                if h < best_lo:
                    best_lo, i_lo = h, j
                if h > best_hi:
                    best_hi, i_hi = h, j
        h_first[m], t_first[m], h_last[m], t_last[m] = best_lo, i_lo, best_hi, i_hi


@njit(cache=True)
def _nearest(tris, lo, hi, left, right, start, count, p0, e, tol, dist, point, tri):  # pragma: no cover
    stack = np.empty(128, np.int64)
    for m in range(p0.shape[0]):
        px, py, pz = p0[m, 0], p0[m, 1], p0[m, 2]
        ex, ey, ez = e[m, 0], e[m, 1], e[m, 2]
        best = tol
        i_best = -1
        bx = by = bz = np.nan
        top = 0
        stack[top] = 0
        top += 1
        while top > 0:
            top -= 1
            k = stack[top]
            a, b = _slab(lo, hi, k, px, py, pz, ex, ey, ez, best)
            if a > b:
                continue
            if left[k] >= 0:
                stack[top] = left[k]
                stack[top + 1] = right[k]
                top += 2
                continue
            for j in range(start[k], start[k] + count[k]):
                for s in range(3):
                    # the triangle's edge A + s d, s in [0, 1], against the line P + t e (e unit)
                    Ax, Ay, Az = tris[j, s, 0], tris[j, s, 1], tris[j, s, 2]
                    n = (s + 1) % 3
                    dx, dy, dz = tris[j, n, 0] - Ax, tris[j, n, 1] - Ay, tris[j, n, 2] - Az
                    wx, wy, wz = Ax - px, Ay - py, Az - pz
                    aa = dx * dx + dy * dy + dz * dz
                    bb = dx * ex + dy * ey + dz * ez
                    dd = dx * wx + dy * wy + dz * wz
                    ee = ex * wx + ey * wy + ez * wz
                    denom = aa - bb * bb
                    sp = 0.0 if denom <= 1e-18 * max(aa, 1e-300) else (bb * ee - dd) / denom
                    sp = min(max(sp, 0.0), 1.0)
                    cx, cy, cz = Ax + sp * dx, Ay + sp * dy, Az + sp * dz
                    tp = (cx - px) * ex + (cy - py) * ey + (cz - pz) * ez
                    rx, ry, rz = cx - px - tp * ex, cy - py - tp * ey, cz - pz - tp * ez
                    d = np.sqrt(rx * rx + ry * ry + rz * rz)
                    if d < best:
                        best, i_best = d, j
                        bx, by, bz = cx, cy, cz
        dist[m] = best if i_best >= 0 else np.inf
        point[m, 0], point[m, 1], point[m, 2] = bx, by, bz
        tri[m] = i_best


def _lines(p0: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.ascontiguousarray(p0, dtype=float).reshape(-1, 3), np.ascontiguousarray(e, dtype=float).reshape(-1, 3)


@dataclass
class Crossings:
    """First and last crossing of M lines with a mesh: ``h`` (±inf where the line misses) and triangle (-1)."""

    h_first: np.ndarray
    tri_first: np.ndarray
    h_last: np.ndarray
    tri_last: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.tri_first >= 0


def line_crossings(bvh: Bvh, p0: np.ndarray, e: np.ndarray) -> Crossings:
    """Where M lines (points ``p0``, unit directions ``e``, in the mesh's frame) first and last cross the mesh."""
    p0, e = _lines(p0, e)
    M = p0.shape[0]
    out = Crossings(np.empty(M), np.empty(M, np.int64), np.empty(M), np.empty(M, np.int64))
    _crossings(bvh.triangles, bvh.lo, bvh.hi, bvh.left, bvh.right, bvh.start, bvh.count, p0, e,
               out.h_first, out.tri_first, out.h_last, out.tri_last)
    return out


def line_nearest(bvh: Bvh, p0: np.ndarray, e: np.ndarray, tolerance_m: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For M lines that cross nothing: distance to the mesh (inf beyond ``tolerance_m``), nearest point, triangle."""
    p0, e = _lines(p0, e)
    M = p0.shape[0]
    dist, point, tri = np.empty(M), np.empty((M, 3)), np.empty(M, np.int64)
    _nearest(bvh.triangles, bvh.lo, bvh.hi, bvh.left, bvh.right, bvh.start, bvh.count, p0, e,
             float(tolerance_m), dist, point, tri)
    return dist, point, tri


def triangle_normals(triangles: np.ndarray) -> np.ndarray:
    """Unit normals (T, 3) by the right-hand rule of each triangle's vertex order."""
    n = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
