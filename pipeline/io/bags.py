"""ROS bags as recorded: a rosbag2 folder (``metadata.yaml`` with its ``.mcap`` or ``.db3`` files), a bare
rosbag2 ``.db3`` file, and a ROS 1 ``.bag``, read through `rosbags` (Ternaris' pure-Python reader of all three).

`BagStream` yields what `ftcollide.io.mcap.McapStream` yields, through the same
driver (`ftcollide.io.mcap.AlignedStream`): joints brought onto the wrench
timestamps in pieces, with the same topic choice (by message type, or the
topic given), JointState names matched to the model's joints, and
``header.stamp`` times (log time where a stamp is zero). Messages are read in log-time order,
a few thousand at a time, so memory does not grow with the bag.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..base.errors import InputError, option
from .mcap import AlignedStream

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
BATCH = 8192  # messages decoded before they are handed on


def open_bag(path: Path) -> _Bare | _Any:
    """The bag's reader: a bare ``.db3`` directly, anything else (its folder, a ``.bag``) through rosbags."""
    if path.suffix.lower() == ".db3" and not (path.parent / "metadata.yaml").is_file():
        return _Bare(path)
    return _Any(path.parent if path.suffix.lower() == ".db3" else path)


def is_bag(path: Path) -> bool:
    """Whether ``path`` is a ROS bag this module reads: a folder with ``metadata.yaml``, a ``.db3`` or a ``.bag``."""
    return (path.is_dir() and (path / "metadata.yaml").is_file()) or path.suffix.lower() in (".db3", ".bag")


class _Bare:
    """A rosbag2 SQLite file without its folder's ``metadata.yaml``: its topics and messages read directly."""

    def __init__(self, path: Path) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.typestore = get_typestore(Stores.ROS2_HUMBLE)  # JointState and WrenchStamped are the same in every distro
        self._db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            rows = self._db.execute("SELECT id, name, type FROM topics").fetchall()
        except sqlite3.DatabaseError as exc:
            self._db.close()
            raise InputError(path, "", f"a rosbag2 SQLite file ({exc})") from None
        self.topics = {name: (tid, kind) for tid, name, kind in rows}
        self._counts = dict(self._db.execute("SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id").fetchall())

    def topic_counts(self) -> list[tuple[str, int, str]]:
        return [(name, int(self._counts.get(tid, 0)), kind) for name, (tid, kind) in sorted(self.topics.items())]

    def messages(self, topics: list[str]) -> Iterator[tuple[str, int, Any]]:
        ids = {self.topics[t][0]: t for t in topics}
        query = (f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({','.join('?' * len(ids))}) "
                 "ORDER BY timestamp")
        for tid, stamp, data in self._db.execute(query, list(ids)):
            topic = ids[tid]
            yield topic, int(stamp), self.typestore.deserialize_cdr(bytes(data), self.topics[topic][1])

    def close(self) -> None:
        self._db.close()


class _Any:
    """A rosbag2 folder or ROS 1 bag, through rosbags' AnyReader."""

    def __init__(self, path: Path) -> None:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore

        try:
            self._reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            self._reader.open()
        except (AnyReaderError, FileNotFoundError, KeyError, ValueError) as exc:
            raise InputError(path, "", f"a readable ROS bag ({exc})") from None
        self.topics = {c.topic: (c, c.msgtype) for c in self._reader.connections}

    def topic_counts(self) -> list[tuple[str, int, str]]:
        counts: dict[str, int] = {}
        for c in self._reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + int(c.msgcount)
        return [(t, counts[t], kind) for t, (_c, kind) in sorted(self.topics.items())]

    def messages(self, topics: list[str]) -> Iterator[tuple[str, int, Any]]:
        connections = [self.topics[t][0] for t in topics]
        for connection, stamp, raw in self._reader.messages(connections=connections):
            yield connection.topic, int(stamp), self._reader.deserialize(raw, connection.msgtype)

    def close(self) -> None:
        self._reader.close()


def _pick(topics: dict[str, tuple[Any, str]], kind: str, wanted: str | None, source: str, field: str,
          counts: dict[str, int] | None = None) -> str:
    """The topic of messages of ``kind``: the one ``wanted``, or the one topic of that type; a topic without
    messages (advertised by a recorder, never published on) counts only when no topic of the type has any."""
    if wanted is not None:
        if wanted not in topics:
            raise InputError(source, option(field), f"a topic '{wanted}' in the bag; it has "
                             f"{', '.join(sorted(topics))}")
        return wanted
    found = [t for t, (_c, msgtype) in topics.items() if msgtype == kind]
    if counts is not None and any(counts.get(t, 0) for t in found):
        found = [t for t in found if counts.get(t, 0)]
    if len(found) != 1:
        listing = "; ".join(f"{t} ({msgtype})" for t, (_c, msgtype) in sorted(topics.items()))
        what = "none" if not found else f"{len(found)}: {', '.join(found)} (choose with {option(field)})"
        raise InputError(source, "", f"one {kind} topic, found {what}; the bag has {listing}")
    return found[0]


def _stamp_ns(msg: Any, log_ns: int) -> int:
    """A message's ``header.stamp`` in integer nanoseconds, falling back to its log time."""
    s = msg.header.stamp
    ns = int(s.sec) * 1_000_000_000 + int(s.nanosec)
    return ns if ns > 0 else int(log_ns)


class BagStream(AlignedStream):
    """Joints and wrench of a ROS bag on the wrench timestamps, in pieces (see the module docstring).

    After iterating: ``notes``, ``gaps``, ``dropped``, ``joint_rate_hz``, ``wrench_rate_hz``.

    Raises:
        InputError: not a readable bag, topics missing or ambiguous, joint names the model lacks, values
            that are not finite, fewer than 2 messages on a stream.
    """

    def __init__(self, path: str | Path, model, joint_topic: str | None = None, wrench_topic: str | None = None,
                 joint_delay_s: float = 0.0, gap_factor: float = 5.0) -> None:
        self.path = Path(path)
        self._setup(str(self.path), model, joint_delay_s, gap_factor)
        self._bag = open_bag(self.path)
        try:
            counts = {t: n for t, n, _kind in self._bag.topic_counts()}
            self.joint_topic = _pick(self._bag.topics, JOINT_STATE, joint_topic, self.source, "read.joint_topic",
                                     counts)
            self.wrench_topic = _pick(self._bag.topics, WRENCH_STAMPED, wrench_topic, self.source,
                                      "read.wrench_topic", counts)
        except BaseException:
            self.close()
            raise
        self._order: list[int] | None = None  # JointState names → model joints, fixed by the first message
        self._names: list[str] = []

    def close(self) -> None:
        self._bag.close()

    def __enter__(self) -> BagStream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def topic_counts(self) -> list[tuple[str, int, str]]:
        """``(topic, messages, type)`` of every topic in the bag."""
        return self._bag.topic_counts()

    def _joint_order(self, names: list[str], k: int) -> list[int]:
        wanted = list(self.model.coordinate_names)
        missing = [j for j in wanted if j not in names]
        if missing:
            raise InputError(self.source, f"topic {self.joint_topic} message {k}",
                             f"JointState names including {', '.join(missing)} (the model's joints); it has "
                             f"{', '.join(names) or 'none'}")
        return [names.index(j) for j in wanted]

    def batches(self) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray, np.ndarray,
                                        np.ndarray | None, float | None]]:
        """Messages in log-time order, `BATCH` at a time; a batch's last log time bounds what is still to come."""
        tj: list[float] = []
        qj: list[np.ndarray] = []
        vj: list[np.ndarray] = []
        tw: list[int] = []
        ww: list[tuple[float, ...]] = []
        count = 0
        n = self.model.n_coordinates
        last = 0
        joints = 0
        for topic, log_ns, msg in self._bag.messages([self.joint_topic, self.wrench_topic]):
            last = log_ns
            if topic == self.joint_topic:
                joints += 1
                names = list(msg.name)
                if self._order is None or len(names) != len(self._names) or names != self._names:
                    self._order, self._names = self._joint_order(names, joints), names
                position = np.asarray(msg.position, dtype=float)
                velocity = np.asarray(msg.velocity, dtype=float)
                tj.append(_stamp_ns(msg, log_ns) * 1e-9)
                qj.append(position[self._order] if position.size else np.full(n, np.nan))
                vj.append(velocity[self._order] if velocity.size == position.size else np.full(n, np.nan))
            else:
                f, m = msg.wrench.force, msg.wrench.torque
                tw.append(_stamp_ns(msg, log_ns))
                if self.wrench_frame is None:
                    self.wrench_frame = str(msg.header.frame_id)
                ww.append((f.x, f.y, f.z, m.x, m.y, m.z))
            count += 1
            if count >= BATCH:
                yield self._arrays(tj, qj, vj, tw, ww, n) + (last * 1e-9,)
                tj, qj, vj, tw, ww, count = [], [], [], [], [], 0
        yield self._arrays(tj, qj, vj, tw, ww, n) + (None,)

    def _arrays(self, tj, qj, vj, tw, ww, n: int):
        q = np.array(qj).reshape(-1, n)
        w = np.array(ww, dtype=float).reshape(-1, 6)
        tw_ns = np.asarray(tw, dtype=np.int64)
        return (np.asarray(tj, dtype=float) - self.joint_delay_s, q, np.array(vj).reshape(-1, n),
                tw_ns * 1e-9, w, tw_ns)
