"""Small simulated logs for tests: MuJoCo computes the sensor reading, not our model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from pipeline.model import RobotModel
from pipeline.mujoco_engine import MujocoRobot

COLUMNS = ("fx", "fy", "fz", "mx", "my", "mz")


def sine_motion(t: np.ndarray, n: int, amp: float = 0.6, speed: float = 1.0, rest_s: float = 0.0):
    """Exact q, dq, ddq of joint sines, at rest (q = q0) until ``rest_s`` then ramping in."""
    w = speed * np.array([1.3, 0.9, 1.7, 2.3, 1.9, 2.9, 1.1, 2.1])[:n]
    q0 = np.array([0.3, -0.5, 1.0, -0.2, 0.8, 0.1, 0.0, 0.0])[:n]
    tt = np.clip(t - rest_s, 0.0, None)
    # amplitude ramps as 1 - exp(-tt²): smooth start from rest
    env = 1.0 - np.exp(-(tt**2))
    denv = 2 * tt * np.exp(-(tt**2))
    ddenv = (2 - 4 * tt**2) * np.exp(-(tt**2)) * (t > rest_s)
    s, c = np.sin(np.outer(tt, w)), np.cos(np.outer(tt, w))
    q = q0 + amp * env[:, None] * s
    dq = amp * (denv[:, None] * s + env[:, None] * w * c)
    ddq = amp * (ddenv[:, None] * s + 2 * denv[:, None] * w * c - env[:, None] * w**2 * s)
    return q, dq, ddq


def write_log(path: Path, columns: dict[str, np.ndarray]) -> Path:
    table = pa.table(columns)
    if path.suffix == ".csv":
        pacsv.write_csv(table, path)
    else:
        pq.write_table(table, path)
    return path


def simulated_log(
    model: RobotModel,
    path: Path,
    duration_s: float = 3.0,
    rate_hz: float = 1000.0,
    speed: float = 1.0,
    rest_s: float = 0.6,
    noise: tuple[float, float] = (0.0, 0.0),
    bias: np.ndarray | None = None,
    with_dq: bool = False,
    with_ddq: bool = False,
    sign: int = 1,
    seed: int = 0,
):
    """Write a contact-free log; returns (path, exact q, dq, ddq, true wrench without bias/noise)."""
    t = np.arange(int(round(duration_s * rate_hz))) / rate_hz
    q, dq, ddq = sine_motion(t, model.n_joints, speed=speed, rest_s=rest_s)
    wrench = MujocoRobot(model).base_wrench(q, dq, ddq)
    rng = np.random.default_rng(seed)
    reading = wrench + (0 if bias is None else bias)
    reading = reading + rng.normal(size=reading.shape) * np.repeat(noise, 3)
    reading = sign * reading
    cols = {"t": t}
    cols |= {f"q{k + 1}": q[:, k] for k in range(model.n_joints)}
    if with_dq:
        cols |= {f"dq{k + 1}": dq[:, k] for k in range(model.n_joints)}
    if with_ddq:
        cols |= {f"ddq{k + 1}": ddq[:, k] for k in range(model.n_joints)}
    cols |= {c: reading[:, i] for i, c in enumerate(COLUMNS)}
    write_log(path, cols)
    return path, q, dq, ddq, wrench


def first_material_along(model: RobotModel, q_pose: np.ndarray, point_b: np.ndarray, direction_b: np.ndarray,
                         step: float = 2e-4, back: float = 1.5) -> np.ndarray | None:
    """Brute force: march along the line from ``back`` metres upstream; the first point inside any surface."""
    from pipeline.geometry import signed_distance
    from pipeline.kinematics import forward_kinematics

    R, o = forward_kinematics(model, q_pose[None])
    h = np.arange(-back, 0.01, step)
    pts = point_b + h[:, None] * direction_b
    inside = np.zeros(h.size, dtype=bool)
    for b, body in enumerate(model.bodies):
        for s in body.surfaces:
            local = (pts - o[0, b]) @ R[0, b]
            local = (local - s.pose[:3, 3]) @ s.pose[:3, :3]
            inside |= signed_distance(s.kind, local, radius=s.radius, length=s.length, size=s.size) <= 0
    return pts[np.argmax(inside)] if inside.any() else None


def exposed_contacts(model: RobotModel, q_pose: np.ndarray, rng: np.random.Generator, n: int,
                     t0: float, spacing: float, duration: float, magnitudes=(20.0, 60.0), tilt: float = 0.3):
    """Random pushes on axial surfaces whose point is the first material along the line (so a push can reach it)."""
    from pipeline.kinematics import forward_kinematics
    from pipeline.simulate import Contact, surface_point

    R, o = forward_kinematics(model, q_pose[None])
    out = []
    candidates = [(b.name, i) for b in model.bodies for i, s in enumerate(b.surfaces)
                  if s.kind in ("cylinder", "capsule")]
    tries = 0
    while len(out) < n and tries < 50 * n:
        tries += 1
        link, idx = candidates[rng.integers(len(candidates))]
        point, inward = surface_point(model, link, idx, rng.uniform(-np.pi, np.pi), rng.uniform(0.15, 0.85))
        # tilt the push away from the normal by up to `tilt` rad
        d = inward + tilt * rng.uniform(-1, 1, 3) * 0.5
        d /= np.linalg.norm(d)
        if d @ inward < 0.8:
            continue
        b = model.body_index(link)
        p_b = R[0, b] @ point + o[0, b]
        d_b = R[0, b] @ d
        first = first_material_along(model, q_pose, p_b, d_b)
        if first is None or np.linalg.norm(first - p_b) > 1e-3:
            continue
        k = len(out)
        out.append(Contact(f"c{k + 1}", link, tuple(point), tuple(d), float(rng.uniform(*magnitudes)),
                           t0 + k * spacing, t0 + k * spacing + duration))
    return out
