"""The content of events.mcap as ROS messages: a rosbag2 folder (``events_ros2/``: ROS 2 Humble message
definitions, bag version 8, SQLite 3 storage) that ``ros2 bag play`` plays into RViz, or a ROS 1 bag
(``events.bag``: Noetic definitions) for ``rosbag play``, both written with rosbags.

Topics:

- ``/collide/residual`` (``geometry_msgs/WrenchStamped``): the residual at every sample, in the sensor
  frame the recording named, stamped as it stamped it (integer ns);
- ``/tf`` (``tf2_msgs/TFMessage``): every link frame (and the sensor's) in the base frame, ≤ 50 Hz;
- ``/robot_description`` (``std_msgs/String``, transient local / latched): the URDF the model was read from,
  for RViz's RobotModel display (its meshes resolve where the robot's ROS package is installed);
- ``/collide/robot`` (``visualization_msgs/MarkerArray``, transient local / latched): each link's geometry
  in its own frame, meshes as triangle lists: the arm without any package installed;
- ``/collide/markers`` (``visualization_msgs/MarkerArray``): each event's contact at its peak;
- ``/collide/log`` (``rcl_interfaces/Log``; ROS 1: ``rosgraph_msgs/Log``): one line per event at its onset.

The robot and its description are written at the first sample and again every `ROBOT_PERIOD_S` of the
log (every `LARGE_ROBOT_PERIOD_S` for an arm whose drawn meshes are large): RViz's MarkerArray display
subscribes volatile, so a display added after the first copy still gets the arm within a second. No message
is stamped at time 0, which ROS 1 refuses ("invalid time"): a log that starts at t = 0 has its first
sample's messages at 1 ns.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..robot.model import RobotModel
from ..stages.events import EventsDocument
from .events_mcap import EventTimes, ResidualSamples
from .scene import (
    LARGE_ROBOT_BYTES,
    LARGE_ROBOT_PERIOD_S,
    MIN_STAMP_NS,
    ROBOT_PERIOD_S,
    TF_RATE_HZ,
    Entity,
    Shape,
    event_entity,
    event_summary,
    frame_of_residual,
    robot_entities,
    transforms,
)

TOPICS = {"/collide/residual": "geometry_msgs/msg/WrenchStamped", "/tf": "tf2_msgs/msg/TFMessage",
          "/robot_description": "std_msgs/msg/String", "/collide/robot": "visualization_msgs/msg/MarkerArray",
          "/collide/markers": "visualization_msgs/msg/MarkerArray", "/collide/log": "rcl_interfaces/msg/Log"}
ROS1_LOG = "rosgraph_msgs/msg/Log"  # ROS 1's log message, in place of rcl_interfaces'
LATCHED = ("/robot_description", "/collide/robot")  # offered transient local (latched): RViz gets them when it joins
WARN = {"ros2": 30, "ros1": 4}  # the log level of a warning: rcl_interfaces/msg/Log, rosgraph_msgs/Log
# ROS 1's tf2_msgs is not among rosbags' Noetic types: its one message, registered from its definition
TF_MESSAGE_ROS1 = "geometry_msgs/TransformStamped[] transforms\n"
# visualization_msgs/msg/Marker's type and action constants
MARKER_TYPE = {"arrow": 0, "cube": 1, "sphere": 2, "cylinder": 3, "line": 4, "text": 9, "mesh": 11}
ADD = 0


def urdf_text(model: RobotModel) -> str | None:
    """The URDF the model was read from (directly, or named by its model file); None for other models."""
    source = Path(model.source) if model.source else None
    if source is None or not source.is_file():
        return None
    if source.suffix.lower() == ".urdf":
        return source.read_text(encoding="utf-8")
    if source.suffix.lower() == ".toml":
        data = tomllib.loads(source.read_text(encoding="utf-8"))
        if "urdf" in data and data.get("kinematics", "urdf") == "urdf":
            path = (source.parent / str(data["urdf"])).resolve()
            return path.read_text(encoding="utf-8") if path.is_file() else None
    return None


class _Messages:
    """ROS messages built with rosbags' types, serialized for the bag: ROS 2 Humble's in CDR (``ros2``), or
    ROS 1 Noetic's (``ros1``)."""

    def __init__(self, flavour: str = "ros2") -> None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        self.flavour = flavour
        self.store = get_typestore(Stores.ROS2_HUMBLE if flavour == "ros2" else Stores.ROS1_NOETIC)
        if flavour == "ros1":
            self.store.register(get_types_from_msg(TF_MESSAGE_ROS1, "tf2_msgs/msg/TFMessage"))
        self.T = self.store.types

    def msgtype(self, topic: str) -> str:
        return ROS1_LOG if self.flavour == "ros1" and topic == "/collide/log" else TOPICS[topic]

    def cdr(self, msg, msgtype: str) -> bytes:
        if self.flavour == "ros1":
            return bytes(self.store.serialize_ros1(msg, msgtype))
        return bytes(self.store.serialize_cdr(msg, msgtype))

    def time(self, ns: int, kind: str = "Time"):
        """A ``builtin_interfaces`` Time (or Duration, ``kind``) of ``ns`` integer nanoseconds."""
        return self.T[f"builtin_interfaces/msg/{kind}"](sec=int(ns) // 1_000_000_000, nanosec=int(ns) % 1_000_000_000)

    def header(self, ns: int, frame: str):
        if self.flavour == "ros1":
            return self.T["std_msgs/msg/Header"](seq=0, stamp=self.time(ns), frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=self.time(ns), frame_id=frame)

    def vector(self, v):
        return self.T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def point(self, v):
        return self.T["geometry_msgs/msg/Point"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def quaternion(self, R: np.ndarray):
        from scipy.spatial.transform import Rotation

        x, y, z, w = Rotation.from_matrix(R).as_quat()
        return self.T["geometry_msgs/msg/Quaternion"](x=float(x), y=float(y), z=float(z), w=float(w))

    def wrench(self, ns: int, frame: str, v) -> bytes:
        T = self.T
        msg = T["geometry_msgs/msg/WrenchStamped"](header=self.header(ns, frame), wrench=T["geometry_msgs/msg/Wrench"](
            force=self.vector(v[:3]), torque=self.vector(v[3:])))
        return self.cdr(msg, "geometry_msgs/msg/WrenchStamped")

    def tf(self, ns: int, parent: str, frames) -> bytes:
        T = self.T
        transforms = [T["geometry_msgs/msg/TransformStamped"](
            header=self.header(ns, parent), child_frame_id=name,
            transform=T["geometry_msgs/msg/Transform"](
                translation=self.vector(p), rotation=T["geometry_msgs/msg/Quaternion"](
                    x=float(x[0]), y=float(x[1]), z=float(x[2]), w=float(x[3]))))
            for name, p, x in frames]
        return self.cdr(T["tf2_msgs/msg/TFMessage"](transforms=transforms), "tf2_msgs/msg/TFMessage")

    def string(self, text: str) -> bytes:
        return self.cdr(self.T["std_msgs/msg/String"](data=text), "std_msgs/msg/String")

    def log(self, ns: int, text: str) -> bytes:
        if self.flavour == "ros1":
            msg = self.T[ROS1_LOG](header=self.header(ns, ""), level=WARN["ros1"], name="collide", msg=text,
                                   file="", function="", line=0, topics=[])
            return self.cdr(msg, ROS1_LOG)
        msg = self.T["rcl_interfaces/msg/Log"](stamp=self.time(ns), level=WARN["ros2"], name="collide", msg=text,
                                               file="", function="", line=0)
        return self.cdr(msg, "rcl_interfaces/msg/Log")

    def markers(self, entities: list[Entity], ns: int, lifetime_ns: int, frame_locked: bool) -> bytes:
        out = []
        for entity in entities:
            for k, shape in enumerate(entity.shapes):
                out.append(self._marker(entity, k, shape, ns, lifetime_ns, frame_locked))
        return self.cdr(self.T["visualization_msgs/msg/MarkerArray"](markers=out),
                        "visualization_msgs/msg/MarkerArray")

    def _marker(self, entity: Entity, k: int, s: Shape, ns: int, lifetime_ns: int, frame_locked: bool):
        T = self.T
        Marker = T["visualization_msgs/msg/Marker"]
        kind = MARKER_TYPE[s.kind]
        scale = s.size
        if s.kind == "arrow":  # length, shaft diameter, head diameter
            scale = (s.size[0], s.size[1], 2.5 * s.size[1])
        elif s.kind == "line":
            scale = (s.size[0], 0.0, 0.0)
        elif s.kind == "text":
            scale = (0.0, 0.0, s.size[0])
        elif s.kind == "mesh":
            scale = (1.0, 1.0, 1.0)
        points = [] if s.points is None else [self.point(p) for p in np.asarray(s.points).reshape(-1, 3)]
        common = dict(
            header=self.header(ns, entity.frame), ns=entity.id, id=k, type=kind, action=ADD,
            pose=T["geometry_msgs/msg/Pose"](position=self.point(s.pose[:3, 3]),
                                             orientation=self.quaternion(s.pose[:3, :3])),
            scale=self.vector(scale), color=T["std_msgs/msg/ColorRGBA"](r=s.rgba[0], g=s.rgba[1], b=s.rgba[2],
                                                                         a=s.rgba[3]),
            lifetime=self.time(lifetime_ns, "Duration"), frame_locked=frame_locked, points=points, colors=[],
            text=s.text, mesh_resource="", mesh_use_embedded_materials=False)
        if self.flavour == "ros1":
            return Marker(**common)
        return Marker(**common, texture_resource="", texture=T["sensor_msgs/msg/CompressedImage"](
            header=self.header(0, ""), format="", data=np.zeros(0, dtype=np.uint8)), uv_coordinates=[],
            mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, dtype=np.uint8)))


def _qos(latched: bool):
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    never = QosTime(sec=0, nsec=0)
    return Qos(history=QosHistory.KEEP_LAST, depth=1 if latched else 100, reliability=QosReliability.RELIABLE,
               durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
               deadline=never, lifespan=never, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=never, avoid_ros_namespace_conventions=False)


class _Bag:
    """A ROS 2 bag (rosbag2 folder) or a ROS 1 bag being written: one `add` per topic, `write` per message."""

    def __init__(self, path: Path, flavour: str, messages: _Messages) -> None:
        self.flavour, self.m = flavour, messages
        self.writer: Any
        if flavour == "ros1":
            from rosbags.rosbag1 import Writer as Writer1

            self.writer = Writer1(path)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            self.writer = Writer(path, version=8, storage_plugin=StoragePlugin.SQLITE3)
        self.connections: dict = {}

    def __enter__(self) -> _Bag:
        self.writer.open()
        return self

    def __exit__(self, *exc) -> None:
        self.writer.close()

    def add(self, topic: str) -> None:
        latched = topic in LATCHED
        kind = self.m.msgtype(topic)
        if self.flavour == "ros1":
            self.connections[topic] = self.writer.add_connection(topic, kind, typestore=self.m.store,
                                                                 latching=1 if latched else 0)
        else:
            self.connections[topic] = self.writer.add_connection(topic, kind, typestore=self.m.store,
                                                                 offered_qos_profiles=[_qos(latched)])

    def write(self, topic: str, ns: int, data: bytes) -> None:
        self.writer.write(self.connections[topic], int(ns), data)


def write_rosbag(path: Path, report: EventsDocument, residual_path: Path | None, model: RobotModel,
                 true_points: Mapping[str, np.ndarray] | None = None, flavour: str = "ros2") -> None:
    """The bag (see the module docstring) at ``path``, where nothing is yet (a report's staging folder):
    a rosbag2 folder for ``flavour`` ``ros2``, a ROS 1 ``.bag`` file for ``ros1``."""
    true_points = true_points or {}
    m = _Messages(flavour)
    events = list(report["events"])
    samples = ResidualSamples(residual_path, model)
    times = EventTimes([t for e in events for t in (e["t_onset"], e["t_peak"], e["t_end"])])
    period_ns = int(round(1e9 / TF_RATE_HZ))
    urdf = urdf_text(model)
    robot: bytes | None = None
    with _Bag(path, flavour, m) as bag:
        for topic in TOPICS:
            if topic != "/robot_description" or urdf is not None:
                bag.add(topic)
        next_tf, frame, next_robot, robot_period = -1, None, None, int(ROBOT_PERIOD_S * 1e9)
        for t, q, residual_s, t_ns in samples:
            if not t.size:
                continue
            t_ns = np.maximum(t_ns, MIN_STAMP_NS)
            times.add(t, t_ns)
            frame = frame or frame_of_residual(model, samples.frame)
            if robot is None:  # the arm in its links' frames: the same message each time, stamped 0 (the latest tf)
                robot = m.markers(robot_entities(model), 0, 0, True)
                if len(robot) > LARGE_ROBOT_BYTES:
                    robot_period = int(LARGE_ROBOT_PERIOD_S * 1e9)
                next_robot = int(t_ns[0])
            while next_robot is not None and next_robot <= int(t_ns[-1]):
                if urdf is not None:
                    bag.write("/robot_description", next_robot, m.string(urdf))
                bag.write("/collide/robot", next_robot, robot)
                next_robot += robot_period
            if q is not None:
                slot = t_ns // period_ns
                due = np.flatnonzero(np.diff(np.r_[next_tf, slot]) > 0)
                if due.size:
                    for k, frames in zip(due, transforms(model, q[:, due], frame), strict=True):
                        bag.write("/tf", int(t_ns[k]), m.tf(int(t_ns[k]), model.base.name, frames))
                    next_tf = int(slot[due[-1]])
            values = residual_s.T
            for i in range(t.size):
                bag.write("/collide/residual", int(t_ns[i]), m.wrench(int(t_ns[i]), frame, values[i]))
        # a bag's messages are in time order: the events after the samples would be out of it within the
        # storage, which plays by timestamp; the readers sort on reading
        for index, e in enumerate(events):
            onset, peak, end = times[e["t_onset"]], times[e["t_peak"]], times[e["t_end"]]
            bag.write("/collide/log", onset, m.log(onset, event_summary(e)))
            entity = event_entity(model, e, index, true_points.get(e["id"]))
            if entity is not None:
                bag.write("/collide/markers", peak, m.markers([entity], peak, max(end - peak, 500_000_000), False))
