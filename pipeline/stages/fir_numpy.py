"""The derivative filter's sums of `ftcollide.stages.fir` in plain numpy, for logs too short to load compiled code.

Loading numba and its cached kernels takes about 0.9 s of a process's start
(docs/measured.md, "Start-up"), more than a short log's samples take in numpy.
These functions have the compiled ones' signatures and meaning. Each output
is ``Σ_j c[j] · x[i − pos + j]`` summed in the order of ``j``, every product
rounded before it is added (numpy has no fused multiply-add): its bits depend
on the weights and the samples alone, so any chunking gives the same bits, as
with the compiled sums; they differ from those in the last bits only.
"""

from __future__ import annotations

import numpy as np


def correlate_two_range(q, c1, c2, pos, d1, d2, first, stop) -> None:
    """``d1[k, i] = Σ_j c1[j] q[k, i − pos + j]`` (``d2`` with ``c2``) for ``first ≤ i < stop``."""
    count = stop - first
    if count <= 0:
        return
    a = np.zeros((q.shape[0], count))
    b = np.zeros_like(a)
    product = np.empty_like(a)
    base = first - pos
    for j in range(c1.shape[0]):
        x = q[:, base + j:base + j + count]
        a += np.multiply(x, c1[j], out=product)
        b += np.multiply(x, c2[j], out=product)
    d1[:, first:stop] = a
    d2[:, first:stop] = b


def weigh_windows(x, m, out, first) -> None:
    """``out[k, first + c] = Σ_j m[c, j] · x[k, j]``, summed in the order of ``j`` (not a matrix product: BLAS
    splits the sum by its thread count)."""
    acc = np.zeros((x.shape[0], m.shape[0]))
    for j in range(x.shape[1]):
        acc += x[:, j, None] * m[None, :, j]
    out[:, first:first + m.shape[0]] = acc


def correlate_at(q, c1, c2, pos, points) -> tuple[np.ndarray, np.ndarray]:
    """Filters of one window length at the samples ``points`` of the rows ``q`` (n, N) only, each with a whole
    window there: ``c1`` and ``c2`` (F, W) are F filters' weights; returns ``d1[f, k, m] = Σ_j c1[f, j]
    q[k, points[m] − pos + j]`` and ``d2`` with ``c2``, each (F, n, P). The windows are gathered once for all
    F (the tuning tries several orders of each length); not BLAS, so the bits do not depend on its threads."""
    windows = q[:, points[:, None] - pos + np.arange(c1.shape[1])]  # (n, P, W)
    return np.einsum("kpw,fw->fkp", windows, c1), np.einsum("kpw,fw->fkp", windows, c2)


def correlate_split(q, moments, offsets, w1, w2, W, pos, span, tile, d1, d2, first, stop) -> None:
    """`ftcollide.stages.fir.correlate_split`: a window cut into teeth (`ftcollide.stages.splitfir`), both passes
    summed over their taps in order, ``tile`` outputs at a time."""
    n = q.shape[0]
    rows, M = moments.shape
    for i0 in range(first, stop, tile):
        count = min(tile, stop - i0)
        s_lo = i0 - pos
        needed = count + span - tile  # first-pass outputs the tile needs
        z = np.zeros((n, rows * span + tile + W))
        for m in range(rows):
            acc = np.zeros((n, needed))
            for j in range(M):
                acc += moments[m, j] * q[:, s_lo + j:s_lo + j + needed]
            z[:, m * span:m * span + needed] = acc
        z[:, rows * span:rows * span + count + W - 1] = q[:, s_lo:s_lo + count + W - 1]
        a = np.zeros((n, count))
        b = np.zeros_like(a)
        for t in range(offsets.shape[0]):
            x = z[:, offsets[t]:offsets[t] + count]
            a += w1[t] * x
            b += w2[t] * x
        d1[:, i0:i0 + count] = a
        d2[:, i0:i0 + count] = b
