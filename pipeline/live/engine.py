"""The causal pipeline on samples pushed as they arrive: compensation with no look-ahead, then detection and
localization (`ftcollide.stages.stream.EventStream`), an alarm the moment the detector fires.

What an offline ``--causal`` run computes from the same samples, with no sample waiting for a later one
(but right after a gap in the stream, where the derivative filter's first window after it is the one an
offline run uses too). The bias is the mean reading less the model over the first rest window, as offline;
the derivative filter is fixed at the start (given, or the default: a live stream cannot wait for a minute
of motion to tune one). Locating an event (its overlapping contacts cut apart, its uncertainty drawn) takes
up to a second; a watch does it on a process of its own (`LocateWorker`), so that no alarm waits for it.
"""

from __future__ import annotations

import math
import multiprocessing
import queue
import signal
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..base.errors import InputError
from ..io.logs import PERIOD_SAMPLES, LogChunk
from ..options import RunOptions
from ..robot.dynamics import from_sensor_frame
from ..robot.kinematics import forward_kinematics
from ..robot.model import RobotModel
from ..stages.alarm_point import AlarmPoint
from ..stages.baseline import BaselineTracker
from ..stages.compensate.bias import bias_over
from ..stages.compensate.checks import STEP_SAMPLES, reading_step
from ..stages.compensate.options import predict
from ..stages.derivatives import GAP_FACTOR, savgol_derivatives
from ..stages.locate import Located, body_frame_wrench, choose_contact
from ..stages.options import DerivativeOptions
from ..stages.stream import EventStream, LocateJob, Locator
from ..stages.tuning import DEFAULT, Tuning, fixed_tuning


@dataclass
class Alarm:
    """The detector fired: the event's number (in the order alarms came), the alarm sample's time and stamp,
    the force then (N), where it was begun, and as far as known its link and point (B, m)."""

    number: int
    t: float
    t_ns: int
    t_onset: float
    force_n: float
    link: str | None = None
    point: list[float] | None = None


def live_filter(options: DerivativeOptions) -> DerivativeOptions:
    """The filter a live stream uses: the given window and order, else the default's; causal."""
    return DerivativeOptions(options.window_s or DEFAULT.window_s, options.order or DEFAULT.order, causal=True)


class CausalDerivatives:
    """dq (when not given) and ddq of joints pushed as they come, each sample's from the samples before it
    (the filter's window), the samples of a stretch after a gap held until its first window is whole."""

    def __init__(self, options: DerivativeOptions, step: float) -> None:
        self.options, self.step = options, step
        self.half = options.half_width(step)
        self.W = 2 * self.half + 1
        self.t = np.zeros(0)
        self.q = np.zeros((0, 0))
        self.done = 0  # of the samples held, how many have their derivatives (the rest wait)
        self.begun = False  # whether the stream's first window was computed (its first samples fitted on it)

    def push(self, t: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(dq, ddq)`` of the oldest samples pushed that can be computed now (none, at first, or after a gap
        until its window is whole), in push order."""
        if self.t.size == 0:
            self.t, self.q = t.copy(), q.copy()
        else:
            self.t, self.q = np.concatenate([self.t, t]), np.concatenate([self.q, q], axis=1)
        N = self.t.size
        gaps = np.flatnonzero(np.diff(self.t) > GAP_FACTOR * self.step) + 1
        last_start = int(gaps[-1]) if gaps.size else 0
        ready = last_start if N - last_start < self.W and (last_start > 0 or not self.begun) else N
        lo = self.done
        if ready <= lo:
            return np.zeros((q.shape[0], 0)), np.zeros((q.shape[0], 0))
        dq, ddq = savgol_derivatives(self.t[:ready], self.q[:, :ready], self.options, self.half, self.step, axis=-1,
                                     ends=(not self.begun, True), wanted=(lo, ready))
        self.begun = True
        out = dq[:, lo:ready], ddq[:, lo:ready]
        keep = max(ready - (self.W - 1), 0)  # the last window's samples: the next ones' context
        self.t, self.q = self.t[keep:], self.q[:, keep:]
        self.done = ready - keep
        return out


class LocateWorker:
    """A `Locator` on a process of its own: jobs in, each job's located events out, in order."""

    def __init__(self, locator: Locator) -> None:
        ctx = multiprocessing.get_context("spawn")
        self.jobs: multiprocessing.Queue = ctx.Queue()
        self.results: multiprocessing.Queue = ctx.Queue()
        self.process = ctx.Process(target=_locate_loop, args=(locator, self.jobs, self.results), daemon=True,
                                   name="collide-locate")
        self.process.start()
        self.sent = self.received = 0

    def submit(self, job: LocateJob) -> None:
        self.jobs.put(job)
        self.sent += 1

    def poll(self, timeout_s: float = 0.0) -> list[list[Located]]:
        """The results that came back (waiting up to ``timeout_s`` for the first)."""
        if self.received >= self.sent:
            return []  # (nothing out: no look at the queue, which costs a lock and a poll of its pipe)
        out = []
        try:
            out.append(self.results.get(timeout=timeout_s) if timeout_s > 0 else self.results.get_nowait())
            while True:
                out.append(self.results.get_nowait())
        except queue.Empty:
            pass
        self.received += len(out)
        for parts in out:
            if isinstance(parts, BaseException):
                raise parts
        return out

    def close(self) -> None:
        self.jobs.put(None)
        self.process.join(5.0)
        if self.process.is_alive():
            self.process.kill()


def _locate_loop(locator: Locator, jobs, results) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # (Ctrl-C reaches the whole group: the watch ends this)
    while True:
        job = jobs.get()
        if job is None:
            return
        try:
            results.put(locator(job))
        except Exception as error:  # noqa: BLE001 - carried back to be raised in the watch
            results.put(error)


class LiveEngine:
    """The causal pipeline fed samples as they come (see the module docstring).

    Args:
        model: the robot; options: the run's options (derivatives fixed by `live_filter`).
        source: how messages name the stream.
        on_alarm: called with each `Alarm` the moment its sample is in.
        on_samples: called with each computed piece after its alarms: stamps (N,) ns, joints (n, N), the
            residual (6, N) in S (a live view's feed; it must not wait).
        worker: locate on a process of its own (a watch); False locates in this thread (tests, replays).
    """

    def __init__(self, model: RobotModel, options: RunOptions, source: str,
                 on_alarm: Callable[[Alarm], None] | None = None, worker: bool = True,
                 on_samples: Callable[[np.ndarray, np.ndarray, np.ndarray], None] | None = None) -> None:
        self.model = model
        self.on_samples = on_samples
        filt = live_filter(options.compensation.derivatives)
        self.options = replace(options, compensation=replace(options.compensation, derivatives=filt))
        self.tuning: Tuning = fixed_tuning(filt) if options.compensation.derivatives.fixed else \
            Tuning(filt, "default", f"{filt.describe()} (the default: a live stream is not tuned)")
        self.source = source
        self.on_alarm = on_alarm
        self.stream = EventStream(model, self.options.detection, self.options.locate, source, self.options.baseline)
        self.worker = LocateWorker(self.stream.locator) if worker else None
        if self.worker is not None:
            self.stream.submit = self.worker.submit
        self.located: list[Located] = []
        self.head: list[tuple] = []  # the samples before the bias window is whole
        self.bias: np.ndarray | None = None
        self.warnings: list[str] = []
        self.derivatives: CausalDerivatives | None = None
        self.held: list[tuple] = []  # samples waiting for their derivatives (after a gap)
        self.alarmed: set[int] = set()
        self.alarms = 0
        self.samples = 0
        self.first_readings: list[np.ndarray] = []  # the first `STEP_SAMPLES` readings, for their quantization step
        self._first_count = 0
        self.meshes = any(b.collision_meshes for b in model.bodies)  # (the first point then takes the meshes too)
        self.alarm_point = AlarmPoint(model, self.options.locate.contact)
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile the kernels a sample and an alarm take (the dynamics, the surfaces' crossings) now, before
        the stream: the first alarm must not wait for a compiler."""
        n = self.model.n_joints
        q = np.zeros((n, 4))
        predict(self.model, q, q, q, self.options.compensation)
        bodies = self.stream.locator.bodies
        if bodies:
            R, o = forward_kinematics(self.model, q[:, :1].T)
            w = np.array([[0.0, 0.0, -10.0, 0.1, 0.1, 0.0]])
            wrench_body = {b: np.concatenate(body_frame_wrench(R[:, b], o[:, b], w[:, :3], w[:, 3:]), axis=1)
                           for b in bodies}
            choose_contact(self.model, wrench_body, (R[0], o[0]), self.options.locate.contact,
                           self.options.locate.miss_tolerance_m)
        self.alarm_point(q[:, 0], np.array([0.0, 0.0, -10.0, 0.1, 0.1, 0.0]))
        step = 1e-3  # the derivative filter's and the baseline's kernels, on a still stretch pushed in two
        derivatives = CausalDerivatives(self.options.compensation.derivatives, step)
        t = np.arange(3 * derivatives.W) * step
        still = np.zeros((n, t.size))
        derivatives.push(t[:2 * derivatives.W], still[:, :2 * derivatives.W])
        derivatives.push(t[2 * derivatives.W:], still[:, 2 * derivatives.W:])
        tracker = BaselineTracker(self.model, self.options.baseline, np.ones(6))
        for _ in tracker.correct(t, still, np.zeros((6, t.size))):
            pass

    def push(self, t: np.ndarray, q: np.ndarray, dq: np.ndarray | None, reading: np.ndarray,
             t_ns: np.ndarray) -> None:
        """Samples as they came: times (N,) s, joints (n, N) rad, their velocities (n, N) when the controller
        sends them, the sensor's reading (6, N) in S as it reads, the stamps (N,) ns."""
        if t.size == 0:
            return
        if self._first_count < STEP_SAMPLES:
            self.first_readings.append(reading[:, :STEP_SAMPLES - self._first_count].copy())
            self._first_count += self.first_readings[-1].shape[1]
        if self.bias is None:
            self.head.append((t, q, dq, reading, t_ns))
            self._try_start()
            return
        self._compensate(t, q, dq, reading, t_ns)

    def _try_start(self) -> None:
        t = np.concatenate([h[0] for h in self.head])
        comp = self.options.compensation
        if t.size <= PERIOD_SAMPLES or t[-1] - t[0] < comp.bias_window_s + 2 * (comp.derivatives.window_s or 0):
            return
        joined: list[Any] = [np.concatenate([h[k] for h in self.head], axis=-1) if self.head[0][k] is not None
                             else None for k in range(5)]
        t, q, dq, reading, t_ns = joined
        step = float(np.median(np.diff(t[:PERIOD_SAMPLES + 1])))
        gaps = np.flatnonzero(np.diff(t) > GAP_FACTOR * step) + 1
        if gaps.size:  # (samples lost at the start: the rest window begins after the last gap)
            g = int(gaps[-1])
            self.head = [tuple(None if a is None else a[..., g:] for a in joined)]
            return
        chunk = LogChunk(t, q, dq, None, reading, 0)
        found = bias_over(iter([chunk]), self.source, self.model, comp) if "bias" in comp.stages else None
        if found is None and "bias" in comp.stages:
            return  # (a stream with a gap in its first window: more samples first)
        self.bias, warnings, _predicted = found if found is not None else (np.zeros(6), [], None)
        self.warnings += warnings
        self.derivatives = CausalDerivatives(comp.derivatives, step)
        self.head = []
        self._compensate(t, q, dq, reading, t_ns)

    def _compensate(self, t, q, dq, reading, t_ns) -> None:
        assert self.derivatives is not None and self.bias is not None
        self.held.append((t, q, dq, reading, t_ns))
        dq_est, ddq = self.derivatives.push(t, q)
        count = dq_est.shape[1]
        if count == 0:
            return
        held: list[Any] = [np.concatenate([h[k] for h in self.held], axis=-1) if self.held[0][k] is not None else None
                for k in range(5)]
        ht, hq, hdq, hreading, hns = held
        take = slice(0, count)
        rest = slice(count, ht.size)
        self.held = [] if count == ht.size else [tuple(None if a is None else a[..., rest] for a in held)]
        t, q, reading = ht[take], hq[:, take], hreading[:, take]
        t_ns = hns[take] if hns is not None else np.round(t * 1e9).astype(np.int64)
        dq = hdq[:, take] if hdq is not None else dq_est
        comp = self.options.compensation
        grav, iner = predict(self.model, q, dq, ddq, comp)
        residual = reading * float(self.model.sensor.sign)
        if "bias" in comp.stages:
            residual = residual - self.bias[:, None]
        if "gravity" in comp.stages:
            residual = residual - grav
        if "inertia" in comp.stages:
            residual = residual - iner
        self.samples += t.size
        self.stream.feed(t, q, residual, dq, ddq, t_ns)
        self._alarms()
        if self.on_samples is not None:
            self.on_samples(t_ns, q, residual)

    def _alarms(self) -> None:
        """An alarm for each event whose alarm sample is in and that has had none."""
        stream = self.stream
        if stream._detector is None:
            return
        candidates = list(stream.pending)
        current = stream.detector.current
        for ev in candidates:
            self._alarm_once(ev.onset, ev.alarm, ev.t_alarm, ev.t_onset, ev.peak_force_n)
        if current is not None and current.alarm >= 0:
            self._alarm_once(current.onset, current.alarm, current.t_alarm, current.t_onset, current.peak_force)

    def _alarm_once(self, onset: int, alarm: int, t_alarm, t_onset: float, force: float) -> None:
        if onset in self.alarmed or alarm < 0 or t_alarm is None:
            return
        self.alarmed.add(onset)
        self.alarms += 1
        lo = max(alarm, self.stream.buffer.start)
        window = self.stream.buffer.window(lo, lo + 1)
        t_ns = int(window[-1][0]) if window[-1] is not None and window[-1].size else int(round(t_alarm * 1e9))
        if self.on_alarm is not None:
            link, point = self._first_point(onset, alarm)
            self.on_alarm(Alarm(self.alarms, float(t_alarm), t_ns, float(t_onset), float(force), link, point))

    def _first_point(self, onset: int, alarm: int) -> tuple[str | None, list[float] | None]:
        """Where the alarm sample's wrench (the last three samples' mean, over the tracked baseline) meets the
        robot at its joints then: the event's first point (its final one comes when it ends)."""
        buf = self.stream.buffer
        lo, hi = max(alarm - 2, onset, buf.start), alarm + 1
        if hi > buf.stop or lo >= hi:
            return None, None
        window = buf.window(lo, hi)
        w = window[2].mean(axis=1)
        options = self.options.locate
        if math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) < options.min_force_n:  # (|f| in S = |f| in B)
            return None, None
        q = window[1][:, -1]
        if not self.meshes:
            found = self.alarm_point(q, w)
            if found is None:
                return None, None
            return self.model.bodies[found[0]].name, [round(float(x), 6) for x in found[1]]
        w_B = from_sensor_frame(self.model, w[None])
        R, o = forward_kinematics(self.model, q[None])
        bodies = self.stream.locator.bodies
        wrench_body = {b: np.concatenate(body_frame_wrench(R[:, b], o[:, b], w_B[:, :3], w_B[:, 3:]), axis=1)
                       for b in bodies}
        choice = choose_contact(self.model, wrench_body, (R[0], o[0]), options.contact, options.miss_tolerance_m)
        b = int(choice.body[0])
        if b < 0:
            return None, None
        return self.model.bodies[b].name, [round(float(x), 6) for x in choice.point[0]]

    @property
    def reading_step(self) -> list[float] | None:
        """The reading's quantization step per axis, from its first `STEP_SAMPLES` samples as an offline run
        estimates it (None before any sample)."""
        if not self.first_readings:
            return None
        first = np.concatenate(self.first_readings, axis=1)
        return [reading_step(first[a]) for a in range(6)]

    def poll(self) -> list[list[Located]]:
        """Events located since the last poll (each detected event's contacts), in order."""
        if self.worker is None:
            new, self.located = self.stream.located[len(self.located):], list(self.stream.located)
            return [[loc] for loc in new]
        out = self.worker.poll()
        for parts in out:
            self.located += parts
        return out

    def finish(self, timeout_s: float = 60.0):
        """The stream is over: ``(detection, located, timeline)`` as an offline run gives them."""
        if self.bias is None and self.head:  # shorter than the bias window: what there is
            raise_short(self.source, self.options.compensation.bias_window_s)
        if self.bias is None:
            raise InputError(self.source, "", "joint and wrench samples to watch; none arrived before the watch ended")
        if self.held:
            self._flush_held()
        self.stream.flush()
        if self.worker is not None:
            while self.worker.received < self.worker.sent:
                got = self.worker.poll(timeout_s)
                if not got:
                    break
                for parts in got:
                    self.located += parts
            self.worker.close()
            self.stream.located = list(self.located)
        detection, located = self.stream.result()
        return detection, located, self.stream.timeline

    def _flush_held(self) -> None:
        """At the end, the samples after a last gap: fitted on what there is, as an offline run fits a log's end."""
        assert self.derivatives is not None
        d = self.derivatives
        held: list[Any] = [np.concatenate([h[k] for h in self.held], axis=-1) if self.held[0][k] is not None
                           else None for k in range(5)]
        ht = held[0]
        if d.t.size >= 3:
            lo = d.done
            dq_est, ddq = savgol_derivatives(d.t, d.q, d.options, d.half, d.step, axis=-1, ends=(False, True),
                                             wanted=(lo, d.t.size))
            dq_est, ddq = dq_est[:, lo:], ddq[:, lo:]
        else:
            dq_est = ddq = np.zeros((held[1].shape[0], ht.size))
        self.held = []
        t, q, dq, reading, t_ns = held
        dq = dq if dq is not None else dq_est
        comp = self.options.compensation
        grav, iner = predict(self.model, q, dq, ddq, comp)
        assert self.bias is not None
        residual = reading * float(self.model.sensor.sign) - self.bias[:, None] - grav - iner
        self.stream.feed(t, q, residual, dq, ddq, t_ns)
        self._alarms()
        if self.on_samples is not None:
            self.on_samples(t_ns, q, residual)

    def close(self) -> None:
        if self.worker is not None:
            self.worker.close()


def raise_short(source: str, window_s: float) -> None:
    raise InputError(source, "", f"a stream longer than the {window_s:g} s rest window the sensor bias is "
                     "estimated on")
