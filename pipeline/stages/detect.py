"""Collision events from the residual wrench: thresholds with hysteresis, durations, merging.

The residual force norm ``|f|`` is compared with two levels: an event starts
where it rises above the *off* level and reaches the *on* level, and ends
where it falls back below *off*. Runs separated by less than the merge gap
are one event; an event must stay above *on* for a minimum duration. Levels
are absolute (N) or ``k·σ_F``, with ``σ_F`` the noise of ``|f|`` measured on a
contact-free window at the start by a standard deviation with the largest
1 % of deviations left out (robust against spikes; the median absolute
deviation collapses on a coarsely quantized sensor). The onset is then refined back to where ``|f|`` left
the noise band. Optionally the moment norm (about S's origin) triggers too.

All of it is vectorized over samples: boolean run edges, no per-sample loop.
`StreamingDetector` gives the same events from a log fed chunk by chunk (its
state between chunks is the open run and the event being merged), so logs of
any length run in bounded memory.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..base.errors import InputError, option
from ..io.logs import PERIOD_SAMPLES, time_unit_hint
from .options import DetectionOptions  # noqa: F401  (the stage's own options)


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
    alarm: int = -1  # the sample at which a detector seeing only the past fires (see `alarm_count`)
    t_alarm: float | None = None


def alarm_count(options: DetectionOptions, dt: float) -> int:
    """Samples above the on-level an event needs before it is one: the alarm is raised at the last of them.

    An online monitor fires as soon as the event is certain, i.e. when its time
    above the on-level first reaches ``min_duration_s``; nothing later (the
    peak, the end, the refined onset) enters the alarm time.
    """
    return max(1, int(np.ceil((options.min_duration_s - 1e-12) / dt - 1e-9)))


@dataclass(frozen=True)
class Detection:
    events: list[Event]
    noise: Noise
    on_n: float
    off_n: float
    band_n: float
    shifts: list = field(default_factory=list)  # baseline shifts and payload changes (`ftcollide.stages.baseline`)
    baseline_mode: str = "constant"
    model_fit: Any = None  # the residual against the noise over the log (`ftcollide.stages.fit.ModelFit`)


NOISE_FLOOR_REL = 2e-4  # of the robot's weight (N) and of its weight times 0.1 m (N·m): the least σ taken
ONSET_LOOKBACK_S = 0.5  # an onset is refined back at most this far, and never into the previous event


def noise_floor(weight_n: float) -> np.ndarray:
    """The least per-axis σ (N, N·m) for a robot of this weight: a noise-free log must not give σ ≈ 0."""
    return np.r_[np.full(3, NOISE_FLOOR_REL * weight_n), np.full(3, NOISE_FLOOR_REL * 0.1 * weight_n)]


def quantization_step(w: np.ndarray) -> np.ndarray:
    """Per axis, the step of a quantized signal (its smallest gap between distinct levels), else 0."""
    steps = np.zeros(w.shape[0])
    for k in range(w.shape[0]):
        levels = np.unique(w[k])
        if 1 < levels.size <= max(2, w.shape[1] // 4):  # few distinct levels: quantized
            steps[k] = float(np.min(np.diff(levels)))
    return steps


def estimate_noise(t: np.ndarray, residual: np.ndarray, window_s: float, source: str = "log",
                   floor: np.ndarray | None = None) -> Noise:
    """Per-axis σ from a trimmed standard deviation over the first ``window_s`` seconds, floored.

    The floor is the larger of a quantization step's σ (step / √12, when the
    window shows one) and ``floor`` (`noise_floor`): a simulation without
    noise, or a sensor quieter than its own resolution, would otherwise give
    σ ≈ 0 and levels no real log can stay under.

    Args:
        t: (N,) times.
        residual: (6, N) residual wrench.
        floor: the least σ per axis (N, N·m).

    Raises:
        InputError: fewer than 20 samples in the window.
    """
    inside = t < t[0] + window_s
    if inside.sum() < 20:
        step = float(np.median(np.diff(t[:101]))) if t.size > 1 else 0.0
        hint = (f"; the samples are {step:g} s apart: {time_unit_hint(step)}"
                if step >= 0.5 * window_s else f" (or give {option('detection.noise')})")
        raise InputError(source, "", f"at least 20 samples in the {window_s:g} s quiet window at the start "
                         f"to measure the noise{hint}")
    w = residual[:, inside]
    dev = w - np.median(w, axis=1, keepdims=True)
    # A sensor quantized coarser than its noise (0.03 % FS of a large range) puts most
    # samples on one level, and the median absolute deviation collapses to ~0. So: the
    # standard deviation after dropping the largest 1 % of deviations (robust to spikes),
    # divided by 0.9697, the standard deviation of a normal truncated at its 99 % quantile.
    cut = np.quantile(np.abs(dev), 0.99, axis=1, keepdims=True)
    kept = np.where(np.abs(dev) <= cut, dev, np.nan)
    sigma = np.sqrt(np.nanmean(kept**2, axis=1)) / 0.9697
    least = quantization_step(w) / np.sqrt(12.0)
    if floor is not None:
        least = np.maximum(least, floor)
    source = f"trimmed standard deviation over the first {window_s:g} s"
    if np.any(sigma < least):
        source += f" (floored on {int(np.sum(sigma < least))} axes: quantization step or {NOISE_FLOOR_REL:g} of the " \
                  "robot's weight)"
    return Noise(np.maximum(sigma, least), source)




def sample_period(t: np.ndarray) -> float:
    """Median time step over the first `PERIOD_SAMPLES` steps (1 s for a single sample)."""
    return float(np.median(np.diff(t[: PERIOD_SAMPLES + 1]))) if t.size > 1 else 1.0


def levels(options: DetectionOptions, noise: Noise) -> tuple[float, float, float]:
    """The on-level, off-level and onset band (N) for this noise."""
    sf = noise.force_sigma
    on = options.threshold_n if options.threshold_n is not None else options.k_on * sf
    if options.threshold_off_n is not None:
        off = options.threshold_off_n
    elif options.threshold_n is not None:
        off = 0.5 * on
    else:
        off = options.k_off * sf
    off = min(off, on)
    return float(on), float(off), float(min(options.band_k * sf, off))


def noise_of(options: DetectionOptions, t: np.ndarray, residual: np.ndarray, source: str,
             floor: np.ndarray | None = None) -> Noise:
    """The given noise, or the one measured (and floored) on the quiet window at the start of ``t``."""
    if options.noise is not None:
        return Noise(np.asarray(options.noise, dtype=float), "given")
    return estimate_noise(t, residual, options.quiet_window_s, source, floor)


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (inclusive) indices of the runs of True in ``mask``."""
    padded = np.zeros(mask.size + 2, dtype=np.int8)  # (np.diff's prepend and append cost more than this)
    padded[1:-1] = mask
    d = padded[1:] - padded[:-1]
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1


def detect_events(t: np.ndarray, residual: np.ndarray, options: DetectionOptions = DetectionOptions(),
                  noise: Noise | None = None, source: str = "log", floor: np.ndarray | None = None) -> Detection:
    """Find collision events in a residual wrench.

    Args:
        t: (N,) sample times (s).
        residual: (6, N) residual wrench (fx..mz), any frame (the force norm is frame-free).
        options: levels, durations, windows.
        noise: the residual's noise; measured on the quiet window when None.
        floor: the least σ per axis when measured (`noise_floor`).

    Returns:
        The events in time order, with the noise and levels used.
    """
    if noise is None:
        noise = noise_of(options, t, residual, source, floor)
    on, off, band = levels(options, noise)
    fnorm, above_off, above_on = _masks(residual, options, on, off)
    starts, ends = _runs(above_off)
    if starts.size == 0:
        return Detection([], noise, on, off, band)
    dt = sample_period(t)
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
    # onset: back to the last sample inside the noise band before the rise, bounded by the look-back
    # and by the previous event's end
    quiet = np.flatnonzero(fnorm <= band)
    pos = np.searchsorted(quiet, m_starts) - 1
    onsets = np.where(pos >= 0, quiet[np.maximum(pos, 0)] + 1, 0) if quiet.size else np.zeros_like(m_starts)
    lookback = int(round(ONSET_LOOKBACK_S / dt))
    onsets = np.maximum(onsets, m_starts - lookback)
    onsets = np.maximum(onsets, np.r_[0, m_ends[:-1] + 1])
    need = alarm_count(options, dt)
    before = np.r_[0, cum][m_starts]  # samples above the on-level before each event
    alarms = np.minimum(np.searchsorted(cum, before + need), m_ends)
    events = []
    for s, e, o, a in zip(m_starts, m_ends, onsets, alarms, strict=True):
        p = s + int(np.argmax(fnorm[s:e + 1]))
        events.append(Event(int(o), int(p), int(e), float(t[o]), float(t[p]), float(t[e]), float(fnorm[p]),
                            int(a), float(t[a])))
    return Detection(events, noise, float(on), float(off), float(band))


def _masks(residual: np.ndarray, options: DetectionOptions, on: float, off: float):
    """``|f|`` and the samples above the off- and on-levels (the moment norm too, when asked)."""
    fnorm = np.sqrt(np.einsum("ij,ij->j", residual[:3], residual[:3]))
    above_off = fnorm > off
    above_on = fnorm > on
    if options.moment_threshold_nm is not None:
        mnorm = np.sqrt(np.einsum("ij,ij->j", residual[3:], residual[3:]))
        above_off |= mnorm > 0.5 * options.moment_threshold_nm
        above_on |= mnorm > options.moment_threshold_nm
    return fnorm, above_off, above_on


@dataclass
class _Open:
    """The event being built: its first onset, its runs so far, its peak and on-level count."""

    onset: int
    t_onset: float
    end: int
    t_end: float
    peak: int
    t_peak: float
    peak_force: float
    on_count: int
    open: bool  # its last run reaches the end of the chunk seen last
    alarm: int = -1
    t_alarm: float | None = None


class StreamingDetector:
    """`detect_events`, fed chunk by chunk: the same events, in bounded memory.

    Args:
        options: levels, durations; noise: the residual's noise (measured on the
            log's first window by the caller); dt: `sample_period` of the log's start.

    ``feed`` returns the events that can no longer change (the merge gap has
    passed after them); ``finish`` the rest. (With ``moment_threshold_nm`` the
    peak is the largest ``|f|`` of the event's runs; the whole-log function also
    looks at the gaps between merged runs, where ``|f|`` is below the off-level.) ``keep_from`` is the first sample
    index any later event can still start at, so callers may drop what is before.
    """

    def __init__(self, options: DetectionOptions, noise: Noise, dt: float) -> None:
        self.options = options
        self.noise = noise
        self.on, self.off, self.band = levels(options, noise)
        self.dt = dt
        self.seen = 0
        self.t_first: float | None = None
        self.t_last: float | None = None
        self.last_quiet = -1  # index of the last sample inside the noise band
        self.t_after_quiet: float | None = None  # the time of the sample after it
        self.current: _Open | None = None
        self.previous_end = -1  # index of the last sample of the last event kept
        self.lookback = int(round(ONSET_LOOKBACK_S / dt))
        self.need = alarm_count(options, dt)
        self.tail_t = np.zeros(0)  # the times of the last `lookback` samples before this chunk

    @property
    def detection(self) -> Detection:
        """The levels and noise (the events are what feed and finish returned)."""
        return Detection([], self.noise, self.on, self.off, self.band)

    @property
    def keep_from(self) -> int:
        if self.current is not None:
            return self.current.onset
        return max(self.last_quiet + 1, self.seen - self.lookback - 1, self.previous_end + 1)

    def feed(self, t: np.ndarray, residual: np.ndarray) -> list[Event]:
        n0 = self.seen
        N = t.shape[0]
        if N == 0:
            return []
        if self.t_first is None:
            self.t_first = float(t[0])
        if self.t_after_quiet is None and self.last_quiet == n0 - 1:
            self.t_after_quiet = float(t[0])
        fnorm, above_off, above_on = _masks(residual, self.options, self.on, self.off)
        if self.current is not None and self.current.open and not above_off[0]:
            self.current.open = False  # its run ended with the last chunk
        quiet = np.flatnonzero(fnorm <= self.band)
        starts, ends = _runs(above_off)
        cum = np.zeros(N + 1, dtype=np.int64)
        np.cumsum(above_on, out=cum[1:])
        done: list[Event] = []
        for s, e in zip(starts, ends, strict=True):
            cur = self.current
            if not (s == 0 and cur is not None and cur.open):
                if cur is not None and t[s] - cur.t_end < self.options.merge_gap_s:
                    pass  # merged into the event being built
                else:
                    if cur is not None:
                        done += self._close(cur)
                    k = np.searchsorted(quiet, s) - 1
                    if k >= 0:
                        onset, t_onset = n0 + int(quiet[k]) + 1, float(t[quiet[k] + 1])
                    elif self.last_quiet >= 0 and self.t_after_quiet is not None:
                        onset, t_onset = self.last_quiet + 1, self.t_after_quiet
                    else:
                        onset, t_onset = 0, self.t_first
                    least = max(n0 + s - self.lookback, self.previous_end + 1)
                    if onset < least:  # the look-back bound, and never into the previous event
                        onset = least
                        t_onset = float(t[least - n0]) if least >= n0 else self._time_of(least)
                    self.current = cur = _Open(onset, t_onset, 0, 0.0, -1, 0.0, -np.inf, 0, True)
            p = s + int(np.argmax(fnorm[s:e + 1]))
            if fnorm[p] > cur.peak_force:  # ties keep the earlier sample, as argmax does
                cur.peak, cur.t_peak, cur.peak_force = n0 + p, float(t[p]), float(fnorm[p])
            run_on = int(cum[e + 1] - cum[s])
            if cur.alarm < 0 and cur.on_count + run_on >= self.need:  # the alarm sample is in this run
                k = s + int(np.searchsorted(cum[s + 1:e + 2] - cum[s], self.need - cur.on_count))
                cur.alarm, cur.t_alarm = n0 + k, float(t[k])
            cur.on_count += run_on
            cur.end, cur.t_end, cur.open = n0 + int(e), float(t[e]), bool(e == N - 1)
        if quiet.size:
            self.last_quiet = n0 + int(quiet[-1])
            self.t_after_quiet = float(t[quiet[-1] + 1]) if quiet[-1] + 1 < N else None
        self.tail_t = np.concatenate((self.tail_t, t))[-(self.lookback + 1):]
        self.seen += N
        self.t_last = float(t[-1])
        cur = self.current
        if cur is not None and not cur.open and self.t_last - cur.t_end >= self.options.merge_gap_s:
            done += self._close(cur)
            self.current = None
        return done

    def drop_current(self) -> None:
        """Forget the event being built (it was a baseline shift, not a contact); later onsets stop here."""
        self.current = None
        self.last_quiet = self.seen - 1
        self.t_after_quiet = None
        self.previous_end = self.seen - 1

    def finish(self) -> list[Event]:
        cur, self.current = self.current, None
        return self._close(cur) if cur is not None else []

    def _time_of(self, index: int) -> float:
        """The time of a sample of an earlier chunk, within the look-back."""
        return float(self.tail_t[index - (self.seen - self.tail_t.size)])

    def _close(self, cur: _Open) -> list[Event]:
        if cur.on_count * self.dt < self.options.min_duration_s - 1e-12:
            return []
        self.previous_end = max(self.previous_end, cur.end)
        alarm, t_alarm = (cur.alarm, cur.t_alarm) if cur.alarm >= 0 else (cur.end, cur.t_end)
        return [Event(cur.onset, cur.peak, cur.end, cur.t_onset, cur.t_peak, cur.t_end, cur.peak_force,
                      alarm, t_alarm)]
