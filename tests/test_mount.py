"""A sensor mount with a mode: a run says the residual rings and at what; stated in the model, it is taken out."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
from conftest import DEMO, MODEL
from simlog import pushes_in_motion, write_log

from ftcollide.base.errors import ModelError
from ftcollide.robot.load import load_model
from ftcollide.robot.modelfile import model_to_dict
from ftcollide.robot.mount import MountMode
from ftcollide.stages.compensate import CompensationOptions, compensate_log
from ftcollide.stages.identify import to_toml

SENSOR = dict(bias=(2.0, -1.0, 8.0, 0.2, -0.1, 0.05), noise=(0.2,) * 3 + (0.02,) * 3)


@pytest.fixture(scope="module")
def ringing_cell(tmp_path_factory):
    """30 s of joint sines on an AUBO-i5 whose mount rings at 18 Hz (damping 0.05), 8 pushes of 25-60 N."""
    from ftcollide.sim.campaigns import joint_sines
    from ftcollide.sim.simulate import SensorModel, simulate

    model = load_model(MODEL)
    tmp = tmp_path_factory.mktemp("mount")
    t = np.arange(30_000) / 1000.0
    q, dq, ddq = joint_sines(model, t, seed=5, amplitude=0.5)
    pushes = pushes_in_motion(model, q, 8, 2.0, 3.4)
    rec = simulate(model, t, q, dq, ddq, pushes, SensorModel(**SENSOR, resonance_hz=18.0), np.random.default_rng(3),
                   with_dq=False)
    log = write_log(tmp / "pushes.parquet", rec.columns)
    truth = tmp / "truth.csv"
    pd.DataFrame(rec.truth).to_csv(truth, index=False)
    return model, log, truth, len(pushes)


@pytest.mark.slow
def test_a_ringing_mount_is_said_with_its_mode_and_taken_out_once_the_model_states_it(ringing_cell, tmp_path):
    from ftcollide.run import run_pipeline

    model, log, truth, n = ringing_cell
    assert n >= 6
    first = run_pipeline(log, model, tmp_path / "first", truth=truth)
    said = first.report["summary"]["mount_ringing"]
    assert abs(said["frequency_hz"] - 18.0) < 0.5 and 0.03 <= said["damping"] <= 0.08
    assert any("[sensor] mode" in w for w in first.compensation.warnings)
    stated = model.with_sensor(dataclasses.replace(model.sensor, mode=MountMode(said["frequency_hz"],
                                                                                said["damping"])))
    second = run_pipeline(log, stated, tmp_path / "second", truth=truth)
    before = first.report["summary"]["distance_error_m"]["median"]
    after = second.report["summary"]["distance_error_m"]["median"]
    assert second.report["summary"]["recall"] == 1.0 and second.report["summary"]["false_alarms"] == 0
    assert after < 0.5 * before, (before, after)
    assert "mount_ringing" not in second.report["summary"]
    assert any("mount's mode" in note for note in second.compensation.notes)


@pytest.mark.slow
def test_a_rigid_mount_is_not_said_to_ring(model, tmp_path):
    from ftcollide.run import run_pipeline

    report = run_pipeline(DEMO, model, tmp_path / "demo").report
    assert len(report["events"]) == 4 and "mount_ringing" not in report["summary"]


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_a_reading_taken_back_through_the_mode_has_the_same_bits_for_any_chunking(model, backend):
    stated = model.with_sensor(dataclasses.replace(model.sensor, mode=MountMode(18.0, 0.05)))
    options = CompensationOptions(backend=backend)
    runs = [compensate_log(DEMO, stated, options, keep=True, chunk_rows=rows).residual for rows in (997, 1 << 17)]
    plain = compensate_log(DEMO, model, options, keep=True).residual
    for axis in ("fx", "fy", "fz", "mx", "my", "mz"):
        np.testing.assert_array_equal(runs[0][axis], runs[1][axis])
        assert not np.array_equal(runs[1][axis], plain[axis])  # the mode is taken out, not ignored


def test_the_mode_is_written_in_the_model_file_and_read_back(model, tmp_path):
    stated = model.with_sensor(dataclasses.replace(model.sensor, mode=MountMode(18.0, 0.05, {"found_on": "taps"})))
    doc = model_to_dict(stated)
    assert doc["sensor"]["mode"] == {"frequency_hz": 18.0, "damping": 0.05, "fitted": {"found_on": "taps"}}
    (tmp_path / "m.toml").write_text(to_toml(doc))
    back = load_model(tmp_path / "m.toml")
    assert back.sensor.mode == MountMode(18.0, 0.05) and back.sensor.mode.fitted == {"found_on": "taps"}
    doc["sensor"]["mode"] = {"frequency_hz": 18.0, "damping": -0.05}
    (tmp_path / "bad.toml").write_text(to_toml(doc))
    with pytest.raises(ModelError, match="sensor mode damping: a positive number"):
        load_model(tmp_path / "bad.toml")


def test_the_inverse_of_the_mode_undoes_the_simulated_mount():
    """The reading through ω²/(s² + 2ζωs + ω²), read back by r + (2ζ/ω) ṙ + r̈/ω², is the wrench again."""
    from ftcollide.sim.simulate import mount_resonance
    from ftcollide.stages.derivatives import DerivativeOptions, savgol_derivatives

    t = np.arange(6000) / 1000.0
    pulse = np.where((t > 2.0) & (t < 2.3), np.sin(np.pi * (t - 2.0) / 0.3) ** 2, 0.0)  # a push of 0.3 s
    wrench = pulse[:, None] * 40.0 * np.arange(1, 7)
    ringing = mount_resonance(wrench, t, 18.0, 0.05)
    d1, d2 = savgol_derivatives(t, ringing, DerivativeOptions(0.021, 3))
    c1, c2 = MountMode(18.0, 0.05).inverse
    back = ringing + c1 * d1 + c2 * d2
    inner = slice(100, -100)
    assert np.abs(ringing - wrench)[inner].max() > 5.0  # a smooth 240 N push rings the mount by 8 N
    assert np.abs(back - wrench)[inner].max() < 0.1 * np.abs(ringing - wrench)[inner].max()  # 17 times less
