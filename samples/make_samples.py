"""Regenerate the bundled demo recording from MuJoCo (fixed seed: same bytes every run).

    python samples/make_samples.py            # writes samples/logs/demo.{csv,parquet,mcap}
                                              # and samples/logs/demo_truth.csv,
                                              # and samples/logs/excitation.parquet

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

from ftcollide.robot.load import load_model  # noqa: E402
from ftcollide.sim.scenario import write_mcap  # noqa: E402
from ftcollide.sim.simulate import Contact, SensorModel, simulate, surface_point  # noqa: E402

RATE_HZ = 1000.0
DURATION_S = 10.0
SEED = 20251214
FULL_SCALE = np.array([2000.0, 2000.0, 4000.0, 200.0, 200.0, 200.0])  # N, N·m
SENSOR = SensorModel(
    bias=(3.1, -1.7, 12.4, 0.35, -0.22, 0.05),
    noise=(0.2, 0.2, 0.2, 0.02, 0.02, 0.02),
    resolution=tuple(0.0003 * FULL_SCALE),  # 0.03 % FS
)
ENCODER_STEP = 2 * np.pi / 2**19

# (id, link, surface index on that link, angle around the axis (rad), position along it (0..1),
#  t_start, t_end, force magnitude (N)); each push goes straight into the surface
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


def main() -> None:
    model = load_model(ROOT / "samples" / "models" / "aubo_i5.toml")
    rng = np.random.default_rng(SEED)
    t = np.arange(int(DURATION_S * RATE_HZ)) / RATE_HZ
    q, dq, ddq = trajectory(t, model.n_joints)
    contacts = []
    for cid, link, idx, phi, along, t0, t1, mag in CONTACTS:
        point, inward = surface_point(model, link, idx, phi, along)
        contacts.append(Contact(cid, link, tuple(point), tuple(inward), mag, t0, t1))
    rec = simulate(model, t, q, dq, ddq, contacts, SENSOR, rng, encoder_step=ENCODER_STEP)
    # encoders carry a little velocity noise too
    for k in range(model.n_joints):
        rec.columns[f"dq{k + 1}"] = rec.columns[f"dq{k + 1}"] + rng.normal(size=t.size) * 1e-4
    table = pa.table(rec.columns)
    out = ROOT / "samples" / "logs"
    out.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, out / "demo.parquet", compression="zstd")
    pacsv.write_csv(table, out / "demo.csv")
    write_mcap(out / "demo.mcap", rec, model, joint_rate_hz=250.0)  # ROS 2: joints at 250 Hz, wrench at 1 kHz
    pacsv.write_csv(pa.Table.from_pylist(rec.truth), out / "demo_truth.csv")
    excitation(model, np.random.default_rng(SEED + 1))  # after the demo: its bytes stay as they were
    print(f"wrote {out}/demo.parquet, demo.csv, demo.mcap ({t.size} samples) and demo_truth.csv "
          f"({len(rec.truth)} contacts)")



def excitation(model, rng) -> None:
    """60 s of contact-free excitation for `collide calibrate`, from an arm 1.5x heavier than its URDF says.

    The log carries q only (at 500 Hz), as a user's recording of `collide
    excite`'s trajectory would; MuJoCo gives the wrench of the heavier arm.
    """
    import dataclasses

    from ftcollide.robot.model import frozen
    from ftcollide.sim.simulate import fourier_excitation

    t = np.arange(int(60.0 * 500.0)) / 500.0
    q, dq, ddq, _ = fourier_excitation(model, t, harmonics=5, candidates=8, seed=3, amplitude=1.1)
    heavy = [dataclasses.replace(b, mass=1.5 * b.mass, inertia=frozen(1.5 * np.asarray(b.inertia)))
             for b in model.bodies]
    real = dataclasses.replace(model, base=heavy[0], links=tuple(heavy[1:]))
    rec = simulate(real, t, q, dq, ddq, [], SENSOR, rng, encoder_step=ENCODER_STEP, with_dq=False)
    table = pa.table(rec.columns).replace_schema_metadata({"collide.recording": EXCITATION_RECORDING})
    pq.write_table(table, ROOT / "samples" / "logs" / "excitation.parquet", compression="zstd")


# what the excitation sample says of itself (its Parquet metadata): calibrate carries it into its model file
EXCITATION_RECORDING = ("a simulated AUBO-i5 1.5 times heavier (every mass and inertia) than "
                        "samples/models/aubo_i5.urdf, 60 s of contact-free excitation, q only at 500 Hz (MuJoCo)")


if __name__ == "__main__":
    main()
