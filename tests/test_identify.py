"""Parameter identification: regressor, identifiability, calibration on MuJoCo data with wrong nominal masses."""

from __future__ import annotations

import dataclasses

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from conftest import MODEL, random_states, rel_err

from ftcollide.robot.dynamics import base_wrench
from ftcollide.robot.load import load_model
from ftcollide.robot.model import frozen
from ftcollide.robot.modelfile import load_model_file
from ftcollide.run import RunOptions
from ftcollide.sim.simulate import Contact, SensorModel, fourier_excitation, simulate, sine_motion, surface_point
from ftcollide.stages.compensate import compensate_log
from ftcollide.stages.identify import (
    CalibrationOptions,
    calibrate_logs,
    calibrated_model_text,
    identifiable,
    nominal_parameters,
    regressor,
)

pytestmark = pytest.mark.slow  # simulations, calibrations, subprocesses: `make check` leaves them out

NOISE = (0.2, 0.2, 0.2, 0.02, 0.02, 0.02)
AXES = ("fx", "fy", "fz", "mx", "my", "mz")


@pytest.mark.parametrize("name", ["aubo", "branchy"])
def test_regressor_times_nominal_parameters_is_the_dynamics(name, request):
    model = request.getfixturevalue(name)
    q, dq, ddq = random_states(model, 300, seed=21)
    w = regressor(model, q, dq, ddq) @ nominal_parameters(model)
    assert rel_err(w, base_wrench(model, q, dq, ddq)) <= 1e-12


def test_one_vertical_link_on_a_base_has_the_identifiable_set_worked_out_by_hand(tmp_path):
    """Base + one link turning about a vertical axis through B's origin.

    By hand: the constant terms fold into the bias (m0 + m1 with bias_fz, the base's
    h_x, h_y with bias_my, bias_mx); the link shows h_x, h_y (it turns) and I_xz, I_yz,
    I_zz (its axis is z). Unseen: the base's h_z and inertia, the link's h_z, I_xx,
    I_xy, I_yy. Rank: 3 bias groups + 3 lone biases + 2 + 3 = 11.
    """
    path = tmp_path / "one.json"
    path.write_text('{"links": [{"name": "base", "mass": 2.0, "com": [0.01, 0.02, 0.03], '
                    '"inertia": [0.01, 0, 0, 0.01, 0, 0.01]}, {"name": "arm", "mass": 1.0, "com": [0.2, 0.01, 0.05], '
                    '"inertia": [0.002, 0.0001, 0.0002, 0.02, 0.0003, 0.02]}], "joints": [{"name": "j", '
                    '"parent": "base", "child": "arm", "xyz": [0, 0, 0.1], "axis": [0, 0, 1]}]}')
    model = load_model_file(path)
    rng = np.random.default_rng(0)
    q = rng.uniform(-3, 3, (400, 1))
    idf = identifiable(model, q, rng.uniform(-2, 2, (400, 1)), rng.uniform(-5, 5, (400, 1)))
    assert idf.rank == 11
    expected = {"base.mcz", "base.Ixx", "base.Ixy", "base.Ixz", "base.Iyy", "base.Iyz", "base.Izz",
                "arm.mcz", "arm.Ixx", "arm.Ixy", "arm.Iyy"}
    assert set(idf.unidentifiable) == expected


@pytest.fixture(scope="module")
def heavy_robot():
    """The 'real' arm: 2.4x the nominal masses and inertias, centres of mass shifted by up to 2 cm."""
    nominal = load_model(MODEL)
    rng = np.random.default_rng(0)
    bodies = [dataclasses.replace(b, mass=2.4 * b.mass, com=frozen(np.asarray(b.com) + rng.uniform(-0.02, 0.02, 3)),
                                  inertia=frozen(2.4 * np.asarray(b.inertia))) for b in nominal.bodies]
    return nominal, dataclasses.replace(nominal, base=bodies[0], links=tuple(bodies[1:]))


def _log(path, model, t, q, dq, ddq, rng, contacts=()):
    sensor = SensorModel(bias=(3.0, -2.0, 10.0, 0.3, -0.2, 0.1), noise=NOISE)
    rec = simulate(model, t, q, dq, ddq, list(contacts), sensor, rng)
    pq.write_table(pa.table(rec.columns), path)
    return path


def _rms(path, model):
    r = compensate_log(path, model, keep=True).residual
    res = np.stack([r[c] for c in AXES])[:, 1000:]
    return np.sqrt((res**2).mean(axis=1))


@pytest.fixture(scope="module")
def calibrated(heavy_robot, tmp_path_factory):
    """Calibrate once on an excitation log with a stray contact in it; the file as written."""
    nominal, real = heavy_robot
    tmp = tmp_path_factory.mktemp("cal")
    rng = np.random.default_rng(1)
    t = np.arange(60_000) / 1000.0
    q, dq, ddq, _ = fourier_excitation(nominal, t, harmonics=5, candidates=10, amplitude=1.2)
    point, inward = surface_point(nominal, "foreArm_Link", 0, 1.0, 0.5)
    stray = Contact("stray", "foreArm_Link", tuple(point), tuple(inward), 40.0, 30.0, 31.0)
    fit_log = _log(tmp / "excite.parquet", real, t, q, dq, ddq, rng, [stray])
    cal = calibrate_logs(nominal, [fit_log], CalibrationOptions())
    out = tmp / "calibrated.toml"
    out.write_text(calibrated_model_text(cal, nominal, [str(fit_log)]))
    return cal, load_model(out)


def test_calibration_on_one_log_brings_another_logs_residual_to_the_sensor_noise(heavy_robot, calibrated, tmp_path):
    nominal, real = heavy_robot
    cal, model = calibrated
    assert cal.outliers >= 150  # most of the stray contact's 200 samples (stride 5): it did not poison the fit
    t2 = np.arange(15_000) / 1000.0
    q2, dq2, ddq2 = sine_motion(t2, nominal.n_joints, speed=1.0, rest_s=0.6)
    held = _log(tmp_path / "held.parquet", real, t2, q2, dq2, ddq2, np.random.default_rng(4))
    rms = _rms(held, model)
    assert np.all(rms <= 2.0 * np.asarray(NOISE)), rms
    assert np.all(_rms(held, nominal)[:3] > 4 * np.asarray(NOISE[:3]))  # the nominal model is visibly wrong
    np.testing.assert_allclose(cal.bias[[0, 1, 5]], [3.0, -2.0, 0.1], atol=0.02)


def test_localization_with_the_calibrated_model_is_as_good_as_with_the_true_one(heavy_robot, calibrated, tmp_path):
    from ftcollide.run import locate_input
    from ftcollide.stages.locate import LocateOptions

    nominal, real = heavy_robot
    _, model = calibrated
    t = np.arange(8000) / 1000.0
    q, dq, ddq = sine_motion(t, nominal.n_joints, speed=0.5, rest_s=0.8)
    pushes = []
    for k, (link, ang) in enumerate([("upperArm_Link", 0.3), ("foreArm_Link", 2.0), ("shoulder_Link", -1.0)]):
        point, inward = surface_point(nominal, link, 0, ang, 0.6)
        pushes.append(Contact(f"c{k}", link, tuple(point), tuple(inward), 30.0, 2.0 + 2 * k, 2.4 + 2 * k))
    log = _log(tmp_path / "pushes.parquet", real, t, q, dq, ddq, np.random.default_rng(5), pushes)
    truth = simulate(real, t, q, dq, ddq, pushes).truth

    def errors(m):
        report, *_ = locate_input(log, m, RunOptions(locate=LocateOptions(draws=0)))
        assert len(report["events"]) == 3
        out = []
        for e, tr in zip(report["events"], truth, strict=True):
            assert e["link"] == tr["link"]
            out.append(np.linalg.norm(np.array(e["point_link"]) - [tr["x_link"], tr["y_link"], tr["z_link"]]))
        return np.array(out)

    assert np.all(errors(model) <= errors(real) + 1e-3)


def test_calibrated_model_file_round_trips(heavy_robot, tmp_path):
    nominal, real = heavy_robot
    rng = np.random.default_rng(2)
    t = np.arange(20_000) / 1000.0
    q, dq, ddq, _ = fourier_excitation(nominal, t, candidates=3)
    log = _log(tmp_path / "x.parquet", real, t, q, dq, ddq, rng)
    cal = calibrate_logs(nominal, [log])
    out = tmp_path / "c.toml"
    out.write_text(calibrated_model_text(cal, nominal, [str(log)]))
    text = out.read_text()
    assert text.startswith("# Calibrated by `collide calibrate`") and "fitted on:" in text
    again = load_model(out)
    qs, dqs, ddqs = random_states(nominal, 50, seed=3)
    assert rel_err(base_wrench(again, qs, dqs, ddqs), base_wrench(cal.model, qs, dqs, ddqs)) <= 1e-9


def test_calibration_can_fit_the_sensor_mount_with_the_inertial_parameters(heavy_robot, tmp_path):
    from ftcollide.robot.model import SensorMount

    nominal, real = heavy_robot  # the real arm's sensor sits 25.5 mm below B, as its model file says
    assert real.sensor.T_B_S[2, 3] == pytest.approx(-0.0255)
    t = np.arange(30_000) / 1000.0
    q, dq, ddq, _ = fourier_excitation(nominal, t, harmonics=5, candidates=6, amplitude=1.2)
    log = _log(tmp_path / "excite.parquet", real, t, q, dq, ddq, np.random.default_rng(2))
    unmounted = nominal.with_sensor(SensorMount())  # S = B assumed
    plain = calibrate_logs(unmounted, [log], CalibrationOptions())
    mounted = calibrate_logs(unmounted, [log], CalibrationOptions(), fit_mount=True)
    np.testing.assert_allclose(mounted.model.sensor.T_B_S[:3, 3], [0.0, 0.0, -0.0255], atol=0.005)
    assert any("sensor mount fitted" in n for n in mounted.notes)
    assert np.all(mounted.rms_after[3:] <= plain.rms_after[3:] * 1.001)  # the moments fit better, or as well
