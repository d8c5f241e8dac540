"""Vendor robot descriptions as shipped (UR5e, Franka Panda): loading, mesh geometry, and contacts on their meshes.

Contacts are simulated by MuJoCo on the mesh surfaces (mesh geoms; MuJoCo's
own ray cast decides which points a push can reach), with sensor noise,
quantization and bias; `collide` locates them on the same meshes' triangles.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from conftest import PANDA_URDF, UR5E_URDF

from ftcollide.base.errors import ModelError
from ftcollide.report.evaluate import evaluate, read_truth
from ftcollide.robot.bvh import build_bvh, line_crossings, line_nearest
from ftcollide.robot.load import load_model
from ftcollide.robot.meshes import read_mesh
from ftcollide.run import RunOptions, locate_input, run_pipeline
from ftcollide.sim.campaigns import moving_contacts, static_pushes
from ftcollide.stages.compensate import compensate_log

UPPER_ARM = UR5E_URDF.parents[1] / "meshes" / "ur5e" / "collision" / "upperarm.stl"


@pytest.fixture(scope="module")
def ur5e():
    return load_model(UR5E_URDF)


@pytest.fixture(scope="module")
def panda():
    return load_model(PANDA_URDF)


def random_lines(centre, spread, n, seed):
    rng = np.random.default_rng(seed)
    e = rng.normal(size=(n, 3))
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    return centre + rng.normal(size=(n, 3)) * spread, e


def test_first_crossings_of_lines_with_a_vendor_mesh_agree_with_mujocos_ray_cast():
    tris = read_mesh(UPPER_ARM)
    bvh = build_bvh(tris)
    p0, e = random_lines(tris.reshape(-1, 3).mean(axis=0), 0.08, 1500, seed=0)
    ours = line_crossings(bvh, p0, e)
    m = mujoco.MjModel.from_xml_string(f'<mujoco><asset><mesh name="m" file="{UPPER_ARM}"/></asset>'
                                       '<worldbody><geom type="mesh" mesh="m"/></worldbody></mujoco>')
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    geom = np.zeros(1, np.int32)
    theirs = np.array([mujoco.mj_ray(m, d, p - 5.0 * u, u, None, 1, -1, geom) for p, u in zip(p0, e, strict=True)])
    hit = theirs >= 0
    assert 0.3 < hit.mean() < 0.9  # the lines both hit and miss
    agree = (hit == ours.hit) & (~hit | (np.abs(theirs - 5.0 - ours.h_first) < 1e-6))
    assert agree.mean() >= 0.998  # a grazing line may go either way


def test_a_line_that_misses_gets_the_nearest_mesh_point_within_the_tolerance():
    tris = read_mesh(UPPER_ARM)
    bvh = build_bvh(tris)
    p0, e = random_lines(tris.reshape(-1, 3).mean(axis=0), 0.12, 400, seed=1)
    missed = ~line_crossings(bvh, p0, e).hit
    dist, point, _ = line_nearest(bvh, p0[missed], e[missed], 0.02)
    # brute force over a dense sample of the surface
    rng = np.random.default_rng(2)
    u, w = rng.uniform(size=(2, 200_000))
    flip = u + w > 1
    u, w = np.where(flip, 1 - u, u), np.where(flip, 1 - w, w)
    k = rng.integers(len(tris), size=u.size)
    dense = tris[k, 0] + u[:, None] * (tris[k, 1] - tris[k, 0]) + w[:, None] * (tris[k, 2] - tris[k, 0])
    near = np.flatnonzero(np.isfinite(dist))
    assert near.size >= 10
    for j in near[:25]:
        r = dense - p0[missed][j]
        brute = np.linalg.norm(r - np.outer(r @ e[missed][j], e[missed][j]), axis=1).min()
        assert dist[j] <= brute + 1e-9 and dist[j] >= brute - 1e-3  # exact, the sample only approaches it
        r0 = point[j] - p0[missed][j]
        assert np.linalg.norm(r0 - (r0 @ e[missed][j]) * e[missed][j]) == pytest.approx(dist[j], abs=1e-12)


def test_vendor_urdfs_load_as_shipped_with_their_meshes(ur5e, panda):
    assert PANDA_URDF.read_text().count('xmlns:xacro="http://www.ros.org/wiki/xacro"') == 1
    assert [len(b.collision_meshes) for b in ur5e.bodies] == [1] * 7
    assert panda.n_joints == 9 and panda.n_coordinates == 8
    assert panda.joints[8].mimic == (7, 1.0, 0.0)
    assert panda.body_index("panda_hand") == panda.body_index("panda_link7")  # a fixed joint merges them
    assert [len(b.collision_meshes) for b in panda.bodies] == [1, 1, 1, 1, 1, 1, 1, 2, 0, 0]
    assert all(len(panda.bodies[b].surfaces) == 4 for b in (8, 9))  # the fingers' boxes


@pytest.mark.parametrize("snippet, place", [
    ('<xacro:macro name="m"/>', "<xacro:macro>"),
    ('<link name="x"><visual><geometry><mesh filename="$(find pkg)/m.stl"/></geometry></visual></link>', "$(find"),
])
def test_real_xacro_is_refused_with_the_expansion_hint(tmp_path, snippet, place):
    text = PANDA_URDF.read_text().replace("</robot>", snippet + "</robot>")
    path = tmp_path / "panda.urdf"
    path.write_text(text)
    with pytest.raises(ModelError, match="expand the file first") as info:
        load_model(path)
    assert place in str(info.value)


def write(tmp_path, rec, truth_rows=None):
    log = tmp_path / "log.parquet"
    pq.write_table(pa.table(rec.columns), log)
    rows = rec.truth if truth_rows is None else truth_rows
    truth = tmp_path / "truth.csv"
    pacsv.write_csv(pa.table({k: [r[k] for r in rows] for k in rows[0]}), truth)
    return log, truth


def located(model, tmp_path, rec, truth_rows=None):
    log, truth = write(tmp_path, rec, truth_rows)
    report, *_ = locate_input(log, model, RunOptions())
    report = evaluate(report, read_truth(truth, model), model)
    summary = report["summary"]
    errors = np.array([e["distance_error"] for e in report["events"] if e.get("distance_error") is not None])
    sigma = np.array([e["uncertainty_m"] for e in report["events"] if e.get("distance_error") is not None])
    return report, summary, errors, sigma


@pytest.fixture(scope="module")
def static_campaigns(ur5e, panda):
    return {"ur5e": static_pushes(ur5e, 10, seed=3)[0], "panda": static_pushes(panda, 10, seed=3)[0]}


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["ur5e", "panda"])
def test_static_pushes_on_vendor_meshes_are_located_on_the_surface_within_a_millimetre(robot, request, tmp_path,
                                                                                         static_campaigns):
    model = request.getfixturevalue(robot)
    report, summary, errors, sigma = located(model, tmp_path, static_campaigns[robot])
    assert summary["matched"] == 10 and summary["false_alarms"] == 0
    assert summary["link_accuracy"] == 1.0
    assert np.median(errors) <= 1e-3 and errors.max() <= 3e-3
    assert {e["case"] for e in report["events"]} == {"mesh-entry"}
    assert np.mean(errors <= 3 * sigma) >= 0.8  # the Monte Carlo 1σ is honest about the spread


def test_a_truth_link_merged_into_a_body_counts_as_that_body(panda, tmp_path, static_campaigns):
    rec = static_campaigns["panda"]
    # name the true link after the hand, which a fixed joint merges into panda_link7, as a user may;
    # the base-frame truth is kept, the link-frame columns (of panda_link7's frame) left out
    rows = [{k: v for k, v in tr.items() if k not in ("x_link", "y_link", "z_link")} | (
        {"link": "panda_hand"} if tr["link"] == "panda_link7" else {}) for tr in rec.truth]
    assert any(r["link"] == "panda_hand" for r in rows)
    _, summary, _, _ = located(panda, tmp_path, rec, rows)
    assert summary["matched"] == 10 and summary["link_accuracy"] == 1.0


@pytest.mark.slow
def test_pushes_and_impacts_on_a_moving_panda_are_located_within_two_millimetres(panda, tmp_path):
    rec, contacts = moving_contacts(panda, 8, seed=5)
    assert {c.profile for c in contacts} == {"step", "half-sine"}
    _, summary, errors, _ = located(panda, tmp_path, rec)
    assert summary["matched"] == 8 and summary["false_alarms"] == 0 and summary["link_accuracy"] == 1.0
    assert np.median(errors) <= 2e-3 and errors.max() <= 6e-3


def test_a_panda_log_carries_the_leader_finger_only_and_compensates_to_the_noise(panda, tmp_path):
    rec, _ = moving_contacts(panda, 0, seed=6)
    assert "q9" not in rec.columns and "q8" in rec.columns
    log = tmp_path / "free.parquet"
    pq.write_table(pa.table(rec.columns), log)
    rms = compensate_log(log, panda).stats.rms[-1]
    assert np.all(rms[:3] < 0.3) and np.all(rms[3:] < 0.03)  # the sensor noise is 0.2 N and 0.02 N·m


@pytest.mark.slow
def test_the_report_says_which_links_are_meshes_and_draws_them(ur5e, tmp_path, static_campaigns):
    log, truth = write(tmp_path, static_campaigns["ur5e"])
    result = run_pipeline(log, ur5e, tmp_path / "out", truth, options=RunOptions(events_mcap=False))
    doc = json.loads((tmp_path / "out" / "events.json").read_text())
    assert doc["geometry"]["meshes"]["upper_arm_link"] == 1992 and doc["geometry"]["primitives"] == {}
    md = (tmp_path / "out" / "report.md").read_text()
    assert "on their collision meshes' triangles: base_link (420 triangles)" in md
    assert result.report["summary"]["matched"] == 10
