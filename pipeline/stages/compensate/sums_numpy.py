"""Compensation's per-sample passes (`ftcollide.stages.compensate.sums`) in plain numpy, for short logs.

The same operations in the same order as the compiled loops: a running sum
is `np.cumsum`'s (one addition after another, as the loop does, not numpy's
pairwise sum), so the results are the same bits (tested).
"""

from __future__ import annotations

import numpy as np


def _sum(values: np.ndarray) -> float:
    """``((0 + v₀) + v₁) + …``: the loop's running sum."""
    return float(np.cumsum(values)[-1]) if values.size else 0.0


def _onto(start: float, values: np.ndarray) -> float:
    """``((start + v₀) + v₁) + …``."""
    return _sum(np.concatenate(([start], values)))


def subtract_stages(residual, bias, grav, iner, use_bias, use_grav, use_iner, sumsq, peak) -> None:
    """The stages subtracted in order, in place, and each one's running statistics folded in (row 0: the raw
    reading)."""
    if residual.shape[1] == 0:
        return
    rows = [0]
    parts = []
    if use_bias:
        parts.append(bias[:, None])
    if use_grav:
        parts.append(grav)
    if use_iner:
        parts.append(iner)
    rows += list(range(1, len(parts) + 1))
    for k, part in zip(rows, [None, *parts], strict=True):
        if part is not None:
            residual -= part
        for i in range(residual.shape[0]):
            v = residual[i]
            sumsq[k, i] += _sum(v * v)
            peak[k, i] = np.fmax.reduce(np.abs(v), initial=peak[k, i])  # a NaN passed over, as in the loop


def offset_sums(grav, iner, residual, f_rest, first, stride, gate2, acc) -> None:
    """`OffsetFit`'s sums over every ``stride``-th sample from ``first`` whose residual force is below the gate."""
    r, g, i = residual[:, first::stride], grav[:, first::stride], iner[:, first::stride]
    keep = r[0] ** 2 + r[1] ** 2 + r[2] ** 2 < gate2
    d0, d1, d2 = (g[k, keep] + i[k, keep] - f_rest[k] for k in range(3))
    m0, m1, m2 = (r[k, keep] for k in range(3, 6))
    dd = d0 * d0 + d1 * d1 + d2 * d2
    terms = (dd - d0 * d0, -(d0 * d1), -(d0 * d2), -(d1 * d0), dd - d1 * d1, -(d1 * d2), -(d2 * d0), -(d2 * d1),
             dd - d2 * d2, m1 * d2 - m2 * d1, m2 * d0 - m0 * d2, m0 * d1 - m1 * d0, m0 * m0 + m1 * m1 + m2 * m2)
    for k, values in enumerate(terms):
        acc[k] = _onto(acc[k], values)
    acc[13] += float(np.count_nonzero(keep))


def scale_sums(grav, iner, residual, first, stride, gate, acc) -> None:
    """`ScaleFit`'s sums per axis over every ``stride``-th sample from ``first``, within the gate (0) or not (1):
    Σp, Σp², Σe, Σe·p, the count and Σe²."""
    for i in range(residual.shape[0]):
        p = grav[i, first::stride] + iner[i, first::stride]
        e = residual[i, first::stride]
        inside = np.abs(e) < gate[i]  # as the loop decides it: a NaN is outside
        for g, sel in ((0, inside), (1, ~inside)):
            pg, eg = p[sel], e[sel]
            for k, values in enumerate((pg, pg * pg, eg, eg * pg)):
                acc[i, g, k] = _onto(acc[i, g, k], values)
            acc[i, g, 4] += float(np.count_nonzero(sel))
            acc[i, g, 5] = _onto(acc[i, g, 5], eg * eg)


def passes(compiled: bool):
    """The module of these passes: the compiled one (loads numba) or this one."""
    if compiled:
        from . import sums
        return sums
    import sys
    return sys.modules[__name__]
