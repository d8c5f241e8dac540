"""MCAP input: ROS 2 CDR from independent writers, JSON channels, multi-rate alignment, damaged files."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import MODEL
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcaplogs import streams_from_columns, write_mcap_ros2, write_plain, write_rosbags
from simlog import write_log

from ftcollide.base.errors import CollideError, InputError
from ftcollide.io.logs import ReadOptions
from ftcollide.io.mcap import load_mcap
from ftcollide.sim.simulate import SensorModel, simulate, sine_motion
from ftcollide.stages.compensate import CompensationOptions, compensate_log

AXES = ("fx", "fy", "fz", "mx", "my", "mz")



@pytest.fixture(scope="module")
def recording(model):
    t = np.arange(3000) / 1000.0
    q, dq, ddq = sine_motion(t, model.n_joints, speed=1.0, rest_s=0.6)
    sensor = SensorModel(bias=(1.0, 2.0, 3.0, 0.1, 0.2, 0.3), noise=(0.2,) * 3 + (0.02,) * 3)
    return simulate(model, t, q, dq, ddq, [], sensor, np.random.default_rng(0))


def residual(path, model, **kw):
    r = compensate_log(path, model, keep=True, **kw).residual
    return np.stack([r[c] for c in AXES]), r["t"]


@pytest.mark.parametrize("writer", ["rosbags", "mcap_ros2", "idl_only", "no_schema"])
def test_ros2_mcap_gives_the_csv_residual_with_joint_names_in_any_order(model, recording, tmp_path, writer):
    joints, wrenches = streams_from_columns(recording.columns, model.joint_names, shuffle_seed=3)
    if writer == "rosbags":
        path = write_rosbags(tmp_path / "bag", joints, wrenches)
    elif writer == "mcap_ros2":
        path = write_mcap_ros2(tmp_path / "r.mcap", joints, wrenches)
    else:
        encoding = "ros2idl" if writer == "idl_only" else ""
        path = write_plain(tmp_path / "p.mcap", joints, wrenches, schema_encoding=encoding)
    csv = write_log(tmp_path / "same.csv", recording.columns)
    r_csv, t_csv = residual(csv, model)
    r_mcap, t_mcap = residual(path, model)
    np.testing.assert_allclose(t_mcap, t_csv, rtol=0, atol=1e-9)
    assert np.abs(r_mcap - r_csv).max() <= 1e-9 * max(1.0, np.abs(r_csv).max())


def test_250_hz_joints_are_aligned_onto_1_khz_wrench(model, recording, tmp_path):
    joints, wrenches = streams_from_columns(recording.columns, model.joint_names, joint_every=4)
    path = write_rosbags(tmp_path / "bag", joints, wrenches)
    log = load_mcap(path, model)
    assert log.joint_rate_hz == pytest.approx(250.0, rel=1e-6) and log.wrench_rate_hz == pytest.approx(1000.0, rel=1e-6)
    r_mcap, _ = residual(path, model, options=CompensationOptions(stages=("gravity", "inertia")))
    full = compensate_log(write_log(tmp_path / "ref.csv", recording.columns), model,
                          CompensationOptions(stages=("gravity", "inertia")), keep=True).residual
    dynamic = np.abs(np.stack([full[f"inertia_{c}"] for c in AXES])).max(axis=1)
    # the sensor's noise and bias stay; what alignment adds is under 1 % of the dynamic wrench
    ref = np.stack([full[c] for c in AXES])
    n = min(ref.shape[1], r_mcap.shape[1])
    assert np.all(np.abs(r_mcap[:, :n] - ref[:, :n]).max(axis=1) <= 0.01 * dynamic + 1e-9)


def test_json_channels_with_canonical_fields(model, recording, tmp_path):
    joints, wrenches = streams_from_columns(recording.columns, model.joint_names, shuffle_seed=None)
    path = write_plain(tmp_path / "j.mcap", joints, wrenches, encoding="json")
    csv = write_log(tmp_path / "same.csv", {k: v for k, v in recording.columns.items() if not k.startswith("dq")})
    r_json, _ = residual(path, model)
    r_csv, _ = residual(csv, model)
    assert np.abs(r_json - r_csv).max() <= 1e-9 * max(1.0, np.abs(r_csv).max())


def test_a_joint_dropout_is_not_interpolated_across(model, recording, tmp_path):
    joints, wrenches = streams_from_columns(recording.columns, model.joint_names, joint_every=4)
    joints = [j for j in joints if not (1.5 < j[0] < 1.8)]
    path = write_rosbags(tmp_path / "bag", joints, wrenches)
    log = load_mcap(path, model)
    assert log.gaps == [pytest.approx((1.5, 1.8))] and log.dropped > 250
    assert not np.any((log.t > 1.5) & (log.t < 1.8))
    assert any("dropout" in n for n in log.notes)


def test_a_truncated_file_keeps_the_complete_messages_and_says_so(model, recording, tmp_path):
    joints, wrenches = streams_from_columns(recording.columns, model.joint_names)
    path = write_plain(tmp_path / "whole.mcap", joints, wrenches, compression="none")
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    log = load_mcap(cut, model)
    assert 1000 < log.t.size < 3000
    assert any("truncated" in n for n in log.notes)


@pytest.mark.parametrize("case, words", [
    ("missing_joint", "JointState names including"),
    ("no_wrench", "at least 2 messages on /joint_states and on /wrench \\(found 400 and 0\\)"),
    ("duplicate_time", "distinct timestamps"),
    ("not_mcap", "MCAP magic"),
    ("empty", "the file is empty"),
    ("wrong_topic", "a topic '/nope' in the file"),
    ("unknown_schema", "a sensor_msgs/msg/JointState channel"),
    ("nan", "finite wrench values"),
    ("degrees", "pass `read.angles='deg'`"),
])
def test_bad_mcap_input_is_one_clear_error(model, recording, tmp_path, case, words):
    joints, wrenches = streams_from_columns(recording.columns, model.joint_names)
    joints, wrenches = joints[:400], wrenches[:400]
    opts = {}
    if case == "missing_joint":
        joints = [(t, names[:-1], q[:-1], None if dq is None else dq[:-1]) for t, names, q, dq in joints]
    if case == "no_wrench":
        wrenches = []
    if case == "duplicate_time":
        wrenches[10] = (wrenches[9][0], wrenches[10][1])
        opts = {"strict": True}
    if case == "nan":  # refused under --strict (dropped and said otherwise: tests/test_blank_cells.py)
        wrenches[20] = (wrenches[20][0], np.r_[np.nan, wrenches[20][1][1:]])
        opts = {"strict": True}
    if case == "degrees":
        joints = [(t, names, np.degrees(q), dq) for t, names, q, dq in joints]
    path = write_plain(tmp_path / "bad.mcap", joints, wrenches)
    if case == "unknown_schema":
        from mcap.writer import Writer

        with open(path, "wb") as fh:
            w = Writer(fh)
            w.start()
            sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
            cid = w.register_channel("/chatter", "cdr", sid)
            w.add_message(cid, log_time=1, publish_time=1, data=b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00")
            w.finish()
    if case == "not_mcap":
        path.write_bytes(b"this is not an mcap file at all" * 10)
    if case == "empty":
        path.write_bytes(b"")
    if case == "wrong_topic":
        opts = {"wrench_topic": "/nope"}
    with pytest.raises(InputError, match=words) as info:
        if case == "degrees":  # units are checked with every other log, when the chunks are read
            compensate_log(path, model, CompensationOptions(bias_window_s=0.1))
        else:
            load_mcap(path, model, **opts)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_a_message_repeating_the_stamp_before_it_is_dropped_and_said(model, recording, tmp_path):
    """A recorder whose clock ticks coarser than the messages come stamps two alike: the first is kept, as a
    table's repeated time is (refused with ``strict``: `test_bad_mcap_input_is_one_clear_error`)."""
    joints, wrenches = streams_from_columns(recording.columns, model.joint_names)
    joints, wrenches = joints[:400], wrenches[:400]
    for k in (10, 200):
        wrenches[k] = (wrenches[k - 1][0], wrenches[k][1])
    log = load_mcap(write_plain(tmp_path / "dup.mcap", joints, wrenches), model)
    assert log.t.size == 398 and np.all(np.diff(log.t) > 0)
    np.testing.assert_array_equal(log.wrench[:, 10], wrenches[11][1])  # the one after the dropped one
    said = [n for n in log.notes if "repeating the stamp" in n]
    assert len(said) == 1 and said[0].startswith("2 message(s) on /wrench") and "read.strict" in said[0]


def test_topics_are_chosen_by_option(model, recording, tmp_path):
    joints, wrenches = streams_from_columns(recording.columns, model.joint_names)
    path = write_rosbags(tmp_path / "bag", joints[:700], wrenches[:700])
    r = compensate_log(path, model, keep=True, read=ReadOptions(wrench_topic="/ft_sensor/wrench")).residual
    assert r["t"].size > 600


@pytest.fixture(scope="module")
def small_mcap(tmp_path_factory, model, recording):
    joints, wrenches = streams_from_columns(recording.columns, model.joint_names)
    path = write_plain(tmp_path_factory.mktemp("fuzz") / "small.mcap", joints[:300], wrenches[:300],
                       compression="none")
    return path.read_bytes()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzzed_mcap_raises_only_collide_errors(model, small_mcap, tmp_path, data):
    blob = bytearray(small_mcap)
    for _ in range(data.draw(st.integers(1, 8))):
        i = data.draw(st.integers(0, len(blob) - 1))
        blob[i] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        blob = blob[: data.draw(st.integers(0, len(blob)))]
    path = tmp_path / "fuzz.mcap"
    path.write_bytes(bytes(blob))
    try:
        load_mcap(path, model)
    except CollideError:
        pass


def test_separate_joint_and_wrench_files_at_their_own_rates(model, recording, tmp_path):
    cols = recording.columns
    every = 4
    joint_cols = {k: v[::every] for k, v in cols.items() if k == "t" or k.startswith(("q", "dq"))}
    wrench_cols = {k: cols[k] for k in ("t", *AXES)}
    joints = write_log(tmp_path / "joints.csv", joint_cols)
    wrench = write_log(tmp_path / "wrench.parquet", wrench_cols)
    r_split = compensate_log(joints, model, keep=True, read=ReadOptions(wrench_file=wrench)).residual
    jj, ww = streams_from_columns(cols, model.joint_names, joint_every=every, shuffle_seed=None)
    r_bag = compensate_log(write_rosbags(tmp_path / "bag", jj, ww), model, keep=True).residual
    np.testing.assert_allclose(r_split["fx"], r_bag["fx"], atol=1e-9)
    np.testing.assert_allclose(r_split["t"], r_bag["t"], atol=1e-9)
    # both files streamed in small chunks: the same residual
    r_small = compensate_log(joints, model, keep=True, chunk_rows=97, read=ReadOptions(wrench_file=wrench)).residual
    np.testing.assert_array_equal(r_small["t"], r_split["t"])
    assert np.abs(r_small["fx"] - r_split["fx"]).max() <= 1e-9


def test_joint_delay_shifts_the_joint_stamps(model, recording, tmp_path):
    cols = dict(recording.columns)
    late = {k: v for k, v in cols.items() if k == "t" or k.startswith(("q", "dq"))}
    late["t"] = late["t"] + 0.004  # joint stamps 4 ms late
    joints = write_log(tmp_path / "late.csv", late)
    wrench = write_log(tmp_path / "w.csv", {k: cols[k] for k in ("t", *AXES)})
    ref = compensate_log(write_log(tmp_path / "ref.csv", cols), model, keep=True).residual
    streams = ReadOptions(wrench_file=wrench, joint_delay_s=0.004)
    fixed = compensate_log(joints, model, keep=True, read=streams).residual
    n = fixed["t"].size
    np.testing.assert_allclose(fixed["fx"], ref["fx"][:n], atol=1e-9)


def test_inspect_lists_topics_rates_gaps_and_joint_names(model, recording, tmp_path):
    from ftcollide.io.inspect import inspect_log

    joints, wrenches = streams_from_columns(recording.columns, model.joint_names, joint_every=4)
    joints = [j for j in joints if not (1.0 < j[0] < 1.2)]
    info = inspect_log(write_rosbags(tmp_path / "bag", joints, wrenches), model)
    by_name = {s["name"]: s for s in info["streams"]}
    assert by_name["/joint_states"]["rate_hz"] == pytest.approx(250.0)
    assert by_name["/ft_sensor/wrench"]["count"] == 3000
    assert len(by_name["/joint_states"]["gaps"]) == 1
    assert sorted(by_name["/joint_states"]["joint_names"]) == sorted(model.joint_names)
    assert any("cover the model" in f for f in info["findings"])


def test_inspect_reads_messages_outside_chunks_as_it_reads_chunks(model, recording, tmp_path):
    from ftcollide.io.inspect import inspect_log

    joints, wrenches = streams_from_columns(recording.columns, model.joint_names, joint_every=4)
    infos = [inspect_log(write_plain(tmp_path / f"{kind}.mcap", joints, wrenches, chunked=kind == "chunked"), model)
             for kind in ("chunked", "loose")]
    assert infos[0]["streams"] == infos[1]["streams"]
    assert {s["name"]: s["count"] for s in infos[1]["streams"]} == {"/joint_states": 750, "/wrench": 3000}
    assert sorted(infos[1]["streams"][0]["joint_names"]) == sorted(model.joint_names)


@pytest.mark.slow
def test_collide_run_on_a_bag_from_the_command_line(model, tmp_path):
    from typer.testing import CliRunner

    from ftcollide.cli.main import app
    from ftcollide.sim.simulate import Contact, surface_point

    t = np.arange(4000) / 1000.0
    q, dq, ddq = sine_motion(t, model.n_joints, speed=0.5, rest_s=0.8)
    point, inward = surface_point(model, "upperArm_Link", 0, 0.3, 0.6)
    push = Contact("c1", "upperArm_Link", tuple(point), tuple(inward), 40.0, 2.0, 2.3)
    rec = simulate(model, t, q, dq, ddq, [push], SensorModel(noise=(0.2,) * 3 + (0.02,) * 3),
                   np.random.default_rng(1))
    joints, wrenches = streams_from_columns(rec.columns, model.joint_names, joint_every=4)
    bag = write_rosbags(tmp_path / "bag", joints, wrenches)
    result = CliRunner().invoke(app, ["run", str(bag), "-m", str(MODEL), "--out", str(tmp_path / "out"), "--no-mcap"])
    assert result.exit_code == 0, result.stderr
    import json

    events = json.loads((tmp_path / "out" / "events.json").read_text())["events"]
    assert len(events) == 1 and events[0]["link"] == "upperArm_Link"


@pytest.mark.slow
def test_a_bag_read_one_chunk_at_a_time_gives_the_whole_file_result(model, tmp_path, monkeypatch):
    """Chunk by chunk (held back across chunks for order, splines in overlapping windows) = all at once."""
    import ftcollide.io.mcap as mr

    t = np.arange(10_000) / 1000.0
    q, dq, ddq = sine_motion(t, model.n_joints, speed=1.0, rest_s=0.6)
    rec = simulate(model, t, q, dq, ddq, [], SensorModel(noise=(0.2,) * 3 + (0.02,) * 3), np.random.default_rng(1))
    joints, wrenches = streams_from_columns(rec.columns, model.joint_names, joint_every=4)  # 250 Hz
    path = write_plain(tmp_path / "p.mcap", joints, wrenches)
    with mr.McapStream(path, model) as stream:
        assert sum(r[0] == "chunk" for r in stream.records) >= 8
    whole = load_mcap(path, model)  # every chunk in one group
    monkeypatch.setattr(mr, "GROUP_BYTES", 1)
    with mr.McapStream(path, model) as stream:
        pieces = list(stream)
    assert len(pieces) >= 3
    t = np.concatenate([p[0] for p in pieces])
    q = np.concatenate([p[1] for p in pieces], axis=1)
    w = np.concatenate([p[3] for p in pieces], axis=1)
    np.testing.assert_array_equal(t, whole.t)
    np.testing.assert_array_equal(w, whole.wrench)
    assert np.abs(q - whole.q).max() <= 1e-12
    assert stream.dropped == whole.dropped and stream.notes == whole.notes


def test_streams_that_do_not_overlap_in_time_are_one_clear_error(model, tmp_path):
    names = list(model.joint_names)
    joints = [(t, names, np.zeros(6), None) for t in np.arange(0, 1, 0.004)]
    wrenches = [(t, np.ones(6)) for t in np.arange(5, 6, 0.001)]
    path = write_plain(tmp_path / "apart.mcap", joints, wrenches)
    with pytest.raises(InputError, match="do not overlap in time"):
        compensate_log(path, model)
