"""The derivative filter tuned on the log, and the causal mode: past samples only, alarm times, any chunking."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import MODEL, ROOT
from simlog import moving_recording, write_log

from ftcollide.run import RunOptions, locate_input
from ftcollide.stages.compensate import CompensationOptions, compensate_log
from ftcollide.stages.derivatives import DerivativeOptions, savgol_derivatives, savgol_weights
from ftcollide.stages.detect import DetectionOptions, StreamingDetector, alarm_count, detect_events, noise_of
from ftcollide.stages.locate import LocateOptions

NOISE = np.array([0.2, 0.2, 0.2, 0.02, 0.02, 0.02])



@pytest.mark.parametrize(("W", "order", "pos"), [(201, 7, 100), (201, 7, 200), (51, 3, 50), (9, 2, 4), (451, 6, 450)])
def test_filter_weights_differentiate_every_polynomial_of_their_order_exactly(W, order, pos):
    x = (np.arange(W) - pos) * 1e-3
    for deriv in (1, 2):
        w = savgol_weights(W, order, deriv, pos, 1e-3)
        for k in range(order + 1):
            want = {1: k * 0.0 ** (k - 1) if k else 0.0, 2: k * (k - 1) * 0.0 ** (k - 2) if k > 1 else 0.0}[deriv]
            scale = (W * 1e-3) ** (k - deriv) if k >= deriv else 1.0
            assert abs(float(w @ x**k) - want) <= 1e-9 * max(1.0, scale)


def test_causal_derivatives_use_no_future_sample():
    rng = np.random.default_rng(0)
    t = np.arange(3000) * 1e-3
    q = np.cumsum(rng.normal(size=(2, 3000)), axis=1) * 1e-4
    changed = q.copy()
    changed[:, 2000:] += 0.3  # a different future from sample 2000 on
    options = DerivativeOptions(0.05, 4, causal=True)
    a = savgol_derivatives(t, q, options, axis=-1)
    b = savgol_derivatives(t, changed, options, axis=-1)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x[:, :2000], y[:, :2000])
        assert np.all(x[:, 2000:2010] != y[:, 2000:2010])
    centred = savgol_derivatives(t, changed, DerivativeOptions(0.05, 4), axis=-1)
    assert np.any(centred[0][:, 1980:2000] != a[0][:, 1980:2000])  # the centred fit looks ahead


def test_causal_fit_of_a_cubic_is_exact_from_the_first_sample():
    t = np.linspace(0.0, 1.0, 1001)
    q = 2 * t**3 - t**2 + 0.5 * t
    dq, ddq = savgol_derivatives(t, q[None], DerivativeOptions(0.03, 3, causal=True), axis=-1)
    np.testing.assert_allclose(dq[0], 6 * t**2 - 2 * t + 0.5, atol=1e-8)
    np.testing.assert_allclose(ddq[0], 12 * t - 2, atol=1e-5)


def test_the_alarm_is_the_sample_where_time_above_the_on_level_reaches_the_minimum_duration():
    t = np.arange(3000) * 1e-3
    residual = np.random.default_rng(1).normal(size=(6, 3000)) * NOISE[:, None]
    residual[0, 1500:1800] += np.linspace(0.0, 60.0, 300)  # a ramp: it crosses the on-level after a while
    options = DetectionOptions()
    detection = detect_events(t, residual, options)
    (event,) = detection.events
    fnorm = np.linalg.norm(residual[:3], axis=0)
    above = np.flatnonzero(fnorm > detection.on_n)
    need = alarm_count(options, 1e-3)
    assert need == 5
    assert event.alarm == above[need - 1]
    assert event.t_alarm == t[above[need - 1]]
    assert event.onset < above[0] < event.alarm  # the onset is refined back; the alarm is not
    stream = StreamingDetector(options, noise_of(options, t, residual, "test"), 1e-3)
    events = []
    for lo in range(0, 3000, 7):  # fed 7 samples at a time: the same alarm
        events += stream.feed(t[lo:lo + 7], residual[:, lo:lo + 7])
    events += stream.finish()
    assert [(e.alarm, e.t_alarm, e.onset) for e in events] == [(event.alarm, event.t_alarm, event.onset)]


@pytest.fixture(scope="module")
def moving_log(model, tmp_path_factory):
    """A MuJoCo recording of pushes during motion, q only (the derivatives come from the filter)."""
    tmp = tmp_path_factory.mktemp("causal")
    rec, contacts = moving_recording(model, seed=31, duration_s=16.0, n_contacts=6)
    columns = {k: v for k, v in rec.columns.items() if not k.startswith("dq")}
    return write_log(tmp / "log.parquet", columns), rec, contacts


CAUSAL = CompensationOptions(derivatives=DerivativeOptions(causal=True))


def _events(report):
    keys = ("t_onset", "t_peak", "t_end", "t_alarm", "peak_force", "point", "link", "force")
    return [{k: e[k] for k in keys} for e in report["events"]]


@pytest.mark.slow
def test_causal_events_are_identical_for_any_chunking(model, moving_log):
    log, rec, contacts = moving_log
    runs = [locate_input(log, model, RunOptions(locate=LocateOptions(draws=0), compensation=CAUSAL),
                         chunk_rows=rows)[0] for rows in (97, 1000, 1 << 20)]
    assert len(runs[0]["events"]) == len(contacts)
    assert all("t_alarm" in e for e in runs[0]["events"])
    assert _events(runs[1]) == _events(runs[0])
    assert _events(runs[2]) == _events(runs[0])
    assert runs[0]["derivatives"] == runs[2]["derivatives"]


@pytest.mark.parametrize("causal", [False, True], ids=["tuned", "causal"])
def test_compensation_gives_the_same_bits_for_any_chunking(model, moving_log, causal):
    log, *_ = moving_log
    options = CompensationOptions(derivatives=DerivativeOptions(causal=causal))
    runs = [compensate_log(log, model, options, keep=True, chunk_rows=rows) for rows in (97, 1000, 1 << 20)]
    assert runs[0].derivatives["source"] == "tuned"
    for run in runs[1:]:
        assert run.derivatives == runs[0].derivatives
        for key, values in runs[0].residual.items():
            np.testing.assert_array_equal(run.residual[key], values)


def test_causal_alarms_come_within_a_few_samples_of_the_contact_and_never_before_it(model, moving_log):
    from ftcollide.report.evaluate import Truth, evaluate

    log, rec, contacts = moving_log
    report, *_ = locate_input(log, model, RunOptions(locate=LocateOptions(draws=0), compensation=CAUSAL))
    report = evaluate(report, Truth(rec.truth, "truth"), model)
    summary = report["summary"]
    assert summary["causal"] is True
    assert summary["recall"] == 1.0
    latency = [e["alarm_latency_s"] for e in report["events"]]
    assert min(latency) >= 0.0  # a causal alarm cannot precede the contact
    assert summary["alarm_latency_s"]["max"] <= 0.025
    assert summary["alarm_latency_s"]["median"] == pytest.approx(np.median(latency))
    offline, *_ = locate_input(log, model, RunOptions(locate=LocateOptions(draws=0)))
    assert all("t_alarm" not in e for e in offline["events"])
    assert evaluate(offline, Truth(rec.truth, "truth"), model)["summary"]["alarm_latency_s"]["median"] is None


@pytest.mark.slow
def test_the_tuned_filter_is_recorded_in_the_residual_table_and_the_reports(model, moving_log, tmp_path):
    from ftcollide.run import run_pipeline

    log, rec, _ = moving_log
    result = compensate_log(log, model, out=tmp_path / "residual.parquet")
    record = json.loads(pq.ParquetFile(tmp_path / "residual.parquet").schema_arrow.metadata[b"collide.derivatives"])
    assert record == result.derivatives
    assert record["source"] == "tuned" and record["causal"] is False
    assert record["candidates"][0]["window_s"] == record["window_s"]
    run = run_pipeline(log, model, tmp_path / "run")
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    events = json.loads((tmp_path / "run" / "events.json").read_text())
    assert summary["derivatives"] == events["derivatives"] == run.compensation.derivatives
    assert "tuned on" in (tmp_path / "run" / "report.md").read_text()
    located_from_table, *_ = locate_input(tmp_path / "residual.parquet", model, RunOptions())
    assert located_from_table["derivatives"] == record


def test_the_candidates_tried_on_two_threads_score_as_on_one(model, moving_log, monkeypatch):
    from ftcollide.io.logs import LogReader
    from ftcollide.stages import tuning

    log, *_ = moving_log
    with LogReader(log, model) as reader:
        _, stretch, _scanned = tuning.motion_stretch(iter(reader))
    options = DerivativeOptions()
    calls = []
    spread = tuning._on_both_cores
    monkeypatch.setattr(tuning, "_on_both_cores", lambda fn, items: calls.append(len(items)) or spread(fn, items))
    both = tuning.tune_derivatives(model, stretch, options)
    monkeypatch.setattr(tuning, "_on_both_cores", lambda fn, items: [fn(x) for x in items])
    one = tuning.tune_derivatives(model, stretch, options)
    assert calls and calls[0] > 2  # the candidates did go through the two-thread loop
    assert both.source == "tuned" and both == one  # scores to the last bit, and the choice


def test_a_given_window_is_used_as_given_and_a_logged_velocity_needs_no_filter(model, moving_log, tmp_path):
    log, rec, _ = moving_log
    given = compensate_log(log, model, CompensationOptions(derivatives=DerivativeOptions(0.07, 4)))
    assert (given.derivatives["window_s"], given.derivatives["order"], given.derivatives["source"]) == \
        (0.07, 4, "given")
    columns = dict(rec.columns)
    columns |= {f"ddq{k + 1}": np.zeros_like(columns["t"]) for k in range(model.n_joints)}
    logged = compensate_log(write_log(tmp_path / "logged.parquet", columns), model)
    assert logged.derivatives["source"] == "logged"


@pytest.mark.slow
def test_tuning_on_heavy_fast_motion_brings_the_residual_to_the_sensor_noise(model, tmp_path):
    """An arm 2.4x heavier than its URDF, moved fast: the fixed 50 ms filter leaves 2-4x the noise."""
    from simlog import heavy_fast_recording

    real, rec = heavy_fast_recording(model, encoder_step=2 * np.pi / 2**19)
    log = write_log(tmp_path / "heavy.parquet", rec.columns)

    def worst(options):
        r = compensate_log(log, real, CompensationOptions(derivatives=options), keep=True).residual
        moving = r["t"] > 2.0
        return max(np.std(r[c][moving]) / s for c, s in zip(("fx", "fy", "fz", "mx", "my", "mz"), NOISE,
                                                            strict=True))

    assert worst(DerivativeOptions(0.05, 3)) > 2.0
    assert worst(DerivativeOptions()) <= 1.5


def test_a_window_that_is_neither_seconds_nor_auto_is_refused_in_one_line(tmp_path):
    from typer.testing import CliRunner

    from ftcollide.cli.main import app

    result = CliRunner().invoke(app, ["compensate", str(ROOT / "samples/logs/demo.parquet"), "-m", str(MODEL),
                                      "-o", str(tmp_path / "r.parquet"), "--deriv-window", "fast"])
    assert result.exit_code == 2
    assert "--deriv-window" in result.output and "auto" in result.output
    assert not (tmp_path / "r.parquet").exists()
