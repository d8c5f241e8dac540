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

Compiled, a piece's blocks are one call that holds no interpreter lock
(`ftcollide.stages.fftblocks`: the joints as a vector's lanes); numpy's own
transform, a block at a time, is the uncompiled path (a short log's, in a
process that has not loaded numba). The transform's length is the cheapest
for the window by `FFT_COST`, measured per length (`fft_cost`).
"""

from __future__ import annotations

from functools import lru_cache
from types import ModuleType

import numpy as np

from .splitfir import split_cost

# shorter windows are summed directly or cut into teeth: faster there (docs/measured.md, "The derivative
# filter's long windows")
FFT_MIN_TAPS = 201
# a block's cost per output at each transform length, in taps of the direct sum, before the window's share of
# the block (×L/(L − W + 1)): the compiled blocks on six rows, one core (`make bench`, "The derivative filter's
# ways"); longer transforms leave the core's cache
FFT_COST = {1024: 91.0, 2048: 101.0, 4096: 118.0, 8192: 141.0, 16384: 164.0}
MAX_FFT_LENGTH = 1 << 16  # the longest transform unless a window needs longer (a block's buffers: 24 MB)
METHODS = ("direct", "split", "fft")  # the ways a window may be summed (`method`): fewer to compare them


@lru_cache(maxsize=256)
def fft_cost(W: int) -> tuple[float, int]:
    """The FFT blocks' cost per output for a ``W``-tap window, in direct taps, at the cheapest transform
    length of at least twice the window, and that length (beyond `FFT_COST`'s lengths, the longest one's cost
    grown with the logarithm)."""
    longest = max(FFT_COST)

    def per_output(L: int) -> float:
        return FFT_COST.get(L, FFT_COST[longest] * np.log2(L) / np.log2(longest)) * L / (L - W + 1)

    lengths = [1 << k for k in range(10, 31) if (1 << k) >= 2 * W]
    lengths = [L for L in lengths if L <= max(MAX_FFT_LENGTH, lengths[0])]  # bounded buffers
    return min((float(per_output(L)), L) for L in lengths)


def method(W: int, order: int) -> str:
    """How a window of ``W`` taps of ``order`` is summed, the cheapest way: ``"direct"`` (`direct_sums`),
    ``"split"`` (cut into teeth, `ftcollide.stages.splitfir`) or ``"fft"`` (blocks fixed on the log's sample
    index). It depends on the window alone, so every piece of a log sums alike."""
    costs = {"direct": float(W), "split": split_cost(W, order)[0], "fft": fft_cost(W)[0]}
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
    """The transform length for a window of ``W`` taps: the cheapest of `FFT_COST`'s (`fft_cost`)."""
    return fft_cost(W)[1]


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
    s0, s1 = k_lo * B - origin, (k_hi + 1) * B - origin
    correlate_two_range(q, c1, c2, pos, d1, d2, first, max(first, s0))
    correlate_two_range(q, c1, c2, pos, d1, d2, min(stop, s1), stop)
    c1b, c2b = np.ascontiguousarray(c1).tobytes(), np.ascontiguousarray(c2).tobytes()
    if compiled:  # a piece's blocks in one call, without the interpreter's lock (`ftcollide.stages.fftblocks`)
        from . import fftblocks
        rows = np.ascontiguousarray(q)
        o1 = d1 if d1.flags.c_contiguous else np.empty_like(rows)
        o2 = d2 if d2.flags.c_contiguous else np.empty_like(rows)
        kernel, unscale = fftblocks.kernel_spectrum(c1b, c2b, L)
        fftblocks.correlate_blocks(rows, kernel, unscale, fftblocks.twiddles(L // 2), fftblocks.twiddles(L), W, pos,
                                   L, origin, k_lo, k_hi, first, stop, o1, o2)
        for out, given in ((o1, d1), (o2, d2)):
            if out is not given:
                given[:, max(first, s0):min(stop, s1)] = out[:, max(first, s0):min(stop, s1)]
        return
    K = np.stack(_spectra(c1b, c2b, L))[:, None, :]  # numba's companion left out: numpy's own transform
    shifted = np.empty((n, L))
    both = np.empty((2, n, L // 2 + 1), dtype=complex)
    for k in range(k_lo, k_hi + 1):
        s = k * B - origin
        seg = q[:, s - pos:s - pos + L]
        np.subtract(seg, seg[:, :1], out=shifted)
        np.multiply(np.fft.rfft(shifted, axis=1), K, out=both)
        out = np.fft.irfft(both, L, axis=-1)  # both derivatives in one call
        a, b = max(s, first), min(s + B, stop)
        d1[:, a:b] = out[0, :, W - 1 + a - s:W - 1 + b - s]
        d2[:, a:b] = out[1, :, W - 1 + a - s:W - 1 + b - s]
