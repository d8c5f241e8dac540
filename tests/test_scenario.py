"""`collide simulate`: scenario files, both engines, the MCAP it writes read by an independent decoder."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import MODEL, ROOT
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from typer.testing import CliRunner

from ftcollide.cli.main import app
from ftcollide.errors import InputError
from ftcollide.sim.scenario import load_scenario, run_scenario

SCENARIO = ROOT / "samples" / "scenarios" / "pushes.toml"


def test_the_kane_and_mujoco_engines_agree_without_noise(tmp_path):
    text = SCENARIO.read_text()
    text = text.replace("noise = [0.2, 0.2, 0.2, 0.02, 0.02, 0.02]", "noise = [0, 0, 0, 0, 0, 0]")
    text = text.replace("resolution = [0.6, 0.6, 1.2, 0.06, 0.06, 0.06]", "resolution = [0, 0, 0, 0, 0, 0]")
    path = tmp_path / "quiet.toml"
    path.write_text(text.replace('"../models/aubo_i5.toml"', f'"{MODEL}"'))
    sc = load_scenario(path)
    mj = run_scenario(sc, "mujoco")
    kane = run_scenario(sc, "kane")
    a = np.stack([mj.columns[c] for c in ("fx", "fy", "fz", "mx", "my", "mz")])
    b = np.stack([kane.columns[c] for c in ("fx", "fy", "fz", "mx", "my", "mz")])
    assert np.abs(a - b).max() <= 1e-6 * np.abs(a).max()
    for x, y in zip(mj.truth, kane.truth, strict=True):
        assert np.allclose([x["x"], x["y"], x["z"]], [y["x"], y["y"], y["z"]], atol=1e-9)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    result = CliRunner().invoke(app, ["simulate", str(SCENARIO), "--out", str(out)])
    assert result.exit_code == 0, result.stderr
    return out


@pytest.mark.slow
def test_the_mcap_it_writes_decodes_with_mcap_ros2_support(simulated):
    counts = {}
    with open(simulated / "log.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/joint_states" and counts[channel.topic] == 1:
                assert list(decoded.name)[0] == "shoulder_joint" and len(decoded.position) == 6
            if channel.topic == "/wrench" and counts[channel.topic] == 1:
                first_fz = decoded.wrench.force.z
    assert counts == {"/joint_states": 2500, "/wrench": 10_000}
    import pyarrow.parquet as pq

    assert first_fz == pq.read_table(simulated / "log.parquet").column("fz")[0].as_py()


@pytest.mark.slow
def test_the_simulated_recording_runs_through_the_pipeline(simulated, tmp_path):
    result = CliRunner().invoke(app, ["run", str(simulated / "log.mcap"), "-m", str(MODEL), "--truth",
                                      str(simulated / "truth.csv"), "--out", str(tmp_path / "out"), "--no-mcap"])
    assert result.exit_code == 0, result.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["matched"] == 3 and summary["false_alarms"] == 0 and summary["link_accuracy"] == 1.0
    assert summary["distance_error_m"]["max"] < 0.01


@pytest.mark.parametrize("change, words", [
    (('link = "wrist1_Link"', 'link = "elbow"'), "a link of the model"),
    (('profile = "ramp"', 'profile = "wobble"'), "one of step, half-sine, ramp, cut"),
    (("t_end = 6.4", "t_end = 16.4"), "t_end <= duration_s"),
    (('kind = "sines"', 'kind = "dance"'), "one of sines, static, excitation, rectangle"),
    (('kind = "sines"\namplitude = 0.5\nspeed = 0.6', 'kind = "rectangle"\nspeed = "warp"'),
     "one of fast, medium, slow"),
    (('kind = "sines"\namplitude = 0.5\nspeed = 0.6', 'kind = "rectangle"\nsize_m = [2.0, 3.0]'),
     "a rectangle the arm can reach"),
])
@pytest.mark.slow
def test_bad_scenarios_name_the_field(tmp_path, change, words):
    path = tmp_path / "bad.toml"
    path.write_text(SCENARIO.read_text().replace(*change).replace('"../models/aubo_i5.toml"', f'"{MODEL}"'))
    with pytest.raises(InputError, match=words):
        run_scenario(load_scenario(path), "kane")


def test_a_rectangle_scenario_drives_the_end_point_around_the_rectangle():
    from ftcollide.robot.kinematics import forward_kinematics
    from ftcollide.sim.scenario import motion

    sc = load_scenario(ROOT / "samples" / "scenarios" / "rectangle.toml")
    assert sc.motion["speed"] == "fast" and sc.sensor.latency_s == 0.001
    t = np.arange(9000) / 1000.0
    q, dq, ddq = motion(sc, t)
    _, o = forward_kinematics(sc.model, q)
    end = o[:, -1] - o[0, -1]
    assert np.allclose(end[[2000, 4000, 6000, 8999]], [[-0.2, 0, 0], [-0.2, 0.3, 0], [0, 0.3, 0], [0, 0, 0]],
                       atol=1e-9)
    # q̇ and q̈ are the exact derivatives of q (central differences agree to their own O(h²) error)
    assert np.abs(np.gradient(q, t, axis=0) - dq)[2:-2].max() < 1e-4
    assert np.abs(np.gradient(dq, t, axis=0) - ddq)[2:-2].max() < 0.05 * np.abs(ddq).max()


def test_the_sensor_model_delays_saturates_and_quantizes():
    from ftcollide.sim.simulate import SensorModel

    t = np.arange(1000) / 1000.0
    wrench = np.outer(np.sin(2 * np.pi * t), [100.0, 50.0, 3000.0, 5.0, 1.0, 250.0])
    sensor = SensorModel(resolution=(0.6, 0.6, 1.2, 0.06, 0.06, 0.06), full_scale=(2000, 2000, 2000, 200, 200, 200),
                         latency_s=0.003)
    reading = sensor.read(wrench, np.random.default_rng(0), t)
    np.testing.assert_allclose(reading[3:, 0], wrench[:-3, 0], atol=0.3)  # three samples late, within a step
    assert np.abs(reading[:, 2]).max() == 2000.0 and np.abs(reading[:, 5]).max() == 200.0  # saturated
    assert np.allclose(reading[:, 0] / 0.6, np.round(reading[:, 0] / 0.6))


def test_a_scenario_takes_full_scale_resolution_latency_and_encoder_noise(tmp_path):
    path = tmp_path / "s.toml"
    text = SCENARIO.read_text().replace('"../models/aubo_i5.toml"', f'"{MODEL}"')
    text = text.replace("resolution = [0.6, 0.6, 1.2, 0.06, 0.06, 0.06]",
                        "full_scale = [2000, 2000, 4000, 200, 200, 200]\nresolution_fs = 0.0003\nlatency_s = 0.002")
    text = text.replace("bits = 19", "bits = 19\nnoise = 1e-4")
    path.write_text(text)
    sc = load_scenario(path)
    np.testing.assert_allclose(sc.sensor.resolution, [0.6, 0.6, 1.2, 0.06, 0.06, 0.06])
    assert sc.sensor.latency_s == 0.002 and sc.encoder_noise == 1e-4
    rec = run_scenario(sc, "kane")
    q_true = run_scenario(load_scenario(SCENARIO), "kane").columns["q1"]  # the same motion, 19 bits, no noise
    spread = np.std(rec.columns["q1"] - q_true)
    assert 5e-5 < spread < 2e-4


def test_without_mujoco_simulate_is_one_line_naming_the_extra_and_the_other_engine(tmp_path, monkeypatch):
    import sys

    from ftcollide.sim import mujoco_engine

    monkeypatch.setattr(mujoco_engine, "mujoco", None)  # as if the sim extra were not installed
    monkeypatch.setitem(sys.modules, "mujoco", None)
    result = CliRunner().invoke(app, ["simulate", str(ROOT / "samples" / "scenarios" / "pushes.toml"),
                                      "--out", str(tmp_path / "sim")])
    assert result.exit_code == 2 and "Traceback" not in result.output
    [line] = result.stderr.strip().splitlines()
    assert "pip install 'ftcollide[sim]'" in line and "--engine kane" in line
    assert not (tmp_path / "sim").exists()
