"""An alarm's first point in microseconds: `first_crossing` for one sensor reading at one joint pose, the pose,
the move of the reading into B and the line's crossings in one compiled function.

A watch computes its first point while its alarm waits to go out; `first_crossing` takes 0.3-0.8 ms there
(the forward kinematics of one pose through batch arrays, a small matrix product per surface), this a few
microseconds. The model's primitives only: models with meshes take `choose_contact` (see the engine).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..robot.model import RobotModel

KINDS = {"sphere": 0, "box": 1, "cylinder": 2, "capsule": 3}
TINY = 1e-12  # a direction component below this is parallel (as `first_crossing`'s spans)


class AlarmPoint:
    """The model packed once; ``(q, reading)`` → ``(body index, point in B)`` or None (see `first_crossing`).

    Args:
        model: the robot (its primitives, its sensor mount); contact: "push" or "pull".
    """

    def __init__(self, model: RobotModel, contact: str = "push") -> None:
        joints = model.joints
        self.parent = np.array(model.parents, dtype=np.int64)
        self.R0 = np.array([j.origin[:3, :3] for j in joints], dtype=float).reshape(-1, 3, 3)
        self.p0 = np.array([j.origin[:3, 3] for j in joints], dtype=float).reshape(-1, 3)
        self.axis = np.array([j.axis for j in joints], dtype=float).reshape(-1, 3)
        self.prismatic = np.array([j.is_prismatic for j in joints], dtype=np.bool_)
        rows = [(b, s) for b, body in enumerate(model.bodies) for s in body.surfaces]
        self.body = np.array([b for b, _ in rows], dtype=np.int64)
        self.kind = np.array([KINDS[s.kind] for _, s in rows], dtype=np.int64)
        self.SR = np.array([s.pose[:3, :3] for _, s in rows], dtype=float).reshape(-1, 3, 3)
        self.St = np.array([s.pose[:3, 3] for _, s in rows], dtype=float).reshape(-1, 3)
        self.radius = np.array([s.radius for _, s in rows], dtype=float)
        self.half = np.array([0.5 * s.length for _, s in rows], dtype=float)
        self.hsize = np.array([[0.5 * x for x in s.size] for _, s in rows], dtype=float).reshape(-1, 3)
        T = np.asarray(model.sensor.T_B_S, dtype=float)
        self.R_BS, self.p_BS = np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3])
        self.push = contact == "push"
        self.n = len(joints)

    def __call__(self, q: np.ndarray, reading: np.ndarray) -> tuple[int, np.ndarray] | None:
        """Where the line of ``reading`` (6,) (in S, about S's origin) first enters (push) or last leaves
        (pull) a primitive at joints ``q`` (n,), or None when it crosses none."""
        out = np.empty(3)
        s = _crossing(np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(reading, dtype=float),
                      self.parent, self.R0, self.p0, self.axis, self.prismatic, self.body, self.kind, self.SR,
                      self.St, self.radius, self.half, self.hsize, self.R_BS, self.p_BS, self.push, out)
        return None if s < 0 else (int(self.body[s]), out)


@njit(cache=True, inline="always")
def _mat(A, B, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True, inline="always")
def _vec(A, v, out):
    for i in range(3):
        out[i] = A[i, 0] * v[0] + A[i, 1] * v[1] + A[i, 2] * v[2]


@njit(cache=True, inline="always")
def _sphere(p0, p1, p2, e, radius):
    b = p0 * e[0] + p1 * e[1] + p2 * e[2]
    disc = b * b - (p0 * p0 + p1 * p1 + p2 * p2 - radius * radius)
    if disc < 0:
        return False, 0.0, 0.0
    root = math.sqrt(disc)
    return True, -b - root, -b + root


@njit(cache=True, inline="always")
def _cylinder(p, e, radius, half):
    a = e[0] * e[0] + e[1] * e[1]
    c = p[0] * p[0] + p[1] * p[1] - radius * radius
    if a < TINY:
        if c > 0:
            return False, 0.0, 0.0
        h1, h2 = -math.inf, math.inf
    else:
        b = 2.0 * (p[0] * e[0] + p[1] * e[1])
        delta = b * b - 4.0 * a * c
        if delta < 0:
            return False, 0.0, 0.0
        root = math.sqrt(delta)
        h1, h2 = (-b - root) / (2.0 * a), (-b + root) / (2.0 * a)
    if abs(e[2]) < TINY:
        if abs(p[2]) > half:
            return False, 0.0, 0.0
        z_lo, z_hi = -math.inf, math.inf
    else:
        za, zb = (-half - p[2]) / e[2], (half - p[2]) / e[2]
        z_lo, z_hi = min(za, zb), max(za, zb)
    lo, hi = max(h1, z_lo), min(h2, z_hi)
    if hi >= lo and math.isfinite(lo):
        return True, lo, hi
    return False, 0.0, 0.0


@njit(cache=True)
def _span(kind, p, e, radius, half, hsize):
    if kind == 0:
        return _sphere(p[0], p[1], p[2], e, radius)
    if kind == 1:
        lo, hi = -math.inf, math.inf
        for k in range(3):
            h = hsize[k]
            if abs(e[k]) < TINY:
                if abs(p[k]) > h:
                    return False, 0.0, 0.0
                continue
            a, b = (-h - p[k]) / e[k], (h - p[k]) / e[k]
            lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
        return (True, lo, hi) if hi >= lo else (False, 0.0, 0.0)
    ok, lo, hi = _cylinder(p, e, radius, half)
    if kind == 2:
        return ok, lo, hi
    for z in (-half, half):  # a capsule: its side and its two caps, joined
        ok2, lo2, hi2 = _sphere(p[0], p[1], p[2] - z, e, radius)
        if ok2:
            if ok:
                lo, hi = min(lo, lo2), max(hi, hi2)
            else:
                ok, lo, hi = True, lo2, hi2
    return ok, lo, hi


@njit(cache=True, nogil=True)
def _crossing(q, w, parent, R0, p0, axis, prismatic, body, kind, SR, St, radius, half, hsize, R_BS, p_BS, push,
              out):
    n = parent.size
    R = np.empty((n + 1, 3, 3))
    o = np.zeros((n + 1, 3))
    R[0] = np.eye(3)
    Rk = np.empty((3, 3))
    Q = np.empty((3, 3))
    v = np.empty(3)
    for k in range(n):  # the bodies' poses: R = R_parent R0 rot(axis, q), o = o_parent + R_parent p
        P = parent[k]
        if prismatic[k]:
            Rk[:] = R0[k]
            _vec(R0[k], axis[k], v)
            pk0, pk1, pk2 = p0[k, 0] + q[k] * v[0], p0[k, 1] + q[k] * v[1], p0[k, 2] + q[k] * v[2]
        else:
            x, y, z = axis[k, 0], axis[k, 1], axis[k, 2]
            s, c = math.sin(q[k]), math.cos(q[k])
            t = 1.0 - c
            Q[0, 0], Q[0, 1], Q[0, 2] = c + t * x * x, t * x * y - s * z, t * x * z + s * y
            Q[1, 0], Q[1, 1], Q[1, 2] = t * x * y + s * z, c + t * y * y, t * y * z - s * x
            Q[2, 0], Q[2, 1], Q[2, 2] = t * x * z - s * y, t * y * z + s * x, c + t * z * z
            _mat(R0[k], Q, Rk)
            pk0, pk1, pk2 = p0[k, 0], p0[k, 1], p0[k, 2]
        _mat(R[P], Rk, R[k + 1])
        for i in range(3):
            o[k + 1, i] = o[P, i] + R[P, i, 0] * pk0 + R[P, i, 1] * pk1 + R[P, i, 2] * pk2
    f = np.empty(3)
    m = np.empty(3)
    _vec(R_BS, w[:3], f)
    _vec(R_BS, w[3:], m)
    m[0] += p_BS[1] * f[2] - p_BS[2] * f[1]
    m[1] += p_BS[2] * f[0] - p_BS[0] * f[2]
    m[2] += p_BS[0] * f[1] - p_BS[1] * f[0]
    f2 = f[0] * f[0] + f[1] * f[1] + f[2] * f[2]
    if not f2 > 0:
        return -1
    mag = math.sqrt(f2)
    e = f / mag
    r0 = np.empty(3)
    r0[0] = (f[1] * m[2] - f[2] * m[1]) / f2
    r0[1] = (f[2] * m[0] - f[0] * m[2]) / f2
    r0[2] = (f[0] * m[1] - f[1] * m[0]) / f2
    best, found, h_best = math.inf, -1, 0.0
    Rs = np.empty((3, 3))
    ts = np.empty(3)
    pl = np.empty(3)
    el = np.empty(3)
    for s in range(body.size):
        b = body[s]
        _mat(R[b], SR[s], Rs)
        _vec(R[b], St[s], ts)
        for i in range(3):
            d0, d1, d2 = r0[0] - ts[0] - o[b, 0], r0[1] - ts[1] - o[b, 1], r0[2] - ts[2] - o[b, 2]
            pl[i] = d0 * Rs[0, i] + d1 * Rs[1, i] + d2 * Rs[2, i]
            el[i] = e[0] * Rs[0, i] + e[1] * Rs[1, i] + e[2] * Rs[2, i]
        ok, lo, hi = _span(kind[s], pl, el, radius[s], half[s], hsize[s])
        if not ok:
            continue
        h = lo if push else hi
        ranked = h if push else -h
        if ranked < best:
            best, found, h_best = ranked, s, h
    if found >= 0:
        for i in range(3):
            out[i] = r0[i] + h_best * e[i]
    return found
