"""The whole pipeline for one log: compensate → detect → locate → evaluate → report.

Outputs are staged in a hidden folder inside the output folder and moved
into place only when every stage has succeeded, so a run that fails leaves
no half report (and no stale mix of old and new files).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .compensate import CompensationOptions, CompensationResult, compensate_log
from .detect import DetectionOptions
from .evaluate import evaluate, read_truth
from .locate import LocateOptions, locate_input
from .model import RobotModel
from .report import write_outputs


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
) -> RunResult:
    """Run every stage on ``log`` and write the report folder ``out_dir``.

    Raises:
        InputError: bad log, model, truth or options; ``out_dir`` is then left as it was.
    """
    out = Path(out_dir)
    truth_table = read_truth(truth, model) if truth is not None else None
    out.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=out, prefix=".collide-staging-"))
    try:
        residual_path = staging / "residual.parquet"
        result = compensate_log(log, model, compensation, out=residual_path, angles=angles, progress=progress,
                                mcap=mcap_options)
        if progress is not None:  # the stages after compensation: the bar says which one runs
            progress(result.samples, result.samples, "detecting and locating")
        report, timeline, *_ = locate_input(residual_path, model, detection, locate)
        report["source"] = {"input": str(log), "model": model_path or model.source or model.name, "kind": "log"}
        if truth_table is not None:
            evaluate(report, truth_table, model)
        if progress is not None:
            progress(result.samples, result.samples, "writing the report")
        staged = [residual_path, *write_outputs(staging, report, model, timeline,
                                                truth_table.rows if truth_table is not None else None, mcap=mcap,
                                                residual_path=residual_path)]
        files = []
        for f in staged:
            os.replace(f, out / f.name)
            files.append(out / f.name)
        return RunResult(report, result, files)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
