"""Reading a URDF: links, inertials, collision geometry, joints, into a `RobotModel`.

Collision ``<mesh>`` files are read with their triangles (`ftcollide.robot.meshes`);
xacro must be expanded first (a ``xmlns:xacro`` declaration alone is fine).
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..base.errors import ModelError
from .model import (
    MOVABLE_JOINTS,
    Link,
    MeshRef,
    RawJoint,
    RobotModel,
    SensorMount,
    Surface,
    assemble,
    check_link,
    frozen,
)
from .spatial import inertia_matrix, transform_xyz_rpy

XACRO_NS = "http://www.ros.org/wiki/xacro"
XACRO_HINT = "plain URDF, found xacro: expand the file first (xacro robot.urdf.xacro > robot.urdf)"


def _refuse_xacro(root: ET.Element, source: str) -> None:
    """Real xacro (its elements, ``${...}`` or ``$(...)``) is refused; a ``xmlns:xacro`` declaration alone is not."""
    for el in root.iter():
        tag = el.tag if isinstance(el.tag, str) else ""
        if tag.startswith("{" + XACRO_NS + "}"):
            raise ModelError(source, f"<xacro:{tag.split('}', 1)[1]}>", XACRO_HINT)
        for key, value in el.attrib.items():
            if "${" in value or "$(" in value:
                raise ModelError(source, f"<{tag} {key}='{value}'>", XACRO_HINT)
        if el.text and ("${" in el.text or "$(" in el.text):
            raise ModelError(source, f"<{tag}>", XACRO_HINT)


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


def _float_attr(el: ET.Element, key: str, source: str, place: str, default: float | None = None) -> float:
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
            return Surface(tag, frozen(pose), radius=r, length=length)
        if tag == "sphere":
            r = _float_attr(shape, "radius", source, at)
            if r <= 0:
                raise ModelError(source, at, "radius > 0")
            return Surface("sphere", frozen(pose), radius=r)
        if tag == "box":
            size = _floats(shape.get("size"), 3, source, f"{at} size")
            if np.any(size <= 0):
                raise ModelError(source, at, "three positive box sizes")
            return Surface("box", frozen(pose), size=(float(size[0]), float(size[1]), float(size[2])))
        if tag == "mesh":
            scale = _floats(shape.get("scale"), 3, source, f"{at} scale", default=(1, 1, 1))
            return MeshRef(shape.get("filename", ""), frozen(pose), (float(scale[0]), float(scale[1]), float(scale[2])))
    return None


def _urdf_link(el: ET.Element, source: str) -> Link:
    name = el.get("name", "")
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
    meshes = load_meshes(meshes, source)
    link = Link(name, float(mass), frozen(com), frozen(inertia), tuple(surfaces), tuple(meshes))
    check_link(source, link, place)
    return link


def load_meshes(meshes: list[MeshRef], source: str) -> list[MeshRef]:
    """Each mesh with its triangles, or with what kept it out (`MeshRef.problem`); names resolve against ``source``."""
    from .meshes import MeshError, load_collision_mesh, resolve_mesh

    loaded = []
    for mesh in meshes:
        path = resolve_mesh(mesh.filename, Path(source))
        if path is None:
            where = (" (looked above the URDF, in $ROS_PACKAGE_PATH, $COLLIDE_PACKAGE_PATH and "
                     "$AMENT_PREFIX_PATH/share)") if mesh.filename.startswith("package://") else ""
            loaded.append(dataclasses.replace(mesh, problem=f"file not found{where}"))
            continue
        try:
            geometry = load_collision_mesh(path, mesh.scale)
        except (MeshError, OSError) as exc:
            loaded.append(dataclasses.replace(mesh, problem=f"expected {exc}" if isinstance(exc, MeshError)
                                              else f"unreadable ({exc.__class__.__name__})"))
            continue
        loaded.append(dataclasses.replace(mesh, mesh=geometry, path=str(path)))
    return loaded


def _urdf_joint(el: ET.Element, source: str) -> RawJoint:
    name = el.get("name", "")
    kind = el.get("type", "")
    place = f"<joint name='{name}'>"
    if kind not in (*MOVABLE_JOINTS, "fixed"):
        raise ModelError(source, place, f"type revolute, continuous, prismatic or fixed, got '{kind}'")
    mimic = None
    m_el = el.find("mimic")
    if m_el is not None:
        if kind == "fixed" or not m_el.get("joint"):
            raise ModelError(source, f"{place} <mimic>", "a joint='...' leader on a movable joint")
        mimic = (m_el.get("joint", ""), _float_attr(m_el, "multiplier", source, f"{place} <mimic>", default=1.0),
                 _float_attr(m_el, "offset", source, f"{place} <mimic>", default=0.0))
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
    return RawJoint(name, kind, parent.get("link", ""), child.get("link", ""),
                     _origin(el.find("origin"), source, place),
                     axis / norm if norm > 0 else axis, limits, place, mimic)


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
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        line, col = exc.position
        if "<xacro:" in text:  # a xacro prefix used without its declaration
            raise ModelError(source, f"line {line} column {col}", XACRO_HINT) from None
        raise ModelError(source, f"line {line} column {col}", "well-formed XML") from None
    _refuse_xacro(root, source)
    if root.tag != "robot":
        raise ModelError(source, f"<{root.tag}>", "a <robot> root element")
    links: dict[str, Link] = {}
    for el in root.findall("link"):
        if not el.get("name"):
            raise ModelError(source, "<link>", "a name attribute")
        if el.get("name") in links:
            raise ModelError(source, f"<link name='{el.get('name')}'>", "unique link names")
        links[el.get("name", "")] = _urdf_link(el, source)
    if not links:
        raise ModelError(source, "<robot>", "at least one <link>")
    joints = [_urdf_joint(el, source) for el in root.findall("joint")]
    model = assemble(root.get("name", path.stem), links, joints, source, sensor=sensor)
    if model.n_joints == 0:
        raise ModelError(source, "<robot>", "at least one revolute, continuous or prismatic joint")
    return model


