"""Staged compensation: what the robot itself puts on the sensor, subtracted stage by stage.

Stages, in order (PAPER §3, CONVENTIONS "Residual table"):

- ``bias``: the sensor's constant offset. Given, or estimated as the mean of
  ``reading − gravity − inertia`` over a rest window at the start of the log.
- ``gravity``: the robot's weight and its moment, from ``q`` alone.
- ``inertia``: the inertial reaction, from ``q``, ``dq``, ``ddq``
  (estimated from ``q`` when the log lacks them).

Readings are first multiplied by ``model.sensor.sign`` so that everything
here is the wrench of the contract (robot on sensor, in S); the residual is
then the external wrench. Long logs stream through in chunks with the
overlap the derivative filter needs, so memory stays bounded and the result
is that of the whole log at once.
"""

from __future__ import annotations

import contextlib
import itertools
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
from numba import njit

from ..atomic import atomic_path
from ..errors import InputError, check_number
from ..io.logs import DEFAULT_CHUNK_ROWS, WRENCH_COLUMNS, LogChunk, LogReader, StreamOptions, beyond_note
from ..robot import kernels
from ..robot.dynamics import base_wrench_parts
from ..robot.model import RobotModel
from .derivatives import DerivativeOptions, savgol_derivatives
from .detect import PERIOD_SAMPLES, time_unit
from .tuning import Tuning, fixed_tuning, motion_stretch, tune_derivatives

STAGES = ("bias", "gravity", "inertia")
REST_SPEED = 0.05  # rad/s: above this in the bias window, the robot is not at rest
MAX_PERIOD_S = 0.5  # a log sampled more slowly has its times in another unit than seconds (no arm logs at 2 Hz)


PIECE_ROWS = 1 << 15  # samples a piece of a stream holds at most (chunks are read larger): bounded memory
GROUP_ROWS = 1 << 17  # rows of `compensate_log`'s pieces; its writer takes at least half as many at once


@dataclass(frozen=True)
class CompensationOptions:
    """How to compensate.

    Attributes:
        stages: which of ``bias``, ``gravity``, ``inertia`` to subtract.
        bias: a known sensor offset (6 values in S, contract sign); estimated when None.
        bias_window_s: length of the rest window at the start used to estimate the bias.
        derivatives: the Savitzky–Golay window, order and causality for missing ``dq``/``ddq``
            (a window or order left None is tuned on the log: `ftcollide.stages.tuning`).
        backend: ``"auto"`` (compiled kernel where the model allows), ``"numba"`` or ``"numpy"``.
        threads: threads for the compiled kernel.
    """

    stages: tuple[str, ...] = STAGES
    bias: tuple[float, ...] | None = None
    bias_window_s: float = 0.5
    derivatives: DerivativeOptions = field(default_factory=DerivativeOptions)
    backend: str = "auto"
    threads: int = 1

    def __post_init__(self) -> None:
        unknown = [s for s in self.stages if s not in STAGES]
        if unknown:
            raise InputError("--stages", "", f"stages among {', '.join(STAGES)}, got {', '.join(unknown)}")
        if self.bias is not None and len(self.bias) != 6:
            raise InputError("--bias", "", "six values FX FY FZ MX MY MZ (N, N·m)")
        for v in self.bias or ():
            check_number("--bias", v, what="N, N·m")
        check_number("--bias-window", self.bias_window_s, 0.0, above=True, what="s")
        check_number("--threads", self.threads, 1, 256, integer=True)
        if self.backend not in ("auto", "numba", "numpy"):
            raise InputError("--backend", "", "auto, numba or numpy")


@njit(cache=True, nogil=True)
def _subtract_stages(residual, bias, grav, iner, use_bias, use_grav, use_iner, sumsq, peak):  # pragma: no cover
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


@dataclass
class StageStats:
    """Running RMS and peak of |residual| per axis after each stage (folded in by `_subtract_stages`)."""

    names: tuple[str, ...]
    count: int = 0
    sumsq: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    peak: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))

    def __post_init__(self) -> None:
        self.sumsq = np.zeros((len(self.names), 6))
        self.peak = np.zeros((len(self.names), 6))

    @property
    def rms(self) -> np.ndarray:
        return np.sqrt(self.sumsq / max(self.count, 1))

    def as_dict(self) -> dict:
        return {name: {"rms": dict(zip(WRENCH_COLUMNS, map(float, self.rms[k]), strict=True)),
                       "peak": dict(zip(WRENCH_COLUMNS, map(float, self.peak[k]), strict=True))}
                for k, name in enumerate(self.names)}


@dataclass
class Timings:
    """Where a compensation run's time went (s), per stage; threads that overlap are timed on their own.

    ``read`` and ``write`` are the reader and writer threads' CPU time (decoding
    and checking the log; encoding the table); ``read_wait`` and ``write_wait``
    the main thread's time spent waiting for them. The rest are wall times:
    ``tuning`` (opening the log, choosing the derivative filter), ``bias`` (the
    rest window), ``derivatives`` (on their own thread, a piece ahead),
    ``dynamics`` (the kernel), ``residual`` (stages subtracted, statistics,
    the sensor-offset fit), ``table`` (the output's columns); ``wall`` is the
    whole run.
    """

    wall: float = 0.0
    tuning: float = 0.0
    bias: float = 0.0
    read: float = 0.0
    read_wait: float = 0.0
    derivatives: float = 0.0
    dynamics: float = 0.0
    residual: float = 0.0
    table: float = 0.0
    write: float = 0.0
    write_wait: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


@dataclass
class CompensationResult:
    """What a compensation run measured (the table itself went to the output file)."""

    samples: int
    t_start: float
    t_end: float
    bias: np.ndarray
    bias_source: str
    derivatives_estimated: bool
    stats: StageStats
    warnings: list[str]
    derivatives: dict = field(default_factory=dict)  # the filter used and how it was chosen (`Tuning.as_dict`)
    timings: Timings = field(default_factory=Timings)
    residual: dict[str, np.ndarray] | None = None  # kept only when asked (small logs)
    sensor_offset: dict | None = None  # what the moment residual says of the sensor's origin (`OffsetFit`)
    axis_scale: list | None = None  # per axis, how the reading follows the model's wrench (`ScaleFit`; None: not told)

    @property
    def duration_s(self) -> float:
        return self.t_end - self.t_start


def predict(model: RobotModel, q, dq, ddq, options: CompensationOptions) -> tuple[np.ndarray, np.ndarray]:
    """Gravity and inertia parts of the wrench in S, axis-major (6, N) each, from (n, N) joints."""
    use_kernel = options.backend == "numba" or (options.backend == "auto" and kernels.supports(model))
    if use_kernel:
        return kernels.base_wrench_joint_major(model, q, dq, ddq, threads=options.threads)
    T = lambda x: None if x is None else x.T  # noqa: E731
    grav, iner = base_wrench_parts(model, q.T, T(dq), T(ddq), frame="sensor")
    return np.ascontiguousarray(grav.T), np.ascontiguousarray(iner.T)


@dataclass(frozen=True)
class _Piece:
    """Samples of the log to compensate, and the context their derivatives need.

    ``t`` and ``q`` span the samples with up to the margins' samples on each
    side; the samples themselves are ``[lo:hi]`` of them. Their other columns
    are given for those samples only: ``wrench`` (a new array, the caller's to
    change), ``dq`` and ``ddq`` as logged (or None).
    """

    t: np.ndarray
    q: np.ndarray
    lo: int
    hi: int
    wrench: np.ndarray
    dq: np.ndarray | None
    ddq: np.ndarray | None
    ends: tuple[bool, bool]  # whether ``t`` begins at the log's first sample, ends at its last


def _with_margins(chunks: Iterator[LogChunk], before: int, after: int, span: int = 0) -> Iterator[_Piece]:
    """The log in pieces with ``before`` samples of context ahead of each and ``after`` behind (fewer at its ends).

    A piece is a chunk's samples but its last ``after``, which wait for the next
    chunk to be their context, with the previous chunk's held samples in front:
    the pieces tile the log exactly once, whatever the chunk sizes. Only the
    times and joint positions are copied to join the context on, and the
    wrench (which becomes the residual). Chunks shorter than ``span`` (a whole
    filter window) or the context are joined with the following ones first.
    """
    it = _coalesced(chunks, max(before, after, span))
    ctx_t = ctx_q = None  # the ``before`` samples ahead of the held ones (copies: chunks are let go)
    held: list[LogChunk] = []  # samples received and not yet in a piece: the last ``after`` of a chunk, then it
    done = 0  # samples in pieces so far
    for chunk in it:
        held.append(chunk)
        count = sum(len(h) for h in held)
        if count <= after:
            continue
        piece = _piece(ctx_t, ctx_q, held, count - after, done)
        yield piece
        done += count - after
        back = max(piece.hi - before, 0)
        ctx_t, ctx_q = piece.t[back:piece.hi].copy(), piece.q[:, back:piece.hi].copy()
        rest = count - after
        if not after:
            held = []
        elif len(chunk) >= after:
            held = [_copy(_slice(chunk, len(chunk) - after, len(chunk)))]
        else:
            held = [_copy(_slice(_concat(held), rest, count))]
    if held:
        yield _piece(ctx_t, ctx_q, held, sum(len(h) for h in held), done, last=True)


def _piece(ctx_t, ctx_q, held: list[LogChunk], keep: int, done: int, last: bool = False) -> _Piece:
    """The first ``keep`` of the ``held`` samples (the log's ``done``-th on), with the context before them and
    the rest of ``held`` after; ``last``: nothing comes after ``held``."""
    lo = 0 if ctx_t is None else len(ctx_t)
    t = np.concatenate(([] if ctx_t is None else [ctx_t]) + [h.t for h in held])
    q = np.concatenate(([] if ctx_q is None else [ctx_q]) + [h.q for h in held], axis=1)

    def kept(get):
        if get(held[0]) is None:
            return None
        parts, count = [], 0
        for h in held:  # cut before joining: a slice of the joined array would keep all of it alive
            take = min(len(h), keep - count)
            if take > 0:
                parts.append(get(h)[:, :take])
                count += take
        return np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0].copy()

    wrench = kept(lambda h: h.wrench)
    return _Piece(t, q, lo, lo + keep, wrench, kept(lambda h: h.dq), kept(lambda h: h.ddq), (done == lo, last))


def _split(chunks: Iterable[LogChunk], rows: int) -> Iterator[LogChunk]:
    """The chunks, each longer than ``rows`` cut into as few parts of equal length (views, not copies)."""
    for chunk in chunks:
        parts = -(-len(chunk) // rows)
        if parts <= 1:
            yield chunk
            continue
        bounds = np.linspace(0, len(chunk), parts + 1).astype(int)
        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
            yield _slice(chunk, int(lo), int(hi))


def _coalesced(chunks: Iterator[LogChunk], least: int) -> Iterator[LogChunk]:
    """The chunks, those shorter than ``least`` samples joined with the ones after them (the last may be short)."""
    held: list[LogChunk] = []
    count = 0
    for chunk in chunks:
        held.append(chunk)
        count += len(chunk)
        if count >= least:
            yield held[0] if len(held) == 1 else _concat(held)
            held, count = [], 0
    if held:
        yield held[0] if len(held) == 1 else _concat(held)


def _concat(parts: list[LogChunk]) -> LogChunk:
    cat = lambda get: None if get(parts[0]) is None else np.concatenate([get(p) for p in parts], axis=1)  # noqa: E731
    return LogChunk(np.concatenate([p.t for p in parts]), cat(lambda p: p.q), cat(lambda p: p.dq),
                    cat(lambda p: p.ddq), cat(lambda p: p.wrench), parts[0].first_row)


def _slice(c: LogChunk, lo: int, hi: int) -> LogChunk:
    s = slice(lo, hi)
    cut = lambda x: None if x is None else x[:, s]  # noqa: E731
    return LogChunk(c.t[s], c.q[:, s], cut(c.dq), cut(c.ddq), c.wrench[:, s], c.first_row + lo)


def _copy(c: LogChunk) -> LogChunk:
    """A chunk that holds no view of another's arrays (so that one can be let go)."""
    own = lambda x: None if x is None else x.copy()  # noqa: E731
    return LogChunk(c.t.copy(), c.q.copy(), own(c.dq), own(c.ddq), c.wrench.copy(), c.first_row)


class _Pieces:
    """Compensates the pieces of a stream: derivatives, prediction, residual per stage."""

    def __init__(self, model: RobotModel, options: CompensationOptions, timings: Timings | None = None,
                 source: str = "the log") -> None:
        self.model = model
        self.options = options
        self.source = source
        self.half_width: int | None = None
        self.step: float | None = None
        self.timings = timings if timings is not None else Timings()

    def margin(self, first: LogChunk, t_head: np.ndarray) -> tuple[int, int]:
        """Context each chunk needs before and after it; fixes the derivative window for the whole log.

        The sample period is the median step of the log's first `PERIOD_SAMPLES`
        steps (``t_head``), not of its first chunk, so that any chunking filters
        with the same weights.
        """
        dt = float(np.median(np.diff(t_head))) if t_head.size > 1 else 0.0
        if dt >= MAX_PERIOD_S:  # t not in seconds: every time constant (filter, bias window) would be off
            raise InputError(self.source, "column t", f"times in seconds, samples at most {MAX_PERIOD_S:g} s apart; "
                             f"they are {dt:g} s apart: if t is in {time_unit(dt)}, convert it to seconds")
        if first.dq is not None and first.ddq is not None:
            return 0, 0
        dt = dt or 1.0
        self.half_width = self.options.derivatives.half_width(dt)
        self.step = dt
        # a whole window on each side, and one sample more for the step into it: a centred fit needs half
        # a window each side and a causal one a whole window before, but next to a gap in the samples (and
        # at a log's ends) the fit is that of the whole window after (or before) the gap, which reaches that
        # far, the causal one's too
        return 2 * self.half_width + 1, 2 * self.half_width + 1

    def derive(self, piece: _Piece):
        """``(piece, dq, ddq, reading)``: the piece's velocities and accelerations (logged or estimated), and
        its reading in the contract's sign (its own array, the caller's to change)."""
        clock = time.perf_counter()
        lo, hi = piece.lo, piece.hi
        if piece.dq is not None and piece.ddq is not None:
            dq, ddq = piece.dq, piece.ddq
        elif len(piece.t) < 3:
            dq = ddq = np.zeros((piece.q.shape[0], hi - lo))
        else:
            dq, ddq = savgol_derivatives(piece.t, piece.q, self.options.derivatives,
                                         self.half_width, self.step, axis=-1, ends=piece.ends)
            dq, ddq = dq[:, lo:hi], ddq[:, lo:hi]
            if piece.dq is not None:
                dq = piece.dq
        reading = piece.wrench
        if self.model.sensor.sign != 1:
            reading *= float(self.model.sensor.sign)
        self.timings.derivatives += time.perf_counter() - clock
        return piece, dq, ddq, reading

    def predict(self, piece: _Piece, dq: np.ndarray, ddq: np.ndarray, reading: np.ndarray):
        """Times, joints, velocities, reading, the two predictions and accelerations of the piece."""
        clock = time.perf_counter()
        q = piece.q[:, piece.lo:piece.hi]
        if "inertia" in self.options.stages or "bias" in self.options.stages:
            grav, iner = predict(self.model, q, dq, ddq, self.options)
        else:
            grav, iner = predict(self.model, q, None, None, self.options)
        self.timings.dynamics += time.perf_counter() - clock
        return piece.t[piece.lo:piece.hi], q, dq, reading, grav, iner, ddq

    def evaluate(self, piece: _Piece):
        """`derive` then `predict`, in this thread."""
        return self.predict(*self.derive(piece))


class _ReadAhead:
    """Reads (and validates) the next chunks on a background thread while this one is computed.

    pyarrow releases the GIL while decoding, so on two cores reading overlaps
    with the rest. At most ``depth`` chunks wait: memory stays bounded. Errors
    raised while reading surface here, in order. Reading starts on creation:
    a stream creates one before it tunes its filter, so the log is read on
    meanwhile.
    """

    _END = object()

    def __init__(self, chunks: Iterable[LogChunk], timings: Timings | None = None, depth: int = 1) -> None:
        from collections import deque
        from concurrent.futures import ThreadPoolExecutor

        self._it = iter(chunks)
        self.timings = timings if timings is not None else Timings()
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="collide-reader")
        self._pending = deque(self._pool.submit(self._read) for _ in range(depth))

    def _read(self):
        clock = time.thread_time()
        try:
            return next(self._it, self._END)
        finally:
            self.timings.read += time.thread_time() - clock

    def __iter__(self):
        return self

    def __next__(self) -> LogChunk:
        if not self._pending:
            raise StopIteration
        clock = time.perf_counter()
        try:
            chunk = self._pending.popleft().result()
        except BaseException:
            self.close()
            raise
        self.timings.read_wait += time.perf_counter() - clock
        if chunk is self._END:
            self.close()
            raise StopIteration
        self._pending.append(self._pool.submit(self._read))
        return chunk

    def close(self) -> None:
        """Stop reading (what is being read is finished first); idempotent."""
        for future in self._pending:
            future.cancel()
        self._pending.clear()
        self._pool.shutdown(wait=True)


def _iter_pieces(reader: Iterable[LogChunk], pieces: _Pieces, prefetch: bool = False,
                 read_ahead: bool = True, piece_rows: int = PIECE_ROWS) -> Iterator[tuple]:
    """The pieces of a stream, compensated; ``prefetch``: derivatives on a second thread, and (with
    ``read_ahead``) chunks read on a third, unless the caller reads ahead already."""
    ahead = _ReadAhead(reader, pieces.timings) if prefetch and read_ahead else None
    try:
        yield from _pieces_of(ahead if ahead is not None else reader, pieces, prefetch, piece_rows)
    finally:
        if ahead is not None:
            ahead.close()


def _pieces_of(reader: Iterable[LogChunk], pieces: _Pieces, prefetch: bool, piece_rows: int) -> Iterator[tuple]:
    it = iter(reader)
    try:
        first = next(it)
    except StopIteration:  # pragma: no cover - the reader raises on empty logs
        return

    head, count = [first], len(first)
    while count <= PERIOD_SAMPLES:  # the first steps of the log fix its sample period
        nxt = next(it, None)
        if nxt is None:
            break
        head.append(nxt)
        count += len(nxt)
    before, after = pieces.margin(first, np.concatenate([c.t for c in head])[:PERIOD_SAMPLES + 1])
    span = 0 if pieces.half_width is None else 2 * pieces.half_width + 2
    cut = _with_margins(_split(itertools.chain(head, it), piece_rows), before, after, span)
    if not prefetch:
        for piece in cut:
            yield pieces.evaluate(piece)
        return
    # Derivatives of the next piece on a second thread while this one's dynamics run here (both
    # compiled without the GIL): with the reader's and the writer's threads, both cores work.
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="collide-derivatives") as pool:
        ahead = None
        for piece in cut:
            nxt = pool.submit(pieces.derive, piece)
            if ahead is not None:
                yield pieces.predict(*ahead.result())
            ahead = nxt
        if ahead is not None:
            yield pieces.predict(*ahead.result())


def estimate_bias(
    path: str | Path, model: RobotModel, options: CompensationOptions, angles: str = "rad",
    chunk_rows: int = 8192, mcap: StreamOptions | None = None, head: list[LogChunk] | None = None,
) -> tuple[np.ndarray, list[str]]:
    """Mean of ``reading − model`` over the rest window at the start of the log.

    ``head``: the log's first chunks, already read (by the filter's tuning);
    the file is opened again only when they do not cover the window.

    Raises:
        InputError: the log is shorter than the window.
    """
    if head:
        found = _bias_over(iter(_window_head(head, options)), path, model, options)
        if found is not None:
            return found
    with LogReader(path, model, angles, chunk_rows, mcap=mcap) as reader:
        found = _bias_over(reader, path, model, options)
    if found is None:
        raise InputError(path, "", f"a log longer than the {options.bias_window_s:g} s rest window used "
                         "to estimate the sensor bias: shorten --bias-window or give --bias")
    return found


def _window_head(head: list[LogChunk], options: CompensationOptions) -> list[LogChunk]:
    """The first chunks cut to the bias window and a second beyond it, with room for the derivative
    window: the samples the bias is computed from, no more (a chunk may hold minutes)."""
    t0 = head[0].t[0]
    span = options.bias_window_s + 1.0 + 2 * (options.derivatives.window_s or 0.0)
    out = []
    for chunk in head:
        stop = int(np.searchsorted(chunk.t, t0 + span))
        out.append(chunk if stop == len(chunk) else _slice(chunk, 0, stop))
        if stop < len(chunk):
            break
    return [c for c in out if len(c)]


def _bias_over(chunks, path, model: RobotModel, options: CompensationOptions):
    """`estimate_bias` on these chunks: ``(bias, warnings, predicted)``, or None when they end inside the window."""
    pieces = _Pieces(model, options, source=str(path))
    warnings: list[str] = []
    parts: list[np.ndarray] = []  # the window's samples, summed once at the end: the same bits for any chunking
    model_parts: list[np.ndarray] = []
    t0 = None
    fast = 0.0
    covered = False
    for t, _q, dq, reading, grav, iner, _ddq in _iter_pieces(chunks, pieces):
        t0 = t[0] if t0 is None else t0
        inside = t < t0 + options.bias_window_s
        model_part = (grav if "gravity" in options.stages else 0) + \
            (iner if "inertia" in options.stages else 0)
        parts.append((reading - model_part)[:, inside])
        model_parts.append((grav + iner)[:, inside])
        fast = max(fast, float(np.abs(dq[:, inside]).max()) if inside.any() else 0.0)
        if not inside[-1]:
            covered = True
            break
    if not covered:
        return None
    if fast > REST_SPEED:
        warnings.append(f"the robot moves during the bias window (|dq| up to {fast:.3g} rad/s): "
                        "the bias absorbs any model error of that motion")
    bias, predicted = np.concatenate(parts, axis=1).mean(axis=1), np.concatenate(model_parts, axis=1).mean(axis=1)
    _check_sign(path, model, bias, predicted, options)
    return bias, warnings, predicted


OFFSET_GATE_N = 3.0  # samples whose residual force is above this are left out of the offset fit (contacts)
OFFSET_WARN_M = 0.005  # an offset this large, and well determined, is worth a warning
OFFSET_STRIDE = 8  # three unknowns: every 8th sample identifies them as well, for an eighth of the time


@njit(cache=True, nogil=True)
def _offset_sums(grav, iner, residual, f_rest, first, stride, gate2, acc):  # pragma: no cover - compiled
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


class OffsetFit:
    """Where the sensor's origin really is, from the moment residual of contact-free motion.

    A sensor whose origin sits at ``d`` from the one the model assumes reads
    the moment ``m − d × f``; the bias window absorbs ``d × f`` of the rest
    pose, so the residual moment is ``Δf × d`` with ``Δf`` the model's force
    minus the rest pose's. Least squares over the samples whose residual
    force is small (no contact) gives ``d`` and, from the moment noise, its
    standard error per axis: a robot at rest identifies nothing, the forces
    of its motion identify the components they are perpendicular to.
    """

    def __init__(self, f_rest: np.ndarray) -> None:
        self.f_rest = np.asarray(f_rest, dtype=float)
        self.normal = np.zeros((3, 3))
        self.rhs = np.zeros(3)
        self.mm = 0.0
        self.n = 0

    def add(self, grav: np.ndarray, iner: np.ndarray, residual: np.ndarray, start: int = 0) -> None:
        """Fold in a piece whose first sample is the log's ``start``-th (its predicted gravity and inertia
        wrench, its residual): every `OFFSET_STRIDE`-th sample of the log, by its index, so any chunking
        folds in the same ones."""
        acc = np.zeros(14)  # normal (9), rhs (3), Σ|m|², count
        _offset_sums(grav, iner, residual, self.f_rest, (-start) % OFFSET_STRIDE, OFFSET_STRIDE,
                     OFFSET_GATE_N**2, acc)
        self.normal += acc[:9].reshape(3, 3)
        self.rhs += acc[9:12]
        self.mm += acc[12]
        self.n += int(acc[13])

    def solve(self) -> dict | None:
        """``{"offset_m", "std_m", "explained"}`` (S axes), or None with too few samples."""
        if self.n < 100:
            return None
        w, v = np.linalg.eigh(self.normal)
        good = w > 1e-9 * max(w.max(), 1e-300)
        inv = (v[:, good] / w[good]) @ v[:, good].T
        d = inv @ self.rhs
        sigma2 = max((self.mm - float(self.rhs @ d)) / max(3 * self.n - 3, 1), 0.0)
        std = np.sqrt(np.maximum(np.diag(inv), 0.0) * sigma2)
        std[np.diag(inv) <= 0] = np.inf
        explained = float(self.rhs @ d) / self.mm if self.mm > 0 else 0.0
        return {"offset_m": d.tolist(), "std_m": std.tolist(), "explained": explained}

    def warning(self, model: RobotModel) -> str | None:
        fit = self.solve()
        if fit is None:
            return None
        d, std = np.asarray(fit["offset_m"]), np.asarray(fit["std_m"])
        known = std < 0.002
        if fit["explained"] < 0.5 or not np.any(known & (np.abs(d) > OFFSET_WARN_M) & (np.abs(d) > 5 * std)):
            return None
        parts = ", ".join(f"{a} {1000 * d[k]:+.1f} ± {1000 * std[k]:.1f} mm" if known[k] else f"{a} not determined"
                          for k, a in enumerate("xyz"))
        T = np.asarray(model.sensor.T_B_S)
        return (f"the moment residual fits a sensor origin {parts} from the one the model gives "
                f"({', '.join(f'{1000 * v:.1f}' for v in T[:3, 3])} mm in B; explains {100 * fit['explained']:.0f} % "
                "of the moment residual): check the sensor mount (--sensor-pose)")


SCALE_STRIDE = 8  # every 8th sample of the log, by its index (any chunking folds in the same ones)
SCALE_OK = (0.5, 3.0)  # an axis whose fitted scale is outside is said (a payload carried gave 1.47)
SCALE_MOTION = (2.0, 2.0, 2.0, 0.2, 0.2, 0.2)  # N, N·m: the model's wrench must vary this much (std) to tell
SCALE_GATE = np.array([3.0, 3.0, 3.0, 0.3, 0.3, 0.3])  # N, N·m: a residual within this is no contact (`ScaleFit`)


@njit(cache=True, nogil=True)
def _scale_sums(grav, iner, residual, first, stride, gate, acc):  # pragma: no cover - compiled
    # per axis, over every stride-th sample, the residual within the gate (0) or not (1): Σp, Σp², Σe, Σe·p
    # and the count, p the model's wrench, e the residual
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


class ScaleFit:
    """How strongly each axis of the reading follows the model's wrench as the robot moves.

    The reading less the bias is fitted, per axis, as ``s · p + c`` with ``p``
    the model's gravity and inertia wrench; the residual is the rest, so
    ``s = 1 + cov(residual, p) / var(p)``. A sensor in the contract's units,
    signs and mount, on a model with the right masses, gives ``s ≈ 1`` on
    every axis the motion moves; ``−1`` is an axis of the opposite sign, about
    1000 a unit a thousand times too small (mN, N·mm), 0 a channel that does
    not follow the robot, and anything far from 1 a model (or a scale) that is
    off. Between `SCALE_OK`'s bounds nothing is said: a payload the model does
    not carry (2 kg on this 10 kg arm, held for most of a log, gave up to 1.47)
    and a model somewhat off are the baseline tracker's and `calibrate`'s to
    tell. At rest, or on an axis the motion barely moves, nothing is
    determined and nothing is said.

    Contacts are left out without knowing where they are: where at least half
    of an axis's samples have a residual within `SCALE_GATE`, which no contact
    has, the model fits that axis and it is fitted on those; otherwise the
    axis is off by far, and all its samples are fitted (a gate would cut off
    the very samples that show by how much). The gate is fixed and the samples
    every `SCALE_STRIDE`-th of the log, so any chunking gives the same fit.
    """

    def __init__(self) -> None:
        self.acc = np.zeros((6, 2, 5))

    def add(self, grav: np.ndarray, iner: np.ndarray, residual: np.ndarray, start: int = 0) -> None:
        """Fold in a piece whose first sample is the log's ``start``-th."""
        _scale_sums(grav, iner, residual, (-start) % SCALE_STRIDE, SCALE_STRIDE, SCALE_GATE, self.acc)

    def scales(self) -> np.ndarray:
        """Per axis the fitted scale, NaN where the model's wrench varies too little to tell."""
        inside, every = self.acc[:, 0], self.acc.sum(axis=1)
        sums = np.where((inside[:, 4] >= 0.5 * every[:, 4])[:, None], inside, every)  # (6, 5)
        n = np.maximum(sums[:, 4], 1.0)
        mean_p = sums[:, 0] / n
        var_p = sums[:, 1] / n - mean_p**2
        cov = sums[:, 3] / n - mean_p * sums[:, 2] / n
        moved = (sums[:, 4] >= 100) & (var_p > np.square(SCALE_MOTION))
        return np.where(moved, 1.0 + cov / np.where(moved, var_p, 1.0), np.nan)

    def warning(self) -> str | None:
        s = self.scales()
        off = [k for k in range(6) if np.isfinite(s[k]) and not SCALE_OK[0] <= s[k] <= SCALE_OK[1]]
        if not off:
            return None
        axes = ", ".join(f"{WRENCH_COLUMNS[k]} {s[k]:,.0f}×" if abs(s[k]) >= 100 else f"{WRENCH_COLUMNS[k]} {s[k]:.2f}×"
                         for k in off)
        hints = []
        if any(s[k] < -SCALE_OK[0] for k in off):
            hints.append("near −1 an axis of the opposite sign (the sensor's mount, --sensor-pose)")
        if any(-SCALE_OK[0] <= s[k] < SCALE_OK[0] for k in off):
            hints.append("near 0 a channel that does not measure this axis, or a unit larger than N (kgf: 0.10, "
                         "lbf: 0.22)")
        if any(SCALE_OK[1] < s[k] <= 100 for k in off):
            hints.append("a few times 1 a scaled channel or a model far lighter than the robot (collide calibrate)")
        if any(s[k] > 100 for k in off):
            hints.append("near 1000 a unit a thousand times too small (mN for N, N·mm for N·m)")
        return (f"the reading follows the model's wrench of the robot's own motion by a scale far from 1 on "
                f"{axes} (fitted on the log's motion): {'; '.join(hints)}; the residual on those axes is not "
                "what contacts alone put there")


def _check_sign(path, model: RobotModel, bias: np.ndarray, predicted: np.ndarray, options) -> None:
    """A reading whose sign is the model's opposite gives a 'bias' of twice the robot's weight: say so.

    With the other sign the reading fits the model within a small offset, as
    a real sensor's does (a few per cent of the weight), so the fit tells the
    two apart at rest, in any pose.
    """
    weight = model.total_mass * float(np.linalg.norm(model.gravity))
    if weight <= 0 or "gravity" not in options.stages:
        return
    reading = bias + predicted  # the mean reading, in the contract's sign as the model's sign makes it
    flipped = -reading - predicted
    if np.linalg.norm(bias[:3]) > 0.5 * weight and np.linalg.norm(flipped[:3]) < 0.25 * np.linalg.norm(bias[:3]):
        other = -model.sensor.sign
        raise InputError(path, f"the first {options.bias_window_s:g} s (robot at rest)",
                         f"a reading that fits the robot's weight: the force reads "
                         f"({reading[0]:+.1f}, {reading[1]:+.1f}, {reading[2]:+.1f}) N where the model gives "
                         f"({predicted[0]:+.1f}, {predicted[1]:+.1f}, {predicted[2]:+.1f}) N, which fits sign "
                         f"{other:+d} within {np.linalg.norm(flipped[:3]):.1f} N: the sensor reports the opposite "
                         f"sign; pass --sensor-sign {other}")


def _first_seconds(chunks: Iterable[LogChunk], seconds: float) -> list[LogChunk]:
    """The chunks of a log up to the first that ends ``seconds`` after its start."""
    head: list[LogChunk] = []
    for chunk in chunks:
        head.append(chunk)
        if chunk.t.size and chunk.t[-1] - head[0].t[0] >= seconds:
            break
    return head


REPLAY_ROWS = 1 << 19  # samples read while tuning that are kept for the main pass instead of read again
READ_AHEAD = 2  # chunks read ahead of the main pass (two: the tuning takes as long as reading one or two)


class _Recorder:
    """Iterates a reader's chunks and keeps those it passed on, up to ``limit`` samples, to be replayed."""

    def __init__(self, chunks: Iterable[LogChunk], limit: int) -> None:
        self.rest = iter(chunks)
        self.chunks: list[LogChunk] | None = []  # None once more than ``limit`` samples went by
        self.limit, self.rows = limit, 0

    def __iter__(self):
        return self

    def __next__(self) -> LogChunk:
        chunk = next(self.rest)
        if self.chunks is not None:
            self.rows += len(chunk)
            self.chunks.append(chunk)
            if self.rows > self.limit:
                self.chunks = None
        return chunk


def _replayed(kept: list[LogChunk], rest: Iterator[LogChunk]) -> Iterator[LogChunk]:
    """``kept`` then ``rest``, each kept chunk let go once it is passed on (memory stays bounded)."""
    kept.reverse()
    while kept:
        yield kept.pop()
    yield from rest


class CompensationStream:
    """Staged compensation of a log, one piece at a time (the core of `compensate_log`).

    ``path`` is a log file, or an iterator of `LogChunk` (then the bias must be given
    in ``options.bias`` or the stage left out). Iterating yields, per piece,
    ``{"t": (N,), "q", "dq", "ddq": (n, N), "residual": (6, N), "parts": {stage: (6, N) or (6, 1)}}``
    (residual in S, contract sign); when the iteration is
    over, ``result`` holds what the run measured. The chunks read to tune the filter and
    estimate the bias are kept and the same reader goes on from there; only a log whose
    first motion comes after more than `REPLAY_ROWS` samples is opened a second time.
    """

    def __init__(self, path: str | Path, model: RobotModel, options: CompensationOptions = CompensationOptions(),
                 angles: str = "rad", chunk_rows: int = DEFAULT_CHUNK_ROWS, mcap: StreamOptions | None = None,
                 progress: Callable[[int, int | None], None] | None = None, piece_rows: int = PIECE_ROWS) -> None:
        self.path, self.model, self.options, self.angles = path, model, options, angles
        self.piece_rows = piece_rows
        self.chunk_rows, self.mcap, self.progress = min(chunk_rows, rows_for(model)), mcap, progress
        self.result: CompensationResult | None = None
        self.tuning: Tuning | None = None  # the derivative filter, known once iteration has begun
        self.timings = Timings()
        self.head: list[LogChunk] | None = None  # the log's first chunks, read while tuning the filter
        self._reader: LogReader | None = None  # the file's reader, open from the tuning to the end
        self._recorder: _Recorder | None = None
        self._ahead: _ReadAhead | None = None  # reading on from the tuning

    def _tuning(self):
        """The derivative filter for this log, and the chunks to read when they come from memory.

        A window or order not given is tuned on the log's first minute of motion
        (`ftcollide.stages.tuning`); a log that carries dq and ddq needs no filter.
        """
        d, chunks = self.options.derivatives, None
        if isinstance(self.path, str | Path):
            # the first chunks are kept: the bias window is taken from them and the main pass replays
            # them (opening an MCAP file costs a scan of it, a Parquet one the decoding of a row group)
            keep_s = self.options.bias_window_s + 1.0
            reader = self._reader = LogReader(self.path, self.model, self.angles, self.chunk_rows, mcap=self.mcap)
            reader.open()
            recorder = self._recorder = _Recorder(reader, REPLAY_ROWS)
            logged = reader.columns.dq is not None and reader.columns.ddq is not None
            if logged or d.fixed:
                self.head = _first_seconds(recorder, keep_s)
                self._read_on(recorder)
                return fixed_tuning(d, logged=logged), None
            self.head, stretch = motion_stretch(recorder, keep_s=keep_s)
            self._read_on(recorder)  # the log is read on while the filter is tuned and the bias estimated
        else:
            it = iter(self.path)
            first = next(it)
            if first.dq is not None and first.ddq is not None:
                return fixed_tuning(d, logged=True), itertools.chain([first], it)
            if d.fixed:
                return fixed_tuning(d), itertools.chain([first], it)
            read, stretch = motion_stretch(itertools.chain([first], it))
            chunks = itertools.chain(read, it)
        if stretch is not None:
            stretch["wrench"] = stretch["wrench"] * float(self.model.sensor.sign)
        return tune_derivatives(self.model, stretch, d), chunks

    def _read_on(self, recorder: _Recorder) -> None:
        """Go on reading the log, on a background thread, from where the tuning stopped."""
        if recorder.chunks is not None:  # else the main pass reads the log again from its start
            self._ahead = recorder.rest = _ReadAhead(recorder.rest, self.timings, depth=READ_AHEAD)

    def _abandon(self) -> None:
        """Close what the tuning opened (after a failure)."""
        if self._ahead is not None:
            self._ahead.close()
        if self._reader is not None:
            self._reader.close()

    def _main_reader(self, stack: contextlib.ExitStack) -> tuple[LogReader, Iterable[LogChunk], bool]:
        """The file's reader, its chunks from the first (those read while tuning, then the rest), and whether
        they still need reading ahead."""
        reader, recorder, ahead = self._reader, self._recorder, self._ahead
        self._reader = self._recorder = self._ahead = None
        stack.callback(reader.close)
        if ahead is not None:
            stack.callback(ahead.close)
        if recorder.chunks is not None:
            return reader, _replayed(recorder.chunks, recorder.rest), ahead is None
        reader.close()  # too much was read to keep it: from the start again
        reader = stack.enter_context(LogReader(self.path, self.model, self.angles, self.chunk_rows, mcap=self.mcap))
        return reader, reader, True

    def __iter__(self):
        timings = self.timings = Timings()
        began = time.perf_counter()
        try:
            self.tuning, chunks = self._tuning()
        except BaseException:
            self._abandon()
            raise
        timings.tuning = time.perf_counter() - began
        options, model = replace(self.options, derivatives=self.tuning.options), self.model
        stages = tuple(s for s in STAGES if s in options.stages)
        warnings: list[str] = []
        offsets = None  # the sensor-offset check needs the bias window's force (estimated bias only)
        scales = ScaleFit() if {"gravity", "inertia"} <= set(stages) else None
        if "bias" in stages:
            if options.bias is None and not isinstance(self.path, str | Path):
                raise ValueError("a stream of chunks needs a given bias (options.bias) or no bias stage")
            if options.bias is not None:
                bias, bias_source = np.asarray(options.bias, dtype=float), "given"
            else:
                try:
                    bias, warnings, at_rest = estimate_bias(self.path, model, options, self.angles,
                                                            min(self.chunk_rows, 8192), self.mcap, self.head)
                except BaseException:
                    self._abandon()
                    raise
                self.head = None
                offsets = OffsetFit(at_rest[:3])
                bias_source = f"mean over the first {options.bias_window_s:g} s"
        else:
            bias, bias_source = np.zeros(6), "not subtracted"
        timings.bias = time.perf_counter() - began - timings.tuning
        stats = StageStats(("raw", *stages))
        t_start = t_end = float("nan")
        pieces = _Pieces(model, options, timings, str(self.path) if isinstance(self.path, str | Path) else "the stream")
        with contextlib.ExitStack() as stack:
            read_ahead = True
            if isinstance(self.path, str | Path):
                reader, source, read_ahead = self._main_reader(stack)
                estimated = reader.columns.ddq is None
                total = reader.n_rows
            else:  # chunks from memory (a live stream, a generator)
                first = next(chunks)
                estimated, total = first.ddq is None, None
                source = itertools.chain([first], chunks)
            for t, q, dq, reading, grav, iner, ddq in _iter_pieces(source, pieces, prefetch=True,
                                                                    read_ahead=read_ahead,
                                                                    piece_rows=self.piece_rows):
                clock = time.perf_counter()
                if stats.count == 0:
                    t_start = float(t[0])
                t_end = float(t[-1])
                start = stats.count
                stats.count += len(t)
                residual = reading  # a new array (`_Pieces.predict`): subtracted from in place
                parts = {"bias": bias[:, None], "gravity": grav, "inertia": iner}
                _subtract_stages(residual, bias, grav, iner, "bias" in stages, "gravity" in stages,
                                 "inertia" in stages, stats.sumsq, stats.peak)
                if offsets is not None:
                    offsets.add(grav, iner, residual, start)
                if scales is not None:
                    scales.add(grav, iner, residual, start)
                timings.residual += time.perf_counter() - clock
                yield {"t": t, "q": q, "dq": dq, "ddq": ddq, "residual": residual,
                       "parts": {st: parts[st] for st in stages}}
                if self.progress is not None:
                    self.progress(stats.count, total)
            if isinstance(self.path, str | Path) and reader.mcap_log is not None:
                warnings += reader.mcap_log.notes  # known once the recording has been read
            beyond = beyond_note(reader.columns, model) if isinstance(self.path, str | Path) else None
            if beyond is not None:
                warnings.append(beyond)
        if offsets is not None and offsets.warning(model) is not None:
            warnings.append(offsets.warning(model))
        scale_warning = None if scales is None else scales.warning()
        if scale_warning is not None:
            warnings.append(scale_warning)
        timings.wall = time.perf_counter() - began
        self.result = CompensationResult(stats.count, t_start, t_end, bias, bias_source, estimated, stats, warnings,
                                         derivatives=self.tuning.as_dict(), timings=timings,
                                         sensor_offset=None if offsets is None else offsets.solve(),
                                         axis_scale=None if scales is None else
                                         [None if not np.isfinite(v) else float(v) for v in scales.scales()])


RESIDUAL_FORMAT = "collide-residual/2"  # Parquet metadata ``collide.format`` (schemas/residual.schema.json)


def residual_table(piece: dict, stage_columns: bool = False) -> dict[str, np.ndarray]:
    """The residual table's columns (CONVENTIONS "Residual table") for one piece of a `CompensationStream`.

    By default the lean table: ``t``, the joint positions, the residual, and the
    bias it was compensated with (``bias_fx`` …, constant: they mark the table
    as a residual, which a CSV has no other way to say, and cost little). The
    gravity and inertia predictions, 12 columns of the 31, are for diagnosis:
    ``stage_columns=True`` adds them.
    """
    t, q, residual = piece["t"], piece["q"], piece["residual"]
    table: dict[str, np.ndarray] = {"t": t}
    table |= {f"q{k + 1}": q[k] for k in range(q.shape[0])}  # the pose, for localization
    table |= {c: residual[i] for i, c in enumerate(WRENCH_COLUMNS)}
    parts = dict(piece["parts"])
    parts.setdefault("bias", np.zeros((6, 1)))  # not subtracted: zero, still the residual's mark
    for stage in STAGES:
        if stage not in parts or (stage != "bias" and not stage_columns):
            continue
        part = np.broadcast_to(parts[stage], residual.shape)
        table |= {f"{stage}_{c}": part[i] for i, c in enumerate(WRENCH_COLUMNS)}
    return table


def table_metadata(stream: CompensationStream) -> dict[str, str]:
    """The residual table's Parquet metadata: how its derivatives were estimated (``collide.derivatives``, JSON)."""
    import json

    return {"collide.format": RESIDUAL_FORMAT, "collide.derivatives": json.dumps(stream.tuning.as_dict())}


def table_derivatives(path) -> dict | None:
    """The derivative record of a residual table written by `compensate_log` (None for CSV or older tables)."""
    import json

    if not str(path).lower().endswith((".parquet", ".pq")):
        return None
    meta = pq.ParquetFile(path).schema_arrow.metadata or {}
    raw = meta.get(b"collide.derivatives")
    return None if raw is None else json.loads(raw)


def rows_for(model: RobotModel) -> int:
    """Samples per chunk for this model: the default for six joints, fewer for more (memory grows with both)."""
    return max(1024, DEFAULT_CHUNK_ROWS * 6 // max(model.n_joints, 6))


def refuse_overwriting_inputs(outputs, inputs) -> None:
    """An output that is one of the inputs would replace it: refused before anything is read."""
    from ..atomic import OutputError

    given = {Path(p).resolve() for p in inputs if p is not None and isinstance(p, str | Path)}
    for out in outputs:
        if Path(out).resolve() in given:
            raise OutputError(out, "this is an input of the same command: writing there would replace it "
                              "(choose another output)")


def compensate_chunks(path, model: RobotModel, options: CompensationOptions = CompensationOptions(),
                      angles: str = "rad", chunk_rows: int = DEFAULT_CHUNK_ROWS, mcap: StreamOptions | None = None):
    """The pieces of a `CompensationStream` (for callers that need no run summary)."""
    yield from CompensationStream(path, model, options, angles, chunk_rows, mcap)


def compensate_log(
    path: str | Path,
    model: RobotModel,
    options: CompensationOptions = CompensationOptions(),
    out: str | Path | None = None,
    angles: str = "rad",
    keep: bool = False,
    progress: Callable[[int, int | None], None] | None = None,
    chunk_rows: int = DEFAULT_CHUNK_ROWS,
    mcap: StreamOptions | None = None,
    stage_columns: bool = False,
) -> CompensationResult:
    """Compensate a whole log, streaming it, and write the residual table.

    Args:
        path: the log (CSV, Parquet or MCAP).
        model: the robot.
        options: stages, bias, derivative window, backend.
        out: residual table to write (``.parquet`` or ``.csv``), whole or not at all.
        angles: unit of the joint columns, ``"rad"`` or ``"deg"``.
        keep: also return the residual table in memory (for small logs), with every stage's columns.
        progress: called with (samples done, total or None) after each chunk.
        stage_columns: write the gravity and inertia predictions too (`residual_table`).

    Raises:
        InputError: bad log or options (nothing is written).
    """
    began = time.perf_counter()
    # pieces as large as the writer's row groups: a piece costs the main thread about half a millisecond
    # (building its table, handing it on), which a stream to detection saves back and this does not
    stream = CompensationStream(path, model, options, angles, chunk_rows, mcap, progress, piece_rows=GROUP_ROWS)
    if out is not None:
        refuse_overwriting_inputs([out], [path, mcap.wrench_file if mcap is not None else None])
    writer_fn = _table_writer(out, lambda: table_metadata(stream)) if out is not None else None
    kept: list[dict[str, np.ndarray]] = []
    with _maybe(writer_fn) as write:
        for piece in stream:
            clock = time.perf_counter()
            if write is not None:
                write(residual_table(piece, stage_columns))
            if keep:
                kept.append(residual_table(piece, stage_columns=True))
            stream.timings.table += time.perf_counter() - clock
    result = stream.result
    if writer_fn is not None:  # the writer's share (its wait was counted in the table time: taken out)
        result.timings.write, result.timings.write_wait = writer_fn.busy, writer_fn.waited
        result.timings.table -= writer_fn.waited
    result.timings.wall = time.perf_counter() - began  # the whole call, the last write and the rename included
    if keep and kept:
        result.residual = {k: np.concatenate([np.asarray(p[k]) for p in kept]) for k in kept[0]}
    return result


class _maybe:
    """Context manager that is a no-op when given None."""

    def __init__(self, cm) -> None:
        self.cm = cm

    def __enter__(self):
        return None if self.cm is None else self.cm.__enter__()

    def __exit__(self, *exc):
        return None if self.cm is None else self.cm.__exit__(*exc)


def _compression(batch: pa.Table) -> dict[str, str]:
    """Snappy for the constant columns, none for the rest, decided on the first chunk.

    Measured floats (poses, residuals, inertial predictions) shrank by 1.5-4 %
    (a 1e6-row file: 164 MB all snappy, 168 MB so) for a third of the writer
    thread's time; constant columns (the bias stage, the gravity force, which
    is ``M g`` in any pose) shrink to nearly nothing, nearly for free. The
    evenly spaced ``t`` shrank by half, 4 bytes a sample, for a fifth of the
    writer's time (measured on this disk, writing the lean table's columns
    but the constant bias: 92 against 113 ns a sample): left plain.
    """
    choice = {}
    for name in batch.column_names:
        x = batch.column(name).to_numpy()
        constant = x.size == 0 or bool(np.all(x == x[0]))
        choice[name] = "snappy" if constant else "none"
    return choice


class _table_writer:
    """Streams tables into a Parquet or CSV file that appears only when complete.

    Writing runs on a background thread (pyarrow releases the GIL), so the
    next chunk is computed while the previous one is encoded. Parquet has no
    dictionary encoding, snappy only for the columns that compress, and
    statistics for ``t`` only: float residuals do not compress, and trying
    (zstd with dictionaries, the default) cost more than the whole pipeline.
    """

    def __init__(self, out: str | Path, metadata: Callable[[], dict[str, str]] | None = None) -> None:
        self.out = Path(out)
        self.metadata = metadata  # Parquet key-value metadata, asked for at the first write
        suffix = self.out.suffix.lower()
        if suffix not in (".parquet", ".csv"):
            raise InputError(self.out, "", "an output ending in .parquet or .csv")
        self.kind = suffix[1:]
        self._atomic = atomic_path(self.out)
        self._writer = None
        self._pool = None
        self._pending = None
        self._held: list[pa.Table] = []  # tables not yet handed to the writer thread
        self._held_rows = 0
        self.busy = 0.0  # the writer thread's CPU time (s)
        self.waited = 0.0  # the caller's time waiting for it (s)

    def __enter__(self):
        from concurrent.futures import ThreadPoolExecutor

        self._tmp = self._atomic.__enter__()
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="collide-writer")
        return self.write

    def _write(self, batch: pa.Table) -> None:
        clock = time.thread_time()
        try:
            self._write_batch(batch)
        finally:
            self.busy += time.thread_time() - clock

    def _write_batch(self, batch: pa.Table) -> None:
        if self._writer is None and self.kind == "parquet" and self.metadata is not None:
            self._schema_metadata = self.metadata()
        if self.kind == "parquet" and self.metadata is not None:
            batch = batch.replace_schema_metadata(self._schema_metadata)
        if self._writer is None:
            if self.kind == "parquet":
                # statistics only where a reader filters (time); no dictionaries, not even for the
                # constant bias columns: hashing each value cost the writer thread a third more than
                # plain pages. Snappy only where it pays (see _compression). Values handed to the
                # encoder 64 Ki at a time instead of 1 Ki: 15 % less writer time, pages still ~1 MB.
                self._writer = pq.ParquetWriter(self._tmp, batch.schema, compression=_compression(batch),
                                                use_dictionary=False, write_statistics=["t"],
                                                write_batch_size=1 << 16)
            else:
                self._writer = pacsv.CSVWriter(self._tmp, batch.schema)
        self._writer.write_table(batch)

    def write(self, table: dict[str, np.ndarray]) -> None:
        self._held.append(pa.table({k: np.ascontiguousarray(v) for k, v in table.items()}))
        self._held_rows += self._held[-1].num_rows
        if self._held_rows >= GROUP_ROWS // 2:  # a whole piece of `compensate_log` goes at once: no wait
            self._hand_over()

    def _hand_over(self, counted: bool = True) -> None:
        """The tables held, as one row group (their columns chunked, not copied), to the writer thread."""
        if not self._held:
            return
        batch = self._held[0] if len(self._held) == 1 else pa.concat_tables(self._held)
        self._held, self._held_rows = [], 0
        clock = time.perf_counter()
        if self._pending is not None:
            self._pending.result()  # one group in flight at most: bounded memory
        if counted:
            self.waited += time.perf_counter() - clock
        self._pending = self._pool.submit(self._write, batch)

    def __exit__(self, exc_type, exc, tb):
        failure = None
        try:
            if exc_type is None:
                self._hand_over(counted=False)  # the last tables (not the caller's wait: compensate_log's own)
            if self._pending is not None:
                self._pending.result()
        except BaseException as error:  # a failed write (a full disk, …)
            failure = error
        if self._writer is not None:
            try:
                self._writer.close()  # always: an open writer would hold the file (and its disk) after a failure
            except BaseException as error:
                failure = failure or error
        self._pool.shutdown(wait=True)
        if failure is not None:  # drop the temporary file; the error leaves as atomic_path says it (OutputError)
            self._atomic.__exit__(type(failure), failure, failure.__traceback__)
            raise failure
        return self._atomic.__exit__(exc_type, exc, tb)
