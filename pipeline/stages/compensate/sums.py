"""Compensation's per-sample passes, compiled (numba): the stages subtracted, and the checks' sums.

Their plain numpy twins, for logs too short to be worth loading numba, are
`ftcollide.stages.compensate.sums_numpy`: the same operations in the same
order, so the same bits (tested). `passes` picks one.
"""

from __future__ import annotations

from numba import njit


@njit(cache=True, nogil=True)
def subtract_stages(residual, bias, grav, iner, use_bias, use_grav, use_iner, sumsq, peak):  # pragma: no cover
    # The stages subtracted in order, in place, and each one's running statistics (row 0: the raw
    # reading) folded in, in one pass over each axis. The same operations in the same order as
    # subtracting whole arrays: the same bits.
    for i in range(residual.shape[0]):
        row = residual[i]
        b = bias[i]
        s0 = s1 = s2 = s3 = 0.0
        m0, m1, m2, m3 = peak[0, i], 0.0, 0.0, 0.0
        k1 = 1
        k2 = k1 + (1 if use_bias else 0)
        k3 = k2 + (1 if use_grav else 0)
        if use_bias:
            m1 = peak[k1, i]
        if use_grav:
            m2 = peak[k2, i]
        if use_iner:
            m3 = peak[k3, i]
        for j in range(row.shape[0]):
            v = row[j]
            s0 += v * v
            m0 = max(m0, abs(v))
            if use_bias:
                v = v - b
                s1 += v * v
                m1 = max(m1, abs(v))
            if use_grav:
                v = v - grav[i, j]
                s2 += v * v
                m2 = max(m2, abs(v))
            if use_iner:
                v = v - iner[i, j]
                s3 += v * v
                m3 = max(m3, abs(v))
            row[j] = v
        sumsq[0, i] += s0
        peak[0, i] = m0
        if use_bias:
            sumsq[k1, i] += s1
            peak[k1, i] = m1
        if use_grav:
            sumsq[k2, i] += s2
            peak[k2, i] = m2
        if use_iner:
            sumsq[k3, i] += s3
            peak[k3, i] = m3


@njit(cache=True, nogil=True)
def offset_sums(grav, iner, residual, f_rest, first, stride, gate2, acc):  # pragma: no cover - compiled
    # Over every stride-th sample whose residual force is below the gate: Σ (|Δf|² I − Δf Δfᵀ),
    # Σ m × Δf, Σ |m|² and the count (`OffsetFit`), Δf the model's force less the rest pose's.
    for j in range(first, residual.shape[1], stride):
        fr = residual[0, j] ** 2 + residual[1, j] ** 2 + residual[2, j] ** 2
        if fr >= gate2:
            continue
        d0 = grav[0, j] + iner[0, j] - f_rest[0]
        d1 = grav[1, j] + iner[1, j] - f_rest[1]
        d2 = grav[2, j] + iner[2, j] - f_rest[2]
        m0, m1, m2 = residual[3, j], residual[4, j], residual[5, j]
        dd = d0 * d0 + d1 * d1 + d2 * d2
        acc[0] += dd - d0 * d0
        acc[1] -= d0 * d1
        acc[2] -= d0 * d2
        acc[3] -= d1 * d0
        acc[4] += dd - d1 * d1
        acc[5] -= d1 * d2
        acc[6] -= d2 * d0
        acc[7] -= d2 * d1
        acc[8] += dd - d2 * d2
        acc[9] += m1 * d2 - m2 * d1
        acc[10] += m2 * d0 - m0 * d2
        acc[11] += m0 * d1 - m1 * d0
        acc[12] += m0 * m0 + m1 * m1 + m2 * m2
        acc[13] += 1.0


@njit(cache=True, nogil=True)
def scale_sums(grav, iner, residual, first, stride, gate, acc):  # pragma: no cover - compiled
    # per axis, over every stride-th sample, the residual within the gate (0) or not (1): Σp, Σp², Σe, Σe·p,
    # the count and Σe², p the model's wrench, e the residual
    for i in range(residual.shape[0]):
        for j in range(first, residual.shape[1], stride):
            p = grav[i, j] + iner[i, j]
            e = residual[i, j]
            g = 0 if abs(e) < gate[i] else 1
            acc[i, g, 0] += p
            acc[i, g, 1] += p * p
            acc[i, g, 2] += e
            acc[i, g, 3] += e * p
            acc[i, g, 4] += 1.0
            acc[i, g, 5] += e * e
