"""Mesh collision geometry: STL/OBJ readers, bounding primitives, URDFs whose links are meshes only."""

from __future__ import annotations

import re
import struct

import numpy as np
import pytest
from conftest import AUBO_URDF, ROOT
from simlog import write_log
from typer.testing import CliRunner

from ftcollide.cli.main import app
from ftcollide.robot.load import load_model
from ftcollide.robot.meshes import bounding_primitive, read_mesh
from ftcollide.run import RunOptions, locate_input
from ftcollide.stages.compensate import CompensationOptions
from ftcollide.stages.detect import DetectionOptions
from ftcollide.stages.geometry import signed_distance
from ftcollide.stages.locate import LocateOptions


def cylinder_mesh(r: float, length: float, n: int = 128) -> np.ndarray:
    """A closed cylinder along z, centred on the origin, as triangles (vertices on the true surface)."""
    th = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    ring = np.column_stack([r * np.cos(th), r * np.sin(th), np.zeros(n)])
    lo, hi = ring - [0, 0, length / 2], ring + [0, 0, length / 2]
    tris = []
    for i in range(n):
        j = (i + 1) % n
        tris += [[lo[i], lo[j], hi[j]], [lo[i], hi[j], hi[i]],
                 [[0, 0, -length / 2], lo[j], lo[i]], [[0, 0, length / 2], hi[i], hi[j]]]
    return np.array(tris)


def capsule_mesh(r: float, length: float, n: int = 64, m: int = 16) -> np.ndarray:
    """A closed capsule along z: a tube with two tessellated hemispheres."""
    th = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    phi = np.linspace(0.0, np.pi / 2, m + 1)  # from the equator to a pole
    rows = []
    for sign in (-1.0, 1.0):
        for p in phi:
            rows.append(np.column_stack([r * np.cos(p) * np.cos(th), r * np.cos(p) * np.sin(th),
                                         np.full(n, sign * (length / 2 + r * np.sin(p)))]))
    bottom, top = rows[: m + 1][::-1], rows[m + 1:]
    rings = [*bottom, *top]  # from the bottom pole to the top pole
    tris = []
    for a, b in zip(rings[:-1], rings[1:], strict=True):
        for i in range(n):
            j = (i + 1) % n
            tris += [[a[i], a[j], b[j]], [a[i], b[j], b[i]]]
    return np.array(tris)


def write_stl(path, tris, binary=True):
    if binary:
        body = b"".join(struct.pack("<3f9fH", 0, 0, 0, *t.ravel(), 0) for t in np.asarray(tris, np.float32))
        path.write_bytes(b"made by the collide tests".ljust(80, b" ") + struct.pack("<I", len(tris)) + body)
    else:
        vertex = "  vertex {!r} {!r} {!r}\n"
        facets = "".join("facet normal 0 0 0\n outer loop\n" + "".join(vertex.format(*v) for v in t.tolist())
                         + " endloop\nendfacet\n" for t in tris)
        path.write_text(f"solid test\n{facets}endsolid test\n")
    return path


def write_obj(path, tris):
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in tris.reshape(-1, 3).tolist()]
    lines += [f"f {3 * k + 1} {3 * k + 2} {3 * k + 3}" for k in range(len(tris))]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_dae(path, tris, unit_m: float = 1.0):
    import trimesh

    mesh = trimesh.Trimesh(vertices=tris.reshape(-1, 3) / unit_m, faces=np.arange(tris.shape[0] * 3).reshape(-1, 3),
                           process=False)
    text = mesh.export(file_type="dae")
    text = text.decode() if isinstance(text, bytes) else text
    if unit_m != 1.0:
        text = text.replace("<asset>", f'<asset><unit meter="{unit_m}" name="custom"/>', 1)
    path.write_text(text)
    return path


def test_stl_binary_ascii_obj_and_collada_give_the_same_triangles(tmp_path):
    tris = cylinder_mesh(0.05, 0.3, n=24)
    binary = read_mesh(write_stl(tmp_path / "b.stl", tris))
    ascii_ = read_mesh(write_stl(tmp_path / "a.stl", tris, binary=False))
    obj = read_mesh(write_obj(tmp_path / "m.obj", tris))
    dae = read_mesh(write_dae(tmp_path / "m.dae", tris))
    np.testing.assert_allclose(binary, tris, atol=1e-7)  # float32 in binary STL
    for other in (ascii_, obj):
        np.testing.assert_allclose(other, tris, atol=1e-12)
    np.testing.assert_allclose(dae, tris, atol=1e-8)  # Collada's text keeps about nine digits


def test_a_collada_mesh_in_millimetres_is_read_in_metres(tmp_path):
    tris = cylinder_mesh(0.05, 0.3, n=24)
    np.testing.assert_allclose(read_mesh(write_dae(tmp_path / "mm.dae", tris, unit_m=0.001)), tris, atol=1e-8)


@pytest.mark.parametrize("kind", ["cylinder", "capsule"])
@pytest.mark.parametrize("r, length", [(0.05, 0.4), (0.04, 0.04)])  # long, and squat (its axis is not the longest)
def test_the_bounding_primitive_of_a_tessellated_primitive_is_that_primitive(kind, r, length):
    tris = (cylinder_mesh if kind == "cylinder" else capsule_mesh)(r, length)
    R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    moved = tris @ R.T + [0.1, -0.2, 0.3]
    fit = bounding_primitive(moved)
    assert fit.kind == kind
    assert fit.radius == pytest.approx(r, rel=1e-9)
    assert fit.length == pytest.approx(length, rel=1e-6)
    assert abs(fit.pose[:3, 2] @ [1.0, 0.0, 0.0]) == pytest.approx(1.0)
    np.testing.assert_allclose(fit.pose[:3, 3], [0.1, -0.2, 0.3], atol=1e-9)
    local = (moved.reshape(-1, 3) - fit.pose[:3, 3]) @ fit.pose[:3, :3]
    assert signed_distance(kind, local, radius=fit.radius, length=fit.length).max() <= 1e-9  # holds every vertex
    assert fit.gap_median < 0.005


def mesh_aubo(tmp_path, fmt="stl"):
    """The bundled AUBO-i5 URDF with every collision cylinder replaced by a mesh of it, in a ROS package layout."""
    pkg = tmp_path / "aubo_meshes"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "meshes").mkdir()
    count = 0

    def replace(match):
        nonlocal count
        count += 1
        r, length = float(match.group(1)), float(match.group(2))
        name = f"link{count}.{fmt}"
        if fmt == "stl":
            write_stl(pkg / "meshes" / name, cylinder_mesh(r, length))
        elif fmt == "obj":
            write_obj(pkg / "meshes" / name, cylinder_mesh(r, length))
        else:
            (pkg / "meshes" / name).write_text("<COLLADA/>")
        return f'<mesh filename="package://aubo_meshes/meshes/{name}"/>'

    text = re.sub(r'<cylinder radius="([0-9.]+)" length="([0-9.]+)"/>', replace, AUBO_URDF.read_text())
    urdf = pkg / "urdf" / "aubo_i5_meshes.urdf"
    urdf.write_text(text)
    return urdf


def test_a_urdf_with_mesh_collisions_keeps_their_triangles_and_bounding_primitives(aubo, tmp_path):
    model = load_model(mesh_aubo(tmp_path))
    assert model.unusable_surfaces() == []
    for body, ref in zip(model.bodies, aubo.bodies, strict=True):
        assert body.surfaces == () and len(body.collision_meshes) == len(ref.surfaces)
        for m, s_ref in zip(body.collision_meshes, ref.surfaces, strict=True):
            assert m.mesh.triangles.shape == (4 * 128, 3, 3)
            bound = m.pose @ m.mesh.bound.pose  # in the link frame
            assert m.mesh.bound.kind == "cylinder"
            assert m.mesh.bound.radius == pytest.approx(s_ref.radius, rel=1e-6)
            assert m.mesh.bound.length == pytest.approx(s_ref.length, rel=1e-6)
            np.testing.assert_allclose(bound[:3, 3], s_ref.pose[:3, 3], atol=1e-7)
            assert abs(bound[:3, 2] @ s_ref.pose[:3, 2]) == pytest.approx(1.0, abs=1e-9)
    # the project's model file keeps the meshes, and loads them again
    import json

    import jsonschema

    from ftcollide.robot.modelfile import load_model_file, model_to_dict

    doc = model_to_dict(model)
    jsonschema.validate(doc, json.loads((ROOT / "schemas" / "model.schema.json").read_text()))
    (tmp_path / "meshed.json").write_text(json.dumps(doc))
    again = load_model_file(tmp_path / "meshed.json")
    for a, b in zip(model.bodies, again.bodies, strict=True):
        for m, n in zip(a.collision_meshes, b.collision_meshes, strict=True):
            np.testing.assert_allclose(n.pose, m.pose, atol=1e-12)
            np.testing.assert_array_equal(n.mesh.triangles, m.mesh.triangles)
    result = CliRunner().invoke(app, ["model", "-m", str(mesh_aubo(tmp_path / "cli"))], env={"COLUMNS": "200"})
    assert result.exit_code == 0 and "mesh (512 triangles)" in result.stdout
    assert "contacts are located on its triangles; its bounding cylinder" in result.stdout


def test_meshes_that_cannot_be_used_leave_the_link_without_surfaces_and_say_why(tmp_path):
    model = load_model(mesh_aubo(tmp_path, fmt="dae"))
    assert len(model.unusable_surfaces()) == len(model.bodies)
    assert all("expected a readable DAE mesh" in m.problem for b in model.bodies for m in b.meshes)
    missing = mesh_aubo(tmp_path / "gone")
    for f in (missing.parent.parent / "meshes").iterdir():
        f.unlink()
    assert all(m.problem.startswith("file not found (looked above the URDF, in $ROS_PACKAGE_PATH")
               for b in load_model(missing).bodies for m in b.meshes)


def test_package_meshes_are_found_in_a_sourced_ros2_workspace(tmp_path, monkeypatch):
    import shutil

    urdf = mesh_aubo(tmp_path / "src")
    prefix = tmp_path / "install" / "aubo_meshes"  # colcon's layout: PREFIX/share/PKG/...
    shutil.copytree(urdf.parent.parent, prefix / "share" / "aubo_meshes")
    alone = tmp_path / "elsewhere" / "robot.urdf"  # no package folder above it
    alone.parent.mkdir()
    shutil.copy(urdf, alone)
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{tmp_path / 'nothing'}:{prefix}")
    model = load_model(alone)
    assert model.unusable_surfaces() == [] and all(b.collision_meshes for b in model.bodies)
    assert all(str(prefix) in m.path for b in model.bodies for m in b.meshes)
    monkeypatch.delenv("AMENT_PREFIX_PATH")
    assert len(load_model(alone).unusable_surfaces()) == len(model.bodies)


def test_contacts_are_located_on_mesh_triangles_as_on_the_stated_cylinders(aubo, tmp_path):
    from simlog import link_frame_errors, static_recording

    rec, contacts = static_recording(aubo, seed=1)
    log = write_log(tmp_path / "static.parquet", rec.columns)
    meshed = load_model(mesh_aubo(tmp_path, fmt="obj"))
    options = RunOptions(detection=DetectionOptions(threshold_n=2.0), locate=LocateOptions(draws=0),
                         compensation=CompensationOptions(stages=("gravity", "inertia")))
    report, *_ = locate_input(log, meshed, options)
    assert len(report["events"]) == len(contacts) >= 4
    errors = link_frame_errors(report, rec.truth)
    # the facets of 128-sided prisms lie 0.015 mm inside the cylinders at most
    assert all(err is not None and err <= 5e-4 for err in errors), errors


def test_bundled_models_are_unchanged_by_mesh_support():
    model = load_model(ROOT / "samples" / "models" / "aubo_i5.urdf")
    assert all(not s.note for b in model.bodies for s in b.surfaces)


def test_prepared_meshes_are_cached_by_content(tmp_path, monkeypatch):
    import ftcollide.robot.meshes as meshes

    monkeypatch.setenv("COLLIDE_CACHE_DIR", str(tmp_path / "cache"))
    urdf = mesh_aubo(tmp_path)
    first = load_model(urdf)
    assert len(list((tmp_path / "cache" / "meshes").glob("*.npz"))) == 8

    def no_reading(_):
        raise AssertionError("read again")

    monkeypatch.setattr(meshes, "read_mesh", no_reading)
    again = load_model(urdf)
    for a, b in zip(first.bodies, again.bodies, strict=True):
        for m, n in zip(a.collision_meshes, b.collision_meshes, strict=True):
            np.testing.assert_array_equal(m.mesh.triangles, n.mesh.triangles)
            np.testing.assert_array_equal(m.mesh.bvh.lo, n.mesh.bvh.lo)
            assert (m.mesh.bound.kind, m.mesh.bound.radius, m.mesh.bound.gap_p95) == \
                (n.mesh.bound.kind, n.mesh.bound.radius, n.mesh.bound.gap_p95)
    # a changed mesh is read afresh
    (urdf.parent.parent / "meshes" / "link4.stl").write_bytes(write_stl(tmp_path / "x.stl", cylinder_mesh(0.07, 0.3))
                                                             .read_bytes())
    with pytest.raises(AssertionError, match="read again"):
        load_model(urdf)
