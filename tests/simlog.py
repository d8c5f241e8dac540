"""Small simulated logs for tests: MuJoCo computes the sensor reading, not our model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from ftcollide.robot.model import RobotModel, SensorMount
from ftcollide.sim.simulate import SensorModel, exposed_contacts, first_material_along, simulate, sine_motion  # noqa: F401  (re-exported)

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
