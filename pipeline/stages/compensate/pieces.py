"""A log cut into pieces with the context their derivatives need, and each piece compensated.

`with_margins` tiles the log exactly once, whatever the sizes of the chunks
it is read in; `PieceCompensator` gives a piece its velocities and
accelerations (logged, or the derivative filter's) and the model's gravity
and inertia wrench; `compensated_pieces` runs the two on threads of their
own beside the reader (`ReadAhead`), so both cores work.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from ...io.logs import PERIOD_SAMPLES, LogChunk, checked_period
from ...robot.model import RobotModel
from ..derivatives import DerivativeOptions, savgol_derivatives
from ..fftfir import block_length, block_margin
from .options import CompensationOptions, predict
from .results import Timings

PIECE_ROWS = 1 << 15  # samples a piece of a stream holds at most (chunks are read larger): bounded memory
# the reading's derivatives, for a mount mode (`ftcollide.robot.mount`): a short fit, so that a contact's own
# rise is followed (the 2-minute cabled MuJoCo cell, 18 Hz mode, read back offline: median error 0.26 mm with
# this one, 0.38 mm with 11 ms, 0.25 mm with 51 ms of order 4)
MODE_FILTER = DerivativeOptions(0.021, 3)


@dataclass(frozen=True)
class Piece:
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
    origin: int = 0  # the log's sample index of ``t[0]`` (the margin's first sample)


def with_margins(chunks: Iterator[LogChunk], before: int, after: int, span: int = 0,
                 align: int = 0) -> Iterator[Piece]:
    """The log in pieces with ``before`` samples of context ahead of each and ``after`` behind (fewer at its ends).

    A piece is a chunk's samples but its last ``after``, which wait for the next
    chunk to be their context, with the previous chunk's held samples in front:
    the pieces tile the log exactly once, whatever the chunk sizes. Only the
    times and joint positions are copied to join the context on, and the
    wrench (which becomes the residual). Chunks shorter than ``span`` (a whole
    filter window) or the context are joined with the following ones first.
    With ``align``, every piece but the last ends at a multiple of ``align`` of
    the log's samples (the derivative filter's FFT blocks: none is then
    computed twice).
    """
    it = _coalesced(chunks, max(before, after, span))
    ctx_t = ctx_q = None  # the ``before`` samples ahead of the held ones (copies: chunks are let go)
    held: list[LogChunk] = []  # samples received and not yet in a piece: the last ``after`` of a chunk, then it
    done = 0  # samples in pieces so far
    for chunk in it:
        held.append(chunk)
        count = sum(len(h) for h in held)
        rest = count - after
        if align:
            rest = (done + rest) // align * align - done
        if rest <= 0:
            continue
        piece = _piece(ctx_t, ctx_q, held, rest, done)
        yield piece
        done += rest
        back = max(piece.hi - before, 0)
        ctx_t, ctx_q = piece.t[back:piece.hi].copy(), piece.q[:, back:piece.hi].copy()
        if rest == count:
            held = []
        elif len(chunk) >= count - rest:
            held = [_copy(slice_chunk(chunk, len(chunk) - (count - rest), len(chunk)))]
        else:
            held = [_copy(slice_chunk(_concat(held), rest, count))]
    if held:
        yield _piece(ctx_t, ctx_q, held, sum(len(h) for h in held), done, last=True)


def _piece(ctx_t, ctx_q, held: list[LogChunk], keep: int, done: int, last: bool = False) -> Piece:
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
    return Piece(t, q, lo, lo + keep, wrench, kept(lambda h: h.dq), kept(lambda h: h.ddq), (done == lo, last),
                 done - lo)


def split_chunks(chunks: Iterable[LogChunk], rows: int) -> Iterator[LogChunk]:
    """The chunks, each longer than ``rows`` cut into as few parts of equal length (views, not copies)."""
    for chunk in chunks:
        parts = -(-len(chunk) // rows)
        if parts <= 1:
            yield chunk
            continue
        bounds = np.linspace(0, len(chunk), parts + 1).astype(int)
        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
            yield slice_chunk(chunk, int(lo), int(hi))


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
    return LogChunk(np.concatenate([p.t for p in parts]), np.concatenate([p.q for p in parts], axis=1),
                    cat(lambda p: p.dq), cat(lambda p: p.ddq), np.concatenate([p.wrench for p in parts], axis=1),
                    parts[0].first_row)


def slice_chunk(c: LogChunk, lo: int, hi: int) -> LogChunk:
    s = slice(lo, hi)
    cut = lambda x: None if x is None else x[:, s]  # noqa: E731
    return LogChunk(c.t[s], c.q[:, s], cut(c.dq), cut(c.ddq), c.wrench[:, s], c.first_row + lo)


def _copy(c: LogChunk) -> LogChunk:
    """A chunk that holds no view of another's arrays (so that one can be let go)."""
    own = lambda x: None if x is None else x.copy()  # noqa: E731
    return LogChunk(c.t.copy(), c.q.copy(), own(c.dq), own(c.ddq), c.wrench.copy(), c.first_row)


class PieceCompensator:
    """Compensates the pieces of a stream: derivatives, prediction, residual per stage."""

    def __init__(self, model: RobotModel, options: CompensationOptions, timings: Timings | None = None,
                 source: str = "the log") -> None:
        self.model = model
        self.options = options
        self.source = source
        self.half_width: int | None = None
        self.step: float | None = None
        self.rows = model.n_joints  # rows of joints in a piece's q (`margin`); with a mount mode the reading below
        self.mode_width: int | None = None  # the reading's filter half-width (samples), with a mount mode
        self.block = 0  # the derivative filter's FFT block (0: summed directly), fixed by `margin`
        self.timings = timings if timings is not None else Timings()

    def margin(self, first: LogChunk, t_head: np.ndarray) -> tuple[int, int]:
        """Context each chunk needs before and after it; fixes the derivative window for the whole log.

        The sample period is the median step of the log's first `PERIOD_SAMPLES`
        steps (``t_head``), not of its first chunk, so that any chunking filters
        with the same weights.
        """
        dt = checked_period(self.source, t_head) or 1.0
        self.step = dt
        self.rows = first.q.shape[0]
        mode_margin = 0
        if self.model.sensor.mode is not None:
            self.mode_width = MODE_FILTER.half_width(dt)
            mode_margin = 2 * self.mode_width + 1
        if first.dq is not None and first.ddq is not None:
            return mode_margin, mode_margin
        self.half_width = self.options.derivatives.half_width(dt)
        # a whole window on each side, and one sample more for the step into it: a centred fit needs half
        # a window each side and a causal one a whole window before, but next to a gap in the samples (and
        # at a log's ends) the fit is that of the whole window after (or before) the gap, which reaches that
        # far, the causal one's too; a long window's FFT blocks need one block more (`block_margin`)
        W, order = 2 * self.half_width + 1, self.options.derivatives.order
        assert order is not None, "a tuned filter"
        margin = max(W + block_margin(W, order), mode_margin)
        self.block = block_length(W, order)
        return margin, margin

    def derive(self, piece: Piece):
        """``(piece, dq, ddq, reading, ring)``: the piece's velocities and accelerations (logged or estimated),
        its reading in the contract's sign (its own array, the caller's to change), and with a mount mode what
        reading it back through the mode adds to it (``(2ζ/ω) ṙ + r̈ / ω²``, else None)."""
        clock = time.perf_counter()
        lo, hi = piece.lo, piece.hi
        q = piece.q[:self.rows]
        if piece.dq is not None and piece.ddq is not None:
            dq, ddq = piece.dq, piece.ddq
        elif len(piece.t) < 3:
            dq = ddq = np.zeros((q.shape[0], hi - lo))
        else:
            dq, ddq = savgol_derivatives(piece.t, q, self.options.derivatives, self.half_width,
                                         self.step, axis=-1, ends=piece.ends, origin=piece.origin,
                                         wanted=(lo, hi), compiled=self.options.compiled)
            dq, ddq = dq[:, lo:hi], ddq[:, lo:hi]
            if piece.dq is not None:
                dq = piece.dq
        reading = piece.wrench
        ring = None
        mode = self.model.sensor.mode
        if mode is not None and len(piece.t) >= 3:  # read back through the mount's mode: r + (2ζ/ω) ṙ + r̈ / ω²
            filt = DerivativeOptions(MODE_FILTER.window_s, MODE_FILTER.order, self.options.derivatives.causal)
            d1, d2 = savgol_derivatives(piece.t, piece.q[self.rows:], filt, self.mode_width, self.step, axis=-1,
                                        ends=piece.ends, origin=piece.origin, wanted=(lo, hi),
                                        compiled=self.options.compiled)
            c1, c2 = mode.inverse
            ring = c1 * d1[:, lo:hi] + c2 * d2[:, lo:hi]
        if self.model.sensor.sign != 1:
            reading *= float(self.model.sensor.sign)
            if ring is not None:
                ring *= float(self.model.sensor.sign)
        self.timings.derivatives += time.perf_counter() - clock
        return piece, dq, ddq, reading, ring

    def predict(self, piece: Piece, dq: np.ndarray, ddq: np.ndarray, reading: np.ndarray,
                ring: np.ndarray | None = None):
        """Times, joints, velocities, reading, the two predictions, accelerations and the mount mode's
        correction (`derive`) of the piece."""
        clock = time.perf_counter()
        q = piece.q[:self.rows, piece.lo:piece.hi]
        if "inertia" in self.options.stages or "bias" in self.options.stages:
            grav, iner = predict(self.model, q, dq, ddq, self.options)
        else:
            grav, iner = predict(self.model, q, None, None, self.options)
        self.timings.dynamics += time.perf_counter() - clock
        return piece.t[piece.lo:piece.hi], q, dq, reading, grav, iner, ddq, ring

    def evaluate(self, piece: Piece):
        """`derive` then `predict`, in this thread."""
        return self.predict(*self.derive(piece))


class ReadAhead:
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


def compensated_pieces(reader: Iterable[LogChunk], pieces: PieceCompensator, prefetch: bool = False,
                 read_ahead: bool = True, piece_rows: int = PIECE_ROWS) -> Iterator[tuple]:
    """The pieces of a stream, compensated; ``prefetch``: derivatives on a second thread, and (with
    ``read_ahead``) chunks read on a third, unless the caller reads ahead already."""
    ahead = ReadAhead(reader, pieces.timings) if prefetch and read_ahead else None
    try:
        yield from _pieces_of(ahead if ahead is not None else reader, pieces, prefetch, piece_rows)
    finally:
        if ahead is not None:
            ahead.close()


def _pieces_of(reader: Iterable[LogChunk], pieces: PieceCompensator, prefetch: bool,
               piece_rows: int) -> Iterator[tuple]:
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
    chunks: Iterator[LogChunk] = split_chunks(itertools.chain(head, it), piece_rows)
    if pieces.model.sensor.mode is not None:  # the reading carried with its context, as rows below the joints
        chunks = (LogChunk(c.t, np.concatenate([c.q, c.wrench]), c.dq, c.ddq, c.wrench, c.first_row)
                  for c in chunks)
        span = max(span, 2 * (pieces.mode_width or 0) + 2)
    cut = with_margins(chunks, before, after, span, pieces.block)
    if not prefetch:
        for piece in cut:
            yield pieces.evaluate(piece)
        return
    # Derivatives of the next piece on a second thread while this one's dynamics run here (both
    # compiled without the GIL): with the reader's and the writer's threads, both cores work.
    from concurrent.futures import Future, ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="collide-derivatives") as pool:
        ahead: Future | None = None
        for piece in cut:
            submitted = pool.submit(pieces.derive, piece)
            if ahead is not None:
                yield pieces.predict(*ahead.result())
            ahead = submitted
        if ahead is not None:
            yield pieces.predict(*ahead.result())


