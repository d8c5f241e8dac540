"""events_ros2/: the content of events.mcap as ROS 2 messages, in a rosbag2 folder that ``ros2 bag play``
plays into RViz (written with rosbags, ROS 2 Humble message definitions, bag version 8, SQLite 3 storage).

Topics:

- ``/collide/residual`` (``geometry_msgs/msg/WrenchStamped``): the residual at every sample, in the sensor
  frame the recording named, stamped as it stamped it (integer ns);
- ``/tf`` (``tf2_msgs/msg/TFMessage``): every link frame (and the sensor's) in the base frame, ≤ 50 Hz;
- ``/robot_description`` (``std_msgs/msg/String``, transient local): the URDF the model was read from, for
  RViz's RobotModel display (its meshes resolve where the robot's ROS package is installed);
- ``/collide/robot`` (``visualization_msgs/msg/MarkerArray``, transient local): each link's geometry in its
  own frame, meshes as triangle lists: the arm without any package installed;
- ``/collide/markers`` (``visualization_msgs/msg/MarkerArray``): each event's contact at its peak;
- ``/collide/log`` (``rcl_interfaces/msg/Log``): one line per event at its onset.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..robot.model import RobotModel
from ..stages.events import EventsDocument
from .events_mcap import EventTimes, ResidualSamples
from .scene import TF_RATE_HZ, Entity, Shape, event_entity, event_summary, frame_of_residual, robot_entities, transforms

TOPICS = {"/collide/residual": "geometry_msgs/msg/WrenchStamped", "/tf": "tf2_msgs/msg/TFMessage",
          "/robot_description": "std_msgs/msg/String", "/collide/robot": "visualization_msgs/msg/MarkerArray",
          "/collide/markers": "visualization_msgs/msg/MarkerArray", "/collide/log": "rcl_interfaces/msg/Log"}
LATCHED = ("/robot_description", "/collide/robot")  # offered transient local: RViz gets them when it joins late
WARN = 30  # rcl_interfaces/msg/Log level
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
    """ROS 2 messages built with rosbags' Humble types, serialized to CDR."""

    def __init__(self) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.store = get_typestore(Stores.ROS2_HUMBLE)
        self.T = self.store.types

    def cdr(self, msg, msgtype: str) -> bytes:
        return bytes(self.store.serialize_cdr(msg, msgtype))

    def time(self, ns: int, kind: str = "Time"):
        """A ``builtin_interfaces`` Time (or Duration, ``kind``) of ``ns`` integer nanoseconds."""
        return self.T[f"builtin_interfaces/msg/{kind}"](sec=int(ns) // 1_000_000_000, nanosec=int(ns) % 1_000_000_000)

    def header(self, ns: int, frame: str):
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
        msg = self.T["rcl_interfaces/msg/Log"](stamp=self.time(ns), level=WARN, name="collide", msg=text, file="",
                                               function="", line=0)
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
        return Marker(
            header=self.header(ns, entity.frame), ns=entity.id, id=k, type=kind, action=ADD,
            pose=T["geometry_msgs/msg/Pose"](position=self.point(s.pose[:3, 3]),
                                             orientation=self.quaternion(s.pose[:3, :3])),
            scale=self.vector(scale), color=T["std_msgs/msg/ColorRGBA"](r=s.rgba[0], g=s.rgba[1], b=s.rgba[2],
                                                                         a=s.rgba[3]),
            lifetime=self.time(lifetime_ns, "Duration"), frame_locked=frame_locked, points=points, colors=[],
            texture_resource="", texture=T["sensor_msgs/msg/CompressedImage"](
                header=self.header(0, ""), format="", data=np.zeros(0, dtype=np.uint8)),
            uv_coordinates=[], text=s.text, mesh_resource="",
            mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, dtype=np.uint8)),
            mesh_use_embedded_materials=False)


def _qos(latched: bool):
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    never = QosTime(sec=0, nsec=0)
    return Qos(history=QosHistory.KEEP_LAST, depth=1 if latched else 100, reliability=QosReliability.RELIABLE,
               durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
               deadline=never, lifespan=never, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=never, avoid_ros_namespace_conventions=False)


def write_rosbag(folder: Path, report: EventsDocument, residual_path: Path | None, model: RobotModel,
                 true_points: Mapping[str, np.ndarray] | None = None) -> None:
    """The rosbag2 folder (see the module docstring), written where it does not exist yet (a report's staging
    folder)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    true_points = true_points or {}
    m = _Messages()
    events = list(report["events"])
    samples = ResidualSamples(residual_path, model)
    times = EventTimes([t for e in events for t in (e["t_onset"], e["t_peak"], e["t_end"])])
    period_ns = int(round(1e9 / TF_RATE_HZ))
    urdf = urdf_text(model)
    with Writer(folder, version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        ch = {topic: w.add_connection(topic, msgtype, typestore=m.store,
                                      offered_qos_profiles=[_qos(topic in LATCHED)])
              for topic, msgtype in TOPICS.items() if topic != "/robot_description" or urdf is not None}
        first_ns, next_tf, frame = None, -1, None
        for t, q, residual_s, t_ns in samples:
            if not t.size:
                continue
            times.add(t, t_ns)
            frame = frame or frame_of_residual(model, samples.frame)
            if first_ns is None:
                first_ns = int(t_ns[0])
                if urdf is not None:
                    w.write(ch["/robot_description"], first_ns, m.string(urdf))
                w.write(ch["/collide/robot"], first_ns, m.markers(robot_entities(model), first_ns, 0, True))
            if q is not None:
                slot = t_ns // period_ns
                due = np.flatnonzero(np.diff(np.r_[next_tf, slot]) > 0)
                if due.size:
                    for k, frames in zip(due, transforms(model, q[:, due], frame), strict=True):
                        w.write(ch["/tf"], int(t_ns[k]), m.tf(int(t_ns[k]), model.base.name, frames))
                    next_tf = int(slot[due[-1]])
            values = residual_s.T
            for i in range(t.size):
                w.write(ch["/collide/residual"], int(t_ns[i]), m.wrench(int(t_ns[i]), frame, values[i]))
        # a bag's messages are in time order: the events after the samples would be out of it within the
        # storage, which plays by timestamp; rosbag2 sorts on reading
        for index, e in enumerate(events):
            onset, peak, end = times[e["t_onset"]], times[e["t_peak"]], times[e["t_end"]]
            w.write(ch["/collide/log"], onset, m.log(onset, event_summary(e)))
            entity = event_entity(model, e, index, true_points.get(e["id"]))
            if entity is not None:
                w.write(ch["/collide/markers"], peak, m.markers([entity], peak, max(end - peak, 500_000_000), False))
