"""The live view: a guard's results as a Foxglove WebSocket server while it runs (``--foxglove``).

The channels and schemas are events.mcap's (`ftcollide.report.events_mcap`), served with the Foxglove SDK
(``foxglove-sdk``'s `start_server`, protocol ``foxglove.sdk.v1``):

- ``/collide/robot`` (``foxglove.SceneUpdate``): the arm's geometry, frame-locked to its links, sent to each
  client as it subscribes (a client that joins late gets it too), and again every `ROBOT_PERIOD_S`;
- ``/tf`` (``foxglove.FrameTransforms``): every link frame and the sensor's, at most `TF_RATE_HZ` (50 Hz);
- ``/collide/residual`` (``collide.WrenchStamped``): the residual decimated for a plot: in each `BIN_NS`
  the samples where each of the six axes has its least and its greatest value (at most 12 a bin, so an
  impact's peak is kept whatever the rate);
- ``/collide/markers`` (``foxglove.SceneUpdate``): each event's contact at its alarm (its first point, the
  force then), replaced by its final point when it ends and shown `END_SHOWN_NS` more (a client that joins
  is sent the markers still shown);
- ``/collide/events`` (``collide.Event``): each event's span when it ends;
- ``/collide/log`` (``foxglove.Log``): a line per alarm, event end, fault (warning and error levels) and
  notice (a reconnect: info).

Messages are stamped on the guard's clock (the samples' stamps, as in its recording). The guard never waits
for the view: `ViewProcess` runs it in a process of its own (the messages' JSON, the transforms and the server
never take the guard's interpreter), handed the samples every `TICK_S` as one message and each alarm, fault
and notice at once; the server keeps at most `BACKLOG` messages for each client and drops a slow client's
oldest, so a viewer that stops reading costs the guard nothing. (`LiveView` is the view itself, in the
process that runs it.)
"""

from __future__ import annotations

import collections
import json
import time
from dataclasses import dataclass

import numpy as np

from ..report.events_mcap import (
    ERROR,
    INFO,
    WARNING,
    event_message,
    log_message,
    scene_entity,
    scene_update,
    tf_message,
    wrench_messages,
)
from ..report.mcap_schemas import EVENT, FRAME_TRANSFORMS, LOG, SCENE_UPDATE, WRENCH_STAMPED
from ..report.scene import (
    LARGE_ROBOT_BYTES,
    LARGE_ROBOT_PERIOD_S,
    MIN_STAMP_NS,
    ROBOT_PERIOD_S,
    TF_RATE_HZ,
    event_entity,
    frame_of_residual,
    robot_entities,
    transforms,
)
from ..robot.dynamics import from_sensor_frame
from ..robot.model import RobotModel

TICK_S = 0.02  # the view's process turns what came into messages this often
BIN_NS = 20_000_000  # the residual's decimation: each axis' least and greatest sample in each 20 ms
RECENT_NS = 2_000_000_000  # samples kept for an alarm's force and joints
END_SHOWN_NS = 10_000_000_000  # an event's markers stay this long after its end
LINGER_S = 0.5  # at the end, connected clients' queues are given this long before the server stops
BACKLOG = 4096  # messages the server holds for a client that reads slowly (then drops its oldest)
MAX_PENDING = 250  # the guard's messages to the view's process not yet taken (5 s) beyond which samples go


@dataclass
class ViewCounts:
    """What the view sent: messages per channel, clients that joined."""

    messages: int = 0
    clients: int = 0


class LiveView:
    """A Foxglove WebSocket server fed by a guard (see the module docstring).

    Args:
        model: the robot; host, port: where to listen (port 0: any free one, `port` says which);
        name: the server's name, as the app shows it.
    """

    def __init__(self, model: RobotModel, host: str, port: int, name: str = "collide") -> None:
        import foxglove

        self.model = model
        self.frame = frame_of_residual(model, None)
        self.counts = ViewCounts()
        self._queue: collections.deque = collections.deque()
        self._joined: collections.deque = collections.deque()  # clients that subscribed to the robot
        self.context = foxglove.Context()
        self.channels = {topic: foxglove.Channel(topic, schema=foxglove.Schema(
            name=str(doc["title"]), encoding="jsonschema", data=json.dumps(doc).encode()), message_encoding="json",
            context=self.context) for topic, doc in (
                ("/collide/residual", WRENCH_STAMPED), ("/tf", FRAME_TRANSFORMS), ("/collide/robot", SCENE_UPDATE),
                ("/collide/markers", SCENE_UPDATE), ("/collide/events", EVENT), ("/collide/log", LOG))}
        self.robot = [scene_entity(ent, 0, 0, True) for ent in robot_entities(model)]
        self.robot_period_ns = int((LARGE_ROBOT_PERIOD_S if len(json.dumps(self.robot)) > LARGE_ROBOT_BYTES
                                    else ROBOT_PERIOD_S) * 1e9)
        self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context,
                                            server_listener=_listener(self), message_backlog_size=BACKLOG)
        self.port = self.server.port
        self.host = host
        # the state the thread keeps
        self.last_ns = MIN_STAMP_NS  # the latest sample's stamp
        self._next_tf = -1
        self._next_robot: int | None = None
        self._bin: list[np.ndarray] = []  # the residual's current bin: stamps, then residual (6, N), in pieces
        self._bin_w: list[np.ndarray] = []
        self._bin_slot = -1
        self._recent: collections.deque = collections.deque()  # (t_ns, q, residual) for alarms
        self._events: dict[str, dict] = {}  # event id -> what its alarm said, for its end
        self._shown: dict[str, tuple] = {}  # event id -> its last markers (stamp, shown until, message)

    @property
    def url(self) -> str:
        """The Foxglove app's address that opens this server."""
        return self.server.app_url() or f"ws://{self.host}:{self.port}"

    # --- what is handed over (an append each) ---------------------------------------------------------------

    def samples(self, t_ns: np.ndarray, q: np.ndarray, residual: np.ndarray) -> None:
        """Computed samples: stamps (N,) ns, joints (n, N), the residual (6, N) in S."""
        self._queue.append(("samples", t_ns, q, residual))

    def document(self, doc: dict) -> None:
        """An alarm, fault or event end as the guard sends it."""
        self._queue.append(("doc", doc))

    def notice(self, text: str) -> None:
        self._queue.append(("notice", text))

    def close(self) -> None:
        """Send what is still queued, give connected clients `LINGER_S` to take it, then stop the server."""
        self._drain()
        if self._bin:
            self._send_bin()
        if self.counts.clients:
            time.sleep(LINGER_S)
        self.server.stop()

    # --- what is queued, turned into messages (every `TICK_S` in the view's process) -------------------------

    def _drain(self) -> None:
        items = [self._queue.popleft() for _ in range(len(self._queue))]
        pieces = [it[1:] for it in items if it[0] == "samples"]
        if pieces:
            self._samples(np.concatenate([p[0] for p in pieces]), np.concatenate([p[1] for p in pieces], axis=1),
                          np.concatenate([p[2] for p in pieces], axis=1))
        while self._joined:  # (to a client that came, to it alone: the robot, and the markers still shown)
            sink = self._joined.popleft()
            self._log("/collide/robot", self.last_ns, scene_update(self._robot_at(self.last_ns)), sink=sink)
            for ns, until, msg in self._shown.values():
                if until is None or until > self.last_ns:
                    self._log("/collide/markers", ns, msg, sink=sink)
        for it in items:
            if it[0] == "doc":
                self._document(it[1])
            elif it[0] == "notice":
                self._log("/collide/log", self.last_ns, log_message(self.last_ns, INFO, it[1]))

    def _log(self, topic: str, ns: int, msg: dict, sink: int | None = None) -> None:
        self.channels[topic].log(json.dumps(msg).encode(), log_time=int(ns), sink_id=sink)
        self.counts.messages += 1

    def _robot_at(self, ns: int) -> list[dict]:
        stamped = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
        for ent in self.robot:
            ent["timestamp"] = stamped
        return self.robot

    def _samples(self, t_ns: np.ndarray, q: np.ndarray, residual: np.ndarray) -> None:
        t_ns = np.maximum(t_ns, MIN_STAMP_NS)
        self.last_ns = int(t_ns[-1])
        self._recent.append((t_ns, q, residual))
        while self._recent and self._recent[0][0][-1] < self.last_ns - RECENT_NS:
            self._recent.popleft()
        if self._next_robot is None:
            self._next_robot = int(t_ns[0])
        while self._next_robot <= self.last_ns:
            self._log("/collide/robot", self._next_robot, scene_update(self._robot_at(self._next_robot)))
            self._next_robot += self.robot_period_ns
        period = int(round(1e9 / TF_RATE_HZ))
        slot = t_ns // period
        due = np.flatnonzero(np.diff(slot, prepend=self._next_tf) > 0)  # the first sample of each period
        if due.size:
            for k, frames in zip(due.tolist(), transforms(self.model, q[:, due], self.frame), strict=True):
                self._log("/tf", int(t_ns[k]), tf_message(self.model, int(t_ns[k]), frames))
            self._next_tf = int(slot[due[-1]])
        self._decimate(t_ns, residual)

    def _decimate(self, t_ns: np.ndarray, residual: np.ndarray) -> None:
        """Each whole bin's extreme samples out; the last bin waits for a sample after it."""
        slots = t_ns // BIN_NS
        cuts = np.flatnonzero(np.diff(slots, prepend=self._bin_slot if self._bin else slots[0]) != 0)
        start = 0
        for c in cuts.tolist():
            self._bin.append(t_ns[start:c])
            self._bin_w.append(residual[:, start:c])
            self._send_bin()
            start = c
        self._bin.append(t_ns[start:])
        self._bin_w.append(residual[:, start:])
        self._bin_slot = int(slots[-1])

    def _send_bin(self) -> None:
        t = np.concatenate(self._bin)
        w = np.concatenate(self._bin_w, axis=1)
        self._bin, self._bin_w = [], []
        if not t.size:
            return
        keep = np.unique(np.concatenate([w.argmin(axis=1), w.argmax(axis=1)]))
        for ns, msg in wrench_messages(t[keep], self.frame, w[:, keep]):
            self._log("/collide/residual", ns, msg)

    def _near(self, ns: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The joints and the residual (S) of the sample at or just before ``ns``, among the recent ones."""
        for t, q, w in reversed(self._recent):
            if t[0] <= ns:
                k = int(np.searchsorted(t, ns, side="right")) - 1
                return q[:, k], w[:, k]
        return None

    def _document(self, doc: dict) -> None:
        kind = doc.get("kind")
        if kind == "fault":
            level = ERROR if doc.get("stop", True) else WARNING
            self._log("/collide/log", self.last_ns, log_message(self.last_ns, level, f"{doc.get('cause')}: "
                                                                                     f"{doc.get('message')}"))
            return
        if kind not in ("alarm", "end"):
            return
        eid = str(doc["event"])
        if kind == "alarm":
            ns = max(int(doc.get("t_ns") or round(doc["t"] * 1e9)), MIN_STAMP_NS)
            near = self._near(ns)
            force = None if near is None else from_sensor_frame(self.model, near[1][None])[0, :3]
            seen = {"ns": ns, "force": force, "q": None if near is None else near[0]}
            self._events[eid] = seen
            text = f"alarm {eid}: {doc['force']:.1f} N" + (f" on {doc['link']}" if doc.get("link") else "")
            self._log("/collide/log", ns, log_message(ns, WARNING, text))
            self._markers(eid, doc, seen, ns, 0)
            return
        seen = self._events.pop(eid, {"ns": self.last_ns, "force": None, "q": None})
        end_ns = max(int(round(doc["t_end"] * 1e9)), MIN_STAMP_NS)
        onset_ns = max(int(round(doc["t_onset"] * 1e9)), MIN_STAMP_NS)
        e = {"id": eid, "link": doc.get("link"), "peak_force": doc.get("force")}
        self._log("/collide/events", end_ns, event_message(e, onset_ns, end_ns))
        where = f" on {doc['link']}" if doc.get("link") else ""
        self._log("/collide/log", end_ns, log_message(end_ns, INFO, f"end {eid}: peak {doc['force']:.1f} N{where}"))
        self._markers(eid, doc, seen, end_ns, END_SHOWN_NS)

    def _markers(self, eid: str, doc: dict, seen: dict, ns: int, lifetime_ns: int) -> None:
        """The event's entity (its point, force and link) at ``ns``; the same id replaces its alarm's."""
        if doc.get("point") is None:
            return
        force = seen["force"] if seen["force"] is not None else np.array([0.0, 0.0, -float(doc["force"])])
        e = {"id": eid, "point": doc["point"], "force": force, "link": doc.get("link"),
             "peak_force": doc.get("force"), "q_peak": seen["q"]}
        entity = event_entity(self.model, e, int(eid.lstrip("e") or 0) - 1, None)
        if entity is not None:
            msg = scene_update([scene_entity(entity, ns, lifetime_ns, False)])
            self._shown = {k: v for k, v in self._shown.items() if v[1] is None or v[1] > ns}  # (bounded)
            self._shown[eid] = (ns, ns + lifetime_ns if lifetime_ns else None, msg)
            self._log("/collide/markers", ns, msg)


def _listener(view: LiveView):
    """The server's callbacks: a client that subscribes to the robot is sent it (at the next tick)."""
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def on_subscribe(self, client, channel) -> None:
            if channel.topic == "/collide/robot":
                view._joined.append(client.id)
                view.counts.clients += 1

    return Listener()


class _SharedCounts:
    """`ViewCounts` read across processes (the view's child writes them after each tick)."""

    def __init__(self, ctx) -> None:
        self._messages, self._clients = ctx.Value("q", 0, lock=False), ctx.Value("q", 0, lock=False)

    @property
    def messages(self) -> int:
        return int(self._messages.value)

    @property
    def clients(self) -> int:
        return int(self._clients.value)

    def update(self, counts: ViewCounts) -> None:
        self._messages.value, self._clients.value = counts.messages, counts.clients


def _view_loop(model: RobotModel, host: str, port: int, jobs, replies, shared: _SharedCounts, parent: int) -> None:
    """The view's process: a `LiveView` fed from ``jobs`` (lists of what the guard handed over; None ends)."""
    import os
    import queue
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # (Ctrl-C reaches the whole group: the guard closes this)
    try:
        view = LiveView(model, host, port)
    except Exception as error:  # (a port taken, say: the guard is told, in one line)
        replies.put(("error", f"{type(error).__name__}: {error}"))
        return
    replies.put(("up", view.port, view.url))
    try:
        next_tick = time.monotonic() + TICK_S
        while True:
            try:
                batch = jobs.get(timeout=max(next_tick - time.monotonic(), 0.0))
            except queue.Empty:
                batch = []
                if os.getppid() != parent:  # (the guard is gone without a word)
                    return
            if batch is None:
                return
            view._queue.extend(batch)
            if time.monotonic() >= next_tick:
                view._drain()
                shared.update(view.counts)
                next_tick = time.monotonic() + TICK_S
    finally:
        view.close()
        shared.update(view.counts)


def _joined_samples(held: list[tuple]) -> list[tuple]:
    """Each run of sample pieces between what was said as one piece (three arrays to pickle, not three a piece)."""
    out: list[tuple] = []
    run: list[tuple] = []
    for item in [*held, ("end",)]:
        if item[0] == "samples":
            run.append(item)
            continue
        if run:
            out.append(run[0] if len(run) == 1 else ("samples", np.concatenate([r[1] for r in run]),
                                                     *(np.concatenate([r[k] for r in run], axis=1) for k in (2, 3))))
            run = []
        if item[0] != "end":
            out.append(item)
    return out


class ViewProcess:
    """The live view served by a process of its own, so that its work (the messages' JSON, the transforms, the
    server) never takes the guard's interpreter: the guard hands over its samples every `TICK_S` as one message
    and each alarm, fault and notice at once; what the view has not taken after `MAX_PENDING` messages is
    dropped (and counted), never waited for.

    Raises:
        InputError: the server could not start (the port taken, say).
    """

    def __init__(self, model: RobotModel, host: str, port: int) -> None:
        import multiprocessing
        import os

        from ..base.errors import InputError

        ctx = multiprocessing.get_context("spawn")
        self.jobs, replies = ctx.Queue(), ctx.Queue()
        self.counts = _SharedCounts(ctx)
        self.dropped = 0
        self.process = ctx.Process(target=_view_loop, args=(model, host, port, self.jobs, replies, self.counts,
                                                            os.getpid()), name="collide-view", daemon=True)
        self.process.start()
        reply = replies.get(timeout=120)
        if reply[0] == "error":
            self.process.join(5)
            raise InputError("--foxglove", f"{host}:{port}", f"a port the live view can listen on ({reply[1]})")
        self.host, self.port, self.url = host, int(reply[1]), str(reply[2])
        self._held: list[tuple] = []
        self._sent_ns = time.monotonic_ns()
        self._closed = False

    def samples(self, t_ns: np.ndarray, q: np.ndarray, residual: np.ndarray) -> None:
        self._held.append(("samples", t_ns, q, residual))
        if time.monotonic_ns() - self._sent_ns >= TICK_S * 1e9:
            self._send()

    def document(self, doc: dict) -> None:
        self._held.append(("doc", doc))
        self._send()

    def notice(self, text: str) -> None:
        self._held.append(("notice", text))
        self._send()

    def _send(self) -> None:
        held, self._held = _joined_samples(self._held), []
        self._sent_ns = time.monotonic_ns()
        try:
            waiting = self.jobs.qsize()
        except NotImplementedError:  # (macOS)
            waiting = 0
        if waiting > MAX_PENDING:  # the view has fallen behind: its samples go, what was said stays
            kept = [h for h in held if h[0] != "samples"]
            self.dropped += len(held) - len(kept)
            held = kept
        if held:
            self.jobs.put(held)

    def close(self) -> None:
        """Hand over what is held, let the view send it, stop its server."""
        if self._closed:
            return
        self._closed = True
        self._send()
        self.jobs.put(None)
        self.process.join(30)
        if self.process.is_alive():
            self.process.kill()
