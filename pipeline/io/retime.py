"""Stamps a recorder put on on receipt, put back on the sender's own clock.

A sensor samples at a fixed period on its own clock; a driver that stamps each message when it arrives
adds the transport's jitter (a few tenths of a millisecond is common). At 3 rad/s that shifts the joint
positions interpolated onto each wrench sample enough to put newtons into the residual.

When a stream's first `STEP` stamps scatter about a regular grid by more than `CLEAN` of its period, the
grid is found (its period and phase, from the stamps' periodogram: dropouts and jitter do not disturb it)
and every message is put on it: in steps of `STEP` messages, each stamp gets the index of the grid point
nearest it (a dropout skips the indices it spans) and the grid is refitted by least squares on the last
`WINDOW` messages, so it follows the sender's clock drifting against the recorder's. The steps are
counted from the stream's first message, so any reading of the file gives the same stamps. A stream on a
grid already passes exactly as stamped, without being held back.
"""

from __future__ import annotations

import numpy as np

STEP = 512  # messages put on the grid together (and the first ones, which decide)
WINDOW = 4096  # messages the grid is fitted on: its own error is about the jitter / sqrt(WINDOW)
CLEAN = 0.01  # stamps within this share of the period (rms) of a grid are kept as they are
FAR = 0.3  # stamps scattering more than this share of the period are not one grid: kept, the grid found again


def increasing_indices(x: np.ndarray, floor: float) -> np.ndarray:
    """Strictly increasing integers ``k`` nearest the real indices ``x`` (each above ``floor``): ``k − i`` is
    the isotonic (pool-adjacent-violators) fit of ``x − i``, rounded. A stamp jittered past half a period
    then takes the slot it came from, not its neighbour's, and no error runs on down the stream."""
    y = x - np.arange(x.size)
    means: list[float] = []
    sizes: list[int] = []
    for v in y:
        means.append(float(v))
        sizes.append(1)
        while len(means) > 1 and means[-2] > means[-1]:
            m, n = means.pop(), sizes.pop()
            means[-1] = (means[-1] * sizes[-1] + m * n) / (sizes[-1] + n)
            sizes[-1] += n
    j = np.rint(np.repeat(means, sizes))
    k = j + np.arange(x.size)
    return np.maximum(k, floor + 1 + np.arange(x.size)) if k[0] <= floor else k


def periodogram_grid(rel: np.ndarray, T0: float) -> tuple[float, float]:
    """``(a, b)``: the grid ``a + b·k`` the times ``rel`` (s, in order) lie about, its period ``b`` within 2 % of
    ``T0``: the peak of ``|Σ exp(2πi f t)|`` refined by a parabola, the phase from its angle."""
    span = max(float(rel[-1] - rel[0]), T0)
    f0 = 1.0 / T0
    count = int(0.04 * f0 * span * 8) + 1  # steps of an eighth of the peak's width
    freqs = f0 * (1.0 + np.linspace(-0.02, 0.02, max(count, 3)))
    power = np.abs(np.exp(2j * np.pi * np.outer(freqs, rel)).sum(axis=1))
    i = int(np.clip(np.argmax(power), 1, freqs.size - 2))
    y0, y1, y2 = power[i - 1], power[i], power[i + 1]
    shift = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2) if (y0 - 2 * y1 + y2) != 0 else 0.0
    f = float(freqs[i] + shift * (freqs[1] - freqs[0]))
    phase = float(np.angle(np.exp(2j * np.pi * f * rel).sum()))
    return phase / (2 * np.pi * f), 1.0 / f


class Retimer:
    """Re-times one stream's stamps in order (`push`, then `flush` at its end). After it: ``blocks`` (steps
    re-timed), ``jitter_s`` (their rms scatter about the grid), ``period`` (the grid's, s)."""

    def __init__(self) -> None:
        self.t = np.zeros(0)
        self.ns: np.ndarray | None = None
        self.values: list[np.ndarray] | None = None
        self.jittered: bool | None = None  # decided on the first `STEP` messages
        self.origin = 0.0  # the stream's first stamp: times below are relative to it
        self.origin_ns: int | None = None  # the same in integer ns, when the stream has them
        self.grid: tuple[float, float] | None = None  # (a, b): the grid point k is origin + a + b·k
        self.k_last = -1.0
        self.fit_k = np.zeros(0)
        self.fit_t = np.zeros(0)
        self.blocks = 0
        self.sumsq = 0.0
        self.count = 0

    @property
    def period(self) -> float | None:
        return None if self.grid is None else self.grid[1]

    @property
    def jitter_s(self) -> float:
        return float(np.sqrt(self.sumsq / self.count)) if self.count else 0.0

    def push(self, t: np.ndarray, values: list[np.ndarray], ns: np.ndarray | None):
        """Take the next stamps (in order) with their values; return those done so far, re-timed."""
        self.t = np.concatenate([self.t, t])
        self.ns = ns if self.ns is None else None if ns is None else np.concatenate([self.ns, ns])
        self.values = values if self.values is None else [np.concatenate([a, b])
                                                          for a, b in zip(self.values, values, strict=True)]
        return self._emit(final=False)

    def flush(self):
        return self._emit(final=True)

    def _take(self, n: int):
        assert self.values is not None
        out = (self.t[:n].copy(), [v[:n] for v in self.values], None if self.ns is None else self.ns[:n].copy())
        self.t, self.values = self.t[n:], [v[n:] for v in self.values]
        if self.ns is not None:
            self.ns = self.ns[n:]
        return out

    def _emit(self, final: bool):
        if self.jittered is None and (self.t.size >= STEP or final):
            self._decide()
        if not self.jittered:
            return self._take(self.t.size if self.jittered is not None or final else 0)
        n = self.t.size if final else self.t.size // STEP * STEP
        t, values, ns = self._take(n)
        for lo in range(0, n, STEP):
            self._step(t, ns, lo, min(n, lo + STEP))
        return t, values, ns

    def _decide(self) -> None:
        s = self.t[:STEP]
        if s.size < 16:
            self.jittered = False
            return
        self.origin = float(s[0])
        self.origin_ns = None if self.ns is None else int(self.ns[0])
        T0 = float(np.median(np.diff(s)))
        rel = s - self.origin
        a, b = periodogram_grid(rel, T0)
        k = np.rint((rel - a) / b)
        off = rel - (a + b * k)
        self.jittered = bool(T0 > 0 and CLEAN * b <= np.sqrt(np.mean(off**2)) <= FAR * b)
        self.grid = (a, b)

    def _step(self, t: np.ndarray, ns: np.ndarray | None, lo: int, hi: int) -> None:
        assert self.grid is not None
        a, b = self.grid
        rel = t[lo:hi] - self.origin
        k = increasing_indices((rel - a) / b, self.k_last)
        off = rel - (a + b * k)
        if np.sqrt(np.mean(off**2)) > FAR * b:  # lost the grid (a restart): found again here, kept as stamped
            self.grid = periodogram_grid(rel, b) if rel.size >= 16 else self.grid
            self.fit_k, self.fit_t, self.k_last = np.zeros(0), np.zeros(0), -1.0
            return
        self.fit_k = np.r_[self.fit_k, k][-WINDOW:]
        self.fit_t = np.r_[self.fit_t, rel][-WINDOW:]
        kc = self.fit_k - self.fit_k[0]
        A = np.column_stack([np.ones_like(kc), kc])
        (c, b), *_ = np.linalg.lstsq(A, self.fit_t, rcond=None)
        a = c - b * self.fit_k[0]
        self.grid = (float(a), float(b))
        fitted = a + b * k
        self.sumsq += float(np.sum((rel - fitted) ** 2))
        self.count += k.size
        self.blocks += 1
        self.k_last = float(k[-1])
        t[lo:hi] = self.origin + fitted
        if ns is not None and self.origin_ns is not None:
            ns[lo:hi] = self.origin_ns + np.rint(fitted * 1e9).astype(np.int64)
