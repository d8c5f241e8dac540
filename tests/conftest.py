"""Shared fixtures: the bundled models and logs, a deliberately awkward test robot, random states."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ftcollide.robot.load import load_model
from ftcollide.robot.model import RobotModel, SensorMount
from ftcollide.robot.urdf import load_urdf

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
AUBO_URDF = ROOT / "samples" / "models" / "aubo_i5.urdf"
MODEL = ROOT / "samples" / "models" / "aubo_i5.toml"  # the AUBO-i5 with its sensor 25.5 mm below B, as recorded
DEMO = ROOT / "samples" / "logs" / "demo.parquet"
DEMO_TRUTH = ROOT / "samples" / "logs" / "demo_truth.csv"
BRANCHY_URDF = DATA / "branchy.urdf"
ROBOTS = ROOT / "samples" / "robots"
UR5E_URDF = ROBOTS / "ur5e" / "ur_description" / "urdf" / "ur5e.urdf"
PANDA_URDF = ROBOTS / "panda" / "example-robot-data" / "robots" / "panda_description" / "urdf" / "panda.urdf"


@pytest.fixture(scope="session")
def aubo() -> RobotModel:
    return load_urdf(AUBO_URDF)


@pytest.fixture(scope="session")
def model() -> RobotModel:
    """The bundled AUBO-i5 model file (`MODEL`): the URDF with its sensor mount."""
    return load_model(MODEL)


@pytest.fixture(scope="session")
def branchy() -> RobotModel:
    return load_urdf(BRANCHY_URDF)


@pytest.fixture(scope="session")
def offset_sensor() -> SensorMount:
    """A sensor mounted off the base origin and tilted, so frame mistakes show."""
    return SensorMount.from_pose([0.012, -0.021, -0.0255], [0.05, -0.08, 0.7])


def random_states(model: RobotModel, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    k = model.n_joints
    q = rng.uniform(-3.0, 3.0, (n, k))
    for i, j in enumerate(model.joints):
        if j.is_prismatic:
            q[:, i] = rng.uniform(-0.2, 0.2, n)
    return q, rng.uniform(-2.5, 2.5, (n, k)), rng.uniform(-8.0, 8.0, (n, k))


def write_table(table, path: Path) -> Path:
    """A pyarrow table written as the log its suffix names (``.parquet`` or ``.csv``)."""
    if path.suffix == ".csv":
        import pyarrow.csv as pacsv

        pacsv.write_csv(table, path)
    else:
        import pyarrow.parquet as pq

        pq.write_table(table, path)
    return path


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """Largest deviation relative to the largest magnitude of the reference, per sample."""
    scale = np.maximum(np.abs(b).max(axis=-1, keepdims=True), 1e-12)
    return float((np.abs(a - b) / scale).max())


# The modules whose tests take longest (a minute or more of one worker: a group that must stay on one, or a
# single long test) are handed out first, so that the suite does not end with one worker running them alone.
LONG_FIRST = ("test_tables.py", "test_help_examples.py", "test_cell.py", "test_identify.py", "test_viewers.py",
              "test_batch.py", "test_report_browser.py", "test_live.py", "test_live_view.py", "test_baseline.py",
              "test_faults.py", "test_mount.py", "test_overlap.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: k for k, name in enumerate(LONG_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONG_FIRST)))  # (stable: the others keep their order)
