"""The pipeline's commands: `compensate`, `locate`, `run`, `batch` and `report`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, cast

import typer
from rich.table import Table

from .app import app, err, log_progress, note, out, progress_bar, robot_from_options, user_errors, warn, warn_later

if TYPE_CHECKING:
    from ftcollide.stages.events import EventsDocument

from .options import (
    COMPENSATE_FLAGS,
    LOG_FLAGS,
    STAGE_FLAGS,
    LogArg,
    ModelOpt,
    Ros1Opt,
    Ros2Opt,
    SensorMountOpt,
    SensorPoseOpt,
    SensorRangeOpt,
    SensorSignOpt,
    StageColumnsOpt,
    for_command_line,
    run_options,
    with_flags,
)


@app.command()
@with_flags(COMPENSATE_FLAGS)
def compensate(
    log: LogArg,
    model: ModelOpt,
    output: Annotated[Path, typer.Option("--output", "-o", "--out", help="Residual table (.parquet or .csv).")],
    sensor_pose: SensorPoseOpt = None,
    sensor_mount: SensorMountOpt = None,
    sensor_sign: SensorSignOpt = None,
    sensor_range: SensorRangeOpt = None,
    stage_columns: StageColumnsOpt = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the figures as JSON.")] = False,
    given: dict | None = None,  # the values of COMPENSATE_FLAGS (with_flags)
) -> None:
    """Subtract sensor bias, gravity and inertia from a log; write the residual table.

    Example:

        collide compensate samples/logs/demo.parquet \\
            -m samples/models/aubo_i5.toml -o residual.parquet
    """
    from ftcollide.base.contract import WRENCH_COLUMNS
    from ftcollide.stages.compensate import compensate_log

    with user_errors():
        robot = robot_from_options(model, sensor_pose, sensor_mount, sensor_sign, sensor_range)
        options = run_options(given, COMPENSATE_FLAGS)
        with progress_bar("compensating", not as_json) as update:
            result = compensate_log(log, robot, options.compensation, out=output, progress=update,
                                    read=options.read, stage_columns=stage_columns)
    for n in result.notes:
        note(n)
    for w in result.warnings:
        warn(w)
    if as_json:
        print(json.dumps({
            "output": str(output), "samples": result.samples, "duration_s": result.duration_s,
            "bias": dict(zip(WRENCH_COLUMNS, map(float, result.bias), strict=True)),
            "bias_source": result.bias_source, "derivatives_estimated": result.derivatives_estimated,
            "derivatives": result.derivatives,
            "timings_s": result.timings.as_dict(),
            "stages": result.stats.as_dict(),
        }, indent=2))
        return
    table = Table(title=f"Residual after each stage — {result.samples:,} samples, "
                  f"{result.duration_s:.2f} s", title_justify="left")
    table.add_column("after")
    table.add_column("")
    for c in WRENCH_COLUMNS:
        table.add_column(f"{c} [{'N' if c[0] == 'f' else 'N·m'}]", justify="right")
    for k, name in enumerate(result.stats.names):
        for label, values in (("rms", result.stats.rms[k]), ("peak", result.stats.peak[k])):
            table.add_row(name if label == "rms" else "", label, *(f"{v:.3f}" for v in values))
    out.print(table)
    out.print(f"bias ({result.bias_source}): " + " ".join(f"{v:+.3f}" for v in result.bias))
    if result.derivatives_estimated:
        out.print(f"derivatives: {result.derivatives['note']}", markup=False, highlight=False)
    out.print(f"wrote {output}")


@app.command()
@with_flags(LOG_FLAGS)
def locate(
    log: Annotated[Path, typer.Argument(metavar="LOG", help="Residual table of `collide compensate`, or a raw log.")],
    model: ModelOpt,
    output: Annotated[Path, typer.Option("--output", "-o", "--out",
                                         help="Event report (events.json); events.csv beside it.")],
    sensor_pose: SensorPoseOpt = None,
    sensor_mount: SensorMountOpt = None,
    sensor_sign: SensorSignOpt = None,
    sensor_range: SensorRangeOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the report instead of a table.")] = False,
    given: dict | None = None,  # the values of LOG_FLAGS (with_flags)
) -> None:
    """Detect collision events and locate each contact point on the link surfaces.

    Example:

        collide locate residual.parquet -m samples/models/aubo_i5.toml \\
            -o out/events.json
    """
    from ftcollide.run import locate_input
    from ftcollide.stages.events import write_report

    with user_errors():
        robot = robot_from_options(model, sensor_pose, sensor_mount, sensor_sign, sensor_range)
        report, *_ = locate_input(log, robot, run_options(given, LOG_FLAGS))
        if report["summary"].get("warnings"):  # recorded as they are printed: in flags
            report["summary"]["warnings"] = [for_command_line(w) for w in report["summary"]["warnings"]]
        write_report(report, output, output.with_suffix(".csv"))
    for w in report["summary"].get("warnings", []):
        warn(w)
    if as_json:
        print(json.dumps(report, indent=2))
        return
    table = Table(title=f"{len(report['events'])} events — thresholds on {report['thresholds']['on_n']:.2f} N, "
                  f"off {report['thresholds']['off_n']:.2f} N", title_justify="left")
    notes = [(e["reason"] or (f"missed by {1000 * e['line_miss']:.1f} mm" if e["line_miss"] else ""))
             + (f" saturated: {', '.join(e['saturation']['axes'])}" if e.get("saturated") else "")
             for e in report["events"]]
    for col in ("id", "onset s", "peak N", "link", "case", "point in B [m]", "1σ mm"):
        table.add_column(col, no_wrap=True)
    if any(notes):
        table.add_column("note")
    for e, remark in zip(report["events"], notes, strict=True):
        point = "-" if e["point"] is None else " ".join(f"{v:+.3f}" for v in e["point"])
        unc = "-" if e["uncertainty_m"] is None else f"{1000 * e['uncertainty_m']:.1f}"
        row = [e["id"], f"{e['t_onset']:.3f}", f"{e['peak_force']:.1f}", e["link"] or "-", e["case"], point, unc]
        table.add_row(*row, *([remark] if any(notes) else []))
    out.print(table)
    out.print(f"wrote {output} and {output.with_suffix('.csv')}")


@app.command()
@with_flags(LOG_FLAGS)
def run(
    log: LogArg,
    model: ModelOpt,
    out_dir: Annotated[Path, typer.Option("--out", "-o", "--output", help="Output folder.")],
    truth: Annotated[Path | None, typer.Option(help="Ground-truth table (CSV or Parquet).")] = None,
    sensor_pose: SensorPoseOpt = None,
    sensor_mount: SensorMountOpt = None,
    sensor_sign: SensorSignOpt = None,
    sensor_range: SensorRangeOpt = None,
    no_mcap: Annotated[bool, typer.Option("--no-mcap", help="Skip events.mcap.")] = False,
    ros2: Ros2Opt = False,
    ros1: Ros1Opt = False,
    stage_columns: StageColumnsOpt = False,
    given: dict | None = None,  # the values of LOG_FLAGS (with_flags)
) -> None:
    """The whole pipeline: compensate, detect, locate, evaluate, report.

    Writes DIR/residual.parquet, events.json, events.csv, summary.json, report.md,
    report.html, annotations.csv and events.mcap. With --causal each event also
    gets t_alarm, when a monitor seeing only the past would fire, and the summary
    the alarm latency beside the onset error.

    Example:

        collide run samples/logs/demo.parquet -m samples/models/aubo_i5.toml \\
            --truth samples/logs/demo_truth.csv -o out
    """
    from ftcollide.run import run_pipeline

    with user_errors():
        robot = robot_from_options(model, sensor_pose, sensor_mount, sensor_sign, sensor_range)
        options = run_options(given, LOG_FLAGS, events_mcap=not no_mcap, events_ros2=ros2, events_ros1=ros1,
                              stage_columns=stage_columns)
        with progress_bar("compensating and locating", True) as update:
            result = run_pipeline(log, robot, out_dir, truth, options, progress=update, model_path=str(model),
                                  words=for_command_line)
    for n in result.compensation.notes:
        note(n)
    for w in result.compensation.warnings:
        warn(w)
    _print_summary(result.report)
    also = "".join(name for name, wanted in ((", events.mcap", not no_mcap), (", events_ros2/", ros2),
                                             (", events.bag", ros1)) if wanted)
    out.print(f"report: {out_dir / 'report.html'} (also report.md, events.json, summary.json{also})")


@app.command()
@with_flags(STAGE_FLAGS)
def batch(
    inputs: Annotated[list[str], typer.Argument(metavar="INPUTS", help="Logs: files, folders (searched recursively) "
                                                "or glob patterns.")],
    model: ModelOpt,
    out_dir: Annotated[Path, typer.Option("--out", "-o", "--output",
                                          help="Output folder: one folder per log, and fleet/.")],
    scheduler: Annotated[str | None, typer.Option(help="Address of a running Dask scheduler (tcp://host:8786); "
                                                       "default: a local cluster.")] = None,
    workers: Annotated[int | None, typer.Option(help="Worker processes of the local cluster (default: cores).")
                       ] = None,
    sequential: Annotated[bool, typer.Option("--sequential", help="One log after another in this process.")
                          ] = False,
    keep_residual: Annotated[bool, typer.Option("--residual", help="Keep each log's residual.parquet "
                                                "(about 100 bytes per sample for six joints).")] = False,
    with_mcap: Annotated[bool, typer.Option("--mcap", help="Write each log's events.mcap.")] = False,
    stage_columns: StageColumnsOpt = False,
    sensor_pose: SensorPoseOpt = None,
    sensor_mount: SensorMountOpt = None,
    sensor_sign: SensorSignOpt = None,
    sensor_range: SensorRangeOpt = None,
    given: dict | None = None,  # the values of STAGE_FLAGS (with_flags)
) -> None:
    """Process many logs as `collide run` would, in parallel on Dask, and write a fleet table and report.

    A rerun skips logs already done with the same options (keyed by content
    hash). A log that fails is reported with its message; the others finish,
    and the exit status is then 1. Without Dask (the optional `cluster` extra)
    the logs run one by one.

    Example:

        collide batch samples/logs -m samples/models/aubo_i5.toml --out fleet

    Inputs may also be glob patterns, quoted: 'archive/2026-*/**/*.mcap'.
    """
    from ftcollide.batch import run_batch

    with user_errors():
        robot = robot_from_options(model, sensor_pose, sensor_mount, sensor_sign, sensor_range)
        options = run_options(given, STAGE_FLAGS, residual=keep_residual, events_mcap=with_mcap,
                              stage_columns=stage_columns)
        with log_progress() as update:
            result = run_batch(inputs, robot, out_dir, options, scheduler, workers, not sequential, update,
                               words=for_command_line)
    err.print(f"ran: {result.mode}", markup=False, highlight=False)
    if result.ignored:
        names = ", ".join(p.name for p in result.ignored[:5]) + (", …" if len(result.ignored) > 5 else "")
        err.print(f"left out {len(result.ignored)} table(s) without wrench moments (mx, my, mz), not logs: {names}",
                  markup=False, highlight=False)
    table = Table(title=f"{len(result.logs)} logs", title_justify="left")
    for col in ("log", "status", "events", "note"):
        table.add_column(col, overflow="fold")
    for r in result.logs:
        table.add_row(Path(r.log).name, r.status, "-" if r.status == "failed" else str(r.events), r.message)
    out.print(table)
    out.print(f"fleet: {result.fleet / 'report.html'} (events in {result.fleet / 'events'}/, logs.csv, "
              "summary.json)")
    if result.failed:
        raise typer.Exit(1)


@app.command()
def report(
    events: Annotated[Path, typer.Argument(metavar="EVENTS", help="events.json from `collide locate`.")],
    out_dir: Annotated[Path, typer.Option("--out", "-o", "--output", help="Output folder.")],
    truth: Annotated[Path | None, typer.Option(help="Ground-truth table (CSV or Parquet).")] = None,
    model: Annotated[Path | None, typer.Option("--model", "-m", help="Model (default: events.json's).")] = None,
    residual: Annotated[Path | None, typer.Option(help="Residual table or log (default: events.json's input).")] = None,
    no_mcap: Annotated[bool, typer.Option("--no-mcap", help="Skip events.mcap.")] = False,
    ros2: Ros2Opt = False,
    ros1: Ros1Opt = False,
) -> None:
    """Evaluate an event report against ground truth and write the report folder.

    Example:

        collide report out/events.json --truth samples/logs/demo_truth.csv \\
            --out out/report
    """
    from ftcollide.report.evaluate import evaluate, read_truth
    from ftcollide.report.folder import write_report_folder
    from ftcollide.stages.stream import residual_timeline

    with user_errors():
        doc = _read_events(events)
        robot = robot_from_options(model or Path(doc["source"]["model"]))
        source = residual or Path(doc["source"]["input"])
        timeline = residual_timeline(source, robot)
        truth_table = read_truth(truth, robot) if truth is not None else None
        if truth_table is not None:
            doc = evaluate(doc, truth_table, robot, span=(timeline.t0, timeline.t_last))
            for w in doc["summary"].get("warnings", []):
                warn_later(w)
        write_report_folder(out_dir, doc, robot, timeline, truth_table.rows if truth_table else None, mcap=not no_mcap,
                            residual_path=source, ros2=ros2, ros1=ros1)
    _print_summary(doc)
    out.print(f"report: {out_dir / 'report.html'}")


def _read_events(path: Path) -> EventsDocument:
    from ftcollide.base.errors import InputError

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(path, "", "an events.json; there is no file by that name (not found)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, f"line {getattr(exc, 'lineno', '?')}", "valid JSON (an events.json)") from None
    if not isinstance(doc, dict) or doc.get("format") != "collide-events/1":
        raise InputError(path, "format", "an events.json written by collide (format collide-events/1)")
    for key, kind in (("source", dict), ("events", list), ("summary", dict), ("thresholds", dict), ("noise", dict)):
        if not isinstance(doc.get(key), kind):
            raise InputError(path, key, f"the '{key}' {'table' if kind is dict else 'list'} of an events.json")
    for key in ("input", "model"):
        if not isinstance(doc["source"].get(key), str):
            raise InputError(path, f"source.{key}", "the name of the file the events came from")
    required = ("id", "t_onset", "t_peak", "t_end", "peak_force", "force", "moment", "link", "case", "point")
    for i, e in enumerate(doc["events"]):
        missing = [k for k in required if not isinstance(e, dict) or k not in e]
        if missing:
            raise InputError(path, f"events[{i}]", f"an event with {', '.join(missing)}")
    return cast("EventsDocument", doc)  # checked above: the fields the report reads


def _print_summary(report: EventsDocument) -> None:
    from ftcollide.report.documents import summary_rows

    table = Table(title="Summary", title_justify="left", show_header=False)
    table.add_column("figure")
    table.add_column("value")
    for k, v in summary_rows(report["summary"]):
        table.add_row(k, for_command_line(v))
    out.print(table)
