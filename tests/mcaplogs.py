"""MCAP files for tests, written by independent writers: rosbags, mcap-ros2-support, and plain mcap (JSON, IDL)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
JS = "sensor_msgs/msg/JointState"
WS = "geometry_msgs/msg/WrenchStamped"


def _stamp(t: float):
    Time = TYPESTORE.types["builtin_interfaces/msg/Time"]
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def joint_msg(t, names, q, dq=None, frame="base_link"):
    Header = TYPESTORE.types["std_msgs/msg/Header"]
    JointState = TYPESTORE.types[JS]
    return JointState(header=Header(stamp=_stamp(t), frame_id=frame), name=list(names),
                      position=np.asarray(q, dtype=np.float64),
                      velocity=np.asarray(dq if dq is not None else [], dtype=np.float64),
                      effort=np.zeros(0, dtype=np.float64))


def wrench_msg(t, w, frame="ft_sensor"):
    T = TYPESTORE.types
    return T[WS](header=T["std_msgs/msg/Header"](stamp=_stamp(t), frame_id=frame),
                 wrench=T["geometry_msgs/msg/Wrench"](force=T["geometry_msgs/msg/Vector3"](x=w[0], y=w[1], z=w[2]),
                                                     torque=T["geometry_msgs/msg/Vector3"](x=w[3], y=w[4], z=w[5])))


def streams_from_columns(cols: dict, joint_names, joint_every: int = 1, shuffle_seed: int | None = 0):
    """Joint and wrench streams from a simulated recording's columns (joints every k-th sample)."""
    t = cols["t"]
    n = len(joint_names)
    q = np.column_stack([cols[f"q{k + 1}"] for k in range(n)])
    dq = np.column_stack([cols[f"dq{k + 1}"] for k in range(n)]) if "dq1" in cols else None
    w = np.column_stack([cols[c] for c in ("fx", "fy", "fz", "mx", "my", "mz")])
    order = np.arange(n)
    if shuffle_seed is not None:
        order = np.random.default_rng(shuffle_seed).permutation(n)
    names = [joint_names[i] for i in order]
    idx = np.arange(0, t.size, joint_every)
    joints = [(t[i], names, q[i, order], None if dq is None else dq[i, order]) for i in idx]
    wrenches = [(t[i], w[i]) for i in range(t.size)]
    return joints, wrenches


def write_rosbags(bag_dir: Path, joints, wrenches) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer

    with Writer(bag_dir, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        cj = writer.add_connection("/joint_states", JS, typestore=TYPESTORE)
        cw = writer.add_connection("/ft_sensor/wrench", WS, typestore=TYPESTORE)
        events = [(t, 0, m) for t, *m in joints] + [(t, 1, m) for t, *m in wrenches]
        for t, kind, m in sorted(events, key=lambda e: (e[0], e[1])):
            ns = int(round(t * 1e9))
            if kind == 0:
                writer.write(cj, ns, TYPESTORE.serialize_cdr(joint_msg(t, *m), JS))
            else:
                writer.write(cw, ns, TYPESTORE.serialize_cdr(wrench_msg(t, *m), WS))
    return next(bag_dir.glob("*.mcap"))


def write_bag(path: Path, joints, wrenches, kind: str, silent: tuple[str, ...] = ()) -> Path:
    """A bag as ROS records it, by rosbags' writers: ``mcap`` or ``sqlite3`` (rosbag2 folders) or ``ros1``
    (a ``.bag``). Returns the folder, or the ``.bag`` file. ``silent``: wrench topics advertised and never
    published on (what ``ros2 bag record -a`` leaves of a node that stayed quiet)."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer

    events = sorted([(t, 0, m) for t, *m in joints] + [(t, 1, m) for t, *m in wrenches], key=lambda e: (e[0], e[1]))
    if kind == "ros1":
        store = get_typestore(Stores.ROS1_NOETIC)
        with Writer1(path) as writer:
            cj = writer.add_connection("/joint_states", JS, typestore=store)
            cw = writer.add_connection("/wrench", WS, typestore=store)
            for topic in silent:
                writer.add_connection(topic, WS, typestore=store)
            for t, k, m in events:
                msg = joint_msg(t, *m) if k == 0 else wrench_msg(t, *m)
                ros1 = _as_ros1(msg, store)
                writer.write(cj if k == 0 else cw, int(round(t * 1e9)), store.serialize_ros1(ros1,
                                                                                             JS if k == 0 else WS))
        return path
    plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=8, storage_plugin=plugin) as writer:
        cj = writer.add_connection("/joint_states", JS, typestore=TYPESTORE)
        cw = writer.add_connection("/wrench", WS, typestore=TYPESTORE)
        for topic in silent:
            writer.add_connection(topic, WS, typestore=TYPESTORE)
        for t, k, m in events:
            msg = joint_msg(t, *m) if k == 0 else wrench_msg(t, *m)
            writer.write(cj if k == 0 else cw, int(round(t * 1e9)), TYPESTORE.serialize_cdr(msg, JS if k == 0 else WS))
    return path


def _as_ros1(msg, store):
    """The same message in ROS 1's types (a header with a sequence number, time as secs/nsecs)."""
    T = store.types
    s = msg.header.stamp
    header = T["std_msgs/msg/Header"](seq=0, stamp=T["builtin_interfaces/msg/Time"](sec=s.sec, nanosec=s.nanosec),
                                       frame_id=msg.header.frame_id)
    if hasattr(msg, "name"):
        return T[JS](header=header, name=msg.name, position=msg.position, velocity=msg.velocity, effort=msg.effort)
    w = msg.wrench
    v = T["geometry_msgs/msg/Vector3"]
    return T[WS](header=header, wrench=T["geometry_msgs/msg/Wrench"](force=v(x=w.force.x, y=w.force.y, z=w.force.z),
                                                                    torque=v(x=w.torque.x, y=w.torque.y, z=w.torque.z)))


def write_mcap_ros2(path: Path, joints, wrenches) -> Path:
    from mcap_ros2.writer import Writer

    def as_dict(msg):
        return {"header": {"stamp": {"sec": msg.header.stamp.sec, "nanosec": msg.header.stamp.nanosec},
                           "frame_id": msg.header.frame_id}}

    with open(path, "wb") as fh:
        w = Writer(fh)
        sj = w.register_msgdef("sensor_msgs/msg/JointState", TYPESTORE.generate_msgdef(JS, ros_version=2)[0])
        sw = w.register_msgdef("geometry_msgs/msg/WrenchStamped", TYPESTORE.generate_msgdef(WS, ros_version=2)[0])
        events = [(t, 0, m) for t, *m in joints] + [(t, 1, m) for t, *m in wrenches]
        for t, kind, m in sorted(events, key=lambda e: (e[0], e[1])):
            ns = int(round(t * 1e9))
            if kind == 0:
                msg = joint_msg(t, *m)
                d = as_dict(msg) | {"name": list(msg.name), "position": list(msg.position),
                                    "velocity": list(msg.velocity), "effort": []}
                w.write_message("/joint_states", sj, d, log_time=ns, publish_time=ns)
            else:
                msg = wrench_msg(t, *m)
                f, tq = msg.wrench.force, msg.wrench.torque
                d = as_dict(msg) | {"wrench": {"force": {"x": f.x, "y": f.y, "z": f.z},
                                               "torque": {"x": tq.x, "y": tq.y, "z": tq.z}}}
                w.write_message("/ft/wrench", sw, d, log_time=ns, publish_time=ns)
        w.finish()
    return path


def write_plain(path: Path, joints, wrenches, encoding: str = "cdr", schema_encoding: str = "ros2idl",
                compression: str = "zstd", chunked: bool = True, silent: tuple[str, ...] = ()) -> Path:
    """Plain mcap writer: CDR with an IDL-only (here: unparseable) schema, or none; or JSON channels.

    ``silent``: more wrench channels (CDR), advertised and never published on.

    ``chunked=False`` writes every message as a top-level record, outside any chunk.
    """
    from mcap.writer import CompressionType, Writer

    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
    with open(path, "wb") as fh:
        w = Writer(fh, compression=comp, chunk_size=64 * 1024, use_chunking=chunked)
        w.start()
        if encoding == "json":
            sj = w.register_schema("collide/Joints", "jsonschema", b'{"type": "object"}')
            sw = w.register_schema("collide/Wrench", "jsonschema", b'{"type": "object"}')
            cj = w.register_channel("/robot/joints", "json", sj)
            cw = w.register_channel("/robot/wrench", "json", sw)
        else:
            data = b"// IDL text that mcap-ros2-support cannot parse" if schema_encoding else b""
            sj = w.register_schema(JS, schema_encoding, data) if schema_encoding else 0
            sw = w.register_schema(WS, schema_encoding, data) if schema_encoding else 0
            cj = w.register_channel("/joint_states", "cdr", sj)
            cw = w.register_channel("/wrench", "cdr", sw)
            for topic in silent:
                w.register_channel(topic, "cdr", sw)
        events = [(t, 0, m) for t, *m in joints] + [(t, 1, m) for t, *m in wrenches]
        for t, kind, m in sorted(events, key=lambda e: (e[0], e[1])):
            ns = int(round(t * 1e9))
            if encoding == "json":
                if kind == 0:
                    names, q, _ = m
                    doc = {"t": t} | {f"q_{nm}": float(v) for nm, v in zip(names, q, strict=True)}
                    w.add_message(cj, log_time=ns, publish_time=ns, data=json.dumps(doc).encode())
                else:
                    doc = {"t": t} | dict(zip(("fx", "fy", "fz", "mx", "my", "mz"), map(float, m[0]), strict=True))
                    w.add_message(cw, log_time=ns, publish_time=ns, data=json.dumps(doc).encode())
            elif kind == 0:
                data = bytes(TYPESTORE.serialize_cdr(joint_msg(t, *m), JS))
                w.add_message(cj, log_time=ns, publish_time=ns, data=data)
            else:
                data = bytes(TYPESTORE.serialize_cdr(wrench_msg(t, *m), WS))
                w.add_message(cw, log_time=ns, publish_time=ns, data=data)
        w.finish()
    return path
