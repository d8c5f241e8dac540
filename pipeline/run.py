"""The whole pipeline for one log: compensate → detect → locate → evaluate → report.

Outputs are staged in a folder beside the output folder (`ftcollide.atomic.staged_folder`)
and moved into place only when every stage has succeeded, so a run that fails
leaves no half report, and a rerun no stale mix of old and new files.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .atomic import refuse_overwriting_inputs, staged_folder
from .io.logs import DEFAULT_CHUNK_ROWS
from .io.residual import ResidualWriter, is_residual_table, table_bias, table_derivatives
from .report.evaluate import evaluate, read_truth
from .report.folder import write_outputs
from .robot.model import RobotModel
from .stages.baseline import BaselineOptions
from .stages.compensate import CompensationOptions, CompensationResult, CompensationStream
from .stages.detect import DetectionOptions
from .stages.events import build_report
from .stages.locate import LocateOptions
from .stages.stream import residual_chunks, stream_events

RUN_OUTPUTS = ("residual.parquet", "events.json", "events.csv", "summary.json", "report.md", "report.html",
               "annotations.csv", "events.mcap")


@dataclass
class RunResult:
    report: dict
    compensation: CompensationResult
    files: list[Path]


def run_pipeline(
    log: str | Path,
    model: RobotModel,
    out_dir: str | Path,
    truth: str | Path | None = None,
    compensation: CompensationOptions = CompensationOptions(),
    detection: DetectionOptions = DetectionOptions(),
    locate: LocateOptions = LocateOptions(),
    angles: str = "rad",
    mcap: bool = True,
    progress: Callable[..., None] | None = None,
    model_path: str | None = None,
    mcap_options=None,
    keep_residual: bool = True,
    chunk_rows: int = DEFAULT_CHUNK_ROWS,
    baseline: BaselineOptions = BaselineOptions(),
    stage_columns: bool = False,
) -> RunResult:
    """Run every stage on ``log`` in one streaming pass and write the report folder ``out_dir``.

    Compensation, detection and localization run chunk by chunk, so memory
    stays bounded whatever the log's length. ``keep_residual=False`` writes no
    ``residual.parquet`` (on a day-long log it is the largest output by far;
    events.mcap then has no residual channel); ``stage_columns`` adds each
    stage's prediction to it (`ftcollide.io.residual.residual_columns`).

    Raises:
        InputError: bad log, model, truth or options; ``out_dir`` is then left as it was.
    """
    out = Path(out_dir)
    refuse_overwriting_inputs([out, *(out / n for n in RUN_OUTPUTS)],
                              [log, truth, getattr(mcap_options, "wrench_file", None)])
    truth_table = read_truth(truth, model) if truth is not None else None
    with staged_folder(out, RUN_OUTPUTS) as staging:
        residual_path = staging / "residual.parquet"
        stream = CompensationStream(log, model, compensation, angles, chunk_rows, mcap_options, progress)

        def chunks():
            writer = ResidualWriter(residual_path, stream.table_metadata) if keep_residual else None
            with writer if writer is not None else contextlib.nullcontext() as write:
                for piece in stream:
                    if write is not None:
                        write(stream.table_columns(piece, stage_columns))
                    yield piece.t, piece.q, piece.residual, piece.dq, piece.ddq

        pieces = chunks()
        try:
            found, located, timeline = stream_events(pieces, model, detection, locate, source=str(log),
                                                     baseline=baseline)
        finally:
            pieces.close()  # now, while the staging folder is there: its residual file is dropped with it
        result = stream.result
        report = build_report(model, timeline, found, located,
                              {"input": str(log), "model": model_path or model.source or model.name, "kind": "log"},
                              detection, locate, start_bias=result.bias, derivatives=result.derivatives)
        if truth_table is not None:
            evaluate(report, truth_table, model, span=(timeline.t0, timeline.t_last))
            result.warnings.extend(report["summary"].get("warnings", []))
        if progress is not None:
            progress(result.samples, result.samples, "writing the report")
        kept = [residual_path] if keep_residual else []
        staged = [*kept, *write_outputs(staging, report, model, timeline,
                                        truth_table.rows if truth_table is not None else None, mcap=mcap,
                                        residual_path=residual_path if keep_residual else None)]
    return RunResult(report, result, [out / f.name for f in staged])


def locate_input(
    path,
    model: RobotModel,
    detect_options,
    locate_options: LocateOptions = LocateOptions(),
    compensation=None,
    angles: str = "rad",
    mcap=None,
    chunk_rows: int | None = None,
    baseline: BaselineOptions = BaselineOptions(),
):
    """Detect and locate the events of a residual table or a raw log (compensated first), streaming it.

    A table with stage columns (``bias_fx`` …) is taken as a residual of
    `collide compensate`; anything else as a raw log, compensated chunk by
    chunk on the way. Memory stays bounded whatever the log's length.

    Returns:
        ``(report, timeline, detection, located)``; ``report`` is the events.json document.
    """
    is_residual = is_residual_table(path)
    if is_residual:
        chunks, start_bias = residual_chunks(path, model, chunk_rows=chunk_rows), table_bias(path)
    else:
        stream = CompensationStream(path, model, compensation or CompensationOptions(), angles,
                                    chunk_rows or DEFAULT_CHUNK_ROWS, mcap)
        chunks = ((p.t, p.q, p.residual, p.dq, p.ddq) for p in stream)
    detection, located, timeline = stream_events(chunks, model, detect_options, locate_options, source=str(path),
                                                 baseline=baseline)
    derivatives = table_derivatives(path) if is_residual else stream.result.derivatives
    if not is_residual:
        start_bias = stream.result.bias
    source = {"input": str(path), "model": model.source or model.name, "kind": "residual" if is_residual else "log"}
    report = build_report(model, timeline, detection, located, source, detect_options, locate_options, start_bias,
                          derivatives)
    return report, timeline, detection, located
