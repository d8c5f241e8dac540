"""Joint velocities and accelerations from positions, when a log does not carry them.

A local polynomial fit (Savitzky–Golay) over a window given in seconds, so
the same setting means the same smoothing at any sample rate. On uniformly
sampled logs it is `scipy.signal.savgol_filter`; where the time steps jitter
by more than 0.1 %, the polynomial is fitted on the actual sample times.
At both ends of a log the fit of the first (last) full window is
evaluated at each end sample, as ``savgol_filter(mode="interp")`` does.

The window trades noise for lag-free bias: a polynomial of order ``p`` is
differentiated exactly, so on smooth motion the error is the residual of
the fit, growing with window length; encoder noise is amplified by roughly
``1/window`` for ``dq`` and ``1/window²`` for ``ddq``. `bench/run.py`
measures it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.signal import savgol_coeffs, savgol_filter

UNIFORM_TOLERANCE = 1e-3
GAP_FACTOR = 5.0  # a step longer than this many nominal periods is a gap: no filter spans it


@dataclass(frozen=True)
class DerivativeOptions:
    """Window (s) and polynomial order of the Savitzky–Golay fit."""

    window_s: float = 0.05
    order: int = 3

    def __post_init__(self) -> None:
        from ..errors import check_number

        check_number("--deriv-window", self.window_s, 0.0, 60.0, above=True, what="s")
        check_number("--deriv-order", self.order, 2, 9, integer=True, what="ddq needs a quadratic at least")

    def half_width(self, dt: float) -> int:
        """Half the window in samples for a sample period ``dt`` (at least ``order``-wide)."""
        # the small offset keeps a window of exactly 2h+0.5 samples from flipping with round-off
        h = int(np.floor(0.5 * self.window_s / dt + 0.5 + 1e-9))
        return max(h, (self.order + 2) // 2)


def _uniform(dt: np.ndarray, step: float) -> bool:
    return bool(np.all(np.abs(dt - step) <= UNIFORM_TOLERANCE * step))


def _fit_at(tau: np.ndarray, y: np.ndarray, order: int, scale: float) -> np.ndarray:
    """Least-squares polynomial coefficients for windows tau (M, W), values y (M, W, n)."""
    x = tau / scale
    V = x[..., None] ** np.arange(order + 1)  # (M, W, p+1)
    A = np.einsum("mwi,mwj->mij", V, V)
    b = np.einsum("mwi,mwk->mik", V, y)
    return np.linalg.solve(A, b)  # (M, p+1, n)


def savgol_derivatives(
    t: np.ndarray,
    q: np.ndarray,
    options: DerivativeOptions = DerivativeOptions(),
    half_width: int | None = None,
    step: float | None = None,
    axis: int = 0,
    ends: tuple[bool, bool] = (True, True),
) -> tuple[np.ndarray, np.ndarray]:
    """First and second time derivatives of ``q`` sampled at times ``t`` (N,).

    Args:
        t: sample times (s), strictly increasing.
        q: (N, n) with ``axis=0``, or (n, N) with ``axis=-1`` (contiguous, faster).
        options: window (s) and polynomial order.
        half_width: the window's half-width in samples; by default from
            ``options.window_s`` and the median step. A log read in pieces
            passes the value fixed for the whole log, so every piece filters alike.
        step: the nominal sample period (s), likewise; by default the median step.
        ends: whether the first / last half-window is wanted; a piece of a
            longer log skips the end fits where its margins are thrown away
            (those samples are then left undefined).

    Raises:
        ValueError: fewer than 3 samples, or an axis other than 0 or -1.
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if axis not in (0, -1):
        raise ValueError("axis is 0 for (N, n) or -1 for (n, N)")
    N = t.shape[0]
    if N < 3:
        raise ValueError("at least 3 samples are needed to estimate derivatives")
    dt_all = np.diff(t)
    dt = float(np.median(dt_all)) if step is None else float(step)
    breaks = np.flatnonzero(dt_all > GAP_FACTOR * dt) + 1
    if breaks.size:
        return _by_segment(t, q, options, half_width, dt, axis, ends, breaks)
    h = options.half_width(dt) if half_width is None else half_width
    if N < 2 * h + 1:
        h = (N - 1) // 2
    W = 2 * h + 1
    order = min(options.order, W - 1)
    if _uniform(dt_all, dt):
        if axis == -1 and order >= 2 and N >= 2 * W:
            return _savgol_rows(q, W, order, dt, ends)
        dq = savgol_filter(q, W, order, deriv=1, delta=dt, axis=axis, mode="interp")
        ddq = savgol_filter(q, W, order, deriv=2, delta=dt, axis=axis, mode="interp") if order >= 2 \
            else np.zeros_like(q)
        return dq, ddq
    if axis == -1:
        dq, ddq = _nonuniform(t, q.T, h, order)
        return dq.T, ddq.T
    return _nonuniform(t, q, h, order)


def _by_segment(t, q, options, half_width, dt, axis, ends, breaks):
    """Each stretch between gaps filtered on its own, its ends fitted like a log's ends."""
    dq = np.empty_like(q)
    ddq = np.empty_like(q)
    bounds = np.r_[0, breaks, t.size]
    for k, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        seg = slice(lo, hi)
        part = q[:, seg] if axis == -1 else q[seg]
        if hi - lo < 3:
            d1 = d2 = np.zeros_like(part)
        else:
            seg_ends = (ends[0] if k == 0 else True, ends[1] if k == len(bounds) - 2 else True)
            d1, d2 = savgol_derivatives(t[seg], part, options, half_width, dt, axis, seg_ends)
        if axis == -1:
            dq[:, seg], ddq[:, seg] = d1, d2
        else:
            dq[seg], ddq[seg] = d1, d2
    return dq, ddq


@njit(cache=True, fastmath=True)
def _correlate_two(q, c1, c2, d1, d2):  # pragma: no cover - compiled
    # Both derivative filters in one pass over each contiguous row (the interior only).
    W = c1.shape[0]
    h = W // 2
    n, N = q.shape
    for k in range(n):
        row = q[k]
        for i in range(h, N - h):
            a1 = 0.0
            a2 = 0.0
            for j in range(W):
                v = row[i - h + j]
                a1 += c1[j] * v
                a2 += c2[j] * v
            d1[k, i] = a1
            d2[k, i] = a2


def _savgol_rows(
    q: np.ndarray, W: int, order: int, dt: float, ends: tuple[bool, bool] = (True, True)
) -> tuple[np.ndarray, np.ndarray]:
    """`savgol_filter(mode="interp")` of both derivatives for (n, N) rows: numba inside, scipy at the ends."""
    h = W // 2
    # savgol_coeffs(use="dot") are the weights applied to the window in order
    c1 = savgol_coeffs(W, order, deriv=1, delta=dt, use="dot")
    c2 = savgol_coeffs(W, order, deriv=2, delta=dt, use="dot")
    q = np.ascontiguousarray(q)
    dq = np.empty_like(q)
    ddq = np.empty_like(q)
    _correlate_two(q, c1, c2, dq, ddq)
    N = q.shape[1]
    for wanted, part, keep in ((ends[0], slice(0, W), slice(0, h)), (ends[1], slice(N - W, N), slice(W - h, W))):
        if not wanted:
            dq[:, part][:, keep] = np.nan  # never used: make any use loud
            ddq[:, part][:, keep] = np.nan
            continue
        cols = np.arange(part.start, part.stop)[keep]
        dq[:, cols] = savgol_filter(q[:, part], W, order, deriv=1, delta=dt, axis=-1, mode="interp")[:, keep]
        ddq[:, cols] = savgol_filter(q[:, part], W, order, deriv=2, delta=dt, axis=-1, mode="interp")[:, keep]
    return dq, ddq


def _nonuniform(t: np.ndarray, q: np.ndarray, h: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    N, n = q.shape
    W = 2 * h + 1
    scale = float(t[min(N - 1, W - 1)] - t[0]) or 1.0
    dq = np.empty_like(q)
    ddq = np.empty_like(q)
    step = 65536
    tw = np.lib.stride_tricks.sliding_window_view(t, W)  # (N-W+1, W)
    qw = np.lib.stride_tricks.sliding_window_view(q, W, axis=0)  # (N-W+1, n, W)
    for lo in range(0, N - W + 1, step):
        hi = min(N - W + 1, lo + step)
        tau = tw[lo:hi] - t[lo + h:hi + h, None]
        coef = _fit_at(tau, np.swapaxes(qw[lo:hi], 1, 2), order, scale)
        dq[lo + h:hi + h] = coef[:, 1] / scale
        ddq[lo + h:hi + h] = 2.0 * coef[:, 2] / scale**2 if order >= 2 else 0.0
    # ends: the first / last full window, evaluated at each end sample
    for idx, window in ((np.arange(h), slice(0, W)), (np.arange(N - h, N), slice(N - W, N))):
        tau = t[window][None, :] - t[idx, None]
        coef = _fit_at(tau, np.broadcast_to(q[window], (idx.size, W, n)), order, scale)
        dq[idx] = coef[:, 1] / scale
        ddq[idx] = 2.0 * coef[:, 2] / scale**2 if order >= 2 else 0.0
    return dq, ddq
