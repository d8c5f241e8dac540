"""Joint velocities and accelerations from positions, when a log does not carry them.

A local polynomial fit (Savitzky–Golay) over a window given in seconds, so
the same setting means the same smoothing at any sample rate. The fit is
evaluated at the window's middle (``centred``: it sees half a window of the
future, the offline default) or at its last sample (``causal``: past samples
only, what a monitor beside the robot can compute). In a window whose time
steps stray from the nominal period by more than 0.1 %, the polynomial is
fitted on the actual sample times (`_mixed`: window by window). Before the
first full window (and, centred, after the last one) the fit of the first
(last) full window is evaluated at each end sample, as
``savgol_filter(mode="interp")`` does.

The filter weights are computed here on a Legendre basis over the window
scaled to [-1, 1]: `scipy.signal.savgol_coeffs` fits powers of the raw
sample offsets, which loses the moments of its weights for long windows of
high order (its second-derivative weights for 201 samples, order 7, sum to
1783 where they must sum to 0), and a tuned window can be that long.

The window trades noise for lag-free bias: a polynomial of order ``p`` is
differentiated exactly, so on smooth motion the error is the residual of
the fit, growing with window length; encoder noise is amplified by roughly
``1/window`` for ``dq`` and ``1/window²`` for ``ddq``. Which window and
order suit a log is measured on the log itself (`ftcollide.stages.tuning`).

Long windows are cut into teeth (`ftcollide.stages.splitfir`) or, long and of
high order, filtered by FFT in blocks fixed on the log's sample index when the
caller gives it (``origin``; `ftcollide.stages.fftfir`), whichever costs less
(`ftcollide.stages.fftfir.method`): the same bits for any chunking each way.
``compiled=False`` sums in plain numpy (`ftcollide.stages.fir_numpy`), without
loading numba: the same bits for any chunking too, other last bits than the
compiled sums.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.polynomial import legendre

from .fftfir import correlate_blocks, direct_sums, method
from .options import MAX_WINDOW_S, DerivativeOptions  # noqa: F401  (DerivativeOptions: the stage's own)
from .splitfir import split_plan

UNIFORM_TOLERANCE = 1e-3
GAP_FACTOR = 5.0  # a step longer than this many nominal periods is a gap: no filter spans it




DEFAULT = DerivativeOptions(0.05, 3)  # the fixed setting of earlier versions, and the fallback of tuning


@lru_cache(maxsize=256)
def savgol_weights(W: int, order: int, deriv: int, pos: int, dt: float = 1.0) -> np.ndarray:
    """Weights that, applied to ``W`` evenly spaced samples, give the fit's ``deriv``-th derivative at
    sample ``pos`` of the window (0 … W−1), for a sample period ``dt``.

    The least-squares polynomial of ``order`` is fitted on a Legendre basis over
    the window scaled to [-1, 1], so the weights keep their moments exactly
    (``Σ w_j x_j^k = d^k/dx^k x^k`` at ``pos``) for any window and order used here.
    """
    return savgol_matrix(W, order, deriv, pos, pos + 1, dt)[0]


@lru_cache(maxsize=64)
def savgol_matrix(W: int, order: int, deriv: int, first: int, stop: int, dt: float = 1.0) -> np.ndarray:
    """`savgol_weights` for the window positions ``first … stop−1`` at once, one row each (one fit)."""
    order = min(order, W - 1)
    half = 0.5 * (W - 1)
    x = (np.arange(W) - half) / half
    V = legendre.legvander(x, order)  # (W, p+1)
    x0 = (np.arange(first, stop) - half) / half
    rows = np.stack([legendre.legval(x0, _derivative_of_basis(order, k, deriv)) if deriv <= k
                     else np.zeros(x0.size) for k in range(order + 1)], axis=1)  # (positions, p+1)
    Q, R = np.linalg.qr(V)
    # each row: V (VᵀV)⁻¹ row; einsum, not BLAS: its bits do not depend on the thread count (see fir.weigh_windows)
    weights = np.einsum("wi,ic->cw", Q, np.linalg.solve(R.T, rows.T)) / (half * dt) ** deriv
    weights.setflags(write=False)
    return weights


@lru_cache(maxsize=256)
def _derivative_of_basis(order: int, k: int, deriv: int) -> np.ndarray:
    """The Legendre coefficients of the ``deriv``-th derivative of ``P_k`` (as a series of ``order + 1`` terms):
    the same for every window, so computed once (the tuning asks for a hundred windows and orders)."""
    out = legendre.legder(np.eye(order + 1)[k], deriv)
    out.setflags(write=False)
    return out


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
    options: DerivativeOptions = DEFAULT,
    half_width: int | None = None,
    step: float | None = None,
    axis: int = 0,
    ends: tuple[bool, bool] = (True, True),
    origin: int | None = None,
    wanted: tuple[int, int] | None = None,
    compiled: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """First and second time derivatives of ``q`` sampled at times ``t`` (N,).

    Args:
        t: sample times (s), strictly increasing.
        q: (N, n) with ``axis=0``, or (n, N) with ``axis=-1`` (contiguous, faster).
        options: window (s), polynomial order, and whether the fit is causal.
        half_width: the window's half-width in samples; by default from
            ``options.window_s`` and the median step. A log read in pieces
            passes the value fixed for the whole log, so every piece filters alike.
        step: the nominal sample period (s), likewise; by default the median step.
        ends: whether the first / last samples without a full window around
            (causal: before) them are wanted; a piece of a longer log skips
            the end fits where its margins are thrown away (those samples are
            then NaN).
        origin: the log's sample index of the first sample: long windows are then filtered by FFT in
            blocks fixed on that index (`ftcollide.stages.fftfir`), the same bits for any piece of the
            log with enough margin (`block_margin`); None sums every window directly.
        wanted: the columns ``[lo, hi)`` whose derivatives are wanted (a piece's own samples, without its
            margins): the others may be left uncomputed (NaN). None: all.
        compiled: the compiled sums (numba), or plain numpy ones for a log too short to be worth loading it.

    Raises:
        ValueError: fewer than 3 samples, an axis other than 0 or -1, or options still to be tuned.
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if axis not in (0, -1):
        raise ValueError("axis is 0 for (N, n) or -1 for (n, N)")
    if axis == 0:
        dq, ddq = savgol_derivatives(t, np.ascontiguousarray(q.T), options, half_width, step, -1, ends, origin,
                                     wanted, compiled)
        return dq.T, ddq.T
    N = t.shape[0]
    if N < 3:
        raise ValueError("at least 3 samples are needed to estimate derivatives")
    dt_all = np.diff(t)
    dt = float(np.median(dt_all)) if step is None else float(step)
    breaks = np.flatnonzero(dt_all > GAP_FACTOR * dt) + 1
    span = Span(origin, (0, N) if wanted is None else wanted)
    if breaks.size:
        return _by_segment(t, q, options, half_width, dt, ends, breaks, span, compiled)
    h = options.half_width(dt) if half_width is None else half_width
    if N < 2 * h + 1:
        h = (N - 1) // 2
    W = 2 * h + 1
    assert options.order is not None, "a tuned filter"  # half_width has refused an untuned one
    order = min(options.order, W - 1)
    pos = W - 1 if options.causal else h
    jittered = np.abs(dt_all - dt) > UNIFORM_TOLERANCE * dt  # the steps off the nominal period
    if not jittered.any():
        return _uniform_rows(q, W, order, pos, dt, ends, span, compiled)
    if jittered.all():
        return _nonuniform(t, q, W, order, pos, dt, ends)
    return _mixed(t, q, W, order, pos, dt, ends, jittered, span, compiled)


@dataclass(frozen=True)
class Span:
    """Where an array sits in the log (``origin``: the log's index of its column 0, None when not known) and
    which of its columns are wanted (``wanted``: ``[lo, hi)``)."""

    origin: int | None
    wanted: tuple[int, int]

    def part(self, lo: int, hi: int) -> Span:
        """The same for the columns ``lo … hi − 1`` taken as an array of their own."""
        a, b = self.wanted
        return Span(None if self.origin is None else self.origin + lo, (max(a - lo, 0), max(min(b, hi) - lo, 0)))


def _mixed(t, q, W: int, order: int, pos: int, dt: float, ends: tuple[bool, bool], jittered: np.ndarray,
           span: Span, compiled: bool = True):
    """The weights where a window's steps are all nominal, the fit on the actual times where one is not.

    Decided window by window, not for the whole array: a piece of a log then
    filters each sample as the whole log would, and one late timestamp costs
    the slow fit only of the windows it lies in.
    """
    N = t.size
    dq, ddq = _uniform_rows(q, W, order, pos, dt, ends, span, compiled)
    seen = np.r_[0, np.cumsum(jittered)]
    starts = np.arange(N - W + 1)
    bad = seen[starts + W - 1] > seen[starts]  # window s (samples s … s + W − 1) holds a jittered step
    edges = np.diff(np.r_[0, bad.astype(np.int8), 0])
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):  # windows a … b − 1
        part = slice(a, b - 1 + W)
        run_ends = (ends[0] and a == 0, ends[1] and b == N - W + 1)  # the log's ends, fitted there too
        d1, d2 = _nonuniform(t[part], q[:, part], W, order, pos, dt, run_ends)
        keep = slice(0 if run_ends[0] else pos, d1.shape[1] - (0 if run_ends[1] else W - 1 - pos))
        dq[:, part][:, keep], ddq[:, part][:, keep] = d1[:, keep], d2[:, keep]
    return dq, ddq


def _by_segment(t, q, options, half_width, dt, ends, breaks, span: Span, compiled: bool = True):
    """Each stretch between gaps filtered on its own, its ends fitted like a log's ends."""
    dq = np.empty_like(q)
    ddq = np.empty_like(q)
    bounds = np.r_[0, breaks, t.size]
    for k, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        seg = slice(lo, hi)
        if hi - lo < 3:
            dq[:, seg] = ddq[:, seg] = 0.0
            continue
        seg_ends = (ends[0] if k == 0 else True, ends[1] if k == len(bounds) - 2 else True)
        part = span.part(lo, hi)
        if part.wanted[1] <= part.wanted[0]:
            dq[:, seg] = ddq[:, seg] = np.nan  # not wanted
            continue
        dq[:, seg], ddq[:, seg] = savgol_derivatives(t[seg], q[:, seg], options, half_width, dt, -1, seg_ends,
                                                     part.origin, part.wanted, compiled)
    return dq, ddq


def _uniform_rows(q: np.ndarray, W: int, order: int, pos: int, dt: float, ends: tuple[bool, bool],
                  span: Span | None = None, compiled: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Both derivatives of (n, N) rows sampled every ``dt``, evaluated at window position ``pos``."""
    sums = direct_sums(compiled)
    c1 = savgol_weights(W, order, 1, pos, dt)
    c2 = savgol_weights(W, order, 2, pos, dt) if order >= 2 else np.zeros(W)
    q = np.ascontiguousarray(q)
    N = q.shape[1]
    dq = np.empty_like(q)
    ddq = np.empty_like(q)
    how = method(W, order)
    if span is None or (span.origin is None and span.wanted == (0, N)):
        lo, hi = 0, N
    else:
        lo, hi = span.wanted
        for d in (dq, ddq):  # the columns not wanted: never used, make any use loud
            d[:, :lo] = d[:, hi:] = np.nan
    if how == "split":  # within the whole windows
        plan = split_plan(W, order, pos, dt)
        sums.correlate_split(q, plan.moments, plan.offsets, plan.w1, plan.w2, W, pos, plan.span, plan.tile, dq, ddq,
                             max(lo, pos), min(hi, N - (W - 1 - pos)))
    elif how == "fft" and span is not None and span.origin is not None:
        correlate_blocks(q, c1, c2, pos, dq, ddq, span.origin, lo, hi, compiled)
    else:
        sums.correlate_two_range(q, c1, c2, pos, dq, ddq, max(lo, pos), min(hi, N - (W - 1 - pos)))
    # samples without a whole window at their position: the first (last) window, evaluated there
    for wanted, first, count in ((ends[0], 0, pos), (ends[1], N - W, W - 1 - pos)):
        if count == 0:
            continue
        if not wanted:
            blank = slice(first, first + count) if first == 0 else slice(N - count, N)
            dq[:, blank] = ddq[:, blank] = np.nan  # never used: make any use loud
            continue
        at = np.arange(count) if first == 0 else np.arange(W - count, W)
        cols = first + at
        window = np.ascontiguousarray(q[:, first:first + W])
        lo_p, hi_p = int(at[0]), int(at[-1]) + 1
        sums.weigh_windows(window, savgol_matrix(W, order, 1, lo_p, hi_p, dt), dq, int(cols[0]))
        if order >= 2:
            sums.weigh_windows(window, savgol_matrix(W, order, 2, lo_p, hi_p, dt), ddq, int(cols[0]))
        else:
            ddq[:, cols] = 0.0
    return dq, ddq


def _nonuniform(t: np.ndarray, q: np.ndarray, W: int, order: int, pos: int, dt: float,
                ends: tuple[bool, bool] = (True, True)) -> tuple[np.ndarray, np.ndarray]:
    """The fit on the actual sample times, for (n, N) rows, evaluated at window position ``pos``.

    The times are scaled by the nominal window span ``(W − 1) · dt``, not by the
    span of the array's first window: where a piece of the log begins then does
    not change the fit's rounding.
    """
    n, N = q.shape
    scale = float((W - 1) * dt) or 1.0
    dq = np.empty_like(q)
    ddq = np.empty_like(q)
    step = 65536
    tw = np.lib.stride_tricks.sliding_window_view(t, W)  # (N-W+1, W)
    qw = np.lib.stride_tricks.sliding_window_view(q, W, axis=1)  # (n, N-W+1, W)
    for lo in range(0, N - W + 1, step):
        hi = min(N - W + 1, lo + step)
        tau = tw[lo:hi] - t[lo + pos:hi + pos, None]
        coef = _fit_at(tau, np.moveaxis(qw[:, lo:hi], 0, 2), order, scale)  # (M, p+1, n)
        dq[:, lo + pos:hi + pos] = coef[:, 1].T / scale
        ddq[:, lo + pos:hi + pos] = 2.0 * coef[:, 2].T / scale**2 if order >= 2 else 0.0
    for wanted, idx, window in ((ends[0], np.arange(pos), slice(0, W)),
                                (ends[1], np.arange(N - (W - 1 - pos), N), slice(N - W, N))):
        if idx.size == 0:
            continue
        if not wanted:
            dq[:, idx] = ddq[:, idx] = np.nan
            continue
        tau = t[window][None, :] - t[idx, None]
        coef = _fit_at(tau, np.broadcast_to(q[:, window].T, (idx.size, W, n)), order, scale)
        dq[:, idx] = coef[:, 1].T / scale
        ddq[:, idx] = 2.0 * coef[:, 2].T / scale**2 if order >= 2 else 0.0
    return dq, ddq
