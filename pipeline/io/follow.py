"""A recording read as it is written: an MCAP file (or a rosbag2 folder of them) that `ros2 bag record` or
any MCAP writer is still writing, its records taken as they land.

The file is read from where the last look stopped: whole records only (a record still being written waits
for its last bytes), chunks decompressed as they are closed, loose messages (a writer without chunks) as
they come. The messages go through the same alignment as a finished recording's (`AlignedStream`: each
stream in time order, the joints interpolated onto the wrench stamps), so the samples are those a
`collide run` of the finished file reads. The recording ends at its Data End or Footer record (a rosbag2
folder's next file, when one follows); otherwise when ``stop`` is set.

How late a sample comes is the writer's: a chunked writer closes a chunk every few hundred kilobytes
(a quarter of a second of 1 kHz joint and wrench messages per 64 KiB), an unchunked one (MCAP's
``noChunking`` writer option) writes each message as it comes. A rosbag2 folder of SQLite files
(``.db3``) cannot be read while written: that is refused, naming the file.
"""

from __future__ import annotations

import os
import re
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..base.errors import InputError, option
from .mcap import McapChannels, pick_channel
from .mcap_records import MAGIC, RawMessages, add_framed, decompress, definition_records, read_definition, walk

POLL_S = 0.02  # how often a file that did not grow is looked at again
SLACK_S = 0.05  # how far a stream's stamps may fall out of order across looks (a finished file: 1 s); each
# sample waits this long, and for `ftcollide.io.mcap.OVERLAP_KNOTS` joint messages after it (80 ms at 500 Hz)
READ_BYTES = 32 << 20  # read at most this much at a look
IDLE_S = 10.0  # a recording that has not grown for this long is said to (once each time)


def followed_files(path: Path) -> list[Path]:
    """The MCAP files of ``path`` in order: the file itself, or a rosbag2 folder's ``*.mcap`` by their split
    index (``name_0.mcap``, ``name_1.mcap``…).

    Raises:
        InputError: a folder of SQLite bag files, or a path that is neither."""
    if path.is_file():
        if path.suffix.lower() == ".db3":
            raise InputError(str(path), "", "an MCAP recording to follow (a SQLite bag cannot be read while it "
                             "is written; run collide run on it once it is closed)")
        return [path]
    if not path.is_dir():
        raise InputError(str(path), "", "an MCAP file or a rosbag2 folder being written")
    mcaps = sorted(path.glob("*.mcap"), key=lambda p: (_split_index(p), p.name))
    if not mcaps and any(path.glob("*.db3")):
        raise InputError(str(path), "", "a rosbag2 folder of MCAP files (ros2 bag record -s mcap, the default "
                         "storage since ROS 2 Iron): a SQLite bag (.db3) cannot be read while it is written")
    return mcaps


def _split_index(p: Path) -> int:
    found = re.search(r"_(\d+)$", p.stem)
    return int(found.group(1)) if found else 0


class FollowStream(McapChannels):
    """The joints and wrench of a recording being written, aligned as `ftcollide.io.mcap.McapStream` aligns a
    finished one's, in pieces as its records land (see the module docstring).

    Args:
        path: an MCAP file or a rosbag2 folder; model: the robot; joint_topic, wrench_topic: which channels,
            when several match; stop: set to end the stream (what has landed is read first); poll_s: how
            often the file is looked at; say: called with a notice (the recording idle, a next file).
    """

    slack_s = SLACK_S

    def __init__(self, path: str | Path, model, joint_topic: str | None = None, wrench_topic: str | None = None,
                 stop: threading.Event | None = None, poll_s: float = POLL_S,
                 say: Callable[[str], None] | None = None, gap_factor: float = 5.0) -> None:
        self.path = Path(path)
        followed_files(self.path)  # (refused now, not at the first look)
        self._setup(str(self.path), model, 0.0, gap_factor)
        self.stop = stop or threading.Event()
        self.poll_s = poll_s
        self.say = say or (lambda text: None)
        self.compiled = True
        self.channels, self._schemas = {}, {}
        self.wanted = (joint_topic, wrench_topic)
        self.files: list[Path] = []  # the files read so far (the last one is being read)
        self._fd: int | None = None
        self._buf = bytearray()
        self._end = 0  # the file offset after the bytes read
        self._ended = False  # the current file's data ended (Data End or Footer)
        self._pending: list = []  # messages and chunks read before both channels were defined
        self.messages = 0
        self.last_growth = time.monotonic()

    # --- the file, as it grows ---------------------------------------------------------------------------

    def _next_file(self) -> bool:
        """Open the file after the one read (the first, at the start); False when there is none yet."""
        files = followed_files(self.path)
        later = [f for f in files if f not in self.files]
        if not later:
            return False
        if self._fd is not None:
            os.close(self._fd)
            self.say(f"the recording goes on in {later[0].name}")
        self.files.append(later[0])
        self._fd = os.open(later[0], os.O_RDONLY)
        if len(self.files) > 1:  # a split file defines its channels anew (their ids may differ)
            self.channels, self._schemas = {}, {}
        self._buf, self._end, self._ended, self._magic = bytearray(), 0, False, False
        return True

    def _look(self) -> list:
        """The whole records landed since the last look (Schema, Channel, Chunk with its bytes, Message)."""
        if self._fd is None or self._ended:
            if not self._next_file():
                return []
        assert self._fd is not None
        size = os.fstat(self._fd).st_size
        if size > self._end:  # (a file long written already is caught up with a bounded piece at a time)
            got = os.pread(self._fd, min(size - self._end, READ_BYTES), self._end)
            self._buf += got
            self._end += len(got)
            self.last_growth = time.monotonic()
        if not self._magic:
            if len(self._buf) < len(MAGIC):
                return []
            if bytes(self._buf[:len(MAGIC)]) != MAGIC:
                raise InputError(str(self.files[-1]), "", "an MCAP file (it does not start with the MCAP magic "
                                 "bytes)")
            del self._buf[:len(MAGIC)]
            self._magic = True
        records, problem, stop, ended = walk(self._buf, 0)
        if problem is not None and _complete(self._buf, stop):
            raise InputError(str(self.files[-1]), f"byte {self._end - len(self._buf) + stop}",
                             f"a whole MCAP record ({problem})")
        out = []
        for rec in records:
            if rec[0] == "chunk":
                c = rec[1]
                out.append(("chunk", c, bytes(self._buf[c.start:c.end])))
            elif rec[0] != "counts":
                out.append(rec)
        del self._buf[:stop]
        self._ended = ended
        return out

    # --- the channels, then the messages ------------------------------------------------------------------

    def _define_from(self, records: list) -> None:
        for rec in records:
            if rec[0] in ("schema", "channel"):
                self._define(rec)
            elif rec[0] == "chunk":
                data = np.frombuffer(decompress(rec[1], rec[2], self.source), dtype=np.uint8)
                for at, length in zip(*definition_records(data, self.compiled), strict=True):
                    try:
                        self._define(read_definition(data, at, length))
                    except (ValueError, UnicodeDecodeError):
                        continue

    def _channels_known(self) -> bool:
        joint, wrench = self.wanted
        if joint is not None and not any(c.topic == joint for c in self.channels.values()):
            return False
        if wrench is not None and not any(c.topic == wrench for c in self.channels.values()):
            return False
        return self._usable()

    def wait_for_channels(self) -> bool:
        """Read until the joint and wrench channels are both defined (or ``stop``); False when stopped first."""
        said = False
        while not self.stop.is_set():
            records = self._look()
            self._define_from(records)
            self._pending += records
            if self._channels_known():
                source = self.source
                self.jc = pick_channel(self.channels, "joint", self.wanted[0], source, option("read.joint_topic"))
                self.wc = pick_channel(self.channels, "wrench", self.wanted[1], source, option("read.wrench_topic"))
                self.joint_topic, self.wrench_topic = self.jc.topic, self.wc.topic
                return True
            if self._ended and not followed_files(self.path)[len(self.files):]:
                raise InputError(self.source, "", "a recording with a JointState and a WrenchStamped channel "
                                 "(or JSON ones with their fields)")
            if not said and time.monotonic() - self.last_growth > IDLE_S:
                self.say(f"waiting for {self.source} to define its joint and wrench channels")
                said = True
            time.sleep(self.poll_s)
        return False

    def __iter__(self):
        if not hasattr(self, "jc") and not self.wait_for_channels():
            return
        yield from super().__iter__()

    def batches(self):
        want = np.array(sorted({self.jc.id, self.wc.id}), dtype=np.int64)
        counts = {"joint": 0, "wrench": 0}
        seen = [-np.inf, -np.inf]  # the latest stamp on each stream
        records, self._pending = self._pending, []
        idle_said = False
        files, repick = len(self.files), False
        stamped = False  # whether the wrench messages carry integer-ns stamps (the last batch's did)
        while True:
            stopping = self.stop.is_set()
            repick = repick or len(self.files) != files
            files = len(self.files)
            if repick:  # a next split file: its channels found again by topic (once it has defined them)
                self._define_from(records)
                by_topic = {c.topic: c for c in self.channels.values()}
                if self.joint_topic in by_topic and self.wrench_topic in by_topic:
                    self.jc, self.wc = by_topic[self.joint_topic], by_topic[self.wrench_topic]
                    want = np.array(sorted({self.jc.id, self.wc.id}), dtype=np.int64)
                    repick = False
            else:
                self._define_from([r for r in records if r[0] in ("schema", "channel")])
            raw: dict[int, RawMessages] = {}
            for rec in records:
                if rec[0] == "message" and rec[1] in want:
                    raw.setdefault(rec[1], RawMessages()).loose.append((rec[3], rec[2]))
                elif rec[0] == "chunk":
                    add_framed(raw, np.frombuffer(decompress(rec[1], rec[2], self.source), dtype=np.uint8), want,
                               self.compiled)
            if raw:
                tj, qj, vj, tw, ww, tw_ns = self._decode(raw, counts)
                stamped = tw_ns is not None
                counts["joint"] += tj.size
                counts["wrench"] += tw.size
                self.messages += tj.size + tw.size
                if tj.size:
                    seen[0] = max(seen[0], float(tj.max()))
                if tw.size:
                    seen[1] = max(seen[1], float(tw.max()))
                done = stopping or (self._ended and not self._more_files())
                # messages still to come are not earlier than the streams' latest stamps, less the slack
                yield tj, qj, vj, tw, ww, tw_ns, None if done else min(seen)
                if done:
                    return
            elif stopping or (self._ended and not self._more_files()):
                yield (np.zeros(0), np.zeros((0, self.model.n_coordinates)), None, np.zeros(0), np.zeros((0, 6)),
                       np.zeros(0, dtype=np.int64) if stamped else None, None)
                return
            if not idle_said and time.monotonic() - self.last_growth > IDLE_S:
                self.say(f"{self.source} has not grown for {IDLE_S:g} s (the recorder stopped, or its chunks are "
                         "long)")
                idle_said = True
            elif time.monotonic() - self.last_growth < IDLE_S:
                idle_said = False
            records = self._look()
            if not records:
                time.sleep(self.poll_s)

    def _more_files(self) -> bool:
        return bool([f for f in followed_files(self.path) if f not in self.files])

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _complete(buf: bytearray, at: int) -> bool:
    """Whether a whole record lies at ``at`` (so a walk that stopped there met damage, not the file's end)."""
    if at + 9 > len(buf):
        return False
    length = int.from_bytes(buf[at + 1:at + 9], "little")
    return length <= len(buf) - at - 9
