"""The whole pipeline for one log: compensate → detect → locate → evaluate → report.

`RunOptions` holds every option of a run, one frozen object per stage, with
the defaults declared there once. Outputs are staged in a folder beside the
output folder (`ftcollide.base.atomic.staged_folder`) and moved into place only
when every stage has succeeded, so a run that fails leaves no half report,
and a rerun no stale mix of old and new files.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from .base.atomic import refuse_overwriting_inputs, staged_folder
from .base.contract import WRENCH_COLUMNS
from .base.errors import InputError
from .io.columns import MissingColumns
from .io.logs import DEFAULT_CHUNK_ROWS
from .io.residual import ResidualWriter
from .io.source import Source, open_input
from .options import RunOptions
from .report.evaluate import evaluate, read_truth
from .report.folder import write_outputs
from .report.records import Events
from .robot.model import RobotModel
from .stages.compensate import CompensationResult, CompensationStream
from .stages.detect import Detection
from .stages.events import EventsDocument, build_report, mark_saturation
from .stages.locate import Located
from .stages.stream import Timeline, residual_chunks, stream_events

RUN_OUTPUTS = ("residual.parquet", "events.json", "events.csv", "summary.json", "report.md", "report.html",
               "annotations.csv", "events.mcap", "events_ros2", "events.bag")

# t, q, residual, dq, ddq, t_ns (the exact stamps, when the recording has them)
Chunk = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None]




@dataclass
class RunResult:
    """What `run_pipeline` made: the events document, what compensation measured, the files written."""

    report: EventsDocument
    compensation: CompensationResult
    files: list[Path]

    @property
    def events(self) -> Events:
        """The events as typed records (`Events`), with ``to_frame()`` for pandas."""
        return Events(self.report)


def run_pipeline(
    log: Source,
    model: RobotModel,
    out_dir: str | Path,
    truth: str | Path | None = None,
    options: RunOptions | None = None,
    progress: Callable[..., None] | None = None,
    model_path: str | None = None,
    chunk_rows: int = DEFAULT_CHUNK_ROWS,
    words: Callable[[str], str] | None = None,
) -> RunResult:
    """Run every stage on ``log`` in one streaming pass and write the report folder ``out_dir``.

    Compensation, detection and localization run chunk by chunk, so memory
    stays bounded whatever the log's length.

    Args:
        log: a CSV, Parquet or MCAP log or a bag (the joint log, with ``options.read.wrench_file``), a pandas
            DataFrame or a mapping of column names to arrays (the columns of a CSV log), or an input opened
            already (`ftcollide.io.source.open_input`).
        model: the robot.
        out_dir: the report folder, written whole or not at all.
        truth: a ground-truth table to evaluate against.
        options: every option of the run; the defaults when None.
        progress: called with (samples done, total or None[, stage]).
        model_path: how the report names the model (default: the model's own source).
        words: how the warnings the report records name options (the command line gives its flags,
            ``--time-unit ms``); default: as the library names them (```read.time_unit='ms'```).

    Raises:
        InputError: bad log, model, truth or options; ``out_dir`` is then left as it was.
    """
    options = options if options is not None else RunOptions()
    out = Path(out_dir)
    refuse_overwriting_inputs([out, *(out / n for n in RUN_OUTPUTS)], [log, truth, options.read.wrench_file])
    opened = open_input(log, options.read)
    opened.refuse_residual()
    truth_table = read_truth(truth, model) if truth is not None else None
    with staged_folder(out, RUN_OUTPUTS) as staging:
        residual_path = staging / "residual.parquet"
        stream = CompensationStream(opened, model, options.compensation, options.read, chunk_rows, progress)

        def chunks() -> Generator[Chunk, None, None]:
            writer = ResidualWriter(residual_path, stream.table_metadata) if options.residual else None
            with writer if writer is not None else contextlib.nullcontext() as write:
                for piece in stream:
                    if write is not None:
                        write(stream.table_columns(piece, options.stage_columns))
                    yield piece.t, piece.q, piece.residual, piece.dq, piece.ddq, piece.t_ns

        pieces = chunks()
        try:
            found, located, timeline = stream_events(pieces, model, options.detection, options.locate,
                                                     source=opened.name, baseline=options.baseline)
        finally:
            pieces.close()  # now, while the staging folder is there: its residual file is dropped with it
        result = stream.result
        assert result is not None  # the stream has run to its end
        source = {"input": opened.name, "model": model_path or model.source or model.name, "kind": "log",
                  **({"columns": result.columns} if result.columns else {})}
        report = build_report(model, timeline, found, located, source,
                              options.detection, options.locate, start_bias=result.bias,
                              derivatives=result.derivatives)
        _record_delay(report, result)
        mark_saturation(report, result.saturation)
        fitted = model_fit(report, found, model, result)
        if fitted is not None:  # first, in place of what the sensor's checks say of a model that fits
            result.warnings[:] = [fitted, *(w for w in result.warnings if w not in result.model_checks)]
        if truth_table is not None:
            report = evaluate(report, truth_table, model, span=(timeline.t0, timeline.t_last))
            result.warnings.extend(report["summary"].get("warnings", []))
        if options.residual and model.sensor.mode is None:
            _say_ringing(report, result, residual_path)
        said = list(dict.fromkeys([*result.warnings, *report["summary"].get("warnings", [])]))
        if words is not None:
            said = [words(w) for w in said]
        if said:  # the compensation's warnings too: the report is read after the run
            report["summary"]["warnings"] = said
        if progress is not None:
            progress(result.samples, result.samples, "writing the report")
        kept = [residual_path] if options.residual else []
        staged = [*kept, *write_outputs(staging, report, model, timeline,
                                        truth_table.rows if truth_table is not None else None,
                                        mcap=options.events_mcap, ros2=options.events_ros2,
                                        ros1=options.events_ros1, shared_script=options.shared_script,
                                        residual_path=residual_path if options.residual else None)]
    return RunResult(report, result, [out / f.name for f in staged])


def _say_ringing(report: EventsDocument, result: CompensationResult, residual_path: Path) -> None:
    """Say when the residual rings after the events at a mode the model does not state (`ftcollide.stages.ringing`):
    in the warnings, and as ``summary.mount_ringing``."""
    import pyarrow.parquet as pq

    from .stages.ringing import find_ringing

    events = [(float(e["t_onset"]), float(e["t_end"])) for e in report["events"]]
    if len(events) < 3 or not residual_path.exists():
        return
    table = pq.read_table(residual_path, columns=["t", "fx", "fy", "fz"])
    found = find_ringing(table.column("t").to_numpy(), np.stack([table.column(c).to_numpy()
                                                                for c in ("fx", "fy", "fz")]), events)
    if found is None:
        return
    mode = found.mode()
    report["summary"]["mount_ringing"] = {"frequency_hz": mode.frequency_hz, "damping": mode.damping,
                                          "peak_db": round(found.excess_db, 1), "events": found.events}
    said = (f"the residual rings at {mode.frequency_hz:g} Hz (damping {mode.damping:g}) after {found.events} events, "
            f"{found.excess_db:.0f} dB above the contact-free stretches: the sensor's mount has a mode, which bends "
            "each contact's line of action; state it in the model file ([sensor] mode = {frequency_hz = "
            f"{mode.frequency_hz:g}, damping = {mode.damping:g}}}) and it is taken out (docs/sensors.md, "
            "\"The mount's mode\")")
    result.warnings.append(said)


def model_fit(report: EventsDocument, detection: Detection, model: RobotModel,
              result: CompensationResult | None, reading_step: list[float] | None = None) -> str | None:
    """Whether the model fits the arm in the log (`ftcollide.stages.fit`): ``summary.model_fit`` in the report,
    and the warning when it does not (None when it does, or when the log was too short to tell). ``result``:
    the compensation's, for the reading's quantization (for a residual table: ``reading_step``, its record)."""
    fit = detection.model_fit
    if fit is None:
        return None
    steps = result.reading_step if result is not None else reading_step
    step = None if steps is None else np.asarray(steps)
    fit = replace(fit, step=step, calibrated_on=model.calibrated_on)
    report["summary"]["model_fit"] = fit.as_dict()
    return fit.warning()


def _record_delay(report: EventsDocument, result: CompensationResult) -> None:
    """The wrench stream's lag behind the joints, where the log has two streams: in events.json (``delay``)
    and its summary (``wrench_delay_s``)."""
    delay = result.delay
    if delay and delay.get("source") != "not estimated":
        report["delay"] = delay
        report["summary"]["wrench_delay_s"] = delay.get("wrench_delay_s")


def locate_input(
    path: Source,
    model: RobotModel,
    options: RunOptions | None = None,
    chunk_rows: int | None = None,
) -> tuple[EventsDocument, Timeline, Detection, list[Located]]:
    """Detect and locate the events of a residual table or a raw log (compensated first), streaming it.

    A table with stage columns (``bias_fx`` …) is taken as a residual of
    `collide compensate`; anything else as a raw log, compensated chunk by
    chunk on the way (with ``options.read`` and ``options.compensation``).
    Memory stays bounded whatever the log's length. Nothing is written.

    Returns:
        ``(report, timeline, detection, located)``; ``report`` is the events.json document.
    """
    options = options if options is not None else RunOptions()
    opened = open_input(path, options.read)
    chunks: Iterator[Chunk]
    stream = None
    warnings: list[str] = []
    if opened.residual is not None:
        chunks, start_bias = residual_chunks(opened, model, chunk_rows=chunk_rows), opened.residual.bias
        derivatives = opened.residual.derivatives
        mismatch = opened.residual.model_mismatch(model)
        if mismatch is not None:
            warnings.append(mismatch)
    else:
        stream = CompensationStream(opened, model, options.compensation, options.read,
                                    chunk_rows or DEFAULT_CHUNK_ROWS)
        chunks = ((p.t, p.q, p.residual, p.dq, p.ddq, p.t_ns) for p in stream)
    try:
        detection, located, timeline = stream_events(chunks, model, options.detection, options.locate,
                                                     source=opened.name, baseline=options.baseline)
    except MissingColumns as exc:
        if not set(exc.roles) & set(WRENCH_COLUMNS):
            raise
        raise InputError(exc.source, exc.place, f"{exc.expected}: locate takes the residual table `collide "
                         "compensate` writes, or a raw log with the sensor's wrench (compensated on the way, as "
                         "`collide run` does)") from None
    if stream is not None:
        assert stream.result is not None  # the stream has run to its end
        start_bias, derivatives = stream.result.bias, stream.result.derivatives
    source: dict[str, Any] = {"input": opened.name, "model": model.source or model.name,
                              "kind": "log" if stream is not None else "residual"}
    if stream is not None and stream.result is not None and stream.result.columns:
        source["columns"] = stream.result.columns
    report = build_report(model, timeline, detection, located, source, options.detection, options.locate, start_bias,
                          derivatives)
    if stream is not None and stream.result is not None:
        warnings += stream.result.warnings
        _record_delay(report, stream.result)
    mark_saturation(report, stream.result.saturation if stream is not None and stream.result is not None else None)
    fitted = model_fit(report, detection, model, stream.result if stream is not None else None,
                       opened.residual.reading_step if opened.residual is not None else None)
    if fitted is not None:  # first, in place of what the sensor's checks say of a model that fits
        checks = stream.result.model_checks if stream is not None and stream.result is not None else []
        warnings[:] = [fitted, *(w for w in warnings if w not in checks)]
    if warnings:
        report["summary"]["warnings"] = warnings
    return report, timeline, detection, located
