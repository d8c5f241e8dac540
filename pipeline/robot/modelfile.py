"""The project's own model file (TOML or JSON, ``schemas/model.schema.json``): reading and writing it.

Kinematics as URDF-style origins (or a URDF to take them from), or standard /
modified D-H parameters; inertials, surfaces and the sensor mount.
`model_to_dict` is the inverse: any `RobotModel` as such a file.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..base.errors import ModelError, finite_vector
from .cell import DEGREES, CellTerm, n_terms, term_labels
from .model import (
    DEFAULT_GRAVITY,
    MOVABLE_JOINTS,
    SURFACE_KINDS,
    Link,
    MeshRef,
    RawJoint,
    RobotModel,
    SensorMount,
    Surface,
    assemble,
    check_link,
    combine,
    frozen,
)
from .mount import MountMode
from .spatial import inertia_matrix, matrix_to_rpy, rot_x, rot_z, transform, transform_xyz_rpy
from .urdf import load_meshes, load_urdf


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
        return Surface("box", frozen(pose), size=(float(size[0]), float(size[1]), float(size[2])))
    radius = float(_get(d, "radius", source, place, 1)[0])
    length = float(_get(d, "length", source, place, 1, (0.0,))[0]) if kind != "sphere" else 0.0
    if radius <= 0 or length < 0 or (kind == "cylinder" and length <= 0):
        raise ModelError(source, place, "radius > 0 and length > 0")
    return Surface(kind, frozen(pose), radius=radius, length=length)


def _file_mesh(d: Mapping, source: str, place: str) -> MeshRef:
    name = d.get("filename")
    if not isinstance(name, str) or not name:
        raise ModelError(source, place, "a filename")
    pose = transform_xyz_rpy(_get(d, "xyz", source, place, 3, (0, 0, 0)), _get(d, "rpy", source, place, 3, (0, 0, 0)))
    scale = _get(d, "scale", source, place, 3, (1, 1, 1))
    return MeshRef(name, frozen(pose), (float(scale[0]), float(scale[1]), float(scale[2])))


def _mimic(j: Mapping, source: str, place: str) -> tuple[str, float, float] | None:
    m = j.get("mimic")
    if m is None:
        return None
    if not isinstance(m, Mapping) or not isinstance(m.get("joint"), str):
        raise ModelError(source, f"{place} mimic", "a table with the leader's name as 'joint'")
    return (m["joint"], float(_get(m, "multiplier", source, f"{place} mimic", 1, (1.0,))[0]),
            float(_get(m, "offset", source, f"{place} mimic", 1, (0.0,))[0]))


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
    refs = [_file_mesh(m, source, f"{place} meshes[{i}]") for i, m in enumerate(d.get("meshes", []))]
    meshes = tuple(load_meshes(refs, source))
    link = Link(name, mass, frozen(com), frozen(inertia_matrix(*ii)), surfaces, meshes)
    check_link(source, link, place, physical)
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
    raw: list[RawJoint] = []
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
            moved_links.append(combine(link.name, [(link, tail)]))
            previous_tail = tail
        limits = {k: float(row[k]) for k in ("lower", "upper", "velocity", "effort") if k in row}
        raw.append(RawJoint(name, row.get("type", "revolute"), links[i].name, links[i + 1].name,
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
    span = d.get("range")
    if span is not None:
        span = _get(d, "range", source, place, 6)
        if min(span) <= 0:
            raise ModelError(source, f"{place} range".strip(), "six positive limits fx fy fz mx my mz (N, N·m)")
    step = d.get("resolution")
    if step is not None:
        step = _get(d, "resolution", source, place, 6)
        if min(step) <= 0:
            raise ModelError(source, f"{place} resolution".strip(), "six positive steps fx fy fz mx my mz (N, N·m)")
    mount = SensorMount.from_pose(_get(d, "xyz", source, place, 3, (0, 0, 0)),
                                  _get(d, "rpy", source, place, 3, (0, 0, 0)), int(sign), span, step)
    if d.get("counts") is not None:
        counts = _get(d, "counts", source, place, 2)
        if min(counts) <= 0:
            raise ModelError(source, f"{place} counts".strip(), "counts per N and per N·m, two positive numbers "
                             "(the sensor's cfgcpf, cfgcpt)")
        mount = dataclasses.replace(mount, counts=(float(counts[0]), float(counts[1])))
    mode = d.get("mode")
    if mode is None:
        return mount
    where = f"{place} mode".strip()
    if not isinstance(mode, Mapping):
        raise ModelError(source, where, "a table with frequency_hz and damping")
    for name in ("frequency_hz", "damping"):
        v = mode.get(name)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
            raise ModelError(source, f"{where} {name}", f"a positive number, got {v!r}")
    fitted = mode.get("fitted", {})
    return dataclasses.replace(mount, mode=MountMode(float(mode["frequency_hz"]), float(mode["damping"]),
                                                     dict(fitted) if isinstance(fitted, Mapping) else {}))


def load_model_file(path: str | Path) -> RobotModel:
    """Load the project's own model file (TOML or JSON, ``schemas/model.schema.json``).

    A ``[columns]`` table names the log columns of the cell's logger for roles (``t = "stamp"``), as
    ``--column`` does; the command line's override it.

    Raises:
        ModelError: naming the field at fault.
    """
    path = Path(path)
    data = _read_structured(path)
    columns = data.get("columns", {})
    if not isinstance(columns, dict) or not all(isinstance(v, str) for v in columns.values()):
        raise ModelError(str(path), "columns", "a table of role = \"column name\" (t = \"stamp\", fx = \"Fx\")")
    model = dataclasses.replace(_load_model_file(path, data), columns=tuple(sorted(columns.items())),
                                calibrated_on=_calibrated_on(data.get("fitted")))
    if "cell" in data:
        model = dataclasses.replace(model, cell=_cell_from_dict(data["cell"], model, str(path)))
    return model


AXES = ("fx", "fy", "fz", "mx", "my", "mz")


def _calibrated_on(fitted: object) -> str:
    """What a calibrated model file's ``[fitted]`` says it was fitted on: its logs, and what the logs say of the
    arm they recorded (``recording``, from their metadata); "" for a model that was not calibrated."""
    if not isinstance(fitted, Mapping) or not isinstance(fitted.get("on"), list):
        return ""
    logs = ", ".join(str(x) for x in fitted["on"])
    said = fitted.get("recording")
    return f"{logs} ({said})" if isinstance(said, str) and said else logs


def _cell_from_dict(d, model: RobotModel, source: str) -> CellTerm:
    """The ``[cell]`` table: ``joints`` (names), ``degree`` and one coefficient list per axis (``fx`` … ``mz``)."""
    if not isinstance(d, Mapping):
        raise ModelError(source, "cell", "a [cell] table (joints, degree, fx ... mz)")
    names = d.get("joints")
    if not isinstance(names, list) or not names or any(n not in model.joint_names for n in names):
        raise ModelError(source, "cell joints", f"joint names of the model ({', '.join(model.joint_names)})")
    degree = d.get("degree", 2)
    if degree not in DEGREES:
        raise ModelError(source, "cell degree", f"one of {', '.join(map(str, DEGREES))}, got {degree!r}")
    count = n_terms(len(names), degree)
    rows = [finite_vector(d.get(a), count, source, f"cell {a}", ModelError) for a in AXES]
    fitted = {k: v for k, v in d.items() if k not in ("joints", "degree", "terms", *AXES)}
    return CellTerm(tuple(model.joint_names.index(n) for n in names), int(degree), frozen(np.array(rows)), fitted)


def cell_to_dict(cell: CellTerm, model: RobotModel) -> dict[str, Any]:
    names = tuple(model.joint_names[j] for j in cell.joints)
    return {"joints": list(names), "degree": cell.degree, "terms": term_labels(names, cell.degree),
            **{a: [float(v) for v in cell.coefficients[k]] for k, a in enumerate(AXES)}, **dict(cell.fitted)}


def _load_model_file(path: Path, data: dict) -> RobotModel:
    source = str(path)
    gravity = _get(data, "gravity", source, "", 3, DEFAULT_GRAVITY)
    sensor = _sensor_from_dict(data["sensor"], source, "sensor") if "sensor" in data else SensorMount()
    kinematics = data.get("kinematics", "urdf")
    if "urdf" in data and kinematics == "urdf":
        urdf_path = (path.parent / str(data["urdf"])).resolve()
        base = load_urdf(urdf_path, sensor)
        return dataclasses.replace(base, gravity=frozen(gravity), source=source,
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
            raw.append(RawJoint(
                _get(j, "name", source, place), kind, _get(j, "parent", source, place),
                _get(j, "child", source, place),
                transform_xyz_rpy(_get(j, "xyz", source, place, 3, (0, 0, 0)),
                                  _get(j, "rpy", source, place, 3, (0, 0, 0))),
                axis / max(np.linalg.norm(axis), 1e-300), limits, place, _mimic(j, source, place)))
        link_map = {lk.name: lk for lk in links}
    else:
        raw, moved = _dh_joints(joint_specs, links, kinematics == "mdh", source)
        link_map = {lk.name: lk for lk in moved}
    return assemble(data.get("name", path.stem), link_map, raw, source, gravity, sensor)


def load_sensor_mount(path: str | Path) -> SensorMount:
    """A JSON side file ``{"xyz": [...], "rpy": [...], "sign": 1}`` for a URDF model."""
    path = Path(path)
    data = _read_structured(path)
    return _sensor_from_dict(data, str(path), "")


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
        if link.meshes:
            d["meshes"] = [_mesh_dict(m) for m in link.meshes]
        return d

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
        if j.mimic is not None:
            leader, multiplier, offset = j.mimic
            jd["mimic"] = {"joint": model.joints[leader].name, "multiplier": multiplier, "offset": offset}
        joints.append(jd)
    sxyz, srpy = xyz_rpy(np.asarray(model.sensor.T_B_S))
    return {
        "format": "collide-model/1",
        "name": model.name,
        "kinematics": "urdf",
        "gravity": [float(v) for v in model.gravity],
        "sensor": {"xyz": sxyz, "rpy": srpy, "sign": model.sensor.sign,
                   **({"range": list(model.sensor.range)} if model.sensor.range is not None else {}),
                   **({"resolution": list(model.sensor.resolution)} if model.sensor.resolution is not None else {}),
                   **({"counts": list(model.sensor.counts)} if model.sensor.counts is not None else {}),
                   **({"mode": model.sensor.mode.as_dict()} if model.sensor.mode is not None else {})},
        "links": [link_dict(b) for b in model.bodies],
        "joints": joints,
        **({"columns": dict(model.columns)} if model.columns else {}),
        **({"cell": cell_to_dict(model.cell, model)} if model.cell is not None else {}),
    }


def _surface_dict(s: Surface) -> dict:
    d: dict[str, Any] = {"type": s.kind, "xyz": [float(v) for v in s.pose[:3, 3]],
                         "rpy": [float(v) for v in matrix_to_rpy(s.pose[:3, :3])]}
    if s.kind == "box":
        d["size"] = list(s.size)
    else:
        d["radius"] = s.radius
        if s.kind != "sphere":
            d["length"] = s.length
    return d


def _mesh_dict(m: MeshRef) -> dict:
    """A collision mesh: the file it was read from (so the model file finds it again), its pose and scale,
    and, for reading, its triangle count and bounding primitive (in the link frame) with its gap."""
    xyz, rpy = [float(v) for v in m.pose[:3, 3]], [float(v) for v in matrix_to_rpy(m.pose[:3, :3])]
    d: dict[str, Any] = {"filename": m.path or m.filename, "xyz": xyz, "rpy": rpy, "scale": [float(v) for v in m.scale]}
    if m.path and m.path != m.filename:
        d["source"] = m.filename
    if m.mesh is not None:
        b = m.mesh.bound
        T = m.pose @ b.pose
        d["triangles"] = int(m.loaded.triangles.shape[0])
        d["bound"] = {"type": b.kind, "xyz": [float(v) for v in T[:3, 3]],
                      "rpy": [float(v) for v in matrix_to_rpy(T[:3, :3])], "radius": b.radius, "length": b.length,
                      "gap_median_m": b.gap_median, "gap_p95_m": b.gap_p95}
    if m.problem:
        d["problem"] = m.problem
    return d
