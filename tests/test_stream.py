"""Streaming detection and localization: any chunking gives exactly the whole-log events."""

from __future__ import annotations

import numpy as np
import pytest
from simlog import moving_recording, write_log

from ftcollide.io.logs import read_log
from ftcollide.io.source import open_input
from ftcollide.run import RunOptions, locate_input
from ftcollide.stages.baseline import BaselineOptions
from ftcollide.stages.compensate import compensate_log
from ftcollide.stages.detect import (
    DetectionOptions,
    StreamingDetector,
    detect_events,
    noise_floor,
    noise_of,
    sample_period,
)
from ftcollide.stages.events import build_report, mark_saturation
from ftcollide.stages.locate import LocateOptions, locate_events
from ftcollide.stages.stream import Timeline


@pytest.fixture(scope="module")
def residual(model, tmp_path_factory):
    """A MuJoCo recording with pushes (some merged by the gap rule), compensated once."""
    tmp = tmp_path_factory.mktemp("stream")
    rec, contacts = moving_recording(model, seed=21, duration_s=14.0, n_contacts=6)
    log = write_log(tmp / "log.parquet", rec.columns)
    compensate_log(log, model, out=tmp / "residual.parquet")
    return tmp / "residual.parquet", len(contacts)


def whole_log_report(model, path, detect, locate):
    chunk = read_log(path, model)
    detection = detect_events(chunk.t, chunk.wrench, detect,
                              floor=noise_floor(model.total_mass * np.linalg.norm(model.gravity)))
    located = locate_events(model, chunk.t, chunk.q, chunk.wrench, detection, locate)
    for loc in located:  # a constant baseline: the bias of the start throughout
        loc.baseline = np.zeros(6)
    timeline = Timeline()
    timeline.add(chunk.t, chunk.wrench)
    report = build_report(model, timeline, detection, located, {"input": str(path), "model": model.source,
                                                                 "kind": "residual"}, detect, locate,
                          open_input(path).residual.bias, open_input(path).residual.derivatives)
    mark_saturation(report, None)  # a residual table holds no raw reading: not known
    return report


@pytest.mark.slow
@pytest.mark.parametrize("rows", [97, 1000, 4099, 1 << 20])
def test_any_chunk_size_gives_the_whole_log_events(model, residual, rows):
    path, n_contacts = residual
    detect, locate = DetectionOptions(), LocateOptions(draws=20)
    reference = whole_log_report(model, path, detect, locate)
    assert len(reference["events"]) >= n_contacts - 1
    streamed, *_ = locate_input(path, model, RunOptions(detection=detect, locate=locate,
                                                        baseline=BaselineOptions("constant")), chunk_rows=rows)
    assert streamed["events"] == reference["events"]  # bit for bit, Monte Carlo draws included
    assert streamed["summary"].pop("model_fit")["fits"]  # (measured by the stream only)
    assert streamed["noise"] == reference["noise"] and streamed["summary"] == reference["summary"]


def test_a_tracked_baseline_gives_the_same_events_for_any_chunking(model, residual):
    path, _ = residual
    detect, locate = DetectionOptions(), LocateOptions(draws=20)
    reports = [locate_input(path, model, RunOptions(detection=detect, locate=locate),
                            chunk_rows=rows)[0] for rows in (97, 1000, 1 << 20)]
    assert reports[0]["baseline"]["mode"] == "track" and len(reports[0]["events"]) >= 5
    assert reports[0]["events"] == reports[1]["events"] == reports[2]["events"]
    assert reports[0]["baseline"] == reports[1]["baseline"] == reports[2]["baseline"]


def test_the_streaming_detector_matches_on_runs_merged_across_chunk_borders():
    """Synthetic |f|: bursts shorter than the merge gap apart, a burst too short to count, chunks of 7."""
    rng = np.random.default_rng(3)
    t = np.arange(6000) / 1000.0
    f = np.abs(rng.normal(0, 0.1, t.size))
    for a, b, level in ((1000, 1100, 5.0), (1120, 1300, 9.0), (2000, 2003, 9.0), (3000, 3500, 2.5),
                        (3520, 3530, 7.0), (5990, 6000, 8.0)):
        f[a:b] = level + rng.normal(0, 0.05, b - a)
    residual = np.vstack([f, np.zeros((5, t.size))])
    options = DetectionOptions(threshold_n=3.0, threshold_off_n=2.0, min_duration_s=0.005)
    noise = noise_of(options, t, residual, "x")
    whole = detect_events(t, residual, options, noise)
    det = StreamingDetector(options, noise, sample_period(t))
    events = []
    for lo in range(0, t.size, 7):
        events += det.feed(t[lo:lo + 7], residual[:, lo:lo + 7])
    events += det.finish()
    assert events == whole.events and len(events) == 3  # the 3-sample burst is too short


def test_the_timeline_does_not_depend_on_the_chunking():
    t = np.arange(200_000) / 1000.0
    w = np.random.default_rng(1).normal(size=(6, t.size))
    a, b = Timeline(capacity=500), Timeline(capacity=500)
    a.add(t, w)
    for lo in range(0, t.size, 3331):
        b.add(t[lo:lo + 3331], w[:, lo:lo + 3331])
    for x, y in zip(a.series(), b.series(), strict=True):
        np.testing.assert_array_equal(x, y)
    assert a.series()[0].size <= 1000
    assert a.series()[1].max() == np.sqrt((w[:3] ** 2).sum(axis=0)).max()


def test_an_event_in_the_first_hold_time_of_the_log_is_located_for_any_chunking(model, tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    rng = np.random.default_rng(5)
    n = 8000
    t = np.arange(n) * 1e-3
    w = rng.normal(size=(6, n)) * np.array([0.2, 0.2, 0.2, 0.02, 0.02, 0.02])[:, None]
    for a, b in ((120, 240), (4000, 4200)):  # the first within the hold time after the log's start
        w[0, a:b] += 30.0
        w[4, a:b] += 30.0 * 0.4
    cols = {"t": t} | {f"q{k + 1}": np.full(n, 0.3) for k in range(model.n_joints)}
    cols |= {c: w[i] for i, c in enumerate(("fx", "fy", "fz", "mx", "my", "mz"))}
    cols |= {f"bias_{c}": np.zeros(n) for c in ("fx", "fy", "fz", "mx", "my", "mz")}
    path = tmp_path / "residual.parquet"
    pq.write_table(pa.table(cols), path)
    detect = DetectionOptions(noise=(0.2, 0.2, 0.2, 0.02, 0.02, 0.02))  # known: the first window is not quiet
    reports = [locate_input(path, model, RunOptions(detection=detect, locate=LocateOptions(draws=0)),
                            chunk_rows=rows)[0]
               for rows in (97, 1000, 1 << 20)]
    assert len(reports[0]["events"]) == 2
    for event in reports[0]["events"]:  # located on its own samples: the pushes' force, the first's included
        np.testing.assert_allclose(event["force"], [30.0, 0.0, 0.0], atol=0.5)
    assert reports[0]["events"] == reports[1]["events"] == reports[2]["events"]
