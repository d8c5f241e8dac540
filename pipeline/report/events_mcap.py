"""events.mcap: the residual wrench as a channel, the robot's link poses (/tf), each event as a Foxglove
Event, and scene markers.

It replays beside the original bag: the contact point and the line of action
appear at each event's peak, in the base frame, with the robot drawn where
the logged joints put it (a URDF layer driven by /tf).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..robot.model import RobotModel
from ..stages.events import EventsDocument
from .mcap_schemas import EVENT, FRAME_TRANSFORMS, SCENE_UPDATE, WRENCH_STAMPED


def _stamp(t: float) -> dict:
    ns = int(round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


TF_RATE_HZ = 50.0  # link poses published at most this often: a 3D panel needs no more


def _residual_source(residual_path: Path | None, model: RobotModel | None):
    """``(t, q or None, residual)`` chunks of a residual table (Parquet read directly), or of a raw log
    compensated again."""
    if residual_path is None:
        return ()
    from ..io.residual import is_residual_table, residual_wrench
    from ..stages.stream import residual_chunks

    if Path(residual_path).suffix.lower() in (".parquet", ".pq") and is_residual_table(residual_path):
        return residual_wrench(residual_path, joints=model.n_joints if model is not None else 0)
    if model is None:
        raise ValueError("a raw log or CSV residual table needs the model to be read")
    return ((t, q, w) for t, q, w, _dq, _ddq in residual_chunks(residual_path, model))


def _transforms(model: RobotModel, t: np.ndarray, q: np.ndarray) -> list[dict]:
    """``foxglove.FrameTransforms`` messages: every link of the model and the sensor frame in the base
    frame, at the times ``t`` (N,) of the joint positions ``q`` (n, N)."""
    from scipy.spatial.transform import Rotation

    from ..robot.kinematics import forward_kinematics

    R, o = forward_kinematics(model, q.T)
    base = model.base.name
    links = [(name, b, np.asarray(pose)) for name, (b, pose) in model.frames.items() if name != base]
    T_S = np.asarray(model.sensor.T_B_S)
    messages = []
    for i in range(t.size):
        stamp = _stamp(t[i])
        frames = []
        for name, b, pose in links:
            Rl = R[i, b] @ pose[:3, :3]
            frames.append((name, Rl, R[i, b] @ pose[:3, 3] + o[i, b]))
        frames.append((SENSOR_FRAME, T_S[:3, :3], T_S[:3, 3]))
        quats = Rotation.from_matrix(np.stack([f[1] for f in frames])).as_quat()  # x, y, z, w
        messages.append({"transforms": [
            {"timestamp": stamp, "parent_frame_id": base, "child_frame_id": name,
             "translation": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
             "rotation": {"x": float(qq[0]), "y": float(qq[1]), "z": float(qq[2]), "w": float(qq[3])}}
            for (name, _r, p), qq in zip(frames, quats, strict=True)]})
    return messages


SENSOR_FRAME = "sensor"  # the frame of the residual: S, placed in the scene by /tf


def write_mcap(path: Path, report: EventsDocument, residual_path: Path | None, model: RobotModel | None = None) -> None:
    """events.mcap: the residual wrench (streamed from ``residual_path``), events, scene markers.

    ``residual_path`` is a residual table or a raw log (compensated again with the default options, with
    ``model``); None leaves the residual channel empty.
    """
    from mcap.writer import Writer

    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="collide")
        def schema(doc: dict) -> int:
            return w.register_schema(doc["title"], "jsonschema", json.dumps(doc).encode())

        wrench_schema, event_schema, scene_schema = schema(WRENCH_STAMPED), schema(EVENT), schema(SCENE_UPDATE)
        frame = model.base.name if model is not None else "base_link"  # B is the model's root link
        ch_w = w.register_channel("/collide/residual", "json", wrench_schema)
        ch_t = w.register_channel("/tf", "json", schema(FRAME_TRANSFORMS)) if model is not None else None
        ch_e = w.register_channel("/collide/events", "json", event_schema)
        ch_s = w.register_channel("/collide/markers", "json", scene_schema)
        next_tf = -np.inf
        for t, q, residual_s in _residual_source(residual_path, model):
            if ch_t is not None and q is not None and model is not None and t.size:
                due = np.flatnonzero(np.diff(np.floor(np.r_[next_tf, t] * TF_RATE_HZ)) > 0)  # one per period
                for k, msg_tf in zip(due, _transforms(model, t[due], q[:, due]), strict=True):
                    ns_tf = int(round(t[k] * 1e9))
                    w.add_message(ch_t, log_time=ns_tf, publish_time=ns_tf, data=json.dumps(msg_tf).encode())
                if due.size:
                    next_tf = float(t[due[-1]])
            for i in range(t.size):
                ns = int(round(t[i] * 1e9))
                r = residual_s[:, i].tolist()
                msg = {"header": {"stamp": _stamp(t[i]), "frame_id": SENSOR_FRAME},
                       "wrench": {"force": {"x": r[0], "y": r[1], "z": r[2]},
                                  "torque": {"x": r[3], "y": r[4], "z": r[5]}}}
                w.add_message(ch_w, log_time=ns, publish_time=ns, data=json.dumps(msg).encode())
        for e in report["events"]:
            ns = int(round(e["t_onset"] * 1e9))
            meta = {k: str(e[k]) for k in ("id", "link", "case", "peak_force", "truth_id",
                                           "distance_error")
                    if e.get(k) is not None}  # a field without a value is left out, not written "None"
            w.add_message(ch_e, log_time=ns, publish_time=ns, data=json.dumps(
                {"start": _stamp(e["t_onset"]), "end": _stamp(e["t_end"]), "metadata": meta}).encode())
            if e["point"] is None:
                continue
            p = e["point"]
            f = np.asarray(e["force"])
            direction = f / max(np.linalg.norm(f), 1e-300)
            a, b = np.asarray(p) - 0.3 * direction, np.asarray(p) + 0.1 * direction
            pose = {"position": {"x": p[0], "y": p[1], "z": p[2]}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}
            entity = {
                "timestamp": _stamp(e["t_peak"]), "frame_id": frame, "id": e["id"],
                "lifetime": _stamp(max(e["t_end"] - e["t_peak"], 0.5)), "frame_locked": False, "metadata": [],
                "spheres": [{"pose": pose, "size": {"x": 0.02, "y": 0.02, "z": 0.02},
                             "color": {"r": 1.0, "g": 0.5, "b": 0.0, "a": 1.0}}],
                "lines": [{"type": 0, "pose": {"position": {"x": 0, "y": 0, "z": 0},
                                               "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
                           "thickness": 0.004, "scale_invariant": False,
                           "points": [{"x": a[0], "y": a[1], "z": a[2]}, {"x": b[0], "y": b[1], "z": b[2]}],
                           "color": {"r": 0.16, "g": 0.45, "b": 0.65, "a": 1.0}, "colors": [], "indices": []}],
                "arrows": [], "cubes": [], "cylinders": [], "triangles": [], "texts": [], "models": [],
            }
            ns_peak = int(round(e["t_peak"] * 1e9))
            w.add_message(ch_s, log_time=ns_peak, publish_time=ns_peak,
                          data=json.dumps({"deletions": [], "entities": [entity]}).encode())
        w.finish()
