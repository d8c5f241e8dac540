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
``log(triangles)`` box tests per line. The compiled loops are in
`ftcollide.robot.bvh_kernels`, imported at the first query: building or
loading a tree needs numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LEAF_TRIANGLES = 4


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
    lo: list[np.ndarray] = []
    hi: list[np.ndarray] = []
    left: list[int] = []
    right: list[int] = []
    start: list[int] = []
    count: list[int] = []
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
    from .bvh_kernels import crossings

    out = Crossings(np.empty(M), np.empty(M, np.int64), np.empty(M), np.empty(M, np.int64))
    crossings(bvh.triangles, bvh.lo, bvh.hi, bvh.left, bvh.right, bvh.start, bvh.count, p0, e,
               out.h_first, out.tri_first, out.h_last, out.tri_last)
    return out


def line_nearest(bvh: Bvh, p0: np.ndarray, e: np.ndarray, tolerance_m: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For M lines that cross nothing: distance to the mesh (inf beyond ``tolerance_m``), nearest point, triangle."""
    p0, e = _lines(p0, e)
    M = p0.shape[0]
    from .bvh_kernels import nearest

    dist, point, tri = np.empty(M), np.empty((M, 3)), np.empty(M, np.int64)
    nearest(bvh.triangles, bvh.lo, bvh.hi, bvh.left, bvh.right, bvh.start, bvh.count, p0, e,
             float(tolerance_m), dist, point, tri)
    return dist, point, tri


def triangle_normals(triangles: np.ndarray) -> np.ndarray:
    """Unit normals (T, 3) by the right-hand rule of each triangle's vertex order."""
    n = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
