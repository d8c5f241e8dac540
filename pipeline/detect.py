"""Collision events from the residual wrench: thresholds with hysteresis, durations, merging.

The residual force norm ``|f|`` is compared with two levels: an event starts
where it rises above the *off* level and reaches the *on* level, and ends
where it falls back below *off*. Runs separated by less than the merge gap
are one event; an event must stay above *on* for a minimum duration. Levels
are absolute (N) or ``k·σ_F``, with ``σ_F`` the noise of ``|f|`` measured on a
contact-free window by the median absolute deviation (robust against a
stray contact in it). The onset is then refined back to where ``|f|`` left
the noise band. Optionally the moment norm (about S's origin) triggers too.

All of it is vectorized over samples: boolean run edges, no per-sample loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError


@dataclass(frozen=True)
class DetectionOptions:
    """How events are found.

    Attributes:
        threshold_n: absolute on-level of ``|f|`` (N); automatic (``k_on σ_F``) when None.
        threshold_off_n: absolute off-level (N); ``k_off σ_F``, or half the on-level, when None.
        k_on, k_off: the automatic levels in units of the force noise ``σ_F``.
        band_k: the noise band the onset is refined back to, in units of ``σ_F``.
        moment_threshold_nm: also trigger on the moment norm above this (N·m).
        min_duration_s: least time above the on-level for an event.
        merge_gap_s: runs closer than this are one event.
        quiet_window_s: contact-free window at the start where noise is measured.
        noise: per-axis noise σ (fx..mz; N, N·m) when known; measured when None.
    """

    threshold_n: float | None = None
    threshold_off_n: float | None = None
    k_on: float = 8.0
    k_off: float = 4.0
    band_k: float = 2.5
    moment_threshold_nm: float | None = None
    min_duration_s: float = 0.005
    merge_gap_s: float = 0.05
    quiet_window_s: float = 0.5
    noise: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.threshold_n is not None and self.threshold_n <= 0:
            raise InputError("--threshold", "", "a threshold above 0 N")
        if self.k_on <= 0 or self.k_off <= 0 or self.k_off > self.k_on:
            raise InputError("--k-on/--k-off", "", "0 < k_off <= k_on")
        if self.noise is not None and len(self.noise) != 6:
            raise InputError("--noise", "", "six standard deviations fx fy fz mx my mz")


@dataclass(frozen=True)
class Noise:
    """Per-axis noise σ of the residual (N, N·m) and where it came from."""

    sigma: np.ndarray
    source: str

    @property
    def force_sigma(self) -> float:
        """σ_F: the RMS of ``|f|`` for zero-mean noise of these per-axis σ."""
        return float(np.sqrt(np.sum(self.sigma[:3] ** 2)))

    @property
    def moment_sigma(self) -> float:
        return float(np.sqrt(np.sum(self.sigma[3:] ** 2)))


@dataclass(frozen=True)
class Event:
    """One detected event: sample indices and times (the log's own time base)."""

    onset: int
    peak: int
    end: int
    t_onset: float
    t_peak: float
    t_end: float
    peak_force_n: float


@dataclass(frozen=True)
class Detection:
    events: list[Event]
    noise: Noise
    on_n: float
    off_n: float
    band_n: float


def estimate_noise(t: np.ndarray, residual: np.ndarray, window_s: float, source: str = "log") -> Noise:
    """Per-axis σ from the median absolute deviation over the first ``window_s`` seconds.

    Args:
        t: (N,) times.
        residual: (6, N) residual wrench.

    Raises:
        InputError: fewer than 20 samples in the window.
    """
    inside = t < t[0] + window_s
    if inside.sum() < 20:
        raise InputError(source, "", f"at least 20 samples in the {window_s:g} s quiet window at the start "
                         "to measure the noise (or give --noise)")
    w = residual[:, inside]
    dev = w - np.median(w, axis=1, keepdims=True)
    # A sensor quantized coarser than its noise (0.03 % FS of a large range) puts most
    # samples on one level, and the median absolute deviation collapses to ~0. So: the
    # standard deviation after dropping the largest 1 % of deviations (robust to spikes),
    # divided by 0.9697, the standard deviation of a normal truncated at its 99 % quantile.
    cut = np.quantile(np.abs(dev), 0.99, axis=1, keepdims=True)
    kept = np.where(np.abs(dev) <= cut, dev, np.nan)
    sigma = np.sqrt(np.nanmean(kept**2, axis=1)) / 0.9697
    return Noise(sigma, f"trimmed standard deviation over the first {window_s:g} s")


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (inclusive) indices of the runs of True in ``mask``."""
    d = np.diff(mask.astype(np.int8), prepend=0, append=0)
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1


def detect_events(t: np.ndarray, residual: np.ndarray, options: DetectionOptions = DetectionOptions(),
                  noise: Noise | None = None, source: str = "log") -> Detection:
    """Find collision events in a residual wrench.

    Args:
        t: (N,) sample times (s).
        residual: (6, N) residual wrench (fx..mz), any frame (the force norm is frame-free).
        options: levels, durations, windows.
        noise: the residual's noise; measured on the quiet window when None.

    Returns:
        The events in time order, with the noise and levels used.
    """
    if noise is None:
        if options.noise is not None:
            noise = Noise(np.asarray(options.noise, dtype=float), "given")
        else:
            noise = estimate_noise(t, residual, options.quiet_window_s, source)
    sf = noise.force_sigma
    on = options.threshold_n if options.threshold_n is not None else options.k_on * sf
    if options.threshold_off_n is not None:
        off = options.threshold_off_n
    elif options.threshold_n is not None:
        off = 0.5 * on
    else:
        off = options.k_off * sf
    off = min(off, on)
    band = min(options.band_k * sf, off)
    fnorm = np.sqrt(np.einsum("ij,ij->j", residual[:3], residual[:3]))
    above_off = fnorm > off
    above_on = fnorm > on
    if options.moment_threshold_nm is not None:
        mnorm = np.sqrt(np.einsum("ij,ij->j", residual[3:], residual[3:]))
        m_off = 0.5 * options.moment_threshold_nm
        above_off |= mnorm > m_off
        above_on |= mnorm > options.moment_threshold_nm
    starts, ends = _runs(above_off)
    if starts.size == 0:
        return Detection([], noise, on, off, band)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    # merge runs separated by less than the merge gap
    gaps = t[starts[1:]] - t[ends[:-1]]
    keep_break = np.r_[True, gaps >= options.merge_gap_s]
    m_starts = starts[keep_break]
    m_ends = ends[np.r_[keep_break[1:], True]]
    # samples above the on-level within each merged event
    cum = np.cumsum(above_on.astype(np.int64))
    on_count = cum[m_ends] - np.r_[0, cum][m_starts]
    valid = on_count * dt >= options.min_duration_s - 1e-12
    m_starts, m_ends = m_starts[valid], m_ends[valid]
    # onset: back to the last sample inside the noise band before the rise
    quiet = np.flatnonzero(fnorm <= band)
    pos = np.searchsorted(quiet, m_starts) - 1
    onsets = np.where(pos >= 0, quiet[np.maximum(pos, 0)] + 1, 0) if quiet.size else np.zeros_like(m_starts)
    events = []
    for s, e, o in zip(m_starts, m_ends, onsets, strict=True):
        p = s + int(np.argmax(fnorm[s:e + 1]))
        events.append(Event(int(o), int(p), int(e), float(t[o]), float(t[p]), float(t[e]), float(fnorm[p])))
    return Detection(events, noise, float(on), float(off), float(band))
