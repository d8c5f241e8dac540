"""The derivative filter's long windows by FFT, in blocks fixed on the log's sample index; and which way
each window is summed (`method`).

A tuned Savitzky–Golay window can be long (0.45 s at 1 kHz: 451 taps), and the
direct sum (`ftcollide.stages.fir`) costs its length per sample. Cut into
teeth (`ftcollide.stages.splitfir`) it costs about its square root times the
order; here a block of ``B`` consecutive outputs is one FFT convolution of
length ``L = B + W − 1`` (overlap-save), whose cost per sample grows with
``log L`` alone: the cheapest for long windows of high order.

What keeps compensation bit-identical for any chunking: block ``k`` always
holds the log's samples ``k·B … k·B + B − 1`` and is transformed from exactly
the samples its windows cover, with the same shape, whatever piece of the log
it is computed in. An output is taken from its block only where the block's
samples all lie inside the array (one stretch between gaps, within a piece's
margins, which reach a whole block beyond its samples: `block_margin`); the
outputs near the array's edges come from the direct sum. Which outputs those
are depends on the log's ends and gaps alone, never on where a piece starts.

Each block is shifted by its first sample before the transform: the derivative
weights sum to zero, so the shift changes nothing but the rounding, which then
scales with the motion within the block rather than with the joint angle.
"""

from __future__ import annotations

from functools import lru_cache
from types import ModuleType

import numpy as np

from .splitfir import split_cost

# shorter windows are summed directly or cut into teeth: faster there (docs/measured.md, "The derivative
# filter's long windows")
FFT_MIN_TAPS = 201
FFT_TAPS = 205  # an FFT block's cost per output, in taps of the direct sum (ibid.: 209 measured at 451 taps)
METHODS = ("direct", "split", "fft")  # the ways a window may be summed (`method`): fewer to compare them


def method(W: int, order: int) -> str:
    """How a window of ``W`` taps of ``order`` is summed, the cheapest way: ``"direct"`` (`direct_sums`),
    ``"split"`` (cut into teeth, `ftcollide.stages.splitfir`) or ``"fft"`` (blocks fixed on the log's sample
    index). It depends on the window alone, so every piece of a log sums alike."""
    costs = {"direct": float(W), "split": split_cost(W, order)[0], "fft": float(FFT_TAPS)}
    if W < FFT_MIN_TAPS:
        del costs["fft"]
    allowed = [m for m in costs if m in METHODS] or ["direct"]
    return min(allowed, key=costs.__getitem__)


def direct_sums(compiled: bool = True) -> ModuleType:
    """The direct sums: compiled (`ftcollide.stages.fir`, which loads numba) or plain numpy
    (`ftcollide.stages.fir_numpy`, for logs too short to be worth loading it)."""
    if compiled:
        from . import fir
        return fir
    from . import fir_numpy
    return fir_numpy


def fft_length(W: int) -> int:
    """The transform length for a window of ``W`` taps: a power of two of about sixteen windows, within
    2,048 … 16,384 (longer ones leave the cache; shorter ones spend more of each block on the window)."""
    return int(np.clip(1 << int(np.ceil(np.log2(16 * W))), 2048, 16384))


def block_length(W: int, order: int) -> int:
    """Outputs per block (0 where the window is not summed by FFT)."""
    return fft_length(W) - W + 1 if method(W, order) == "fft" else 0


def block_margin(W: int, order: int) -> int:
    """Samples of context a piece needs on each side, beyond the window's own, for its outputs to come from
    whole blocks (0 where the window is not summed by FFT)."""
    return fft_length(W) if method(W, order) == "fft" else 0


@lru_cache(maxsize=64)
def _spectra(c1: bytes, c2: bytes, L: int) -> tuple[np.ndarray, np.ndarray]:
    k1 = np.frombuffer(c1)[::-1]
    k2 = np.frombuffer(c2)[::-1]
    return np.fft.rfft(k1, L), np.fft.rfft(k2, L)


def correlate_blocks(q: np.ndarray, c1: np.ndarray, c2: np.ndarray, pos: int, d1: np.ndarray, d2: np.ndarray,
                     origin: int, first: int, stop: int, compiled: bool = True) -> None:
    """``d1[k, i] = Σ_j c1[j] q[k, i − pos + j]`` (``d2`` with ``c2``) for ``first ≤ i < stop``, within the
    whole windows of ``q`` (n, N), whose column 0 is the log's sample ``origin``; the outputs without a whole
    block by the direct sums (`direct_sums`)."""
    correlate_two_range = direct_sums(compiled).correlate_two_range
    W = c1.shape[0]
    n, N = q.shape
    last = N - (W - 1 - pos)  # one past the last output with a whole window
    first, stop = max(first, pos), min(stop, last)
    if stop <= first:
        return
    if W < FFT_MIN_TAPS:
        correlate_two_range(q, c1, c2, pos, d1, d2, first, stop)
        return
    L = fft_length(W)
    B = L - W + 1
    k_min = -(-(origin + pos) // B)  # the first block whose inputs all lie in the array
    k_max = (origin + last - B) // B  # the last one
    k_lo = max(k_min, (origin + first) // B)
    k_hi = min(k_max, (origin + stop - 1) // B)
    if k_hi < k_lo:
        correlate_two_range(q, c1, c2, pos, d1, d2, first, stop)
        return
    if compiled:
        import scipy.fft as sfft  # here: its import is a fifth of a second that short logs do not need
    else:
        sfft = np.fft  # numba's companion left out too: numpy's own transform (other last bits)
    s0, s1 = k_lo * B - origin, (k_hi + 1) * B - origin
    correlate_two_range(q, c1, c2, pos, d1, d2, first, max(first, s0))
    correlate_two_range(q, c1, c2, pos, d1, d2, min(stop, s1), stop)
    K1, K2 = _spectra(np.ascontiguousarray(c1).tobytes(), np.ascontiguousarray(c2).tobytes(), L)
    for k in range(k_lo, k_hi + 1):
        s = k * B - origin
        seg = q[:, s - pos:s - pos + L]
        X = sfft.rfft(seg - seg[:, :1], axis=1)
        a, b = max(s, first), min(s + B, stop)
        d1[:, a:b] = sfft.irfft(X * K1, L, axis=1)[:, W - 1 + a - s:W - 1 + b - s]
        d2[:, a:b] = sfft.irfft(X * K2, L, axis=1)[:, W - 1 + a - s:W - 1 + b - s]
