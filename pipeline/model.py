"""The robot description every stage shares: `RobotModel` and its loaders.

A model is built once and never mutated (STYLE: model and data are separate).
Its moving bodies are numbered as the dynamics kernels use them: body 0 is the
base (fixed to frame B, it contributes its weight only), body ``k + 1`` is the
child of actuated joint ``k``; links joined by fixed joints are merged into
the body they hang from, their inertias combined and their surfaces moved
into that body's frame.

Loaders:
- `load_urdf`: the format robot vendors ship (inertials, ``<collision>``
  primitives; a link with only ``<mesh>`` collisions gets their bounding
  primitives, `pipeline.meshes`).
- `load_model_file`: the project's own TOML/JSON file (``schemas/model.schema.json``),
  kinematics as URDF-style origins, or standard / modified D-H parameters,
  and the sensor mount.
- `load_model`: either of the above by file extension, with the sensor mount
  given separately for a URDF (`SensorMount.from_pose`, `load_sensor_mount`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ModelError, UnknownLinkError, finite_vector
from .spatial import inertia_matrix, rot_x, rot_z, transform, transform_xyz_rpy

STANDARD_GRAVITY = 9.80665
DEFAULT_GRAVITY = (0.0, 0.0, -STANDARD_GRAVITY)
SURFACE_KINDS = ("cylinder", "capsule", "sphere", "box")
MOVABLE_JOINTS = ("revolute", "continuous", "prismatic")


def _frozen(a: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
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
    primitive that the model did not state came from (a mesh's bounding one).
    """

    kind: str
    pose: np.ndarray
    radius: float = 0.0
    length: float = 0.0
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    note: str = ""

    def moved(self, T: np.ndarray) -> Surface:
        """The same primitive with its pose premultiplied by ``T``."""
        return dataclasses.replace(self, pose=_frozen(T @ self.pose))


@dataclass(frozen=True, eq=False)
class MeshRef:
    """A ``<mesh>`` collision element, kept as the URDF names it.

    Localization uses a mesh through its bounding primitive (`pipeline.meshes`)
    when the link states no primitives; ``problem`` says why a mesh could not
    be used (not found, unsupported format).
    """

    filename: str
    pose: np.ndarray
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    problem: str = ""

    def moved(self, T: np.ndarray) -> MeshRef:
        return dataclasses.replace(self, pose=_frozen(T @ self.pose))


@dataclass(frozen=True, eq=False)
class Link:
    """A rigid body: mass (kg), centre of mass (m) and inertia about it (kg·m²), in its frame."""

    name: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    surfaces: tuple[Surface, ...] = ()
    meshes: tuple[MeshRef, ...] = ()


@dataclass(frozen=True, eq=False)
class Joint:
    """An actuated joint.

    ``origin`` is the pose of the child body's frame at zero joint position in
    the parent body's frame (fixed joints already folded in); the joint then
    rotates (or slides) the child about ``axis``, a unit vector in the child
    frame.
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

    @property
    def is_prismatic(self) -> bool:
        return self.kind == "prismatic"


@dataclass(frozen=True, eq=False)
class SensorMount:
    """Where the F/T sensor sits: ``T_B_S`` (pose of S in B) and the sign it reports with."""

    T_B_S: np.ndarray = field(default_factory=lambda: _frozen(np.eye(4)))
    sign: int = 1

    @classmethod
    def from_pose(cls, xyz: Sequence[float], rpy: Sequence[float], sign: int = 1) -> SensorMount:
        return cls(T_B_S=_frozen(transform_xyz_rpy(xyz, rpy)), sign=sign)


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
        return dataclasses.replace(self, gravity=_frozen(gravity, (3,)))

    def unusable_surfaces(self) -> list[str]:
        """Links whose only collision geometry is meshes that could not be used (see `MeshRef.problem`)."""
        return [b.name for b in self.bodies if b.meshes and not b.surfaces]

    def fingerprint(self) -> str:
        """A hash of everything the dynamics depend on (keys compiled-kernel caches)."""
        h = hashlib.sha256()
        for b in self.bodies:
            h.update(np.array([b.mass, *b.com, *b.inertia.ravel()]).tobytes())
        for j, p in zip(self.joints, self.parents, strict=True):
            h.update(j.kind.encode())
            h.update(np.array([p, *j.origin.ravel(), *j.axis]).tobytes())
        h.update(np.asarray(self.gravity).tobytes())
        h.update(np.asarray(self.sensor.T_B_S).tobytes() + bytes([self.sensor.sign & 0xFF]))
        return h.hexdigest()[:16]


# ---------------------------------------------------------------------------
# building a model from a tree of links and joints (shared by both loaders)
# ---------------------------------------------------------------------------
@dataclass
class _RawJoint:
    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    limits: dict[str, float | None]
    place: str


def _combine(name: str, parts: list[tuple[Link, np.ndarray]]) -> Link:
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
    return Link(name, float(mass), _frozen(com), _frozen(inertia), surfaces, meshes)


def _assemble(
    name: str,
    links: dict[str, Link],
    joints: list[_RawJoint],
    source: str,
    gravity: Sequence[float] = DEFAULT_GRAVITY,
    sensor: SensorMount | None = None,
) -> RobotModel:
    """Turn a tree of links and joints into a `RobotModel`, merging fixed joints."""
    children: dict[str, list[_RawJoint]] = {}
    child_of: dict[str, _RawJoint] = {}
    for j in joints:
        for end in (j.parent, j.child):
            if end not in links:
                raise ModelError(source, j.place, f"a link named '{end}' (the joint refers to it)")
        if j.child in child_of:
            raise ModelError(source, j.place, f"link '{j.child}' to have one parent joint, not two")
        child_of[j.child] = j
        children.setdefault(j.parent, []).append(j)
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
    parents: list[int] = []
    stack: list[tuple[str, int, np.ndarray, _RawJoint | None]] = [(roots[0], 0, np.eye(4), None)]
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
                    _frozen(T_body_parent @ j.origin), _frozen(j.axis),
                    lim.get("lower"), lim.get("upper"), lim.get("velocity"), lim.get("effort"),
                )
            )
            parents.append(body)
            body = len(body_names)
            body_names.append(link_name)
            body_parts.append([])
            T_body_link = np.eye(4)
        frames[link_name] = (body, _frozen(T_body_link))
        body_parts[body].append((links[link_name], T_body_link))
        for child in reversed(children.get(link_name, [])):
            stack.append((child.child, body, T_body_link, child))
    if visited != len(links):
        raise ModelError(source, "", "every link connected to the root by joints")
    bodies = [_combine(n, parts) for n, parts in zip(body_names, body_parts, strict=True)]
    return RobotModel(
        name=name,
        base=bodies[0],
        links=tuple(bodies[1:]),
        joints=tuple(out_joints),
        parents=tuple(parents),
        gravity=_frozen(gravity, (3,)),
        sensor=sensor or SensorMount(),
        frames=frames,
        source=source,
    )


def _check_link(source: str, link: Link, place: str, physical: bool = True) -> None:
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


# ---------------------------------------------------------------------------
# URDF
# ---------------------------------------------------------------------------
XACRO_NS = "http://www.ros.org/wiki/xacro"


def _floats(text: str | None, n: int, source: str, place: str, default=None) -> np.ndarray:
    if text is None:
        if default is None:
            raise ModelError(source, place, f"{n} numbers")
        return np.array(default, dtype=float)
    if "${" in text or "$(" in text:
        raise ModelError(source, place, "numbers, found a xacro expression: expand the file "
                         "first (xacro robot.urdf.xacro > robot.urdf)")
    try:
        vals = np.array([float(v) for v in text.split()], dtype=float)
    except ValueError:
        raise ModelError(source, place, f"{n} numbers, got '{text}'") from None
    if vals.size != n or not np.all(np.isfinite(vals)):
        raise ModelError(source, place, f"{n} finite numbers, got '{text}'")
    return vals


def _float_attr(el: ET.Element, key: str, source: str, place: str, default=None) -> float | None:
    text = el.get(key)
    if text is None:
        if default is None:
            raise ModelError(source, place, f"attribute {key}")
        return default
    return float(_floats(text, 1, source, f"{place} {key}")[0])


def _origin(el: ET.Element | None, source: str, place: str) -> np.ndarray:
    if el is None:
        return np.eye(4)
    xyz = _floats(el.get("xyz"), 3, source, f"{place} origin xyz", default=(0, 0, 0))
    rpy = _floats(el.get("rpy"), 3, source, f"{place} origin rpy", default=(0, 0, 0))
    return transform_xyz_rpy(xyz, rpy)


def _urdf_geometry(
    geom: ET.Element, pose: np.ndarray, source: str, place: str
) -> Surface | MeshRef | None:
    for shape in geom:
        tag = shape.tag
        at = f"{place} <{tag}>"
        if tag == "cylinder" or tag == "capsule":
            r = _float_attr(shape, "radius", source, at)
            length = _float_attr(shape, "length", source, at)
            if r <= 0 or length < 0:
                raise ModelError(source, at, "radius > 0 and length >= 0")
            return Surface(tag, _frozen(pose), radius=r, length=length)
        if tag == "sphere":
            r = _float_attr(shape, "radius", source, at)
            if r <= 0:
                raise ModelError(source, at, "radius > 0")
            return Surface("sphere", _frozen(pose), radius=r)
        if tag == "box":
            size = _floats(shape.get("size"), 3, source, f"{at} size")
            if np.any(size <= 0):
                raise ModelError(source, at, "three positive box sizes")
            return Surface("box", _frozen(pose), size=tuple(float(v) for v in size))
        if tag == "mesh":
            scale = _floats(shape.get("scale"), 3, source, f"{at} scale", default=(1, 1, 1))
            return MeshRef(shape.get("filename", ""), _frozen(pose), tuple(float(v) for v in scale))
    return None


def _urdf_link(el: ET.Element, source: str) -> Link:
    name = el.get("name")
    place = f"<link name='{name}'>"
    mass, com, inertia = 0.0, np.zeros(3), np.zeros((3, 3))
    inertial = el.find("inertial")
    if inertial is not None:
        T = _origin(inertial.find("origin"), source, place + " inertial")
        m_el = inertial.find("mass")
        mass = _float_attr(m_el, "value", source, place + " mass", default=0.0) if m_el is not None else 0.0
        i_el = inertial.find("inertia")
        if i_el is not None:
            keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
            vals = [_float_attr(i_el, k, source, f"{place} inertia", default=0.0) for k in keys]
            inertia = T[:3, :3] @ inertia_matrix(*vals) @ T[:3, :3].T
        com = T[:3, 3]
    surfaces, meshes = [], []
    for i, col in enumerate(el.findall("collision")):
        geom = col.find("geometry")
        if geom is None:
            continue
        item = _urdf_geometry(geom, _origin(col.find("origin"), source, place), source,
                              f"{place} collision {i + 1}")
        if isinstance(item, Surface):
            surfaces.append(item)
        elif isinstance(item, MeshRef):
            meshes.append(item)
    if meshes and not surfaces:
        surfaces, meshes = _mesh_primitives(meshes, source)
    link = Link(name, float(mass), _frozen(com), _frozen(inertia), tuple(surfaces), tuple(meshes))
    _check_link(source, link, place)
    return link


def _mesh_primitives(meshes: list[MeshRef], source: str) -> tuple[list[Surface], list[MeshRef]]:
    """The bounding primitive of each usable mesh, and the meshes with what kept the others out."""
    from .meshes import MeshError, fit_mesh, resolve_mesh

    surfaces, kept = [], []
    for mesh in meshes:
        path = resolve_mesh(mesh.filename, Path(source))
        if path is None:
            kept.append(dataclasses.replace(mesh, problem="file not found"))
            continue
        try:
            fit = fit_mesh(path, mesh.scale, mesh.pose)
        except (MeshError, OSError) as exc:
            kept.append(dataclasses.replace(mesh, problem=f"expected {exc}" if isinstance(exc, MeshError)
                                            else f"unreadable ({exc.__class__.__name__})"))
            continue
        note = (f"bounding {fit.kind} of {mesh.filename}: its surface is within {1000 * fit.gap_median:.2f} mm "
                f"of the mesh's (median; 95 %: {1000 * fit.gap_p95:.2f} mm)")
        surfaces.append(Surface(fit.kind, _frozen(fit.pose), radius=fit.radius, length=fit.length, note=note))
        kept.append(mesh)
    return surfaces, kept


def _urdf_joint(el: ET.Element, source: str) -> _RawJoint:
    name = el.get("name")
    kind = el.get("type")
    place = f"<joint name='{name}'>"
    if kind not in (*MOVABLE_JOINTS, "fixed"):
        raise ModelError(source, place, f"type revolute, continuous, prismatic or fixed, got '{kind}'")
    if el.find("mimic") is not None:
        raise ModelError(source, place, "independent joints (mimic joints are not supported)")
    parent, child = el.find("parent"), el.find("child")
    if parent is None or child is None or not parent.get("link") or not child.get("link"):
        raise ModelError(source, place, "<parent link=...> and <child link=...>")
    axis_el = el.find("axis")
    axis = _floats(axis_el.get("xyz") if axis_el is not None else None, 3, source,
                   f"{place} axis", default=(1, 0, 0))
    norm = np.linalg.norm(axis)
    if kind != "fixed" and norm < 1e-9:
        raise ModelError(source, f"{place} axis", "a non-zero axis")
    limits: dict[str, float | None] = {}
    lim = el.find("limit")
    if lim is not None:
        for key in ("lower", "upper", "velocity", "effort"):
            if lim.get(key) is not None:
                limits[key] = _float_attr(lim, key, source, f"{place} limit")
    if kind == "continuous":
        limits.pop("lower", None)
        limits.pop("upper", None)
    return _RawJoint(name, kind, parent.get("link"), child.get("link"),
                     _origin(el.find("origin"), source, place),
                     axis / norm if norm > 0 else axis, limits, place)


def load_urdf(path: str | Path, sensor: SensorMount | None = None) -> RobotModel:
    """Load a URDF file.

    Args:
        path: the ``.urdf`` file (xacro must be expanded first).
        sensor: the sensor mount; identity with sign +1 when omitted.

    Raises:
        ModelError: unreadable, malformed or unsupported file, naming the element.
    """
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelError(source, "", f"a readable UTF-8 URDF file ({exc.__class__.__name__})") from None
    if XACRO_NS in text or "<xacro:" in text:
        raise ModelError(source, "", "plain URDF, found xacro macros: expand the file first "
                         "(xacro robot.urdf.xacro > robot.urdf)")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        line, col = exc.position
        raise ModelError(source, f"line {line} column {col}", "well-formed XML") from None
    if root.tag != "robot":
        raise ModelError(source, f"<{root.tag}>", "a <robot> root element")
    links: dict[str, Link] = {}
    for el in root.findall("link"):
        if not el.get("name"):
            raise ModelError(source, "<link>", "a name attribute")
        if el.get("name") in links:
            raise ModelError(source, f"<link name='{el.get('name')}'>", "unique link names")
        links[el.get("name")] = _urdf_link(el, source)
    if not links:
        raise ModelError(source, "<robot>", "at least one <link>")
    joints = [_urdf_joint(el, source) for el in root.findall("joint")]
    model = _assemble(root.get("name", path.stem), links, joints, source, sensor=sensor)
    if model.n_joints == 0:
        raise ModelError(source, "<robot>", "at least one revolute, continuous or prismatic joint")
    return model


# ---------------------------------------------------------------------------
# The project's own model file (TOML or JSON)
# ---------------------------------------------------------------------------
def _get(d: Mapping, key: str, source: str, place: str, n: int | None = None, default=None):
    if key not in d:
        if default is not None:
            return default
        raise ModelError(source, place, f"field '{key}'")
    v = d[key]
    if n is None:
        return v
    return finite_vector(v, n, source, f"{place} {key}", ModelError)


def _file_surface(d: Mapping, source: str, place: str) -> Surface:
    kind = d.get("type")
    if kind not in SURFACE_KINDS:
        raise ModelError(source, place, f"type one of {', '.join(SURFACE_KINDS)}, got {kind!r}")
    pose = transform_xyz_rpy(_get(d, "xyz", source, place, 3, (0, 0, 0)),
                             _get(d, "rpy", source, place, 3, (0, 0, 0)))
    if kind == "box":
        size = _get(d, "size", source, place, 3)
        if np.any(size <= 0):
            raise ModelError(source, place, "three positive box sizes")
        return Surface("box", _frozen(pose), size=tuple(float(v) for v in size))
    radius = float(_get(d, "radius", source, place, 1)[0])
    length = float(_get(d, "length", source, place, 1, (0.0,))[0]) if kind != "sphere" else 0.0
    if radius <= 0 or length < 0 or (kind == "cylinder" and length <= 0):
        raise ModelError(source, place, "radius > 0 and length > 0")
    return Surface(kind, _frozen(pose), radius=radius, length=length)


def _file_link(d: Mapping, source: str, index: int, physical: bool = True) -> Link:
    place = f"links[{index}]"
    name = d.get("name")
    if not isinstance(name, str) or not name:
        raise ModelError(source, place, "a name")
    place = f"link '{name}'"
    mass = float(_get(d, "mass", source, place, 1, (0.0,))[0])
    com = _get(d, "com", source, place, 3, (0, 0, 0))
    ii = _get(d, "inertia", source, place, 6, (0, 0, 0, 0, 0, 0))
    surfaces = tuple(_file_surface(s, source, f"{place} surfaces[{i}]")
                     for i, s in enumerate(d.get("surfaces", [])))
    link = Link(name, mass, _frozen(com), _frozen(inertia_matrix(*ii)), surfaces)
    _check_link(source, link, place, physical)
    return link


def _dh_joints(spec: list[Mapping], links: list[Link], modified: bool, source: str):
    """Standard (Rz θ · Tz d · Tx a · Rx α) or modified (Craig) D-H rows → joints and links.

    Body frames are those the joint rotates about z of: for modified D-H they
    are the D-H frames themselves; for standard D-H, joint i turns about z of
    frame i-1, so body i's frame is frame i-1 turned by θ_i, and link i's
    parameters, given in D-H frame i, are moved by ``Tz(d_i) Tx(a_i) Rx(α_i)``.
    """
    if len(links) != len(spec) + 1:
        raise ModelError(source, "links", f"{len(spec) + 1} links for {len(spec)} D-H joints "
                         "(the base first, then one per joint)")
    raw: list[_RawJoint] = []
    moved_links = [links[0]]
    previous_tail = np.eye(4)  # standard D-H: pose of D-H frame i-1 in body frame i-1
    for i, row in enumerate(spec):
        place = f"joints[{i}]"
        name = row.get("name", f"joint{i + 1}")
        if row.get("type", "revolute") not in ("revolute", "continuous"):
            raise ModelError(source, place, "revolute D-H joints (prismatic D-H is not supported)")
        a, alpha, d, theta = (float(_get(row, k, source, place, 1, (0.0,))[0])
                              for k in ("a", "alpha", "d", "theta"))
        if modified:  # Rx(α_{i-1}) Tx(a_{i-1}) Rz(θ_i) Tz(d_i); Tz and Rz commute, so the joint turns last
            T = transform(rot_x(alpha)) @ transform(p=[a, 0, 0]) @ transform(p=[0, 0, d]) @ transform(rot_z(theta))
            moved_links.append(links[i + 1])
        else:
            T = previous_tail @ transform(rot_z(theta))
            tail = transform(p=[0, 0, d]) @ transform(p=[a, 0, 0]) @ transform(rot_x(alpha))
            link = links[i + 1]
            moved_links.append(_combine(link.name, [(link, tail)]))
            previous_tail = tail
        limits = {k: float(row[k]) for k in ("lower", "upper", "velocity", "effort") if k in row}
        raw.append(_RawJoint(name, row.get("type", "revolute"), links[i].name, links[i + 1].name,
                             T, np.array([0.0, 0.0, 1.0]), limits, place))
    return raw, moved_links


def _read_structured(path: Path) -> dict:
    source = str(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ModelError(source, "", f"a readable model file ({exc.strerror})") from None
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(raw.decode("utf-8"))
        else:
            data = tomllib.loads(raw.decode("utf-8"))
    except json.JSONDecodeError as exc:
        raise ModelError(source, f"line {exc.lineno} column {exc.colno}", "valid JSON") from None
    except tomllib.TOMLDecodeError as exc:
        raise ModelError(source, str(exc).split("(")[-1].rstrip(")"), "valid TOML") from None
    except UnicodeDecodeError:
        raise ModelError(source, "", "a UTF-8 text file") from None
    if not isinstance(data, dict):
        raise ModelError(source, "", "an object at the top level")
    return data


def _sensor_from_dict(d: Mapping, source: str, place: str) -> SensorMount:
    sign = d.get("sign", 1)
    if sign not in (1, -1):
        raise ModelError(source, f"{place} sign", f"+1 or -1, got {sign!r}")
    return SensorMount.from_pose(_get(d, "xyz", source, place, 3, (0, 0, 0)),
                                 _get(d, "rpy", source, place, 3, (0, 0, 0)), int(sign))


def load_model_file(path: str | Path) -> RobotModel:
    """Load the project's own model file (TOML or JSON, ``schemas/model.schema.json``).

    Raises:
        ModelError: naming the field at fault.
    """
    path = Path(path)
    source = str(path)
    data = _read_structured(path)
    gravity = _get(data, "gravity", source, "", 3, DEFAULT_GRAVITY)
    sensor = _sensor_from_dict(data.get("sensor", {}), source, "sensor")
    kinematics = data.get("kinematics", "urdf")
    if "urdf" in data and kinematics == "urdf":
        urdf_path = (path.parent / str(data["urdf"])).resolve()
        base = load_urdf(urdf_path, sensor)
        return dataclasses.replace(base, gravity=_frozen(gravity), source=source,
                                   name=data.get("name", base.name))
    if kinematics not in ("urdf", "dh", "mdh"):
        raise ModelError(source, "kinematics", f"'urdf', 'dh' or 'mdh', got {kinematics!r}")
    link_specs = data.get("links")
    joint_specs = data.get("joints")
    if not isinstance(link_specs, list) or not link_specs:
        raise ModelError(source, "links", "a list of links (or a 'urdf' file to take them from)")
    if not isinstance(joint_specs, list) or not joint_specs:
        raise ModelError(source, "joints", "a list of joints")
    # `collide calibrate` marks a fit that is not physically consistent; accept it (with its note)
    physical = bool(data.get("fitted", {}).get("physical", True)) if isinstance(data.get("fitted"), dict) else True
    links = [_file_link(d, source, i, physical) for i, d in enumerate(link_specs)]
    if len({lk.name for lk in links}) != len(links):
        raise ModelError(source, "links", "unique link names")
    if kinematics == "urdf":
        raw = []
        for i, j in enumerate(joint_specs):
            place = f"joints[{i}]"
            kind = j.get("type", "revolute")
            if kind not in (*MOVABLE_JOINTS, "fixed"):
                raise ModelError(source, f"{place} type", f"revolute, continuous, prismatic or fixed, got {kind!r}")
            axis = _get(j, "axis", source, place, 3, (0, 0, 1))
            if np.linalg.norm(axis) < 1e-9 and kind != "fixed":
                raise ModelError(source, f"{place} axis", "a non-zero axis")
            limits = {k: float(j[k]) for k in ("lower", "upper", "velocity", "effort") if k in j}
            raw.append(_RawJoint(
                _get(j, "name", source, place), kind, _get(j, "parent", source, place),
                _get(j, "child", source, place),
                transform_xyz_rpy(_get(j, "xyz", source, place, 3, (0, 0, 0)),
                                  _get(j, "rpy", source, place, 3, (0, 0, 0))),
                axis / max(np.linalg.norm(axis), 1e-300), limits, place))
        link_map = {lk.name: lk for lk in links}
    else:
        raw, moved = _dh_joints(joint_specs, links, kinematics == "mdh", source)
        link_map = {lk.name: lk for lk in moved}
    return _assemble(data.get("name", path.stem), link_map, raw, source, gravity, sensor)


def load_sensor_mount(path: str | Path) -> SensorMount:
    """A JSON side file ``{"xyz": [...], "rpy": [...], "sign": 1}`` for a URDF model."""
    path = Path(path)
    data = _read_structured(path)
    return _sensor_from_dict(data, str(path), "")


def load_model(
    path: str | Path,
    sensor_pose: Sequence[float] | None = None,
    sensor_mount: str | Path | None = None,
    sensor_sign: int | None = None,
) -> RobotModel:
    """Load a URDF or a model file, with the sensor mount options every command takes.

    Args:
        path: ``.urdf`` or ``.toml`` / ``.json`` model file.
        sensor_pose: ``X Y Z ROLL PITCH YAW`` of the sensor in the base frame.
        sensor_mount: JSON side file with the same (see `load_sensor_mount`).
        sensor_sign: override the sign the sensor reports with (+1 or -1).

    Raises:
        ModelError: the file or the options are unusable.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelError(path, "", "an existing URDF (.urdf) or model file (.toml, .json)")
    if sensor_pose is not None and sensor_mount is not None:
        raise ModelError("--sensor-pose", "", "either --sensor-pose or --sensor-mount, not both")
    suffix = path.suffix.lower()
    if suffix in (".urdf", ".xml"):
        model = load_urdf(path)
    elif suffix in (".toml", ".json"):
        model = load_model_file(path)
    elif suffix == ".xacro":
        raise ModelError(path, "", "plain URDF: expand the xacro first (xacro robot.urdf.xacro > robot.urdf)")
    else:
        raise ModelError(path, "", "a model ending in .urdf, .toml or .json")
    sensor = None
    if sensor_pose is not None:
        vals = list(sensor_pose)
        if len(vals) != 6 or not all(math.isfinite(v) for v in vals):
            raise ModelError("--sensor-pose", "", "six finite numbers X Y Z ROLL PITCH YAW (m, rad)")
        sensor = SensorMount.from_pose(vals[:3], vals[3:], model.sensor.sign)
    elif sensor_mount is not None:
        sensor = load_sensor_mount(sensor_mount)
    if sensor is not None:
        model = model.with_sensor(sensor)
    if sensor_sign is not None:
        if sensor_sign not in (1, -1):
            raise ModelError("--sensor-sign", "", "+1 or -1")
        model = model.with_sensor(dataclasses.replace(model.sensor, sign=sensor_sign))
    return model


def model_to_dict(model: RobotModel) -> dict:
    """The model as the project's own file format (URDF-style kinematics, merged bodies)."""
    def link_dict(link: Link) -> dict:
        I = link.inertia
        d: dict[str, Any] = {
            "name": link.name, "mass": link.mass, "com": [float(v) for v in link.com],
            "inertia": [float(I[0, 0]), float(I[0, 1]), float(I[0, 2]),
                        float(I[1, 1]), float(I[1, 2]), float(I[2, 2])],
        }
        if link.surfaces:
            d["surfaces"] = [_surface_dict(s) for s in link.surfaces]
        return d

    from .spatial import matrix_to_rpy

    def xyz_rpy(T: np.ndarray) -> tuple[list[float], list[float]]:
        return [float(v) for v in T[:3, 3]], [float(v) for v in matrix_to_rpy(T[:3, :3])]

    joints = []
    for j in model.joints:
        xyz, rpy = xyz_rpy(j.origin)
        jd: dict[str, Any] = {"name": j.name, "type": j.kind, "parent": j.parent, "child": j.child,
                              "xyz": xyz, "rpy": rpy, "axis": [float(v) for v in j.axis]}
        for k in ("lower", "upper", "velocity", "effort"):
            if getattr(j, k) is not None:
                jd[k] = getattr(j, k)
        joints.append(jd)
    sxyz, srpy = xyz_rpy(np.asarray(model.sensor.T_B_S))
    return {
        "format": "collide-model/1",
        "name": model.name,
        "kinematics": "urdf",
        "gravity": [float(v) for v in model.gravity],
        "sensor": {"xyz": sxyz, "rpy": srpy, "sign": model.sensor.sign},
        "links": [link_dict(b) for b in model.bodies],
        "joints": joints,
    }


def _surface_dict(s: Surface) -> dict:
    from .spatial import matrix_to_rpy

    d: dict[str, Any] = {"type": s.kind, "xyz": [float(v) for v in s.pose[:3, 3]],
                         "rpy": [float(v) for v in matrix_to_rpy(s.pose[:3, :3])]}
    if s.kind == "box":
        d["size"] = list(s.size)
    else:
        d["radius"] = s.radius
        if s.kind != "sphere":
            d["length"] = s.length
    return d


__all__ = [
    "DEFAULT_GRAVITY", "Joint", "Link", "MeshRef", "RobotModel", "SensorMount", "Surface",
    "load_model", "load_model_file", "load_sensor_mount", "load_urdf",
    "model_to_dict",
]
