"""What a notebook or a script calls by the names a user knows: locate the events of a log, evaluate them.

`locate` finds and locates the events of a log (or of a residual table) and
returns them as `Events`, a sequence of frozen `Event` records with the
document behind them and a `to_frame` for pandas; `evaluate` compares them
with a ground-truth table and returns new `Events`. The whole pipeline with
its report folder is `ftcollide.run_pipeline`; compensation alone,
`ftcollide.compensate_log`.
"""

from __future__ import annotations

from pathlib import Path

from .report.evaluate import Truth, read_truth
from .report.evaluate import evaluate as evaluate_document
from .report.records import Events
from .robot.model import RobotModel
from .run import RunOptions, locate_input
from .stages.events import EventsDocument


def locate(log: str | Path, model: RobotModel, options: RunOptions | None = None) -> Events:
    """Detect and locate the contacts of a log (compensated first) or of a residual table; nothing is written.

    Args:
        log: a CSV, Parquet or MCAP log, or a residual table of `collide compensate`.
        model: the robot (`ftcollide.load_model`).
        options: how the log is read and each stage runs; the defaults when None.

    Raises:
        InputError: bad log or options.
    """
    document, *_ = locate_input(log, model, options)
    return Events(document)


def evaluate(events: Events | EventsDocument, truth: str | Path | Truth, model: RobotModel | None = None,
             tolerance_s: float = 0.1) -> Events:
    """The events matched with a ground-truth table, each with its errors, and the summary's figures.

    Args:
        events: what `locate` (or `run_pipeline`) found.
        truth: a ground-truth table (CSV or Parquet; docs/reference.md, "Formats").
        model: the robot, to compare links by body and move link-frame truth to each event's peak.
        tolerance_s: how far outside a true contact's span an event may start and still match it.

    Returns:
        New `Events`; the ones given are left as they were.

    Raises:
        InputError: a truth table that cannot be read.
    """
    document = events.document if isinstance(events, Events) else events
    table = truth if isinstance(truth, Truth) else read_truth(truth, model)
    return Events(evaluate_document(document, table, model, tolerance_s))
