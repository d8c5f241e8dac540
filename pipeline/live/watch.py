"""A guard on the cell's wires (`collide watch`): the sensor's wrench over RDT, the joints over RTDE, the
causal pipeline (`ftcollide.live.engine.LiveEngine`) on each datagram as it lands, an alarm the moment the
detector fires, the whole watch recorded.

Clocks: the engine runs on the sensor's (``ft_sequence`` at its internal rate), put on the host's
``CLOCK_MONOTONIC`` by the smallest receive delay seen (over the last seconds, so a drifting crystal is
followed); the controller's ``timestamp`` is put on the host's the same way, and so on the sensor's. Each
wrench sample takes the joints at its own time: interpolated between the two controller samples about it
when the later one is in (the cubic through their positions and velocities), else carried on from the
last one with its velocity and acceleration (no look-ahead). A sample
whose joints are older than the controller's silence limit is not computed (the controller is lost).

Faults fail safe: no valid record for the sensor's silence limit (default 20 periods) and a sensor status
other than a monitor warning are alarms of their own (``kind: "fault"``), the stop register is set and the
command run; the controller's loss is said and the connection retried (0.25 s, doubling to 5 s). Lost,
repeated, reordered and malformed datagrams are counted, said, and never stop the watch.

The recording (``watch.mcap``): the samples computed, as ``/joint_states`` (JointState, the joints at each
wrench stamp) and ``/wrench`` (WrenchStamped, in S as read) that `collide run` reads, and every datagram and
data package as received on ``/collide/rdt`` and ``/collide/rtde`` (JSON: the sender's sequence numbers and
clock, the host's receive time in ns), the alarms and faults on ``/collide/alarms``.
"""

from __future__ import annotations

import collections
import itertools
import json
import math
import multiprocessing
import os
import queue
import select
import shlex
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..base.errors import InputError
from ..options import RunOptions
from ..robot.model import RobotModel
from . import rdt, rtde
from .engine import Alarm, LiveEngine
from .replay import Address

if TYPE_CHECKING:
    from .view import ViewProcess

LOST_PERIODS = 20  # the sensor's silence, in its periods, that is a fault
START_GRACE_S = 1.0  # how long the first record may take to come
BACKOFF_S = (0.25, 5.0)  # the controller's reconnection: first wait, doubling up to
CLOCK_WINDOW_NS = 100_000_000  # the receive delay's minimum is taken in windows this long,
CLOCK_WINDOWS = 80  # a line fitted through the last this many windows' minimums (8 s)
CLOCK_STEP_NS = 5_000_000  # a window's minimum this far off the line: the sender's clock jumped, fitted anew
OUTPUTS = ("timestamp", "actual_q", "actual_qd")
FAST_NS = 500_000  # a sensor whose period is shorter than this (faster than 2 kHz) is computed in batches,
BATCH_NS = 1_000_000  # of this span (its overhead shared); a slower one sample by sample. (2 ms batches at 7 kHz:
# 50 % of a core against 52 % in the live bench, for 1.2 ms more latency: not worth it)
EXTRAPOLATE_NS = 3_000_000  # how far past the last controller sample the joints are carried on (else waited for)
RECORD_NS = 20_000_000  # what was received and computed goes to the recorder this often
JOINT_RING = 4096  # the controller samples kept for the joints' interpolation (seconds of them)
RECENT = 64  # the controller samples a batch of wrench samples is interpolated in at once
FEW = 3  # a batch of at most this many samples is interpolated one by one


def parse_address(text: str, default_port: int, what: str, host_default: str | None = None) -> Address:
    """``HOST[:PORT]`` (or ``PORT`` alone when ``host_default`` is given)."""
    text = text.strip()
    if host_default is not None and text.isdigit():
        host, port = host_default, text
    else:
        host, _, port = text.rpartition(":") if ":" in text else (text, "", "")
    try:
        number = int(port) if port else default_port
        if not 0 <= number < 65536 or not host:
            raise ValueError
    except ValueError:
        raise InputError(what, "", f"HOST[:PORT] (a port 0-65535), got {text!r}") from None
    return Address(host, number)


class ClockMap:
    """A sender's clock put on the host's: the smallest receive delay (host − sender) of each `CLOCK_WINDOW_NS`,
    and a straight line fitted through the last `CLOCK_WINDOWS` of them, evaluated at the last sender time seen.

    One window's minimum rests on the few fastest deliveries and wanders by tens of µs; the line averages 80
    of them and follows a crystal's drift (a sensor's clock 100 ppm slow adds 100 µs a second to the delay,
    which minimums over seconds lag). Until three windows are in, the smallest delay so far. A window whose
    minimum is `CLOCK_STEP_NS` off the line (the sender restarted, its clock reset) starts the fit anew."""

    def __init__(self) -> None:
        self.minimums: collections.deque[tuple[int, int]] = collections.deque(maxlen=CLOCK_WINDOWS)
        self.window: tuple[int, int] | None = None  # this window's smallest delay so far: (sender ns, delay)
        self.window_end = 0
        self.line: tuple[int, float, float] | None = None  # (sender ns x0, delay at x0, slope)
        self.last_sender = 0

    def see(self, sender_ns: int, host_ns: int, latest_ns: int | None = None) -> None:
        """A sample sent at ``sender_ns`` (the sender's clock) received at ``host_ns``; ``latest_ns``: the
        sender's latest time when later than this sample's (a batch's fastest delivery seen for it)."""
        delay = host_ns - sender_ns
        self.last_sender = sender_ns if latest_ns is None else latest_ns
        if host_ns >= self.window_end:
            if self.window is not None:
                self._close(self.window)
            self.window = None
            self.window_end = host_ns + CLOCK_WINDOW_NS
        if self.window is None or delay < self.window[1]:
            self.window = (sender_ns, delay)

    def _close(self, window: tuple[int, int]) -> None:
        if self.line is not None and abs(self._at(window[0]) - window[1]) > CLOCK_STEP_NS:
            self.minimums.clear()
            self.line = None
        self.minimums.append(window)
        if len(self.minimums) < 3:
            return
        x0, y0 = self.minimums[0]
        x = np.array([m[0] - x0 for m in self.minimums], dtype=np.float64)
        y = np.array([m[1] - y0 for m in self.minimums], dtype=np.float64)
        xm, ym = float(x.mean()), float(y.mean())
        spread = float(((x - xm) ** 2).sum())
        slope = float(((x - xm) * (y - ym)).sum()) / spread if spread > 1e12 else 0.0  # (a sender time that stood)
        self.line = (x0 + int(xm), y0 + ym, slope)

    def _at(self, sender_ns: int) -> float:
        assert self.line is not None
        x0, y0, slope = self.line
        return y0 + slope * (sender_ns - x0)

    @property
    def offset(self) -> int:
        """host ≈ sender + offset (ns), at the last sender time seen."""
        if self.line is not None:
            return int(round(self._at(self.last_sender)))
        kept = [d for _, d in self.minimums] + ([self.window[1]] if self.window is not None else [])
        return min(kept) if kept else 0


class JointTrack:
    """The last controller samples (times on the engine's clock, ns), and the joints at a wrench's time."""

    def __init__(self, n: int) -> None:
        self.t: collections.deque[int] = collections.deque(maxlen=JOINT_RING)
        self.q: collections.deque[np.ndarray] = collections.deque(maxlen=JOINT_RING)
        self.qd: collections.deque[np.ndarray] = collections.deque(maxlen=JOINT_RING)
        self.n = n

    def add(self, t_ns: int, q: np.ndarray, qd: np.ndarray) -> None:
        if self.t and t_ns <= self.t[-1]:
            return  # (a controller sample not after the last: its time was mapped back by a clock update)
        self.t.append(t_ns)
        self.q.append(q)
        self.qd.append(qd)

    def at(self, t_ns: int, stale_ns: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The joints and their velocities at ``t_ns``, or None when the last sample is older than ``stale_ns``:
        between two samples the cubic (Hermite) through both positions and velocities; after the last, carried
        on with its velocity and the acceleration of the last two (no look-ahead either way)."""
        if not self.t:
            return None
        last = self.t[-1]
        if t_ns >= last:
            if t_ns - last > stale_ns:
                return None
            dt = (t_ns - last) * 1e-9
            if len(self.t) < 2:
                return self.q[-1] + self.qd[-1] * dt, self.qd[-1]
            acc = (self.qd[-1] - self.qd[-2]) / ((last - self.t[-2]) * 1e-9)
            return self.q[-1] + dt * (self.qd[-1] + 0.5 * dt * acc), self.qd[-1] + dt * acc
        k = len(self.t) - 1
        while k > 0 and self.t[k - 1] > t_ns:
            k -= 1
        if k == 0:
            return None  # (before every sample held: not known)
        a, b = self.t[k - 1], self.t[k]
        h = (b - a) * 1e-9
        s = (t_ns - a) / (b - a)
        q0, q1, v0, v1 = self.q[k - 1], self.q[k], self.qd[k - 1], self.qd[k]
        s2, s3 = s * s, s * s * s
        q = (2 * s3 - 3 * s2 + 1) * q0 + (s3 - 2 * s2 + s) * h * v0 + (3 * s2 - 2 * s3) * q1 + (s3 - s2) * h * v1
        return q, v0 + s * (v1 - v0)


    def at_many(self, t_ns: np.ndarray, stale_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`at` for each of ``t_ns`` (in order): ``(q (n, N), qd (n, N), known (N,))``, the same values
        computed at once on the recent samples (at most `RECENT`; a time before them: one by one)."""
        N = t_ns.size
        q = np.empty((self.n, N))
        qd = np.empty((self.n, N))
        known = np.zeros(N, dtype=bool)
        if N == 0 or not self.t:
            return q, qd, known
        if N <= FEW:  # (a sample or two: one by one is cheaper than setting up the arrays)
            for i in range(N):
                got = self.at(int(t_ns[i]), stale_ns)
                if got is not None:
                    q[:, i], qd[:, i] = got
                    known[i] = True
            return q, qd, known
        m = 0  # the samples from the last one at or before the batch's first time on (and one more, for the
        first = int(t_ns[0])  # acceleration), at most RECENT
        for t in reversed(self.t):
            m += 1
            if t <= first or m >= RECENT:
                break
        m = min(m + 1, len(self.t))
        T = np.fromiter(itertools.islice(reversed(self.t), m), dtype=np.int64, count=m)[::-1]
        Q = np.array(list(itertools.islice(reversed(self.q), m))[::-1])  # (m, n)
        V = np.array(list(itertools.islice(reversed(self.qd), m))[::-1])
        k = np.searchsorted(T, t_ns, side="right")  # T[k − 1] <= t < T[k]
        after = k == m
        dt_ns = t_ns - T[-1]
        go = after & (dt_ns <= stale_ns)
        if go.any():
            dt = dt_ns[go] * 1e-9
            if m < 2:
                q[:, go] = Q[-1][:, None] + V[-1][:, None] * dt
                qd[:, go] = np.broadcast_to(V[-1][:, None], (self.n, dt.size))
            else:
                acc = (V[-1] - V[-2]) / ((T[-1] - T[-2]) * 1e-9)
                q[:, go] = Q[-1][:, None] + dt * (V[-1][:, None] + 0.5 * dt * acc[:, None])
                qd[:, go] = V[-1][:, None] + dt * acc[:, None]
            known |= go
        inside = (k > 0) & ~after
        if inside.any():
            j = k[inside]
            a, b = T[j - 1], T[j]
            h = (b - a) * 1e-9
            s = (t_ns[inside] - a) / (b - a)
            s2, s3 = s * s, s * s * s
            q0, q1, v0, v1 = Q[j - 1].T, Q[j].T, V[j - 1].T, V[j].T
            q[:, inside] = ((2 * s3 - 3 * s2 + 1) * q0 + (s3 - 2 * s2 + s) * h * v0 + (3 * s2 - 2 * s3) * q1
                            + (s3 - s2) * h * v1)
            qd[:, inside] = v0 + s * (v1 - v0)
            known |= inside
        for r in np.flatnonzero(k == 0).tolist():  # (older than the recent samples: rare)
            got = self.at(int(t_ns[r]), stale_ns)
            if got is not None:
                q[:, r], qd[:, r] = got
                known[r] = True
        return q, qd, known


@dataclass
class WatchCounts:
    """What a watch received and did."""

    datagrams: int = 0
    records: int = 0
    samples: int = 0  # computed
    lost: int = 0
    repeated: int = 0
    reordered: int = 0
    malformed: int = 0
    status_faults: int = 0
    status_warnings: int = 0
    without_joints: int = 0  # wrench samples whose joints were stale (the controller lost)
    packages: int = 0
    non_finite: int = 0
    reconnects: int = 0
    alarms: int = 0
    faults: dict[str, int] = field(default_factory=dict)
    record_backlog_max: int = 0  # the recorder's messages (20 ms each) not yet taken, at most

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class Controller:
    """The RTDE connection on a thread of its own: samples in a queue, the stop register written on demand,
    reconnection with back-off after a loss (each said through ``say``)."""

    def __init__(self, at: Address, frequency_hz: float, register: int | None, n: int,
                 say: Callable[[str, str], None]) -> None:
        self.at, self.frequency_hz, self.register, self.n = at, frequency_hz, register, n
        self.say = say
        self.samples: collections.deque = collections.deque(maxlen=100_000)
        self.raw: collections.deque = collections.deque(maxlen=100_000)
        self.client: rtde.RtdeClient | None = None
        self.lock = threading.Lock()
        self.latched = False
        self.stop = threading.Event()
        self.connected = threading.Event()
        self.packages = self.non_finite = self.reconnects = 0
        self.version: tuple | None = None
        self.thread = threading.Thread(target=self._run, daemon=True, name="collide-rtde")
        # a byte on this pair for each sample: the watch's loop sleeps on it and on the sensor's socket at once
        self.wake, self._wake = socket.socketpair()
        self.wake.setblocking(False)
        self._wake.setblocking(False)

    @property
    def register_name(self) -> str | None:
        return None if self.register is None else f"input_bit_register_{self.register}"

    def start(self) -> None:
        self.thread.start()

    def set_register(self, value: bool) -> None:
        self.latched = self.latched or value
        name = self.register_name
        with self.lock:
            if name is None or self.client is None:
                return
            try:
                self.client.send_input(name, value)
            except OSError:
                pass  # (the reader finds the loss and reconnects, writing the latched value again)

    def _run(self) -> None:
        wait = BACKOFF_S[0]
        first = True
        while not self.stop.is_set():
            client = rtde.RtdeClient(self.at.host, self.at.port)
            try:
                inputs = [self.register_name] if self.register_name else []
                client.connect(OUTPUTS, self.frequency_hz, inputs)
            except (OSError, rtde.RtdeError) as error:
                client.close()
                if first:
                    self.say("controller_lost", f"the controller at {self.at} could not be reached ({error}); "
                             f"retrying every {wait:g} s and longer")
                    first = False
                if self.stop.wait(wait):
                    return
                wait = min(2 * wait, BACKOFF_S[1])
                continue
            self.version = client.version
            with self.lock:
                self.client = client
            if self.register_name:
                self.set_register(self.latched)
            if not first or self.reconnects:
                self.say("controller_back", f"the controller at {self.at} is connected again")
            first = False
            self.connected.set()
            wait = BACKOFF_S[0]
            try:
                self._read(client)
            except (OSError, rtde.RtdeError, EOFError) as error:
                if not self.stop.is_set():
                    self.say("controller_lost", f"the controller at {self.at} was lost ({error or 'closed'}); "
                             f"reconnecting after {wait:g} s, doubling to {BACKOFF_S[1]:g} s")
            finally:
                with self.lock:
                    self.client = None
                client.close()
                self.connected.clear()
            self.reconnects += 1
            if self.stop.wait(wait):
                return
            wait = min(2 * wait, BACKOFF_S[1])

    def _read(self, client: rtde.RtdeClient) -> None:
        n = self.n
        while not self.stop.is_set():
            got = client.receive()
            host_ns = client.received_ns or time.monotonic_ns()  # the kernel's stamp: no wait for this thread
            if got is None:
                continue
            self.packages += 1
            stamp, q, qd = got
            self.raw.append((host_ns, stamp, q, qd))
            qa, qda = np.asarray(q[:n], dtype=float), np.asarray(qd[:n], dtype=float)
            if not (math.isfinite(stamp) and np.isfinite(qa).all() and np.isfinite(qda).all()):
                self.non_finite += 1
                continue
            self.samples.append((host_ns, int(round(stamp * 1e9)), qa, qda))
            try:
                self._wake.send(b"\0")
            except (BlockingIOError, OSError):
                pass  # (the loop has bytes to read already)

    def close(self) -> None:
        self.stop.set()
        with self.lock:
            if self.client is not None and self.client.sock is not None:
                try:
                    self.client.sock.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
        self.thread.join(3.0)


class McapRecording:
    """The recording's file (see the module docstring), written where `Recorder` runs it."""

    def __init__(self, path: Path, joint_names: list[str]) -> None:
        from mcap.writer import CompressionType, Writer

        from ..io.cdr import JOINT_STATE_DEF, WRENCH_STAMPED_DEF, StampedEncoder

        self.path = path
        self.partial = path.with_name(f".{path.name}.{os.getpid()}.part")
        self.file = open(self.partial, "wb")  # noqa: SIM115 - open for the watch's whole length
        self.writer = Writer(self.file, compression=CompressionType.LZ4, chunk_size=1 << 20)
        self.writer.start(profile="ros2", library="collide watch")
        sj = self.writer.register_schema("sensor_msgs/msg/JointState", "ros2msg", JOINT_STATE_DEF.encode())
        sw = self.writer.register_schema("geometry_msgs/msg/WrenchStamped", "ros2msg", WRENCH_STAMPED_DEF.encode())
        self.channels = {"joints": self.writer.register_channel("/joint_states", "cdr", sj),
                         "wrench": self.writer.register_channel("/wrench", "cdr", sw),
                         "rdt": self.writer.register_channel("/collide/rdt", "json", 0),
                         "rtde": self.writer.register_channel("/collide/rtde", "json", 0),
                         "alarms": self.writer.register_channel("/collide/alarms", "json", 0)}
        self.encode = StampedEncoder(joint_names)

    def samples(self, t_ns: np.ndarray, q: np.ndarray, dq: np.ndarray, wrench: np.ndarray) -> None:
        add, enc = self.writer.add_message, self.encode
        cj, cw = self.channels["joints"], self.channels["wrench"]
        for k in range(t_ns.size):
            ns = int(t_ns[k])
            add(cj, log_time=ns, publish_time=ns, data=enc.joint_state(ns, q[:, k], dq[:, k]))
            add(cw, log_time=ns, publish_time=ns, data=enc.wrench(ns, wrench[:, k]))

    def json(self, channel: str, host_ns: int, doc: dict) -> None:
        self.writer.add_message(self.channels[channel], log_time=host_ns, publish_time=host_ns,
                                data=json.dumps(doc, separators=(",", ":")).encode())

    def rdt(self, host: np.ndarray, recs: np.ndarray) -> None:
        self.json("rdt", int(host[0]), {
            "host_ns": host.tolist(), "rdt_sequence": recs["rdt_sequence"].tolist(),
            "ft_sequence": recs["ft_sequence"].tolist(), "status": recs["status"].tolist(),
            "counts": recs["counts"].tolist()})

    def rtde(self, raw: list) -> None:
        def finite(x):
            return x if math.isfinite(x) else None

        self.json("rtde", raw[0][0], {"host_ns": [r[0] for r in raw], "timestamp": [finite(r[1]) for r in raw],
                                      "q": [[finite(x) for x in r[2]] for r in raw],
                                      "qd": [[finite(x) for x in r[3]] for r in raw]})

    def many(self, jobs: list[tuple]) -> None:
        for job in jobs:
            getattr(self, job[0])(*job[1:])

    def close(self) -> None:
        try:
            self.writer.finish()
        finally:
            self.file.close()
            os.replace(self.partial, self.path)


def _record_loop(path: str, joint_names: list[str], jobs, parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # (Ctrl-C reaches the whole group: the watch closes this)
    recording = McapRecording(Path(path), joint_names)
    try:
        while True:
            try:
                job = jobs.get(timeout=1.0)
            except queue.Empty:
                if os.getppid() != parent:  # (the watch is gone without a word: close what was written)
                    return
                continue
            if job is None:
                return
            getattr(recording, job[0])(*job[1:])
    finally:
        recording.close()


class Recorder:
    """The recording written by a process of its own (encoding and writing tens of thousands of messages a
    second would take the watch's loop half its time); closed as a valid file whatever ends the watch."""

    def __init__(self, path: Path, model: RobotModel) -> None:
        ctx = multiprocessing.get_context("spawn")
        self.path = path
        self.jobs = ctx.Queue()
        self.process = ctx.Process(target=_record_loop, args=(str(path), list(model.joint_names), self.jobs,
                                                              os.getpid()), name="collide-record")
        self.process.start()
        self.closed = False
        self.backlog_max = 0

    def samples(self, t_ns: np.ndarray, q: np.ndarray, dq: np.ndarray, wrench: np.ndarray) -> None:
        self.jobs.put(("samples", t_ns, q, dq, wrench))

    def rdt(self, host: np.ndarray, recs: np.ndarray) -> None:
        self.jobs.put(("rdt", host, recs))

    def rtde(self, raw: list) -> None:
        self.jobs.put(("rtde", raw))

    def alarm(self, host_ns: int, doc: dict) -> None:
        self.jobs.put(("json", "alarms", host_ns, doc))

    def many(self, jobs: list[tuple]) -> None:
        """Several records at once (one message to the process); `backlog_max` follows how far it lags."""
        try:
            self.backlog_max = max(self.backlog_max, self.jobs.qsize())
        except NotImplementedError:  # (macOS)
            pass
        self.jobs.put(("many", jobs))

    def close(self, timeout_s: float = 120.0) -> None:
        if self.closed:
            return
        self.closed = True
        self.jobs.put(None)
        self.process.join(timeout_s)


@dataclass
class WatchSetup:
    """Where a watch listens and where its alarms go.

    rdt: the sensor; rdt_config: its configuration page (None: ``http://HOST/netftapi2.xml``, unless the
    counts are given, here or in the model file: counts per N and per N·m); rtde: the controller (None: the
    joints are not known, so nothing is computed); alarm_udp: where alarm datagrams go; register: the RTDE
    input bit register set on an alarm; on_alarm: a command run on each alarm and fault (the datagram in
    ``COLLIDE_ALARM``); duration_s: stop after this long (None: until stopped); sensor_timeout_s: the
    sensor's silence that is a fault (None: 20 periods); rtde_hz: the controller's rate asked for.
    """

    rdt: Address | None
    rtde: Address | None
    rdt_config: str | None = None
    alarm_udp: Address | None = None
    register: int | None = None
    on_alarm: str | None = None
    duration_s: float | None = None
    sensor_timeout_s: float | None = None
    rtde_hz: float = 500.0
    buffered: bool = False
    counts: tuple[float, float] | None = None


class Outputs:
    """What every kind of watch sends out: an alarm, fault or event end as a document (``emit``: a stdout line
    in the CLI), a UDP datagram, the controller's stop register, a command, the recording's alarm channel.

    Args:
        emit: called with each alarm, fault and event-end document.
        say: called with each notice (a reconnect, a count of losses) as text.
        view: the live view (`ftcollide.live.view.ViewProcess`), started already; None: no view.
    """

    engine: LiveEngine
    name: str

    def __init__(self, model: RobotModel, setup: WatchSetup, emit: Callable[[dict], None] | None = None,
                 say: Callable[[str], None] | None = None, view: ViewProcess | None = None) -> None:
        self.model, self.setup = model, setup
        self.emit_doc = emit or (lambda doc: None)
        self.view: ViewProcess | None = view
        self.said = say or (lambda text: None)
        self.counts = WatchCounts()
        self.alarm_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM) if setup.alarm_udp else None
        self.controller: Controller | None = None
        self.recorder: Recorder | None = None
        self.ended = 0  # located parts sent as "end"
        self.in_flight = 0

    def say_text(self, text: str) -> None:
        self.said(text)
        if self.view is not None:
            self.view.notice(text)

    def recording(self) -> Path | None:
        """The file that holds what the watch read (`collide run` on it computes the same events)."""
        return None if self.recorder is None else self.recorder.path

    def emit(self, doc: dict) -> None:
        doc["host_ns"] = time.monotonic_ns()
        data = json.dumps(doc, separators=(",", ":")).encode()
        if self.alarm_sock is not None and self.setup.alarm_udp is not None:
            try:
                self.alarm_sock.sendto(data, (self.setup.alarm_udp.host, self.setup.alarm_udp.port))
            except OSError:
                pass  # (a listener not there: the stdout line and the register still go)
        if doc["kind"] in ("alarm", "fault") and doc.get("stop", True):
            if self.controller is not None:
                self.controller.set_register(True)
            if self.setup.on_alarm:
                env = dict(os.environ, COLLIDE_ALARM=data.decode())
                subprocess.Popen(shlex.split(self.setup.on_alarm), env=env, stdin=subprocess.DEVNULL)  # noqa: S603
        self.emit_doc(doc)
        if self.recorder is not None:
            self.recorder.alarm(doc["host_ns"], doc)
        if self.view is not None:
            self.view.document(doc)

    def fault(self, cause: str, text: str, stop: bool = True) -> None:
        self.counts.faults[cause] = self.counts.faults.get(cause, 0) + 1
        self.emit({"kind": "fault", "cause": cause, "message": text, **({} if stop else {"stop": False})})

    def _on_alarm(self, alarm: Alarm) -> None:
        self.counts.alarms += 1
        number = self.ended + self.in_flight + 1
        doc = {"kind": "alarm", "event": f"e{number}", "t": alarm.t, "t_ns": alarm.t_ns,
               "t_onset": alarm.t_onset, "force": round(alarm.force_n, 3), "link": alarm.link,
               "point": alarm.point}
        self.in_flight += 1
        self.emit(doc)

    def _ended(self, parts) -> None:
        self.in_flight = max(self.in_flight - 1, 0)
        for loc in parts:
            self.ended += 1
            point = None if loc.point is None else [round(float(x), 6) for x in loc.point]
            ev = loc.event
            self.emit({"kind": "end", "event": f"e{self.ended}", "t": float(ev.t_alarm or ev.t_onset),
                       "t_onset": float(ev.t_onset), "t_end": float(ev.t_end),
                       "force": round(float(ev.peak_force_n), 3), "link": loc.link, "point": point})

    def _finish_engine(self):
        """The engine's events to the end, each event's end sent: ``(detection, located, timeline)``."""
        try:
            try:
                result = self.engine.finish()
            finally:
                self.engine.close()
            for parts in self._remaining():
                self._ended(parts)
            return result
        finally:
            if self.view is not None:
                self.view.close()
                if self.view.dropped:
                    self.said(f"the live view fell behind: {self.view.dropped} of the guard's hand-overs of samples "
                              "to it were dropped (its alarms, faults and notices all went)")

    def _view_feed(self):
        """The engine's ``on_samples``: the live view's, when there is one."""
        return None if self.view is None else self.view.samples

    def _remaining(self):
        located = self.engine.located if self.engine.worker is not None else self.engine.stream.located
        new = located[self.ended:]
        return [[loc] for loc in new]


class Watch(Outputs):
    """One watch (see the module docstring): `run` until the duration, a stop (`stop`, a signal) or the end
    of the sensor's stream; `finish` then returns the engine's events.

    Args:
        emit: called with each alarm, fault and event-end document (a stdout line in the CLI).
        say: called with each notice (a reconnect, a count of losses) as text.
        view: the live view, started already (`ftcollide.live.view.ViewProcess`).
    """

    def __init__(self, model: RobotModel, options: RunOptions, setup: WatchSetup, record: Path | None,
                 emit: Callable[[dict], None] | None = None, say: Callable[[str], None] | None = None,
                 worker: bool = True, view: ViewProcess | None = None) -> None:
        super().__init__(model, setup, emit, say, view)
        assert setup.rdt is not None, "a watch on the wires has a sensor"
        self.name = f"rdt://{setup.rdt}" + (f" + rtde://{setup.rtde}" if setup.rtde else "")
        self.calibration = self._calibration()
        self.engine = LiveEngine(model, options, self.name, on_alarm=self._on_alarm, worker=worker,
                                 on_samples=self._view_feed())
        self.recorder = Recorder(record, model) if record is not None else None
        self.sequence = rdt.Sequence()
        self.sensor_clock = ClockMap()
        self.controller_clock = ClockMap()
        self.joints = JointTrack(model.n_joints)
        self.ft_last: int | None = None
        self.ft_total = 0  # ft_sequence unwrapped
        self.t0_offset: int | None = None  # the engine's clock: sensor ns + this
        self.period_ns: int | None = None
        self.gaps: list[np.ndarray] = []
        self.last_valid_ns = 0
        self.faulted: set[str] = set()
        self.status_seen: set[int] = set()
        self.malformed_said_ns = 0
        self._stop = threading.Event()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.stamped = rtde.kernel_stamps(self.sock)  # datagrams stamped on arrival, not when this loop reads them
        self.sock.connect((setup.rdt.host, setup.rdt.port))
        self._pending_notes: collections.deque = collections.deque()  # what the controller's thread said
        self.controller = Controller(setup.rtde, setup.rtde_hz, setup.register, model.n_joints,
                                     self._controller_said) if setup.rtde else None
        self.started_ns = 0
        self.to_record: list[tuple] = []  # what the recorder is sent, every `RECORD_NS`
        self.recorded_ns = 0
        self.wait_t: list[np.ndarray] = []  # wrench samples waiting for their joints: stamps (N,) ns,
        self.wait_w: list[np.ndarray] = []  # and readings (6, N)

    def _calibration(self) -> rdt.Calibration:
        """The counts: given (``--counts``), else the model file's ``[sensor] counts``, else the sensor's page."""
        if self.setup.counts is not None:
            return rdt.Calibration(*self.setup.counts, source="--counts")
        if self.model.sensor.counts is not None:
            return rdt.Calibration(*self.model.sensor.counts, source="the model file's [sensor] counts")
        assert self.setup.rdt is not None
        url = self.setup.rdt_config or f"http://{self.setup.rdt.host}/netftapi2.xml"
        return rdt.fetch_calibration(url)

    def _controller_said(self, kind: str, text: str) -> None:
        if kind == "controller_lost":
            self._pending_notes.append(("fault", text))
        else:
            self._pending_notes.append(("note", text))

    # --- the loop -----------------------------------------------------------------------------------------

    def stop(self) -> None:
        self._stop.set()

    def run(self) -> None:
        """Listen until the duration, a stop, or the sensor's end."""
        # the controller's reader is a thread: hand it the interpreter every 0.2 ms, not 5 ms, or it falls behind
        # a 500 Hz stream while the samples are computed (and each wrench sample waits for its joints)
        sys.setswitchinterval(0.0002)
        if self.controller is not None:
            self.controller.start()
        self.started_ns = time.monotonic_ns()
        command = rdt.START_BUFFERED if self.setup.buffered else rdt.START_REALTIME
        self.sock.send(rdt.request(command, 0))
        last_request = self.started_ns
        end_ns = None if self.setup.duration_s is None else self.started_ns + int(self.setup.duration_s * 1e9)
        self.last_valid_ns = self.started_ns
        batch: list[tuple[int, bytes]] = []
        sock = self.sock
        sock.setblocking(False)
        wake = self.controller.wake if self.controller is not None else None
        watched = [sock] if wake is None else [sock, wake]
        while not self._stop.is_set():
            now = time.monotonic_ns()
            if end_ns is not None and now >= end_ns:
                break
            limit = self._silence_ns()
            wait_ns = max(self.last_valid_ns + limit - now, 0)
            if self.wait_t and self.t0_offset is not None:  # until the oldest sample held is overdue
                engine_now = now - self.sensor_clock.offset + self.t0_offset
                due = self._stale_ns() if self.period_ns is None or self.period_ns >= FAST_NS else BATCH_NS
                wait_ns = min(wait_ns, max(int(self.wait_t[0][0]) + due - engine_now, 0))
            if "sensor_lost" in self.faulted:
                wait_ns = 50_000_000  # (said already: wait for records, not for the limit)
            ready, _, _ = select.select(watched, [], [], min(wait_ns * 1e-9, 0.05))
            if wake is not None and wake in ready:
                try:
                    wake.recv(65536)
                except BlockingIOError:
                    pass
            if sock in ready:
                realtime_ahead = time.time_ns() - time.monotonic_ns()  # (for the kernel's stamps: once a batch)
                while len(batch) < 512:
                    try:
                        if self.stamped:
                            data, ancillary, _, _ = sock.recvmsg(65536, 64)
                            stamp = rtde.received_ns(ancillary, realtime_ahead) or time.monotonic_ns()
                        else:
                            data, stamp = sock.recv(65536), time.monotonic_ns()
                    except BlockingIOError:
                        break
                    except ConnectionRefusedError:
                        break  # (an ICMP refusal from a sensor not yet there)
                    batch.append((stamp, data))
                if batch:
                    self._datagrams(batch)
                    batch = []
                    if self.period_ns is not None and self.period_ns < FAST_NS:
                        time.sleep(BATCH_NS * 0.8e-9)  # (a fast sensor: its next records read together)
            now = time.monotonic_ns()
            # silence is judged on an empty socket only: records queued while a batch was computed are not lost
            if sock not in ready and now - self.last_valid_ns > limit and "sensor_lost" not in self.faulted:
                self.faulted.add("sensor_lost")
                self.fault("sensor_lost", f"no valid record from the sensor at {self.setup.rdt} for "
                           f"{(now - self.last_valid_ns) / 1e6:.1f} ms (the limit: {limit / 1e6:.1f} ms)")
            if "sensor_lost" in self.faulted and now - last_request > 1_000_000_000:
                self.sock.send(rdt.request(command, 0))  # (a sensor restarted streams again when asked)
                last_request = now
            self._compute()
            if self.to_record and now - self.recorded_ns >= RECORD_NS:
                self._record()
                self.recorded_ns = now
            self._notes()
            for parts in self.engine.poll():
                self._ended(parts)
        try:
            self.sock.send(rdt.request(rdt.STOP, 0))
        except OSError:
            pass

    def _silence_ns(self) -> int:
        if self.setup.sensor_timeout_s is not None:
            return int(self.setup.sensor_timeout_s * 1e9)
        if self.period_ns is None:
            return int(START_GRACE_S * 1e9)
        return LOST_PERIODS * self.period_ns

    def _notes(self) -> None:
        while self._pending_notes:
            kind, text = self._pending_notes.popleft()
            if kind == "fault":
                self.fault("controller_lost", text, stop=False)
            else:
                self.say_text(text)

    def _joint_samples(self) -> None:
        c = self.controller
        if c is None:
            return
        self.counts.packages, self.counts.non_finite, self.counts.reconnects = c.packages, c.non_finite, c.reconnects
        if self.recorder is not None and c.raw:
            self.to_record.append(("rtde", [c.raw.popleft() for _ in range(len(c.raw))]))
        else:
            c.raw.clear()
        while c.samples:
            host_ns, stamp_ns, q, qd = c.samples.popleft()
            self.controller_clock.see(stamp_ns, host_ns)
            if self.t0_offset is None:
                continue
            t = stamp_ns + self.controller_clock.offset - self.sensor_clock.offset + self.t0_offset
            self.joints.add(t, q, qd)

    def _datagrams(self, batch: list[tuple[int, bytes]]) -> None:
        """Decode, check and compute a batch of datagrams received together."""
        self._joint_samples()
        hosts, records = [], []
        for host_ns, data in batch:
            self.counts.datagrams += 1
            try:
                recs = rdt.decode(data)
            except rdt.MalformedDatagram as error:
                self.counts.malformed += 1
                if host_ns - self.malformed_said_ns > 1_000_000_000:
                    self.malformed_said_ns = host_ns
                    self.fault("malformed", f"a malformed datagram from the sensor ({error}); "
                               f"{self.counts.malformed} so far, the watch goes on", stop=False)
                continue
            hosts += [host_ns] * len(recs)
            records.append(data)
        if not records:
            return
        recs = rdt.decode(b"".join(records)) if len(records) > 1 else rdt.decode(records[0])  # (one array at once:
        # joining structured arrays costs more than decoding the datagrams' bytes together)
        host = np.asarray(hosts, dtype=np.int64)
        if self.recorder is not None:
            self.to_record.append(("rdt", host, recs.copy()))
        keep = np.zeros(recs.size, dtype=bool)
        for k, (seq, status) in enumerate(zip(recs["rdt_sequence"].tolist(), recs["status"].tolist(), strict=True)):
            if not self.sequence.accept(seq):
                continue
            if status and status != rdt.MONITOR_WARNING:
                self.counts.status_faults += 1
                if status not in self.status_seen:
                    self.status_seen.add(status)
                    self.fault("status", f"the sensor reports status 0x{status:08x} ({rdt.status_text(status)}); "
                               "its readings are not computed while it does")
                continue
            if status:
                self.counts.status_warnings += 1
                if status not in self.status_seen:
                    self.status_seen.add(status)
                    self.say_text(f"the sensor reports status 0x{status:08x} ({rdt.status_text(status)}); "
                                  "its readings are good")
            keep[k] = True
        self.counts.records += recs.size
        self.counts.lost, self.counts.repeated = self.sequence.lost, self.sequence.repeated
        self.counts.reordered = self.sequence.reordered
        if not keep.any():
            return
        recs, host = recs[keep], host[keep]
        self.last_valid_ns = int(host[-1])
        if "sensor_lost" in self.faulted:
            self.faulted.discard("sensor_lost")
            self.say_text(f"the sensor at {self.setup.rdt} streams again")
        total = []
        for ft in recs["ft_sequence"].tolist():  # unwrapped at 2³²
            if self.ft_last is not None:
                self.ft_total += (ft - self.ft_last) % (1 << 32)
            self.ft_last = ft
            total.append(self.ft_total)
        sensor_ns = np.round(np.asarray(total, dtype=np.float64) * (1e9 / rdt.FT_RATE_HZ)).astype(np.int64)
        k = int(np.argmin(host - sensor_ns)) if sensor_ns.size > 1 else 0  # (the batch's fastest delivery)
        self.sensor_clock.see(int(sensor_ns[k]), int(host[k]), int(sensor_ns[-1]))
        if self.t0_offset is None:
            self.t0_offset = self.sensor_clock.offset
        if self.period_ns is None:  # the sensor's period: the median step of its first records
            self.gaps.append(sensor_ns)
            steps = np.diff(np.concatenate(self.gaps))
            if steps.size >= 50:
                self.period_ns = int(np.median(steps))
        t_ns = sensor_ns + self.t0_offset
        wrench = self.calibration.to_si(recs["counts"]).T  # (6, N) in S
        self.wait_t.append(t_ns)
        self.wait_w.append(wrench)
        self._compute()

    def _compute(self, final: bool = False) -> None:
        """Compute the wrench samples held whose joints are known: the controller's sample after them is in, or
        the last is at most `EXTRAPOLATE_NS` before them (carried on), or they have waited
        past the controller's silence limit (then computed as far as the joints allow, or dropped)."""
        self._joint_samples()
        if not self.wait_t:
            return
        if not final and self.period_ns is not None and self.period_ns < FAST_NS:
            # a fast sensor (7 kHz): its records computed `BATCH_NS`'s worth at a time, not one by one
            held = sum(a.size for a in self.wait_t)
            engine_now = time.monotonic_ns() - self.sensor_clock.offset + (self.t0_offset or 0)
            if held * self.period_ns < BATCH_NS and engine_now - int(self.wait_t[0][0]) < BATCH_NS:
                return
        t_ns = np.concatenate(self.wait_t) if len(self.wait_t) > 1 else self.wait_t[0]
        wrench = np.concatenate(self.wait_w, axis=1) if len(self.wait_w) > 1 else self.wait_w[0]
        stale = self._stale_ns()
        last = self.joints.t[-1] if self.joints.t else None
        now = time.monotonic_ns() - self.sensor_clock.offset + (self.t0_offset or 0)  # on the engine's clock
        known = (t_ns <= last + EXTRAPOLATE_NS) if last is not None else np.zeros(t_ns.size, dtype=bool)
        overdue = (now - t_ns > stale) | final
        ready = known | overdue
        count = t_ns.size if ready.all() else int(np.argmin(ready))  # (in order: up to the first that waits)
        if count == 0:
            self.wait_t, self.wait_w = [t_ns], [wrench]
            return
        self.wait_t = [t_ns[count:]] if count < t_ns.size else []
        self.wait_w = [wrench[:, count:]] if count < t_ns.size else []
        t_ns, wrench = t_ns[:count], wrench[:, :count]
        q, dq, ok = self.joints.at_many(t_ns, stale)
        if not ok.all():
            self.counts.without_joints += int((~ok).sum())
        if not ok.any():
            return
        t_ns, q, dq, wrench = t_ns[ok], q[:, ok], dq[:, ok], wrench[:, ok]
        if self.recorder is not None:
            self.to_record.append(("samples", t_ns, q, dq, wrench))
        self.counts.samples += t_ns.size
        self.engine.push(t_ns.astype(np.float64) * 1e-9, q, dq, wrench, t_ns)

    def _record(self) -> None:
        """What was received and computed since the last time, to the recorder as one message (each kind's
        arrays joined: a message a datagram, pickled one by one, took a fifth of a core at 1 kHz)."""
        jobs, self.to_record = self.to_record, []
        if self.recorder is None or not jobs:
            return
        joined: dict[str, list] = {}
        for job in jobs:
            joined.setdefault(job[0], []).append(job[1:])
        out: list[tuple] = []
        for kind, parts in joined.items():
            if kind == "rtde":
                out.append(("rtde", [r for (raw,) in parts for r in raw]))
            elif kind == "rdt":
                out.append(("rdt", np.concatenate([h for h, _ in parts]), np.concatenate([r for _, r in parts])))
            else:
                out.append(("samples", *(np.concatenate([p[k] for p in parts], axis=-1) for k in range(4))))
        self.recorder.many(out)
        self.counts.record_backlog_max = self.recorder.backlog_max

    def _stale_ns(self) -> int:
        """The controller's silence that leaves a wrench sample without joints: 20 of its periods."""
        return int(LOST_PERIODS * 1e9 / self.setup.rtde_hz)

    def finish(self):
        """The watch is over: ``(detection, located, timeline)`` (the events located to the end), the
        recording closed."""
        try:
            if self.controller is not None:
                self.controller.close()
            self._notes()
            self._compute(final=True)
            self._record()
            return self._finish_engine()
        finally:
            if self.recorder is not None:
                self.recorder.close()
            self.sock.close()
            if self.alarm_sock is not None:
                self.alarm_sock.close()


WATCH_OUTPUTS = ("events.json", "events.csv", "summary.json", "report.md", "report.html", "annotations.csv",
                 "events.mcap")


def rerun_command(record: Path, model_path: str, engine: LiveEngine, out_dir: Path | None = None) -> str:
    """The `collide run` that computes a recorded watch's events again (the filter the watch used, the
    stamps as recorded), into ``out_dir``/rerun (by default beside the recording)."""
    filt = engine.options.compensation.derivatives
    read = engine.options.read
    topics = "".join(f" {flag} {topic}" for flag, topic in (("--joint-topic", read.joint_topic),
                                                            ("--wrench-topic", read.wrench_topic)) if topic)
    return (f"collide run {record} -m {model_path} --causal --deriv-window {filt.window_s:g} "
            f"--deriv-order {filt.order} --wrench-delay 0{topics} -o {(out_dir or record.parent) / 'rerun'}")


def write_watch_report(out_dir: Path, watch: Outputs, result, model_path: str, events_mcap: bool = True):
    """The watch's report folder (as `collide run` writes one, from the watch's own events) in ``out_dir``,
    beside its recording; returns the report document."""
    from ..base.atomic import staged_folder
    from ..report.folder import write_outputs
    from ..run import model_fit
    from ..stages.events import build_report

    detection, located, timeline = result
    engine = watch.engine
    source = {"input": watch.name, "model": model_path, "kind": "watch"}
    report = build_report(watch.model, timeline, detection, located, source, engine.options.detection,
                          engine.options.locate, start_bias=engine.bias, derivatives=engine.tuning.as_dict())
    warnings = list(engine.warnings)
    fitted = model_fit(report, detection, watch.model, None, engine.reading_step)
    if fitted is not None:
        warnings.insert(0, fitted)
    counts = watch.counts
    if counts.lost or counts.malformed or counts.without_joints or counts.status_faults:
        warnings.append(f"the watch lost {counts.lost} records, dropped {counts.malformed} malformed datagrams, "
                        f"{counts.status_faults} records the sensor marked faulty and {counts.without_joints} "
                        "samples without current joints: those samples were not computed")
    if warnings:
        report["summary"]["warnings"] = warnings
    report["summary"]["watch"] = counts.as_dict()
    recording = watch.recording()
    if recording is not None:
        report["summary"]["rerun"] = rerun_command(recording, model_path, engine, out_dir)
    with staged_folder(out_dir, WATCH_OUTPUTS) as staging:
        write_outputs(staging, report, watch.model, timeline, None, mcap=events_mcap)
    return report
