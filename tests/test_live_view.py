"""The live view (``--foxglove``) as a viewer sees it: Foxglove's own WebSocket client (@foxglove/ws-protocol
over ws, tests/js/check_live.mjs) connects to `collide replay --foxglove` of the demo and of a UR5e mesh
recording, and to `collide watch --foxglove` on a replay's wires beside a client that has stopped reading;
every message decodes against the published schemas, the robot and the transforms resolve every entity's
frame, each alarm has its markers and its log line, a client that joins late gets the robot and the markers
still shown. Bounded in time, loopback only; nothing is timed here (`make bench` measures the view)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading

import numpy as np
import pytest
from conftest import DEMO, MODEL, ROOT, UR5E_URDF
from jschecks import js_checks
from test_help_examples import examples

from ftcollide.live import view as view_module
from ftcollide.live.replay import Address, Replay, load_replay
from ftcollide.live.view import LiveView
from ftcollide.robot.load import load_model

COLLIDE = [sys.executable, "-m", "ftcollide.cli"]
LOOP = "127.0.0.1"
TOPICS = {"/collide/robot", "/tf", "/collide/residual", "/collide/markers", "/collide/events", "/collide/log"}


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOP, 0))
        return s.getsockname()[1]


def _client(port: int, seconds: float = 90, stall: bool = False) -> subprocess.Popen:
    script = js_checks() / "check_live.mjs"
    return subprocess.Popen(["node", str(script), f"ws://{LOOP}:{port}", str(seconds), *(["--stall"] * stall)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _report(client: subprocess.Popen) -> dict:
    out, err = client.communicate(timeout=120)
    assert client.returncode == 0, err
    return json.loads(out)


def _lines(stream, into: list, seen: threading.Event | None = None) -> threading.Thread:
    """Read a process's JSON lines into ``into`` (``seen`` set at the first alarm)."""
    def read():
        for line in stream:
            doc = json.loads(line)
            into.append(doc)
            if seen is not None and doc["kind"] == "alarm":
                seen.set()
    thread = threading.Thread(target=read, daemon=True)
    thread.start()
    return thread


def _check_view(report: dict, alarms: list[dict], model) -> None:
    """What every viewer of a guard must see: valid messages, the robot, resolved frames, each alarm's markers
    (a client that joins is sent those still shown) and, for the alarms after it joined, their log lines."""
    assert report["defects"] == [], report["defects"]
    assert set(report["channels"]) == TOPICS
    assert all(c["invalid"] == 0 and c["messages"] > 0 for c in report["channels"].values()), report["channels"]
    drawn = {f"link/{b.name}" for b in model.bodies if b.surfaces or b.collision_meshes}
    assert set(report["robot"]) == drawn
    assert report["root"] == model.base.name and report["unresolved"] == []
    ids = {m["id"] for m in report["markers"]}
    lines = [log["message"] for log in report["logs"]]
    joined = int(report["first_received"])
    for a in alarms:
        assert f"event/{a['event']}" in ids
        if a["host_ns"] > joined:  # (both on CLOCK_MONOTONIC)
            assert any(line.startswith(f"alarm {a['event']}: ") for line in lines), lines
    assert any(a["host_ns"] > joined for a in alarms)  # (the log lines were checked for one at least)


def _until_view(process: subprocess.Popen) -> None:
    """Read the command's notes until its live view is up (then the clients may come)."""
    for line in process.stderr:
        if "live view" in line:
            return
    raise AssertionError(f"the command ended (status {process.wait()}) before its live view was up")


def _replay_view(args: list[str]) -> subprocess.Popen:
    replay = subprocess.Popen([*COLLIDE, "replay", *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
    _until_view(replay)
    return replay


def test_the_view_keeps_each_axis_extremes_and_sends_tf_at_its_rate(monkeypatch):
    # a 7 kHz second with a one-sample spike on Fz and a dip on Tx: both kept, at most 12 samples a 20 ms bin
    model = load_model(MODEL)
    sent: list[tuple[str, int, dict]] = []
    view = LiveView(model, LOOP, 0)
    monkeypatch.setattr(view, "_log", lambda topic, ns, msg, sink=None: sent.append((topic, ns, msg)))
    n = 7000
    t_ns = 1_000_000_000 + np.arange(n, dtype=np.int64) * 142_857
    rng = np.random.default_rng(4)
    residual = rng.normal(0.0, 0.2, (6, n))
    residual[2, 3001], residual[3, 5002] = 80.0, -9.0
    q = np.zeros((model.n_joints, n))
    for k in range(0, n, 70):  # as a guard hands it over: 10 ms pieces
        view.samples(t_ns[k:k + 70], q[:, k:k + 70], residual[:, k:k + 70])
    view.close()
    wrench = [(ns, m["wrench"]) for topic, ns, m in sent if topic == "/collide/residual"]
    stamps = [ns for ns, _w in wrench]
    assert int(t_ns[3001]) in stamps and int(t_ns[5002]) in stamps
    assert max(w["force"]["z"] for _ns, w in wrench) == 80.0 and min(w["torque"]["x"] for _ns, w in wrench) == -9.0
    bins = np.bincount((np.asarray(stamps) - t_ns[0]) // view_module.BIN_NS)
    assert bins.max() <= 12 and len(stamps) < n / 10
    assert sorted(stamps) == stamps  # (in time order)
    tf = [ns for topic, ns, _m in sent if topic == "/tf"]
    assert 49 <= len(tf) <= 51 and np.diff(tf).min() >= 19_000_000
    robot = [m for topic, _ns, m in sent if topic == "/collide/robot"]
    assert len(robot) == 1 and {e["id"] for e in robot[0]["entities"]} >= {f"link/{b.name}" for b in model.bodies
                                                                             if b.surfaces}


@pytest.mark.slow
def test_foxglove_s_client_sees_the_help_example_s_replay_and_a_late_one_gets_the_robot_and_markers():
    # `collide replay --help`'s live-view example as written (the demo, port 8765), started by the first client
    model = load_model(MODEL)
    args = examples("replay")[1]
    port = int(args[args.index("--foxglove") + 1])
    replay = _replay_view(args[1:])
    alarms: list[dict] = []
    first = threading.Event()
    reader = _lines(replay.stdout, alarms, first)
    early = _client(port)  # (the replay starts with it)
    assert first.wait(60), replay.stderr.read() if replay.poll() is not None else "no alarm in 60 s"
    late = _client(port)
    r_early, r_late = _report(early), _report(late)
    replay.wait(timeout=60)
    reader.join(timeout=10)
    assert replay.returncode == 0, replay.stderr.read()
    fired = [a for a in alarms if a["kind"] == "alarm"]
    assert len(fired) == 4 and [a["kind"] for a in alarms].count("end") == 4  # (the demo's four pushes)
    _check_view(r_early, fired, model)
    assert r_early["closed"]
    # the late one joined after the first alarm: the robot, and that event's markers though its alarm had passed
    assert set(r_late["robot"]) == set(r_early["robot"]) and r_late["defects"] == []
    assert "event/e1" in {m["id"] for m in r_late["markers"]}
    _check_view(r_late, fired, model)


@pytest.mark.slow
def test_foxglove_s_client_sees_a_ur5e_mesh_replay(tmp_path):
    from simlog import ur5e_mesh_log

    log, _truth = ur5e_mesh_log(tmp_path)
    model = load_model(UR5E_URDF)
    port = _free_port()
    replay = _replay_view([str(log), "-m", str(UR5E_URDF), "--foxglove", str(port), "--wait", "60"])
    alarms: list[dict] = []
    reader = _lines(replay.stdout, alarms)
    report = _report(_client(port))
    replay.wait(timeout=60)
    reader.join(timeout=10)
    assert replay.returncode == 0, replay.stderr.read()
    fired = [a for a in alarms if a["kind"] == "alarm"]
    assert [a["link"] for a in fired] == ["forearm_link"]
    _check_view(report, fired, model)
    assert report["robot_meshes"] >= len([b for b in model.bodies if b.collision_meshes])  # the vendor's meshes


@pytest.mark.slow
def test_a_watch_s_view_beside_a_client_that_stopped_reading(tmp_path):
    # the guard's alarms all come and no record is lost while one viewer reads and another has stopped
    model = load_model(MODEL)
    server = Replay(load_replay(DEMO, model), model, Address(LOOP, 0), Address(LOOP, 0), Address(LOOP, 0))
    server.start()
    port = _free_port()
    try:
        watch = subprocess.Popen([*COLLIDE, "watch", "-m", str(MODEL), "--rdt", str(server.rdt_at), "--rtde",
                                  str(server.rtde_at), "--rdt-config", server.config_url, "--duration", "10",
                                  "--foxglove", f"{LOOP}:{port}", "-o", str(tmp_path / "out")],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _until_view(watch)  # (the clients once the view is up: before the first push, 2 s in)
        stalled, reading = _client(port, stall=True), _client(port)
        alarms: list[dict] = []
        reader = _lines(watch.stdout, alarms)
        watch.wait(timeout=90)
        reader.join(timeout=10)
        r_reading = _report(reading)
        stalled.kill()  # (it reads nothing, the server's close included)
        stalled.wait()
    finally:
        server.stop()
    assert watch.returncode == 0
    fired = [a for a in alarms if a["kind"] == "alarm"]
    assert [a["link"] for a in fired] == ["upperArm_Link", "foreArm_Link", "shoulder_Link", "wrist1_Link"]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["watch"]["lost"] == 0 and summary["detected"] == 4
    _check_view(r_reading, fired, model)


@pytest.mark.parametrize(("args", "named"), [([], "--rdt"), (["--rdt", "49152"], "--rtde"),
                                             (["--foxglove", "99999"], "--foxglove")])
def test_a_replay_without_what_to_serve_is_refused_in_one_line(args, named):
    from typer.testing import CliRunner

    from ftcollide.cli.app import app

    result = CliRunner().invoke(app, ["replay", str(DEMO), "-m", str(MODEL), *args])
    assert result.exit_code == 2 and named in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr


@pytest.mark.parametrize("command", ["replay", "watch"])
def test_a_live_view_on_a_port_taken_is_refused_in_one_line_and_writes_nothing(tmp_path, command):
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as taken:
        taken.bind((LOOP, 0))
        taken.listen()
        port = taken.getsockname()[1]
        args = [str(DEMO), "-m", str(MODEL), "--wait", "0"] if command == "replay" else [
            "-m", str(MODEL), "--follow", str(DEMO.with_suffix(".mcap")), "-o", str(tmp_path / "out")]
        done = subprocess.run([*COLLIDE, command, *args, "--foxglove", str(port)], capture_output=True, text=True,
                              timeout=120)
    assert done.returncode == 2 and done.stdout == "", done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "--foxglove" in lines[0] and str(port) in lines[0], done.stderr
    assert not (tmp_path / "out").exists()


def test_what_the_guard_hands_over_keeps_its_order_with_the_samples_joined():
    from ftcollide.live.view import _joined_samples

    def piece(lo, hi):
        return ("samples", np.arange(lo, hi), np.full((6, hi - lo), lo, float), np.full((6, hi - lo), -lo, float))

    out = _joined_samples([piece(0, 2), piece(2, 5), ("doc", {"kind": "alarm"}), piece(5, 6), ("notice", "n")])
    assert [o[0] for o in out] == ["samples", "doc", "samples", "notice"]
    assert out[0][1].tolist() == [0, 1, 2, 3, 4] and out[0][2].shape == (6, 5) and out[0][3][0, -1] == -2.0
    assert out[2][1].tolist() == [5]
