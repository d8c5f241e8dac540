"""What viewers see of a run: events.mcap read as Foxglove reads it (its MCAP reader, its published schemas),
the robot's frames and geometry in the scene, exact stamps and frames, and the ROS 2 profile for RViz.

The runs: the demo from Parquet and from MCAP, a UR5e (vendor meshes only) recording simulated by
`collide simulate`, and a ROS 2 bag stamped in epoch time (float seconds cannot hold its stamps).
"""

from __future__ import annotations

import base64
import json
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import DEMO, MODEL, ROOT, UR5E_URDF
from jschecks import js_checks
from mcap.reader import make_reader

from ftcollide.options import RunOptions
from ftcollide.robot.load import load_model
from ftcollide.run import run_pipeline

EPOCH_S = 1_766_300_000.123456789  # a log recorded on a ROS 2 clock


pytestmark = pytest.mark.xdist_group("viewers")  # (one worker makes the module's runs once)

def _run(log: Path, model_path: Path, out: Path, truth: Path | None = None) -> Path:
    run_pipeline(log, load_model(model_path), out, truth, RunOptions(events_ros2=True, events_ros1=True),
                 model_path=str(model_path))
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, tuple[Path, Path, Path]]:
    """name -> (input log, model, output folder)."""
    from mcaplogs import streams_from_columns, write_rosbags
    from simlog import ur5e_mesh_log

    root = tmp_path_factory.mktemp("viewers")
    cols = {c: v.to_numpy() for c, v in pd.read_parquet(DEMO).items()}
    cols["t"] = cols["t"] + EPOCH_S
    names = load_model(MODEL).coordinate_names
    bag = write_rosbags(root / "epoch_bag", *streams_from_columns(cols, names, joint_every=2))
    ur_log, ur_truth = ur5e_mesh_log(root)
    truth = ROOT / "samples" / "logs" / "demo_truth.csv"
    logs = {"demo.parquet": (DEMO, MODEL, truth), "demo.mcap": (DEMO.with_suffix(".mcap"), MODEL, truth),
            "ur5e": (ur_log, UR5E_URDF, ur_truth), "epoch bag": (bag, MODEL, None)}
    return {name: (log, model, _run(log, model, root / name.replace(" ", "_"), tr))
            for name, (log, model, tr) in logs.items()}


def _messages(path: Path, topic: str) -> list:
    with open(path, "rb") as fh:
        return [(m.log_time, json.loads(m.data)) for _s, _c, m in make_reader(fh).iter_messages(topics=[topic])]


@pytest.fixture(scope="module")
def foxglove_reader() -> Path:
    """tests/js with its packages installed (@mcap/core, @foxglove/schemas, ajv, fzstd), from the lock file."""
    return js_checks() / "check_mcap.mjs"


@pytest.mark.slow
def test_every_events_mcap_opens_in_foxglove_s_reader_and_validates_against_its_published_schemas(
        runs, foxglove_reader):
    files = [str(out / "events.mcap") for _log, _model, out in runs.values()]
    done = subprocess.run(["node", str(foxglove_reader), *files], capture_output=True, text=True, check=True,
                          timeout=300)
    reports = json.loads(done.stdout)
    assert [r["defects"] for r in reports] == [[]] * len(files)
    for r in reports:
        schemas = {topic: c["schema"] for topic, c in r["channels"].items()}
        assert schemas == {"/collide/residual": "collide.WrenchStamped", "/tf": "foxglove.FrameTransforms",
                           "/collide/robot": "foxglove.SceneUpdate", "/collide/markers": "foxglove.SceneUpdate",
                           "/collide/events": "collide.Event", "/collide/log": "foxglove.Log"}
        assert all(c["messages"] > 0 and c["invalid"] == 0 for c in r["channels"].values())


def test_the_reader_check_catches_what_a_viewer_would_drop(tmp_path, foxglove_reader):
    """A SceneUpdate schema whose arrays have no items (a viewer's parser throws on it) and a message that
    breaks its schema are both reported."""
    from mcap.writer import Writer

    from ftcollide.report.mcap_schemas import SCENE_UPDATE

    broken = json.loads(json.dumps(SCENE_UPDATE))
    del broken["properties"]["entities"]["items"]["properties"]["arrows"]["items"]
    path = tmp_path / "bad.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        ch = w.register_channel("/m", "json", w.register_schema("foxglove.SceneUpdate", "jsonschema",
                                                                json.dumps(broken).encode()))
        w.add_message(ch, log_time=1, publish_time=1, data=json.dumps({"deletions": 3, "entities": []}).encode())
        w.finish()
    done = subprocess.run(["node", str(foxglove_reader), str(path)], capture_output=True, text=True, check=True)
    defects = json.loads(done.stdout)[0]["defects"]
    assert any("array without items" in d for d in defects)
    assert any("differs from @foxglove/schemas" in d for d in defects)
    assert any(d.startswith("/m: ") and "deletions" in d for d in defects)


@pytest.mark.slow
def test_residual_times_equal_the_bag_s_stamps_to_the_nanosecond_in_its_own_frame(runs):
    from rosbags.highlevel import AnyReader

    bag, _model, out = runs["epoch bag"]
    with AnyReader([bag.parent]) as reader:
        conns = [c for c in reader.connections if c.topic == "/ft_sensor/wrench"]
        stamps = []
        for c, _t, raw in reader.messages(connections=conns):
            s = reader.deserialize(raw, c.msgtype).header.stamp
            stamps.append(s.sec * 1_000_000_000 + s.nanosec)
    stamps = np.array(stamps, dtype=np.int64)
    assert not np.array_equal(np.round(stamps * 1e-9 * 1e9).astype(np.int64), stamps)  # float s would lose them
    residual = _messages(out / "events.mcap", "/collide/residual")
    logged = np.array([t for t, _m in residual], dtype=np.int64)
    header = np.array([m["header"]["stamp"]["sec"] * 1_000_000_000 + m["header"]["stamp"]["nsec"]
                       for _t, m in residual], dtype=np.int64)
    assert np.array_equal(logged, header) and logged.size >= stamps.size - 2  # at most the ends past the joints
    assert np.isin(logged, stamps).all()
    assert {m["header"]["frame_id"] for _t, m in residual} == {"ft_sensor"}  # as the bag's messages name it
    events = json.loads((out / "events.json").read_text())["events"]
    onsets = {t for t, _m in _messages(out / "events.mcap", "/collide/events")}
    assert len(onsets) == len(events) and onsets <= set(logged.tolist())  # on a sample's exact stamp


@pytest.mark.slow
@pytest.mark.parametrize("name", ["demo.mcap", "ur5e"])
def test_the_scene_draws_every_link_in_a_frame_the_transforms_place_at_each_event(runs, name):
    _log, model_path, out = runs[name]
    model = load_model(model_path)
    base = model.base.name
    tf = _messages(out / "events.mcap", "/tf")
    (_t0, robot), *again = _messages(out / "events.mcap", "/collide/robot")
    assert all(m == robot | {"entities": [e | {"timestamp": m["entities"][0]["timestamp"]} for e in robot["entities"]]}
               for _t, m in again)  # the same robot each time
    frames = {e["frame_id"] for e in robot["entities"]}
    assert frames == {b.name for b in model.bodies if b.has_geometry}
    if name == "ur5e":  # the vendor's meshes, embedded: binary STL with triangles
        for e in robot["entities"]:
            (m,), = [e["models"]]
            data = base64.b64decode(m["data"])
            assert m["media_type"] == "model/stl" and len(data) == 84 + 50 * int.from_bytes(data[80:84], "little")
    tf_times = np.array([t for t, _m in tf])
    for t_peak, update in _messages(out / "events.mcap", "/collide/markers"):
        k = int(np.searchsorted(tf_times, t_peak, side="right")) - 1
        placed = {x["child_frame_id"] for x in tf[k][1]["transforms"]} | {base}
        assert k >= 0 and t_peak - tf_times[k] <= 20_000_000  # a pose at most one period old
        (entity,), = [update["entities"]]
        assert entity["frame_id"] in placed and frames <= placed
        assert entity["spheres"] and entity["arrows"] and entity["lines"] and entity["texts"]


@pytest.mark.slow
def test_each_event_is_a_log_line_naming_its_link_and_force(runs):
    _log, _model, out = runs["demo.parquet"]
    events = json.loads((out / "events.json").read_text())["events"]
    logs = _messages(out / "events.mcap", "/collide/log")
    assert len(logs) == len(events)
    for (_t, line), e in zip(logs, events, strict=True):
        assert line["level"] == 3 and e["id"] in line["message"] and e["link"] in line["message"]
        assert f"{e['peak_force']:.1f} N" in line["message"] and "error" in line["message"]  # truth given


@pytest.mark.slow
@pytest.mark.parametrize("name", ["demo.mcap", "epoch bag"])
def test_the_ros2_profile_reads_back_with_rosbags_message_for_message(runs, name):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    _log, _model, out = runs[name]
    store = get_typestore(Stores.ROS2_HUMBLE)
    bag: dict[str, list] = {}
    with Reader(out / "events_ros2") as reader:
        for c, t, raw in reader.messages():
            bag.setdefault(c.topic, []).append((t, store.deserialize_cdr(raw, c.msgtype)))
    mcap = {topic: _messages(out / "events.mcap", topic)
            for topic in ("/collide/residual", "/tf", "/collide/robot", "/collide/markers", "/collide/log")}
    assert {topic: len(v) for topic, v in mcap.items()} == {topic: len(bag[topic]) for topic in mcap}
    for (t, m), (t2, r) in zip(mcap["/collide/residual"], bag["/collide/residual"], strict=True):
        f, tq = r.wrench.force, r.wrench.torque
        assert t == t2 == r.header.stamp.sec * 1_000_000_000 + r.header.stamp.nanosec
        assert [f.x, f.y, f.z, tq.x, tq.y, tq.z] == [m["wrench"]["force"][k] for k in "xyz"] + \
            [m["wrench"]["torque"][k] for k in "xyz"] and r.header.frame_id == m["header"]["frame_id"]
    for (t, m), (t2, r) in zip(mcap["/tf"], bag["/tf"], strict=True):
        assert t == t2 and [x.child_frame_id for x in r.transforms] == [x["child_frame_id"] for x in m["transforms"]]
    assert [t for t, _m in bag["/robot_description"]] == [t for t, _m in mcap["/collide/robot"]]
    assert all("<robot" in urdf.data for _t, urdf in bag["/robot_description"])
    for (_t, m), (_t2, r) in zip(mcap["/collide/markers"], bag["/collide/markers"], strict=True):
        (entity,), = [m["entities"]]
        assert {mk.header.frame_id for mk in r.markers} == {entity["frame_id"]}
        assert sum(len(entity[k]) for k in ("spheres", "arrows", "lines", "texts", "cylinders", "cubes")) == \
            len(r.markers)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["demo.parquet", "ur5e"])
def test_a_viewer_that_joins_late_gets_the_robot_within_its_period_and_never_at_time_0(runs, name):
    from ftcollide.report.scene import LARGE_ROBOT_PERIOD_S, ROBOT_PERIOD_S

    log, _model, out = runs[name]
    robot = [t for t, _m in _messages(out / "events.mcap", "/collide/robot")]
    residual = [t for t, _m in _messages(out / "events.mcap", "/collide/residual")]
    period = ROBOT_PERIOD_S if name == "demo.parquet" else LARGE_ROBOT_PERIOD_S  # a mesh arm: less often
    assert robot[0] == residual[0] and np.all(np.diff(robot) == int(period * 1e9))
    assert residual[-1] - robot[-1] < period * 1e9
    assert min(robot + residual) > 0  # the demo starts at t = 0: its first sample at 1 ns


@pytest.mark.slow
@pytest.mark.parametrize("name", ["demo.parquet", "epoch bag"])
def test_the_ros1_bag_reads_back_with_rosbags_as_the_ros2_profile_does(runs, name):
    from rosbags.rosbag1 import Reader as Reader1
    from rosbags.rosbag2 import Reader as Reader2
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    _log, _model, out = runs[name]
    ros1 = get_typestore(Stores.ROS1_NOETIC)
    ros1.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms\n", "tf2_msgs/msg/TFMessage"))
    ros2 = get_typestore(Stores.ROS2_HUMBLE)
    one: dict[str, list] = {}
    with Reader1(out / "events.bag") as reader:
        latched = {c.topic: c.ext.latching for c in reader.connections}
        for c, t, raw in reader.messages():
            one.setdefault(c.topic, []).append((t, ros1.deserialize_ros1(raw, c.msgtype)))
    two: dict[str, list] = {}
    with Reader2(out / "events_ros2") as reader:
        for c, t, raw in reader.messages():
            two.setdefault(c.topic, []).append((t, ros2.deserialize_cdr(raw, c.msgtype)))
    assert {k: len(v) for k, v in one.items()} == {k: len(v) for k, v in two.items()}
    assert {"/tf", "/collide/robot", "/robot_description"} <= set(one) and latched["/collide/robot"] == 1
    assert min(t for msgs in one.values() for t, _m in msgs) > 0  # rosbag play refuses time 0
    for topic in ("/tf", "/collide/residual", "/collide/robot", "/collide/markers"):
        assert [t for t, _m in one[topic]] == [t for t, _m in two[topic]]
    for (_t, a), (_t2, b) in zip(one["/collide/markers"], two["/collide/markers"], strict=True):
        assert [(m.type, m.header.frame_id) for m in a.markers] == [(m.type, m.header.frame_id) for m in b.markers]
    assert [m.msg for _t, m in one["/collide/log"]] == [m.msg for _t, m in two["/collide/log"]]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["demo.mcap", "epoch bag", "demo.parquet"])
def test_every_event_has_integer_ns_times_on_its_samples_stamps(runs, name):
    _log, _model, out = runs[name]
    events = json.loads((out / "events.json").read_text())["events"]
    stamps = np.array([t for t, _m in _messages(out / "events.mcap", "/collide/residual")], dtype=np.int64)
    for e in events:
        for key in ("t_onset", "t_peak", "t_end"):
            ns = e[f"{key}_ns"]
            assert isinstance(ns, int) and abs(ns - e[key] * 1e9) < 1e3  # the float time, to a microsecond
            if name != "demo.parquet" or ns > 0:
                assert ns in stamps or (ns == 0 and stamps[0] == 1)  # a sample's own stamp
    if name == "epoch bag":  # float seconds are off the stamps there: the ns fields are not
        assert any(e["t_onset_ns"] != int(round(e["t_onset"] * 1e9)) for e in events)


def test_the_1_sigma_region_is_drawn_larger_than_the_point_and_translucent():
    from ftcollide.report.scene import SIGMA_FLOOR_M, event_entity

    e = {"id": "e1", "point": [0.1, 0.2, 0.3], "force": [0.0, 0.0, -20.0], "peak_force": 20.0,
         "uncertainty_m": 0.0015, "link": None}
    entity = event_entity(None, e, 0, None)
    point, sigma = [s for s in entity.shapes if s.kind == "sphere"][:2]
    assert sigma.size[0] == 2 * SIGMA_FLOOR_M > point.size[0] and sigma.rgba[3] < 0.5 and point.rgba[3] == 1.0
    big = event_entity(None, e | {"uncertainty_m": 0.03}, 0, None)
    assert [s for s in big.shapes if s.kind == "sphere"][1].size[0] == pytest.approx(0.06)
