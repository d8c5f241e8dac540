"""The MCAP file itself: its records, chunks and channels, read in bulk.

Chunk records come from the `mcap` library's record-level reader and are
decompressed here; a small numba pass (`ftcollide.io.mcap_framing`; in
Python for a file under `COMPILED_MIN_BYTES`, the same records) frames the
records of a chunk into per-channel payload offsets (`RawMessages`), which
`ftcollide.io.cdr` decodes.
`scan` walks a whole file one chunk at a time for `collide inspect`. A
truncated file yields every complete message before the damage, and the
reader says what was lost.
"""

from __future__ import annotations

import mmap
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..base.errors import InputError, check_input_file

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
STAMPED = (JOINT_STATE, WRENCH_STAMPED, "sensor_msgs/JointState", "geometry_msgs/WrenchStamped")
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
class RawMessages:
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
    stamps: list[np.ndarray] = field(default_factory=list)  # ns, header.stamp of CDR messages in chunks
    loose_stamps: list[int] = field(default_factory=list)

    def times_s(self) -> np.ndarray:
        """All log times in s, sorted."""
        return np.sort(np.concatenate([*self.log_times, np.array(self.loose, dtype=np.int64)])) * 1e-9

    def stamp_times_s(self) -> np.ndarray | None:
        """Each message's time as compensation takes it, ordered by log time: its header.stamp, or its log time
        where the stamp is 0; None when the channel's messages carry no stamps."""
        chunked = sum(a.size for a in self.log_times)
        if sum(a.size for a in self.stamps) != chunked or len(self.loose_stamps) != len(self.loose):
            return None
        if chunked + len(self.loose) == 0:
            return None
        log = np.concatenate([*self.log_times, np.array(self.loose, dtype=np.int64)])
        stamp = np.concatenate([*self.stamps, np.array(self.loose_stamps, dtype=np.int64)])
        order = np.argsort(log, kind="stable")
        return np.where(stamp > 0, stamp, log)[order].astype(np.float64) * 1e-9


def header_stamps(data: np.ndarray, offsets: np.ndarray, lengths: np.ndarray) -> np.ndarray | None:
    """``header.stamp`` (ns) of CDR messages that start with a std_msgs/Header (JointState, WrenchStamped).

    After the 4-byte encapsulation header come ``int32 sec`` and ``uint32
    nanosec``, little- or big-endian as the encapsulation says.
    """
    if lengths.size == 0 or lengths.min() < 12:
        return None
    little = data[offsets + 1] == 1
    b = data[offsets[:, None] + np.arange(4, 12)].astype(np.int64)
    le_sec = b[:, 0] | (b[:, 1] << 8) | (b[:, 2] << 16) | (b[:, 3] << 24)
    le_ns = b[:, 4] | (b[:, 5] << 8) | (b[:, 6] << 16) | (b[:, 7] << 24)
    be_sec = b[:, 3] | (b[:, 2] << 8) | (b[:, 1] << 16) | (b[:, 0] << 24)
    be_ns = b[:, 7] | (b[:, 6] << 8) | (b[:, 5] << 16) | (b[:, 4] << 24)
    sec = np.where(little, le_sec, be_sec)
    sec = np.where(sec >= 2**31, sec - 2**32, sec)  # int32
    return sec * 1_000_000_000 + np.where(little, le_ns, be_ns)


@dataclass
class Scan:
    channels: dict[int, ChannelInfo]
    times: dict[int, ChannelTimes]
    truncated: str | None  # what was lost, when the file ends early
    messages: int


# a smaller file is framed in Python: loading numba would cost more (0.9 s); about the size of the shortest
# log compensated compiled (`ftcollide.stages.options.COMPILED_MIN_SAMPLES` at 40 bytes a sample)
COMPILED_MIN_BYTES = 2 << 20


def _frame_plain(buf: np.ndarray, want: np.ndarray):
    """`ftcollide.io.mcap_framing.frame` in Python: the same records, for a small file."""
    data = buf.tobytes()
    n = len(data)
    wanted = {int(w) for w in want}
    chan: list[int] = []
    times: list[int] = []
    offs: list[int] = []
    lens: list[int] = []
    p = 0
    while p + 9 <= n:
        op, length = struct.unpack_from("<BQ", data, p)
        if length > n - p - 9:  # a damaged length ends framing
            break
        if op == 5 and length >= 22:
            c = data[p + 9] | data[p + 10] << 8
            if c in wanted:
                chan.append(c)
                times.append(struct.unpack_from("<q", data, p + 15)[0])
                offs.append(p + 31)
                lens.append(length - 22)
        p += 9 + length
    return tuple(np.array(x, dtype=np.int64) for x in (chan, times, offs, lens))


def _definitions_plain(buf: np.ndarray) -> tuple[list[int], list[int]]:
    """`ftcollide.io.mcap_framing.definition_records` in Python."""
    data = buf.tobytes()
    n = len(data)
    out_o: list[int] = []
    out_l: list[int] = []
    p = 0
    while p + 9 <= n:
        op, length = struct.unpack_from("<BQ", data, p)
        if length > n - p - 9:
            break
        if op in (3, 4):
            out_o.append(p)
            out_l.append(length)
        p += 9 + length
    return out_o, out_l


def frame(buf: np.ndarray, want: np.ndarray, compiled: bool = True):
    """Message records of a decompressed chunk: channel, log time, payload offset and length (int64 arrays), of
    the channels ``want``; ``compiled``: by the numba pass (a large file), else in Python."""
    if not compiled:
        return _frame_plain(buf, want)
    from .mcap_framing import frame as framed

    return framed(buf, want)


def definition_records(buf: np.ndarray, compiled: bool = True):
    """Offsets and lengths of the Schema (0x03) and Channel (0x04) records inside a chunk."""
    if not compiled:
        return _definitions_plain(buf)
    from .mcap_framing import definition_records as found

    return found(buf)


def read_definition(buf: np.ndarray, at: int, length: int):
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


def decompress(chunk, data, source: str) -> bytes:
    """The records of ``chunk``, whose (compressed) bytes are ``data``, checked against the chunk's CRC.

    Raises:
        InputError: an unknown compression, bytes that do not decompress, or a CRC that does not match
            (a damaged file: the official reader refuses it too).
    """
    import zlib

    first = getattr(chunk, "first_ns", getattr(chunk, "message_start_time", None))
    where = f"the chunk whose messages start at log time {first} ns"
    try:
        if chunk.compression in ("", None):
            out = bytes(data)
        elif chunk.compression == "zstd":
            import zstandard

            out = zstandard.ZstdDecompressor().decompress(data, max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            import lz4.frame

            out = lz4.frame.decompress(data)
        else:
            raise InputError(source, "chunk", f"zstd, lz4 or no compression, got '{chunk.compression}'")
    except InputError:
        raise
    except Exception as exc:  # the codecs raise their own types: each means a damaged chunk
        raise InputError(source, where, f"a chunk that decompresses ({exc.__class__.__name__}): the file is "
                         "damaged") from None
    if len(out) != chunk.uncompressed_size:
        raise InputError(source, where, f"{chunk.uncompressed_size} bytes after decompression, got {len(out)}: "
                         "the file is damaged")
    crc = getattr(chunk, "crc", getattr(chunk, "uncompressed_crc", 0))
    if crc and zlib.crc32(out) != crc:
        raise InputError(source, where, "a chunk whose bytes match its CRC: the file is damaged")
    return out


MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_STATISTICS = 0x07, 0x0B


@dataclass
class _ChunkRecord:
    """A chunk's compression and where its records lie in the file (read only when decompressed)."""

    compression: str
    start: int
    end: int
    uncompressed_size: int
    first_ns: int = 0  # the log time of its first message (the chunk header's message_start_time)
    crc: int = 0  # of the uncompressed records; 0: not given


def _string(body, p: int) -> tuple[str, int]:
    n = struct.unpack_from("<I", body, p)[0]
    if p + 4 + n > len(body):
        raise ValueError("string past the end of its record")
    return bytes(body[p + 4:p + 4 + n]).decode("utf-8", errors="replace"), p + 4 + n


def top_level(mm) -> tuple[list, str | None]:
    """The top-level records that matter (Schema, Channel, Chunk, Message), skipping the rest by length.

    mcap's StreamReader parses every record, the message indexes after each
    chunk included, in Python: most of the reading time for a file of small
    messages. The layout is simple enough to walk directly. How many messages
    each channel holds comes as ``("counts", {channel: n}, source)`` records:
    from the summary's Statistics (``source`` "statistics") or from each
    chunk's message index (only its length is read; "index").
    """
    n = len(mm)
    if n < 8 or mm[:8] != MAGIC:
        raise InputError("", "", "")
    out, problem, _p, _ended = walk(mm, 8)
    return out, problem


def walk(mm, p: int) -> tuple[list, str | None, int, bool]:
    """The records of `top_level` from byte ``p`` of ``mm`` on: ``(records, problem, stop, ended)``, ``stop``
    where the walk stopped (the end, a damaged record, or one not yet wholly there: a file being written),
    ``ended`` when it met the data's end (a DataEnd or Footer record). A chunk's ``start`` and ``end`` are
    offsets into ``mm``."""
    n = len(mm)
    out: list = []
    problem = None
    ended = False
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
                first_ns, _end, size, crc = struct.unpack_from("<QQQI", body, 0)
                compression, q = _string(body, 28)
                records_len = struct.unpack_from("<Q", body, q)[0]
                if q + 8 + records_len > len(body):
                    raise ValueError("chunk records past the end of the chunk")
                at = p + 9 + q + 8
                out.append(("chunk", _ChunkRecord(compression, at, at + records_len, size, first_ns, crc)))
            elif op == OP_MESSAGE:
                cid, _seq, log_time, _pub = struct.unpack_from("<HIQQ", body, 0)
                out.append(("message", cid, log_time, bytes(body[22:])))
            elif op == OP_MESSAGE_INDEX:  # channel id, then its (log time, offset) pairs: 16 bytes each
                cid, size = struct.unpack_from("<HI", body, 0)
                out.append(("counts", {cid: size // 16}, "index"))
            elif op == OP_STATISTICS:  # counts, times, then channel_message_counts: a map of u16 -> u64
                q = 8 + 2 + 4 * 4 + 8 + 8
                size = struct.unpack_from("<I", body, q)[0]
                pairs = [struct.unpack_from("<HQ", body, q + 4 + 10 * k) for k in range(size // 10)]
                out.append(("counts", dict(pairs), "statistics"))
            elif op == 0x0F:  # data end: no message after it (the summary's records may follow)
                ended = True
            elif op == 0x02:  # footer: the end
                ended = True
                p += 9 + length
                break
        except (struct.error, ValueError) as exc:
            problem = f"a damaged record at byte {p} ({exc})"
            break
        finally:
            body.release()
        p += 9 + length
    view.release()  # the map can only close once no view of it is left
    return out, problem, p, ended


def add_framed(raw: dict[int, RawMessages], data: np.ndarray, want: np.ndarray,
               compiled: bool = True) -> dict[int, int]:
    """Frame a decompressed chunk's messages of the ``want`` channels into ``raw``; their count per channel."""
    chan, times, offs, lens = frame(data, want, compiled)
    counts = {}
    for cid in np.unique(chan):
        sel = chan == cid
        r = raw.setdefault(int(cid), RawMessages())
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

    compiled = os.path.getsize(path) >= COMPILED_MIN_BYTES
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        if hasattr(mmap, "MADV_RANDOM"):  # as in McapStream: the walk maps no more than it reads
            mm.madvise(mmap.MADV_RANDOM)
        try:
            records, truncated = top_level(mm)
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
                    e = entry(rec[1], rec[3])
                    e.loose.append(rec[2])
                    ch = channels[rec[1]]
                    if ch.message_encoding == "cdr" and ch.schema_name in STAMPED:
                        payload = np.frombuffer(bytes(rec[3]), dtype=np.uint8)
                        one = header_stamps(payload, np.zeros(1, np.int64), np.array([payload.size]))
                        if one is not None:
                            e.loose_stamps.append(int(one[0]))
                    ch.count += 1
                    messages += 1
                continue
            if rec[0] != "chunk":  # message counts: scan counts the messages themselves
                continue
            chunk = rec[1]
            try:
                compressed = os.pread(fh.fileno(), chunk.end - chunk.start, chunk.start)  # not the map's pages
                data = np.frombuffer(decompress(chunk, compressed, source), dtype=np.uint8)
            except (InputError, OSError):  # a damaged chunk (its CRC, its compression): say so, describe the rest
                lost_chunks += 1
                continue
            for at, length in zip(*definition_records(data, compiled), strict=True):
                try:
                    define(read_definition(data, at, length))
                except (struct.error, UnicodeDecodeError, ValueError):
                    continue
            chan, log_times, offs, lens = frame(data, np.array(list(channels), dtype=np.int64), compiled)
            for cid in map(int, np.unique(chan)):
                sel = np.flatnonzero(chan == cid)
                o, n = int(offs[sel[0]]), int(lens[sel[0]])
                e = entry(cid, data[o:o + n])
                e.log_times.append(log_times[sel])
                ch = channels[cid]
                if ch.message_encoding == "cdr" and ch.schema_name in STAMPED:
                    stamps = header_stamps(data, offs[sel], lens[sel])
                    if stamps is not None:
                        e.stamps.append(stamps)
                ch.count += sel.size
            messages += chan.size
    if lost_chunks:
        truncated = (truncated + "; " if truncated else "") + f"{lost_chunks} chunk(s) damaged (CRC or compression)"
    return Scan(channels, times, truncated, messages)  # no channels is a valid, if empty, recording
