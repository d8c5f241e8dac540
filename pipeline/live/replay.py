"""A recorded log served over the cell's protocols at its own pace: a stand-in for a sensor and a controller,
to rehearse a guard and to test it (`collide replay`).

The wrench goes out over RDT (`ftcollide.live.rdt`: a record a datagram in real-time mode, several in
buffered mode, ``ft_sequence`` at the sensor's internal rate, the counts of a configuration page served
over HTTP), the joints over RTDE (`ftcollide.live.rtde`: ``timestamp``, ``actual_q``, ``actual_qd`` and the
other variables a controller has, zero where the log has nothing, at the recipe's frequency up to 500 Hz).
Both follow one clock started by the first client: sample ``k`` leaves at the start plus its time in the
log (the log is resampled to ``rate_hz`` first when asked). Like a sensor, RDT streams to the address of the
last start request, and stops on a stop request; a bias request zeroes the reading there.
"""

from __future__ import annotations

import dataclasses
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..base.atomic import describe
from ..io.logs import ReadOptions
from ..robot.model import RobotModel
from . import rdt, rtde

JOINT_RATE_HZ = 500.0  # an e-Series controller's RTDE rate (125 Hz on CB3)
COUNTS = rdt.Calibration(1_000_000, 1_000_000)  # a replay's counts per N and per N·m (an Axia80's)
REPLAY_BLOCK = 1024  # records encoded at once, ahead of their sending


@dataclass
class ReplayLog:
    """A log held to be served: times (N,), joints (n, N) and their velocities (n, N), the reading (N, 6)
    as logged (in S, the sensor's own sign)."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    wrench: np.ndarray
    dq_logged: bool

    @property
    def rate_hz(self) -> float:
        return 1.0 / float(np.median(np.diff(self.t[: 10_001])))


def load_replay(path, model: RobotModel, read: ReadOptions | None = None) -> ReplayLog:
    """A log read whole for a replay, its joint velocities the log's or, when it has none, the default
    derivative filter's (centred: a controller measures its velocities, it does not estimate them late)."""
    from ..io.source import open_input
    from ..stages.derivatives import savgol_derivatives

    chunk = open_input(path, read).read_all(model, read)
    q = np.ascontiguousarray(chunk.q[: model.n_joints], dtype=float)
    if chunk.dq is not None:
        dq, logged = np.ascontiguousarray(chunk.dq[: model.n_joints], dtype=float), True
    else:
        dq, logged = savgol_derivatives(chunk.t, q, axis=-1)[0], False
    return ReplayLog(np.asarray(chunk.t, dtype=float), q, dq, np.ascontiguousarray(chunk.wrench.T, dtype=float),
                     logged)


def resampled(log: ReplayLog, rate_hz: float) -> ReplayLog:
    """The log on a uniform grid at ``rate_hz`` from its first sample, each column interpolated linearly (the
    same function makes the log an offline run is compared with)."""
    n = int(np.floor((log.t[-1] - log.t[0]) * rate_hz)) + 1
    t = log.t[0] + np.arange(n) / rate_hz

    def at(x: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t, log.t, row) for row in x])

    return ReplayLog(t, at(log.q), at(log.dq), at(log.wrench.T).T.copy(), log.dq_logged)


@dataclass
class Address:
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.host}:{self.port}"


@dataclass
class ReplayStats:
    """What a replay sent: records, RTDE packages, their clients, and each record's send time (host ns)."""

    records: int = 0
    packages: int = 0
    rdt_clients: list[str] = dataclasses.field(default_factory=list)
    rtde_clients: list[str] = dataclasses.field(default_factory=list)
    registers: list[tuple[int, str, object]] = dataclasses.field(default_factory=list)  # (host ns, name, value)
    started_ns: int | None = None
    sent_ns: np.ndarray | None = None  # (N,) when each sample's record left (0: not sent)
    ft_first: int = 0
    send_errors: int = 0  # datagrams the kernel refused to send (their records lost to the client, as on a wire)
    send_error: str = ""  # the last such refusal, in words


class Replay:
    """Serve a log over RDT (and its configuration page over HTTP) and over RTDE, at its own pace.

    Args:
        log: what to serve; model: the robot (joint count).
        rdt_at, rtde_at, http_at: where to listen (port 0: any free one; the bound ports are in the
            attributes after `start`). ``rtde_at`` None: no RTDE.
        calibration: the counts the records carry and the page says.
        ft_rate_hz: the sensor's internal rate ``ft_sequence`` counts at (a Net F/T's 7 kHz).
        records_per_datagram: 1 (real-time mode); more answer a buffered-mode request.
        duration_s: stop after this long (None: at the log's end).
        controller_major: the controller version said (5: e-Series, 500 Hz; 3: CB3, 125 Hz).
    """

    def __init__(self, log: ReplayLog, model: RobotModel, rdt_at: Address, rtde_at: Address | None,
                 http_at: Address, calibration: rdt.Calibration = COUNTS,
                 ft_rate_hz: float = rdt.FT_RATE_HZ, duration_s: float | None = None,
                 controller_major: int = 5, buffered_records: int = 10,
                 on_register: Callable[[str, object], None] | None = None) -> None:
        self.log, self.model = log, model
        self.calibration = calibration
        self.ft_rate_hz = ft_rate_hz
        self.duration_s = duration_s
        self.controller_major = controller_major
        self.buffered_records = buffered_records
        self.on_register = on_register
        self.stats = ReplayStats(sent_ns=np.zeros(log.t.size, dtype=np.int64))
        self.counts = calibration.to_counts(log.wrench)  # (N, 6)
        step = ft_rate_hz / log.rate_hz
        self.ft_sequence = (np.round(np.arange(log.t.size) * step).astype(np.int64) + 4096) % (1 << 32)
        self.stats.ft_first = int(self.ft_sequence[0])
        self._offsets_ns = np.round((log.t - log.t[0]) * 1e9).astype(np.int64)  # each record's time from the first
        self._stop = threading.Event()
        self._started = threading.Event()
        self._start_lock = threading.Lock()
        self._t0_ns = 0
        self._rdt_to: tuple[str, int] | None = None
        self._rdt_per: int = 1
        self._bias = np.zeros(6, dtype=np.int64)
        self._threads: list[threading.Thread] = []
        self.rdt_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.rdt_sock.bind((rdt_at.host, rdt_at.port))
        self.rdt_sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 22)
        self.rdt_at = Address(rdt_at.host, self.rdt_sock.getsockname()[1])
        self.rtde_sock = None
        self.rtde_at = None
        if rtde_at is not None:
            self.rtde_sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.rtde_sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.rtde_sock.bind((rtde_at.host, rtde_at.port))
            self.rtde_sock.listen(4)
            self.rtde_at = Address(rtde_at.host, self.rtde_sock.getsockname()[1])
        self.http = _http_server(http_at, rdt.netft_xml(calibration, rdt_rate_hz=log.rate_hz))
        self.http_at = Address(http_at.host, self.http.server_address[1])

    @property
    def config_url(self) -> str:
        return f"http://{self.http_at}/netftapi2.xml"

    def start(self) -> None:
        """Listen (the clock starts with the first client's start)."""
        for target in (self._serve_rdt_requests, self._stream_rdt, self.http.serve_forever):
            self._spawn(target)
        if self.rtde_sock is not None:
            self._spawn(self._accept_rtde)

    def _spawn(self, target) -> None:
        th = threading.Thread(target=target, daemon=True, name=f"collide-replay-{target.__name__}")
        th.start()
        self._threads.append(th)

    def _begin(self) -> None:
        with self._start_lock:
            if not self._started.is_set():
                self._t0_ns = time.monotonic_ns()
                self.stats.started_ns = self._t0_ns
                self._started.set()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Until the replay is over (the log's end or its duration); False on the timeout."""
        return self._stop.wait(timeout_s)

    def stop(self) -> None:
        self._stop.set()
        self.http.shutdown()
        for sock in (self.rdt_sock, self.rtde_sock):
            if sock is not None:
                try:
                    sock.close()
                except OSError:
                    pass
        self.http.server_close()

    def _end_ns(self) -> int:
        span = self.log.t[-1] - self.log.t[0]
        if self.duration_s is not None:
            span = min(span, self.duration_s)
        return self._t0_ns + int(span * 1e9)

    # RDT
    def _serve_rdt_requests(self) -> None:
        while not self._stop.is_set():
            try:
                data, address = self.rdt_sock.recvfrom(64)
            except OSError:
                return
            req = rdt.parse_request(data)
            if req is None:
                continue
            command, _count = req
            if command in (rdt.START_REALTIME, rdt.START_BUFFERED):
                self._rdt_per = 1 if command == rdt.START_REALTIME else self.buffered_records
                self._rdt_to = address
                self.stats.rdt_clients.append(f"{address[0]}:{address[1]}")
                self._begin()
            elif command == rdt.STOP:
                self._rdt_to = None
            elif command == rdt.BIAS:
                self._bias = self.counts[self._current()].copy()

    def _current(self) -> int:
        if not self._started.is_set():
            return 0
        elapsed = (time.monotonic_ns() - self._t0_ns) * 1e-9
        k = int(np.searchsorted(self.log.t - self.log.t[0], elapsed, side="right"))
        return min(k, int(self.log.t.size)) - 1

    def _stream_rdt(self) -> None:
        self._started.wait()
        N = self.log.t.size
        end = self._end_ns()
        due = self._t0_ns + self._offsets_ns  # (N,) when each record is due, host ns
        k = 0
        seq = 1
        sent = self.stats.sent_ns
        assert sent is not None
        size = rdt.RECORD_BYTES
        block, block_lo, block_hi, block_seq, block_bias = memoryview(b""), 0, 0, 0, None
        while k < N and not self._stop.is_set():
            now = time.monotonic_ns()
            if now >= end:
                break
            if due[k] > now:
                time.sleep(min((int(due[k]) - now) * 1e-9, 0.002))
                continue
            per = self._rdt_per
            last = min(int(np.searchsorted(due, now, side="right")) - 1, k + per - 1)
            if per > 1 and last + 1 - k < per and last + 1 < N:  # buffered: a datagram once it is full
                time.sleep(min((int(due[min(k + per - 1, N - 1)]) - now) * 1e-9, 0.002))
                continue
            if self._rdt_to is not None:
                bias = self._bias
                if not (block_lo <= k and last < block_hi and block_seq + (k - block_lo) == seq
                        and block_bias is bias):
                    # the records of the next block made at once (one at a time, encoding took a quarter
                    # of the replay's CPU a record at 7 kHz); made again after a stop or a bias
                    block_lo, block_hi, block_seq, block_bias = k, min(k + REPLAY_BLOCK, N), seq, bias
                    rows = slice(block_lo, block_hi)
                    block = memoryview(rdt.encode(np.arange(seq, seq + block_hi - block_lo) % (1 << 32),
                                                  self.ft_sequence[rows], np.zeros(block_hi - block_lo, np.int64),
                                                  self.counts[rows] - bias))
                datagram = block[(k - block_lo) * size:(last + 1 - block_lo) * size]
                leaving = time.monotonic_ns()  # (before the call: a latency measured from it is not flattered)
                count = last + 1 - k
                try:
                    self.rdt_sock.sendto(datagram, self._rdt_to)
                except OSError as exc:
                    if self._stop.is_set():
                        break  # (closed by stop)
                    # a refusal (no buffer space, a client's port gone for a moment) loses these records,
                    # as a wire would, and the stream goes on: it used to end the replay without a word
                    self.stats.send_errors += 1
                    self.stats.send_error = describe(exc)
                    seq += count
                    k = last + 1
                    continue
                sent[k:last + 1] = leaving
                self.stats.records += count
                seq += count
            k = last + 1
        self._finish()

    def _finish(self) -> None:
        if not self._stop.is_set():
            self._stop.set()

    # RTDE
    def _accept_rtde(self) -> None:
        assert self.rtde_sock is not None
        while not self._stop.is_set():
            try:
                conn, address = self.rtde_sock.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.stats.rtde_clients.append(f"{address[0]}:{address[1]}")
            self._spawn(lambda conn=conn: self._serve_rtde(conn))

    def _serve_rtde(self, conn: socket.socket) -> None:
        """One client: the set-up conversation, then its data packages at its recipe's frequency."""
        output: rtde.Recipe | None = None
        inputs: dict[int, rtde.Recipe] = {}
        frequency = JOINT_RATE_HZ if self.controller_major >= 5 else 125.0
        top = frequency
        try:
            while not self._stop.is_set():
                kind, body = rtde.read_package(conn)
                if kind == rtde.REQUEST_PROTOCOL_VERSION:
                    version = struct.unpack(">H", body[:2])[0] if len(body) >= 2 else 0
                    conn.sendall(rtde.package(kind, bytes([1 if version in (1, 2) else 0])))
                elif kind == rtde.GET_URCONTROL_VERSION:
                    conn.sendall(rtde.package(kind, struct.pack(">IIII", self.controller_major, 11, 0, 0)))
                elif kind == rtde.SETUP_OUTPUTS:
                    asked = struct.unpack(">d", body[:8])[0] if len(body) >= 8 else top
                    frequency = top if asked <= 0 else min(asked, top)
                    names = tuple(n for n in body[8:].decode(errors="replace").split(",") if n)
                    types = tuple(rtde.OUTPUTS.get(n, "NOT_FOUND") for n in names)
                    output = rtde.Recipe(1, names, types)
                    conn.sendall(rtde.package(kind, bytes([1]) + ",".join(types).encode()))
                elif kind == rtde.SETUP_INPUTS:
                    names = tuple(n for n in body.decode(errors="replace").split(",") if n)
                    types = tuple(rtde.INPUTS.get(n, "NOT_FOUND") for n in names)
                    rid = 2 + len(inputs)
                    inputs[rid] = rtde.Recipe(rid, names, types)
                    conn.sendall(rtde.package(kind, bytes([rid]) + ",".join(types).encode()))
                elif kind == rtde.START:
                    ok = output is not None and all(t in rtde.TYPES for t in output.types)
                    conn.sendall(rtde.package(kind, bytes([1 if ok else 0])))
                    if ok:
                        self._begin()
                        assert output is not None
                        self._stream_rtde(conn, output, inputs, frequency)
                        return
                elif kind == rtde.PAUSE:
                    conn.sendall(rtde.package(kind, bytes([1])))
                elif kind == rtde.DATA_PACKAGE:
                    self._input(body, inputs)
        except (rtde.RtdeError, OSError):
            pass
        finally:
            conn.close()

    def _input(self, body: bytes, inputs: dict[int, rtde.Recipe]) -> None:
        recipe = inputs.get(body[0]) if body else None
        if recipe is None or len(body) - 1 != recipe.layout.size:
            return
        for name, value in zip(recipe.names, recipe.layout.unpack(body[1:]), strict=False):
            self.stats.registers.append((time.monotonic_ns(), name, value))
            if self.on_register is not None:
                self.on_register(name, value)

    def _stream_rtde(self, conn: socket.socket, output: rtde.Recipe, inputs: dict[int, rtde.Recipe],
                     frequency: float) -> None:
        """Data packages at ``frequency`` on the log's clock, reading the client's input packages between."""
        log = self.log
        layout = output.layout
        period = 1.0 / frequency
        end = self._end_ns()
        controller_t0 = 1000.0  # the controller's timestamp counts from its own start
        j = int(np.ceil(((time.monotonic_ns() - self._t0_ns) * 1e-9) / period))
        conn.setblocking(False)
        pending = b""
        n = self.model.n_joints

        def data_package(j: int) -> bytes:
            tj = log.t[0] + j * period
            q = [float(np.interp(tj, log.t, log.q[i])) for i in range(n)]
            dq = [float(np.interp(tj, log.t, log.dq[i])) for i in range(n)]
            values: list = []
            for name, kind in zip(output.names, output.types, strict=True):
                if name == "timestamp":
                    values.append(controller_t0 + j * period)
                elif name in ("actual_q", "target_q"):
                    values += (q + [0.0] * 6)[:6]
                elif name in ("actual_qd", "target_qd"):
                    values += (dq + [0.0] * 6)[:6]
                else:
                    width = int(rtde.TYPES[kind][0]) if rtde.TYPES[kind][0].isdigit() else 1
                    zero = False if kind == "BOOL" else 0
                    values += [zero] * width
            return rtde.package(rtde.DATA_PACKAGE, bytes([output.id]) + layout.pack(*values))

        ready: tuple[int, bytes] | None = None  # the next package, made before it is due: sent on time
        while not self._stop.is_set():
            due = self._t0_ns + int(round(j * period * 1e9))
            if due >= end or log.t[0] + j * period > log.t[-1]:
                break
            if ready is None or ready[0] != j:
                ready = (j, data_package(j))
            now = time.monotonic_ns()
            if due > now:
                pending = self._read_inputs(conn, pending, inputs)
                time.sleep(min((due - now) * 1e-9, 0.002))
                continue
            try:
                conn.sendall(ready[1])
            except BlockingIOError:
                conn.setblocking(True)
                conn.sendall(ready[1])
                conn.setblocking(False)
            except OSError:
                return
            self.stats.packages += 1
            j += 1

    def _read_inputs(self, conn: socket.socket, pending: bytes, inputs: dict[int, rtde.Recipe]) -> bytes:
        """The client's packages that arrived (its inputs applied), what is left of a partial one."""
        try:
            while True:
                got = conn.recv(65536)
                if not got:
                    raise rtde.RtdeError("closed")
                pending += got
        except BlockingIOError:
            pass
        while len(pending) >= rtde.HEADER.size:
            size, kind = rtde.HEADER.unpack(pending[:rtde.HEADER.size])
            if len(pending) < size:
                break
            body, pending = pending[rtde.HEADER.size:size], pending[size:]
            if kind == rtde.DATA_PACKAGE:
                self._input(body, inputs)
            elif kind == rtde.PAUSE:
                conn.setblocking(True)
                conn.sendall(rtde.package(kind, bytes([1])))
                conn.setblocking(False)
        return pending


def _http_server(at: Address, page: bytes):
    """A server of the configuration page (``/netftapi2.xml``) on its own thread."""
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    class Page(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def do_GET(self) -> None:  # noqa: N802 - the standard library's name
            found = self.path.split("?")[0] in ("/netftapi2.xml", "/netftapi2.xml/")
            body = page if found else b""
            self.send_response(200 if found else 404)
            self.send_header("Content-Type", "application/xml")
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Connection", "close")
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, format, *args) -> None:  # noqa: A002 - the standard library's signature
            pass

    server = ThreadingHTTPServer((at.host, at.port), Page)
    server.daemon_threads = True
    return server
