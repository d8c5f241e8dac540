"""What a 3D viewer draws of a run, independent of the file format: the robot's links in their own frames,
their poses over the log, and each event's contact (point, line of action, force, 1σ region, label).

`ftcollide.report.events_mcap` writes it as Foxglove messages, `ftcollide.report.events_ros` as ROS 2 or
ROS 1 messages (for RViz); all take their shapes from here, so they show the same scene.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..robot.model import RobotModel

MESH_CELL_M = 0.004  # drawn meshes are clustered on this grid (the collision meshes stay whole for locating)
TF_RATE_HZ = 50.0  # link poses published at most this often: a 3D panel needs no more
ROBOT_PERIOD_S = 1.0  # the robot (and its description) written again this often (log time): a viewer that joins
LARGE_ROBOT_BYTES = 256 << 10  # late sees it within a second; a drawn robot larger than this (a mesh arm) is
LARGE_ROBOT_PERIOD_S = 10.0  # written this often instead, so its copies stay a small part of the file
MIN_STAMP_NS = 1  # the earliest stamp written: ROS 1 refuses time 0 (a log from t = 0 has its first sample at 1 ns)
SENSOR_FRAME = "ft_sensor"  # the residual's frame when the recording names none and the mount is stated

# one colour per event, cycled (Tableau 10): events that overlap in time stay apart
PALETTE = ((0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16), (0.58, 0.4, 0.74),
           (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5), (0.74, 0.74, 0.13), (0.09, 0.75, 0.81))
LINK_RGBA = (0.72, 0.74, 0.77, 1.0)
TRUE_RGBA = (0.1, 0.75, 0.2, 1.0)
POINT_M = 0.006  # the estimated point's drawn diameter: small, so the 1σ region around it shows
SIGMA_FLOOR_M = 0.008  # the 1σ region is drawn at least this radius (a σ of 1 mm would hide behind the point)
SIGMA_ALPHA = 0.3  # ... translucent, the point inside it


@dataclass
class Shape:
    """One drawn primitive in some frame: ``kind`` sphere, cylinder, cube, arrow, line, text or mesh.

    ``pose`` (4×4) places it (for an arrow: from its tail along +x; for a line or mesh the points are in the
    frame itself); ``size`` its full extents (x, y, z; a cylinder's x, y are its diameter, an arrow's x its
    length, y its shaft diameter); ``points`` a line's or a mesh's vertices (a mesh: three per triangle).
    """

    kind: str
    pose: np.ndarray
    rgba: tuple[float, float, float, float]
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    points: np.ndarray | None = None
    text: str = ""


@dataclass
class Entity:
    """Shapes drawn together in one frame: a link, or an event's contact."""

    id: str
    frame: str
    shapes: list[Shape] = field(default_factory=list)
    label: str = ""


def frame_of_residual(model: RobotModel | None, recorded: str | None) -> str:
    """The frame the residual is in: the one the recording named, else the base link when the sensor mount is
    not stated (S = B), else `SENSOR_FRAME` (placed by the link transforms)."""
    if recorded:
        return recorded
    if model is not None and not model.sensor.stated:
        return model.base.name
    return SENSOR_FRAME


def _posed(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _rotation_x_to(d: np.ndarray) -> np.ndarray:
    """A rotation taking +x onto the unit vector ``d``."""
    x = d / max(np.linalg.norm(d), 1e-300)
    helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(helper, x)
    y /= np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


def link_frames(model: RobotModel) -> list[tuple[str, int, np.ndarray]]:
    """``(name, body, pose in the body)`` of every link frame but the base's: what the transforms publish."""
    base = model.base.name
    return [(name, b, np.asarray(pose)) for name, (b, pose) in model.frames.items() if name != base]


def transforms(model: RobotModel, q: np.ndarray,
               sensor_frame: str | None) -> list[list[tuple[str, np.ndarray, np.ndarray]]]:
    """For each column of the joint positions ``q`` (n, N): ``(frame, translation, quaternion x y z w)`` in the
    base frame of every link frame, and of ``sensor_frame`` (when it is not the base); the rotations of all
    of them turned into quaternions at once."""
    from scipy.spatial.transform import Rotation

    from ..robot.kinematics import forward_kinematics

    R, o = forward_kinematics(model, q.T)
    links = link_frames(model)
    names = [name for name, _b, _pose in links]
    rot = [np.einsum("nij,jk->nik", R[:, b], pose[:3, :3]) for _name, b, pose in links]
    pos = [np.einsum("nij,j->ni", R[:, b], pose[:3, 3]) + o[:, b] for _name, b, pose in links]
    if sensor_frame and sensor_frame != model.base.name and sensor_frame not in model.frames:
        T_S = np.asarray(model.sensor.T_B_S)
        names.append(sensor_frame)
        rot.append(np.broadcast_to(T_S[:3, :3], (q.shape[1], 3, 3)))
        pos.append(np.broadcast_to(T_S[:3, 3], (q.shape[1], 3)))
    rotations = np.stack(rot, axis=1)  # (N, frames, 3, 3)
    quats = Rotation.from_matrix(rotations.reshape(-1, 3, 3)).as_quat().reshape(q.shape[1], len(names), 4)
    positions = np.stack(pos, axis=1)
    return [[(name, positions[i, f], quats[i, f]) for f, name in enumerate(names)] for i in range(q.shape[1])]


def _surface_shapes(surface, rgba) -> list[Shape]:
    T = np.asarray(surface.pose)
    if surface.kind == "sphere":
        d = 2 * surface.radius
        return [Shape("sphere", T, rgba, (d, d, d))]
    if surface.kind == "box":
        sx, sy, sz = (float(v) for v in surface.size)
        return [Shape("cube", T, rgba, (sx, sy, sz))]
    d = 2 * surface.radius
    shapes = [Shape("cylinder", T, rgba, (d, d, surface.length))]
    if surface.kind == "capsule":
        for z in (-0.5 * surface.length, 0.5 * surface.length):
            shapes.append(Shape("sphere", T @ _posed(np.eye(3), np.array([0.0, 0.0, z])), rgba, (d, d, d)))
    return shapes


def drawn_triangles(mesh) -> np.ndarray:
    """A collision mesh's triangles (in its own frame) as drawn: clustered on `MESH_CELL_M` when large."""
    from ..robot.meshes import decimate

    tris = mesh.triangles
    return tris if tris.shape[0] <= 2000 else decimate(tris, MESH_CELL_M)


def robot_entities(model: RobotModel, rgba=LINK_RGBA) -> list[Entity]:
    """Each body's geometry in its own frame: its primitives, and its collision meshes (decimated)."""
    entities = []
    for body in model.bodies:
        shapes = [s for surface in body.surfaces for s in _surface_shapes(surface, rgba)]
        for ref in body.collision_meshes:
            shapes.append(Shape("mesh", np.asarray(ref.pose), rgba, points=drawn_triangles(ref.loaded)))
        if shapes:
            entities.append(Entity(f"link/{body.name}", body.name, shapes))
    return entities


def colour(index: int, alpha: float = 1.0) -> tuple[float, float, float, float]:
    r, g, b = PALETTE[index % len(PALETTE)]
    return (r, g, b, alpha)


def event_summary(e: Mapping[str, Any]) -> str:
    """One line for a viewer's log list: id, link, force, point, error (when evaluated)."""
    parts = [f"{e['id']}", f"{e.get('link') or 'no link'}", f"{e['peak_force']:.1f} N"]
    if e.get("point") is not None:
        p = e["point"]
        parts.append(f"at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m")
    elif e.get("reason"):
        parts.append(f"not located: {e['reason']}")
    if isinstance(e.get("distance_error"), int | float):
        parts.append(f"error {1000 * e['distance_error']:.1f} mm")
    if e.get("saturated"):
        parts.append("saturated")
    return " · ".join(parts)


def drawn_sigma(sigma: object) -> float | None:
    """The radius (m) an event's 1σ region is drawn at: its σ, at least `SIGMA_FLOOR_M`; None without one."""
    if not isinstance(sigma, int | float) or not sigma > 0:
        return None
    return max(float(sigma), SIGMA_FLOOR_M)


def event_entity(model: RobotModel | None, e: Mapping[str, Any], index: int,
                 true_point: np.ndarray | None) -> Entity | None:
    """An event's contact in the base frame at its peak: the point (small), its 1σ region (translucent around
    it, drawn at least `SIGMA_FLOOR_M`), the line of action, the
    force arrow ending at the point, a label; the true point and the error segment when known; the located
    link's bounding shapes highlighted. None for an event without a point."""
    if e.get("point") is None:
        return None
    base = model.base.name if model is not None else "base_link"
    rgba = colour(index)
    p = np.asarray(e["point"], dtype=float)
    f = np.asarray(e["force"], dtype=float)
    norm = float(np.linalg.norm(f))
    d = f / max(norm, 1e-300)
    shapes = [Shape("sphere", _posed(np.eye(3), p), rgba, (POINT_M, POINT_M, POINT_M))]
    sigma = drawn_sigma(e.get("uncertainty_m"))
    if sigma is not None:
        s = 2 * sigma
        shapes.append(Shape("sphere", _posed(np.eye(3), p), (rgba[0], rgba[1], rgba[2], SIGMA_ALPHA), (s, s, s)))
    shapes.append(Shape("line", np.eye(4), (rgba[0], rgba[1], rgba[2], 0.8), (0.003, 0.0, 0.0),
                        points=np.stack([p - 0.4 * d, p + 0.15 * d])))
    length = float(np.clip(0.002 * norm, 0.08, 0.35))  # the force's arrow, ending at the point it pushes
    shapes.append(Shape("arrow", _posed(_rotation_x_to(d), p - length * d), rgba, (length, 0.008, 0.0)))
    label = event_summary(e)
    shapes.append(Shape("text", _posed(np.eye(3), p + np.array([0.0, 0.0, 0.05])), (1.0, 1.0, 1.0, 1.0),
                        (0.03, 0.0, 0.0), text=f"{e['id']} {e.get('link') or ''} {norm:.0f} N"))
    if true_point is not None:
        tp = np.asarray(true_point, dtype=float)
        shapes.append(Shape("sphere", _posed(np.eye(3), tp), TRUE_RGBA, (0.012, 0.012, 0.012)))
        shapes.append(Shape("line", np.eye(4), TRUE_RGBA, (0.002, 0.0, 0.0), points=np.stack([p, tp])))
    if model is not None and e.get("link") and e.get("q_peak") is not None and e["link"] in model.frames:
        shapes += _highlight(model, e, (rgba[0], rgba[1], rgba[2], 0.35))
    return Entity(f"event/{e['id']}", base, shapes, label)


def _highlight(model: RobotModel, e: Mapping[str, Any], rgba) -> list[Shape]:
    """The located link's primitives, or its meshes' bounding shapes, posed in the base frame at the peak."""
    from ..robot.kinematics import forward_kinematics

    b, _pose = model.frames[e["link"]]
    R, o = forward_kinematics(model, np.asarray(e["q_peak"], dtype=float)[None])
    T = _posed(R[0, b], o[0, b])
    body = model.bodies[b]
    shapes = [s for surface in body.surfaces for s in _surface_shapes(surface, rgba)]
    for ref in body.collision_meshes:
        bound = ref.loaded.bound
        shapes += _surface_shapes(_Bound(bound.kind, np.asarray(ref.pose) @ np.asarray(bound.pose),
                                         bound.radius, bound.length), rgba)
    for s in shapes:
        s.pose = T @ s.pose
    return shapes


@dataclass
class _Bound:
    kind: str
    pose: np.ndarray
    radius: float
    length: float
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)
