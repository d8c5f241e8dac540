"""The compiled loops behind `ftcollide.robot.bvh`: line–box slabs, Möller–Trumbore for lines, edge distances.

Batched over M lines, one tree walk per line with an explicit stack (the
tree's depth is about log2(triangles / 4), far below the stack's 128).
"""

from __future__ import annotations

import numpy as np
from numba import njit

INSIDE_EPS = 1e-9  # barycentric slack, so that a line through a shared edge does not slip between two triangles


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
def crossings(tris, lo, hi, left, right, start, count, p0, e, h_first, t_first, h_last, t_last):  # pragma: no cover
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
def nearest(tris, lo, hi, left, right, start, count, p0, e, tol, dist, point, tri):  # pragma: no cover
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
