"""A short log is compensated in plain numpy, without loading numba: the same results, and the same guarantees."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import DEMO, MODEL, write_table

from ftcollide.stages.compensate import CompensationOptions, compensate_log
from ftcollide.stages.derivatives import DerivativeOptions, savgol_weights
from ftcollide.stages.options import COMPILED_MIN_SAMPLES

AXES = ("fx", "fy", "fz", "mx", "my", "mz")


def test_the_backend_follows_the_log_s_length_and_what_the_process_has_loaded(monkeypatch):
    import numba  # noqa: F401  (loaded: compiled at any length)

    auto = CompensationOptions()
    assert auto.for_log(10).backend == "auto"
    monkeypatch.delitem(sys.modules, "numba")  # as in a fresh process
    assert auto.for_log(COMPILED_MIN_SAMPLES - 1).backend == "numpy"
    assert auto.for_log(COMPILED_MIN_SAMPLES).backend == "auto"
    assert auto.for_log(None).backend == "auto"  # a stream of unknown length: compiled
    assert CompensationOptions(backend="numba").for_log(10).backend == "numba"
    assert not CompensationOptions(backend="numpy").compiled


@pytest.mark.parametrize("kind", ["parquet", "csv", "mcap"])
def test_a_short_log_is_compensated_without_loading_numba_or_scipy(tmp_path, kind):
    """A short log's compensation imports neither numba nor scipy (an MCAP recording's joints are put on the
    wrench's stamps by the numpy spline)."""
    if kind == "mcap":
        log = DEMO.with_suffix(".mcap")
    else:
        log = write_table(pq.read_table(DEMO).slice(0, 3000), tmp_path / f"log.{kind}")
    code = ("import sys; from ftcollide.robot.load import load_model; "
            "from ftcollide.stages.compensate import compensate_log; "
            f"compensate_log({str(log)!r}, load_model({str(MODEL)!r}), out={str(tmp_path / 'r.parquet')!r}); "
            "print(sorted(m for m in ('numba', 'llvmlite', 'scipy') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
    assert pq.read_metadata(tmp_path / "r.parquet").num_rows == (3000 if kind != "mcap" else 9997)


def test_numpy_and_compiled_compensation_agree_on_the_same_log(model, tmp_path):
    """The filter's sums round differently (no fused multiply-add in numpy); nothing else differs."""
    pq.write_table(pq.read_table(DEMO).slice(0, 6000), tmp_path / "log.parquet")
    fixed = DerivativeOptions(0.3, 7)  # 301 taps of order 7: the FFT blocks too, by numpy's transform and scipy's
    runs = {b: compensate_log(tmp_path / "log.parquet", model, CompensationOptions(derivatives=fixed, backend=b),
                              keep=True) for b in ("numpy", "numba")}
    a, b = runs["numpy"], runs["numba"]
    np.testing.assert_allclose(a.bias, b.bias, rtol=0, atol=1e-12)
    for axis in AXES:
        x, y = np.asarray(a.residual[axis]), np.asarray(b.residual[axis])
        assert not np.array_equal(x, y) or axis == "fz"  # two implementations, truly
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.stats.rms, b.stats.rms, rtol=1e-12)


def test_the_numpy_passes_have_the_compiled_passes_bits():
    from ftcollide.stages.compensate import sums, sums_numpy

    rng = np.random.default_rng(5)
    n = 4001
    grav, iner = rng.normal(0, 20, (6, n)), rng.normal(0, 2, (6, n))
    reading = grav + iner + rng.normal(0, 1, (6, n)) * np.r_[[3.0] * 3, [0.3] * 3][:, None]
    reading[:, 100:140] += 30.0  # a contact: outside the gates
    reading[2, 7] = np.nan  # outside every gate, as the loop decides it
    bias = rng.normal(0, 1, 6)
    for flags in ((True, True, True), (False, True, True), (True, False, True), (True, True, False)):
        out = {}
        for name, module in (("numba", sums), ("numpy", sums_numpy)):
            residual = reading.copy()
            sumsq, peak = np.full((4, 6), 0.5), np.full((4, 6), 1.0)
            module.subtract_stages(residual, bias, grav, iner, *flags, sumsq, peak)
            offset = np.zeros(14)
            module.offset_sums(grav, iner, residual, np.array([1.0, -2.0, 80.0]), 3, 8, 9.0, offset)
            scale = np.full((6, 2, 6), 0.25)
            module.scale_sums(grav, iner, residual, 5, 8, np.array([3.0, 3.0, 3.0, 0.3, 0.3, 0.3]), scale)
            out[name] = (residual, sumsq, peak, offset, scale)
        for x, y in zip(out["numpy"], out["numba"], strict=True):
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize(("W", "pos"), [(51, 25), (301, 150), (41, 40)])
def test_the_numpy_filter_sums_agree_with_the_compiled_ones(W, pos):
    from ftcollide.stages import fir, fir_numpy
    from ftcollide.stages.derivatives import savgol_matrix

    rng = np.random.default_rng(W)
    q = rng.standard_normal((6, 3000)).cumsum(axis=1) * 1e-3 + 1.0
    c1, c2 = savgol_weights(W, 4, 1, pos, 1e-3), savgol_weights(W, 4, 2, pos, 1e-3)
    results = []
    for module in (fir, fir_numpy):
        d1, d2 = np.full_like(q, np.nan), np.full_like(q, np.nan)
        module.correlate_two_range(q, c1, c2, pos, d1, d2, pos + 7, q.shape[1] - (W - 1 - pos) - 9)
        ends = np.zeros((6, pos + 1))
        module.weigh_windows(np.ascontiguousarray(q[:, :W]), savgol_matrix(W, 4, 1, 0, pos + 1, 1e-3), ends, 0)
        results.append((d1, d2, ends))
    for x, y in zip(*results, strict=True):
        assert np.array_equal(np.isnan(x), np.isnan(y))  # the same outputs written, no others
        scale = np.nanmax(np.abs(y))
        assert np.nanmax(np.abs(x - y)) <= 1e-12 * scale
    points = np.sort(rng.choice(np.arange(pos, 3000 - W + pos), 40, replace=False)).astype(np.int64)
    d1, d2 = np.empty((6, 40)), np.empty((6, 40))
    fir.correlate_at(fir.sample_major(q), 6, c1, c2, pos, points, d1, d2)
    e1, e2 = fir_numpy.correlate_at(q, np.stack([c1, c1]), np.stack([c2, c2]), pos, points)
    for e, d in ((e1, d1), (e2, d2)):
        assert e.shape == (2, 6, 40)
        np.testing.assert_allclose(e[1], d, rtol=0, atol=1e-12 * np.abs(d).max())


def test_the_tuning_s_model_forms_give_the_model_s_wrench(model):
    """Inertia is linear in q̈ and quadratic in q̇: the forms evaluated once per pose give the wrench at any
    rates, as evaluating the model there does."""
    from conftest import random_states

    from ftcollide.stages.compensate import predict
    from ftcollide.stages.tuning import _inertia, _wrench_forms

    q, dq, ddq = (x.T.copy() for x in random_states(model, 40, seed=8))
    grav, A, Q = _wrench_forms(model, q)
    g, i = predict(model, q, dq, ddq, CompensationOptions(backend="numpy"))
    scale = np.abs(g + i).max()
    np.testing.assert_allclose(grav + _inertia(A, Q, dq, ddq), g + i, rtol=0, atol=1e-12 * scale)


def test_the_tuning_chooses_alike_with_either_implementation(model):
    from ftcollide.io.logs import LogReader
    from ftcollide.stages.tuning import motion_stretch, tune_derivatives

    with LogReader(DEMO, model) as reader:
        _, stretch, _scanned = motion_stretch(reader)
    stretch["wrench"] = stretch["wrench"] * float(model.sensor.sign)
    chosen = {c: tune_derivatives(model, stretch, DerivativeOptions(None, None), compiled=c) for c in (True, False)}
    assert chosen[True].options == chosen[False].options  # on 300 of the stretch's samples, against 2,000
    assert chosen[True].options.order == 6  # equal to 7 here (dq is logged): the lower order is kept


def test_mcap_records_framed_in_python_are_those_numba_frames():
    from ftcollide.io.mcap_records import decompress, definition_records, frame, top_level

    path = DEMO.with_suffix(".mcap")
    data = path.read_bytes()
    chunks = [r[1] for r in top_level(data)[0] if r[0] == "chunk"]
    assert chunks
    for chunk in chunks:
        buf = np.frombuffer(decompress(chunk, data[chunk.start:chunk.end], str(path)), dtype=np.uint8)
        for want in (np.array([0, 1, 2, 3], dtype=np.int64), np.array([1], dtype=np.int64)):
            plain, compiled = frame(buf, want, compiled=False), frame(buf, want, compiled=True)
            assert plain[0].size > 0
            for x, y in zip(plain, compiled, strict=True):
                np.testing.assert_array_equal(x, y)
                assert x.dtype == np.int64
        assert [list(v) for v in definition_records(buf, compiled=False)] == \
            [list(v) for v in definition_records(buf, compiled=True)]
