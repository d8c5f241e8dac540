"""The live guard on loopback (a section of `make bench`): `collide replay` of a MuJoCo recording (in this
process: its send time of every record is known) to `collide watch` (a process of its own, as in a cell),
the alarms received here as UDP datagrams.

Alarm latency: from the send of the record where the offline ``--causal`` run of the same log puts its
alarm to the receipt of the watch's alarm datagram (both on CLOCK_MONOTONIC), so it is what the wire, the
watch's computation and its output add, not the detector's own delay. CPU: the watch's user and system time
(its locate process apart) over the watch's length, as a share of one core. Resident memory: after start-up
and at the end.
"""

from __future__ import annotations

import json
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from common import MODEL_PATH

from ftcollide.robot.load import load_model

COLLIDE = [sys.executable, "-m", "ftcollide.cli"]
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # (Linux; the name is not in every Python's socket module)


def _proc_times(pid: int) -> float:
    """User + system CPU seconds of a process (not its children)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / 100.0  # utime, stime in clock ticks (100 Hz on Linux)


def _rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _offline(model, log: Path):
    from ftcollide.options import RunOptions
    from ftcollide.run import locate_input
    from ftcollide.stages.compensate.options import CompensationOptions
    from ftcollide.stages.options import DerivativeOptions
    from ftcollide.stages.tuning import DEFAULT

    options = RunOptions(compensation=CompensationOptions(derivatives=DerivativeOptions(
        DEFAULT.window_s, DEFAULT.order, causal=True)))
    report, _, _, _ = locate_input(log, model, options)
    return report["events"]


def _viewer(port: int, seconds: float, stall: bool = False) -> subprocess.Popen | None:
    """Foxglove's own client on the watch's live view (tests/js/check_live.mjs), or None without Node.js."""
    js = Path(__file__).resolve().parents[1] / "tests" / "js"
    if shutil.which("node") is None or shutil.which("npm") is None:
        return None
    if not (js / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        subprocess.run(["npm", "ci", "--no-audit", "--no-fund", "--silent"], cwd=js, check=True, timeout=300)
    return subprocess.Popen(["node", str(js / "check_live.mjs"), f"ws://127.0.0.1:{port}", f"{seconds:.0f}",
                             *(["--stall"] if stall else [])], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _one(model, log: Path, rate_hz: float, tmp: Path, viewers: str = "none") -> dict:
    """One watch of the replayed log; ``viewers``: none, a viewer reading the live view ("reading"), or one
    reading beside a client that subscribes and then reads nothing ("stalled")."""
    from ftcollide.live.replay import Address, Replay, load_replay, resampled

    served = load_replay(log, model)
    if abs(served.rate_hz - rate_hz) > 1e-6 * rate_hz:
        served = resampled(served, rate_hz)
    offline_log = tmp / f"offline-{rate_hz:.0f}.parquet"
    # the offline run reads the log as served: the joints and the velocities the controller sends, at the
    # wrench's rate (the watch gets them at 500 Hz)
    cols = {"t": served.t, **{f"q{k + 1}": served.q[k] for k in range(model.n_joints)},
            **{f"dq{k + 1}": served.dq[k] for k in range(model.n_joints)},
            **{a: served.wrench[:, i] for i, a in enumerate(("fx", "fy", "fz", "mx", "my", "mz"))}}
    pq.write_table(pa.table(cols), offline_log)
    offline = _offline(model, offline_log)
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(1.0)
    # the kernel's receive stamp (CLOCK_REALTIME, put on CLOCK_MONOTONIC): no wait for this process's
    # interpreter, which the replay's threads share, is counted in the latency
    listener.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    got: list[tuple[int, dict]] = []
    done = threading.Event()

    def listen() -> None:
        while not done.is_set():
            try:
                data, ancillary, _, _ = listener.recvmsg(65536, 256)
            except TimeoutError:
                continue
            realtime_to_monotonic = time.time_ns() - time.monotonic_ns()
            stamp = time.monotonic_ns()
            for level, kind, value in ancillary:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                    sec, nsec = struct.unpack("qq", value[:16])
                    stamp = sec * 1_000_000_000 + nsec - realtime_to_monotonic
            got.append((stamp, json.loads(data)))

    threading.Thread(target=listen, daemon=True).start()
    server = Replay(served, model, Address("127.0.0.1", 0), Address("127.0.0.1", 0), Address("127.0.0.1", 0))
    sys.setswitchinterval(0.0002)  # the replay's threads hand the interpreter on promptly: records leave on time
    server.start()
    out = tmp / f"watch-{rate_hz:.0f}-{viewers}"
    span = float(served.t[-1] - served.t[0])
    port = _free_port()
    view = ["--foxglove", f"127.0.0.1:{port}"] if viewers != "none" else []
    watch = subprocess.Popen([*COLLIDE, "watch", "-m", str(MODEL_PATH), "--rdt", str(server.rdt_at), "--rtde",
                              str(server.rtde_at), "--rdt-config", server.config_url, "--alarm-udp",
                              f"127.0.0.1:{listener.getsockname()[1]}", "--duration", f"{span + 2:.1f}", "-o",
                              str(out), *view], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while server.stats.started_ns is None and time.monotonic() < deadline:
        time.sleep(0.05)
    clients = [] if viewers == "none" else [_viewer(port, span + 60)] + (
        [_viewer(port, span + 60, stall=True)] if viewers == "stalled" else [])
    time.sleep(5.0)
    cpu0, wall0, rss0 = _proc_times(watch.pid), time.monotonic(), _rss_mib(watch.pid)
    behind_said = 0.0
    while not server.wait(1.0):
        rss1 = _rss_mib(watch.pid)
        cpu1, wall1 = _proc_times(watch.pid), time.monotonic()
        elapsed = (time.monotonic_ns() - (server.stats.started_ns or time.monotonic_ns())) * 1e-9
        due = min(int(elapsed * rate_hz), served.t.size)
        if due and server.stats.records < 0.99 * due and elapsed - behind_said >= 30.0:
            behind_said = elapsed  # (where a replay falls behind its pace, and how fast, for the record)
            print(f"  {rate_hz:.0f} Hz, {elapsed:.0f} s in: the replay has served {server.stats.records:,} of the "
                  f"{due:,} records due", file=sys.stderr, flush=True)
    _, stderr = watch.communicate(timeout=600)
    done.set()
    server.stop()
    if watch.returncode != 0:
        raise RuntimeError(f"collide watch failed: {stderr}")
    seen = None
    for k, client in enumerate(clients):
        if client is None:
            continue
        if k == 0:
            seen = json.loads(client.communicate(timeout=120)[0])
        else:
            client.kill()  # (the stalled one reads nothing, the server's close included)
            client.wait()
    report = json.loads((out / "events.json").read_text())
    counts = report["summary"]["watch"]
    # each offline alarm's record → the live alarm datagram received nearest after its send
    sent = server.stats.sent_ns
    alarms = [(ns, d) for ns, d in got if d["kind"] == "alarm"]
    latencies, matched = [], set()
    for e in offline:
        if e.get("t_alarm") is None:
            continue
        k = int(round((e["t_alarm"] - served.t[0]) * rate_hz))
        if k >= sent.size or sent[k] == 0:
            continue
        near = [(ns - sent[k], i) for i, (ns, _) in enumerate(alarms) if -5e8 < ns - sent[k] < 5e8 and i not in matched]
        if near:
            lag, i = min(near, key=lambda x: abs(x[0]))
            matched.add(i)
            latencies.append(lag / 1e6)
    # the watch's final events against the offline ones, matched by onset
    live = report["events"]
    t_shift = live[0]["t_onset"] - offline[0]["t_onset"] if live and offline else 0.0
    # on the link (where it was touched), and in B at each run's own peak sample (a flat peak's noise moves that
    # sample, and the arm moves in between)
    diffs, diffs_b = [], []
    for e in offline:
        near = [x for x in live if abs(x["t_onset"] - t_shift - e["t_onset"]) < 0.05]
        if near and e["point"] is not None and near[0]["point"] is not None:
            diffs_b.append(1000 * float(np.linalg.norm(np.subtract(near[0]["point"], e["point"]))))
            if near[0]["link"] == e["link"]:
                diffs.append(1000 * float(np.linalg.norm(np.subtract(near[0]["point_link"], e["point_link"]))))
            else:
                diffs.append(np.inf)
    rerun = out / "rerun"
    subprocess.run(report["summary"]["rerun"].replace("collide ", " ".join(COLLIDE) + " ", 1).split()
                   + ["--no-mcap"], capture_output=True, check=True)
    again = json.loads((rerun / "events.json").read_text())["events"]
    same = len(again) == len(live) and all(
        (a["point"] is None) == (b["point"] is None) and (a["point"] is None or np.allclose(a["point"], b["point"],
                                                                                            atol=1e-7))
        for a, b in zip(again, live, strict=False))
    # each alarm (its datagram's send on the watch) to its first marker and its log line at the viewer
    to_marker, to_log = [], []
    if seen is not None:
        for _ns, d in alarms:
            if d.get("point") is None:  # (no first point to draw: its markers come at its end)
                continue
            marks = [int(m["received"]) for m in seen["markers"] if m["id"] == f"event/{d['event']}"]
            logs = [int(x["received"]) for x in seen["logs"] if x["message"].startswith(f"alarm {d['event']}: ")]
            if marks:
                to_marker.append((min(marks) - d["host_ns"]) / 1e6)
            if logs:
                to_log.append((min(logs) - d["host_ns"]) / 1e6)
    return {"rate": rate_hz, "viewers": viewers, "to_marker": np.array(to_marker), "to_log": np.array(to_log),
            "view_defects": None if seen is None else seen["defects"], "latency": np.array(latencies),
            "offline": len([e for e in offline if e.get("t_alarm")]),
            "alarms": len(alarms), "matched": len(matched), "false": len(alarms) - len(matched),
            "diffs": np.array(diffs), "diffs_b": np.array(diffs_b), "cpu": (cpu1 - cpu0) / max(wall1 - wall0, 1e-9),
            "rss": (rss0, rss1), "backlog": counts.get("record_backlog_max", 0),
            "lost": counts["lost"], "records": counts["records"], "served": server.stats.records,
            "send_errors": server.stats.send_errors, "send_error": server.stats.send_error,
            "rerun_same": same, "rerun_n": len(again),
            "live_n": len(live)}


def _follow_one(model, rec, tmp: Path, chunk_size: int | None) -> np.ndarray:
    """A recording written at its own pace while `collide watch --follow` reads it: each alarm's delay from the
    write of its sample's wrench message to the alarm line's receipt (ms)."""
    from mcap.writer import CompressionType, Writer

    from ftcollide.io.cdr import JOINT_STATE_DEF, WRENCH_STAMPED_DEF, StampedEncoder

    cols = rec.columns
    t = np.asarray(cols["t"])
    q = np.array([cols[f"q{k + 1}"] for k in range(model.n_joints)])
    w = np.array([cols[a] for a in ("fx", "fy", "fz", "mx", "my", "mz")])
    ns = np.round((t - t[0] + 1.0) * 1e9).astype(np.int64)
    path = tmp / f"follow-{chunk_size}.mcap"
    f = open(path, "wb")  # noqa: SIM115 - closed by the writer
    writer = Writer(f, compression=CompressionType.LZ4 if chunk_size else CompressionType.NONE,
                    chunk_size=chunk_size or 1024, use_chunking=chunk_size is not None)
    writer.start(profile="ros2", library="bench")
    cj = writer.register_channel("/joint_states", "cdr", writer.register_schema(
        "sensor_msgs/msg/JointState", "ros2msg", JOINT_STATE_DEF.encode()))
    cw = writer.register_channel("/wrench", "cdr", writer.register_schema(
        "geometry_msgs/msg/WrenchStamped", "ros2msg", WRENCH_STAMPED_DEF.encode()))
    f.flush()
    enc = StampedEncoder(list(model.joint_names))
    written = np.zeros(t.size, dtype=np.int64)
    dq = np.zeros(model.n_joints)
    span = float(t[-1] - t[0])
    watch = subprocess.Popen([*COLLIDE, "watch", "-m", str(MODEL_PATH), "--follow", str(path), "-o",
                              str(tmp / f"follow-out-{chunk_size}"), "--duration", f"{span + 20:.0f}"],
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    got: list[tuple[int, dict]] = []

    def listen() -> None:
        assert watch.stdout is not None
        for line in watch.stdout:
            got.append((time.monotonic_ns(), json.loads(line)))

    reader = threading.Thread(target=listen, daemon=True)
    reader.start()
    time.sleep(3.0)  # the watch's start-up
    start = time.monotonic_ns()
    for k in range(t.size):
        due = start + int((t[k] - t[0]) * 1e9)
        now = time.monotonic_ns()
        if due > now:
            time.sleep((due - now) * 1e-9)
        stamp = int(ns[k])
        if k % 2 == 0:  # the joints at 500 Hz
            writer.add_message(cj, log_time=stamp, publish_time=stamp, data=enc.joint_state(stamp, q[:, k], dq))
        writer.add_message(cw, log_time=stamp, publish_time=stamp, data=enc.wrench(stamp, w[:, k]))
        f.flush()
        written[k] = time.monotonic_ns()
    writer.finish()
    f.close()
    watch.wait(timeout=120)
    reader.join(10)
    lags = []
    for host, doc in got:
        if doc["kind"] == "alarm":
            k = int(np.searchsorted(ns, doc["t_ns"]))
            if k < ns.size and ns[k] == doc["t_ns"]:
                lags.append((host - written[k]) / 1e6)
    return np.array(lags)


def bench_follow() -> None:
    """`collide watch --follow` on a recording written at its own pace: chunked (64 KiB chunks) and not."""
    from ftcollide.sim.campaigns import overlapping_pairs

    model = load_model(MODEL_PATH)
    rec, _groups = overlapping_pairs(model, 0, 3, seed=43, spacing_s=10.0)
    print("\n## Following a recording as it is written: a MuJoCo recording of the AUBO-i5 "
          f"({rec.columns['t'][-1]:.0f} s, 3 pushes) written at its own pace (joints 500 Hz, wrench 1 kHz) while "
          "`collide watch --follow` reads it; delay from the write of the alarm sample's message to the alarm line")
    print("| writer | alarms | delay median / max ms |")
    print("|---|---|---|")
    with tempfile.TemporaryDirectory() as d:
        for chunk, name in ((None, "no chunks (each message flushed)"), (64 << 10, "64 KiB LZ4 chunks")):
            lags = _follow_one(model, rec, Path(d), chunk)
            shown = f"{np.median(lags):.0f} / {lags.max():.0f}" if lags.size else "–"
            print(f"| {name} | {lags.size} | {shown} |")


def bench_live(quick: bool, rates: tuple[float, ...] = (1000.0, 7000.0),
               viewers: tuple[str, ...] = ("reading", "stalled")) -> None:
    """A replayed MuJoCo recording watched live at 1 kHz and 7 kHz (RTDE at 500 Hz), at each rate without a
    live view, with a viewer on it, and with a viewer beside a client that has stopped reading."""
    from ftcollide.sim.campaigns import overlapping_pairs

    model = load_model(MODEL_PATH)
    n = 6 if quick else 30
    spacing = 10.0 if quick else 20.0
    rec, _groups = overlapping_pairs(model, 0, n, seed=41, spacing_s=spacing)
    minutes = rec.columns["t"][-1] / 60
    print(f"\n## Live guard on loopback: `collide replay` of a MuJoCo recording of the AUBO-i5 ({minutes:.1f} min, "
          f"{n} pushes with 20-400 ms edges, varying while held; the arm moving) to `collide watch` (its own "
          "process), RTDE at 500 Hz; latency from the send of the record the offline --causal run alarms at to "
          "the receipt of the alarm datagram; the live view's clients are Foxglove's own (@foxglove/ws-protocol)")
    print("| RDT rate | live view | latency median / p99 ms | alarms matched / offline | false alarms | final points "
          "vs offline on the link, median / max mm | in B at each peak, median / max mm | watch CPU (one core) | RSS "
          "start / end MiB (the recorder's backlog at most, in 20 ms messages) | records lost | recording re-run | "
          "alarm to its marker / log line at the viewer, median / p99 ms |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    runs = [(rate, v) for rate in rates for v in ("none", *(v for v in viewers if v != "none"))]
    shown = {"none": "none", "reading": "a viewer", "stalled": "a viewer + a stalled client"}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        log = tmp / "log.parquet"
        pq.write_table(pa.table(rec.columns), log)
        for rate, viewer in runs:
            r = _one(model, log, rate, tmp, viewer)
            lat = r["latency"]
            lat_s = f"{np.median(lat):.2f} / {np.percentile(lat, 99):.2f}" if lat.size else "–"
            dif = f"{np.median(r['diffs']):.3f} / {r['diffs'].max():.3f}" if r["diffs"].size else "–"
            dif_b = f"{np.median(r['diffs_b']):.3f} / {r['diffs_b'].max():.3f}" if r["diffs_b"].size else "–"
            again = "same events" if r["rerun_same"] else f"{r['rerun_n']} events against {r['live_n']}"
            if viewer == "none":
                at_view = "–"
            elif r["view_defects"] is None:
                at_view = "(no Node.js: no viewer)"
            else:
                m, g = r["to_marker"], r["to_log"]
                at_view = (f"{np.median(m):.1f} / {np.percentile(m, 99):.1f} ; {np.median(g):.1f} / "
                           f"{np.percentile(g, 99):.1f} ({m.size} alarms with a first point"
                           + (f"; defects: {r['view_defects']}" if r["view_defects"] else "") + ")") if m.size else "–"
            print(f"| {rate:.0f} Hz | {shown[viewer]} | {lat_s} | {r['matched']} / {r['offline']} | {r['false']} | "
                  f"{dif} | {dif_b} | {100 * r['cpu']:.0f} % | {r['rss'][0]:.0f} / {r['rss'][1]:.0f} "
                  f"(≤ {r['backlog']}) | {r['lost']} of "
                  f"{r['records']:,} | {again} | {at_view} |")
            if r["send_errors"] or r["served"] != r["records"]:
                print(f"  ({rate:.0f} Hz: the replay served {r['served']:,} records, the watch took {r['records']:,}; "
                      f"{r['send_errors']:,} datagrams the kernel refused to send"
                      + (f", the last: {r['send_error']}" if r["send_error"] else "") + ")")

if __name__ == "__main__":
    if "--follow" in sys.argv:
        bench_follow()
    else:
        chosen = tuple(float(a.split("=")[1]) for a in sys.argv if a.startswith("--rate="))
        views = tuple(a.split("=")[1] for a in sys.argv if a.startswith("--viewers="))
        bench_live("--quick" in sys.argv, chosen or (1000.0, 7000.0), views if views else ("reading", "stalled"))
