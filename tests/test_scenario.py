"""`collide simulate`: scenario files, both engines, the MCAP it writes read by an independent decoder."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import MODEL, ROOT
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from typer.testing import CliRunner

from ftcollide.base.errors import InputError
from ftcollide.cli.main import app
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
    # saturated, then quantized: within half a step of the range, on a step (199.98 for 200 in steps of 0.06)
    assert abs(np.abs(reading[:, 2]).max() - 2000.0) <= 0.6 and abs(np.abs(reading[:, 5]).max() - 200.0) <= 0.03
    assert np.abs(reading[:, 5]).max() == pytest.approx(199.98)
    for k, step in ((0, 0.6), (2, 1.2), (5, 0.06)):
        assert np.allclose(reading[:, k] / step, np.round(reading[:, k] / step))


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


def _scenario(tmp_path, body: str, model=MODEL, name: str = "s.toml"):
    path = tmp_path / name
    path.write_text(f'model = "{model}"\nduration_s = 3.0\nrate_hz = 1000.0\nseed = 3\n' + body)
    return load_scenario(path)


QUIET_SINES = '[motion]\nkind = "sines"\namplitude = 0.4\nspeed = 0.8\nrest_s = 0.5\n'


def test_a_cable_adds_its_pull_at_the_base_and_the_kane_engine_refuses_it(tmp_path):
    from ftcollide.robot.kinematics import forward_kinematics

    cable = ('[[cables]]\nlink = "upperArm_Link"\npoint = [0.0, 0.0, 0.3]\nanchor = [0.0, -0.6, 0.0]\n'
             'stiffness_n_m = 15.0\nrest_length_m = 0.2\npreload_n = 3.0\n')
    bare, cabled = _scenario(tmp_path, QUIET_SINES), _scenario(tmp_path, QUIET_SINES + cable, name="c.toml")
    a, b = run_scenario(bare), run_scenario(cabled)
    extra = np.stack([b.columns[c] - a.columns[c] for c in ("fx", "fy", "fz", "mx", "my", "mz")], axis=1)
    # the pull, computed here from the geometry alone: tension along the cable, its moment about B's origin
    t = a.columns["t"]
    from ftcollide.sim.scenario import motion

    q, _, _ = motion(cabled, t)
    m = cabled.model
    R, o = forward_kinematics(m, q)
    body, T = m.frames["upperArm_Link"]
    p = np.einsum("nij,j->ni", R[:, body], np.asarray(T)[:3, :3] @ [0.0, 0.0, 0.3] + np.asarray(T)[:3, 3]) + o[:, body]
    d = np.array([0.0, -0.6, 0.0]) - p
    length = np.linalg.norm(d, axis=1, keepdims=True)
    f = d / length * (3.0 + 15.0 * (length - 0.2))
    from ftcollide.robot.dynamics import to_sensor_frame

    np.testing.assert_allclose(extra, to_sensor_frame(m, np.hstack([f, np.cross(p, f)])), atol=1e-6)  # read in S
    with pytest.raises(InputError, match="mujoco"):
        run_scenario(cabled, "kane")


def test_hum_and_a_mount_resonance_are_what_the_scenario_says():
    from ftcollide.sim.simulate import SensorModel

    t = np.arange(4000) / 1000.0
    rng = np.random.default_rng(0)
    hum = SensorModel(hum=(0.3, 0, 0, 0, 0, 0), hum_hz=50.0).read(np.zeros((t.size, 6)), rng, t)
    spectrum = np.abs(np.fft.rfft(hum[:, 0]))
    assert np.fft.rfftfreq(t.size, 1e-3)[np.argmax(spectrum)] == pytest.approx(50.0)
    assert np.ptp(hum[:, 0]) == pytest.approx(0.6, rel=0.01) and not hum[:, 1:].any()
    step = np.zeros((t.size, 6))
    step[1000:, 2] = 10.0
    rung = SensorModel(resonance_hz=18.0, resonance_damping=0.05).read(step, rng, t)[:, 2]
    assert rung[3900:].mean() == pytest.approx(10.0, abs=0.05)  # unit gain at rest
    assert rung.max() > 18.0  # lightly damped: overshoot near 1 + exp(-πζ/√(1-ζ²)) ≈ 1.85
    crossings = np.flatnonzero(np.diff(np.sign(rung[1000:2000] - 10.0)) > 0)
    assert 1000.0 / np.median(np.diff(crossings)) == pytest.approx(18.0, rel=0.03)


def test_stream_drops_gaps_and_jitter_reach_the_mcap_and_the_tables(tmp_path):
    import pyarrow.parquet as pq

    from ftcollide.sim.scenario import write_recording

    sc = _scenario(tmp_path, QUIET_SINES + "[encoders]\nrate_hz = 500.0\nlatency_s = 0.004\n"
                   "[streams]\njitter_s = 0.0002\ndrop = 0.05\ngaps = [[1.0, 0.03]]\n")
    rec = run_scenario(sc)
    write_recording(tmp_path / "out", sc, rec)
    counts: dict[str, int] = {}
    stamps = []
    with open(tmp_path / "out" / "log.mcap", "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/wrench":
                stamps.append(message.log_time * 1e-9)
    assert counts["/joint_states"] == 1500
    assert 3000 * 0.93 - 30 < counts["/wrench"] < 3000 * 0.97 - 30
    stamps = np.array(stamps)
    assert not np.any((stamps > 1.0005) & (stamps < 1.0295))  # the burst is gone
    assert 0.1e-3 < np.std(np.diff(stamps) - np.round(np.diff(stamps), 3)) < 0.5e-3  # jittered
    table = pq.read_table(tmp_path / "out" / "log.parquet")
    assert table.num_rows == counts["/wrench"]
    # the joints lag: q logged at t is the motion at t - 4 ms
    from ftcollide.sim.scenario import motion

    t = np.arange(3000) / 1000.0
    q_true, _, _ = motion(sc, t - 0.004)
    np.testing.assert_allclose(rec.columns["q1"][1000:], q_true[1000:, 0], atol=1e-12)


def test_contacts_may_overlap_and_each_keeps_its_own_truth(tmp_path):
    one = ('[[contacts]]\nid = "a"\nlink = "upperArm_Link"\nangle = 0.3\nalong = 0.6\nforce_n = 30.0\n'
           't_start = 1.0\nt_end = 2.0\n')
    two = ('[[contacts]]\nid = "b"\nlink = "foreArm_Link"\nangle = 2.0\nalong = 0.5\nforce_n = 20.0\n'
           't_start = 1.5\nt_end = 2.5\n')
    quiet = QUIET_SINES
    both = run_scenario(_scenario(tmp_path, quiet + one + two, name="ab.toml"))
    a = run_scenario(_scenario(tmp_path, quiet + one, name="a.toml"))
    b = run_scenario(_scenario(tmp_path, quiet + two, name="b.toml"))
    none = run_scenario(_scenario(tmp_path, quiet, name="n.toml"))
    axes = ("fx", "fy", "fz", "mx", "my", "mz")
    w = {k: np.stack([r.columns[c] for c in axes], axis=1) for k, r in (("ab", both), ("a", a), ("b", b), ("0", none))}
    np.testing.assert_allclose(w["ab"] - w["0"], (w["a"] - w["0"]) + (w["b"] - w["0"]), atol=1e-9)  # superposed
    assert [tr["event_id"] for tr in both.truth] == ["a", "b"]
    for tr, single in zip(both.truth, (a.truth[0], b.truth[0]), strict=True):
        assert tr["x"] == pytest.approx(single["x"]) and tr["fz"] == pytest.approx(single["fz"])


def test_a_contact_on_a_mesh_only_link_lands_where_its_line_enters_the_mesh(tmp_path):
    from conftest import UR5E_URDF

    from ftcollide.robot.kinematics import forward_kinematics
    from ftcollide.sim.mujoco_engine import MujocoRobot

    sc = _scenario(tmp_path, '[motion]\nkind = "static"\nq = [0.0, -1.2, 1.4, -0.5, 1.2, 0.0]\n'
                   '[[contacts]]\nlink = "forearm_link"\naim = [-0.2, 0.0, 0.0]\ndirection = [0.0, 0.0, -1.0]\n'
                   'force_n = 30.0\nt_start = 1.0\nt_end = 1.5\n', model=UR5E_URDF)
    c = sc.contacts[0]
    m = sc.model
    body, T = m.frames["forearm_link"]
    T = np.asarray(T)
    q = np.asarray(sc.motion["q"])
    R, o = forward_kinematics(m, q[None])
    p_b = R[0, body] @ (T[:3, :3] @ np.asarray(c.point_link) + T[:3, 3]) + o[0, body]
    d_b = R[0, body] @ (T[:3, :3] @ np.asarray(c.direction))
    hit_body, hit = MujocoRobot(m).first_hit(q, p_b, d_b, back_m=0.05)  # MuJoCo's own ray cast, just upstream
    assert hit_body == body and np.linalg.norm(hit - p_b) < 1e-6
    with pytest.raises(InputError, match="aim"):
        _scenario(tmp_path, '[[contacts]]\nlink = "forearm_link"\nsurface = 0\nforce_n = 30.0\nt_start = 1.0\n'
                  't_end = 1.5\n', model=UR5E_URDF, name="bad.toml")
