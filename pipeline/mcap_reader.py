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
class Scan:
    channels: dict[int, ChannelInfo]
    raw: dict[int, _Raw]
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
                _start, _end, size, _crc = struct.unpack_from("<QQQI", body, 0)
                compression, q = _string(body, 28)
                records_len = struct.unpack_from("<Q", body, q)[0]
                if q + 8 + records_len > len(body):
                    raise ValueError("chunk records past the end of the chunk")
                at = p + 9 + q + 8
                out.append(("chunk", _ChunkRecord(compression, at, at + records_len, size)))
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


def scan(path: str | Path, topics: set[str] | None = None) -> Scan:
    """Read an MCAP file's channels and the raw messages of the chosen topics (all when None).

    Raises:
        InputError: not an MCAP file, or empty.
    """
    path = check_input_file(path, "an MCAP recording")
    source = str(path)
    channels: dict[int, ChannelInfo] = {}
    raw: dict[int, _Raw] = {}
    schema_names: dict[int, tuple[str, str]] = {}
    messages = 0

    def wanted(cid: int) -> bool:
        return cid in channels and (topics is None or channels[cid].topic in topics)

    def take_chunk(data: np.ndarray) -> int:
        want = np.array([cid for cid in channels if wanted(cid)], dtype=np.int64)
        chan, times, offs, lens = _frame(data, want)
        for cid in np.unique(chan):
            sel = chan == cid
            r = raw.setdefault(int(cid), _Raw())
            r.buffers.append(data)
            r.offsets.append(offs[sel])
            r.lengths.append(lens[sel])
            r.log_times.append(times[sel])
            channels[int(cid)].count += int(sel.sum())
        return int(chan.size)

    def define(d) -> None:
        if d[0] == "schema":
            schema_names[d[1]] = (d[2], d[3])
        else:
            name, enc = schema_names.get(d[2], ("", ""))
            channels.setdefault(d[1], ChannelInfo(d[1], d[3], name, enc, d[4]))

    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        try:
            records, truncated = _top_level(mm)
        except InputError:
            raise InputError(source, "", "an MCAP file (it does not start with the MCAP magic bytes)") from None
        # Chunks carry their own Schema and Channel records (a truncated file has no summary
        # to repeat them): register those first, then frame the messages. A chunk that fails
        # to decompress is damaged: keep the others.
        lost_chunks = 0
        decompressed = []
        loose = []
        for rec in records:
            if rec[0] in ("schema", "channel"):
                define(rec)
            elif rec[0] == "message":
                loose.append(rec)
            else:
                chunk = rec[1]
                try:
                    data = np.frombuffer(_decompress(chunk, mm[chunk.start:chunk.end], source), dtype=np.uint8)
                except InputError:
                    raise
                except Exception:  # noqa: BLE001 - a broken compressed chunk: count it as lost and go on
                    lost_chunks += 1
                    continue
                decompressed.append(data)
                for at, length in zip(*_definition_records(data), strict=True):
                    try:
                        define(_read_definition(data, at, length))
                    except (struct.error, UnicodeDecodeError, ValueError):
                        continue
        for data in decompressed:
            messages += take_chunk(data)
        for _, cid, log_time, data in loose:
            if cid in channels:
                channels[cid].count += 1
                if wanted(cid):
                    raw.setdefault(cid, _Raw()).loose.append((data, log_time))
                    messages += 1
    if lost_chunks:
        truncated = (truncated + "; " if truncated else "") + f"{lost_chunks} chunk(s) could not be decompressed"
    if not channels:
        raise InputError(source, "", "an MCAP recording with channels" + (f" ({truncated})" if truncated else ""))
    return Scan(channels, raw, truncated, messages)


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
    """Read joints and wrench from an MCAP file and bring the joints onto the wrench timestamps.

    Joint positions (and velocities, when recorded) are interpolated with a
    cubic spline, smooth to differentiate afterwards. A joint dropout longer
    than ``gap_factor`` joint periods is not interpolated across: wrench
    samples inside it are dropped and the gap reported. ``joint_delay_s``
    says how late the joint timestamps are against the wrench's.

    Raises:
        InputError: no usable channels, missing joint names, duplicate times, bad values.
    """
    source = str(path)
    data = scan(path)
    jc = _pick(data.channels, "joint", joint_topic, source, "--joint-topic")
    wc = _pick(data.channels, "wrench", wrench_topic, source, "--wrench-topic")
    notes = []
    if data.truncated:
        notes.append(f"truncated file: {data.truncated}; kept the {data.messages} complete messages before it")
    rj = data.raw.get(jc.id, _Raw())
    rw = data.raw.get(wc.id, _Raw())
    if jc.message_encoding == "json":
        docs = decode_json(rj, source, jc.topic)
        if not docs:
            raise InputError(source, f"topic {jc.topic}", "at least one joint message")
        keys = docs[0]
        cols = tuple(f"q{k + 1}" for k in range(model.n_joints))
        if cols[0] not in keys:
            cols = tuple(f"q_{j}" for j in model.joint_names)
        tj, qj = _json_stream(docs, cols, source, jc.topic)
        vj = None
    else:
        sj, lj, qj, vj = decode_joint_state(rj, source, jc.topic, model.joint_names)
        tj = np.where(sj > 0, _seconds(sj), _seconds(lj))
    if wc.message_encoding == "json":
        docs = decode_json(rw, source, wc.topic)
        tw, ww = _json_stream(docs, AXES, source, wc.topic)
    else:
        sw, lw, ww = decode_wrench(rw, source, wc.topic)
        tw = np.where(sw > 0, _seconds(sw), _seconds(lw))  # header.stamp, falling back to log time
    if tj.size < 2 or tw.size < 2:
        raise InputError(source, "", f"at least 2 messages on {jc.topic} and on {wc.topic} "
                         f"(found {tj.size} and {tw.size})")
    for name, arr, topic in (("joint", qj, jc.topic), ("wrench", ww, wc.topic)):
        bad = ~np.isfinite(arr)
        if bad.any():
            k = int(np.argmax(bad.any(axis=1)))
            shown = ", ".join(f"{v:.6g}" for v in arr[k])
            raise InputError(source, f"topic {topic} message {k + 1}", f"finite {name} values, got [{shown}]")
    oj = _strictly_increasing(tj, source, jc.topic)
    ow = _strictly_increasing(tw, source, wc.topic)
    vj = vj[oj] if vj is not None else None
    t, q, dq, w, gaps, dropped, align_notes = align_streams(tj[oj] - joint_delay_s, qj[oj], vj, tw[ow], ww[ow],
                                                            gap_factor)
    return McapLog(t, q, dq, w, jc.topic, wc.topic, 1.0 / float(np.median(np.diff(tj[oj]))),
                   1.0 / float(np.median(np.diff(tw[ow]))), gaps, dropped, notes + align_notes)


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
