"""Whether the residual rings after contacts: a mount mode the model does not state, found on a run's events.

A push or an impact on an arm whose mount has a mode (`ftcollide.robot.mount`)
leaves the residual ringing at the mode's frequency: in the events' windows,
the residual's spectrum has a peak there that the contact-free stretches do
not have (the sensor's noise and mains hum are in both, and divide out).
The peak's frequency is the mode's; the damping is that of the damped sine
that best fits the events' tails (after each event's end, where the contact
has let go and the mount rings on by itself).

On a MuJoCo cell with an 18 Hz mode, damping 0.05 and ten pushes, this found
18.01 Hz and 0.051, the peak 31.5 dB above its neighbourhood (18.16 Hz, 0.051
on 30 pushes in 20 minutes); on the rigid demo cell, no peak.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..robot.mount import MountMode

LOW_HZ = 5.0  # a mount mode below this is not told from the contacts' own spectrum
MIN_EXCESS_DB = 15.0  # a peak this far above its neighbourhood is a mode
MIN_EVENTS = 3
TAIL_S = 0.5  # the tail fitted after each event's end
PAD = 4096  # the transform length: 0.24 Hz bins at 1 kHz


@dataclass(frozen=True)
class Ringing:
    """A mode the residual rings with: frequency, damping, how far its peak stands out, and on how many events."""

    frequency_hz: float
    damping: float
    excess_db: float
    events: int

    def mode(self) -> MountMode:
        """The mode to state in the model file, to the digits the spectrum and the tails can tell."""
        return MountMode(round(self.frequency_hz, 2), round(self.damping, 3))


def _spectrum(t: np.ndarray, f: np.ndarray, windows: list[tuple[float, float]]) -> tuple[np.ndarray, int]:
    """The summed power spectrum of the force residual ``f`` (3, N) over the windows (Hann, mean removed)."""
    out = np.zeros(PAD // 2 + 1)
    used = 0
    for a_t, b_t in windows:
        a, b = np.searchsorted(t, [a_t, b_t])
        if b - a < 32:
            continue
        x = f[:, a:b] - f[:, a:b].mean(axis=1, keepdims=True)
        out += (np.abs(np.fft.rfft(x * np.hanning(b - a), PAD, axis=1)) ** 2).sum(axis=0)
        used += 1
    return out, used


def find_ringing(t: np.ndarray, force: np.ndarray, events: list[tuple[float, float]]) -> Ringing | None:
    """The mode the force residual (3, N) at times ``t`` rings with in the windows of ``events``
    (``(onset, end)`` each, s), or None when it does not (or there are too few events to tell)."""
    if len(events) < MIN_EVENTS or t.size < 1000:
        return None
    dt = float(np.median(np.diff(t)))
    fs = 1.0 / dt
    spans = [(a - 0.05, b + TAIL_S) for a, b in events]
    busy, used = _spectrum(t, force, spans)
    # as many contact-free windows, of the same lengths, midway between events
    gaps = [(spans[k][1], spans[k + 1][0]) for k in range(len(spans) - 1)] + [(spans[-1][1], float(t[-1]))]
    quiet_windows = [((lo + hi) / 2 - (b - a) / 2, (lo + hi) / 2 + (b - a) / 2)
                     for (lo, hi), (a, b) in zip(gaps, spans, strict=False) if hi - lo > b - a]
    quiet, quiet_used = _spectrum(t, force, quiet_windows)
    if used < MIN_EVENTS or quiet_used < 2:
        return None
    freq = np.fft.rfftfreq(PAD, dt)
    band = (freq >= LOW_HZ) & (freq <= 0.4 * fs)
    ratio = np.log((busy[band] / used) / np.maximum(quiet[band] / quiet_used, 1e-300))
    fb = freq[band]
    trend = np.polyval(np.polyfit(np.log(fb), ratio, 2), np.log(fb))
    excess = ratio - trend
    k = int(np.argmax(excess))
    excess_db = float(10.0 * excess[k] / np.log(10.0))
    if excess_db < MIN_EXCESS_DB:
        return None
    f0 = float(fb[k])
    if 0 < k < fb.size - 1:  # the peak between bins
        y0, y1, y2 = excess[k - 1], excess[k], excess[k + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            f0 += 0.5 * (y0 - y2) / den * float(fb[1] - fb[0])
    return Ringing(f0, _tail_damping(t, force, events, f0), excess_db, used)


def _tail_damping(t: np.ndarray, force: np.ndarray, events: list[tuple[float, float]], f0: float) -> float:
    """The damping of the damped sine at ``f0`` that best fits the events' tails (least squares, on a grid)."""
    wd = 2 * np.pi * f0
    tails = []
    for _onset, end in events:
        a, b = np.searchsorted(t, [end, end + TAIL_S])
        if b - a >= 32:
            tails.append((t[a:b] - t[a], force[:, a:b]))
    best, chosen = np.inf, 0.05
    for zeta in np.geomspace(0.005, 0.7, 80):
        decay = zeta * wd / np.sqrt(1.0 - zeta**2)
        sse = 0.0
        for tt, x in tails:
            basis = np.stack([np.exp(-decay * tt) * np.cos(wd * tt), np.exp(-decay * tt) * np.sin(wd * tt),
                              np.ones_like(tt), tt], axis=1)
            coef, *_ = np.linalg.lstsq(basis, x.T, rcond=None)
            sse += float(np.sum((x.T - basis @ coef) ** 2))
        if sse < best:
            best, chosen = sse, float(zeta)
    return chosen
