"""The cell term: a cable's pull fitted at commissioning, written in the model file, subtracted in every run."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest
from conftest import MODEL, random_states
from simlog import pushes_in_motion, write_log

from ftcollide.robot.cell import CellTerm, cell_basis, term_labels
from ftcollide.robot.load import load_model
from ftcollide.robot.model import frozen
from ftcollide.robot.modelfile import model_to_dict
from ftcollide.sim.simulate import Cable, SensorModel, fourier_excitation, simulate
from ftcollide.stages.compensate import CompensationOptions, compensate_log
from ftcollide.stages.compensate.checks import PoseFit
from ftcollide.stages.compensate.options import predict
from ftcollide.stages.identify import CalibrationOptions, calibrate_logs, calibrated_model_text, to_toml

CABLE = Cable("upperArm_Link", (0.0, 0.0, 0.3), (0.0, -0.6, 0.0), 15.0, 0.2, 3.0)  # 3.4-9 N as the arm moves
SENSOR = SensorModel(bias=(2.0, -1.0, 8.0, 0.2, -0.1, 0.05), noise=(0.2,) * 3 + (0.02,) * 3)


@pytest.mark.parametrize("degree", [1, 2])
def test_the_basis_has_a_row_per_named_term_and_no_constant(degree):
    q = np.random.default_rng(0).uniform(-3, 3, (4, 500))
    phi = cell_basis(q, degree)
    assert phi.shape == (len(term_labels(("a", "b", "c", "d"), degree)), 500)
    # no combination of the terms is a constant: that is the sensor bias's
    x, *_ = np.linalg.lstsq(phi.T, np.ones(500), rcond=None)
    assert np.linalg.norm(phi.T @ x - 1.0) > 1.0


def test_a_cell_term_is_written_in_the_model_file_read_back_and_added_to_the_gravity_part(tmp_path):
    model = load_model(MODEL)
    coef = np.random.default_rng(1).normal(size=(6, 2 * model.n_joints))
    cell = CellTerm(tuple(range(model.n_joints)), 1, frozen(coef), {"rms_with": [0.2] * 6})
    import jsonschema
    from conftest import ROOT

    doc = model_to_dict(dataclasses.replace(model, cell=cell))
    jsonschema.validate(doc, json.loads((ROOT / "schemas" / "model.schema.json").read_text()))
    path = tmp_path / "with_cell.toml"
    path.write_text(to_toml(doc))
    read = load_model(path)
    assert read.cell is not None and np.array_equal(read.cell.coefficients, coef)
    assert read.cell.fitted["rms_with"] == [0.2] * 6
    q, dq, ddq = (np.ascontiguousarray(x.T) for x in random_states(model, 50, seed=2))
    g0, i0 = predict(model, q, dq, ddq, CompensationOptions())
    g1, i1 = predict(read, q, dq, ddq, CompensationOptions())
    np.testing.assert_allclose(g1 - g0, coef @ cell_basis(q, 1), atol=1e-9)
    np.testing.assert_allclose(i1, i0, atol=1e-12)


def test_a_cell_table_that_names_no_joint_of_the_model_is_refused(tmp_path):
    from ftcollide.base.errors import ModelError

    doc = model_to_dict(load_model(MODEL))
    doc["cell"] = {"joints": ["elbow"], "degree": 1, **{a: [0.0, 0.0] for a in ("fx", "fy", "fz", "mx", "my", "mz")}}
    path = tmp_path / "bad.toml"
    path.write_text(to_toml(doc))
    with pytest.raises(ModelError, match="cell joints"):
        load_model(path)


def test_the_pose_check_names_an_axis_whose_residual_follows_the_joints_and_is_quiet_on_noise():
    rng = np.random.default_rng(3)
    q = rng.uniform(-2, 2, (6, 20_000))
    noise = rng.normal(size=(6, 20_000)) * np.array([0.2, 0.2, 0.2, 0.02, 0.02, 0.02])[:, None]
    quiet, pulled = PoseFit(), PoseFit()
    quiet.add(q, noise)
    cable = noise.copy()
    cable[1] += 4.0 * np.cos(q[0]) + 2.0 * np.sin(q[1])
    pulled.add(q, cable)
    assert quiet.warning(False) is None
    said = pulled.warning(False)
    assert said is not None and "fy" in said and "fx" not in said and "collide calibrate" in said


@pytest.fixture(scope="module")
def cabled_cell(tmp_path_factory):
    """A cabled AUBO-i5: 120 s of contact-free excitation to commission on, and 40 s of other motion with pushes."""
    from ftcollide.sim.campaigns import joint_sines

    model = load_model(MODEL)
    tmp = tmp_path_factory.mktemp("cell")
    t = np.arange(120_000) / 1000.0
    q, dq, ddq, _ = fourier_excitation(model, t, harmonics=5, base_hz=0.1, candidates=3, seed=3, amplitude=1.0)
    rec = simulate(model, t, q, dq, ddq, [], SENSOR, np.random.default_rng(1), cables=(CABLE,), with_dq=False)
    commission = write_log(tmp / "commission.parquet", rec.columns)
    t = np.arange(40_000) / 1000.0
    q, dq, ddq = joint_sines(model, t, seed=5, amplitude=0.5)
    pushes = pushes_in_motion(model, q, 6, 4.0, 6.0)
    rec = simulate(model, t, q, dq, ddq, pushes, SENSOR, np.random.default_rng(3), cables=(CABLE,), with_dq=False)
    log = write_log(tmp / "pushes.parquet", rec.columns)
    truth = tmp / "truth.csv"
    pd.DataFrame(rec.truth).to_csv(truth, index=False)
    cal = calibrate_logs(model, [commission], CalibrationOptions())
    fitted = tmp / "calibrated.toml"
    fitted.write_text(calibrated_model_text(cal, model, [str(commission)]))
    return model, cal, load_model(fitted), log, truth, len(pushes)


@pytest.mark.slow
def test_commissioning_on_a_cabled_cell_fits_a_cell_term_that_holds_on_other_motion(cabled_cell, tmp_path):
    from ftcollide.run import run_pipeline

    nominal, cal, fitted, log, truth, n = cabled_cell
    assert fitted.cell is not None and any("cell term" in note for note in cal.notes)
    assert np.all(cal.rms_after <= 1.1 * np.array(SENSOR.noise))  # the fit holds the cable to the noise
    for model, out in ((nominal, tmp_path / "nominal"), (fitted, tmp_path / "fitted")):
        run_pipeline(log, model, out, truth=truth)
    without = json.loads((tmp_path / "nominal" / "summary.json").read_text())
    with_cell = json.loads((tmp_path / "fitted" / "summary.json").read_text())
    assert without["false_alarms"] > 0  # the cable alone raises alarms
    assert with_cell["false_alarms"] == 0 and with_cell["recall"] == 1.0
    assert with_cell["distance_error_m"]["median"] <= 0.005


@pytest.mark.slow
def test_a_run_without_a_cell_term_on_a_cabled_cell_says_so_and_names_calibrate(cabled_cell):
    nominal, _, fitted, log, _, _ = cabled_cell
    said = [w for w in compensate_log(log, nominal).warnings if "follows the robot's pose" in w]
    assert said and "collide calibrate" in said[0]
    assert not [w for w in compensate_log(log, fitted).warnings if "follows the robot's pose" in w]


@pytest.mark.slow
def test_a_rigid_arm_gets_no_cell_term_from_auto(model):
    from simlog import heavy_fast_recording

    heavy, rec = heavy_fast_recording(model)
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        log = write_log(Path(tmp) / "heavy.parquet", rec.columns)
        cal = calibrate_logs(model, [log], CalibrationOptions())
    assert cal.model.cell is None and any("no cell term" in note for note in cal.notes)


def test_an_axis_both_checks_would_name_is_named_by_the_one_that_explains_it():
    from ftcollide.stages.compensate.checks import ScaleFit, pose_and_scale_warnings

    rng = np.random.default_rng(4)
    n = 40_000
    q = np.cumsum(rng.normal(size=(6, n)) * 0.01, axis=1)  # a pose wandering over radians
    motion = np.sin(np.linspace(0, 60, n))
    noise = rng.normal(size=(6, n)) * np.array([0.2, 0.2, 0.2, 0.02, 0.02, 0.02])[:, None]

    def checks(fz_model, fz_residual):
        model_wrench = np.zeros((6, n))
        model_wrench[2] = fz_model
        residual = noise.copy()
        residual[2] += fz_residual
        scales, poses = ScaleFit(), PoseFit()
        scales.add(model_wrench, np.zeros_like(model_wrench), residual)
        poses.add(q, residual)
        assert 2 in scales.off_axes() and 2 in poses.axes()  # both would name fz
        return pose_and_scale_warnings(scales, poses, False)

    own = 2.0 * motion + 5.0 * np.cos(q[1])  # the model's own wrench, mostly pose-borne
    scale_said, pose_said = checks(own, -2.0 * own)  # fz read with the opposite sign
    assert scale_said is not None and "fz" in scale_said and pose_said is None
    cable = 40.0 * np.cos(q[1]) + 3.0 * np.sin(q[0])  # a pull the pose sets, not the motion
    scale_said, pose_said = checks(own, cable)
    assert pose_said is not None and "fz" in pose_said and scale_said is None
