"""The numpy cubic spline against scipy's, which it stands in for in small recordings."""

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from ftcollide.io.spline import cubic_spline, not_a_knot


@pytest.mark.parametrize("n", [2, 3, 4, 5, 17, 2000])
@pytest.mark.parametrize("columns", [None, 1, 6])
def test_the_numpy_spline_is_scipys_not_a_knot_spline_to_rounding(n, columns):
    """Uneven knots, values inside and beyond the ends (extrapolated by the end pieces), 1-D and 2-D values."""
    rng = np.random.default_rng(n)
    x = np.cumsum(rng.uniform(0.3, 1.7, n)) * 2e-3
    shape = (n,) if columns is None else (n, columns)
    y = np.sin(40.0 * x).reshape(-1, *([1] if columns else [])) * np.ones(shape) + 0.01 * rng.standard_normal(shape)
    at = np.sort(np.r_[rng.uniform(x[0] - 0.01, x[-1] + 0.01, 3 * n), x])
    ours, scipys = not_a_knot(x, y, at), CubicSpline(x, y, axis=0)(at)
    assert ours.shape == scipys.shape
    np.testing.assert_allclose(ours, scipys, rtol=0, atol=1e-13 * np.abs(scipys).max())
    np.testing.assert_allclose(not_a_knot(x, y, x), y, rtol=0, atol=1e-14 * np.abs(y).max())  # through its knots
    np.testing.assert_array_equal(cubic_spline(x, y, at, plain=True), ours)
    np.testing.assert_array_equal(cubic_spline(x, y, at, plain=False), scipys)


def test_a_spline_needs_two_knots():
    with pytest.raises(ValueError, match="2 knots"):
        not_a_knot(np.zeros(1), np.zeros(1), np.zeros(3))


def test_a_small_recordings_joints_come_out_as_with_scipys_spline(model, monkeypatch):
    """The demo recording (small: its splines in numpy) aligned as scipy's splines align it, to rounding."""
    from conftest import DEMO

    import ftcollide.io.mcap as mcap

    def aligned():
        with mcap.McapStream(DEMO.with_suffix(".mcap"), model) as stream:
            assert not stream.compiled  # a small file: framed in Python, splined in numpy
            pieces = list(stream)
        return [np.concatenate([p[k] for p in pieces], axis=-1) for k in (0, 1, 3)]

    ours = aligned()
    spline = mcap.cubic_spline
    monkeypatch.setattr(mcap, "cubic_spline", lambda x, y, at, plain: spline(x, y, at, plain=False))
    scipys = aligned()
    np.testing.assert_array_equal(ours[0], scipys[0])
    np.testing.assert_array_equal(ours[2], scipys[2])
    assert 0 < np.abs(ours[1] - scipys[1]).max() <= 1e-12
