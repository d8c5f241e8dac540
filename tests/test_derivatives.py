"""Savitzky–Golay derivatives on analytic trajectories, uniform and jittered sampling."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ftcollide.stages.derivatives import DerivativeOptions, savgol_derivatives


def analytic(t):
    w = np.array([2.0, 5.0, 9.0])
    q = np.sin(np.outer(t, w)) + 0.1 * t[:, None] ** 3
    dq = w * np.cos(np.outer(t, w)) + 0.3 * t[:, None] ** 2
    ddq = -(w**2) * np.sin(np.outer(t, w)) + 0.6 * t[:, None]
    return q, dq, ddq


@pytest.mark.parametrize("jitter", [0.0, 0.3], ids=["uniform", "jittered"])
def test_derivatives_of_smooth_motion_are_accurate_at_1khz(jitter):
    rng = np.random.default_rng(0)
    t = np.arange(3000) * 1e-3 + rng.uniform(-jitter, jitter, 3000) * 1e-3
    t.sort()
    q, dq, ddq = analytic(t)
    est_dq, est_ddq = savgol_derivatives(t, q, DerivativeOptions(window_s=0.025, order=3))
    inner = slice(50, -50)
    assert np.abs(est_dq - dq)[inner].max() <= 1e-3 * np.abs(dq).max()
    assert np.abs(est_ddq - ddq)[inner].max() <= 1e-2 * np.abs(ddq).max()
    # the ends use the fit of the first / last window: still close, not wild
    assert np.abs(est_dq - dq).max() <= 2e-2 * np.abs(dq).max()


def test_a_cubic_is_differentiated_exactly_even_at_the_ends():
    t = np.linspace(0.0, 1.0, 501)
    q = (2 * t**3 - t**2 + 0.5 * t)[:, None]
    dq, ddq = savgol_derivatives(t, q, DerivativeOptions(window_s=0.02, order=3))
    np.testing.assert_allclose(dq[:, 0], 6 * t**2 - 2 * t + 0.5, atol=1e-9)
    np.testing.assert_allclose(ddq[:, 0], 12 * t - 2, atol=1e-6)


def test_jittered_path_agrees_with_savgol_on_uniform_times():
    from ftcollide.stages.derivatives import _nonuniform

    t = np.arange(400) * 1e-3
    q, _, _ = analytic(t)
    options = DerivativeOptions(0.021, 3)
    fast = savgol_derivatives(t, q, options)
    h = options.half_width(1e-3)
    general = [d.T for d in _nonuniform(t, q.T.copy(), 2 * h + 1, 3, h, 1e-3)]
    np.testing.assert_allclose(general[0], fast[0], atol=1e-8)
    np.testing.assert_allclose(general[1], fast[1], atol=1e-5)


def test_longer_windows_smooth_encoder_noise():
    rng = np.random.default_rng(1)
    t = np.arange(4000) * 1e-3
    q = np.zeros((4000, 1)) + rng.normal(size=(4000, 1)) * 1e-5
    short = savgol_derivatives(t, q, DerivativeOptions(0.01, 3))[1].std()
    long = savgol_derivatives(t, q, DerivativeOptions(0.05, 3))[1].std()
    assert long < short / 10


def test_no_filter_spans_a_gap_in_the_samples():
    t = np.r_[np.arange(1000), np.arange(1500, 2500)] * 1e-3  # a 0.5 s dropout
    q, dq, ddq = analytic(t)
    est_dq, est_ddq = savgol_derivatives(t, q, DerivativeOptions(0.05, 3))
    # next to the gap the fit uses one side only, as at a log's ends: still close to the truth
    near = slice(990, 1010)
    assert np.abs(est_dq - dq)[near].max() <= 2e-2 * np.abs(dq).max()
    whole = savgol_derivatives(t[:1000], q[:1000], DerivativeOptions(0.05, 3))[0]
    np.testing.assert_allclose(est_dq[:1000], whole, atol=1e-12)


@pytest.mark.parametrize("W, pos", [(51, 25), (161, 80), (161, 160), (7, 3)])
def test_every_output_of_the_vector_filter_has_the_bits_of_the_scalar_one(W, pos):
    from ftcollide.stages.derivatives import savgol_weights
    from ftcollide.stages.fir import TILE, correlate_two_range

    q = np.random.default_rng(3).standard_normal((2, 3000)).cumsum(axis=1)
    c1, c2 = savgol_weights(W, 3, 1, pos, 1e-3), savgol_weights(W, 3, 2, pos, 1e-3)
    d1, d2 = np.full_like(q, np.nan), np.full_like(q, np.nan)
    correlate_two_range(q, c1, c2, pos, d1, d2, pos, q.shape[1] - (W - 1 - pos))  # tiles of 32 in vector registers
    for i in range(pos, q.shape[1] - (W - 1 - pos), 97):
        window = np.ascontiguousarray(q[:, i - pos:i - pos + W + TILE - 2])  # too short for a tile: scalar
        e1, e2 = np.full_like(window, np.nan), np.full_like(window, np.nan)
        correlate_two_range(window, c1, c2, pos, e1, e2, pos, window.shape[1] - (W - 1 - pos))
        assert np.array_equal(e1[:, pos], d1[:, i]) and np.array_equal(e2[:, pos], d2[:, i])
    assert np.isnan(d1[:, :pos]).all() and np.isnan(d1[:, q.shape[1] - (W - 1 - pos):]).all()
    np.testing.assert_allclose(d1[:, pos + 5], q[:, 5:5 + W] @ c1, rtol=1e-12)


def test_the_filter_at_chosen_samples_agrees_with_the_dot_product_for_any_joint_count():
    from ftcollide.stages.derivatives import savgol_weights
    from ftcollide.stages.fir import correlate_at, sample_major

    rng = np.random.default_rng(4)
    W, pos = 101, 50
    c1, c2 = savgol_weights(W, 4, 1, pos, 1e-3), savgol_weights(W, 4, 2, pos, 1e-3)
    for n in (1, 6, 9):  # one group of eight joints and part of a second
        q = rng.standard_normal((n, 2000))
        points = np.sort(rng.choice(np.arange(pos, 2000 - pos), 37, replace=False)).astype(np.int64)
        d1, d2 = np.empty((n, 37)), np.empty((n, 37))
        correlate_at(sample_major(q), n, c1, c2, pos, points, d1, d2)
        windows = np.stack([q[:, p - pos:p - pos + W] for p in points], axis=1)  # (n, 37, W)
        np.testing.assert_allclose(d1, windows @ c1, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(d2, windows @ c2, rtol=1e-12, atol=1e-9)


def test_a_late_timestamp_changes_only_the_windows_it_lies_in():
    from ftcollide.stages.derivatives import _nonuniform

    t = np.arange(4000) * 1e-3
    t[2000] += 3e-4  # one sample 0.3 ms late: the steps on either side are off the nominal period
    q, dq, ddq = analytic(t)
    options = DerivativeOptions(0.05, 3)
    est_dq, est_ddq = savgol_derivatives(t, q, options)
    uniform = savgol_derivatives(np.arange(4000) * 1e-3, q, options)[0]
    fitted = _nonuniform(t, np.ascontiguousarray(q.T), 51, 3, 25, 1e-3)[0].T
    far = np.r_[0:1974, 2027:4000]  # windows that hold no late step: the weights, bit for bit
    assert np.array_equal(est_dq[far], uniform[far])
    near = slice(1975, 2026)  # the others: the fit on the actual times
    np.testing.assert_allclose(est_dq[near], fitted[near], rtol=1e-9, atol=1e-9)
    assert np.abs(est_dq - dq)[near].max() < np.abs(uniform - dq)[near].max()  # the late sample is taken as late


@pytest.mark.slow
def test_the_end_fits_have_the_same_bits_whatever_blas_threads_the_process_has(tmp_path):
    """OpenBLAS splits a matrix product's sums by its thread count, and Dask's workers run it on one."""
    import subprocess
    import sys

    from conftest import ROOT

    code = ("import hashlib, sys; import numpy as np; sys.path.insert(0, sys.argv[1])\n"
            "from ftcollide.stages.derivatives import DerivativeOptions, savgol_derivatives\n"
            "t = np.arange(3000) * 1e-3; q = np.sin(np.outer(np.arange(1, 7), t)) + 1e-4 * np.cos(t * 37)\n"
            "dq, ddq = savgol_derivatives(t, q, DerivativeOptions(0.45, 6), axis=-1)\n"
            "print(hashlib.sha256(dq.tobytes() + ddq.tobytes()).hexdigest())\n")
    runs = {threads: subprocess.run([sys.executable, "-c", code, str(ROOT)], capture_output=True, text=True,
                                    check=True, env={**__import__("os").environ, "OPENBLAS_NUM_THREADS": threads,
                                                     "OMP_NUM_THREADS": threads}).stdout
            for threads in ("1", "2")}
    assert runs["1"] == runs["2"] and len(runs["1"].strip()) == 64


def test_the_end_fits_agree_with_the_matrix_product():
    from ftcollide.stages.derivatives import savgol_matrix
    from ftcollide.stages.fir import weigh_windows

    rng = np.random.default_rng(5)
    x = rng.standard_normal((6, 451))
    m = savgol_matrix(451, 6, 2, 0, 225, 1e-3)
    out = np.full((6, 300), np.nan)
    weigh_windows(x, m, out, 10)
    np.testing.assert_allclose(out[:, 10:235], x @ m.T, rtol=1e-10, atol=1e-6 * np.abs(x @ m.T).max())
    assert np.isnan(out[:, :10]).all() and np.isnan(out[:, 235:]).all()


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 30_000), st.integers(1, 20_000), st.sampled_from([(0.25, 3, False), (0.45, 5, False),
                                                                       (0.3, 4, True), (0.45, 2, False)]),
       st.booleans(), st.sampled_from(["split", "fft"]))
def test_long_windows_give_the_same_bits_in_any_piece_and_match_the_direct_sum(lo, size, filt, compiled, how):
    """A piece with its margins filters each of its samples as the whole log does, whether its windows are cut
    into teeth or summed by FFT blocks (which sit on the log's sample index), and the outputs are the direct
    sums' to rounding: compiled, and in plain numpy."""
    from ftcollide.stages import fftfir

    window, order, causal = filt
    dt = 1e-3
    rng = np.random.default_rng(lo)
    N = 60_000
    t = np.arange(N) * dt
    q = np.stack([np.sin((k + 1) * 0.9 * t) + 2.5 + 1e-4 * rng.standard_normal(N) for k in range(3)])
    o = DerivativeOptions(window, order, causal)
    h = o.half_width(dt)
    W = 2 * h + 1
    assert W >= fftfir.FFT_MIN_TAPS
    kept = fftfir.METHODS
    try:
        fftfir.METHODS = (how,)
        assert fftfir.method(W, order) == how
        whole = savgol_derivatives(t, q, o, h, dt, axis=-1, origin=0, compiled=compiled)
        m = W + fftfir.block_margin(W, order)
        a, b = max(lo - m, 0), min(lo + size + m, N)
        piece = savgol_derivatives(t[a:b], q[:, a:b], o, h, dt, axis=-1, ends=(a == 0, b == N), origin=a,
                                   wanted=(lo - a, min(lo + size, N) - a), compiled=compiled)
        fftfir.METHODS = ("direct",)
        direct = savgol_derivatives(t, q, o, h, dt, axis=-1, compiled=compiled)
    finally:
        fftfir.METHODS = kept
    hi = min(lo + size, N)
    for p, w, d in zip(piece, whole, direct, strict=True):
        np.testing.assert_array_equal(p[:, lo - a:hi - a], w[:, lo:hi])
        assert np.abs(w - d).max() <= 1e-11 * np.abs(d).max()
        assert not np.array_equal(w, d)  # summed another way than directly: other last bits


def test_the_cheapest_way_is_taken_for_each_window():
    """The cost model sends short windows to the direct sum, long low-order ones to teeth and long high-order
    ones to FFT blocks, and a piece needs FFT margins only for the last."""
    from ftcollide.stages.fftfir import block_margin, method

    assert method(51, 3) == "direct"  # the default 50 ms at 1 kHz
    assert method(451, 2) == "split" and block_margin(451, 2) == 0
    assert method(451, 7) == "fft" and block_margin(451, 7) > 0
    assert method(1801, 3) == "fft"  # 0.45 s at 4 kHz: the teeth grow with the window, the FFT does not


@pytest.mark.parametrize("W, order, causal, M", [(21, 3, False, 4), (41, 2, True, 6), (101, 4, False, 10),
                                                 (451, 2, False, None), (451, 7, True, None)])
def test_windows_cut_into_teeth_sum_as_the_direct_sum_and_the_same_bits_for_any_range(W, order, causal, M):
    """Both passes of a window cut into teeth round no worse than the direct sum does (against a long-double
    sum; compiled and numpy), and any range of outputs has the bits the whole range has: ranges shorter than
    a vector's tile, and first passes shorter than one (short teeth), go by the scalar loops, which round
    alike."""
    from ftcollide.stages import fir, fir_numpy
    from ftcollide.stages.derivatives import savgol_weights
    from ftcollide.stages.splitfir import split_plan

    dt, N = 1e-3, 30_000
    rng = np.random.default_rng(W + order)
    t = np.arange(N) * dt
    q = np.ascontiguousarray(np.stack([np.sin((k + 1) * 0.7 * t) + 1.5 + 1e-5 * rng.standard_normal(N)
                                       for k in range(3)]))
    pos = W - 1 if causal else W // 2
    plan = split_plan(W, order, pos, dt, M)
    args = (plan.moments, plan.offsets, plan.w1, plan.w2, W, pos, plan.span, plan.tile)
    first, stop = pos, N - (W - 1 - pos)
    c1, c2 = savgol_weights(W, order, 1, pos, dt), savgol_weights(W, order, 2, pos, dt)
    direct = [np.zeros_like(q), np.zeros_like(q)]
    fir.correlate_two_range(q, c1, c2, pos, *direct, first, stop)
    at = np.arange(first, stop, 37)
    windows = q.astype(np.longdouble)[:, at[:, None] - pos + np.arange(W)]
    exact = [(windows * c.astype(np.longdouble)).sum(-1) for c in (c1, c2)]
    rounding = [float(np.abs(d[:, at] - e).max()) for d, e in zip(direct, exact, strict=True)]
    for sums in (fir, fir_numpy):
        whole = [np.zeros_like(q), np.zeros_like(q)]
        sums.correlate_split(q, *args, *whole, first, stop)
        for w, e, r in zip(whole, exact, rounding, strict=True):
            assert float(np.abs(w[:, at] - e).max()) <= 4 * r
        for lo, size in ((first, 1), (first + 7, 5), (stop - 3, 3), (12_345, 31), (12_345, 33), (9_000, 9_000)):
            part = [np.full_like(q, np.nan), np.full_like(q, np.nan)]
            hi = min(lo + size, stop)
            sums.correlate_split(q, *args, *part, lo, hi)
            for p, w in zip(part, whole, strict=True):
                np.testing.assert_array_equal(p[:, lo:hi], w[:, lo:hi])
                assert np.isnan(p[:, :lo]).all() and np.isnan(p[:, hi:]).all()


@pytest.mark.parametrize("rows, W, order, causal", [(6, 451, 5, False), (3, 201, 7, True), (11, 901, 3, False)])
def test_fft_blocks_compiled_round_as_the_direct_sum_on_any_number_of_rows(rows, W, order, causal):
    """The compiled FFT blocks (`ftcollide.stages.fftblocks`: the rows as the lanes of a vector, eight at a
    time) round no worse than four times the direct sum does against a long-double sum, for fewer rows than a
    vector holds and for more (two groups), and a range of outputs starting anywhere has the whole range's
    bits; numpy's own transform (the uncompiled path) agrees to rounding."""
    from ftcollide.stages import fftfir, fir
    from ftcollide.stages.derivatives import savgol_weights

    dt, N = 1e-3, 40_000
    rng = np.random.default_rng(rows + W)
    t = np.arange(N) * dt
    q = np.ascontiguousarray(np.stack([0.8 * np.sin((k + 1) * 0.37 * t) + 0.3 * k + 1e-5 * rng.standard_normal(N)
                                       for k in range(rows)]))
    pos = W - 1 if causal else W // 2
    c1, c2 = savgol_weights(W, order, 1, pos, dt), savgol_weights(W, order, 2, pos, dt)
    first, stop = pos, N - (W - 1 - pos)
    direct = [np.zeros_like(q), np.zeros_like(q)]
    fir.correlate_two_range(q, c1, c2, pos, *direct, first, stop)
    at = np.arange(first, stop, 29)
    windows = q.astype(np.longdouble)[:, at[:, None] - pos + np.arange(W)]
    exact = [(windows * c.astype(np.longdouble)).sum(-1) for c in (c1, c2)]
    whole = [np.full_like(q, np.nan), np.full_like(q, np.nan)]
    fftfir.correlate_blocks(q, c1, c2, pos, *whole, 0, first, stop)
    for w, d, e in zip(whole, direct, exact, strict=True):
        assert float(np.abs(w[:, at] - e).max()) <= 4 * float(np.abs(d[:, at] - e).max())
        assert not np.isnan(w[:, first:stop]).any()
    plain = [np.full_like(q, np.nan), np.full_like(q, np.nan)]
    fftfir.correlate_blocks(q, c1, c2, pos, *plain, 0, first, stop, compiled=False)
    for p, w in zip(plain, whole, strict=True):
        scale = np.abs(w[:, first:stop]).max()
        np.testing.assert_allclose(p[:, first:stop], w[:, first:stop], rtol=0, atol=1e-9 * scale)
    B = fftfir.fft_length(W) - W + 1
    for lo in (first + 5, first + B - 3, 17_777):
        a = lo - pos - fftfir.block_margin(W, order)  # the piece starts with its margin, anywhere
        piece = np.ascontiguousarray(q[:, max(a, 0):])
        part = [np.full_like(piece, np.nan), np.full_like(piece, np.nan)]
        off = max(a, 0)
        fftfir.correlate_blocks(piece, c1, c2, pos, *part, off, lo - off, stop - off)
        for p, w in zip(part, whole, strict=True):
            np.testing.assert_array_equal(p[:, lo - off:stop - off], w[:, lo:stop])
