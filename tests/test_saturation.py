"""The sensor's range, as a user states it: an event during which a channel sat there is flagged saturated.

A sensor clips in its gauges and then scales and quantizes its counts, so a clipped channel reads a step
below its range (249.99 for 250 N in steps of 0.03 N), never the range itself. The recordings here are
MuJoCo's, through that sensor model; `make bench` runs the same on a 20-minute cabled cell, commissioned by
`collide calibrate` first.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest
from conftest import MODEL
from simlog import SensorModel, exposed_contacts, simulate, write_log
from typer.testing import CliRunner

from ftcollide.cli.main import app
from ftcollide.robot.load import load_model
from ftcollide.stages.compensate.checks import SaturationTracker

pytestmark = pytest.mark.slow  # a simulation and three runs

RATE = 1000.0
STEP = (0.03, 0.03, 0.03, 0.003, 0.003, 0.003)  # N, N·m: the sensor's resolution (0.03 N does not divide a range)


@pytest.fixture(scope="module")
def clipping(tmp_path_factory, model):
    """18 s of slow motion: six pushes of 20-50 N and three
    impacts of 180-260 N in 50 ms; the sensor reads at most 100 N on fx and fy, 220 N on fz (the arm's weight
    and 120 N) and 100 N·m (the arm's own moments reach 27 N·m, a push adds 30 at most)."""
    from ftcollide.sim.campaigns import joint_sines

    root = tmp_path_factory.mktemp("clipping")
    t = np.arange(int(18.0 * RATE)) / RATE
    q, dq, ddq = joint_sines(model, t, seed=5, amplitude=0.3)
    rng = np.random.default_rng(4)
    contacts = []
    for k in range(9):
        start = 1.5 + 1.8 * k
        hard = k % 3 == 1
        found = exposed_contacts(model, q[int((start + 0.1) * RATE)], rng, 1, t0=start, spacing=0,
                                 duration=0.05 if hard else 0.3, magnitudes=(180.0, 260.0) if hard else (20.0, 50.0))
        if found:
            contacts.append(dataclasses.replace(found[0], id=f"c{k + 1}", profile="half-sine" if hard else "step"))
    full_scale = (100.0, 100.0, 220.0, 100.0, 100.0, 100.0)
    sensor = SensorModel(bias=(2.0, -1.0, 8.0, 0.2, -0.1, 0.05), noise=(0.2,) * 3 + (0.02,) * 3, resolution=STEP,
                         full_scale=full_scale)
    rec = simulate(model, t, q, dq, ddq, contacts, sensor, np.random.default_rng(3), encoder_step=2 * np.pi / 2**19,
                   with_dq=False)
    log = write_log(root / "clipping.parquet", rec.columns)
    truth = root / "truth.csv"
    pd.DataFrame(rec.truth).to_csv(truth, index=False)
    reading = np.stack([rec.columns[c] for c in ("fx", "fy", "fz", "mx", "my", "mz")])
    clipped = set()
    for c in contacts:
        span = slice(int(c.t_start * RATE), int(c.t_end * RATE) + 20)
        if np.any(np.abs(reading[:, span]) >= np.asarray(full_scale)[:, None] - np.asarray(STEP)[:, None]):
            clipped.add(c.id)
    return log, truth, full_scale, clipped, reading


def test_the_recording_clips_a_step_below_the_range_and_only_its_impacts(clipping):
    _log, _truth, full_scale, clipped, reading = clipping
    assert clipped == {"c2", "c5", "c8"}
    top = np.abs(reading).max(axis=1)
    at_range = top >= np.asarray(full_scale) - np.asarray(STEP)
    assert at_range.any() and not np.any(top[at_range] == np.asarray(full_scale)[at_range])  # never the range itself


def test_every_clipped_event_is_flagged_saturated_and_no_other(clipping, tmp_path):
    log, truth, full_scale, clipped, _reading = clipping
    out = tmp_path / "run"
    six = [f"{v:g}" for v in full_scale]
    result = CliRunner().invoke(app, ["run", str(log), "-m", str(MODEL), "--truth", str(truth), "--out", str(out),
                                      "--sensor-range", *six, "--no-mcap", "--draws", "0"])
    assert result.exit_code == 0, result.stderr
    events = json.loads((out / "events.json").read_text())["events"]
    flagged = {e["truth_id"] for e in events if e["saturated"]}
    assert flagged == clipped
    assert all(e["truth_id"] in clipped for e in events if e["saturated"])  # no false alarm flagged either
    for e in events:
        if e["saturated"]:
            assert e["saturation"]["axes"] and 0 < e["saturation"]["duration_s"] <= 0.05 * len(e["saturation"]["axes"])


def test_the_short_form_states_one_force_and_one_moment_limit():
    result = CliRunner().invoke(app, ["model", "-m", str(MODEL), "--sensor-range", "250", "30", "--json"])
    assert result.exit_code == 0, result.stderr
    assert json.loads(result.stdout)["sensor"]["range"] == [250.0, 250.0, 250.0, 30.0, 30.0, 30.0]


def test_compensate_and_calibrate_take_the_range_and_calibrate_writes_it_with_the_mode(clipping, tmp_path):
    log, _truth, full_scale, _clipped, _reading = clipping
    six = [f"{v:g}" for v in full_scale]
    result = CliRunner().invoke(app, ["compensate", str(log), "-m", str(MODEL), "-o", str(tmp_path / "r.parquet"),
                                      "--sensor-range", *six, "--json"])
    assert result.exit_code == 0, result.stderr
    moded = tmp_path / "moded.toml"
    text = MODEL.read_text(encoding="utf-8").replace('urdf = "aubo_i5.urdf"', f'urdf = "{MODEL.with_suffix(".urdf")}"')
    moded.write_text(text.replace("sign = 1", "sign = 1\nmode = {frequency_hz = 18.0, damping = 0.05}"))
    out = tmp_path / "calibrated.toml"
    result = CliRunner().invoke(app, ["calibrate", str(log), "-m", str(moded), "-o", str(out), "--sensor-range",
                                      *six, "--stride", "4"])
    assert result.exit_code == 0, result.stderr
    written = load_model(out)
    assert written.sensor.range == tuple(full_scale)
    assert written.sensor.mode is not None and (written.sensor.mode.frequency_hz, written.sensor.mode.damping) == \
        (18.0, 0.05)


def test_a_range_that_is_not_six_or_two_positive_limits_is_one_line_naming_the_flag(tmp_path):
    result = CliRunner().invoke(app, ["run", "samples/logs/demo.parquet", "-m", str(MODEL), "--out", str(tmp_path),
                                      "--sensor-range", "100", "-30"])
    assert result.exit_code == 2
    assert "--sensor-range" in result.stderr and "positive" in result.stderr


@pytest.mark.parametrize("top, flagged", [(250.0, True), (249.99, True), (249.8, True), (249.0, False)])
def test_a_channel_within_a_step_or_a_thousandth_of_its_range_is_at_it(top, flagged):
    t = np.arange(2000) / 1000.0
    reading = np.zeros((6, t.size))
    reading[0] = np.round(np.where((t > 1.0) & (t < 1.05), top, 10.0 * np.sin(t)) / 0.03) * 0.03
    tracker = SaturationTracker((250.0, 250.0, 250.0, 25.0, 25.0, 25.0))
    tracker.add(t, reading)
    runs = tracker.intervals()
    assert bool(runs) is flagged
    if flagged:
        assert runs[0][0] == 0 and runs[0][1] == pytest.approx(1.001) and runs[0][2] == pytest.approx(1.049)
