"""events.mcap: a run as Foxglove opens it, alone or beside the recording.

Channels (JSON messages; the schemas in `ftcollide.report.mcap_schemas`, Foxglove's own for its types):

- ``/collide/residual`` (``collide.WrenchStamped``): the residual wrench at every sample, in the sensor frame
  the recording named (``header.frame_id``), stamped as the recording stamped it, to the nanosecond;
- ``/tf`` (``foxglove.FrameTransforms``): every link frame (and the sensor's) in the base frame, from the
  logged joints, at most `TF_RATE_HZ`;
- ``/collide/robot`` (``foxglove.SceneUpdate``): each link's geometry in its own frame (primitives, and its
  collision meshes embedded as binary STL), at the start and again every second (`ROBOT_PERIOD_S`; a mesh arm
  every 10 s): a 3D panel draws the arm moving with /tf;
- ``/collide/markers`` (``foxglove.SceneUpdate``): at each event's peak, its contact in the base frame;
- ``/collide/events`` (``collide.Event``): each event's span and its figures as metadata;
- ``/collide/log`` (``foxglove.Log``): one line per event at its onset, for Foxglove's Log panel.

No message is stamped at time 0 (`MIN_STAMP_NS`): a log from t = 0 has its first sample's messages at 1 ns.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

import numpy as np

from ..base.atomic import atomic_path
from ..robot.model import RobotModel
from ..stages.events import EventsDocument
from .mcap_schemas import EVENT, FRAME_TRANSFORMS, LOG, SCENE_UPDATE, WRENCH_STAMPED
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

INFO, WARNING, ERROR = 2, 3, 4  # foxglove.LogLevel


def stamp(ns: int) -> dict:
    return {"sec": int(ns) // 1_000_000_000, "nsec": int(ns) % 1_000_000_000}


def to_ns(t: float) -> int:
    return int(round(t * 1e9))


class ResidualSamples:
    """``(t, q or None, residual (6, N), t_ns)`` chunks of a residual table (Parquet, read directly) or of a
    raw log compensated again; ``t_ns`` the exact stamps (from the recording, else ``t`` rounded to ns).
    ``frame`` is the sensor frame the recording named (None when it named none), known once read."""

    def __init__(self, path: Path | None, model: RobotModel | None) -> None:
        from ..io.source import open_input

        self.model = model
        self.input = None if path is None else open_input(path)
        self.frame: str | None = None if self.input is None or self.input.residual is None \
            else self.input.residual.frame_id

    def __iter__(self) -> Iterator[tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]]:
        opened, model = self.input, self.model
        if opened is None:
            return
        from ..io.residual import residual_wrench

        exact = lambda t, ns: ns if ns is not None else np.round(t * 1e9).astype(np.int64)  # noqa: E731
        if opened.kind == "residual" and opened.table is not None and opened.table.kind == "parquet":
            assert opened.path is not None  # a Parquet file: ours, read directly
            for t, q, w, ns in residual_wrench(opened.path, joints=model.n_joints if model is not None else 0):
                yield t, q, w, exact(t, ns)
            return
        if model is None:
            raise ValueError("a raw log or CSV residual table needs the model to be read")
        if opened.kind == "residual":
            from ..stages.stream import residual_chunks

            for t, q, w, _dq, _ddq, t_ns in residual_chunks(opened, model):
                yield t, q, w, exact(t, t_ns)
            return
        from ..stages.compensate import CompensationOptions, CompensationStream

        stream = CompensationStream(opened, model, CompensationOptions())
        for p in stream:
            self.frame = stream.frame_id
            yield p.t, p.q, p.residual, exact(p.t, p.t_ns)


class EventTimes:
    """Event times (s) put onto the samples' exact stamps: each to the stamp of the sample nearest it."""

    def __init__(self, times: Iterable[float]) -> None:
        self.wanted = np.unique(np.asarray([t for t in times if t is not None], dtype=float))
        self.best = np.full(self.wanted.size, np.inf)
        self.ns = np.round(self.wanted * 1e9).astype(np.int64)

    def add(self, t: np.ndarray, t_ns: np.ndarray) -> None:
        if not t.size or not self.wanted.size:
            return
        k = np.clip(np.searchsorted(t, self.wanted), 1, max(t.size - 1, 1))
        for cand in (k - 1, np.minimum(k, t.size - 1)):
            gap = np.abs(t[cand] - self.wanted)
            better = gap < self.best
            self.best[better], self.ns[better] = gap[better], t_ns[cand][better]

    def __getitem__(self, t: float) -> int:
        return int(self.ns[np.searchsorted(self.wanted, t)])


def _pose(T: np.ndarray) -> dict:
    from scipy.spatial.transform import Rotation

    return {"position": _xyz(T[:3, 3]), "orientation": _quaternion(Rotation.from_matrix(T[:3, :3]).as_quat())}


def _xyz(v) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _rgba(c) -> dict:
    return {"r": float(c[0]), "g": float(c[1]), "b": float(c[2]), "a": float(c[3])}


def stl(triangles: np.ndarray) -> bytes:
    """Binary STL of triangles (M, 3, 3) (m)."""
    tris = np.asarray(triangles, dtype=np.float32)
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    rec = np.zeros(tris.shape[0], dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["n"], rec["v"] = n, tris
    return b"collide".ljust(80, b" ") + np.uint32(tris.shape[0]).tobytes() + rec.tobytes()


def scene_entity(entity: Entity, ns: int, lifetime_ns: int, frame_locked: bool) -> dict:
    """A `Entity` as a ``foxglove.SceneEntity``."""
    lists: dict[str, list] = {k: [] for k in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles",
                                              "texts", "models")}
    for s in entity.shapes:
        lists[_LIST[s.kind]].append(_primitive(s))
    return {"timestamp": stamp(ns), "frame_id": entity.frame, "id": entity.id, "lifetime": stamp(lifetime_ns),
            "frame_locked": frame_locked,
            "metadata": [{"key": "summary", "value": entity.label}] if entity.label else [], **lists}


_LIST = {"arrow": "arrows", "cube": "cubes", "sphere": "spheres", "cylinder": "cylinders", "line": "lines",
         "text": "texts", "mesh": "models"}


def _primitive(s: Shape) -> dict:
    color = _rgba(s.rgba)
    if s.kind in ("sphere", "cube"):
        return {"pose": _pose(s.pose), "size": _xyz(s.size), "color": color}
    if s.kind == "cylinder":
        return {"pose": _pose(s.pose), "size": _xyz(s.size), "bottom_scale": 1.0, "top_scale": 1.0, "color": color}
    if s.kind == "arrow":
        length, shaft = s.size[0], s.size[1]
        head = min(0.3 * length, 0.05)
        return {"pose": _pose(s.pose), "shaft_length": length - head, "shaft_diameter": shaft,
                "head_length": head, "head_diameter": 2.5 * shaft, "color": color}
    if s.kind == "line":
        assert s.points is not None
        return {"type": 0, "pose": _pose(s.pose), "thickness": s.size[0], "scale_invariant": False,
                "points": [_xyz(p) for p in s.points], "color": color, "colors": [], "indices": []}
    if s.kind == "text":
        return {"pose": _pose(s.pose), "billboard": True, "font_size": s.size[0], "scale_invariant": False,
                "color": color, "text": s.text}
    assert s.kind == "mesh" and s.points is not None
    return {"pose": _pose(s.pose), "scale": {"x": 1.0, "y": 1.0, "z": 1.0}, "color": color, "override_color": True,
            "url": "", "media_type": "model/stl", "data": base64.b64encode(stl(s.points)).decode("ascii")}


def event_metadata(e: Mapping) -> dict:
    """An event's figures for ``collide.Event``'s metadata: numbers as numbers, absent ones left out."""
    meta: dict = {k: str(e[k]) for k in ("id", "link", "case", "truth_id") if e.get(k) is not None}
    meta |= {k: float(e[k]) for k in ("peak_force", "distance_error", "uncertainty_m")
             if isinstance(e.get(k), int | float)}
    if e.get("saturated") is not None:
        meta["saturated"] = bool(e["saturated"])
    return meta


def write_mcap(path: Path, report: EventsDocument, residual_path: Path | None, model: RobotModel | None = None,
               true_points: Mapping[str, np.ndarray] | None = None) -> None:
    """events.mcap (see the module docstring).

    ``residual_path`` is a residual table or a raw log (compensated again with the default options, with
    ``model``); None leaves the residual channel empty. ``true_points``: each evaluated event's true point in
    the base frame at its peak, drawn beside the estimate.
    """
    from mcap.writer import Writer

    true_points = true_points or {}
    events = list(report["events"])
    samples = ResidualSamples(residual_path, model)
    times = EventTimes([t for e in events for t in (e["t_onset"], e["t_peak"], e["t_end"])])
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="collide")

        def channel(topic: str, doc: dict) -> int:
            schema = w.register_schema(doc["title"], "jsonschema", json.dumps(doc).encode())
            return w.register_channel(topic, "json", schema)

        def put(ch: int, ns: int, msg: dict) -> None:
            w.add_message(ch, log_time=int(ns), publish_time=int(ns), data=json.dumps(msg).encode())

        ch_w = channel("/collide/residual", WRENCH_STAMPED)
        ch_t = channel("/tf", FRAME_TRANSFORMS) if model is not None else None
        ch_r = channel("/collide/robot", SCENE_UPDATE) if model is not None else None
        ch_s = channel("/collide/markers", SCENE_UPDATE)
        ch_e = channel("/collide/events", EVENT)
        ch_l = channel("/collide/log", LOG)
        next_tf, next_robot, robot, robot_period = -1, None, None, int(ROBOT_PERIOD_S * 1e9)
        frame = None
        period_ns = int(round(1e9 / TF_RATE_HZ))
        for t, q, residual_s, t_ns in samples:
            if not t.size:
                continue
            t_ns = np.maximum(t_ns, MIN_STAMP_NS)
            times.add(t, t_ns)
            if frame is None:
                frame = frame_of_residual(model, samples.frame)
            if ch_r is not None and model is not None:  # the arm, frame-locked to its links, again every period
                if robot is None:
                    robot = [scene_entity(ent, 0, 0, True) for ent in robot_entities(model)]
                    if len(json.dumps(robot)) > LARGE_ROBOT_BYTES:
                        robot_period = int(LARGE_ROBOT_PERIOD_S * 1e9)
                    next_robot = int(t_ns[0])
                while next_robot is not None and next_robot <= int(t_ns[-1]):
                    for ent in robot:
                        ent["timestamp"] = stamp(next_robot)
                    put(ch_r, next_robot, scene_update(robot))
                    next_robot += robot_period
            if ch_t is not None and q is not None and model is not None:
                slot = t_ns // period_ns
                due = np.flatnonzero(np.diff(np.r_[next_tf, slot]) > 0)  # the first sample of each period
                if due.size:
                    for k, frames in zip(due, transforms(model, q[:, due], frame), strict=True):
                        put(ch_t, t_ns[k], tf_message(model, int(t_ns[k]), frames))
                    next_tf = int(slot[due[-1]])
            for ns, msg in wrench_messages(t_ns, frame, residual_s):
                put(ch_w, ns, msg)
        for index, e in enumerate(events):
            onset, peak, end = times[e["t_onset"]], times[e["t_peak"]], times[e["t_end"]]
            put(ch_e, onset, event_message(e, onset, end))
            put(ch_l, onset, log_message(onset, WARNING, event_summary(e)))
            entity = event_entity(model, e, index, true_points.get(e["id"]))
            if entity is not None:  # shown from the peak to the end, and at least half a second
                put(ch_s, peak, scene_update([scene_entity(entity, peak, max(end - peak, 500_000_000), False)]))
        w.finish()


# --- the messages (each a JSON document of its channel's schema; the live view sends the same) -------------

def tf_message(model: RobotModel, ns: int, frames) -> dict:
    """``foxglove.FrameTransforms``: each ``(frame, translation, quaternion)`` of `transforms`, in the base."""
    return {"transforms": [{"timestamp": stamp(ns), "parent_frame_id": model.base.name, "child_frame_id": name,
                            "translation": _xyz(p), "rotation": _quaternion(quat)} for name, p, quat in frames]}


def wrench_messages(t_ns: np.ndarray, frame: str, residual: np.ndarray) -> Iterator[tuple[int, dict]]:
    """``(stamp, collide.WrenchStamped)`` of each sample of the residual (6, N) in ``frame``."""
    r = residual.T.tolist()
    for i, ns in enumerate(t_ns.tolist()):
        v = r[i]
        yield ns, {"header": {"stamp": stamp(ns), "frame_id": frame},
                   "wrench": {"force": {"x": v[0], "y": v[1], "z": v[2]}, "torque": {"x": v[3], "y": v[4], "z": v[5]}}}


def log_message(ns: int, level: int, text: str) -> dict:
    """``foxglove.Log`` from collide."""
    return {"timestamp": stamp(ns), "level": level, "message": text, "name": "collide", "file": "", "line": 0}


def scene_update(entities: list[dict], deletions: list[dict] | None = None) -> dict:
    """``foxglove.SceneUpdate`` of scene entities (`scene_entity`)."""
    return {"deletions": deletions or [], "entities": entities}


def event_message(e: Mapping, start_ns: int, end_ns: int) -> dict:
    """``collide.Event``: an event's span and figures."""
    return {"start": stamp(start_ns), "end": stamp(end_ns), "metadata": event_metadata(e)}


def _quaternion(x) -> dict:
    return {"x": float(x[0]), "y": float(x[1]), "z": float(x[2]), "w": float(x[3])}
