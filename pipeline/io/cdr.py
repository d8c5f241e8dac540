"""Decoding ROS 2 messages from MCAP payloads: CDR ``JointState`` and ``WrenchStamped``, and JSON channels.

The two ROS message types have a near-fixed CDR layout, so messages of one
length are decoded together with numpy once the layout-defining bytes
(string lengths, joint names, array counts) are checked equal to a
reference message's. Anything else takes a per-message parser. No schema
text is needed for these two types, so bags with IDL-only schemas or
without embedded definitions read the same way.
"""

from __future__ import annotations

import json
import struct

import numpy as np

from ..base.errors import InputError
from .mcap_records import RawMessages


def _gather(r: RawMessages, length: int, sel_per_chunk) -> np.ndarray:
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


def parse_joint_state(data: bytes, source: str, topic: str) -> dict:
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


def parse_wrench(data: bytes, source: str, topic: str) -> tuple[int, np.ndarray, int]:
    c = _Cdr(data, source, topic)
    sec, nsec = c.i32(), c.u32()
    c.string()
    w = c.doubles(6)
    return sec * 1_000_000_000 + nsec, w, c.p + 4 - 48


def wrench_frame_id(r: RawMessages) -> str | None:
    """The ``header.frame_id`` of a WrenchStamped channel's first message (None when it names none)."""
    if r.loose:
        data = r.loose[0][0]
    else:
        found = next(((b, o, n) for b, o, n in zip(r.buffers, r.offsets, r.lengths, strict=True) if o.size), None)
        if found is None:
            return None
        buf, o, n = found
        data = buf[int(o[0]):int(o[0]) + int(n[0])].tobytes()
    if len(data) < 16:
        return None
    length = struct.unpack_from("<I", data, 12)[0]  # after the encapsulation header and the stamp
    name = data[16:16 + max(length - 1, 0)].decode("utf-8", errors="replace") if 16 + length <= len(data) else ""
    return name or None


def _by_length(r: RawMessages):
    lengths = np.concatenate(r.lengths) if r.lengths else np.zeros(0, np.int64)
    return lengths, np.unique(lengths)


def decode_wrench(r: RawMessages, source: str, topic: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stamps (ns), log times (ns) and wrenches (M, 6) of a WrenchStamped channel."""
    stamps, logs, wrench = [], [], []
    lengths_all, unique = _by_length(r)
    for L in unique:
        sel = [lens == L for lens in r.lengths]
        first = next((buf[o[s][0]:o[s][0] + L] for buf, o, s in zip(r.buffers, r.offsets, sel, strict=True)
                      if s.any()))
        _, _, w_at = parse_wrench(first.tobytes(), source, topic)
        rows = _gather(r, int(L), sel)
        if rows[:, 1].min() != 1 or rows[:, 1].max() != 1:
            raise InputError(source, f"topic {topic}", "little-endian CDR messages")
        sec = rows[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
        nsec = rows[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
        stamps.append(sec * 1_000_000_000 + nsec)
        wrench.append(rows[:, w_at:w_at + 48].copy().view("<f8"))
        logs.append(np.concatenate([t[s] for t, s in zip(r.log_times, sel, strict=True)]))
    for data, log_time in r.loose:
        stamp, w, _ = parse_wrench(data, source, topic)
        stamps.append(np.array([stamp]))
        wrench.append(w[None])
        logs.append(np.array([log_time]))
    if not stamps:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 6))
    return np.concatenate(stamps), np.concatenate(logs), np.concatenate(wrench)


def decode_joint_state(r: RawMessages, source: str, topic: str, joint_names: tuple[str, ...]):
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
        m = parse_joint_state(data, source, topic)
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
        m = parse_joint_state(ref, source, topic)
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


def decode_json(r: RawMessages, source: str, topic: str) -> list[dict]:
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


# Encoding: the two message types written (a recording, a simulated log)

# The standard ROS 2 definitions of the two message types, as ros2msg text with dependencies.
_SEP = "\n" + "=" * 80 + "\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id"
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec"
JOINT_STATE_DEF = _SEP.join(["std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
                             "float64[] effort", _HEADER, _TIME])
WRENCH_STAMPED_DEF = _SEP.join(["std_msgs/Header header\ngeometry_msgs/Wrench wrench", _HEADER, _TIME,
                                "MSG: geometry_msgs/Wrench\ngeometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque",
                                "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z"])


class CdrWriter:
    def __init__(self) -> None:
        self.b = bytearray(b"\x00\x01\x00\x00")  # CDR_LE encapsulation

    def _align(self, n: int) -> None:
        while (len(self.b) - 4) % n:
            self.b.append(0)

    def u32(self, v: int) -> None:
        self._align(4)
        self.b += struct.pack("<I", v)

    def i32(self, v: int) -> None:
        self._align(4)
        self.b += struct.pack("<i", v)

    def string(self, s: str) -> None:
        data = s.encode() + b"\x00"
        self.u32(len(data))
        self.b += data

    def f64s(self, values, with_count: bool = True) -> None:
        values = np.asarray(values, dtype="<f8")
        if with_count:
            self.u32(values.size)
        if values.size or not with_count:
            self._align(8)
            self.b += values.tobytes()


def _stamp(t: float) -> tuple[int, int]:
    ns = int(round(t * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


def cdr_joint_state(t: float, names, q, dq=None, frame: str = "") -> bytes:
    w = CdrWriter()
    sec, nsec = _stamp(t)
    w.i32(sec)
    w.u32(nsec)
    w.string(frame)
    w.u32(len(names))
    for n in names:
        w.string(n)
    w.f64s(q)
    w.f64s(dq if dq is not None else [])
    w.f64s([])
    return bytes(w.b)


def cdr_wrench_stamped(t: float, wrench, frame: str = "ft_sensor") -> bytes:
    w = CdrWriter()
    sec, nsec = _stamp(t)
    w.i32(sec)
    w.u32(nsec)
    w.string(frame)
    w.f64s(wrench, with_count=False)
    return bytes(w.b)


class StampedEncoder:
    """JointState (names and frame fixed) and WrenchStamped messages at a watch's rate: the bytes
    `cdr_joint_state` and `cdr_wrench_stamped` give, from a layout worked out once (stamps in ns)."""

    def __init__(self, names, frame: str = "ft_sensor", joint_frame: str = "") -> None:
        head = CdrWriter()
        head.i32(0)
        head.u32(0)
        self._wrench_tail = _tail_after(head, frame)
        self._joint_tail = _tail_after(head, joint_frame)
        w = CdrWriter()
        w.b = bytearray(b"\x00\x01\x00\x00" + bytes(8) + self._joint_tail)
        w.u32(len(names))
        for n in names:
            w.string(n)
        w.u32(len(names))
        w._align(8)
        self._joint_names = bytes(w.b[12 + len(self._joint_tail):])
        self.n = len(names)
        self._wrench_pad = (-(len(self._wrench_tail) + 8)) % 8
        self._stamp = struct.Struct("<iI")

    def wrench(self, ns: int, wrench: np.ndarray) -> bytes:
        return (b"\x00\x01\x00\x00" + self._stamp.pack(*divmod(ns, 1_000_000_000)) + self._wrench_tail
                + bytes(self._wrench_pad) + np.asarray(wrench, dtype="<f8").tobytes())

    def joint_state(self, ns: int, q: np.ndarray, dq: np.ndarray) -> bytes:
        body = (b"\x00\x01\x00\x00" + self._stamp.pack(*divmod(ns, 1_000_000_000)) + self._joint_tail
                + self._joint_names + np.asarray(q, dtype="<f8").tobytes())
        # velocity: its count (aligned 4, then 8 for the values), then effort's empty count
        pad = (-(len(body) - 4)) % 4
        body += bytes(pad) + struct.pack("<I", self.n)
        body += bytes((-(len(body) - 4)) % 8) + np.asarray(dq, dtype="<f8").tobytes()
        return body + struct.pack("<I", 0)


def _tail_after(head: CdrWriter, frame: str) -> bytes:
    w = CdrWriter()
    w.b = bytearray(head.b)
    w.string(frame)
    return bytes(w.b[len(head.b):])
