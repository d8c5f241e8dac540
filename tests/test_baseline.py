"""Real sensors: a drifting bias, steps, payloads, noise-free logs, a wrong sign or mount (MuJoCo recordings)."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from conftest import AUBO_URDF, MODEL, ROOT
from typer.testing import CliRunner

from ftcollide.cli.main import app
from ftcollide.report.evaluate import evaluate, read_truth
from ftcollide.robot.load import load_model
from ftcollide.run import RunOptions, locate_input
from ftcollide.sim.campaigns import RATE_HZ, mesh_or_surface_contacts, payload_recording, sines_with_rests
from ftcollide.sim.simulate import Contact, SensorModel, simulate
from ftcollide.stages.baseline import BaselineOptions
from ftcollide.stages.compensate import compensate_log
from ftcollide.stages.locate import LocateOptions

pytestmark = pytest.mark.slow  # simulations, calibrations, subprocesses: `make check` leaves them out

NOISY = dict(bias=(2.0, -1.0, 8.0, 0.2, -0.1, 0.05), noise=(0.2,) * 3 + (0.02,) * 3,
             resolution=(0.05,) * 3 + (0.005,) * 3)
runner = CliRunner()



def moving_pushes(model, duration_s, n, sensor, seed=3, rests=()):
    """Joint sines (with rests) and n 0.3 s pushes of 20-80 N spread over the log."""
    t = np.arange(int(duration_s * RATE_HZ)) / RATE_HZ
    q, dq, ddq = sines_with_rests(model, t, rests, seed)
    rng = np.random.default_rng(seed)
    contacts = []
    for start in np.linspace(3.0, duration_s - 3.0, n):
        idx = np.searchsorted(t, [start, start + 0.15, start + 0.299])
        c = mesh_or_surface_contacts(model, q[idx], rng, start)
        if c is not None:
            contacts.append(Contact(f"c{len(contacts) + 1}", c.link, c.point_link, c.direction,
                                    float(rng.uniform(20, 80)), start, start + 0.3))
    return simulate(model, t, q, dq, ddq, contacts, sensor, rng, encoder_step=2 * np.pi / 2**19), contacts


def write(tmp_path, rec, name="log"):
    log, truth = tmp_path / f"{name}.parquet", tmp_path / f"{name}_truth.csv"
    pq.write_table(pa.table(rec.columns), log)
    pacsv.write_csv(pa.table({k: [r[k] for r in rec.truth] for k in rec.truth[0]}), truth)
    return log, truth


def run(model, log, truth, **baseline):
    report, *_ = locate_input(log, model, RunOptions(locate=LocateOptions(draws=0),
                                                     baseline=BaselineOptions(**baseline)))
    report = evaluate(report, read_truth(truth, model), model)
    return report, report["summary"]


@pytest.fixture(scope="module")
def drift_logs(model, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("drift")
    steady, _ = moving_pushes(model, 150.0, 16, SensorModel(**NOISY))
    # a warm-up of 4 N / 0.3 N·m, most of it within the log, and a slow wander
    drifting, _ = moving_pushes(model, 150.0, 16, SensorModel(**NOISY, warmup=(4.0, -3.0, 5.0, 0.3, -0.2, 0.1),
                                                               warmup_tau_s=60.0, wander=(0.15,) * 3 + (0.015,) * 3,
                                                               wander_tau_s=200.0))
    return write(tmp, steady, "steady"), write(tmp, drifting, "drifting")


def test_a_drifting_bias_is_tracked_so_every_push_is_found_and_located_as_well(model, drift_logs):
    (steady_log, steady_truth), (drift_log, drift_truth) = drift_logs
    _, reference = run(model, steady_log, steady_truth)
    report, drift = run(model, drift_log, drift_truth)
    assert drift["recall"] == 1.0 and drift["false_alarms"] == 0
    assert report["baseline"]["shifts"] == []  # a drift is followed, not mistaken for steps
    for stat in ("median", "p95"):
        assert drift["distance_error_m"][stat] <= 1.5 * reference["distance_error_m"][stat] + 5e-5
    tracked = np.array([e["baseline"] for e in report["events"]])
    assert np.ptp(tracked[:, 2]) > 2.0  # the events saw the drift (fz warmed up by 5 N)


def test_a_constant_bias_cannot_follow_the_drift(model, drift_logs):
    _, (drift_log, drift_truth) = drift_logs
    _, tracked = run(model, drift_log, drift_truth)
    _, constant = run(model, drift_log, drift_truth, mode="constant")
    assert constant["distance_error_m"]["p95"] > 3 * tracked["distance_error_m"]["p95"]


@pytest.mark.parametrize("rest_s", [8.0, 26.0], ids=["carried-soon", "held-at-rest-longer-than-a-contact"])
def test_a_payload_taken_up_is_one_record_with_its_mass_and_centre_then_compensated(model, tmp_path, rest_s):
    com = np.array([0.01, 0.02, 0.08])
    rec, contacts, part = payload_recording(model, 120.0, 2.0, com, 40.0, 10, seed=2, rest_s=rest_s)
    report, s = run(model, *write(tmp_path, rec))
    shifts = report["baseline"]["shifts"]
    assert [sh["kind"] for sh in shifts] == ["payload"] and shifts[0]["t_start"] == pytest.approx(40.0, abs=0.01)
    assert shifts[0]["link"] == part.link and shifts[0]["mass_kg"] == pytest.approx(2.0, rel=0.05)
    assert np.linalg.norm(np.array(shifts[0]["com_m"]) - com) <= 0.01
    assert s["false_alarms"] == 0 and s["recall"] == 1.0
    before = [e["distance_error"] for e in report["events"] if e["t_onset"] < 40.0]
    after = [e["distance_error"] for e in report["events"] if e["t_onset"] > 40.0]
    assert after and np.median(after) <= 1.5 * np.median(before) + 1e-4


def test_a_payload_put_down_is_recorded_with_a_negative_mass(model, tmp_path):
    rec, _, _ = payload_recording(model, 150.0, 2.0, (0.01, 0.02, 0.08), 40.0, 10, seed=2, t_place=100.0)
    report, s = run(model, *write(tmp_path, rec))
    masses = [sh["mass_kg"] for sh in report["baseline"]["shifts"]]
    assert len(masses) == 2 and masses[0] == pytest.approx(2.0, rel=0.05) and masses[1] == pytest.approx(-2.0, rel=0.05)
    assert abs(report["baseline"]["shifts"][1]["carried_kg"]) < 0.1
    assert s["false_alarms"] == 0 and s["recall"] == 1.0


def test_a_steady_step_is_a_baseline_shift_and_detection_goes_on(model, tmp_path):
    step = (3.0, -2.0, 0.0, 0.0, 0.2, 0.0)
    rec, contacts = moving_pushes(model, 80.0, 8, SensorModel(**NOISY, steps=((30.0, step),)), rests=((26.0, 44.0),))
    report, s = run(model, *write(tmp_path, rec))
    shifts = report["baseline"]["shifts"]
    assert [sh["kind"] for sh in shifts] == ["baseline-shift"]
    assert shifts[0]["t_start"] == pytest.approx(30.0, abs=0.01)
    np.testing.assert_allclose(shifts[0]["delta"], step, atol=0.1)
    assert s["false_alarms"] == 0 and s["recall"] == 1.0


def test_events_and_records_do_not_depend_on_the_chunking(model, tmp_path):
    rec, _, _ = payload_recording(model, 80.0, 2.0, (0.01, 0.02, 0.08), 30.0, 6, seed=4, rest_s=26.0)
    log, _ = write(tmp_path, rec)
    compensate_log(log, model, out=tmp_path / "residual.parquet")  # one residual, located in chunks of any size
    reports = [locate_input(tmp_path / "residual.parquet", model, RunOptions(locate=LocateOptions(draws=10)),
                            chunk_rows=rows)[0] for rows in (97, 997, 1 << 20)]
    assert len(reports[0]["baseline"]["shifts"]) == 1 and len(reports[0]["events"]) == 6
    assert reports[0]["events"] == reports[1]["events"] == reports[2]["events"]
    assert reports[0]["baseline"] == reports[1]["baseline"] == reports[2]["baseline"]


def test_a_noise_free_log_works_with_default_options(model, tmp_path):
    t = np.arange(int(60.0 * RATE_HZ)) / RATE_HZ
    rests = [(4 + 4.5 * k, 7 + 4.5 * k) for k in range(12)]
    q, dq, ddq = sines_with_rests(model, t, rests, seed=1, ramp_s=0.8)
    rng = np.random.default_rng(1)
    contacts = []
    for k, (a, _) in enumerate(rests):
        idx = np.searchsorted(t, [a + 1.0, a + 1.15, a + 1.299])
        c = mesh_or_surface_contacts(model, q[idx], rng, a + 1.0)
        if c is not None:
            contacts.append(Contact(f"c{k + 1}", c.link, c.point_link, c.direction, float(rng.uniform(20, 80)),
                                    a + 1.0, a + 1.3))
    rec = simulate(model, t, q, dq, ddq, contacts, SensorModel(), rng, with_ddq=True)
    report, s = run(model, *write(tmp_path, rec))
    assert len(contacts) >= 10 and s["recall"] == 1.0 and s["false_alarms"] == 0
    assert s["distance_error_m"]["max"] <= 5e-4
    assert s["latency_s"]["max"] <= 0.005 and s["latency_s"]["median"] >= -0.005
    assert "floored" in report["noise"]["source"]


def test_a_sensor_reporting_the_opposite_sign_is_an_error_with_the_hint(tmp_path):
    t = pq.read_table(ROOT / "samples" / "logs" / "demo.parquet")
    flipped = t
    for c in ("fx", "fy", "fz", "mx", "my", "mz"):
        flipped = flipped.set_column(t.column_names.index(c), c, pa.array(-t[c].to_numpy()))
    path = tmp_path / "flipped.parquet"
    pq.write_table(flipped, path)
    result = runner.invoke(app, ["run", str(path), "-m", str(MODEL), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and "pass --sensor-sign -1" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_a_model_without_a_mount_is_warned_of_and_the_offset_the_data_fit_is_named(tmp_path):
    result = runner.invoke(app, ["compensate", str(ROOT / "samples" / "logs" / "demo.parquet"), "-m", str(AUBO_URDF),
                                 "-o", str(tmp_path / "r.parquet")])
    assert result.exit_code == 0, result.stderr
    assert "states no sensor mount: S = B is assumed" in result.stderr
    line = next(ln for ln in result.stderr.splitlines() if "fits a sensor origin" in ln)
    z = float(line.split("z ")[1].split(" ±")[0])
    assert abs(z - (-25.5)) <= 5.0  # the demo's sensor sits 25.5 mm below B


def test_the_right_mount_gives_neither_warning():
    r = compensate_log(ROOT / "samples" / "logs" / "demo.parquet", load_model(MODEL))
    assert r.warnings == [] and abs(r.sensor_offset["offset_m"][2]) < 0.002


def test_an_event_at_a_payload_take_up_is_the_records_transient_not_a_collision():
    from ftcollide.stages.baseline import Shift, take_up_transients
    from ftcollide.stages.detect import Event

    record = Shift("payload", 30.0, 41.0, np.zeros(6), 2.0, np.zeros(3), "wrist3_Link", np.zeros(6))
    step = Shift("baseline-shift", 60.0, 71.0, np.ones(6))
    events = [Event(100, 120, 400, 10.0, 10.02, 10.3, 40.0),  # a push before
              Event(29_990, 30_010, 30_200, 29.99, 30.01, 30.2, 19.6),  # the part landing on the gripper
              Event(60_000, 60_010, 60_300, 60.0, 60.01, 60.3, 25.0)]  # at a baseline step: still an event
    assert take_up_transients([record, step], events) == [1]
    assert record.transients == [{"t_onset": 29.99, "t_end": 30.2, "peak_force_n": 19.6}]
    assert record.as_dict()["transients"] == record.transients
