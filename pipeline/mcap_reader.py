"""ROS 2 and JSON MCAP recordings: joint states and base wrench, decoded in bulk.

Channels are found by schema name: ``sensor_msgs/msg/JointState`` and
``geometry_msgs/msg/WrenchStamped`` (CDR encoded, as ``ros2 bag record``
writes them), or JSON channels carrying the canonical field names (``t``,
``q1…`` or ``q_<joint>``, ``fx…mz``). ``joint_topic`` / ``wrench_topic``
choose when several match.

Speed: chunk records come from the `mcap` library's record-level reader and
are decompressed here; a small numba pass frames the records; the two ROS
message types have a near-fixed CDR layout, so messages of one length are
decoded together with numpy once the layout-defining bytes (string
lengths, joint names, array counts) are checked equal to a reference
message's. Anything else takes a per-message parser. No schema text is
needed for these two types, so bags with IDL-only schemas or without
embedded definitions read the same way.

A truncated file yields every complete message before the damage, and the
reader says what was lost.
"""

from __future__ import annotations

import json
import mmap
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from .errors import InputError, check_input_file

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
AXES = ("fx", "fy", "fz", "mx", "my", "mz")


@dataclass
class ChannelInfo:
    id: int
    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None


@dataclass
class _Raw:
    """Messages of one channel: the bytes of their payloads, and their log times."""

    buffers: list[np.ndarray] = field(default_factory=list)  # (chunk bytes, offsets, lengths, log times)
    offsets: list[np.ndarray] = field(default_factory=list)
    lengths: list[np.ndarray] = field(default_factory=list)
    log_times: list[np.ndarray] = field(default_factory=list)
    loose: list[tuple[bytes, int]] = field(default_factory=list)  # messages outside chunks


@dataclass
class ChannelTimes:
    """What `scan` keeps of one channel: its messages' log times and its first payload."""

    log_times: list[np.ndarray] = field(default_factory=list)  # ns, per chunk, in file order
    loose: list[int] = field(default_factory=list)  # ns, of messages outside chunks
    first: bytes | None = None

    def times_s(self) -> np.ndarray:
        """All log times in s, sorted."""
        return np.sort(np.concatenate([*self.log_times, np.array(self.loose, dtype=np.int64)])) * 1e-9


@dataclass
class Scan:
    channels: dict[int, ChannelInfo]
    times: dict[int, ChannelTimes]
    truncated: str | None  # what was lost, when the file ends early
    messages: int


@njit(cache=True, inline="always")
def _record_length(buf, p, n):  # pragma: no cover - compiled
    """Length of the record at ``p``, or -1 where a damaged length (negative, past the end) ends framing."""
    length = np.int64(0)
    for k in range(8):
        length |= np.int64(buf[p + 1 + k]) << (8 * k)
    if length < 0 or length > n - p - 9:
        return -1
    return length


@njit(cache=True)
def _frame(buf, want):  # pragma: no cover - compiled
    """Message records of a decompressed chunk: channel, log time, payload offset and length."""
    n = buf.shape[0]
    p = 0
    count = 0
    # first pass: count, so the outputs are allocated once
    while p + 9 <= n:
        length = _record_length(buf, p, n)
        if length < 0:
            break
        if buf[p] == 5 and length >= 22:
            count += 1
        p += 9 + length
    chan = np.empty(count, np.int64)
    times = np.empty(count, np.int64)
    offs = np.empty(count, np.int64)
    lens = np.empty(count, np.int64)
    p = 0
    i = 0
    while p + 9 <= n and i < count:
        length = _record_length(buf, p, n)
        if length < 0:
            break
        if buf[p] == 5 and length >= 22:
            c = np.int64(buf[p + 9]) | (np.int64(buf[p + 10]) << 8)
            t = np.int64(0)
            for k in range(8):
                t |= np.int64(buf[p + 15 + k]) << (8 * k)
            chan[i] = c
            times[i] = t
            offs[i] = p + 31
            lens[i] = length - 22
            i += 1
        p += 9 + length
    keep = np.zeros(count, np.bool_)
    for j in range(count):
        for w in want:
            if chan[j] == w:
                keep[j] = True
    return chan[keep], times[keep], offs[keep], lens[keep]


@njit(cache=True)
def _definition_records(buf):  # pragma: no cover - compiled
    """Offsets and lengths of the Schema (0x03) and Channel (0x04) records inside a chunk."""
    n = buf.shape[0]
    p = 0
    out_o = []
    out_l = []
    while p + 9 <= n:
        length = _record_length(buf, p, n)
        if length < 0:
            break
        if buf[p] == 3 or buf[p] == 4:
            out_o.append(p)
            out_l.append(length)
        p += 9 + length
    return out_o, out_l


def _read_definition(buf: np.ndarray, at: int, length: int):
    """Parse one Schema or Channel record found inside a chunk: ('schema', id, name, encoding) or ('channel', ...)."""
    body = buf[at + 9:at + 9 + length].tobytes()

    def string(p):
        n = struct.unpack_from("<I", body, p)[0]
        return body[p + 4:p + 4 + n].decode("utf-8", errors="replace"), p + 4 + n

    if buf[at] == 3:
        sid = struct.unpack_from("<H", body, 0)[0]
        name, p = string(2)
        encoding, p = string(p)
        return ("schema", sid, name, encoding)
    cid, sid = struct.unpack_from("<HH", body, 0)
    topic, p = string(4)
    encoding, p = string(p)
    return ("channel", cid, sid, topic, encoding)


def _decompress(chunk, data, source: str) -> bytes:
    """The records of ``chunk``, whose (compressed) bytes are ``data``."""
    if chunk.compression in ("", None):
        return bytes(data)
    if chunk.compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=chunk.uncompressed_size)
    if chunk.compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise InputError(source, "chunk", f"zstd, lz4 or no compression, got '{chunk.compression}'")


MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x03, 0x04, 0x05, 0x06


@dataclass
class _ChunkRecord:
    """A chunk's compression and where its records lie in the file (read only when decompressed)."""

    compression: str
    start: int
    end: int
    uncompressed_size: int
    first_ns: int = 0  # the log time of its first message (the chunk header's message_start_time)


def _string(body, p: int) -> tuple[str, int]:
    n = struct.unpack_from("<I", body, p)[0]
    if p + 4 + n > len(body):
        raise ValueError("string past the end of its record")
    return bytes(body[p + 4:p + 4 + n]).decode("utf-8", errors="replace"), p + 4 + n


def _top_level(mm) -> tuple[list, str | None]:
    """The top-level records that matter (Schema, Channel, Chunk, Message), skipping the rest by length.

    mcap's StreamReader parses every record, the message indexes after each
    chunk included, in Python: most of the reading time for a file of small
    messages. The layout is simple enough to walk directly.
    """
    n = len(mm)
    if n < 8 or mm[:8] != MAGIC:
        raise InputError("", "", "")
    p = 8
    out: list = []
    problem = None
    view = memoryview(mm)
    while p < n:
        if p + 9 > n:
            problem = f"the file ends inside a record header at byte {p}"
            break
        op = mm[p]
        length = struct.unpack_from("<Q", mm, p + 1)[0]
        if length > n - p - 9:
            problem = f"a record at byte {p} runs past the end of the file (truncated or damaged)"
            break
        body = view[p + 9:p + 9 + length]
        try:
            if op == OP_SCHEMA:
                sid = struct.unpack_from("<H", body, 0)[0]
                name, q = _string(body, 2)
                encoding, q = _string(body, q)
                out.append(("schema", sid, name, encoding))
            elif op == OP_CHANNEL:
                cid, sid = struct.unpack_from("<HH", body, 0)
                topic, q = _string(body, 4)
                encoding, q = _string(body, q)
                out.append(("channel", cid, sid, topic, encoding))
            elif op == OP_CHUNK:
                first_ns, _end, size, _crc = struct.unpack_from("<QQQI", body, 0)
                compression, q = _string(body, 28)
                records_len = struct.unpack_from("<Q", body, q)[0]
                if q + 8 + records_len > len(body):
                    raise ValueError("chunk records past the end of the chunk")
                at = p + 9 + q + 8
                out.append(("chunk", _ChunkRecord(compression, at, at + records_len, size, first_ns)))
            elif op == OP_MESSAGE:
                cid, _seq, log_time, _pub = struct.unpack_from("<HIQQ", body, 0)
                out.append(("message", cid, log_time, bytes(body[22:])))
            elif op == 0x02:  # footer: the end
                break
        except (struct.error, ValueError) as exc:
            problem = f"a damaged record at byte {p} ({exc})"
            break
        finally:
            body.release()
        p += 9 + length
    view.release()  # the map can only close once no view of it is left
    return out, problem


def _add_framed(raw: dict[int, _Raw], data: np.ndarray, want: np.ndarray) -> dict[int, int]:
    """Frame a decompressed chunk's messages of the ``want`` channels into ``raw``; their count per channel."""
    chan, times, offs, lens = _frame(data, want)
    counts = {}
    for cid in np.unique(chan):
        sel = chan == cid
        r = raw.setdefault(int(cid), _Raw())
        r.buffers.append(data)
        r.offsets.append(offs[sel])
        r.lengths.append(lens[sel])
        r.log_times.append(times[sel])
        counts[int(cid)] = int(sel.sum())
    return counts


def scan(path: str | Path) -> Scan:
    """An MCAP file's channels, with each message's log time and each channel's first payload.

    One chunk is decompressed at a time and only 8 bytes per message are
    kept, so a long bag is described in memory far below its size.

    Raises:
        InputError: not an MCAP file, or empty.
    """
    path = check_input_file(path, "an MCAP recording")
    source = str(path)
    channels: dict[int, ChannelInfo] = {}
    times: dict[int, ChannelTimes] = {}
    schema_names: dict[int, tuple[str, str]] = {}
    messages = 0

    def define(d) -> None:
        if d[0] == "schema":
            schema_names[d[1]] = (d[2], d[3])
        else:
            name, enc = schema_names.get(d[2], ("", ""))
            channels.setdefault(d[1], ChannelInfo(d[1], d[3], name, enc, d[4]))

    def entry(cid: int, payload) -> ChannelTimes:  # payload: bytes or a view, copied for the first only
        e = times.setdefault(cid, ChannelTimes())
        if e.first is None:
            e.first = bytes(payload)
        return e

    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        if hasattr(mmap, "MADV_RANDOM"):  # as in McapStream: the walk maps no more than it reads
            mm.madvise(mmap.MADV_RANDOM)
        try:
            records, truncated = _top_level(mm)
        except InputError:
            raise InputError(source, "", "an MCAP file (it does not start with the MCAP magic bytes)") from None
        if hasattr(mmap, "MADV_DONTNEED"):
            mm.madvise(mmap.MADV_DONTNEED)
        # A channel is defined before its first message, in its chunk or earlier (a truncated
        # file has no summary to repeat the definitions). A chunk that fails to decompress is
        # damaged: keep the others.
        lost_chunks = 0
        for rec in records:
            if rec[0] in ("schema", "channel"):
                define(rec)
                continue
            if rec[0] == "message":
                if rec[1] in channels:
                    entry(rec[1], rec[3]).loose.append(rec[2])
                    channels[rec[1]].count += 1
                    messages += 1
                continue
            chunk = rec[1]
            try:
                compressed = os.pread(fh.fileno(), chunk.end - chunk.start, chunk.start)  # not the map's pages
                data = np.frombuffer(_decompress(chunk, compressed, source), dtype=np.uint8)
            except InputError:
                raise
            except Exception:  # noqa: BLE001 - a broken compressed chunk: count it as lost and go on
                lost_chunks += 1
                continue
            for at, length in zip(*_definition_records(data), strict=True):
                try:
                    define(_read_definition(data, at, length))
                except (struct.error, UnicodeDecodeError, ValueError):
                    continue
            chan, log_times, offs, lens = _frame(data, np.array(list(channels), dtype=np.int64))
            for cid in map(int, np.unique(chan)):
                sel = np.flatnonzero(chan == cid)
                o, n = int(offs[sel[0]]), int(lens[sel[0]])
                entry(cid, data[o:o + n]).log_times.append(log_times[sel])
                channels[cid].count += sel.size
            messages += chan.size
    if lost_chunks:
        truncated = (truncated + "; " if truncated else "") + f"{lost_chunks} chunk(s) could not be decompressed"
    if not channels:
        raise InputError(source, "", "an MCAP recording with channels" + (f" ({truncated})" if truncated else ""))
    return Scan(channels, times, truncated, messages)


# ---------------------------------------------------------------------------
# CDR decoding
# ---------------------------------------------------------------------------
def _gather(r: _Raw, length: int, sel_per_chunk) -> np.ndarray:
    """(M, length) bytes of the selected messages (all of one length)."""
    rows = []
    for buf, offs, sel in zip(r.buffers, r.offsets, sel_per_chunk, strict=True):
        if sel.any():
            o = offs[sel]
            rows.append(buf[o[:, None] + np.arange(length)])
    return np.concatenate(rows) if rows else np.zeros((0, length), np.uint8)


def _align(off: int, n: int) -> int:
    return (off + n - 1) & ~(n - 1)


class _Cdr:
    """A little-endian CDR reader over one message payload (after the 4-byte encapsulation header)."""

    def __init__(self, data: bytes, source: str, topic: str) -> None:
        if len(data) < 4 or data[1] not in (0, 1):
            raise InputError(source, f"topic {topic}", "CDR-encoded messages")
        self.little = data[1] == 1
        self.d = memoryview(data)[4:]
        self.p = 0
        self.source, self.topic = source, topic

    def _take(self, fmt: str, size: int, align: int):
        self.p = _align(self.p, align)
        if self.p + size > len(self.d):
            raise InputError(self.source, f"topic {self.topic}", "complete messages (one is cut short)")
        v = struct.unpack_from(("<" if self.little else ">") + fmt, self.d, self.p)
        self.p += size
        return v

    def u32(self) -> int:
        return self._take("I", 4, 4)[0]

    def i32(self) -> int:
        return self._take("i", 4, 4)[0]

    def string(self) -> str:
        n = self.u32()
        if self.p + n > len(self.d):
            raise InputError(self.source, f"topic {self.topic}", "complete messages (a string is cut short)")
        s = bytes(self.d[self.p:self.p + n]).rstrip(b"\x00").decode("utf-8", errors="replace")
        self.p += n
        return s

    def doubles(self, n: int) -> np.ndarray:
        self.p = _align(self.p, 8) if n else self.p
        if self.p + 8 * n > len(self.d):
            raise InputError(self.source, f"topic {self.topic}", "complete messages (an array is cut short)")
        v = np.frombuffer(self.d[self.p:self.p + 8 * n], dtype="<f8" if self.little else ">f8").copy()
        self.p += 8 * n
        return v


def _parse_joint_state(data: bytes, source: str, topic: str) -> dict:
    """Decode one JointState and note where its layout-defining fields sit (message offsets)."""
    c = _Cdr(data, source, topic)
    sec, nsec = c.i32(), c.u32()
    layout = [(c.p + 4, 4)]  # the frame_id length field
    c.string()
    names_start = c.p
    n_names = c.u32()
    names = [c.string() for _ in range(n_names)]
    layout.append((_align(names_start, 4) + 4, c.p - _align(names_start, 4)))  # names count and names
    arrays, offsets = {}, {}
    for key in ("position", "velocity", "effort"):
        n = c.u32()
        layout.append((c.p, 4))  # the array's count field (message offset)
        arrays[key] = c.doubles(n)
        offsets[key] = (c.p + 4 - 8 * n, n)
    return {"stamp_ns": sec * 1_000_000_000 + nsec, "names": names, "arrays": arrays, "offsets": offsets,
            "layout": layout}


def _parse_wrench(data: bytes, source: str, topic: str) -> tuple[int, np.ndarray, int]:
    c = _Cdr(data, source, topic)
    sec, nsec = c.i32(), c.u32()
    c.string()
    w = c.doubles(6)
    return sec * 1_000_000_000 + nsec, w, c.p + 4 - 48


def _by_length(r: _Raw):
    lengths = np.concatenate(r.lengths) if r.lengths else np.zeros(0, np.int64)
    return lengths, np.unique(lengths)


def decode_wrench(r: _Raw, source: str, topic: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stamps (ns), log times (ns) and wrenches (M, 6) of a WrenchStamped channel."""
    stamps, logs, wrench = [], [], []
    lengths_all, unique = _by_length(r)
    for L in unique:
        sel = [lens == L for lens in r.lengths]
        first = next((buf[o[s][0]:o[s][0] + L] for buf, o, s in zip(r.buffers, r.offsets, sel, strict=True)
                      if s.any()))
        _, _, w_at = _parse_wrench(first.tobytes(), source, topic)
        rows = _gather(r, int(L), sel)
        if rows[:, 1].min() != 1 or rows[:, 1].max() != 1:
            raise InputError(source, f"topic {topic}", "little-endian CDR messages")
        sec = rows[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
        nsec = rows[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
        stamps.append(sec * 1_000_000_000 + nsec)
        wrench.append(rows[:, w_at:w_at + 48].copy().view("<f8"))
        logs.append(np.concatenate([t[s] for t, s in zip(r.log_times, sel, strict=True)]))
    for data, log_time in r.loose:
        stamp, w, _ = _parse_wrench(data, source, topic)
        stamps.append(np.array([stamp]))
        wrench.append(w[None])
        logs.append(np.array([log_time]))
    if not stamps:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 6))
    return np.concatenate(stamps), np.concatenate(logs), np.concatenate(wrench)


def decode_joint_state(r: _Raw, source: str, topic: str, joint_names: tuple[str, ...]):
    """Stamps, log times, positions (M, n) and velocities (or None) in the model's joint order."""
    stamps, logs, pos, vel = [], [], [], []
    has_vel = True
    n = len(joint_names)

    def reorder(names: list[str], place: str) -> np.ndarray:
        missing = [j for j in joint_names if j not in names]
        if missing:
            raise InputError(source, place, f"JointState names including {', '.join(missing)} "
                             f"(the message has {', '.join(names) or 'no names'})")
        return np.array([names.index(j) for j in joint_names])

    def slow(data: bytes, log_time: int, place: str) -> None:
        nonlocal has_vel
        m = _parse_joint_state(data, source, topic)
        idx = reorder(m["names"], place)
        p = m["arrays"]["position"]
        if p.size != len(m["names"]):
            raise InputError(source, place, f"one position per joint name ({len(m['names'])}), got {p.size}")
        v = m["arrays"]["velocity"]
        has_vel &= v.size == p.size
        stamps.append(np.array([m["stamp_ns"]]))
        logs.append(np.array([log_time]))
        pos.append(p[idx][None])
        vel.append(v[idx][None] if v.size == p.size else np.full((1, n), np.nan))

    _, unique = _by_length(r)
    for L in unique:
        sel = [lens == L for lens in r.lengths]
        ref_chunk = next(k for k, s in enumerate(sel) if s.any())
        o0 = int(r.offsets[ref_chunk][sel[ref_chunk]][0])
        ref = r.buffers[ref_chunk][o0:o0 + L].tobytes()
        m = _parse_joint_state(ref, source, topic)
        idx = reorder(m["names"], f"topic {topic}")
        rows = _gather(r, int(L), sel)
        t_all = np.concatenate([t[s] for t, s in zip(r.log_times, sel, strict=True)])
        # same length and same layout-defining bytes (frame_id length, names, array counts): same layout
        layout = np.concatenate([np.arange(at, at + size) for at, size in m["layout"]])
        same = (rows[:, 1] == 1) & np.all(rows[:, layout] == np.frombuffer(ref, np.uint8)[layout], axis=1)
        p_at, np_ = m["offsets"]["position"]
        v_at, nv = m["offsets"]["velocity"]
        if np_ != len(m["names"]):
            raise InputError(source, f"topic {topic}", f"one position per joint name ({len(m['names'])}), got {np_}")
        good = np.flatnonzero(same)
        sec = rows[good, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
        nsec = rows[good, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
        stamps.append(sec * 1_000_000_000 + nsec)
        logs.append(t_all[good])
        pos.append(rows[good, p_at:p_at + 8 * np_].copy().view("<f8")[:, idx])
        if nv == np_:
            vel.append(rows[good, v_at:v_at + 8 * nv].copy().view("<f8")[:, idx])
        else:
            has_vel = False
            vel.append(np.full((good.size, n), np.nan))
        for k in np.flatnonzero(~same):
            slow(rows[k].tobytes(), int(t_all[k]), f"topic {topic}")
    for data, log_time in r.loose:
        slow(data, log_time, f"topic {topic}")
    if not stamps:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, n)), None
    velocities = np.concatenate(vel) if has_vel else None
    return np.concatenate(stamps), np.concatenate(logs), np.concatenate(pos), velocities


def decode_json(r: _Raw, source: str, topic: str) -> list[dict]:
    out = []
    for buf, offs, lens, times in zip(r.buffers, r.offsets, r.lengths, r.log_times, strict=True):
        for o, L, t in zip(offs, lens, times, strict=True):
            out.append((bytes(buf[o:o + L]), int(t)))
    out += r.loose
    docs = []
    for k, (data, t) in enumerate(out):
        try:
            d = json.loads(data)
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise InputError(source, f"topic {topic} message {k + 1}", "a JSON object") from None
        if not isinstance(d, dict):
            raise InputError(source, f"topic {topic} message {k + 1}", "a JSON object")
        d.setdefault("_log_time_ns", t)
        docs.append(d)
    return docs


# ---------------------------------------------------------------------------
# streams → one aligned log
# ---------------------------------------------------------------------------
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


def _pick(channels: dict[int, ChannelInfo], kind: str, wanted: str | None, source: str, option: str) -> ChannelInfo:
    if wanted is not None:
        found = [c for c in channels.values() if c.topic == wanted]
        if not found:
            topics = ", ".join(sorted({c.topic for c in channels.values()}))
            raise InputError(source, option, f"a topic '{wanted}' in the file; it has {topics}")
        return found[0]
    ros = JOINT_STATE if kind == "joint" else WRENCH_STAMPED
    names = (ros, ros.replace("/msg/", "/"))
    found = [c for c in channels.values() if c.schema_name in names]
    if not found:  # JSON channels, and CDR channels recorded without their definitions: by topic name
        found = [c for c in channels.values() if _json_kind(c) == kind
                 and (c.message_encoding == "json" or (c.message_encoding == "cdr" and not c.schema_name))]
    if not found:
        listing = "; ".join(f"{c.topic} ({c.schema_name or c.message_encoding})" for c in channels.values())
        raise InputError(source, "", f"a {ros} channel (or a JSON channel with the canonical fields); "
                         f"found {listing or 'no channels'}")
    if len(found) > 1:
        raise InputError(source, option, f"one {kind} topic, found {', '.join(c.topic for c in found)}: "
                         f"choose with {option}")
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
    return ns.astype(np.float64) * 1e-9


def _strictly_increasing(t: np.ndarray, source: str, topic: str) -> np.ndarray:
    order = np.argsort(t, kind="stable")
    ts = t[order]
    dup = np.flatnonzero(np.diff(ts) <= 0)
    if dup.size:
        k = int(order[dup[0] + 1])
        raise InputError(source, f"topic {topic} message {k + 1}",
                         f"distinct timestamps, got a duplicate of {ts[dup[0]]:.9f} s")
    return order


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
) -> McapLog:
    """Read joints and wrench from an MCAP file and bring the joints onto the wrench timestamps, whole.

    The same as `McapStream`, its pieces joined (for small files, tests and `collide inspect`).

    Raises:
        InputError: no usable channels, missing joint names, duplicate times, bad values.
    """
    with McapStream(path, model, joint_topic, wrench_topic, joint_delay_s, gap_factor) as stream:
        pieces = list(stream)
    t = np.concatenate([p[0] for p in pieces])
    q = np.concatenate([p[1] for p in pieces], axis=1)
    dq = np.concatenate([p[2] for p in pieces], axis=1) if pieces[0][2] is not None else None
    w = np.concatenate([p[3] for p in pieces], axis=1)
    return McapLog(t, q, dq, w, stream.joint_topic, stream.wrench_topic, stream.joint_rate_hz,
                   stream.wrench_rate_hz, stream.gaps, stream.dropped, stream.notes)


def align_streams(tj, qj, vj, tw, ww, gap_factor: float = 5.0):
    """Bring joint samples (tj, (Mj, n)) onto wrench times (tw, (Mw, 6)), axis-major out.

    Cubic splines per stretch between dropouts (smooth to differentiate
    afterwards); wrench samples outside the joint coverage or inside a
    dropout longer than ``gap_factor`` joint periods are dropped.

    Returns:
        ``(t, q (n, N), dq (n, N) or None, wrench (6, N), gaps, dropped, notes)``.
    """
    from scipy.interpolate import CubicSpline

    dt_j = float(np.median(np.diff(tj)))
    breaks = np.flatnonzero(np.diff(tj) > gap_factor * dt_j)
    gaps = [(float(tj[k]), float(tj[k + 1])) for k in breaks]
    bounds = np.r_[0, breaks + 1, tj.size]
    keep = np.zeros(tw.size, dtype=bool)
    q = np.empty((tw.size, qj.shape[1]))
    dq = np.empty((tw.size, qj.shape[1])) if vj is not None else None
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        if hi - lo < 2:
            continue
        seg = (tw >= tj[lo]) & (tw <= tj[hi - 1])
        keep |= seg
        q[seg] = CubicSpline(tj[lo:hi], qj[lo:hi], axis=0)(tw[seg])
        if dq is not None:
            dq[seg] = CubicSpline(tj[lo:hi], vj[lo:hi], axis=0)(tw[seg])
    dropped = int((~keep).sum())
    notes = []
    if gaps:
        notes.append(f"{len(gaps)} joint dropout(s) longer than {gap_factor:g} periods: not interpolated, "
                     f"{dropped} wrench samples outside joint coverage dropped")
    elif dropped:
        notes.append(f"{dropped} wrench samples outside the joint stream's time span dropped")
    t = tw[keep]
    return (t, np.ascontiguousarray(q[keep].T), None if dq is None else np.ascontiguousarray(dq[keep].T),
            np.ascontiguousarray(ww[keep].T), gaps, dropped, notes)


# ---------------------------------------------------------------------------
# Streaming: a recording of any length in bounded memory
# ---------------------------------------------------------------------------
SLACK_S = 1.0  # how far a header stamp may fall behind the log time of later chunks' messages
OVERLAP_KNOTS = 40  # joint samples kept beyond each end of an interpolation window
GROUP_BYTES = 16 << 20  # decompressed bytes decoded together


class _Ordered:
    """One stream's samples put in time order across groups of chunks, then handed on."""

    def __init__(self, source: str, topic: str) -> None:
        self.source, self.topic = source, topic
        self.t = np.zeros(0)
        self.values: list[np.ndarray] | None = None
        self.last = -np.inf
        self.count = 0

    def push(self, t: np.ndarray, values: list[np.ndarray]) -> None:
        self.count += t.size
        if self.values is not None:
            t = np.concatenate([self.t, t])
            values = [np.concatenate([a, b]) for a, b in zip(self.values, values, strict=True)]
        order = np.argsort(t, kind="stable")
        self.t, self.values = t[order], [v[order] for v in values]
        dup = np.flatnonzero(np.diff(self.t) <= 0)
        if dup.size:
            raise InputError(self.source, f"topic {self.topic} at t = {self.t[dup[0]]:.9f} s",
                             f"distinct timestamps, got a duplicate of {self.t[dup[0]]:.9f} s")
        if self.t.size and self.t[0] <= self.last:
            raise InputError(self.source, f"topic {self.topic} at t = {self.t[0]:.9f} s",
                             f"messages within {SLACK_S:g} s of time order (it comes after t = {self.last:.9f} s)")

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


class _Aligner:
    """Joints onto wrench times by cubic splines per stretch between dropouts, window by window.

    A window's spline reaches `OVERLAP_KNOTS` joint samples beyond the wrench samples it
    serves on both sides, where the end conditions' influence has decayed (by about
    0.27 per knot) below round-off: the whole-stretch spline's values, to rounding.
    """

    def __init__(self, n: int, gap_factor: float) -> None:
        self.gap_factor = gap_factor
        self.tj = np.zeros(0)
        self.qj = np.zeros((0, n))
        self.vj: np.ndarray | None = None
        self.has_vel: bool | None = None
        self.tw = np.zeros(0)
        self.ww = np.zeros((0, 6))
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

    def emit(self, final: bool):
        """Aligned ``(t, q (n, N), dq or None, wrench (6, N))`` for the wrench samples that can be served now."""
        from scipy.interpolate import CubicSpline

        if self.tj.size < 2 or self.tw.size == 0:
            if final:
                self.dropped += self.tw.size
                self.tw = self.tw[:0]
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
            first = int(np.searchsorted(self.tj, tw[seg][0]))
            last = int(np.searchsorted(self.tj, tw[seg][-1]))
            a, b = max(lo, first - OVERLAP_KNOTS), min(hi, last + OVERLAP_KNOTS + 1)
            q[seg] = CubicSpline(self.tj[a:b], self.qj[a:b], axis=0)(tw[seg])
            if dq is not None:
                dq[seg] = CubicSpline(self.tj[a:b], self.vj[a:b], axis=0)(tw[seg])
        self.dropped += int((~keep).sum())
        self.tw, self.ww = self.tw[m:], self.ww[m:]
        # the joint samples any later wrench sample can still need
        nxt = self.tw[0] if self.tw.size else (self.tj[-1] if final else limit)
        cut = max(0, int(np.searchsorted(self.tj, nxt)) - OVERLAP_KNOTS - 2)
        self.tj, self.qj = self.tj[cut:], self.qj[cut:]
        if self.vj is not None:
            self.vj = self.vj[cut:]
        if not keep.any():
            return None
        return (tw[keep], np.ascontiguousarray(q[keep].T), None if dq is None else np.ascontiguousarray(dq[keep].T),
                np.ascontiguousarray(ww[keep].T))


class McapStream:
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
        self.source = str(path)
        self.model = model
        self.joint_delay_s = joint_delay_s
        self.gap_factor = gap_factor
        self.notes: list[str] = []
        self.gaps: list[tuple[float, float]] = []
        self.dropped = 0
        self.joint_rate_hz = self.wrench_rate_hz = float("nan")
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
            self.records, self.truncated = _top_level(self._mm)
        except InputError:
            raise InputError(self.source, "", "an MCAP file (it does not start with the MCAP magic bytes)") from None
        if hasattr(mmap, "MADV_DONTNEED"):
            self._mm.madvise(mmap.MADV_DONTNEED)
        self.channels: dict[int, ChannelInfo] = {}
        self._schemas: dict[int, tuple[str, str]] = {}
        for rec in self.records:
            if rec[0] in ("schema", "channel"):
                self._define(rec)
        self.lost_chunks = 0
        if not self._usable():  # definitions only inside the chunks (a file cut before its summary)
            for rec in self.records:
                if rec[0] == "chunk":
                    data = self._decompressed(rec[1])
                    if data is not None:
                        for at, length in zip(*_definition_records(data), strict=True):
                            try:
                                self._define(_read_definition(data, at, length))
                            except (struct.error, UnicodeDecodeError, ValueError):
                                continue
            self.lost_chunks = 0  # counted again when the chunks are read for their messages
        if not self.channels:
            extra = f" ({self.truncated})" if self.truncated else ""
            raise InputError(self.source, "", "an MCAP recording with channels" + extra)
        self.jc = _pick(self.channels, "joint", joint_topic, self.source, "--joint-topic")
        self.wc = _pick(self.channels, "wrench", wrench_topic, self.source, "--wrench-topic")
        self.joint_topic, self.wrench_topic = self.jc.topic, self.wc.topic

    def _usable(self) -> bool:
        try:
            _pick(self.channels, "joint", None, self.source, "")
            _pick(self.channels, "wrench", None, self.source, "")
        except InputError:
            return False
        return True

    def _define(self, d) -> None:
        if d[0] == "schema":
            self._schemas[d[1]] = (d[2], d[3])
        else:
            name, enc = self._schemas.get(d[2], ("", ""))
            self.channels.setdefault(d[1], ChannelInfo(d[1], d[3], name, enc, d[4]))

    def _decompressed(self, chunk) -> np.ndarray | None:
        # pread, not a slice of the map: mapped pages would count into this process's memory
        data = os.pread(self._fh.fileno(), chunk.end - chunk.start, chunk.start)
        try:
            return np.frombuffer(_decompress(chunk, data, self.source), dtype=np.uint8)
        except InputError:
            raise
        except Exception:  # noqa: BLE001 - a broken compressed chunk: count it as lost and go on
            self.lost_chunks += 1
            return None

    def __enter__(self) -> McapStream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if getattr(self, "_mm", None) is not None:
            self._mm.close()
            self._mm = None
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

    def _raw(self, group, want: np.ndarray) -> dict[int, _Raw]:
        raw: dict[int, _Raw] = {}
        for rec in group:
            if rec[0] == "message":
                if rec[1] in want:
                    raw.setdefault(rec[1], _Raw()).loose.append((rec[3], rec[2]))
                continue
            data = self._decompressed(rec[1])
            if data is not None:
                _add_framed(raw, data, want)
        return raw

    def _decode(self, raw: dict[int, _Raw], counts: dict[str, int]):
        jc, wc, source = self.jc, self.wc, self.source
        rj, rw = raw.get(jc.id, _Raw()), raw.get(wc.id, _Raw())
        if jc.message_encoding == "json":
            docs = decode_json(rj, source, jc.topic)
            vj = None
            if docs:
                cols = tuple(f"q{k + 1}" for k in range(self.model.n_joints))
                if cols[0] not in docs[0]:
                    cols = tuple(f"q_{j}" for j in self.model.joint_names)
                tj, qj = _json_stream(docs, cols, source, jc.topic)
            else:
                tj, qj = np.zeros(0), np.zeros((0, self.model.n_joints))
        else:
            sj, lj, qj, vj = decode_joint_state(rj, source, jc.topic, self.model.joint_names)
            tj = np.where(sj > 0, _seconds(sj), _seconds(lj))
            if vj is None and tj.size:
                vj = np.full_like(qj, np.nan)  # this group has messages without velocities
        if wc.message_encoding == "json":
            tw, ww = _json_stream(decode_json(rw, source, wc.topic), AXES, source, wc.topic)
        else:
            sw, lw, ww = decode_wrench(rw, source, wc.topic)
            tw = np.where(sw > 0, _seconds(sw), _seconds(lw))  # header.stamp, falling back to log time
        for name, arr, topic, seen in (("joint", qj, jc.topic, counts["joint"]),
                                       ("wrench", ww, wc.topic, counts["wrench"])):
            bad = ~np.isfinite(arr)
            if bad.any():
                k = int(np.argmax(bad.any(axis=1)))
                shown = ", ".join(f"{v:.6g}" for v in arr[k])
                raise InputError(source, f"topic {topic} message {seen + k + 1}",
                                 f"finite {name} values, got [{shown}]")
        return tj - self.joint_delay_s, qj, vj, tw, ww

    def __iter__(self):
        n = self.model.n_joints
        joints = _Ordered(self.source, self.jc.topic)
        wrench = _Ordered(self.source, self.wc.topic)
        aligner = _Aligner(n, self.gap_factor)
        want = np.array(sorted({self.jc.id, self.wc.id}), dtype=np.int64)
        wrench_times: list[np.ndarray] = []
        counts = {"joint": 0, "wrench": 0}
        pending = []
        for group, later_ns in self._groups():
            tj, qj, vj, tw, ww = self._decode(self._raw(group, want), counts)
            counts["joint"] += tj.size
            counts["wrench"] += tw.size
            joints.push(tj, [qj, vj if vj is not None else np.full_like(qj, np.nan)])
            wrench.push(tw, [ww])
            before = None if later_ns is None else later_ns * 1e-9 - SLACK_S
            tj_out, jv = joints.pop(None if before is None else before - self.joint_delay_s)
            tw_out, wv = wrench.pop(before)
            if sum(x.size for x in wrench_times) <= 1000:
                wrench_times.append(tw_out)
            aligner.add(tj_out, jv, tw_out, wv)
            final = later_ns is None
            if final and (joints.count < 2 or wrench.count < 2):
                raise InputError(self.source, "", f"at least 2 messages on {self.jc.topic} and on {self.wc.topic} "
                                 f"(found {joints.count} and {wrench.count})")
            piece = aligner.emit(final)
            if piece is not None:
                pending.append(piece)
            # hold back one piece so that the velocity decision (every message has them) holds for all pieces
            while len(pending) > 1:
                yield self._shape(pending.pop(0), aligner)
        self._finish(aligner, wrench_times)
        for piece in pending:
            yield self._shape(piece, aligner)

    def _shape(self, piece, aligner):
        t, q, dq, w = piece
        return t, q, dq if aligner.has_vel else None, w

    def _finish(self, aligner: _Aligner, wrench_times) -> None:
        self.gaps, self.dropped = aligner.gaps, aligner.dropped
        if aligner.dt_j:
            self.joint_rate_hz = 1.0 / aligner.dt_j
        tw = np.concatenate(wrench_times) if wrench_times else np.zeros(0)
        if tw.size > 1:
            self.wrench_rate_hz = 1.0 / float(np.median(np.diff(tw[:1001])))
        truncated = self.truncated
        if self.lost_chunks:
            lost = f"{self.lost_chunks} chunk(s) could not be decompressed"
            truncated = f"{truncated}; {lost}" if truncated else lost
        if truncated:
            self.notes.append(f"truncated file: {truncated}; kept every complete message before it")
        if self.gaps:
            self.notes.append(f"{len(self.gaps)} joint dropout(s) longer than {self.gap_factor:g} periods: not "
                              f"interpolated, {self.dropped} wrench samples outside joint coverage dropped")
        elif self.dropped:
            self.notes.append(f"{self.dropped} wrench samples outside the joint stream's time span dropped")
