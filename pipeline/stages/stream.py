"""Detection and localization over a stream of chunks: logs of any length in bounded memory.

`EventStream` takes the residual chunk by chunk (times, joint positions,
wrench in S) and gives exactly the events of the whole-log functions
(`detect_events`, `locate_events`), whatever the chunk sizes:

- the noise and the sample period come from the log's first window, which is
  held until it is complete;
- `StreamingDetector` carries the open run and the event being merged across
  chunk borders;
- the samples an event may still need (from the earliest possible onset on)
  are kept, the rest dropped, and each event is located as soon as it is final,
  on the same samples the whole-log run would use.

Memory is the longest event plus one chunk. A `Timeline` keeps what the
report's timeline figure needs: the largest ``|f|`` and ``|m|`` in time bins
that double in width as the log grows (at most ``2 × capacity`` bins).
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from ..base.errors import InputError
from ..io.logs import PERIOD_SAMPLES
from ..robot.kinematics import forward_kinematics
from ..robot.model import RobotModel
from .baseline import BaselineOptions, BaselineTracker, take_up_transients
from .detect import (
    Detection,
    DetectionOptions,
    Event,
    StreamingDetector,
    noise_floor,
    noise_of,
    sample_period,
)
from .fit import FitTracker
from .locate import Located, LocateOptions, body_frame_wrench, check_surfaces, choose_contact, locate_one
from .overlap import split_event

BASE_BIN_S = 1e-3
MAX_STRETCH_CONTACTS = 6  # a stretch is fitted on at most this many times max_contact_s before now
SIDE_WINDOW_S = 0.5  # each event is located on the residual less the mean of this much before and after it


class Timeline:
    """Largest ``|f|`` and ``|m|`` per time bin; bins are fixed on the time axis, so chunking does not matter."""

    def __init__(self, capacity: int = 4000) -> None:
        self.size = 2 * capacity
        self.width = BASE_BIN_S
        self.t0: float | None = None
        self.t_last: float | None = None
        self.samples = 0
        self.f = np.full(self.size, -np.inf)
        self.m = np.full(self.size, -np.inf)
        self.b = np.full((self.size, 6), np.nan)  # the tracked baseline at each bin's first sample

    def add(self, t: np.ndarray, residual: np.ndarray, baseline: np.ndarray | None = None) -> None:
        if t.size == 0:
            return
        if self.t0 is None:
            self.t0 = float(t[0])
        self.samples += t.size
        self.t_last = float(t[-1])
        k = math.floor((float(t[0]) - self.t0) / self.width)
        if k == math.floor((self.t_last - self.t0) / self.width) and k < self.size:
            # (a few samples in one bin, as a live stream pushes them: the same maxima, fewer calls)
            r = residual
            fn = np.sqrt(np.max(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]))
            mn = np.sqrt(np.max(r[3] * r[3] + r[4] * r[4] + r[5] * r[5]))
            self.f[k] = np.maximum(self.f[k], fn)  # (NaN as the general path gives it)
            self.m[k] = np.maximum(self.m[k], mn)
            if baseline is not None and np.isnan(self.b[k, 0]):
                self.b[k] = baseline[:, 0]
            return
        j = np.floor((t - self.t0) / self.width).astype(np.int64)
        while j[-1] >= self.size:  # fold pairs of bins: the width doubles
            empty = np.full(self.size // 2, -np.inf)
            self.f = np.r_[np.maximum(self.f[0::2], self.f[1::2]), empty]
            self.m = np.r_[np.maximum(self.m[0::2], self.m[1::2]), empty]
            first = np.where(np.isnan(self.b[0::2]), self.b[1::2], self.b[0::2])
            self.b = np.r_[first, np.full((self.size // 2, 6), np.nan)]
            self.width *= 2
            j = np.floor((t - self.t0) / self.width).astype(np.int64)
        r = residual  # (summed as the one-bin case above sums, so that chunking does not change a bit)
        fn = np.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
        mn = np.sqrt(r[3] * r[3] + r[4] * r[4] + r[5] * r[5])
        cuts = np.concatenate(([0], np.flatnonzero(j[1:] != j[:-1]) + 1)) if j.size > 1 else np.zeros(1, np.int64)
        bins = j[cuts]
        self.f[bins] = np.maximum(self.f[bins], np.maximum.reduceat(fn, cuts))
        self.m[bins] = np.maximum(self.m[bins], np.maximum.reduceat(mn, cuts))
        if baseline is not None:
            fresh = np.isnan(self.b[bins, 0])
            self.b[bins[fresh]] = baseline[:, cuts[fresh]].T

    def series(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bin centre times and the two envelopes, empty bins left out."""
        used = np.isfinite(self.f)
        t = (self.t0 or 0.0) + (np.flatnonzero(used) + 0.5) * self.width
        return t, self.f[used], self.m[used]

    def baseline(self) -> tuple[np.ndarray, np.ndarray]:
        """Bin start times and the tracked baseline (6 axes) there, bins without one left out."""
        used = ~np.isnan(self.b[:, 0])
        return (self.t0 or 0.0) + np.flatnonzero(used) * self.width, self.b[used]

    @property
    def duration_s(self) -> float:
        return 0.0 if self.t0 is None or self.t_last is None else self.t_last - self.t0


TAIL_JOIN = 64  # small pieces (a live stream's samples) are joined in runs of this many


def _join(parts: list) -> tuple:
    return tuple(None if any(x[k] is None for x in parts) else np.concatenate([x[k] for x in parts], axis=-1)
                 for k in range(len(parts[0])))


@dataclass
class _Buffer:
    """Samples from global index ``start`` on: pieces of (t, q, w, baseline, dq, ddq), joined when needed.

    Pieces of a few samples (a live stream pushes them one datagram at a time) gather in ``tail`` and are
    joined in runs of `TAIL_JOIN`, so that no look at the buffer walks thousands of them."""

    start: int = 0
    pieces: list = field(default_factory=list)
    held: int = 0  # the samples in pieces and tail
    tail: list = field(default_factory=list)

    def append(self, *arrays) -> None:
        n = arrays[0].size
        self.held += n
        if n >= TAIL_JOIN:
            self._join_tail()
            self.pieces.append(arrays)
            return
        self.tail.append(arrays)
        if len(self.tail) >= TAIL_JOIN:
            self._join_tail()

    def _join_tail(self) -> None:
        if self.tail:
            self.pieces.append(self.tail[0] if len(self.tail) == 1 else _join(self.tail))
            self.tail = []

    def drop_before(self, index: int) -> None:
        if not self.pieces:
            self._join_tail()
        while self.pieces and self.start + self.pieces[0][0].size <= index:
            n = self.pieces[0][0].size
            self.start += n
            self.held -= n
            self.pieces.pop(0)
            if not self.pieces:
                self._join_tail()

    @property
    def stop(self) -> int:
        """The global index after the last sample held."""
        return self.start + self.held

    def window(self, lo: int, hi: int):
        """The samples ``lo … hi − 1`` (global indices, within what is held), joined from the pieces they
        lie in only (looked for from the end, where a stream's windows are, the small pieces not yet joined
        among them): the rest is not copied."""
        parts, at = [], self.stop
        for p in itertools.chain(reversed(self.tail), reversed(self.pieces)):
            n = p[0].size
            at -= n
            if at + n <= lo:
                break
            a, b = max(lo - at, 0), min(hi - at, n)
            if a < b:
                parts.append(tuple(_cut(x, a, b) for x in p))
        parts.reverse()
        if len(parts) == 1:
            return parts[0]
        return _join(parts)

    def arrays(self):
        self._join_tail()
        if len(self.pieces) > 1:
            self.pieces = [_join(self.pieces)]
        return self.pieces[0]


def _cut(x, a: int, b: int):
    return None if x is None else x[..., a:b]


class EventStream:
    """Detect and locate events in a residual fed chunk by chunk (see the module docstring).

    Args:
        model: the robot; detect_options, locate_options: as for the whole-log functions;
        source: the log's name for error messages; baseline: how the sensor's baseline is followed
        (`ftcollide.stages.baseline`).

    Raises:
        InputError: from the noise estimate (a log shorter than the quiet window) or a model without surfaces.
    """

    def __init__(self, model: RobotModel, detect_options: DetectionOptions = DetectionOptions(),
                 locate_options: LocateOptions = LocateOptions(), source: str = "log",
                 baseline: BaselineOptions = BaselineOptions()) -> None:
        self.model = model
        self.detect_options = detect_options
        self.locate_options = locate_options
        self.baseline_options = baseline
        self.source = source
        self.locator = Locator(model, check_surfaces(model), detect_options, locate_options)
        self.submit: Callable[[LocateJob], None] | None = None  # where jobs go instead of the locator, when set
        self._detector: StreamingDetector | None = None  # both made by `_start`, once the first window is in
        self._tracker: BaselineTracker | None = None
        self.prefix: list = []
        self.buffer = _Buffer()
        self.timeline = Timeline()
        self.fit = FitTracker()  # whether the model fits the arm: the residual against the noise
        self.located: list[Located] = []

    def feed(self, t: np.ndarray, q: np.ndarray, residual: np.ndarray, dq: np.ndarray | None = None,
             ddq: np.ndarray | None = None, t_ns: np.ndarray | None = None) -> None:
        """One chunk: (N,) times, (n, N) joint positions (rad), (6, N) residual in S; velocities and
        accelerations when known (a payload's inertia is then compensated too); the samples' exact stamps
        (N,) in integer ns when the recording has them (each event's ``*_ns`` times are then those stamps)."""
        if self._detector is None:
            self.prefix.append((t, q, residual, dq, ddq, t_ns))
            t_all = np.concatenate([p[0] for p in self.prefix])
            if t_all[-1] < t_all[0] + self.detect_options.quiet_window_s or t_all.size <= PERIOD_SAMPLES:
                return
            self._start()
            return
        self._feed(t, q, residual, dq, ddq, t_ns)

    def _start(self) -> None:
        t = np.concatenate([p[0] for p in self.prefix])
        w = np.concatenate([p[2] for p in self.prefix], axis=1)
        weight = self.model.total_mass * float(np.linalg.norm(self.model.gravity))
        noise = noise_of(self.detect_options, t, w, self.source, noise_floor(weight))
        dt = sample_period(t)
        self._detector = StreamingDetector(self.detect_options, noise, dt)
        self._tracker = BaselineTracker(self.model, self.baseline_options, noise.sigma, self._detector.off)
        self.keep_samples = int(np.ceil(self.baseline_options.max_contact_s / dt)) + 2
        self.side_n = int(round(SIDE_WINDOW_S / dt))  # samples of each local-baseline window
        self.hold_n = int(round(self.baseline_options.hold_s / dt))
        self.pending: list[Event] = []  # final events waiting for the samples after them
        self.emitted_end = -1  # the last sample of the last event queued
        self.snapshot = copy.copy(self.detector)  # the detector before the current stretch (for a rewind)
        self.last_end = -1  # the last sample of the last event located
        prefix, self.prefix = self.prefix, []
        for piece in prefix:
            self._feed(*piece)

    @property
    def detector(self) -> StreamingDetector:
        """The detector, made once the first window (the noise estimate's) is in."""
        assert self._detector is not None, "the stream has not started"
        return self._detector

    @detector.setter
    def detector(self, value: StreamingDetector) -> None:
        self._detector = value

    @property
    def tracker(self) -> BaselineTracker:
        """The sensor baseline's tracker, made with the detector."""
        assert self._tracker is not None, "the stream has not started"
        return self._tracker

    def _feed(self, t, q, residual, dq, ddq, t_ns=None) -> None:
        for a, b, w, base in self.tracker.correct(t, q, residual, dq, ddq):
            piece = (t[a:b], q[:, a:b], w, base, _cut(dq, a, b), _cut(ddq, a, b), _cut(t_ns, a, b))
            self.timeline.add(piece[0], w, base)
            self.fit.add(w)
            self.buffer.append(*piece)
            if self.detector.current is None and not np.isfinite(self.tracker.stretch_start):
                self.snapshot = copy.copy(self.detector)  # where detection restarts when a stretch is resolved
            self._emit(self.detector.feed(piece[0], w))
            if self.tracker.due:
                self._resolve()
            self._locate_ready()
            # what a long stretch, a pending event (with the window before it) or a later event may still need
            keep = min(self.detector.keep_from, self.detector.seen - self.keep_samples, self.snapshot.seen)
            if np.isfinite(self.tracker.stretch_start):  # a stretch is fitted from its start (within bounds)
                keep = min(keep, self.detector.seen - MAX_STRETCH_CONTACTS * self.keep_samples)
            if self.pending:
                keep = min(keep, self.pending[0].onset - self.side_n - 1)
            self.buffer.drop_before(keep)

    def _resolve(self) -> None:
        """A stretch outside the band has lasted `max_contact_s`: a baseline shift, a payload, or a contact."""
        t, q, w, _base, dq, ddq, _t_ns = self.buffer.arrays()
        t_now = float(t[-1])
        current = self.detector.current
        begun = self.tracker.stretch_start
        t_onset = min(current.t_onset if current is not None else np.inf, begun if np.isfinite(begun) else np.inf)
        t_onset = max(t_onset, t_now - MAX_STRETCH_CONTACTS * self.baseline_options.max_contact_s, float(t[0]))
        keep = t >= t_onset
        shift = self.tracker.resolve(t[keep], q[:, keep], w[:, keep], t_onset,
                                     None if dq is None else dq[:, keep], None if ddq is None else ddq[:, keep])
        if shift is not None:
            self._rewind(shift.correction)

    def _rewind(self, correction) -> None:
        """Detect again, with the change taken off, the samples since the detector last had no event open.

        The stretch was one long event to the detector; the contacts within it
        are found now. The detector gives the same events for any split of its
        input, so this too is independent of the chunking.
        """
        snapshot = self.snapshot
        t, q, w, base, dq, ddq, _t_ns = self.buffer.arrays()
        s = self.buffer.start
        after = t >= correction.t_start
        take = correction.constant[:, None] * np.ones(int(after.sum()))
        if correction.payload is not None:
            saved = self.tracker.payload
            self.tracker.payload = correction.payload
            take = take + self.tracker.payload_wrench(q[:, after], None if dq is None else dq[:, after],
                                                      None if ddq is None else ddq[:, after])
            self.tracker.payload = saved
        w[:, after] -= take
        base[:, after] += take if correction.payload is None else correction.constant[:, None]
        self.detector = copy.copy(snapshot)  # the snapshot stays as it was, for a later rewind
        first = snapshot.seen - s
        # pending events the rewind covers come again, corrected; the located ones stay
        self.pending = [ev for ev in self.pending if ev.onset < snapshot.seen]
        self.emitted_end = max([self.last_end, *(ev.end for ev in self.pending)])
        self._emit(self.detector.feed(t[first:], w[:, first:]))  # the events before the stretch come again
        self.snapshot = copy.copy(self.detector) if self.detector.current is None else self.snapshot

    def _emit(self, events: list[Event]) -> None:
        """Queue the final events for localization; ones already queued (found again by a rewind) are skipped."""
        for ev in events:
            if ev.end > self.emitted_end:
                self.pending.append(ev)
                self.emitted_end = ev.end

    def _locate_ready(self, final: bool = False) -> None:
        """Locate the pending events whose window after them is complete (all of them at the end)."""
        begun = self.tracker.stretch_start  # events within an open stretch wait for what it turns out to be
        while self.pending:
            ev = self.pending[0]
            if not final and (self.detector.seen <= ev.end + self.hold_n + self.side_n or ev.t_end >= begun):
                return
            self.pending.pop(0)
            self._locate(ev)

    def _locate(self, ev: Event) -> None:
        """Locate one event on the residual less its local baseline (see `_local_baseline`): the samples are
        gathered here, the work done by the `Locator` now, or elsewhere when ``submit`` is set (a live watch
        locates on a process of its own, its alarms unhindered)."""
        # only the samples the local baseline and the event use are joined (a buffer holds whole chunks)
        s = max(min(ev.onset, max(ev.onset - self.side_n, self.last_end + self.hold_n + 1)), self.buffer.start)
        stop = min(ev.end + self.hold_n + 1 + self.side_n, self.buffer.stop)
        t, q, w, base, _dq, _ddq, t_ns = self.buffer.window(s, stop)
        raw = w + base  # the residual before the tracked baseline came off
        local = replace(ev, onset=ev.onset - s, peak=ev.peak - s, end=ev.end - s)
        b_event = self._local_baseline(t, raw, base, local, s)
        seg = slice(local.onset, local.end + 1)
        job = LocateJob(ev, s, t, q, t_ns, b_event, local.onset, local.end, raw[:, seg] - b_event,
                        self.detector.detection)
        self.last_end = ev.end
        if self.submit is not None:
            self.submit(job)
        else:
            self.located += self.locator(job)

    def _local_baseline(self, t, raw, base, ev: Event, s: int) -> np.ndarray:
        """The sensor baseline across an event (6, its samples): two-sided, from the residual around it.

        The mean residual over `SIDE_WINDOW_S` before the onset and over as
        long after the end (past ``hold_s``, stopping at the next event), joined
        by a straight line in time. A side with too few contact-free samples
        takes the tracked baseline there. In ``constant`` mode, the start bias
        throughout (moved only by the baseline shifts found). The arrays begin at
        the log's sample ``s``, and ``ev`` counts from there.
        """
        if self.baseline_options.mode == "constant":  # the start bias, moved only by the steps found
            return base[:, ev.onset:ev.end + 1]
        lo = max(ev.onset - self.side_n, self.last_end + self.hold_n + 1 - s, 0)
        nxt = [p.onset - s for p in self.pending]
        if self.detector.current is not None:
            nxt.append(self.detector.current.onset - s)
        hi_end = min([ev.end + self.hold_n + 1 + self.side_n, raw.shape[1], *nxt])
        a, b = lo, ev.onset
        c, d = ev.end + self.hold_n + 1, hi_end
        enough = max(10, self.side_n // 5)
        pre = raw[:, a:b].mean(axis=1) if b - a >= enough else base[:, ev.onset]
        post = raw[:, c:d].mean(axis=1) if d - c >= enough else base[:, ev.end]
        t_pre = 0.5 * (t[a] + t[b - 1]) if b - a >= enough else t[ev.onset]
        t_post = 0.5 * (t[c] + t[d - 1]) if d - c >= enough else t[ev.end]
        u = (t[ev.onset:ev.end + 1] - t_pre) / max(t_post - t_pre, 1e-9)
        return pre[:, None] + np.outer(post - pre, np.clip(u, 0.0, 1.0))

    def finish(self) -> tuple[Detection, list[Located]]:
        """The detection (noise, levels, events, baseline shifts) and the located events, in time order."""
        self.flush()
        return self.result()

    def flush(self) -> None:
        """The stream is over: its last events final and located (or submitted)."""
        if self._detector is None:
            if not self.prefix:
                raise InputError(self.source, "", "a residual with samples; there are none")
            self._start()
        self._emit(self.detector.finish())
        self._locate_ready(final=True)

    def result(self) -> tuple[Detection, list[Located]]:
        """After `flush` (and, when jobs were submitted, with ``located`` set to their results in order): the
        detection and the located events, less the transients a baseline shift took up."""
        d = self.detector.detection
        taken = take_up_transients(self.tracker.shifts, [loc.event for loc in self.located])
        self.located = [loc for k, loc in enumerate(self.located) if k not in taken]
        return Detection([loc.event for loc in self.located], d.noise, d.on_n, d.off_n, d.band_n,
                         list(self.tracker.shifts), self.baseline_options.mode,
                         self.fit.fit(d.noise.sigma)), self.located


@dataclass
class LocateJob:
    """What locating one event takes: the event, the samples about it (from the log's sample ``s``: times,
    joints, exact stamps), its local baseline and its residual less it (``onset … end`` of those samples),
    and the detection's levels."""

    ev: Event
    s: int
    t: np.ndarray
    q: np.ndarray
    t_ns: np.ndarray | None
    b_event: np.ndarray
    onset: int
    end: int
    w_event: np.ndarray
    detection: Detection


class Locator:
    """Locates the events of a stream one `LocateJob` at a time, in order (its random draws follow the
    events': the same uncertainties whether it runs beside the detector or on a process of its own)."""

    def __init__(self, model: RobotModel, bodies, detect_options: DetectionOptions,
                 locate_options: LocateOptions) -> None:
        self.model, self.bodies = model, bodies
        self.detect_options, self.locate_options = detect_options, locate_options
        self.rng = np.random.default_rng(locate_options.seed)

    def __call__(self, job: LocateJob) -> list[Located]:
        ev, s = job.ev, job.s
        seg = slice(job.onset, job.end + 1)
        t, q = job.t[seg], job.q[:, seg]
        ev_seg = replace(ev, onset=0, peak=ev.peak - ev.onset, end=ev.end - ev.onset)
        R, o = forward_kinematics(self.model, q.T)
        split = split_event(t, job.w_event, job.detection.noise.sigma, self.locate_options.overlap,
                            job.detection.on_n, np.asarray(self.model.sensor.T_B_S), R, o, self._meets(R, o))
        parts = self._locate_parts(ev, t, q, job.b_event, split, job.detection) if split.parts else None
        if parts is None:
            loc = locate_one(self.model, t, q, job.w_event, ev_seg, job.detection, self.locate_options,
                             self.bodies, self.rng)
            loc.event = ev
            loc.baseline = job.b_event[:, ev_seg.peak].copy()
            loc.not_separated = split.reason
            parts = [loc]
        for loc in parts:
            loc.stamps_ns = _stamps(loc.event, job.t, job.t_ns, s)
        return parts

    def _meets(self, R: np.ndarray, o: np.ndarray):
        """The body a line of action (a wrench in B about its origin) meets at sample k of an event, as a
        contact is located (the first entry of a push, the last exit of a pull); −1 for none."""
        contact, tolerance = self.locate_options.contact, self.locate_options.miss_tolerance_m

        def meets(wrench_b: np.ndarray, k: int) -> int:
            f, m = wrench_b[None, :3], wrench_b[None, 3:]
            per_body = {}
            for b in self.bodies:
                fb, mb = body_frame_wrench(R[k, b][None], o[k, b][None], f, m)
                per_body[b] = np.hstack([fb, mb])
            return int(choose_contact(self.model, per_body, (R[k], o[k]), contact, tolerance).body[0])

        return meets

    def _locate_parts(self, ev: Event, t, q, b_event, split, detection: Detection) -> list[Located]:
        """Each contact of an event that held several (`split_event`), located on its own span from its own
        wrench (the event's less the others' share); its alarm (causal runs), when its own force has held the
        on-level for the least duration, as the detector's rule."""
        out = []
        on_n = detection.on_n
        hold = max(int(round(self.detect_options.min_duration_s / max(float(np.median(np.diff(t))), 1e-12))), 1)
        for part in split.parts:
            sl = slice(part.lo, part.hi + 1)
            wp = part.own
            force = np.linalg.norm(wp[:3], axis=0)
            peak = int(np.argmax(force))
            local = Event(0, peak, wp.shape[1] - 1, float(t[part.lo]), float(t[part.lo + peak]), float(t[part.hi]),
                          float(force[peak]))
            loc = locate_one(self.model, t[sl], q[:, sl], wp, local, detection, self.locate_options,
                             self.bodies, self.rng)
            first = part.start == 0
            above = np.convolve(force >= on_n, np.ones(hold), mode="valid") >= hold  # held for `hold` samples
            own = int(np.argmax(above)) + hold - 1 if above.any() else wp.shape[1] - 1
            alarm = ev.alarm if first else ev.onset + part.lo + own
            t_alarm = None if ev.t_alarm is None else (ev.t_alarm if first else float(t[part.lo + own]))
            loc.event = Event(ev.onset + part.start, ev.onset + part.lo + peak, ev.onset + part.end,
                              float(t[part.start]) if not first else ev.t_onset, float(t[part.lo + peak]),
                              float(t[part.end]) if part.end < t.size - 1 else ev.t_end, float(force[peak]),
                              alarm, t_alarm)
            loc.baseline = b_event[:, part.lo + peak].copy()
            loc.located_from = part.source
            out.append(loc)
        for loc, part in zip(out, split.parts, strict=True):
            loc.overlap_with = [out[i] for i in part.others]
        return out


def _stamps(ev: Event, t: np.ndarray, t_ns: np.ndarray | None, s: int) -> dict[str, int]:
    """An event's times as the stamps (integer ns) of its samples: the recording's own, where it has them
    (``t_ns``), else its times rounded to the nanosecond. ``t`` and ``t_ns`` begin at the log's sample ``s``."""
    out = {}
    for name, index, time in (("onset", ev.onset, ev.t_onset), ("peak", ev.peak, ev.t_peak),
                              ("end", ev.end, ev.t_end), ("alarm", ev.alarm, ev.t_alarm)):
        if time is None:
            continue
        k = index - s
        exact = t_ns is not None and 0 <= k < t.size and t[k] == time
        out[name] = int(t_ns[k]) if exact else int(round(time * 1e9))  # type: ignore[index]
    return out





def stream_events(chunks: Iterable[tuple], model: RobotModel,
                  detect_options: DetectionOptions = DetectionOptions(),
                  locate_options: LocateOptions = LocateOptions(), source: str = "log",
                  baseline: BaselineOptions = BaselineOptions()):
    """Run an `EventStream` over ``(t, q, residual[, dq, ddq])`` chunks; returns ``(detection, located, timeline)``."""
    stream = EventStream(model, detect_options, locate_options, source, baseline)
    for chunk in chunks:
        stream.feed(*chunk)
    detection, located = stream.finish()
    return detection, located, stream.timeline


def residual_chunks(path, model: RobotModel, compensation=None, read=None, chunk_rows: int | None = None):
    """``(t, q, residual, dq, ddq, t_ns)`` chunks of a residual table (no derivatives: None; ``t_ns`` its exact
    stamps when it has them), or of a raw log compensated on the way; ``path``: anything
    `ftcollide.io.source.open_input` takes."""
    from ..io.logs import DEFAULT_CHUNK_ROWS
    from ..io.residual import residual_wrench
    from ..io.source import open_input
    from .compensate import CompensationOptions, CompensationStream

    rows = chunk_rows or DEFAULT_CHUNK_ROWS
    opened = open_input(path, read)
    if opened.kind == "residual":
        exact = opened.table is not None and opened.table.kind == "parquet" and "t_ns" in opened.names
        with opened.reader(model, chunk_rows=rows) as reader:
            # (a table of ours: its stamps read as they are)
            stamps = residual_wrench(opened.path, rows) if exact and opened.path is not None else None
            held: list[np.ndarray] = []  # stamps read ahead of the reader's chunks
            for c in reader:
                t_ns = None
                if stamps is not None:
                    while sum(h.size for h in held) < len(c):
                        more = next(stamps)[3]
                        assert more is not None  # the table has t_ns
                        held.append(more)
                    joined = np.concatenate(held)
                    t_ns, held = joined[:len(c)], [joined[len(c):]]
                yield c.t, c.q, c.wrench, None, None, t_ns
    else:
        for p in CompensationStream(opened, model, compensation or CompensationOptions(), read, rows):
            yield p.t, p.q, p.residual, p.dq, p.ddq, p.t_ns


def residual_timeline(path, model: RobotModel) -> Timeline:
    """The `Timeline` of a residual table or raw log."""
    timeline = Timeline()
    for t, _q, w, *_rest in residual_chunks(path, model):
        timeline.add(t, w)
    return timeline
