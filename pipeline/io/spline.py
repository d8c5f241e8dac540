"""Cubic splines through the joints' samples, for a small recording without importing `scipy.interpolate`.

Putting the joints on the wrench's stamps (an MCAP recording, a bag, split
files) and resampling a jittered stretch for the filter's tuning take a
not-a-knot cubic spline: `scipy.interpolate.CubicSpline`. Importing that
module costs a process about 0.35 s, more than a small recording's samples
take; `not_a_knot` is the same spline in numpy (the same equations for the
slopes, solved by the Thomas algorithm, the same piecewise polynomials), for
short stretches: its loop runs once per knot in Python. It agrees with
scipy's to rounding (tested); callers choose one or the other per file,
never per piece, so a file's samples always come out the same.
"""

from __future__ import annotations

import numpy as np


def cubic_spline(x: np.ndarray, y: np.ndarray, at: np.ndarray, plain: bool) -> np.ndarray:
    """``CubicSpline(x, y, axis=0)(at)``: by scipy, or with ``plain`` by `not_a_knot`."""
    if plain:
        return not_a_knot(x, y, at)
    from scipy.interpolate import CubicSpline

    return CubicSpline(x, y, axis=0)(at)


def not_a_knot(x: np.ndarray, y: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The not-a-knot cubic spline through ``(x, y)`` (``x`` increasing (n,), ``y`` (n, …)) at ``at`` (m,),
    extrapolated beyond the ends by the end pieces, as `scipy.interpolate.CubicSpline` gives it; (m, …)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    at = np.asarray(at, dtype=float)
    n = x.size
    if n < 2:
        raise ValueError("a spline needs at least 2 knots")
    shape = y.shape[1:]
    y2 = y.reshape(n, -1)
    dx = np.diff(x)[:, None]
    slope = np.diff(y2, axis=0) / dx
    if n == 2:  # a straight line
        s = np.vstack([slope, slope])
    elif n == 3:  # one parabola through the three
        a = np.array([[1.0, 1.0, 0.0], [dx[1, 0], 2.0 * (dx[0, 0] + dx[1, 0]), dx[0, 0]], [0.0, 1.0, 1.0]])
        b = np.vstack([2.0 * slope[0], 3.0 * (dx[0] * slope[1] + dx[1] * slope[0]), 2.0 * slope[1]])
        s = np.linalg.solve(a, b)
    else:
        s = _slopes(dx[:, 0], slope)
    t = (s[:-1] + s[1:] - 2.0 * slope) / dx
    c3, c2, c1, c0 = t / dx, (slope - s[:-1]) / dx - t, s[:-1], y2[:-1]
    k = np.clip(np.searchsorted(x, at, side="right") - 1, 0, n - 2)
    h = (at - x[k])[:, None]
    out = ((c3[k] * h + c2[k]) * h + c1[k]) * h + c0[k]
    return out.reshape((at.size, *shape))


def _slopes(dx: np.ndarray, slope: np.ndarray) -> np.ndarray:
    """The knots' first derivatives of the not-a-knot spline (n ≥ 4): a tridiagonal system, eliminated
    row by row (Thomas), every column of values at once."""
    n = dx.size + 1
    lower = np.empty(n)  # the system's sub-, main and super-diagonal, and its right-hand side
    main = np.empty(n)
    upper = np.empty(n)
    rhs = np.empty((n, slope.shape[1]))
    lower[1:-1], main[1:-1], upper[1:-1] = dx[1:], 2.0 * (dx[:-1] + dx[1:]), dx[:-1]
    rhs[1:-1] = 3.0 * (dx[1:, None] * slope[:-1] + dx[:-1, None] * slope[1:])
    # not-a-knot: the third derivative is continuous at the second knot and at the last but one
    main[0], upper[0] = dx[1], dx[0] + dx[1]
    rhs[0] = ((dx[0] + 2.0 * upper[0]) * dx[1] * slope[0] + dx[0] ** 2 * slope[1]) / upper[0]
    lower[-1], main[-1] = dx[-1] + dx[-2], dx[-2]
    rhs[-1] = (dx[-1] ** 2 * slope[-2] + (2.0 * lower[-1] + dx[-1]) * dx[-2] * slope[-1]) / lower[-1]
    # in Python floats (numpy's per-call cost is most of a loop over short rows): the elimination's
    # factors once, then each column's sweeps
    lo, mid, up = lower.tolist(), main.tolist(), upper.tolist()
    factor = [0.0] * n
    for i in range(1, n):
        factor[i] = w = lo[i] / mid[i - 1]
        mid[i] -= w * up[i - 1]
    s = np.empty_like(rhs)
    for c in range(rhs.shape[1]):
        r = rhs[:, c].tolist()
        for i in range(1, n):
            r[i] -= factor[i] * r[i - 1]
        r[-1] /= mid[-1]
        for i in range(n - 2, -1, -1):
            r[i] = (r[i] - up[i] * r[i + 1]) / mid[i]
        s[:, c] = r
    return s
