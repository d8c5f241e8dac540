"""Staged compensation: what the robot itself puts on the sensor, subtracted stage by stage.

Stages, in order (Wang et al. 2025, §3; the residual table of docs/reference.md, "Formats"):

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
from dataclasses import replace
from pathlib import Path

import numpy as np

from ...base.atomic import refuse_overwriting_inputs
from ...base.contract import STAGES
from ...base.errors import option
from ...io.columns import beyond_note
from ...io.logs import DEFAULT_CHUNK_ROWS, LogChunk, LogReader, ReadOptions
from ...io.residual import (
    GROUP_ROWS,
    ResidualWriter,
    model_record,
    residual_columns,
    residual_metadata,
)
from ...io.source import Input, Source, is_input, open_input
from ...robot.model import RobotModel
from ..tuning import Tuning, fixed_tuning, motion_stretch, tune_derivatives
from .bias import estimate_bias
from .checks import (
    STEP_SAMPLES,
    OffsetFit,
    PoseFit,
    SaturationTracker,
    ScaleFit,
    pose_and_scale_warnings,
    reading_step,
)
from .delay import estimate_wrench_delay
from .options import CompensationOptions
from .pieces import PIECE_ROWS, PieceCompensator, ReadAhead, compensated_pieces
from .results import CompensatedPiece, CompensationResult, StageStats, Timings
from .sums_numpy import passes


def _first_seconds(chunks: Iterable[LogChunk], seconds: float) -> list[LogChunk]:
    """The chunks of a log up to the first that ends ``seconds`` after its start."""
    head: list[LogChunk] = []
    for chunk in chunks:
        head.append(chunk)
        if chunk.t.size and chunk.t[-1] - head[0].t[0] >= seconds:
            break
    return head


LAG_WARN_S = 1e-3  # a wrench stream estimated to lag by more than this is warned of (it is corrected either way)
CONVERGED_S = 2.5e-4  # after the correction, a lag fitted again within this (or a tenth of it) confirms it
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


class CompensationStream(Iterable[CompensatedPiece]):
    """Staged compensation of a log, one piece at a time (the core of `compensate_log`).

    ``path`` is a log file, or an iterator of `LogChunk` (then the bias must be given
    in ``options.bias`` or the stage left out). Iterating yields a `CompensatedPiece`
    per piece (residual in S, contract sign); when the iteration is
    over, ``result`` holds what the run measured. The chunks read to tune the filter and
    estimate the bias are kept and the same reader goes on from there; only a log whose
    first motion comes after more than `REPLAY_ROWS` samples is opened a second time.
    """

    def __init__(self, path: Source | Iterable[LogChunk], model: RobotModel,
                 options: CompensationOptions = CompensationOptions(), read: ReadOptions | None = None,
                 chunk_rows: int = DEFAULT_CHUNK_ROWS, progress: Callable[[int, int | None], None] | None = None,
                 piece_rows: int = PIECE_ROWS) -> None:
        self.model, self.options = model, options
        self.read = read if read is not None else ReadOptions()
        # a file, a table in memory or an input opened already: opened (once) here; else chunks of a stream
        self.input: Input | None = open_input(path, self.read) if is_input(path) else None
        if self.input is not None:
            self.input.refuse_residual()
        self.path = self.input.name if self.input is not None else path
        self.piece_rows = piece_rows
        self.chunk_rows, self.progress = min(chunk_rows, rows_for(model)), progress
        self.result: CompensationResult | None = None
        self.tuning: Tuning | None = None  # the derivative filter, known once iteration has begun
        self.timings = Timings()
        self.frame_id: str | None = None  # the sensor frame the recording names (header.frame_id), when it does
        self.head: list[LogChunk] | None = None  # the log's first chunks, read while tuning the filter
        self._reader: LogReader | None = None  # the file's reader, open from the tuning to the end
        self._recorder: _Recorder | None = None
        self._ahead: ReadAhead | None = None  # reading on from the tuning
        self._stretch: dict | None = None  # the stretch of motion the filter was tuned on
        self.delay: dict = {}  # the wrench stream's lag behind the joints: applied, and how it was found
        self.reading_step: list[float] | None = None  # the reading's quantization step per axis, once read

    def _tuning(self):
        """The derivative filter for this log, and the chunks to read when they come from memory.

        A window or order not given is tuned on the log's first minute of motion
        (`ftcollide.stages.tuning`); a log that carries dq and ddq needs no filter.
        """
        d, chunks = self.options.derivatives, None
        if self.input is not None:
            # the first chunks are kept: the bias window is taken from them and the main pass replays
            # them (opening an MCAP file costs a scan of it, a Parquet one the decoding of a row group)
            keep_s = self.options.bias_window_s + 1.0
            reader = self._reader = self.input.reader(self.model, self.read, self.chunk_rows)
            reader.open()
            self.options = self.options.for_log(reader.size_hint())
            recorder = self._recorder = _Recorder(reader, REPLAY_ROWS)
            assert reader.columns is not None  # the reader is open
            logged = reader.columns.dq is not None and reader.columns.ddq is not None
            self._stretch = None
            if logged or d.fixed:
                if self.read.wrench_delay_s is None and reader.mcap_log is not None:  # a stretch to fit the lag on
                    self.head, self._stretch, _scanned = motion_stretch(recorder, keep_s=keep_s)
                    self._signed(self._stretch)
                else:
                    self.head = _first_seconds(recorder, keep_s)
                self._read_on(recorder)
                return fixed_tuning(d, logged=logged), None
            self.head, stretch, scanned = motion_stretch(recorder, keep_s=keep_s)
            self._stretch = self._signed(stretch)
            self._read_on(recorder)  # the log is read on while the filter is tuned and the bias estimated
            return tune_derivatives(self.model, stretch, d, self.options.compiled, scanned), None
        else:
            it = iter(self.path)
            first = next(it)
            if first.dq is not None and first.ddq is not None:
                return fixed_tuning(d, logged=True), itertools.chain([first], it)
            if d.fixed:
                return fixed_tuning(d), itertools.chain([first], it)
            read, stretch, scanned = motion_stretch(itertools.chain([first], it))
            chunks = itertools.chain(read, it)
        if stretch is not None:
            stretch["wrench"] = stretch["wrench"] * float(self.model.sensor.sign)
        return tune_derivatives(self.model, stretch, d, self.options.compiled, scanned), chunks

    def _signed(self, stretch: dict | None) -> dict | None:
        """The stretch's reading in the contract's sign (in place)."""
        if stretch is not None:
            stretch["wrench"] = stretch["wrench"] * float(self.model.sensor.sign)
        return stretch

    def _delay(self):
        """Tune on the log, estimating the wrench stream's lag behind the joints first where there are two
        streams (MCAP, bags, split files) and ``read.wrench_delay_s`` is None; the log is read again on the
        corrected clock when the lag is significant, and the lag fitted again there must be gone (else the
        residual does not follow a lag but the model's errors, and the stamps are kept as they are)."""
        tuning, chunks = self._tuning()
        self.delay = {"wrench_delay_s": self.read.wrench_delay_s or 0.0,
                      "source": "given" if self.read.wrench_delay_s is not None else "not estimated"}
        if self.input is None or self.read.wrench_delay_s is not None \
                or self._reader is None or self._reader.mcap_log is None:
            return tuning, chunks
        fit = estimate_wrench_delay(self.model, self._stretch, tuning.options, self.options)
        if fit is None:
            self.delay = {"wrench_delay_s": 0.0, "source": "too little motion to estimate it"}
            return tuning, chunks
        record = {"estimate_s": fit.delay_s, "std_s": fit.std_s, "samples": fit.samples}
        if not fit.significant:
            self.delay = {"wrench_delay_s": 0.0, "source": "estimated from the robot's own motion: none", **record}
            return tuning, chunks
        self._abandon()  # read again on the corrected clock, and check: a lag gone leaves nothing to fit
        self.read = replace(self.read, wrench_delay_s=fit.delay_s)
        tuning, chunks = self._tuning()
        check = estimate_wrench_delay(self.model, self._stretch, tuning.options, self.options)
        record["check_s"] = None if check is None else check.delay_s
        if check is not None and abs(check.delay_s) <= max(CONVERGED_S, 0.1 * abs(fit.delay_s)):
            self.delay = {"wrench_delay_s": fit.delay_s, "source": "estimated from the robot's own motion",
                          **record}
            return tuning, chunks
        self._abandon()  # the residual does not follow a lag (a model far from the robot): stamps as they are
        self.read = replace(self.read, wrench_delay_s=0.0)
        tuning, chunks = self._tuning()
        self.delay = {"wrench_delay_s": 0.0, "source": "not applied: the residual does not follow a lag", **record}
        return tuning, chunks

    def _read_on(self, recorder: _Recorder) -> None:
        """Go on reading the log, on a background thread, from where the tuning stopped."""
        if recorder.chunks is not None:  # else the main pass reads the log again from its start
            self._ahead = recorder.rest = ReadAhead(recorder.rest, self.timings, depth=READ_AHEAD)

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
        assert reader is not None and recorder is not None, "the tuning opened the file"
        self._reader = self._recorder = self._ahead = None
        stack.callback(reader.close)
        if ahead is not None:
            stack.callback(ahead.close)
        if recorder.chunks is not None:
            return reader, _replayed(recorder.chunks, recorder.rest), ahead is None
        reader.close()  # too much was read to keep it: from the start again
        assert self.input is not None, "a file is read again"
        reader = stack.enter_context(self.input.reader(self.model, self.read, self.chunk_rows))
        return reader, reader, True

    def __iter__(self) -> Iterator[CompensatedPiece]:
        timings = self.timings = Timings()
        began = time.perf_counter()
        try:
            self.tuning, chunks = self._delay()
        except BaseException:
            self._abandon()
            raise
        timings.tuning = time.perf_counter() - began
        options, model = replace(self.options, derivatives=self.tuning.options), self.model
        stages = tuple(s for s in STAGES if s in options.stages)
        warnings: list[str] = []
        offsets = None  # the sensor-offset check needs the bias window's force (estimated bias only)
        scales = ScaleFit(options.compiled) if {"gravity", "inertia"} <= set(stages) else None
        poses = PoseFit() if {"bias", "gravity", "inertia"} <= set(stages) else None
        saturation = SaturationTracker(model.sensor.range, model.sensor.resolution)
        if "bias" in stages:
            if options.bias is None and self.input is None:
                raise ValueError("a stream of chunks needs a given bias (options.bias) or no bias stage")
            if options.bias is not None:
                bias, bias_source = np.asarray(options.bias, dtype=float), "given"
            else:
                assert self.input is not None  # (checked above)
                try:
                    bias, warnings, at_rest = estimate_bias(self.input, model, options, self.read,
                                                            min(self.chunk_rows, 8192), self.head)
                except BaseException:
                    self._abandon()
                    raise
                self.head = None
                offsets = OffsetFit(at_rest[:3], options.compiled)
                bias_source = f"mean over the first {options.bias_window_s:g} s"
        else:
            bias, bias_source = np.zeros(6), "not subtracted"
        timings.bias = time.perf_counter() - began - timings.tuning
        stats = StageStats(("raw", *stages))
        t_start = t_end = float("nan")
        steps: list[float] | None = None  # the reading's quantization step per axis, from its first piece
        name = self.input.name if self.input is not None else "the stream"
        pieces = PieceCompensator(model, options, timings, name)
        subtract_stages = passes(options.compiled).subtract_stages
        with contextlib.ExitStack() as stack:
            read_ahead = True
            stamps = None
            if self.input is not None:
                reader, source, read_ahead = self._main_reader(stack)
                stamps = reader.stamps
                if reader.mcap_log is not None:
                    self.frame_id = getattr(reader.mcap_log, "wrench_frame", None)
                assert reader.columns is not None  # the reader is open
                estimated = reader.columns.ddq is None
                total = reader.n_rows
            else:  # chunks from memory (a live stream, a generator)
                first = next(chunks)
                estimated, total = first.ddq is None, None
                source = itertools.chain([first], chunks)
            for t, q, dq, reading, grav, iner, ddq, ring in compensated_pieces(source, pieces, prefetch=True,
                                                                    read_ahead=read_ahead,
                                                                    piece_rows=self.piece_rows):
                clock = time.perf_counter()
                if stats.count == 0:
                    t_start = float(t[0])
                t_end = float(t[-1])
                start = stats.count
                stats.count += len(t)
                saturation.add(t, reading)  # as the sensor gave it
                if steps is None:
                    steps = self.reading_step = [reading_step(reading[a, :STEP_SAMPLES]) for a in range(6)]
                if ring is not None:  # read back through the mount's mode
                    reading += ring
                residual = reading  # a new array (`PieceCompensator.predict`): subtracted from in place
                parts = {"bias": bias[:, None], "gravity": grav, "inertia": iner}
                subtract_stages(residual, bias, grav, iner, "bias" in stages, "gravity" in stages,
                                "inertia" in stages, stats.sumsq, stats.peak)
                if offsets is not None:
                    offsets.add(grav, iner, residual, start)
                if scales is not None:
                    scales.add(grav, iner, residual, start)
                if poses is not None:
                    poses.add(q, residual, start)
                timings.residual += time.perf_counter() - clock
                yield CompensatedPiece(t, q, dq, ddq, residual, {st: parts[st] for st in stages},
                                       None if stamps is None else stamps.take(len(t)))
                if self.progress is not None:
                    self.progress(stats.count, total)
            notes: list[str] = []
            columns: dict[str, str] = {}
            if self.input is not None:
                if reader.mcap_log is not None:
                    warnings += reader.mcap_log.notes  # known once the recording has been read
                notes = reader.notes
                columns = dict(reader.columns.renamed) if reader.columns is not None else {}
                for said in (reader.angles_warning(), reader.dropped_warning()):
                    if said is not None:
                        warnings.append(said)
            beyond = beyond_note(reader.columns, model) if self.input is not None and reader.columns \
                else None
            if beyond is not None:
                warnings.append(beyond)
        if model.sensor.mode is not None:
            mode = model.sensor.mode
            notes.append(f"the reading is taken back through the mount's mode ({mode.frequency_hz:g} Hz, damping "
                         f"{mode.damping:g}: the model's [sensor] mode)")
        offset_warning = None if offsets is None else offsets.warning(model)
        scale_warning, pose_warning = pose_and_scale_warnings(scales, poses, model.cell is not None)
        # what the sensor's origin, its axes' scales and the pose say of the model: meant for a model that fits
        # the arm in the log; a run that finds it does not says that instead (`ftcollide.stages.fit`)
        model_checks = [said for said in (offset_warning, scale_warning, pose_warning) if said is not None]
        warnings += model_checks
        lag = self.delay.get("wrench_delay_s") or 0.0
        if self.delay.get("source", "").startswith("not applied"):
            fitted, again = 1000 * self.delay["estimate_s"], 1000 * (self.delay["check_s"] or 0.0)
            warnings.append(f"the wrench stream's lag behind the joints could not be told from the model's errors "
                            f"(fitted {fitted:.2f} ms, then {again:.2f} ms on the corrected clock): the stamps are "
                            "kept as they are; a model far from the "
                            f"robot's masses does this (collide calibrate), or give the lag: "
                            f"{option('read.wrench_delay_s')}")
        if self.delay.get("source") == "estimated from the robot's own motion" and abs(lag) > LAG_WARN_S:
            warnings.append(f"the wrench stream is stamped {1000 * lag:.2f} ms behind the joints (estimated from the "
                            f"robot's own motion, ± {1000 * (self.delay.get('std_s') or 0.0):.2f} ms): corrected, "
                            f"every time on the joints' clock; {option('read.wrench_delay_s', 0.0)} keeps the stamps "
                            "as they are")
        timings.wall = time.perf_counter() - began
        self.result = CompensationResult(stats.count, t_start, t_end, bias, bias_source, estimated, stats, warnings,
                                         notes=notes, columns=columns, delay=dict(self.delay),
                                         saturation=saturation.intervals(),
                                         derivatives=self.tuning.as_dict(), timings=timings,
                                         sensor_offset=None if offsets is None else offsets.solve(),
                                         axis_scale=None if scales is None else
                                         [None if not np.isfinite(v) else float(v) for v in scales.scales()],
                                         reading_step=steps, model_checks=model_checks)

    def table_metadata(self) -> dict[str, str]:
        """The residual table's Parquet metadata (known once iteration has begun: the filter is tuned then)."""
        assert self.tuning is not None, "the metadata is known once the stream has begun"
        return residual_metadata(self.tuning.as_dict(), model_record(self.model), self.frame_id, self.reading_step)

    @staticmethod
    def table_columns(piece: CompensatedPiece, stage_columns: bool = False) -> dict[str, np.ndarray]:
        """The residual table's columns for one piece (`ftcollide.io.residual.residual_columns`)."""
        return residual_columns(piece.t, piece.q, piece.residual, piece.parts, stage_columns, piece.t_ns)


def rows_for(model: RobotModel) -> int:
    """Samples per chunk for this model: the default for six joints, fewer for more (memory grows with both)."""
    return max(1024, DEFAULT_CHUNK_ROWS * 6 // max(model.n_joints, 6))


def compensate_log(
    path: Source,
    model: RobotModel,
    options: CompensationOptions = CompensationOptions(),
    out: str | Path | None = None,
    read: ReadOptions | None = None,
    keep: bool = False,
    progress: Callable[[int, int | None], None] | None = None,
    chunk_rows: int = DEFAULT_CHUNK_ROWS,
    stage_columns: bool = False,
) -> CompensationResult:
    """Compensate a whole log, streaming it, and write the residual table.

    Args:
        path: the log (CSV, Parquet, MCAP, a bag), a pandas DataFrame or a mapping of column names to arrays
            (the columns of a CSV log: ``t``, ``q1``…, ``fx``…), or an input opened already
            (`ftcollide.io.source.open_input`).
        model: the robot.
        options: stages, bias, derivative window, backend.
        out: residual table to write (``.parquet`` or ``.csv``), whole or not at all.
        read: the joint columns' unit, and separate streams (`ReadOptions`).
        keep: also return the residual table in memory (for small logs), with every stage's columns.
        progress: called with (samples done, total or None) after each chunk.
        stage_columns: write the gravity and inertia predictions too (`ftcollide.io.residual.residual_columns`).

    Raises:
        InputError: bad log or options (nothing is written).
    """
    began = time.perf_counter()
    # pieces as large as the writer's row groups: a piece costs the main thread about half a millisecond
    # (building its table, handing it on), which a stream to detection saves back and this does not
    stream = CompensationStream(path, model, options, read, chunk_rows, progress, piece_rows=GROUP_ROWS)
    if out is not None:
        assert stream.input is not None  # a source `open_input` took
        refuse_overwriting_inputs([out], [stream.input.path, stream.read.wrench_file])
    writer_fn = ResidualWriter(out, stream.table_metadata) if out is not None else None
    kept: list[dict[str, np.ndarray]] = []
    with writer_fn if writer_fn is not None else contextlib.nullcontext() as write:
        for piece in stream:
            clock = time.perf_counter()
            if write is not None:
                write(stream.table_columns(piece, stage_columns))
            if keep:
                kept.append(stream.table_columns(piece, stage_columns=True))
            stream.timings.table += time.perf_counter() - clock
    result = stream.result
    assert result is not None  # the stream has run to its end
    if writer_fn is not None:  # the writer's share (its wait was counted in the table time: taken out)
        result.timings.write, result.timings.write_wait = writer_fn.busy, writer_fn.waited
        result.timings.table -= writer_fn.waited
    result.timings.wall = time.perf_counter() - began  # the whole call, the last write and the rename included
    if keep and kept:
        result.residual = {k: np.concatenate([np.asarray(p[k]) for p in kept]) for k in kept[0]}
    return result
