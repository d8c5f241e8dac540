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

from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import InputError
from ..robot.model import RobotModel
from .detect import PERIOD_SAMPLES, Detection, DetectionOptions, Event, StreamingDetector, noise_of, sample_period
from .locate import Located, LocateOptions, check_surfaces, locate_one

BASE_BIN_S = 1e-3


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

    def add(self, t: np.ndarray, residual: np.ndarray) -> None:
        if t.size == 0:
            return
        if self.t0 is None:
            self.t0 = float(t[0])
        self.samples += t.size
        self.t_last = float(t[-1])
        j = np.floor((t - self.t0) / self.width).astype(np.int64)
        while j[-1] >= self.size:  # fold pairs of bins: the width doubles
            empty = np.full(self.size // 2, -np.inf)
            self.f = np.r_[np.maximum(self.f[0::2], self.f[1::2]), empty]
            self.m = np.r_[np.maximum(self.m[0::2], self.m[1::2]), empty]
            self.width *= 2
            j = np.floor((t - self.t0) / self.width).astype(np.int64)
        fn = np.sqrt(np.einsum("ij,ij->j", residual[:3], residual[:3]))
        mn = np.sqrt(np.einsum("ij,ij->j", residual[3:], residual[3:]))
        cuts = np.r_[0, np.flatnonzero(np.diff(j)) + 1]
        bins = j[cuts]
        self.f[bins] = np.maximum(self.f[bins], np.maximum.reduceat(fn, cuts))
        self.m[bins] = np.maximum(self.m[bins], np.maximum.reduceat(mn, cuts))

    def series(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bin centre times and the two envelopes, empty bins left out."""
        used = np.isfinite(self.f)
        t = (self.t0 or 0.0) + (np.flatnonzero(used) + 0.5) * self.width
        return t, self.f[used], self.m[used]

    @property
    def duration_s(self) -> float:
        return 0.0 if self.t0 is None else self.t_last - self.t0


@dataclass
class _Buffer:
    """Samples from global index ``start`` on, as a list of pieces (joined only when an event is located)."""

    start: int = 0
    pieces: list = field(default_factory=list)

    def append(self, t, q, w) -> None:
        self.pieces.append((t, q, w))

    def drop_before(self, index: int) -> None:
        while self.pieces and self.start + self.pieces[0][0].size <= index:
            self.start += self.pieces[0][0].size
            self.pieces.pop(0)

    def arrays(self):
        if len(self.pieces) > 1:
            self.pieces = [(np.concatenate([p[0] for p in self.pieces]),
                            np.concatenate([p[1] for p in self.pieces], axis=1),
                            np.concatenate([p[2] for p in self.pieces], axis=1))]
        return self.pieces[0]


class EventStream:
    """Detect and locate events in a residual fed chunk by chunk (see the module docstring).

    Args:
        model: the robot; detect_options, locate_options: as for the whole-log functions;
        source: the log's name for error messages.

    Raises:
        InputError: from the noise estimate (a log shorter than the quiet window) or a model without surfaces.
    """

    def __init__(self, model: RobotModel, detect_options: DetectionOptions = DetectionOptions(),
                 locate_options: LocateOptions = LocateOptions(), source: str = "log") -> None:
        self.model = model
        self.detect_options = detect_options
        self.locate_options = locate_options
        self.source = source
        self.bodies = check_surfaces(model)
        self.rng = np.random.default_rng(locate_options.seed)
        self.detector: StreamingDetector | None = None
        self.prefix: list = []
        self.buffer = _Buffer()
        self.timeline = Timeline()
        self.located: list[Located] = []

    def feed(self, t: np.ndarray, q: np.ndarray, residual: np.ndarray) -> None:
        """One chunk: (N,) times, (n, N) joint positions (rad), (6, N) residual in S."""
        self.timeline.add(t, residual)
        if self.detector is None:
            self.prefix.append((t, q, residual))
            t_all = np.concatenate([p[0] for p in self.prefix])
            if t_all[-1] < t_all[0] + self.detect_options.quiet_window_s or t_all.size <= PERIOD_SAMPLES:
                return
            self._start()
            return
        self._feed(t, q, residual)

    def _start(self) -> None:
        t = np.concatenate([p[0] for p in self.prefix])
        w = np.concatenate([p[2] for p in self.prefix], axis=1)
        noise = noise_of(self.detect_options, t, w, self.source)
        self.detector = StreamingDetector(self.detect_options, noise, sample_period(t))
        prefix, self.prefix = self.prefix, []
        for piece in prefix:
            self._feed(*piece)

    def _feed(self, t, q, residual) -> None:
        self.buffer.append(t, q, residual)
        self._locate(self.detector.feed(t, residual))
        self.buffer.drop_before(self.detector.keep_from)

    def _locate(self, events: list[Event]) -> None:
        if not events:
            return
        t, q, w = self.buffer.arrays()
        s = self.buffer.start
        detection = self.detector.detection
        for ev in events:
            local = replace(ev, onset=ev.onset - s, peak=ev.peak - s, end=ev.end - s)
            loc = locate_one(self.model, t, q, w, local, detection, self.locate_options, self.bodies, self.rng)
            loc.event = ev
            self.located.append(loc)

    def finish(self) -> tuple[Detection, list[Located]]:
        """The detection (noise, levels, events) and the located events, in time order."""
        if self.detector is None:
            if not self.prefix:
                raise InputError(self.source, "", "a residual with samples; there are none")
            self._start()
        self._locate(self.detector.finish())
        d = self.detector.detection
        return Detection([loc.event for loc in self.located], d.noise, d.on_n, d.off_n, d.band_n), self.located


def stream_events(chunks: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]], model: RobotModel,
                  detect_options: DetectionOptions = DetectionOptions(),
                  locate_options: LocateOptions = LocateOptions(), source: str = "log"):
    """Run an `EventStream` over ``(t, q, residual)`` chunks; returns ``(detection, located, timeline)``."""
    stream = EventStream(model, detect_options, locate_options, source)
    for t, q, w in chunks:
        stream.feed(t, q, w)
    detection, located = stream.finish()
    return detection, located, stream.timeline


def is_residual_table(path) -> bool:
    """Whether a table is a residual of `collide compensate` (it has stage columns such as ``gravity_fx``)."""
    from ..io.logs import WRENCH_COLUMNS, column_names

    return any(n.split("_")[0] in ("bias", "gravity", "inertia") and n.endswith(WRENCH_COLUMNS)
               for n in column_names(path))


def residual_chunks(path, model: RobotModel, compensation=None, angles: str = "rad", mcap=None,
                    chunk_rows: int | None = None):
    """``(t, q, residual)`` chunks of a residual table, or of a raw log compensated on the way."""
    from ..io.logs import DEFAULT_CHUNK_ROWS, LogReader
    from .compensate import CompensationOptions, compensate_chunks

    rows = chunk_rows or DEFAULT_CHUNK_ROWS
    if is_residual_table(path):
        with LogReader(path, model, "rad", rows) as reader:
            for c in reader:
                yield c.t, c.q, c.wrench
    else:
        for piece in compensate_chunks(path, model, compensation or CompensationOptions(), angles=angles,
                                       chunk_rows=rows, mcap=mcap):
            yield piece["t"], piece["q"], piece["residual"]


def residual_timeline(path, model: RobotModel) -> Timeline:
    """The `Timeline` of a residual table or raw log."""
    timeline = Timeline()
    for t, _q, w in residual_chunks(path, model):
        timeline.add(t, w)
    return timeline
