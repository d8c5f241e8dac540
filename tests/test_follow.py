"""`collide watch --follow`: a recording read as it is written (an MCAP writer still writing it, in chunks or
without), giving the samples and the events the finished file gives; what cannot be followed refused."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from ftcollide.io.follow import FollowStream
from ftcollide.io.mcap import McapStream
from ftcollide.live.replay import load_replay
from ftcollide.robot.load import load_model

ROOT = Path(__file__).resolve().parents[1]
MODEL_PATH = ROOT / "samples" / "models" / "aubo_i5.toml"
DEMO = ROOT / "samples" / "logs" / "demo.parquet"
DEMO_MCAP = ROOT / "samples" / "logs" / "demo.mcap"
COLLIDE = [sys.executable, "-m", "ftcollide.cli"]


@pytest.fixture(scope="module")
def model():
    return load_model(MODEL_PATH)


def _write_while_followed(path: Path, model, chunk_size: int | None, finish: bool, pace_s: float = 0.002):
    """Write the demo as a ROS 2 MCAP, 500 joint and 1 kHz wrench messages a second of log, a little at a
    time (a thread: the file grows while it is read); ``finish``: close it with its summary, else leave it
    as a recorder killed mid-way leaves it (no Data End, no Footer)."""
    from mcap.writer import CompressionType, Writer

    from ftcollide.io.cdr import JOINT_STATE_DEF, WRENCH_STAMPED_DEF, StampedEncoder

    log = load_replay(DEMO, model)
    enc = StampedEncoder(list(model.joint_names))
    f = open(path, "wb")  # noqa: SIM115 - closed by the thread
    w = Writer(f, compression=CompressionType.LZ4 if chunk_size else CompressionType.NONE,
               chunk_size=chunk_size or 1024, use_chunking=chunk_size is not None)
    w.start(profile="ros2", library="test")
    sj = w.register_schema("sensor_msgs/msg/JointState", "ros2msg", JOINT_STATE_DEF.encode())
    sw = w.register_schema("geometry_msgs/msg/WrenchStamped", "ros2msg", WRENCH_STAMPED_DEF.encode())
    cj = w.register_channel("/joint_states", "cdr", sj)
    cw = w.register_channel("/wrench", "cdr", sw)
    ns = np.round((log.t - log.t[0] + 1.0) * 1e9).astype(np.int64)

    def run():
        for k in range(ns.size):
            stamp = int(ns[k])
            if k % 2 == 0:
                w.add_message(cj, log_time=stamp, publish_time=stamp, data=enc.joint_state(stamp, log.q[:, k],
                                                                                         log.dq[:, k]))
            w.add_message(cw, log_time=stamp, publish_time=stamp, data=enc.wrench(stamp, log.wrench[k]))
            if k % 200 == 0:
                f.flush()
                time.sleep(pace_s)
        if finish:
            w.finish()
        f.close()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def _joined(pieces):
    return [np.concatenate([p[k] for p in pieces], axis=-1) for k in (0, 1, 3)]


@pytest.mark.parametrize("chunk_size", [64 << 10, None], ids=["chunked", "unchunked"])
def test_a_growing_recording_gives_the_finished_file_s_samples(tmp_path, model, chunk_size):
    path = tmp_path / "growing.mcap"
    writer = _write_while_followed(path, model, chunk_size, finish=True, pace_s=0.03)
    stream = FollowStream(path, model, poll_s=0.005)
    pieces = list(stream)
    writer.join(30)
    assert len(pieces) > 3  # read as it grew, not once at the end
    t, q, w = _joined(pieces)
    finished = list(McapStream(path, model))
    t2, q2, w2 = _joined(finished)
    assert np.array_equal(t, t2) and np.array_equal(w, w2)
    assert np.allclose(q, q2, rtol=0, atol=1e-12)  # (the splines' windows fall elsewhere: rounding)
    assert abs(stream.messages - 1.5 * t.size) < 10  # 500 joint and 1000 wrench messages a second


def test_a_recording_that_never_ends_is_read_until_stopped(tmp_path, model):
    path = tmp_path / "killed.mcap"
    writer = _write_while_followed(path, model, 32 << 10, finish=False, pace_s=0.0)
    writer.join(30)
    stop = threading.Event()
    stream = FollowStream(path, model, stop=stop, poll_s=0.005)
    got: list = []
    reader = threading.Thread(target=lambda: got.extend(stream), daemon=True)
    reader.start()
    time.sleep(1.5)
    assert reader.is_alive()  # no Data End: it waits for more
    stop.set()
    reader.join(10)
    assert not reader.is_alive()
    t, _q, _w = _joined(got)
    # every whole chunk written was read (the writer's last, still open, chunk is not in the file)
    assert t.size > 8000


def test_what_cannot_be_followed_is_refused_in_one_line(tmp_path):
    bag = tmp_path / "bag"
    bag.mkdir()
    (tmp_path / "empty.mcap").write_bytes(b"")  # (a recorder that never wrote: the watch ends, saying so)
    (bag / "bag_0.db3").write_bytes(b"SQLite format 3\x00")
    for args, expected in (
        (["--follow", str(bag)], "SQLite"),
        (["--follow", str(DEMO_MCAP), "--rdt", "127.0.0.1"], "not both"),
        ([], "--rdt"),
        (["--follow", str(tmp_path / "nothing")], "rosbag2 folder"),
        (["--follow", str(tmp_path / "empty.mcap"), "--duration", "1"], "none arrived"),
    ):
        run = subprocess.run([*COLLIDE, "watch", "-m", str(MODEL_PATH), "-o", str(tmp_path / "out"), *args],
                             capture_output=True, text=True, timeout=120)
        assert run.returncode == 2, run.stderr
        lines = [line for line in run.stderr.splitlines() if line.strip() and not line.startswith("note:")]
        assert len(lines) == 1 and expected in lines[0] and "Traceback" not in run.stderr, run.stderr


@pytest.mark.slow
def test_the_follow_help_example_runs_as_written_and_gives_the_offline_events(tmp_path, model):
    """`collide watch --help`'s --follow example as printed (on the finished demo: it ends at its end): the
    demo's four alarms and ends, the events `collide run --causal` gives with the watch's filter."""
    text = subprocess.run([*COLLIDE, "watch", "--help"], capture_output=True, text=True,
                          env=dict(os.environ, COLUMNS="400")).stdout
    joined = re.sub(r"\\\s*\n\s*", " ", text)
    args = re.search(r"collide watch .*--follow .*", joined).group(0).split()
    assert args[-2] == "-o"
    run = subprocess.run([*COLLIDE, *args[1:-1], str(tmp_path / "follow-out")], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "warning" not in run.stderr  # (the model fits the demo, as an offline run says)
    docs = [json.loads(line) for line in run.stdout.splitlines()]
    assert [d["kind"] for d in docs].count("alarm") == [d["kind"] for d in docs].count("end") == 4
    events = json.loads((tmp_path / "follow-out" / "events.json").read_text())
    from ftcollide.options import RunOptions
    from ftcollide.run import locate_input
    from ftcollide.stages.compensate.options import CompensationOptions
    from ftcollide.stages.options import DerivativeOptions

    filt = events["derivatives"]
    options = RunOptions(compensation=CompensationOptions(derivatives=DerivativeOptions(
        filt["window_s"], filt["order"], causal=True)))
    again, _, _, _ = locate_input(DEMO_MCAP, model, options)
    assert len(again["events"]) == len(events["events"]) == 4
    for live, offline in zip(events["events"], again["events"], strict=True):
        assert live["link"] == offline["link"]
        assert np.linalg.norm(np.subtract(live["point"], offline["point"])) < 1e-9
        assert live["t_alarm"] == pytest.approx(offline["t_alarm"], abs=1e-12)
