"""The robot description every stage shares: `RobotModel` and the parts it is made of.

A model is built once and never mutated (STYLE: model and data are separate).
Its moving bodies are numbered as the dynamics kernels use them: body 0 is the
base (fixed to frame B, it contributes its weight only), body ``k + 1`` is the
child of actuated joint ``k``; links joined by fixed joints are merged into
the body they hang from, their inertias combined and their surfaces moved
into that body's frame.

Loaders build it through `assemble` (a tree of links and joints, fixed
joints merged): `ftcollide.robot.urdf` (the format robot vendors ship),
`ftcollide.robot.modelfile` (the project's own TOML/JSON file) and
`ftcollide.robot.load` (either, by file extension, with the sensor options).
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..base.errors import ModelError, UnknownLinkError
from .mount import MountMode
from .spatial import transform_xyz_rpy

if TYPE_CHECKING:
    from .cell import CellTerm
    from .meshes import CollisionMesh

STANDARD_GRAVITY = 9.80665
DEFAULT_GRAVITY = (0.0, 0.0, -STANDARD_GRAVITY)
SURFACE_KINDS = ("cylinder", "capsule", "sphere", "box")
MOVABLE_JOINTS = ("revolute", "continuous", "prismatic")


def frozen(a: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    arr = np.array(a, dtype=float)
    if shape is not None:
        arr = arr.reshape(shape)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Surface:
    """An outer-surface primitive of a link, posed in the link's frame.

    Axial primitives (cylinder, capsule) run along the pose's local z and are
    centred on its origin, as URDF's ``<cylinder>``; ``length`` is the
    cylinder's length (for a capsule, that of its straight part). ``size`` is
    a box's full extent along its local x, y, z. ``note`` says where a
    primitive that the model did not state came from.
    """

    kind: str
    pose: np.ndarray
    radius: float = 0.0
    length: float = 0.0
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    note: str = ""

    def moved(self, T: np.ndarray) -> Surface:
        """The same primitive with its pose premultiplied by ``T``."""
        return dataclasses.replace(self, pose=frozen(T @ self.pose))


@dataclass(frozen=True, eq=False)
class MeshRef:
    """A ``<mesh>`` collision element: the file as the URDF names it, its pose in the link, and its triangles.

    ``mesh`` holds the triangles in the mesh's own frame (scale applied) with
    their box tree and bounding primitive (`ftcollide.robot.meshes`);
    localization meets lines with those triangles. ``problem`` says why a
    mesh could not be used (not found, unsupported format); ``mesh`` is then
    None.
    """

    filename: str
    pose: np.ndarray
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    problem: str = ""
    mesh: CollisionMesh | None = None
    path: str = ""  # the file it was read from

    def moved(self, T: np.ndarray) -> MeshRef:
        return dataclasses.replace(self, pose=frozen(T @ self.pose))

    @property
    def loaded(self) -> CollisionMesh:
        """The triangles, for a mesh that was read (one of `Link.collision_meshes`)."""
        if self.mesh is None:
            raise ValueError(f"mesh {self.filename} was not read: {self.problem}")
        return self.mesh


@dataclass(frozen=True, eq=False)
class Link:
    """A rigid body: mass (kg), centre of mass (m) and inertia about it (kg·m²), in its frame."""

    name: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    surfaces: tuple[Surface, ...] = ()
    meshes: tuple[MeshRef, ...] = ()

    @property
    def collision_meshes(self) -> tuple[MeshRef, ...]:
        """The meshes localization can use (read, with their triangles)."""
        return tuple(m for m in self.meshes if m.mesh is not None)

    @property
    def has_geometry(self) -> bool:
        return bool(self.surfaces or self.collision_meshes)


@dataclass(frozen=True, eq=False)
class Joint:
    """An actuated joint.

    ``origin`` is the pose of the child body's frame at zero joint position in
    the parent body's frame (fixed joints already folded in); the joint then
    rotates (or slides) the child about ``axis``, a unit vector in the child
    frame. A mimic joint (URDF ``<mimic>``) has no coordinate of its own: it
    moves as ``multiplier × q[leader] + offset``, ``mimic`` holding
    ``(leader joint index, multiplier, offset)``.
    """

    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float | None = None
    upper: float | None = None
    velocity: float | None = None
    effort: float | None = None
    mimic: tuple[int, float, float] | None = None

    @property
    def is_prismatic(self) -> bool:
        return self.kind == "prismatic"


@dataclass(frozen=True, eq=False)
class SensorMount:
    """Where the F/T sensor sits: ``T_B_S`` (pose of S in B) and the sign it reports with.

    ``stated`` says whether a model file or an option gave the pose; when
    not, S = B is assumed, and the commands say so.
    """

    T_B_S: np.ndarray = field(default_factory=lambda: frozen(np.eye(4)))
    sign: int = 1
    stated: bool = False
    range: tuple[float, ...] | None = None  # per axis fx..mz (N, N·m): the sensor reads no more; None: not known
    mode: MountMode | None = None  # the mount's dominant mode, the reading rings with (`ftcollide.robot.mount`)
    resolution: tuple[float, ...] | None = None  # per axis (N, N·m): the reading's step; None: not stated
    counts: tuple[float, float] | None = None  # its RDT counts per N and per N·m; None: from the sensor's page

    @classmethod
    def from_pose(cls, xyz: Sequence[float], rpy: Sequence[float], sign: int = 1,
                  range: Sequence[float] | None = None,  # noqa: A002 - the sensor's word
                  resolution: Sequence[float] | None = None) -> SensorMount:
        return cls(T_B_S=frozen(transform_xyz_rpy(xyz, rpy)), sign=sign, stated=True,
                   range=None if range is None else tuple(float(v) for v in range),
                   resolution=None if resolution is None else tuple(float(v) for v in resolution))


@dataclass(frozen=True, eq=False)
class RobotModel:
    """A fixed-base robot: base body, one body per actuated joint, sensor, gravity.

    ``links[k]`` is the body moved by ``joints[k]``; ``parents[k]`` is the
    body index (0 = base, ``j + 1`` = child of joint ``j``) that joint ``k``
    hangs from, always smaller than ``k + 1``. ``frames`` maps every link
    name of the source file, merged ones included, to ``(body index, pose of
    the link in that body's frame)``.
    """

    name: str
    base: Link
    links: tuple[Link, ...]
    joints: tuple[Joint, ...]
    parents: tuple[int, ...]
    gravity: np.ndarray
    sensor: SensorMount
    frames: Mapping[str, tuple[int, np.ndarray]]
    source: str = ""
    columns: tuple[tuple[str, str], ...] = ()  # (role, column): how the cell's logger names a log's columns
    cell: CellTerm | None = None  # what the cell's cables and hoses add, fitted by `collide calibrate`
    calibrated_on: str = ""  # the logs `collide calibrate` fitted it on (and what they say they recorded), or """

    # -- structure ---------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def bodies(self) -> tuple[Link, ...]:
        """Base first, then the moving bodies in joint order."""
        return (self.base, *self.links)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    # -- coordinates: the joints a log carries (mimic joints follow their leaders) --
    @property
    def coordinates(self) -> tuple[int, ...]:
        """Indices of the joints with a coordinate of their own (every joint but the mimic ones)."""
        return tuple(k for k, j in enumerate(self.joints) if j.mimic is None)

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return tuple(self.joints[k].name for k in self.coordinates)

    @property
    def n_coordinates(self) -> int:
        return len(self.coordinates)

    def expand(self, q: np.ndarray, rates: bool = False) -> np.ndarray:
        """Joint values (n_joints, N) from coordinate values (n_coordinates, N).

        A mimic joint gets ``multiplier × leader + offset`` (``rates``: no
        offset, for velocities and accelerations). Without mimic joints ``q``
        is returned as it is.
        """
        if self.n_coordinates == self.n_joints:
            return q
        q = np.asarray(q, dtype=float)
        out = np.empty((self.n_joints, *q.shape[1:]))
        out[list(self.coordinates)] = q
        for k, j in enumerate(self.joints):
            if j.mimic is not None:
                leader, multiplier, offset = j.mimic
                out[k] = multiplier * out[leader] + (0.0 if rates else offset)
        return out

    @property
    def link_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.bodies)

    @property
    def total_mass(self) -> float:
        return float(sum(b.mass for b in self.bodies))

    def body_index(self, link: str) -> int:
        """Index of the body a link belongs to (merged links map to their body)."""
        try:
            return self.frames[link][0]
        except KeyError:
            raise UnknownLinkError(link, sorted(self.frames)) from None

    def joint_index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise UnknownLinkError(name, list(self.joint_names), what="joint") from None

    def with_sensor(self, sensor: SensorMount) -> RobotModel:
        return dataclasses.replace(self, sensor=sensor)

    def with_gravity(self, gravity: Sequence[float]) -> RobotModel:
        return dataclasses.replace(self, gravity=frozen(gravity, (3,)))

    def mount_warning(self) -> str | None:
        """A line for the user when nothing stated where the sensor sits (S = B assumed), else None."""
        if self.sensor.stated:
            return None
        return (f"{self.source or self.name} states no sensor mount: S = B is assumed (the sensor's origin at the "
                f"base link's, axes aligned); if the sensor sits elsewhere (under the base flange, say), give "
                "`sensor_pose` (x, y, z, roll, pitch, yaw) or `sensor_mount` (a file), or a model file with a [sensor] "
                "table")

    def unusable_surfaces(self) -> list[str]:
        """Links whose only collision geometry is meshes that could not be used (see `MeshRef.problem`)."""
        return [b.name for b in self.bodies if b.meshes and not b.surfaces and not any(m.mesh for m in b.meshes)]

    def fingerprint(self) -> str:
        """A hash of everything the dynamics depend on (keys compiled-kernel caches); computed once per model."""
        known = self.__dict__.get("_fingerprint")
        if known is not None:
            return known
        h = hashlib.sha256()
        for b in self.bodies:
            h.update(np.array([b.mass, *b.com, *b.inertia.ravel()]).tobytes())
        for j, p in zip(self.joints, self.parents, strict=True):
            h.update(j.kind.encode())
            h.update(np.array([p, *j.origin.ravel(), *j.axis]).tobytes())
        h.update(np.asarray(self.gravity).tobytes())
        h.update(np.asarray(self.sensor.T_B_S).tobytes() + bytes([self.sensor.sign & 0xFF]))
        known = h.hexdigest()[:16]
        object.__setattr__(self, "_fingerprint", known)  # frozen: the model never changes
        return known


# ---------------------------------------------------------------------------
# building a model from a tree of links and joints (shared by the loaders)
# ---------------------------------------------------------------------------
@dataclass
class RawJoint:
    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    limits: Mapping[str, float | None]
    place: str
    mimic: tuple[str, float, float] | None = None  # leader joint name, multiplier, offset


def combine(name: str, parts: list[tuple[Link, np.ndarray]]) -> Link:
    """Merge links rigidly fixed to one body (pose of each in the body frame) into one Link."""
    mass = sum(link.mass for link, _ in parts)
    if mass > 0.0:
        com = sum(link.mass * (T[:3, :3] @ link.com + T[:3, 3]) for link, T in parts) / mass
    else:
        com = np.zeros(3)
    inertia = np.zeros((3, 3))
    for link, T in parts:
        R = T[:3, :3]
        d = R @ link.com + T[:3, 3] - com
        # rotate to the body axes, then the parallel-axis theorem
        inertia += R @ link.inertia @ R.T + link.mass * (d @ d * np.eye(3) - np.outer(d, d))
    surfaces = tuple(s.moved(T) for link, T in parts for s in link.surfaces)
    meshes = tuple(m.moved(T) for link, T in parts for m in link.meshes)
    return Link(name, float(mass), frozen(com), frozen(inertia), surfaces, meshes)


def assemble(
    name: str,
    links: dict[str, Link],
    joints: list[RawJoint],
    source: str,
    gravity: Sequence[float] = DEFAULT_GRAVITY,
    sensor: SensorMount | None = None,
) -> RobotModel:
    """Turn a tree of links and joints into a `RobotModel`, merging fixed joints."""
    children: dict[str, list[RawJoint]] = {}
    child_of: dict[str, RawJoint] = {}
    for raw in joints:
        for end in (raw.parent, raw.child):
            if end not in links:
                raise ModelError(source, raw.place, f"a link named '{end}' (the joint refers to it)")
        if raw.child in child_of:
            raise ModelError(source, raw.place, f"link '{raw.child}' to have one parent joint, not two")
        child_of[raw.child] = raw
        children.setdefault(raw.parent, []).append(raw)
    roots = [n for n in links if n not in child_of]
    if len(roots) != 1:
        what = "no root (the joints form a loop)" if not roots else f"roots {roots}"
        raise ModelError(source, "", f"one root link in the tree, found {what}")

    # Depth-first from the root, children in file order: bodies are numbered as
    # they are visited (the order Pinocchio uses), each collecting the links
    # rigidly attached to it.
    body_parts: list[list[tuple[Link, np.ndarray]]] = [[]]
    body_names: list[str] = [roots[0]]
    frames: dict[str, tuple[int, np.ndarray]] = {}
    out_joints: list[Joint] = []
    mimics: list[RawJoint] = []  # the raw joint of each actuated joint, in order
    parents: list[int] = []
    stack: list[tuple[str, int, np.ndarray, RawJoint | None]] = [(roots[0], 0, np.eye(4), None)]
    visited = 0
    while stack:
        link_name, body, T_body_parent, j = stack.pop()
        visited += 1
        if j is None:
            T_body_link = np.eye(4)
        elif j.kind == "fixed":
            T_body_link = T_body_parent @ j.origin
        else:
            lim = j.limits
            out_joints.append(
                Joint(
                    j.name, j.kind, body_names[body], j.child,
                    frozen(T_body_parent @ j.origin), frozen(j.axis),
                    lim.get("lower"), lim.get("upper"), lim.get("velocity"), lim.get("effort"),
                )
            )
            parents.append(body)
            mimics.append(j)
            body = len(body_names)
            body_names.append(link_name)
            body_parts.append([])
            T_body_link = np.eye(4)
        frames[link_name] = (body, frozen(T_body_link))
        body_parts[body].append((links[link_name], T_body_link))
        for child in reversed(children.get(link_name, [])):
            stack.append((child.child, body, T_body_link, child))
    if visited != len(links):
        raise ModelError(source, "", "every link connected to the root by joints")
    bodies = [combine(n, parts) for n, parts in zip(body_names, body_parts, strict=True)]
    out_joints = _resolve_mimics(out_joints, mimics, source)
    return RobotModel(
        name=name,
        base=bodies[0],
        links=tuple(bodies[1:]),
        joints=tuple(out_joints),
        parents=tuple(parents),
        gravity=frozen(gravity, (3,)),
        sensor=sensor or SensorMount(),
        frames=frames,
        source=source,
    )


def _resolve_mimics(joints: list[Joint], raw: list[RawJoint], source: str) -> list[Joint]:
    """Give each mimic joint its leader's index; a leader must be an actuated joint that is no mimic itself."""
    index = {j.name: k for k, j in enumerate(joints)}
    out = []
    for joint, r in zip(joints, raw, strict=True):
        if r.mimic is None:
            out.append(joint)
            continue
        leader, multiplier, offset = r.mimic
        k = index.get(leader)
        if k is None or raw[k].mimic is not None:
            raise ModelError(source, f"{r.place} <mimic joint='{leader}'>",
                             "the name of an actuated joint that is not a mimic joint itself")
        out.append(dataclasses.replace(joint, mimic=(k, float(multiplier), float(offset))))
    return out


def check_link(source: str, link: Link, place: str, physical: bool = True) -> None:
    values = np.r_[link.mass, link.com, link.inertia.ravel()]
    if not np.all(np.isfinite(values)):
        raise ModelError(source, place, "finite mass, centre of mass and inertia")
    if not physical:  # a fitted model that says so: linear in its parameters, fine for compensation
        return
    if link.mass < 0:
        raise ModelError(source, place, f"a mass >= 0 kg, got {link.mass}")
    if link.mass > 0:
        eig = np.linalg.eigvalsh(link.inertia)
        tol = 1e-12 * max(1.0, float(np.abs(eig).max()))
        if eig.min() < -tol:
            raise ModelError(source, place, "a positive semi-definite inertia matrix")


__all__ = ["DEFAULT_GRAVITY", "Joint", "Link", "MeshRef", "RobotModel", "SensorMount", "Surface"]
