"""ROS 2 and JSON MCAP recordings: joint states and base wrench, as one aligned log or a stream of chunks.

Channels are found by schema name: ``sensor_msgs/msg/JointState`` and
``geometry_msgs/msg/WrenchStamped`` (CDR encoded, as ``ros2 bag record``
writes them), or JSON channels carrying the canonical field names (``t``,
``q1…`` or ``q_<joint>``, ``fx…mz``). ``joint_topic`` / ``wrench_topic``
choose when several match. The file's records are read by
`ftcollide.io.mcap_records`, the messages decoded by `ftcollide.io.cdr`; here
the joint stream is brought onto the wrench timestamps.
"""

from __future__ import annotations

import mmap
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..base.errors import InputError, check_input_file, option
from .cdr import decode_joint_state, decode_json, decode_wrench, wrench_frame_id
from .mcap_records import (
    AXES,
    COMPILED_MIN_BYTES,
    JOINT_STATE,
    WRENCH_STAMPED,
    ChannelInfo,
    RawMessages,
    add_framed,
    decompress,
    definition_records,
    read_definition,
    top_level,
)
from .retime import STEP as RETIME_STEP
from .retime import WINDOW as RETIME_WINDOW
from .retime import Retimer
from .spline import cubic_spline


@dataclass
class McapLog:
    """Joints brought onto the wrench timestamps, axis-major, plus what was found on the way."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray | None
    wrench: np.ndarray
    joint_topic: str
    wrench_topic: str
    joint_rate_hz: float
    wrench_rate_hz: float
    gaps: list[tuple[float, float]]
    dropped: int
    notes: list[str]


def pick_channel(channels: dict[int, ChannelInfo], kind: str, wanted: str | None, source: str,
                 option: str) -> ChannelInfo:
    for c in channels.values():
        if c.message_encoding == "ros1" and (wanted is None or c.topic == wanted):
            raise InputError(source, f"topic {c.topic}", "ROS 2 (CDR) or JSON messages, found ROS 1 messages "
                             "(message encoding ros1): convert the recording first (e.g. rosbags-convert)")
    if wanted is not None:
        found = [c for c in channels.values() if c.topic == wanted]
        if not found:
            topics = ", ".join(sorted({c.topic for c in channels.values()}))
            raise InputError(source, option, f"a topic '{wanted}' in the file; it has {topics}")
        return _one_channel(found, source)
    ros = JOINT_STATE if kind == "joint" else WRENCH_STAMPED
    names = (ros, ros.replace("/msg/", "/"))
    found = [c for c in channels.values() if c.schema_name in names]
    if not found:  # JSON channels, and CDR channels recorded without their definitions: by topic name
        found = [c for c in channels.values() if _json_kind(c) == kind
                 and (c.message_encoding == "json" or (c.message_encoding == "cdr" and not c.schema_name))]
    if any(c.count for c in found):  # a channel advertised and never published on is not the one meant
        found = [c for c in found if c.count]
    if not found:
        listing = "; ".join(f"{c.topic} ({c.schema_name or c.message_encoding})" for c in channels.values())
        raise InputError(source, "", f"a {ros} channel (or a JSON channel with the canonical fields); "
                         f"found {listing or 'no channels'}")
    if len({c.topic for c in found}) > 1:
        raise InputError(source, option, f"one {kind} topic, found {', '.join(sorted({c.topic for c in found}))}: "
                         f"choose with {option}")
    return _one_channel(found, source)


def _one_channel(found: list[ChannelInfo], source: str) -> ChannelInfo:
    """The one channel of a topic: two on one topic (two recordings merged) would each hold part of it."""
    if len(found) > 1:
        ids = ", ".join(str(c.id) for c in found)
        raise InputError(source, f"topic {found[0].topic}", f"one channel per topic, found {len(found)} (ids {ids}): "
                         "split the recording (mcap filter) or merge its channels")
    return found[0]


def _json_kind(c: ChannelInfo) -> str | None:
    """Guess a channel's content from its topic name (for channels without a ROS schema name)."""
    t = c.topic.lower()
    if "wrench" in t or "force" in t or "ft" in t.split("/"):
        return "wrench"
    if "joint" in t:
        return "joint"
    return None


def _seconds(ns: np.ndarray) -> np.ndarray:
    """Nanoseconds (read as signed 64-bit) to seconds; MCAP times are unsigned, so negatives wrap back."""
    s = ns.astype(np.float64) * 1e-9
    return np.where(ns < 0, s + 2.0**64 * 1e-9, s)


def _json_stream(docs: list[dict], fields: tuple[str, ...], source: str, topic: str):
    t = np.array([d.get("t", d["_log_time_ns"] * 1e-9) for d in docs], dtype=float)
    values = np.empty((len(docs), len(fields)))
    for k, d in enumerate(docs):
        for i, f in enumerate(fields):
            v = d.get(f)
            if not isinstance(v, int | float):
                raise InputError(source, f"topic {topic} message {k + 1} field {f}", f"a number, got {v!r}")
            values[k, i] = v
    return t, values


def load_mcap(
    path: str | Path,
    model,
    joint_topic: str | None = None,
    wrench_topic: str | None = None,
    joint_delay_s: float = 0.0,
    gap_factor: float = 5.0,
    strict: bool = False,
) -> McapLog:
    """Read joints and wrench from an MCAP file and bring the joints onto the wrench timestamps, whole.

    The same as `McapStream`, its pieces joined (for small files, tests and `collide inspect`). A message
    repeating the stamp of the one before it is dropped and said in the notes (``strict``: refused).

    Raises:
        InputError: no usable channels, missing joint names, duplicate times with ``strict``, bad values.
    """
    with McapStream(path, model, joint_topic, wrench_topic, joint_delay_s, gap_factor) as stream:
        stream.strict = strict
        pieces = list(stream)
    t = np.concatenate([p[0] for p in pieces])
    q = np.concatenate([p[1] for p in pieces], axis=1)
    dq = np.concatenate([p[2] for p in pieces], axis=1) if pieces[0][2] is not None else None
    w = np.concatenate([p[3] for p in pieces], axis=1)
    return McapLog(t, q, dq, w, stream.joint_topic, stream.wrench_topic, stream.joint_rate_hz,
                   stream.wrench_rate_hz, stream.gaps, stream.dropped, stream.notes)


# ---------------------------------------------------------------------------
# Streaming: a recording of any length in bounded memory
# ---------------------------------------------------------------------------
SLACK_S = 1.0  # how far a header stamp may fall behind the log time of later chunks' messages
OVERLAP_KNOTS = 40  # joint samples kept beyond each end of an interpolation window
GROUP_BYTES = 16 << 20  # decompressed bytes decoded together


class Ordered:
    """One stream's samples put in time order across groups of chunks, then handed on."""

    def __init__(self, source: str, topic: str, strict: bool = False, slack_s: float = SLACK_S) -> None:
        self.source, self.topic, self.strict, self.slack_s = source, topic, strict, slack_s
        self.t = np.zeros(0)
        self.values: list[np.ndarray] | None = None
        self.last = -np.inf
        self.count = 0
        self.repeated = 0  # messages dropped for repeating the stamp of the one before them
        self.first_repeat: float | None = None

    def push(self, t: np.ndarray, values: list[np.ndarray]) -> None:
        self.count += t.size
        if self.values is not None:
            t = np.concatenate([self.t, t])
            values = [np.concatenate([a, b]) for a, b in zip(self.values, values, strict=True)]
        order = np.argsort(t, kind="stable")
        self.t, self.values = t[order], [v[order] for v in values]
        dup = np.flatnonzero(np.diff(self.t) <= 0) + 1
        if dup.size and self.strict:
            raise InputError(self.source, f"topic {self.topic} at t = {self.t[dup[0]]:.9f} s",
                             f"distinct timestamps, got a duplicate of {self.t[dup[0]]:.9f} s")
        if dup.size:  # a recorder's clock ticking coarser than the messages come: the first is kept, as in tables
            self.repeated += int(dup.size)
            if self.first_repeat is None:
                self.first_repeat = float(self.t[dup[0]])
            keep = np.ones(self.t.size, dtype=bool)
            keep[dup] = False
            self.t, self.values = self.t[keep], [v[keep] for v in self.values]
        if self.t.size and self.t[0] <= self.last:
            raise InputError(self.source, f"topic {self.topic} at t = {self.t[0]:.9f} s",
                             f"messages within {self.slack_s:g} s of time order (it comes after t = "
                             f"{self.last:.9f} s)")

    def pop(self, before: float | None):
        """The samples before ``before`` (all when None), in order."""
        if self.values is None:
            return np.zeros(0), None
        k = self.t.size if before is None else int(np.searchsorted(self.t, before))
        out_t, out_v = self.t[:k], [v[:k] for v in self.values]
        self.t, self.values = self.t[k:], [v[k:] for v in self.values]
        if k:
            self.last = float(out_t[-1])
        return out_t, out_v


class Aligner:
    """Joints onto wrench times by cubic splines per stretch between dropouts, window by window.

    A window's spline reaches `OVERLAP_KNOTS` joint samples beyond the wrench samples it
    serves on both sides, where the end conditions' influence has decayed (by about
    0.27 per knot) below round-off: the whole-stretch spline's values, to rounding. ``plain``: the
    splines in numpy (`ftcollide.io.spline`), for a small file, without importing scipy's.
    """

    def __init__(self, n: int, gap_factor: float, plain: bool = False) -> None:
        self.gap_factor = gap_factor
        self.plain = plain
        self.tj = np.zeros(0)
        self.qj = np.zeros((0, n))
        self.vj: np.ndarray | None = None
        self.has_vel: bool | None = None
        self.tw = np.zeros(0)
        self.ww = np.zeros((0, 6))
        self.nw: np.ndarray | None = None  # the wrench stamps in integer ns, when the recording has them
        self.dt_j: float | None = None
        self.gaps: list[tuple[float, float]] = []
        self.dropped = 0
        self.joint_times: list[np.ndarray] = []  # the first ones, for the joint period

    def add(self, tj, joint_values, tw, wrench_values) -> None:
        if tj.size:
            q, v = joint_values
            has_vel = bool(np.isfinite(v).all()) if v is not None else False
            self.has_vel = has_vel if self.has_vel is None else (self.has_vel and has_vel)
            self.tj = np.concatenate([self.tj, tj])
            self.qj = np.concatenate([self.qj, q])
            self.vj = v if self.vj is None else np.concatenate([self.vj, v]) if v is not None else None
            if sum(x.size for x in self.joint_times) <= 1000:
                self.joint_times.append(tj)
        if tw.size:
            self.tw = np.concatenate([self.tw, tw])
            self.ww = np.concatenate([self.ww, wrench_values[0]])
            ns = wrench_values[1] if len(wrench_values) > 1 else None
            if ns is not None:
                self.nw = ns if self.nw is None else np.concatenate([self.nw, ns])

    def emit(self, final: bool):
        """Aligned ``(t, q (n, N), dq or None, wrench (6, N), stamps_ns or None)`` for the wrench samples that
        can be served now (``stamps_ns``: their stamps in integer ns, when the recording gave them)."""
        if self.tj.size < 2 or self.tw.size == 0:
            if final:
                self.dropped += self.tw.size
                self.tw = self.tw[:0]
                self.nw = None if self.nw is None else self.nw[:0]
            return None
        if self.dt_j is None:
            first = np.concatenate(self.joint_times)
            if first.size <= 1000 and not final:
                return None
            self.dt_j = float(np.median(np.diff(first[:1001])))
        limit = np.inf if final else (self.tj[-OVERLAP_KNOTS - 1] if self.tj.size > OVERLAP_KNOTS + 1 else -np.inf)
        m = int(np.searchsorted(self.tw, limit, side="right"))
        if m == 0:
            return None
        tw, ww = self.tw[:m], self.ww[:m]
        nw = None if self.nw is None else self.nw[:m]
        breaks = np.flatnonzero(np.diff(self.tj) > self.gap_factor * self.dt_j)
        for k in breaks:
            gap = (float(self.tj[k]), float(self.tj[k + 1]))
            if not self.gaps or gap[0] > self.gaps[-1][0]:
                self.gaps.append(gap)
        bounds = np.r_[0, breaks + 1, self.tj.size]
        keep = np.zeros(m, dtype=bool)
        n = self.qj.shape[1]
        q = np.empty((m, n))
        use_vel = self.vj is not None and self.has_vel
        dq = np.empty((m, n)) if use_vel else None
        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
            if hi - lo < 2:
                continue
            seg = (tw >= self.tj[lo]) & (tw <= self.tj[hi - 1])
            if not seg.any():
                continue
            keep |= seg
            first_knot = int(np.searchsorted(self.tj, tw[seg][0]))
            last_knot = int(np.searchsorted(self.tj, tw[seg][-1]))
            a, b = max(lo, first_knot - OVERLAP_KNOTS), min(hi, last_knot + OVERLAP_KNOTS + 1)
            q[seg] = cubic_spline(self.tj[a:b], self.qj[a:b], tw[seg], self.plain)
            if dq is not None and self.vj is not None:
                dq[seg] = cubic_spline(self.tj[a:b], self.vj[a:b], tw[seg], self.plain)
        self.dropped += int((~keep).sum())
        self.tw, self.ww = self.tw[m:], self.ww[m:]
        if self.nw is not None:
            self.nw = self.nw[m:]
        # the joint samples any later wrench sample can still need
        nxt = self.tw[0] if self.tw.size else (self.tj[-1] if final else limit)
        cut = max(0, int(np.searchsorted(self.tj, nxt)) - OVERLAP_KNOTS - 2)
        self.tj, self.qj = self.tj[cut:], self.qj[cut:]
        if self.vj is not None:
            self.vj = self.vj[cut:]
        if not keep.any():
            return None
        return (tw[keep], np.ascontiguousarray(q[keep].T), None if dq is None else np.ascontiguousarray(dq[keep].T),
                np.ascontiguousarray(ww[keep].T), None if nw is None else nw[keep])


class Lost:
    """A stream's messages dropped for a value that is not finite (NaN where a driver lost a reading)."""

    def __init__(self) -> None:
        self.count = 0
        self.first: float | None = None

    def finite(self, stream: AlignedStream, kind: str, t: np.ndarray, values: np.ndarray,
               carried: list[np.ndarray | None]) -> tuple[np.ndarray, list[np.ndarray | None]]:
        """``t`` and the ``carried`` arrays without the messages whose ``values`` (N, k) are not all finite;
        with ``stream.strict``, the first such message is refused instead.

        Raises:
            InputError: a message with a value that is not finite, under ``read.strict``.
        """
        bad = ~np.isfinite(values).all(axis=1) if values.size else np.zeros(t.size, dtype=bool)
        if not bad.any():
            return t, carried
        k = int(np.argmax(bad))
        topic = stream.joint_topic if kind == "joint" else stream.wrench_topic
        if stream.strict:
            shown = ", ".join(f"{v:.6g}" for v in values[k])
            raise InputError(stream.source, f"topic {topic} at t = {float(t[k]):.9f} s",
                             f"finite {kind} values, got [{shown}]")
        if self.first is None:
            self.first = float(t[k])
        self.count += int(bad.sum())
        keep = ~bad
        return t[keep], [None if a is None else a[keep] for a in carried]


class AlignedStream:
    """Two streams (joints, wrench) of a recording brought onto the wrench timestamps, in pieces: the
    driver shared by MCAP recordings (`McapStream`) and ROS bags (`ftcollide.io.bags.BagStream`).

    A subclass gives ``joint_topic``, ``wrench_topic`` and `batches`: the decoded messages in log-time
    order, a batch at a time. Each stream is put in time order with `SLACK_S` of slack across batches;
    joint positions (and velocities, when every message has them) are interpolated with cubic splines,
    smooth to differentiate afterwards; a joint dropout longer than ``gap_factor`` joint periods is not
    interpolated across (its wrench samples are dropped and the gap reported). After iterating:
    ``notes``, ``gaps``, ``dropped``, ``joint_rate_hz``, ``wrench_rate_hz``.
    """

    joint_topic: str
    wrench_topic: str
    slack_s = SLACK_S  # how far a stamp may fall behind the log time of later batches' messages

    def _setup(self, source: str, model, joint_delay_s: float, gap_factor: float) -> None:
        self.source = source
        self.model = model
        self.joint_delay_s = joint_delay_s
        self.gap_factor = gap_factor
        self.notes: list[str] = []
        self.gaps: list[tuple[float, float]] = []
        self.dropped = 0
        self.joint_rate_hz = self.wrench_rate_hz = float("nan")
        self.wrench_frame: str | None = None  # the wrench messages' header.frame_id, when they name one
        self.strict = False  # refuse messages that repeat a stamp (``read.strict``) instead of dropping them

    def batches(self) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray, np.ndarray,
                                        np.ndarray | None, float | None]]:
        """``(tj, qj, vj, tw, ww, tw_ns, later_s)`` per batch: joint times (already less ``joint_delay_s``),
        positions (N, n) and velocities (or None), wrench times and values (M, 6), the wrench stamps in
        integer ns (None when the messages carry float seconds), and the earliest log time (s) still to
        come after the batch (None after the last)."""
        raise NotImplementedError

    def __iter__(self):
        joints = Ordered(self.source, self.joint_topic, self.strict, self.slack_s)
        wrench = Ordered(self.source, self.wrench_topic, self.strict, self.slack_s)
        # a small recording's splines in numpy (as its records are framed in Python): no scipy to import
        aligner = Aligner(self.model.n_coordinates, self.gap_factor, plain=not getattr(self, "compiled", True))
        retime_j, retime_w = Retimer(), Retimer()
        wrench_times: list[np.ndarray] = []
        pending = []
        lost = {"joint": Lost(), "wrench": Lost()}  # messages with a value that is not finite
        for tj, qj, vj, tw, ww, tw_ns, later_s in self.batches():
            tj, (qj, vj) = lost["joint"].finite(self, "joint", tj, qj, [qj, vj])
            tw, (ww, tw_ns) = lost["wrench"].finite(self, "wrench", tw, ww, [ww, tw_ns])
            joints.push(tj, [qj, vj if vj is not None else np.full_like(qj, np.nan)])
            wrench.push(tw, [ww] if tw_ns is None else [ww, tw_ns])
            before = None if later_s is None else later_s - self.slack_s
            final = later_s is None
            tj_out, jv = self._retimed(retime_j, *joints.pop(None if before is None else before - self.joint_delay_s),
                                       final, with_ns=False)
            tw_out, wv = self._retimed(retime_w, *wrench.pop(before), final, with_ns=True)
            if sum(x.size for x in wrench_times) <= 1000:
                wrench_times.append(tw_out)
            aligner.add(tj_out, jv, tw_out, wv)
            if final and (joints.count < 2 or wrench.count < 2):
                raise InputError(self.source, "", f"at least 2 messages on {self.joint_topic} and on "
                                 f"{self.wrench_topic} (found {joints.count} and {wrench.count})")
            piece = aligner.emit(final)
            if piece is not None:
                pending.append(piece)
            # hold back one piece so that the velocity decision (every message has them) holds for all pieces
            while len(pending) > 1:
                yield self._shape(pending.pop(0), aligner)
        self._finish(aligner, wrench_times)
        for stream, retimer in ((joints, retime_j), (wrench, retime_w)):
            if retimer.blocks and retimer.period:
                self.notes.append(f"the stamps on {stream.topic} scatter {1e3 * retimer.jitter_s:.2f} ms rms about the "
                                  f"sender's own {1 / retimer.period:.3f} Hz (stamped on receipt): each put on that "
                                  f"clock, fitted on the last {RETIME_WINDOW:,} messages every {RETIME_STEP}")
        for kind, stream in (("joint", joints), ("wrench", wrench)):
            if lost[kind].count:
                self.notes.append(f"{lost[kind].count:,} message(s) on {stream.topic} with a missing or non-finite "
                                  f"{kind} value dropped (the first at t = {lost[kind].first:.9f} s); pass "
                                  f"{option('read.strict', True)} to refuse such a recording instead")
            if stream.repeated:
                self.notes.append(f"{stream.repeated:,} message(s) on {stream.topic} repeating the stamp of the one "
                                  f"before them dropped (the first at t = {stream.first_repeat:.9f} s); pass "
                                  f"{option('read.strict', True)} to refuse such a recording instead")
        for piece in pending:
            yield self._shape(piece, aligner)

    @staticmethod
    def _retimed(retimer: Retimer, t: np.ndarray, values: list[np.ndarray] | None, final: bool, with_ns: bool):
        """A stream's popped samples through its `Retimer` (held back to whole blocks until the last); ``with_ns``:
        the wrench stream, whose values end with the stamps in integer ns when the recording gave them."""
        if values is None:
            return t, values
        with_ns = with_ns and len(values) == 2
        main = values[:-1] if with_ns else values
        t, main, ns = retimer.push(t, main, values[-1] if with_ns else None)
        if final:
            t2, main2, ns2 = retimer.flush()
            t = np.concatenate([t, t2])
            main = [np.concatenate([a, b]) for a, b in zip(main, main2, strict=True)]
            ns = None if ns is None or ns2 is None else np.concatenate([ns, ns2])
        return t, main + ([ns] if with_ns and ns is not None else [])

    @staticmethod
    def _shape(piece, aligner):
        t, q, dq, w, ns = piece
        return t, q, dq if aligner.has_vel else None, w, ns

    def _finish(self, aligner: Aligner, wrench_times) -> None:
        self.gaps, self.dropped = aligner.gaps, aligner.dropped
        if aligner.dt_j:
            self.joint_rate_hz = 1.0 / aligner.dt_j
        tw = np.concatenate(wrench_times) if wrench_times else np.zeros(0)
        if tw.size > 1:
            self.wrench_rate_hz = 1.0 / float(np.median(np.diff(tw[:1001])))
        if self.gaps:
            self.notes.append(f"{len(self.gaps)} joint dropout(s) longer than {self.gap_factor:g} periods: not "
                              f"interpolated, {self.dropped} wrench samples outside joint coverage dropped")
        elif self.dropped:
            self.notes.append(f"{self.dropped} wrench samples outside the joint stream's time span dropped")


class McapChannels(AlignedStream):
    """What an MCAP recording's readers share: its channels defined from Schema and Channel records, the joint
    and wrench channels picked, and a group of their raw messages decoded (CDR or JSON)."""

    channels: dict[int, ChannelInfo]
    _schemas: dict[int, tuple[str, str]]
    jc: ChannelInfo
    wc: ChannelInfo

    def _usable(self) -> bool:
        try:
            pick_channel(self.channels, "joint", None, self.source, "")
            pick_channel(self.channels, "wrench", None, self.source, "")
        except InputError:
            return False
        return True

    def _define(self, d) -> None:
        if d[0] == "schema":
            self._schemas[d[1]] = (d[2], d[3])
        else:
            name, enc = self._schemas.get(d[2], ("", ""))
            self.channels.setdefault(d[1], ChannelInfo(d[1], d[3], name, enc, d[4]))

    def _decode(self, raw: dict[int, RawMessages], counts: dict[str, int]):
        jc, wc, source = self.jc, self.wc, self.source
        rj, rw = raw.get(jc.id, RawMessages()), raw.get(wc.id, RawMessages())
        if jc.message_encoding == "json":
            docs = decode_json(rj, source, jc.topic)
            vj = None
            if docs:
                cols = tuple(f"q{k + 1}" for k in range(self.model.n_coordinates))
                if cols[0] not in docs[0]:
                    cols = tuple(f"q_{j}" for j in self.model.coordinate_names)
                tj, qj = _json_stream(docs, cols, source, jc.topic)
            else:
                tj, qj = np.zeros(0), np.zeros((0, self.model.n_coordinates))
        else:
            sj, lj, qj, vj = decode_joint_state(rj, source, jc.topic, self.model.coordinate_names)
            if vj is not None and not np.all(np.isfinite(vj)):
                k = int(np.argmax(~np.isfinite(vj).all(axis=1)))
                raise InputError(source, f"topic {jc.topic} message {counts['joint'] + k + 1}",
                                 f"finite joint velocities, got [{', '.join(f'{v:.6g}' for v in vj[k])}]")
            tj = np.where(sj > 0, _seconds(sj), _seconds(lj))
            if vj is None and tj.size:
                vj = np.full_like(qj, np.nan)  # this group has messages without velocities
        tw_ns = None
        if wc.message_encoding == "json":
            docs = decode_json(rw, source, wc.topic)
            tw, ww = _json_stream(docs, AXES, source, wc.topic)
            if docs and "t" not in docs[0]:  # stamped by log time only: integer ns
                tw_ns = np.array([d["_log_time_ns"] for d in docs], dtype=np.int64)
        else:
            sw, lw, ww = decode_wrench(rw, source, wc.topic)
            tw_ns = np.where(sw > 0, sw, lw)  # header.stamp, falling back to log time
            tw = _seconds(tw_ns)
            if self.wrench_frame is None and (rw.loose or any(o.size for o in rw.offsets)):
                self.wrench_frame = wrench_frame_id(rw)
        return tj - self.joint_delay_s, qj, vj, tw, ww, tw_ns


class McapStream(McapChannels):
    """Joints and wrench of an MCAP recording brought onto the wrench timestamps, in pieces.

    Chunks are decompressed and decoded a group at a time (`GROUP_BYTES`); each
    stream is put in time order with `SLACK_S` of slack across groups; joint
    positions (and velocities, when every message has them) are interpolated
    with cubic splines, smooth to differentiate afterwards. A joint dropout
    longer than ``gap_factor`` joint periods is not interpolated across: wrench
    samples inside it are dropped and the gap reported. ``joint_delay_s`` says
    how late the joint timestamps are against the wrench's. Memory is one group
    of chunks and the samples waiting for their neighbours, whatever the length.

    After iterating: ``notes`` (truncation, dropouts, dropped samples), ``gaps``,
    ``dropped``, ``joint_rate_hz``, ``wrench_rate_hz``.

    Raises:
        InputError: not an MCAP file, no usable channels, missing joint names,
            duplicate times, bad values, fewer than 2 messages on a stream.
    """

    def __init__(self, path: str | Path, model, joint_topic: str | None = None, wrench_topic: str | None = None,
                 joint_delay_s: float = 0.0, gap_factor: float = 5.0) -> None:
        path = check_input_file(path, "an MCAP recording")
        self._setup(str(path), model, joint_delay_s, gap_factor)
        self.compiled = os.path.getsize(path) >= COMPILED_MIN_BYTES  # records framed by numba, else in Python
        self._fh = open(path, "rb")  # noqa: SIM115 - closed by close()
        try:
            self._mm = mmap.mmap(self._fh.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:
            self._fh.close()
            raise InputError(self.source, "", "an MCAP file (it does not start with the MCAP magic bytes)") from None
        try:
            self._open(joint_topic, wrench_topic)
        except BaseException:
            self.close()
            raise

    def _open(self, joint_topic, wrench_topic) -> None:
        # The walk touches one page per record header: without readahead, and with those pages
        # let go afterwards, the map adds nothing that grows with the file to this process's memory.
        if hasattr(mmap, "MADV_RANDOM"):
            self._mm.madvise(mmap.MADV_RANDOM)
        try:
            self.records, self.truncated = top_level(self._mm)
        except InputError:
            raise InputError(self.source, "", "an MCAP file (it does not start with the MCAP magic bytes)") from None
        if hasattr(mmap, "MADV_DONTNEED"):
            self._mm.madvise(mmap.MADV_DONTNEED)
        self.channels: dict[int, ChannelInfo] = {}
        self._schemas: dict[int, tuple[str, str]] = {}
        for rec in self.records:
            if rec[0] in ("schema", "channel"):
                self._define(rec)
        if not self._usable():  # definitions only inside the chunks (a file cut before its summary)
            for rec in self.records:
                if rec[0] == "chunk":
                    data = self._decompressed(rec[1])
                    for at, length in zip(*definition_records(data, self.compiled), strict=True):
                        try:
                            self._define(read_definition(data, at, length))
                        except (struct.error, UnicodeDecodeError, ValueError):
                            continue
        if not self.channels:
            extra = f" ({self.truncated})" if self.truncated else ""
            raise InputError(self.source, "", "an MCAP recording with channels" + extra)
        self._count_messages()
        self.jc = pick_channel(self.channels, "joint", joint_topic, self.source, option("read.joint_topic"))
        self.wc = pick_channel(self.channels, "wrench", wrench_topic, self.source, option("read.wrench_topic"))
        self.joint_topic, self.wrench_topic = self.jc.topic, self.wc.topic

    def _count_messages(self) -> None:
        """Each channel's message count, from the summary's statistics, else the chunks' message indexes and the
        loose messages (none of them: the counts stay 0 and no channel is told apart by them). A channel a
        recorder advertised and never published on (``ros2 bag record -a``) then counts for nothing."""
        counts: dict[int, int] = {}
        kinds = [r for r in self.records if r[0] == "counts"]
        stats = [r[1] for r in kinds if r[2] == "statistics"]
        if stats:
            counts = dict(stats[-1])
        else:
            for r in kinds:
                for cid, n in r[1].items():
                    counts[cid] = counts.get(cid, 0) + n
            for r in self.records:
                if r[0] == "message":
                    counts[r[1]] = counts.get(r[1], 0) + 1
        for cid, c in self.channels.items():
            c.count = counts.get(cid, 0)

    def _decompressed(self, chunk) -> np.ndarray:
        # pread, not a slice of the map: mapped pages would count into this process's memory
        data = os.pread(self._fh.fileno(), chunk.end - chunk.start, chunk.start)
        return np.frombuffer(decompress(chunk, data, self.source), dtype=np.uint8)  # damage: an InputError

    def __enter__(self) -> McapStream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        mm = getattr(self, "_mm", None)
        if mm is not None:
            mm.close()
            del self._mm
        if not self._fh.closed:
            self._fh.close()

    def _groups(self):
        """Groups of records (chunks and loose messages) in file order, with the first log time after them."""
        items = [r for r in self.records if r[0] in ("chunk", "message")]
        starts = np.array([r[1].first_ns if r[0] == "chunk" else r[2] for r in items], dtype=np.float64)
        # the earliest log time still to come after item k
        later = np.minimum.accumulate(starts[::-1])[::-1] if items else starts
        group, size = [], 0
        for k, rec in enumerate(items):
            group.append(rec)
            size += rec[1].uncompressed_size if rec[0] == "chunk" else len(rec[3])
            if size >= GROUP_BYTES:
                yield group, (later[k + 1] if k + 1 < len(items) else None)
                group, size = [], 0
        yield group, None

    def _raw(self, group, want: np.ndarray) -> dict[int, RawMessages]:
        raw: dict[int, RawMessages] = {}
        for rec in group:
            if rec[0] == "message":
                if rec[1] in want:
                    raw.setdefault(rec[1], RawMessages()).loose.append((rec[3], rec[2]))
                continue
            add_framed(raw, self._decompressed(rec[1]), want, self.compiled)
        return raw

    def batches(self):
        want = np.array(sorted({self.jc.id, self.wc.id}), dtype=np.int64)
        counts = {"joint": 0, "wrench": 0}
        for group, later_ns in self._groups():
            tj, qj, vj, tw, ww, tw_ns = self._decode(self._raw(group, want), counts)
            counts["joint"] += tj.size
            counts["wrench"] += tw.size
            yield tj, qj, vj, tw, ww, tw_ns, None if later_ns is None else later_ns * 1e-9

    def _finish(self, aligner: Aligner, wrench_times) -> None:
        super()._finish(aligner, wrench_times)
        if self.truncated:
            self.notes.insert(0, f"truncated file: {self.truncated}; kept every complete message before it")
