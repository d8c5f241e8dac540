"""Long derivative windows in two short passes: the window cut into teeth, each tooth's moments summed once.

A Savitzky–Golay weight is a polynomial of the tap's place in the window, of
the fit's order ``p`` at most. Cut the ``W`` taps into ``P`` teeth of ``M``
(tap ``j = a·M + b``) and ``r = W − P·M`` taps left over. Around tooth ``a``'s
centre ``X_a`` the polynomial's Taylor series in the offset ``β_b`` within
the tooth is exact, ``c(X_a + β_b) = Σ_m G_m(a) β_b^m``, so

    Σ_j c_j x[i + j] = Σ_m Σ_a G_m(a) S_m[i + a·M] + Σ_{j ≥ P·M} c_j x[i + j],
    S_m[s] = Σ_b β_b^m x[s + b]:

``p + 1`` moment filters of ``M`` taps over the samples (shared by both
derivatives), then ``(p + 1)·P`` taps over the moments and ``r`` over the
samples, for the two derivatives at once. About ``M·(p + 1)/2 + (p + 1)·P + r``
two-filter multiply-adds per output where the direct sum takes ``W``: 93
against 451 for 0.45 s at 1 kHz, order 2, the tiles' bookkeeping besides
(`split_cost`; the speeds are in docs/measured.md, "The derivative filter's
long windows").

Every sum runs over its taps in a fixed order with fused multiply-adds
(`ftcollide.stages.fir.correlate_split`), so an output's bits depend on the
samples and the weights alone, never on where a piece of the log starts: no
blocks to align, no margins beyond the window's own. The rounding is that
of a direct sum (the β's are small, the G's the weights' own size): against
a long-double reference the outputs are as close as the direct sums' are
(`make bench`, and tested).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from math import factorial

import numpy as np
from numpy.polynomial import legendre

TILE_OUTPUTS = 8192  # outputs computed together: their moments (``(p + 1)`` rows of them) stay in the cache
OVERHEAD_TAPS = 20  # what a tile's bookkeeping costs per output, in two-filter taps (measured: `make bench`)


@lru_cache(maxsize=256)
def split_cost(W: int, order: int) -> tuple[float, int]:
    """Two-filter taps per output of the cheapest cut of a ``W``-tap window of ``order``, and its tooth ``M``."""
    p = min(order, W - 1)
    passes = (p + 1) / 2  # moment filters go two at a time (an odd one alone, at half the cost)
    best = (float("inf"), 0)
    for M in range(2, W // 2 + 1):
        P = W // M
        cost = passes * M * (1 + (P - 1) * M / TILE_OUTPUTS) + (p + 1) * P + (W - P * M) + OVERHEAD_TAPS
        best = min(best, (cost, M))
    return best


@dataclass(frozen=True)
class SplitPlan:
    """A window cut into teeth: the first pass's moment filters and the second pass's taps.

    ``moments`` (``p + 1`` rows of M taps) are ``β_b^m``; ``offsets`` place
    each second-pass tap in a tile's buffer (moment ``m`` of tooth ``a`` at
    ``m·span + a·M``, a leftover tap ``j`` at ``(p + 1)·span + j``); ``w1``
    and ``w2`` are its weights for the first and second derivative.
    """

    W: int
    pos: int
    moments: np.ndarray
    offsets: np.ndarray
    w1: np.ndarray
    w2: np.ndarray
    span: int  # first-pass outputs a tile needs
    tile: int  # outputs computed together


def _fit_polynomial(W: int, order: int, deriv: int, pos: int, dt: float) -> np.ndarray:
    """Legendre coefficients, over the window scaled to [-1, 1], of the weights of `savgol_weights`."""
    half = 0.5 * (W - 1)
    x = (np.arange(W) - half) / half
    _, R = np.linalg.qr(legendre.legvander(x, order))
    at = (pos - half) / half
    row = np.array([legendre.legval(at, legendre.legder(np.eye(order + 1)[k], deriv)) if deriv <= k else 0.0
                    for k in range(order + 1)])
    return np.linalg.solve(R, np.linalg.solve(R.T, row)) / (half * dt) ** deriv


@lru_cache(maxsize=64)
def split_plan(W: int, order: int, pos: int, dt: float, M: int | None = None) -> SplitPlan:
    """Both derivatives' weights at window position ``pos`` (``savgol_weights``) cut into teeth of ``M``
    (the cheapest by default)."""
    p = min(order, W - 1)
    if M is None:
        M = split_cost(W, p)[1]
    P = W // M
    half = 0.5 * (W - 1)
    rows = p + 1
    moments = np.zeros((rows, M))
    beta = (np.arange(M) - 0.5 * (M - 1)) / half
    for m in range(p + 1):
        moments[m] = beta**m
    span = TILE_OUTPUTS + (P - 1) * M
    centres = (np.arange(P) * M + 0.5 * (M - 1) - half) / half
    fits = [_fit_polynomial(W, p, d, pos, dt) if d <= p else np.zeros(p + 1) for d in (1, 2)]
    offsets, w1, w2 = [], [], []
    for m in range(p + 1):
        taylor = [legendre.legder(g, m) / factorial(m) if m else g for g in fits]
        for a in range(P):
            offsets.append(m * span + a * M)
            w1.append(legendre.legval(centres[a], taylor[0]))
            w2.append(legendre.legval(centres[a], taylor[1]))
    for j in range(P * M, W):
        offsets.append(rows * span + j)
        w1.append(legendre.legval((j - half) / half, fits[0]))
        w2.append(legendre.legval((j - half) / half, fits[1]))
    arrays = [np.ascontiguousarray(a, dtype=d) for a, d in ((moments, float), (offsets, np.int64), (w1, float),
                                                            (w2, float))]
    for array in arrays:
        array.setflags(write=False)
    return SplitPlan(W, pos, arrays[0], arrays[1], arrays[2], arrays[3], span, TILE_OUTPUTS)
