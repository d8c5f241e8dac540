"""Regenerate the bundled demo recording from MuJoCo (fixed seed: same bytes every run).

    python samples/make_samples.py            # writes samples/logs/demo.{csv,parquet}
                                              # and samples/logs/demo_truth.csv

The recording is simulated, not measured: the AUBO-i5 sample model
(aubo_i5.toml: the sensor 25.5 mm below the base) moves through joint-space
sines (at rest for the first second), MuJoCo computes
the wrench on the base sensor, and a sensor model adds what a KWR200X-class
sensor would: bias, white noise (0.2 N, 0.02 N·m), 1 kHz sampling and
quantization to 0.03 % of full scale. Joint encoders are quantized to 19
bits per turn; the log carries q and dq (as a ROS JointState does), not ddq.
Four contacts push on different links at known points on their surfaces;
the ground-truth table gives each point in B at the middle of its contact.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.model import load_model  # noqa: E402
from pipeline.mujoco_engine import MujocoRobot  # noqa: E402

RATE_HZ = 1000.0
DURATION_S = 10.0
SEED = 20251214
FULL_SCALE = np.array([2000.0, 2000.0, 4000.0, 200.0, 200.0, 200.0])  # N, N·m
RESOLUTION = 0.0003 * FULL_SCALE  # 0.03 % FS
NOISE = np.array([0.2, 0.2, 0.2, 0.02, 0.02, 0.02])
BIAS = np.array([3.1, -1.7, 12.4, 0.35, -0.22, 0.05])
ENCODER_STEP = 2 * np.pi / 2**19

# (id, link, surface index on that link, angle around the axis (rad), position along it (0..1),
#  t_start, t_end, force magnitude (N))
CONTACTS = [
    ("c1", "upperArm_Link", 0, 0.3, 0.65, 2.0, 2.4, 40.0),
    ("c2", "foreArm_Link", 0, 2.2, 0.55, 4.0, 4.5, 25.0),
    ("c3", "shoulder_Link", 0, -1.2, 0.7, 6.0, 6.3, 60.0),
    ("c4", "wrist1_Link", 0, 1.0, 0.5, 8.0, 8.4, 20.0),
]


def trajectory(t: np.ndarray, n: int):
    """Joint-space sines switched on smoothly after one second at rest; exact q, dq, ddq."""
    amp = np.array([0.6, 0.4, 0.5, 0.7, 0.6, 0.8])[:n]
    freq = np.array([0.23, 0.31, 0.17, 0.41, 0.37, 0.29])[:n]
    q0 = np.array([0.2, -0.4, 1.2, -0.3, 1.1, 0.0])[:n]
    # smooth switch s(t): 0 before 1 s, 1 after 2 s (quintic smoothstep)
    u = np.clip(t - 1.0, 0.0, 1.0)
    s = u**3 * (10 - 15 * u + 6 * u**2)
    ds = np.where((t > 1) & (t < 2), 30 * u**2 * (1 - u) ** 2, 0.0)
    dds = np.where((t > 1) & (t < 2), 60 * u * (1 - u) * (1 - 2 * u), 0.0)
    w = 2 * np.pi * freq
    sin, cos = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))
    q = q0 + s[:, None] * amp * sin
    dq = ds[:, None] * amp * sin + s[:, None] * amp * w * cos
    ddq = dds[:, None] * amp * sin + 2 * ds[:, None] * amp * w * cos - s[:, None] * amp * w**2 * sin
    return q, dq, ddq


def surface_point(model, link: str, index: int, phi: float, along: float):
    """A point on a cylinder surface of ``link`` and the inward push direction, in the link frame."""
    body = model.body_index(link)
    s = model.bodies[body].surfaces[index]
    local = np.array([s.radius * np.cos(phi), s.radius * np.sin(phi), (along - 0.5) * s.length])
    normal = np.array([np.cos(phi), np.sin(phi), 0.0])
    R, p = s.pose[:3, :3], s.pose[:3, 3]
    return body, R @ local + p, R @ normal


def main() -> None:
    model = load_model(ROOT / "samples" / "models" / "aubo_i5.toml")
    rng = np.random.default_rng(SEED)
    t = np.arange(int(DURATION_S * RATE_HZ)) / RATE_HZ
    q, dq, ddq = trajectory(t, model.n_joints)
    N = t.size
    ext_body = np.full(N, -1)
    ext_point = np.zeros((N, 3))
    ext_dir_local = np.zeros((N, 3))
    ext_mag = np.zeros(N)
    for _cid, link, idx, phi, along, t0, t1, mag in CONTACTS:
        body, p_local, n_local = surface_point(model, link, idx, phi, along)
        on = (t >= t0) & (t < t1)
        ext_body[on] = body
        ext_point[on] = p_local
        ext_dir_local[on] = -n_local  # a push goes into the surface
        ext_mag[on] = mag
    robot = MujocoRobot(model)
    # the push direction is fixed on the link: rotate it into B with MuJoCo's own pose of the link
    ext_force = np.zeros((N, 3))
    import mujoco

    for i in np.flatnonzero(ext_body >= 0):
        robot.d.qpos[robot.qadr] = q[i]
        mujoco.mj_kinematics(robot.m, robot.d)
        R = robot.d.xmat[robot.body_ids[ext_body[i]]].reshape(3, 3)
        ext_force[i] = ext_mag[i] * (R @ ext_dir_local[i])
    wrench = robot.base_wrench(q, dq, ddq, ext_body=ext_body, ext_point=ext_point, ext_force=ext_force)
    points = robot.last_points

    reading = wrench + BIAS + rng.normal(size=wrench.shape) * NOISE
    reading = np.round(reading / RESOLUTION) * RESOLUTION
    q_enc = np.round(q / ENCODER_STEP) * ENCODER_STEP
    dq_enc = dq + rng.normal(size=dq.shape) * 1e-4

    cols = {"t": t}
    for k in range(model.n_joints):
        cols[f"q{k + 1}"] = q_enc[:, k]
    for k in range(model.n_joints):
        cols[f"dq{k + 1}"] = dq_enc[:, k]
    for i, c in enumerate(("fx", "fy", "fz", "mx", "my", "mz")):
        cols[c] = reading[:, i]
    table = pa.table(cols)
    out = ROOT / "samples" / "logs"
    out.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, out / "demo.parquet", compression="zstd")
    pacsv.write_csv(table, out / "demo.csv")

    rows = []
    for cid, link, _idx, _phi, _along, t0, t1, _mag in CONTACTS:
        on = np.flatnonzero((t >= t0) & (t < t1))
        mid = on[on.size // 2]
        p = points[mid]
        f = ext_force[mid]
        rows.append({"event_id": cid, "t_start": t0, "t_end": t1, "link": link,
                     "x": p[0], "y": p[1], "z": p[2], "fx": f[0], "fy": f[1], "fz": f[2]})
    truth = pa.Table.from_pylist(rows)
    pacsv.write_csv(truth, out / "demo_truth.csv")
    print(f"wrote {out}/demo.parquet, demo.csv ({N} samples) and demo_truth.csv ({len(rows)} contacts)")


if __name__ == "__main__":
    main()
