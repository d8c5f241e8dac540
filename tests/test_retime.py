"""Stamps put on on receipt, put back on the sender's clock (`ftcollide.io.retime`)."""

from __future__ import annotations

import numpy as np
import pytest

from ftcollide.io.retime import STEP, Retimer, increasing_indices


def _through(stamps: np.ndarray, piece: int, ns: np.ndarray | None = None):
    r = Retimer()
    out_t, out_v, out_ns = [], [], []
    for lo in range(0, stamps.size, piece):
        part = slice(lo, lo + piece)
        t, v, n = r.push(stamps[part], [np.arange(stamps.size, dtype=float)[part]],
                         None if ns is None else ns[part])
        out_t.append(t), out_v.append(v[0]), out_ns.append(n)
    t, v, n = r.flush()
    out_t.append(t), out_v.append(v[0]), out_ns.append(n)
    joined_ns = None if ns is None else np.concatenate(out_ns)
    return np.concatenate(out_t), np.concatenate(out_v), joined_ns, r


def _recorded(n: int, seed: int, jitter: float, drop: float = 0.01, period: float = 1e-3, start: float = 12.5):
    rng = np.random.default_rng(seed)
    true = start + period * np.arange(n) * (1 + 20e-6)  # the sender's clock runs 20 ppm fast
    keep = rng.uniform(size=n) >= drop
    keep[5000:5030] = False  # a burst lost
    tick = 1e-6 * np.arange(n)
    stamps = np.maximum.accumulate(true + jitter * rng.standard_normal(n) - tick) + tick  # in order, as received
    return true[keep], stamps[keep]


@pytest.mark.parametrize("piece", [97, 4096, 10**6])
def test_jittered_stamps_with_losses_are_put_back_on_the_sender_s_clock(piece):
    true, stamps = _recorded(40_000, seed=3, jitter=2e-4)
    t, values, _ns, r = _through(stamps, piece)
    np.testing.assert_array_equal(values, np.arange(stamps.size))  # every message, in order, with its values
    err = t - true
    offset = np.median(err)  # a constant offset is a lag, for the lag estimate to find
    assert np.sqrt(np.mean((stamps - true - offset) ** 2)) > 1.9e-4
    assert np.sqrt(np.mean((err - offset) ** 2)) < 2.5e-5  # ten times closer
    assert np.mean(np.abs(err - offset) > 5e-4) < 1e-3  # a message put in its neighbour's slot is rare
    assert np.all(np.diff(t) > 0) and r.blocks > 0 and 1.9e-4 < r.jitter_s < 2.1e-4
    assert r.period == pytest.approx(1e-3 * (1 + 20e-6), rel=1e-5)  # the fit on 4,096: about 3e-6


def test_any_reading_gives_the_same_stamps_and_integer_ns_follow_them():
    true, stamps = _recorded(20_000, seed=4, jitter=2e-4)
    ns = np.rint(stamps * 1e9).astype(np.int64) + 1_766_000_000_000_000_000
    runs = [_through(stamps, piece, ns) for piece in (1, 333, STEP, 10**6)]
    for t, _v, n, _r in runs[1:]:
        np.testing.assert_array_equal(t, runs[0][0])
        np.testing.assert_array_equal(n, runs[0][2])
    t, _v, n, _r = runs[0]
    np.testing.assert_allclose((n - n[0]) * 1e-9, t - t[0], atol=2e-9)


def test_stamps_on_a_grid_pass_exactly_as_they_are():
    t0 = np.arange(30_000) * 1e-3 + 1.7e9
    keep = np.ones(t0.size, bool)
    keep[::97] = False  # losses alone do not make a stream jittered
    stamps = t0[keep]
    t, _v, _n, r = _through(stamps, 1000)
    np.testing.assert_array_equal(t, stamps)
    assert r.blocks == 0 and r.jittered is False


def test_indices_stay_increasing_when_a_stamp_is_jittered_past_half_a_period():
    x = np.array([0.0, 1.0, 2.6, 2.55, 4.0, 5.1, 7.0])  # the 3rd came late, the 4th early: both near 2.5
    k = increasing_indices(x, -1.0)
    assert np.all(np.diff(k) >= 1) and k[0] == 0 and k[-1] == 7
    assert list(k[:2]) == [0, 1] and k[4] == 4


def test_the_filter_is_tuned_through_lost_messages_as_on_the_whole_stream(aubo):
    """A re-timed stream has holes where messages were lost: the tuning's uniform weights are applied on the
    joints resampled about each point, so 1 % of losses does not throw it off (they did: 6.5 N against 0.26 N)."""
    from ftcollide.robot import kernels
    from ftcollide.stages.derivatives import DerivativeOptions
    from ftcollide.stages.tuning import tune_derivatives

    rng = np.random.default_rng(7)
    t = np.arange(30_000) * 1e-3
    w = np.array([0.7, 1.1, 0.9, 1.7, 2.1, 2.9])
    q = 0.8 * np.sin(np.outer(t, w))
    g, i = kernels.base_wrench_fast(aubo, q, 0.8 * w * np.cos(np.outer(t, w)), -0.8 * w**2 * np.sin(np.outer(t, w)))
    wrench = (g + i + rng.standard_normal((t.size, 6)) * [0.2, 0.2, 0.2, 0.02, 0.02, 0.02]).T
    step = 2 * np.pi / 2**19
    qe = (np.round(q / step) * step).T
    keep = rng.uniform(size=t.size) >= 0.01
    whole = tune_derivatives(aubo, {"t": t, "q": qe, "dq": None, "wrench": wrench}, DerivativeOptions())
    holed = tune_derivatives(aubo, {"t": t[keep], "q": np.ascontiguousarray(qe[:, keep]), "dq": None,
                                    "wrench": np.ascontiguousarray(wrench[:, keep])}, DerivativeOptions())

    def rms(tuning):  # the residual the note states, per axis
        text = tuning.note.split("residual rms ")[1]
        return np.array([float(v) for v in text.replace(" N·m)", "").replace(" N,", ",").split(", ")])

    assert np.all(rms(holed) < 1.1 * rms(whole)) and np.all(rms(holed) < [0.25] * 3 + [0.025] * 3)
