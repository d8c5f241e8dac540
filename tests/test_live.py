"""The live guard on loopback: `collide replay` against the protocols' standard clients (pynetft for RDT,
ur-rtde's RTDEReceiveInterface for RTDE), `collide watch` against a replay (the same events as the offline
causal run of its recording), and every fault. Each test is bounded in time and stops by itself; none
times anything (latency and load are measured in `make bench`)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from ftcollide.live import rdt
from ftcollide.live.replay import Address, Replay, load_replay
from ftcollide.live.watch import Watch, WatchSetup
from ftcollide.options import RunOptions
from ftcollide.robot.load import load_model

ROOT = Path(__file__).resolve().parents[1]
MODEL_PATH = ROOT / "samples" / "models" / "aubo_i5.toml"
DEMO = ROOT / "samples" / "logs" / "demo.parquet"
COLLIDE = [sys.executable, "-m", "ftcollide.cli"]
LOOP = "127.0.0.1"


@pytest.fixture(scope="module")
def model():
    return load_model(MODEL_PATH)


@pytest.fixture(scope="module")
def demo(model):
    return load_replay(DEMO, model)


def _free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((LOOP, 0))
        return s.getsockname()[1]


def _replay(log, model, **kw) -> Replay:
    server = Replay(log, model, Address(LOOP, 0), Address(LOOP, 0), Address(LOOP, 0), **kw)
    server.start()
    return server


# --- the codecs ------------------------------------------------------------------------------------------

def test_rdt_records_round_trip_and_sequence_counts_losses():
    counts = np.arange(18).reshape(3, 6) - 9
    data = rdt.encode(np.array([7, 8, 9]), np.array([100, 107, 114]), np.array([0, 0, rdt.MONITOR_WARNING]), counts)
    recs = rdt.decode(data)
    assert recs["rdt_sequence"].tolist() == [7, 8, 9] and recs["counts"].tolist() == counts.tolist()
    with pytest.raises(rdt.MalformedDatagram):
        rdt.decode(data[:-1])
    seq = rdt.Sequence()
    accepted = [seq.accept(s) for s in (1, 2, 2, 6, 5, 7, (1 << 32) - 1)]
    assert accepted == [True, True, False, True, False, True, False]
    # 3, 4, 5 missing, then 5 came late (counted back); 2^32-1 is behind 7 (late too, and counted back)
    assert (seq.repeated, seq.reordered, seq.lost) == (1, 2, 1)
    wrapped = rdt.Sequence()
    assert [wrapped.accept(s) for s in ((1 << 32) - 1, 0, 1)] == [True, True, True] and wrapped.lost == 0


def test_calibration_page_round_trips_with_units():
    cal = rdt.Calibration(1_000_000, 1_000, force_unit="lbf", torque_unit="N-mm")
    back = rdt.parse_netft_xml(rdt.netft_xml(cal).decode(), "page")
    assert back.counts_per_force == cal.counts_per_force and back.torque_unit == "N-mm"
    wrench = np.array([[4.4482216152605, 0, 0, 0.001, 0, 0]])
    assert np.allclose(back.to_si(cal.to_counts(wrench)), wrench, atol=1e-6)


# --- the replay against the standard clients ----------------------------------------------------------

def test_the_joints_at_a_wrench_stamp_are_interpolated_causally_and_alike_one_by_one_or_at_once():
    """Between two controller samples: the cubic through their positions and velocities (exact for a cubic
    motion); after the last: carried on with its velocity and acceleration (exact for a parabola); past the
    silence limit or before every sample: unknown. A batch at once gives what each sample alone gives."""
    from ftcollide.live.watch import RECENT, JointTrack

    period = 2_000_000  # 500 Hz
    track = JointTrack(2)
    times = np.arange(1, 200) * period

    def motion(t_ns):  # a cubic in time: positions and velocities
        x = t_ns * 1e-9
        return np.array([0.3 * x ** 3 - x, 2 * x ** 2]), np.array([0.9 * x ** 2 - 1, 4 * x])

    for t in times:
        track.add(int(t), *motion(t))
    rng = np.random.default_rng(3)
    inside = np.sort(rng.integers(times[-RECENT // 2], times[-1], 50))
    q, qd, known = track.at_many(inside, 40_000_000)
    assert known.all()
    exact_q, exact_qd = motion(inside)
    assert np.allclose(q, exact_q, atol=1e-12)
    assert np.allclose(qd, exact_qd, atol=1e-4)  # (linear between the velocities: second order)
    # past the last sample: the last two's acceleration carries on (exact for the quadratic joint)
    late = times[-1] + np.array([0, 500_000, 1_000_000, 3_000_000, 50_000_000])
    q, qd, known = track.at_many(late, 40_000_000)
    assert known.tolist() == [True, True, True, True, False]
    assert np.allclose(q[1, :4], motion(late[:4])[0][1], atol=1e-8)
    # older than the recent samples, and before every sample: one by one, and unknown
    old = np.array([times[0] - 1, times[3] + 700_000, times[-RECENT - 5] + 100_000])
    every = np.sort(np.concatenate([old, inside, late]))
    q, qd, known = track.at_many(every, 40_000_000)
    for k, t in enumerate(every):
        one = track.at(int(t), 40_000_000)
        assert (one is not None) == known[k]
        if one is not None:
            assert np.array_equal(one[0], q[:, k]) and np.array_equal(one[1], qd[:, k])
    assert not known[0]


def test_counts_come_from_the_model_file_when_it_states_them(tmp_path, model):
    import jsonschema

    from ftcollide.base.errors import ModelError
    from ftcollide.robot.modelfile import model_to_dict

    doc = model_to_dict(model)
    doc["sensor"]["counts"] = [1_000_000, 20_000]
    doc["sensor"]["resolution"] = [1e-6] * 3 + [5e-5] * 3
    jsonschema.validate(doc, json.loads((ROOT / "schemas" / "model.schema.json").read_text()))
    path = tmp_path / "with_counts.json"
    path.write_text(json.dumps(doc))
    stated = load_model(path)
    assert stated.sensor.counts == (1_000_000.0, 20_000.0)
    assert model_to_dict(stated)["sensor"]["counts"] == [1_000_000.0, 20_000.0]
    # no page is asked for (the address given serves none): the model's counts are the watch's
    setup = WatchSetup(Address(LOOP, _free_port(socket.SOCK_DGRAM)), None, rdt_config=f"http://{LOOP}:9/none.xml")
    w = Watch(stated, RunOptions(), setup, None, worker=False)
    try:
        assert (w.calibration.counts_per_force, w.calibration.counts_per_torque) == (1_000_000.0, 20_000.0)
        assert "model file" in w.calibration.source
    finally:
        w.sock.close()
    from ftcollide.base.errors import InputError

    with pytest.raises(InputError, match=r"--counts CPF,CPT or in the model file's \[sensor\] counts"):
        Watch(model, RunOptions(), setup, None, worker=False)  # (no counts stated, no page there)
    given = Watch(stated, RunOptions(), WatchSetup(setup.rdt, None, counts=(5.0, 7.0)), None, worker=False)
    given.sock.close()
    assert given.calibration.counts_per_torque == 7.0  # (--counts wins)
    doc["sensor"]["counts"] = [1_000_000, 0]
    path.write_text(json.dumps(doc))
    with pytest.raises(ModelError, match="counts"):
        load_model(path)


def test_replay_serves_rdt_to_pynetft(model, demo):
    pynetft = pytest.importorskip("pynetft")
    server = _replay(demo, model, duration_s=3.0)
    try:
        client = pynetft.Client(pynetft.Config(sensor_host=LOOP, rdt_port=server.rdt_at.port,
                                               http_port=server.http_at.port))
        client.start()
        try:
            assert client.wait_for_first_sample(5.0)
            got = []
            for sample in client.samples(timeout=5.0):
                got.append(sample)
                if len(got) >= 200:
                    break
        finally:
            client.stop()
    finally:
        server.stop()
    assert len(got) == 200
    seq = np.array([s.rdt_sequence for s in got])
    assert np.all(np.diff(seq) >= 1)
    # each record is the log's sample at its ft_sequence (the replay counts 7 per 1 kHz sample)
    for s in got[::20]:
        k = (int(s.ft_sequence) - server.stats.ft_first) // 7
        assert np.allclose(np.asarray(s.wrench, dtype=float), demo.wrench[k], atol=2e-6)


def test_replay_records_are_the_log_s_through_buffered_mode_a_stop_and_a_bias(model, demo):
    """Each record carries its log sample's counts (less the bias asked for), ``rdt_sequence`` runs on without
    a gap across a stop and a restart, and a buffered request gets whole datagrams of its records."""
    server = _replay(demo, model, duration_s=4.0, buffered_records=5)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind((LOOP, 0))
    client.settimeout(5.0)
    at = (LOOP, server.rdt_at.port)

    def take(n: int) -> np.ndarray:
        got = []
        while sum(r.size for r in got) < n:
            got.append(rdt.decode(client.recv(65536)))
        return np.concatenate(got)

    try:
        client.sendto(rdt.request(rdt.START_REALTIME), at)
        first = take(300)
        client.sendto(rdt.request(rdt.STOP), at)
        time.sleep(0.2)
        client.settimeout(0.05)
        try:
            while True:  # what was in flight at the stop
                first = np.concatenate([first, rdt.decode(client.recv(65536))])
        except TimeoutError:
            pass
        client.settimeout(5.0)
        client.sendto(rdt.request(rdt.BIAS), at)
        client.sendto(rdt.request(rdt.START_BUFFERED), at)
        sizes = []
        later = []
        while sum(r.size for r in later) < 300:
            later.append(rdt.decode(client.recv(65536)))
            sizes.append(later[-1].size)
        later = np.concatenate(later)
        bias = server._bias.copy()
    finally:
        server.stop()
        client.close()
    seq = np.concatenate([first["rdt_sequence"], later["rdt_sequence"]]).astype(np.int64)
    assert np.all(np.diff(seq) == 1)  # (a stop pauses the sequence; it does not skip)
    assert set(sizes) == {5}
    k_first = (first["ft_sequence"].astype(np.int64) - server.stats.ft_first) // 7
    assert np.array_equal(first["counts"], server.counts[k_first])
    k_later = (later["ft_sequence"].astype(np.int64) - server.stats.ft_first) // 7
    assert np.any(bias != 0) and k_later[0] > k_first[-1]
    assert np.array_equal(later["counts"], server.counts[k_later] - bias)


def test_a_datagram_the_kernel_refuses_loses_its_records_and_the_replay_goes_on(model, demo):
    import errno

    server = Replay(demo, model, Address(LOOP, 0), None, Address(LOOP, 0), duration_s=3.0)
    real = server.rdt_sock

    class Refusing:  # the replay's socket, refusing its 50th to 59th datagrams (no buffer space)
        calls = 0

        def sendto(self, data, to):
            Refusing.calls += 1
            if 50 <= Refusing.calls < 60:
                raise OSError(errno.ENOBUFS, os.strerror(errno.ENOBUFS))
            return real.sendto(data, to)

        def __getattr__(self, name):
            return getattr(real, name)

    server.rdt_sock = Refusing()
    server.start()
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind((LOOP, 0))
    client.settimeout(5.0)
    try:
        client.sendto(rdt.request(rdt.START_REALTIME), (LOOP, server.rdt_at.port))
        got = np.concatenate([rdt.decode(client.recv(65536)) for _ in range(300)])
    finally:
        server.stop()
        client.close()
    assert server.stats.send_errors == 10 and "buffer space" in server.stats.send_error
    steps = np.diff(got["rdt_sequence"].astype(np.int64))
    assert sorted(steps.tolist())[-1] == 11 and np.sum(steps != 1) == 1  # the 10 refused: one gap, then on


RTDE_PROBE = """
import sys, time, json
import rtde_receive
r = rtde_receive.RTDEReceiveInterface("127.0.0.1", 500.0, ["timestamp", "actual_q", "actual_qd"])
got = []
t_end = time.monotonic() + 3.0
while time.monotonic() < t_end and len(got) < 100:
    r.waitPeriod(r.initPeriod())
    got.append([r.getTimestamp(), r.getActualQ(), r.getActualQd()])
r.disconnect()
print(json.dumps(got))
"""


@pytest.mark.slow
@pytest.mark.xdist_group("rtde-port-30004")  # ur-rtde has no port parameter: these tests take 30004 in turn
def test_replay_serves_rtde_to_ur_rtde(tmp_path, demo):
    pytest.importorskip("rtde_receive")
    # ur-rtde's client holds the interpreter while it waits: the replay runs in a process of its own
    server = subprocess.Popen([*COLLIDE, "replay", str(DEMO), "-m", str(MODEL_PATH), "--rdt", "0", "--rtde",
                               "30004", "--duration", "6", "--wait", "20"], stderr=subprocess.PIPE, text=True)
    try:
        line = server.stderr.readline()
        assert "RTDE on 127.0.0.1:30004" in line, line
        probe = subprocess.run([sys.executable, "-c", RTDE_PROBE], capture_output=True, text=True, timeout=30)
        assert probe.returncode == 0, probe.stderr
        got = json.loads(probe.stdout)
    finally:
        server.send_signal(signal.SIGINT)
        server.communicate(timeout=20)
    stamps = np.array([g[0] for g in got])
    assert np.unique(stamps).size >= 50 and np.all(np.diff(stamps) >= 0)  # (a period may read the last again)
    # the joints are the log's at the controller's time: the replay's timestamp starts at 1000 s plus log time
    for stamp, q, _qd in got[::10]:
        i = int(round((stamp - 1000.0) * 1000))
        assert np.allclose(q, demo.q[:, i], atol=1e-9)


# --- the watch against a replay -------------------------------------------------------------------------

def _watch(model, server, duration, record, worker=False, **setup):
    docs: list[dict] = []
    notes: list[str] = []
    rtde_at = setup.pop("rtde", server.rtde_at if server is not None else None)
    rdt_at = setup.pop("rdt_at", server.rdt_at if server is not None else None)
    config = setup.pop("rdt_config", server.config_url if server is not None else None)
    w = Watch(model, RunOptions(residual=False), WatchSetup(rdt=rdt_at, rtde=rtde_at, rdt_config=config,
                                                            duration_s=duration, **setup),
              record, emit=docs.append, say=notes.append, worker=worker)
    w.run()
    result = w.finish()
    return w, result, docs, notes


def test_watch_outputs_alarm_datagram_register_and_command(tmp_path, model, demo):
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind((LOOP, 0))
    listener.settimeout(0.5)
    marks = tmp_path / "alarms.txt"
    server = _replay(demo, model, duration_s=3.5)
    try:
        w, _, docs, _ = _watch(model, server, 4.0, None, alarm_udp=Address(LOOP, listener.getsockname()[1]),
                               register=64, on_alarm=f"sh -c 'echo \"$COLLIDE_ALARM\" >> {marks}'")
    finally:
        server.stop()
    datagrams = []
    try:
        while True:
            datagrams.append(json.loads(listener.recv(65536)))
    except TimeoutError:
        pass
    listener.close()
    alarms = [d for d in docs if d["kind"] == "alarm"]
    assert alarms, "the demo's first push is 1 s in"
    assert [d for d in datagrams if d["kind"] == "alarm"] == alarms
    assert ("input_bit_register_64", True) in [(name, value) for _, name, value in server.stats.registers]
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and (not marks.exists() or not marks.read_text().strip()):
        time.sleep(0.05)
    assert json.loads(marks.read_text().splitlines()[0])["kind"] in ("alarm", "fault")


# --- faults -----------------------------------------------------------------------------------------------

class FakeSensor:
    """An RDT sensor that answers a start request with the datagrams given (then falls silent)."""

    def __init__(self, datagrams: list[bytes], period_s: float = 0.001) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LOOP, 0))
        self.sock.settimeout(120.0)  # (a cold start compiles the kernels first: seconds)
        self.at = Address(LOOP, self.sock.getsockname()[1])
        self.datagrams, self.period_s = datagrams, period_s
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        try:
            data, peer = self.sock.recvfrom(64)
        except OSError:
            return
        if rdt.parse_request(data) is None:
            return
        start = time.monotonic()
        for k, d in enumerate(self.datagrams):  # on the sensor's own clock: datagram k at k periods
            wait = start + k * self.period_s - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            try:
                self.sock.sendto(d, peer)
            except OSError:
                return  # (closed: the test is over)

    def close(self) -> None:
        self.sock.close()


def _records(model, demo, start: int, count: int, status=0, seq0: int | None = None) -> list[bytes]:
    counts = rdt.Calibration(1_000_000, 1_000_000).to_counts(demo.wrench[start:start + count])
    seq = np.arange(count) + (start + 1 if seq0 is None else seq0)
    return [rdt.encode(seq[k:k + 1], np.array([7 * (start + k)]), np.array([status]), counts[k:k + 1])
            for k in range(count)]


def test_sensor_faults_are_counted_said_and_never_stop_the_watch(tmp_path, model, demo):
    good = _records(model, demo, 0, 1500)
    bad = [b"\x00" * 35, b""]  # not a whole record
    repeated = [good[99]]
    reordered = [good[95]]
    faulty = _records(model, demo, 1500, 5, status=0x20000000)
    warned = _records(model, demo, 1505, 5, status=rdt.MONITOR_WARNING)
    # good records, a malformed pair, a repeat, a late one, 3 skipped, faulty and warned ones, then silence
    datagrams = good[:100] + bad + repeated + reordered + good[103:1500] + faulty + warned
    sensor = FakeSensor(datagrams)
    server = _replay(demo, model, duration_s=3.0)
    try:
        w, _, docs, notes = _watch(model, None, 2.5, None, rdt_at=sensor.at, rtde=server.rtde_at,
                                   counts=(1_000_000.0, 1_000_000.0))
    finally:
        server.stop()
        sensor.close()
    c = w.counts
    assert (c.malformed, c.repeated, c.reordered, c.lost) == (2, 1, 1, 3)  # 100 again, 96 late, 101-103 missing
    assert c.status_faults == 5 and c.status_warnings == 5
    causes = [d["cause"] for d in docs if d["kind"] == "fault"]
    assert "malformed" in causes and "status" in causes
    assert causes[-1] == "sensor_lost"  # the silence after the last record: a guard never holds the last wrench
    assert any("monitor condition" in n for n in notes)
    assert c.samples > 0


def test_controller_reconnects_with_back_off(tmp_path, model, demo):
    port = _free_port()
    sensor = FakeSensor(_records(model, demo, 0, 3000))
    late: dict = {}

    def start_controller_later() -> None:
        time.sleep(0.4)  # the watch tries at 0 and 0.25 s, then at 0.75 s
        late["server"] = Replay(demo, model, Address(LOOP, 0), Address(LOOP, port), Address(LOOP, 0))
        late["server"].start()

    threading.Thread(target=start_controller_later, daemon=True).start()
    try:
        w, _, docs, notes = _watch(model, None, 2.6, None, rdt_at=sensor.at, rtde=Address(LOOP, port),
                                   counts=(1_000_000.0, 1_000_000.0))
    finally:
        sensor.close()
        if "server" in late:
            late["server"].stop()
    lost = [d for d in docs if d.get("cause") == "controller_lost"]
    assert len(lost) == 1 and "could not be reached" in lost[0]["message"] and lost[0]["stop"] is False
    assert any("connected again" in n for n in notes)
    assert w.counts.packages > 0


@pytest.mark.slow
@pytest.mark.parametrize("ctrl_c", [False, True], ids=["SIGTERM to the watch", "Ctrl-C to its process group"])
def test_a_signal_closes_the_recording_and_writes_the_events(tmp_path, model, demo, ctrl_c):
    # Ctrl-C on a terminal reaches the watch's own processes too (the recorder, the locator, the live view):
    # they leave the ending to the watch, which closes each in turn
    from mcap.reader import make_reader

    server = _replay(demo, model)
    out = tmp_path / "watch"
    view = ["--foxglove", str(_free_port())] if ctrl_c else []
    try:
        watch = subprocess.Popen([*COLLIDE, "watch", "-m", str(MODEL_PATH), "--rdt", str(server.rdt_at), "--rtde",
                                  str(server.rtde_at), "--rdt-config", server.config_url, "-o", str(out), *view],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and server.stats.records < 4000:
            time.sleep(0.1)
        if ctrl_c:
            os.killpg(watch.pid, signal.SIGINT)
        else:
            watch.send_signal(signal.SIGTERM)
        stdout, stderr = watch.communicate(timeout=60)
    finally:
        server.stop()
    assert watch.returncode == 0, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert any(json.loads(line)["kind"] == "alarm" for line in stdout.splitlines())
    with open(out / "watch.mcap", "rb") as fh:
        topics = {ch.topic for _, ch, _ in make_reader(fh).iter_messages()}
    assert {"/joint_states", "/wrench", "/collide/rdt", "/collide/rtde", "/collide/alarms"} <= topics
    events = json.loads((out / "events.json").read_text())
    assert events["source"]["kind"] == "watch" and events["summary"]["detected"] >= 1
    assert "collide run" in events["summary"]["rerun"]
    assert not [p for p in out.iterdir() if p.name.endswith(".part")]


@pytest.mark.slow
@pytest.mark.xdist_group("rtde-port-30004")
def test_help_examples_run_as_written_and_the_recording_gives_the_watch_s_events(tmp_path):
    """`collide replay --help`'s example and `collide watch --help`'s, each as printed, on loopback: the demo's
    four pushes alarmed and ended, and `collide run --causal` on the recording finds the same events."""
    import re

    def example(command: str) -> list[str]:
        text = subprocess.run([*COLLIDE, command, "--help"], capture_output=True, text=True,
                              env=dict(os.environ, COLUMNS="400")).stdout
        joined = re.sub(r"\\\s*\n\s*", " ", text.split("Example")[1])
        return re.search(rf"collide {command} .*", joined).group(0).split()

    replay_args, watch_args = example("replay"), example("watch")
    replay = subprocess.Popen([*COLLIDE, *replay_args[1:]], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        assert "serving" in replay.stderr.readline()
        watch = subprocess.run([*COLLIDE, *watch_args[1:-1], str(tmp_path / "watch-out")], cwd=ROOT,
                               capture_output=True, text=True, timeout=90)
    finally:
        replay.communicate(timeout=30)
    assert watch.returncode == 0, watch.stderr
    assert replay.returncode == 0
    docs = [json.loads(line) for line in watch.stdout.splitlines()]
    alarms = [d for d in docs if d["kind"] == "alarm"]
    ends = [d for d in docs if d["kind"] == "end"]
    events = json.loads((tmp_path / "watch-out" / "events.json").read_text())
    counts = events["summary"]["watch"]
    assert counts["lost"] == 0 and counts["malformed"] == 0 and counts["samples"] > 9000
    assert len(alarms) == len(ends) == len(events["events"]) == 4  # the demo's four pushes
    for a in alarms:  # the datagram's fields (CONVENTIONS, "Live streams")
        assert {"kind", "event", "t", "t_ns", "host_ns", "link", "force", "point"} <= set(a)
        assert a["link"] is not None and len(a["point"]) == 3 and a["force"] > 10
    assert [e["event"] for e in ends] == [e["id"] for e in events["events"]] == [f"e{k}" for k in range(1, 5)]
    # the recording computes the same events again, as `collide run --causal` with the watch's filter would
    from ftcollide.run import locate_input
    from ftcollide.stages.compensate.options import CompensationOptions
    from ftcollide.stages.options import DerivativeOptions

    filt = events["derivatives"]
    options = RunOptions(compensation=CompensationOptions(derivatives=DerivativeOptions(
        filt["window_s"], filt["order"], causal=True)))
    again, _, _, _ = locate_input(tmp_path / "watch-out" / "watch.mcap", load_model(MODEL_PATH), options)
    assert len(again["events"]) == 4
    for live, rerun in zip(events["events"], again["events"], strict=True):
        assert live["link"] == rerun["link"]
        assert np.linalg.norm(np.subtract(live["point"], rerun["point"])) < 1e-4
        assert live["t_alarm"] == pytest.approx(rerun["t_alarm"], abs=1e-9)


def test_first_crossing_picks_what_choose_contact_picks(model):
    """The alarm's first point (one line, plain arithmetic; and compiled, from the reading in S at the joints) is
    the full search's, on random lines near the arm, with a sensor mounted turned and off the base's origin."""
    from ftcollide.robot.kinematics import forward_kinematics
    from ftcollide.robot.model import SensorMount
    from ftcollide.stages.alarm_point import AlarmPoint
    from ftcollide.stages.locate import body_frame_wrench, check_surfaces, choose_contact, first_crossing

    mounted = model.with_sensor(SensorMount.from_pose([0.01, -0.02, -0.03], [0.1, -0.2, 0.3]))
    T = np.asarray(mounted.sensor.T_B_S)
    compiled = {c: AlarmPoint(mounted, c) for c in ("push", "pull")}
    rng = np.random.default_rng(7)
    bodies = check_surfaces(model)
    hits = misses = 0
    for _ in range(150):
        q = rng.uniform(-1.5, 1.5, (1, model.n_joints))
        R, o = forward_kinematics(model, q)
        p = o[0, rng.integers(1, model.n_joints + 1)] + rng.normal(0, 0.05, 3)
        f = rng.normal(size=3)
        w = np.r_[30 * f / np.linalg.norm(f), np.cross(p, 30 * f / np.linalg.norm(f))][None]
        for contact in ("push", "pull"):
            wb = {b: np.concatenate(body_frame_wrench(R[:, b], o[:, b], w[:, :3], w[:, 3:]), axis=1) for b in bodies}
            full = choose_contact(model, wb, (R[0], o[0]), contact, 0.0)
            quick = first_crossing(model, R[0], o[0], w[0, :3], w[0, 3:], contact)
            f_S = T[:3, :3].T @ w[0, :3]  # the same wrench as the sensor reads it
            reading = np.r_[f_S, T[:3, :3].T @ (w[0, 3:] - np.cross(T[:3, 3], w[0, :3]))]
            fast = compiled[contact](q[0], reading)
            if full.body[0] < 0:
                assert quick is None and fast is None
                misses += 1
            else:
                assert quick is not None and quick[0] == full.body[0]
                assert np.allclose(quick[1], full.point[0], atol=1e-9)
                assert fast is not None and fast[0] == full.body[0]
                assert np.allclose(fast[1], full.point[0], atol=1e-9)
                hits += 1
    assert hits > 50 and misses > 20  # both kinds of line were drawn


def test_the_kernel_stamps_each_datagram_and_package_between_its_send_and_its_read():
    """The watch's receive stamps are the kernel's (`rtde.received_ns`, on CLOCK_MONOTONIC): a UDP datagram's
    and a TCP package's header lie after their send and before the read, however long the reader waits."""
    from ftcollide.live import rtde

    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    assert rtde.kernel_stamps(udp)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for _ in range(100):  # Linux turns its receive stamps on a moment after the first socket asks (deferred
        sender.sendto(b"warm", udp.getsockname())  # work); until then it stamps at the read
        time.sleep(0.01)
        _, ancillary, _, _ = udp.recvmsg(65536, 64)
        stamp = rtde.received_ns(ancillary)
        if stamp is not None and stamp < time.monotonic_ns() - 5_000_000:
            break
    before = time.monotonic_ns()
    sender.sendto(b"x" * 36, udp.getsockname())
    time.sleep(0.05)  # a reader late by 50 ms: its own clock would put the datagram that late
    data, ancillary, _, _ = udp.recvmsg(65536, 64)
    read = time.monotonic_ns()
    stamp = rtde.received_ns(ancillary)
    assert data == b"x" * 36 and stamp is not None
    assert before - 1_000_000 <= stamp <= before + 20_000_000 < read  # (1 ms: the two clocks' difference read twice)

    server = socket.create_server(("127.0.0.1", 0))
    client = socket.create_connection(server.getsockname())
    peer, _ = server.accept()
    assert rtde.kernel_stamps(client)
    before = time.monotonic_ns()
    peer.sendall(rtde.package(rtde.TEXT_MESSAGE, b"\x02hi\x00\x01"))
    time.sleep(0.05)
    kind, body, stamp = rtde.read_stamped(client, True)
    read = time.monotonic_ns()
    assert kind == rtde.TEXT_MESSAGE and body == b"\x02hi\x00\x01" and stamp is not None
    assert before - 1_000_000 <= stamp <= before + 20_000_000 < read
    for s in (udp, sender, client, peer, server):
        s.close()


@pytest.mark.parametrize("drift_ppm", [0.0, 100.0, -50.0])
def test_a_sender_s_clock_is_put_on_the_host_s_through_jittered_delays_its_drift_followed_and_a_restart_taken(
        drift_ppm):
    """`ClockMap` on 1 kHz samples whose receive delays are drawn as measured on loopback (a floor, a long
    tail, rare deliveries below the floor and late ones above): within 15 µs of the floor once 8 s are in,
    with the sender's crystal off by up to 100 ppm (which a minimum over seconds lags by hundreds of µs);
    after the sender's clock jumps by 3 s (a restart), within 15 µs again 1 s later."""
    from ftcollide.live.watch import ClockMap

    rng = np.random.default_rng(7)
    floor_ns = 100_000
    clock = ClockMap()
    errors, after_jump = [], []
    base = 5_000_000_000_000  # the host's clock at the sender's zero
    jump_at = 20_000
    for k in range(30_000):  # 30 s at 1 kHz
        host_true = base + k * 1_000_000  # when the sample was taken, on the host's clock
        sender = int(round((k * 1_000_000) * (1 + drift_ppm * 1e-6)))
        if k >= jump_at:
            sender -= 3_000_000_000
        delay = floor_ns + rng.gamma(2.0, 30_000.0)
        u = rng.random()
        if u < 1e-3:
            delay -= 80_000  # (a delivery faster than the usual floor)
        elif u < 1.1e-2:
            delay += 1_000_000
        clock.see(sender, host_true + int(delay))
        truth = host_true + floor_ns - sender  # host ≈ sender + offset for the fastest usual delivery
        if 8_000 <= k < jump_at:
            errors.append(clock.offset - truth)
        elif k >= jump_at + 1_000:
            after_jump.append(clock.offset - truth)
    errors, after_jump = np.abs(errors), np.abs(after_jump)
    assert errors.max() < 15_000, errors.max()
    assert after_jump.max() < 15_000, after_jump.max()
