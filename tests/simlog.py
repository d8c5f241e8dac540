"""Small simulated logs for tests: MuJoCo computes the sensor reading, not our model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from ftcollide.robot.model import RobotModel, SensorMount
from ftcollide.sim.simulate import (  # noqa: F401  (re-exported)
    Contact,
    SensorModel,
    exposed_contacts,
    first_material_along,
    simulate,
    sine_motion,
)

COLUMNS = ("fx", "fy", "fz", "mx", "my", "mz")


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
    recorded_by = model.with_sensor(SensorMount(model.sensor.T_B_S, sign))
    sensor = SensorModel(bias=tuple(np.zeros(6) if bias is None else bias), noise=tuple(np.repeat(noise, 3)))
    rec = simulate(recorded_by, t, q, dq, ddq, [], sensor, np.random.default_rng(seed),
                   with_dq=with_dq, with_ddq=with_ddq)
    write_log(path, rec.columns)
    return path, q, dq, ddq, rec.wrench_true


RATE = 1000.0  # Hz, the recordings below


def static_recording(model, seed, n_contacts=6):
    """One static pose per contact; exact (noise-free) readings; the log carries exact dq = ddq = 0."""
    rng = np.random.default_rng(seed)
    pieces_t, pieces_q, contacts = [], [], []
    for k in range(n_contacts):
        q_pose = rng.uniform(-1.5, 1.5, model.n_joints)
        c = exposed_contacts(model, q_pose, rng, 1, t0=k * 0.5 + 0.1, spacing=0.5, duration=0.25)
        if not c:
            continue
        c = c[0]
        contacts.append(Contact(f"c{k + 1}", c.link, c.point_link, c.direction, c.magnitude_n,
                                k * 0.5 + 0.1, k * 0.5 + 0.35))
        t = k * 0.5 + np.arange(500) / RATE
        pieces_t.append(t)
        pieces_q.append(np.tile(q_pose, (500, 1)))
    t = np.concatenate(pieces_t)
    q = np.concatenate(pieces_q)
    zeros = np.zeros_like(q)
    return simulate(model, t, q, zeros, zeros, contacts, with_dq=True, with_ddq=True), contacts


def link_frame_errors(report, truth):
    """Per true contact: the matched event and its point's distance from the truth, in the link's frame."""
    errors = []
    for tr in truth:
        match = [e for e in report["events"] if tr["t_start"] - 0.05 <= e["t_onset"] <= tr["t_end"]]
        if not match:
            errors.append(None)
            continue
        e = match[0]
        if e["point"] is None or e["link"] != tr["link"]:
            errors.append(np.inf)
            continue
        p_true = np.array([tr["x_link"], tr["y_link"], tr["z_link"]])
        errors.append(float(np.linalg.norm(np.array(e["point_link"]) - p_true)))
    return errors


def moving_recording(model, seed, duration_s, n_contacts, noise=True):
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration_s * RATE)) / RATE
    q, dq, ddq = sine_motion(t, model.n_joints, speed=0.5, rest_s=0.6)
    contacts = []
    spacing = (duration_s - 2.0) / max(n_contacts, 1)
    for k in range(n_contacts):
        t0 = 1.5 + k * spacing
        i_mid = int((t0 + 0.15) * RATE)
        c = exposed_contacts(model, q[i_mid], rng, 1, t0=t0, spacing=0, duration=0.3)
        if c:
            contacts.append(Contact(f"c{k + 1}", *[getattr(c[0], f) for f in
                                                   ("link", "point_link", "direction", "magnitude_n")],
                                    t0, t0 + 0.3))
    sensor = SensorModel(bias=(2.0, -1.0, 8.0, 0.2, -0.1, 0.05),
                         noise=(0.2, 0.2, 0.2, 0.02, 0.02, 0.02) if noise else (0.0,) * 6,
                         resolution=(0.6, 0.6, 1.2, 0.06, 0.06, 0.06) if noise else (0.0,) * 6)
    return simulate(model, t, q, dq, ddq, contacts, sensor, rng, encoder_step=2 * np.pi / 2**19), contacts


def heavy_fast_recording(model: RobotModel, encoder_step: float = 0.0):
    """An arm 2.4x heavier than ``model`` (centres of mass shifted by up to 2 cm), run through 30 s of fast
    Fourier excitation, no contacts, q only: ``(the heavy arm, its recording)``. Seeded: the same each time."""
    import dataclasses

    from ftcollide.robot.model import frozen
    from ftcollide.sim.simulate import fourier_excitation

    rng = np.random.default_rng(0)
    bodies = [dataclasses.replace(b, mass=2.4 * b.mass, com=frozen(np.asarray(b.com) + rng.uniform(-0.02, 0.02, 3)),
                                  inertia=frozen(2.4 * np.asarray(b.inertia))) for b in model.bodies]
    heavy = dataclasses.replace(model, base=bodies[0], links=tuple(bodies[1:]))
    t = np.arange(30_000) / 1000.0
    q, dq, ddq, _ = fourier_excitation(model, t, harmonics=5, candidates=3, amplitude=1.2, base_hz=0.2)
    rec = simulate(heavy, t, q, dq, ddq, [], SensorModel(noise=(0.2,) * 3 + (0.02,) * 3), rng,
                   encoder_step=encoder_step, with_dq=False)
    return heavy, rec



def ur5e_mesh_log(root: Path) -> tuple[Path, Path]:
    """A 3 s UR5e recording (vendor meshes only) with one push on its forearm, by `collide simulate`'s
    scenario machinery: ``(log.parquet, truth.csv)`` in ``root``."""
    import pandas as pd
    from conftest import UR5E_URDF

    from ftcollide.sim.scenario import load_scenario, run_scenario

    scenario = root / "ur5e.toml"
    scenario.write_text(f'model = "{UR5E_URDF}"\nduration_s = 3.0\nrate_hz = 500.0\nseed = 3\n'
                        '[motion]\nkind = "sines"\namplitude = 0.3\nspeed = 0.5\nrest_s = 0.8\n'
                        '[[contacts]]\nid = "forearm"\nlink = "forearm_link"\naim = [-0.2, 0.0, 0.0]\n'
                        'direction = [0.0, 0.0, -1.0]\nforce_n = 30.0\nt_start = 1.5\nt_end = 1.9\n')
    rec = run_scenario(load_scenario(scenario))
    log, truth = root / "ur5e.parquet", root / "ur5e_truth.csv"
    pd.DataFrame(rec.columns).to_parquet(log)
    pd.DataFrame(rec.truth).to_csv(truth, index=False)
    return log, truth


def pushes_in_motion(model: RobotModel, q: np.ndarray, count: int, first_s: float, every_s: float) -> list:
    """``count`` pushes of 25-60 N for 0.3 s, one every ``every_s`` from ``first_s``, each on a link a push can
    reach in the pose ``q`` (N, n) at 1 kHz puts it in then; ids c1, c2, …"""
    import dataclasses

    from ftcollide.sim.simulate import exposed_contacts

    rng = np.random.default_rng(2)
    pushes = []
    for k in range(count):
        start = first_s + every_s * k
        found = exposed_contacts(model, q[int((start + 0.15) * 1000)], rng, 1, t0=start, spacing=0, duration=0.3,
                                 magnitudes=(25.0, 60.0))
        pushes += [dataclasses.replace(found[0], id=f"c{k + 1}")] if found else []
    return pushes
