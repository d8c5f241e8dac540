"""The `collide` command line: parse options, call `pipeline`, print with Rich.

Every error a user can cause arrives here as a `CollideError` and leaves as
one line on stderr with exit status 2; nothing else is caught.
"""

from __future__ import annotations

import functools
import json
import sys
from contextlib import contextmanager
from inspect import Parameter, signature
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from pipeline import __version__
from pipeline.compensate import CompensationOptions, compensate_log
from pipeline.derivatives import DerivativeOptions
from pipeline.errors import CollideError
from pipeline.ingest import WRENCH_COLUMNS, StreamOptions
from pipeline.memory import retain_freed_memory
from pipeline.model import RobotModel, load_model

app = typer.Typer(
    name="collide",
    help="Collision detection and contact localization for robot arms on a base-mounted "
    "six-axis force/torque sensor.\n\nExample: collide compensate log.parquet "
    "--model samples/models/aubo_i5.urdf -o residual.parquet",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
# Piped output is read by programs and people alike: give tables room instead of
# Rich's 80-column default, so nothing is truncated.
out = Console(width=None if sys.stdout.isatty() else 160)
err = Console(stderr=True)


def fail(exc: CollideError) -> None:
    err.print(f"error: {exc}", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(2)


@contextmanager
def user_errors():
    try:
        yield
    except CollideError as exc:
        fail(exc)


ModelOpt = Annotated[Path, typer.Option("--model", "-m", help="URDF (.urdf) or collide model file (.toml/.json).")]
SensorPoseOpt = Annotated[
    tuple[float, float, float, float, float, float] | None,
    typer.Option("--sensor-pose", metavar="X Y Z ROLL PITCH YAW",
                 help="Pose of the sensor frame S in the base frame B (m, rad); default identity."),
]
SensorMountOpt = Annotated[
    Path | None,
    typer.Option("--sensor-mount", help='JSON file {"xyz": [...], "rpy": [...], "sign": 1} with the sensor pose.'),
]
SensorSignOpt = Annotated[
    int | None, typer.Option("--sensor-sign", help="-1 for a sensor reporting the opposite sign.")
]


# -- options shared by the commands that run a stage ---------------------------
AnglesOpt = Annotated[str, typer.Option(help="Unit of the joint columns of a raw log: rad or deg.")]
ThresholdOpt = Annotated[float | None, typer.Option(help="Absolute on-level of |f| (N); default k_on x noise.")]
ThresholdOffOpt = Annotated[float | None, typer.Option(help="Absolute off-level of |f| (N).")]
KOnOpt = Annotated[float, typer.Option(help="Automatic on-level in units of the force noise.")]
KOffOpt = Annotated[float, typer.Option(help="Automatic off-level in units of the force noise.")]
MomentThresholdOpt = Annotated[float | None, typer.Option(help="Also trigger on |m| above this (N·m).")]
MinDurationOpt = Annotated[float, typer.Option(help="Least time above the on-level (s).")]
MergeGapOpt = Annotated[float, typer.Option(help="Events closer than this are merged (s).")]
QuietWindowOpt = Annotated[float, typer.Option(help="Contact-free window at the start for the noise (s).")]
NoiseOpt = Annotated[
    tuple[float, float, float, float, float, float] | None,
    typer.Option(metavar="SFX SFY SFZ SMX SMY SMZ", help="Known residual noise σ per axis (N, N·m)."),
]
ContactOpt = Annotated[str, typer.Option(help="push: first entry along the force; pull: last exit.")]
PlateauOpt = Annotated[float, typer.Option(help="Samples with |f| >= plateau x peak form the wrench.")]
MinForceOpt = Annotated[float, typer.Option(help="Below this force (N) no point is given.")]
MaxPitchOpt = Annotated[float, typer.Option(help="Above this |pitch| (m) no point is given.")]
MissToleranceOpt = Annotated[float, typer.Option(help="Largest line-to-surface distance (m) for a point.")]
DrawsOpt = Annotated[int, typer.Option(help="Monte Carlo draws for the uncertainty (0: skip).")]
BiasWindowOpt = Annotated[float, typer.Option(help="Rest window at the start for the sensor bias (s).")]
DerivWindowOpt = Annotated[float, typer.Option(help="Savitzky-Golay window for dq/ddq from q (s).")]


JointTopicOpt = Annotated[str | None, typer.Option(help="MCAP topic of the joint states (default: by schema).")]
WrenchTopicOpt = Annotated[str | None, typer.Option(help="MCAP topic of the wrench (default: by schema).")]
JointDelayOpt = Annotated[float, typer.Option(help="How late the joint timestamps are against the wrench's (s).")]
WrenchFileOpt = Annotated[Path | None, typer.Option(help="Separate wrench log (t, fx..mz); LOG is then the joint log.")]


# name, type (with its Typer option), default: the same in `locate`, `run` and `batch`
STAGE_PARAMETERS = (
    ("angles", AnglesOpt, "rad"),
    ("threshold", ThresholdOpt, None),
    ("threshold_off", ThresholdOffOpt, None),
    ("k_on", KOnOpt, 8.0),
    ("k_off", KOffOpt, 4.0),
    ("moment_threshold", MomentThresholdOpt, None),
    ("min_duration", MinDurationOpt, 0.005),
    ("merge_gap", MergeGapOpt, 0.05),
    ("quiet_window", QuietWindowOpt, 0.5),
    ("noise", NoiseOpt, None),
    ("contact", ContactOpt, "push"),
    ("plateau", PlateauOpt, 0.7),
    ("min_force", MinForceOpt, 3.0),
    ("max_pitch", MaxPitchOpt, 0.05),
    ("miss_tolerance", MissToleranceOpt, 0.02),
    ("draws", DrawsOpt, 200),
    ("bias_window", BiasWindowOpt, 0.5),
    ("deriv_window", DerivWindowOpt, 0.05),
    ("joint_topic", JointTopicOpt, None),
    ("wrench_topic", WrenchTopicOpt, None),
    ("joint_delay", JointDelayOpt, 0.0),
)


class StageArgs:
    """The shared stage options of one command line, turned into the pipeline's option objects."""

    def __init__(self, **values) -> None:
        self.__dict__.update(values)

    def options(self):
        """``(CompensationOptions, DetectionOptions, LocateOptions)``."""
        from pipeline.detect import DetectionOptions
        from pipeline.locate import LocateOptions

        return (
            CompensationOptions(bias_window_s=self.bias_window, derivatives=DerivativeOptions(self.deriv_window)),
            DetectionOptions(threshold_n=self.threshold, threshold_off_n=self.threshold_off, k_on=self.k_on,
                             k_off=self.k_off, moment_threshold_nm=self.moment_threshold,
                             min_duration_s=self.min_duration, merge_gap_s=self.merge_gap,
                             quiet_window_s=self.quiet_window, noise=self.noise),
            LocateOptions(contact=self.contact, plateau=self.plateau, min_force_n=self.min_force,
                          max_pitch_m=self.max_pitch, miss_tolerance_m=self.miss_tolerance, draws=self.draws),
        )

    def streams(self, wrench_file: Path | None = None) -> StreamOptions:
        return StreamOptions(self.joint_topic, self.wrench_topic, self.joint_delay, wrench_file)


def with_stage_options(command):
    """Give ``command`` the shared stage options; it receives them as one `StageArgs` named ``shared``.

    Typer reads a command's options from its signature and annotations, so
    the wrapper presents the command's own parameters followed by the
    shared ones, declared once in `STAGE_PARAMETERS`.
    """
    sig = signature(command, eval_str=True)  # annotations as objects: a given __signature__ is not evaluated
    own = [p for name, p in sig.parameters.items() if name != "shared"]
    shared = [Parameter(name, Parameter.KEYWORD_ONLY, annotation=kind, default=default)
              for name, kind, default in STAGE_PARAMETERS]

    @functools.wraps(command)
    def wrapper(**values):
        shared = StageArgs(**{name: values.pop(name) for name, _, _ in STAGE_PARAMETERS})
        return command(**values, shared=shared)

    wrapper.__signature__ = sig.replace(parameters=[*own, *shared])
    annotations = {k: v for k, v in command.__annotations__.items() if k != "shared"}
    wrapper.__annotations__ = annotations | {name: kind for name, kind, _ in STAGE_PARAMETERS}
    del wrapper.__wrapped__  # Typer must see the wrapper's signature, not the command's
    return wrapper


def _model(model: Path, sensor_pose, sensor_mount, sensor_sign) -> RobotModel:
    return load_model(model, sensor_pose=sensor_pose, sensor_mount=sensor_mount, sensor_sign=sensor_sign)


@contextmanager
def progress_bar(label: str, enabled: bool):
    """A Rich progress bar on a terminal; nothing when piped."""
    if not (enabled and err.is_terminal):
        yield lambda done, total, stage=None: None
        return
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed:,.0f} samples"),
                  TimeRemainingColumn(), console=err, transient=True) as bar:
        task = bar.add_task(label, total=None)

        def update(done: int, total: int | None, stage: str | None = None) -> None:
            bar.update(task, completed=done, total=total, **({"description": stage} if stage else {}))

        yield update


def version_callback(value: bool) -> None:
    if value:
        out.print(f"collide {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[bool, typer.Option("--version", callback=version_callback, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """collide: force compensation and collision localization from a base F/T sensor."""
    retain_freed_memory()  # chunk buffers are reused, not faulted in afresh for every chunk


@app.command()
def compensate(
    log: Annotated[Path, typer.Argument(help="Log with t, q1..qN, fx..mz (CSV or Parquet).")],
    model: ModelOpt,
    output: Annotated[Path, typer.Option("--output", "-o", help="Residual table (.parquet or .csv).")],
    sensor_pose: SensorPoseOpt = None,
    sensor_mount: SensorMountOpt = None,
    sensor_sign: SensorSignOpt = None,
    angles: Annotated[str, typer.Option(help="Unit of the joint columns: rad or deg.")] = "rad",
    stages: Annotated[str, typer.Option(help="Stages to subtract, comma-separated.")] = "bias,gravity,inertia",
    bias: Annotated[
        tuple[float, float, float, float, float, float] | None,
        typer.Option(metavar="FX FY FZ MX MY MZ", help="Known sensor offset (N, N·m); estimated when absent."),
    ] = None,
    bias_window: Annotated[float, typer.Option(help="Rest window at the start for the bias (s).")] = 0.5,
    deriv_window: Annotated[float, typer.Option(help="Savitzky-Golay window for dq/ddq from q (s).")] = 0.05,
    deriv_order: Annotated[int, typer.Option(help="Savitzky-Golay polynomial order.")] = 3,
    threads: Annotated[int, typer.Option(help="Threads for the dynamics kernel.")] = 1,
    joint_topic: JointTopicOpt = None,
    wrench_topic: WrenchTopicOpt = None,
    joint_delay: JointDelayOpt = 0.0,
    wrench_file: WrenchFileOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the figures as JSON.")] = False,
) -> None:
    """Subtract sensor bias, gravity and inertia from a log; write the residual table.

    Example:

        collide compensate samples/logs/demo.parquet -m samples/models/aubo_i5.urdf -o residual.parquet
    """
    with user_errors():
        robot = _model(model, sensor_pose, sensor_mount, sensor_sign)
        options = CompensationOptions(
            stages=tuple(s.strip() for s in stages.split(",") if s.strip()),
            bias=bias, bias_window_s=bias_window,
            derivatives=DerivativeOptions(deriv_window, deriv_order), threads=threads,
        )
        with progress_bar("compensating", not as_json) as update:
            result = compensate_log(log, robot, options, out=output, angles=angles, progress=update,
                                    mcap=StreamOptions(joint_topic, wrench_topic, joint_delay, wrench_file))
    for w in result.warnings:
        err.print(f"warning: {w}", markup=False, highlight=False)
    if as_json:
        print(json.dumps({
            "output": str(output), "samples": result.samples, "duration_s": result.duration_s,
            "bias": dict(zip(WRENCH_COLUMNS, map(float, result.bias), strict=True)),
            "bias_source": result.bias_source, "derivatives_estimated": result.derivatives_estimated,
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
        out.print(f"dq/ddq estimated from q (Savitzky-Golay, {deriv_window:g} s, order {deriv_order})")
    out.print(f"wrote {output}")


@app.command()
@with_stage_options
def locate(
    log: Annotated[Path, typer.Argument(help="Residual table of `collide compensate`, or a raw log.")],
    model: ModelOpt,
    output: Annotated[Path, typer.Option("--output", "-o", help="Event report (events.json); events.csv beside it.")],
    sensor_pose: SensorPoseOpt = None,
    sensor_mount: SensorMountOpt = None,
    sensor_sign: SensorSignOpt = None,
    wrench_file: WrenchFileOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the report instead of a table.")] = False,
    shared: StageArgs | None = None,  # the options of STAGE_PARAMETERS (with_stage_options)
) -> None:
    """Detect collision events and locate each contact point on the link surfaces.

    Example:

        collide locate residual.parquet -m samples/models/aubo_i5.toml -o out/events.json
    """
    from pipeline.events import write_report
    from pipeline.locate import locate_input

    with user_errors():
        robot = _model(model, sensor_pose, sensor_mount, sensor_sign)
        compensation, detect_options, locate_options = shared.options()
        report, *_ = locate_input(log, robot, detect_options, locate_options, compensation, angles=shared.angles,
                                  mcap=shared.streams(wrench_file))
        write_report(report, output, output.with_suffix(".csv"))
    if as_json:
        print(json.dumps(report, indent=2))
        return
    table = Table(title=f"{len(report['events'])} events — thresholds on {report['thresholds']['on_n']:.2f} N, "
                  f"off {report['thresholds']['off_n']:.2f} N", title_justify="left")
    notes = [e["reason"] or (f"missed by {1000 * e['line_miss']:.1f} mm" if e["line_miss"] else "")
             for e in report["events"]]
    for col in ("id", "onset s", "peak N", "link", "case", "point in B [m]", "1σ mm"):
        table.add_column(col, no_wrap=True)
    if any(notes):
        table.add_column("note")
    for e, note in zip(report["events"], notes, strict=True):
        point = "-" if e["point"] is None else " ".join(f"{v:+.3f}" for v in e["point"])
        unc = "-" if e["uncertainty_m"] is None else f"{1000 * e['uncertainty_m']:.1f}"
        row = [e["id"], f"{e['t_onset']:.3f}", f"{e['peak_force']:.1f}", e["link"] or "-", e["case"], point, unc]
        table.add_row(*row, *([note] if any(notes) else []))
    out.print(table)
    out.print(f"wrote {output} and {output.with_suffix('.csv')}")


@app.command()
@with_stage_options
def run(
    log: Annotated[Path, typer.Argument(help="Log with t, q1..qN, fx..mz (CSV or Parquet).")],
    model: ModelOpt,
    out_dir: Annotated[Path, typer.Option("--out", help="Output folder.")],
    truth: Annotated[Path | None, typer.Option(help="Ground-truth table (CSV or Parquet).")] = None,
    sensor_pose: SensorPoseOpt = None,
    sensor_mount: SensorMountOpt = None,
    sensor_sign: SensorSignOpt = None,
    wrench_file: WrenchFileOpt = None,
    no_mcap: Annotated[bool, typer.Option("--no-mcap", help="Skip events.mcap.")] = False,
    shared: StageArgs | None = None,  # the options of STAGE_PARAMETERS (with_stage_options)
) -> None:
    """The whole pipeline: compensate, detect, locate, evaluate, report.

    Writes DIR/residual.parquet, events.json, events.csv, summary.json, report.md,
    report.html, annotations.csv and events.mcap.

    Example:

        collide run samples/logs/demo.parquet -m samples/models/aubo_i5.toml \
            --truth samples/logs/demo_truth.csv --out out
    """
    from pipeline.run import run_pipeline

    with user_errors():
        robot = _model(model, sensor_pose, sensor_mount, sensor_sign)
        compensation, detection, locate_options = shared.options()
        with progress_bar("compensating and locating", True) as update:
            result = run_pipeline(log, robot, out_dir, truth, compensation, detection, locate_options,
                                  angles=shared.angles, mcap=not no_mcap, progress=update, model_path=str(model),
                                  mcap_options=shared.streams(wrench_file))
    for w in result.compensation.warnings:
        err.print(f"warning: {w}", markup=False, highlight=False)
    _print_summary(result.report)
    out.print(f"report: {out_dir / 'report.html'} (also report.md, events.json, summary.json, events.mcap)")


@app.command()
@with_stage_options
def batch(
    inputs: Annotated[list[str], typer.Argument(help="Logs: files, folders (searched recursively) or glob patterns.")],
    model: ModelOpt,
    out_dir: Annotated[Path, typer.Option("--out", help="Output folder: one folder per log, and fleet/.")],
    scheduler: Annotated[str | None, typer.Option(help="Address of a running Dask scheduler (tcp://host:8786); "
                                                       "default: a local cluster.")] = None,
    workers: Annotated[int | None, typer.Option(help="Worker processes of the local cluster (default: cores).")
                       ] = None,
    sequential: Annotated[bool, typer.Option("--sequential", help="One log after another in this process.")
                          ] = False,
    keep_residual: Annotated[bool, typer.Option("--residual", help="Keep each log's residual.parquet "
                                                "(about 250 bytes per sample).")] = False,
    with_mcap: Annotated[bool, typer.Option("--mcap", help="Write each log's events.mcap.")] = False,
    sensor_pose: SensorPoseOpt = None,
    sensor_mount: SensorMountOpt = None,
    sensor_sign: SensorSignOpt = None,
    shared: StageArgs | None = None,  # the options of STAGE_PARAMETERS (with_stage_options)
) -> None:
    """Process many logs as `collide run` would, in parallel on Dask, and write a fleet table and report.

    A rerun skips logs already done with the same options (keyed by content
    hash). A log that fails is reported with its message; the others finish,
    and the exit status is then 1. Without Dask (the optional `cluster` extra)
    the logs run one by one.

    Example:

        collide batch logs/ 'archive/2026-*/**/*.mcap' -m samples/models/aubo_i5.toml --out fleet-out
    """
    from pipeline.batch import BatchOptions, run_batch

    with user_errors():
        robot = _model(model, sensor_pose, sensor_mount, sensor_sign)
        compensation, detection, locate_options = shared.options()
        options = BatchOptions(compensation, detection, locate_options, shared.angles, keep_residual, with_mcap,
                               shared.streams())
        with log_progress() as update:
            result = run_batch(inputs, robot, out_dir, options, scheduler, workers, not sequential, update)
    err.print(f"ran: {result.mode}", markup=False, highlight=False)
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


@contextmanager
def log_progress():
    """A Rich progress bar over logs on a terminal; nothing when piped."""
    if not err.is_terminal:
        yield lambda done, total, name: None
        return
    with Progress(TextColumn("logs"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TextColumn("{task.description}"), TimeRemainingColumn(), console=err, transient=True) as bar:
        task = bar.add_task("", total=None)

        def update(done: int, total: int, name: str) -> None:
            bar.update(task, completed=done, total=total, description=name)

        yield update


@app.command()
def report(
    events: Annotated[Path, typer.Argument(help="events.json from `collide locate`.")],
    out_dir: Annotated[Path, typer.Option("--out", help="Output folder.")],
    truth: Annotated[Path | None, typer.Option(help="Ground-truth table (CSV or Parquet).")] = None,
    model: Annotated[Path | None, typer.Option("--model", "-m", help="Model (default: events.json's).")] = None,
    residual: Annotated[Path | None, typer.Option(help="Residual table or log (default: events.json's input).")] = None,
    no_mcap: Annotated[bool, typer.Option("--no-mcap", help="Skip events.mcap.")] = False,
) -> None:
    """Evaluate an event report against ground truth and write the report folder.

    Example:

        collide report out/events.json --truth samples/logs/demo_truth.csv --out out/report
    """
    from pipeline.evaluate import evaluate, read_truth
    from pipeline.report import write_outputs
    from pipeline.stream import residual_timeline

    with user_errors():
        doc = _read_events(events)
        robot = load_model(model or doc["source"]["model"])
        source = residual or Path(doc["source"]["input"])
        timeline = residual_timeline(source, robot)
        truth_table = read_truth(truth, robot) if truth is not None else None
        if truth_table is not None:
            evaluate(doc, truth_table, robot)
        write_outputs(out_dir, doc, robot, timeline, truth_table.rows if truth_table else None, mcap=not no_mcap,
                      residual_path=source)
    _print_summary(doc)
    out.print(f"report: {out_dir / 'report.html'}")


def _read_events(path: Path) -> dict:
    from pipeline.errors import InputError

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(path, "", "an existing events.json") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, f"line {getattr(exc, 'lineno', '?')}", "valid JSON (an events.json)") from None
    if not isinstance(doc, dict) or doc.get("format") != "collide-events/1":
        raise InputError(path, "format", "an events.json written by collide (format collide-events/1)")
    return doc


def _print_summary(report: dict) -> None:
    from pipeline.report import _summary_rows

    table = Table(title="Summary", title_justify="left", show_header=False)
    table.add_column("figure")
    table.add_column("value")
    for k, v in _summary_rows(report["summary"]):
        table.add_row(k, v)
    out.print(table)


@app.command()
def inspect(
    log: Annotated[Path, typer.Argument(help="A log: MCAP, CSV or Parquet.")],
    model: Annotated[Path | None, typer.Option("--model", "-m", help="Check joint names and columns.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the findings as JSON.")] = False,
) -> None:
    """What is in a log: topics or columns, counts, rates, duration, gaps, joint names.

    Example:

        collide inspect recording.mcap -m samples/models/aubo_i5.toml
    """
    from pipeline.inspect import inspect_log

    with user_errors():
        robot = load_model(model) if model is not None else None
        info = inspect_log(log, robot)
    if as_json:
        print(json.dumps(info, indent=2))
        return
    out.print(f"[bold]{info['file']}[/bold] ({info['format']}, {info['size_bytes']:,} bytes)")
    table = Table(show_header=True)
    for col in ("stream", "type", "count", "rate [Hz]", "duration [s]", "gaps"):
        table.add_column(col)
    for st in info["streams"]:
        table.add_row(st["name"], st["type"], f"{st['count']:,}", _fmt_num(st["rate_hz"]),
                      _fmt_num(st["duration_s"]), str(len(st["gaps"])))
    out.print(table)
    for line in info["findings"]:
        out.print(f"- {line}", markup=False, highlight=False)


def _fmt_num(v) -> str:
    return "–" if v is None else f"{v:.3f}"


@app.command()
def calibrate(
    logs: Annotated[list[Path], typer.Argument(help="Contact-free logs (CSV, Parquet or MCAP).")],
    model: ModelOpt,
    output: Annotated[Path, typer.Option("--output", "-o", help="Calibrated model file (.toml).")],
    holdout: Annotated[Path | None, typer.Option(help="A further log to check the fit on (not fitted).")] = None,
    sensor_pose: SensorPoseOpt = None,
    sensor_mount: SensorMountOpt = None,
    sensor_sign: SensorSignOpt = None,
    angles: AnglesOpt = "rad",
    deriv_window: DerivWindowOpt = 0.05,
    regularization: Annotated[float, typer.Option(help="Ridge toward the nominal model (relative).")] = 1e-9,
    outlier_k: Annotated[float, typer.Option(help="Reject samples beyond this many σ.")] = 5.0,
    stride: Annotated[int, typer.Option(help="Use every k-th sample.")] = 5,
    show_combinations: Annotated[bool, typer.Option(help="List the identifiable parameter combinations.")] = False,
) -> None:
    """Fit the robot's inertial parameters and the sensor bias to contact-free logs.

    Writes a model file every command takes, with a header saying what it was fitted on.

    Example:

        collide calibrate excitation.parquet -m samples/models/aubo_i5.toml -o calibrated.toml
    """
    from pipeline.atomic import write_text_atomic
    from pipeline.identify import CalibrationOptions, calibrate_logs, calibrated_model_text

    with user_errors():
        robot = _model(model, sensor_pose, sensor_mount, sensor_sign)
        if output.suffix.lower() != ".toml":
            raise CollideError(f"{output}: a model file ending in .toml")
        options = CalibrationOptions(regularization=regularization, outlier_k=outlier_k, stride=stride)
        cal = calibrate_logs(robot, logs, options, deriv_window, angles=angles)
        names = [str(p) for p in logs]
        write_text_atomic(output, calibrated_model_text(cal, robot, names))
        held = None
        if holdout is not None:
            comp = CompensationOptions(derivatives=DerivativeOptions(deriv_window))
            before = compensate_log(holdout, robot, comp)
            after = compensate_log(holdout, load_model(output), comp)
            held = (before.stats.rms[-1], after.stats.rms[-1])
            write_text_atomic(output, calibrated_model_text(cal, robot, names, (str(holdout), *held)))
    table = Table(title=f"Calibration: {cal.rank} identifiable combinations, condition number "
                  f"{cal.condition_number:.1f}, {cal.samples_used:,} samples", title_justify="left")
    table.add_column("residual RMS")
    for c in WRENCH_COLUMNS:
        table.add_column(c, justify="right")
    table.add_row("fit log, nominal", *(f"{v:.3f}" for v in cal.rms_before))
    table.add_row("fit log, calibrated", *(f"{v:.3f}" for v in cal.rms_after))
    if held is not None:
        table.add_row("held-out, nominal", *(f"{v:.3f}" for v in held[0]))
        table.add_row("held-out, calibrated", *(f"{v:.3f}" for v in held[1]))
    out.print(table)
    out.print("masses [kg]: " + ", ".join(f"{b.name} {b.mass:.3f}" for b in cal.model.bodies))
    for note in cal.notes:
        out.print(f"note: {note}", markup=False, highlight=False)
    if show_combinations:
        out.print(f"{cal.rank} identifiable combinations (weights relative to the largest):")
        for k, combo in enumerate(cal.combinations, start=1):
            out.print(f"  {k:2d}. " + " ".join(f"{w:+.2f}·{name}" for name, w in combo.items()), markup=False,
                      highlight=False)
    out.print(f"wrote {output}")


@app.command()
def excite(
    model: ModelOpt,
    output: Annotated[Path, typer.Option("--output", "-o", help="Trajectory to execute (.csv or .parquet).")],
    duration: Annotated[float, typer.Option(help="Length of the trajectory (s).")] = 120.0,
    rate: Annotated[float, typer.Option(help="Sample rate of the trajectory (Hz).")] = 250.0,
    harmonics: Annotated[int, typer.Option(help="Harmonics of the Fourier series.")] = 5,
    base_hz: Annotated[float, typer.Option(help="Fundamental frequency (Hz).")] = 0.1,
    amplitude: Annotated[float, typer.Option(help="Fraction of each joint's half range.")] = 1.2,
    candidates: Annotated[int, typer.Option(help="Random candidates; the best conditioned is kept.")] = 30,
    seed: Annotated[int, typer.Option(help="Random seed (same seed, same trajectory).")] = 0,
    max_speed: Annotated[float, typer.Option(help="Largest joint speed allowed (rad/s).")] = 1.5,
) -> None:
    """Write an excitation trajectory for `collide calibrate`: what to have the robot run and record.

    A finite Fourier series per joint, within the joint limits, at rest for the first second
    (so the bias shows), chosen among candidates for the lowest condition number of the
    base-wrench regressor. Check it against your cell's workspace before running it.

    Example:

        collide excite -m samples/models/aubo_i5.toml -o excitation.csv --duration 120
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    from pipeline.atomic import atomic_path
    from pipeline.simulate import fourier_excitation

    with user_errors():
        robot = load_model(model)
        if output.suffix.lower() not in (".csv", ".parquet"):
            raise CollideError(f"{output}: an output ending in .csv or .parquet")
        if duration <= 2.0 or rate <= 0:
            raise CollideError("--duration: more than 2 s (1 s at rest and a fade-in), --rate above 0")
        t = np.arange(int(duration * rate)) / rate
        q, dq, ddq, cond = fourier_excitation(robot, t, harmonics, base_hz, candidates, seed, amplitude)
        for _ in range(8):  # too fast for the robot: the same shapes, slower
            over = np.abs(dq).max() / max_speed
            if over <= 1.0:
                break
            base_hz /= over * 1.02
            q, dq, ddq, cond = fourier_excitation(robot, t, harmonics, base_hz, candidates, seed, amplitude)
        cols = {"t": t} | {f"q{k + 1}": q[:, k] for k in range(robot.n_joints)}
        cols |= {f"dq{k + 1}": dq[:, k] for k in range(robot.n_joints)}
        cols |= {f"ddq{k + 1}": ddq[:, k] for k in range(robot.n_joints)}
        with atomic_path(output) as tmp:
            table = pa.table(cols)
            pq.write_table(table, tmp) if output.suffix.lower() == ".parquet" else pacsv.write_csv(table, tmp)
    span = np.ptp(q, axis=0)
    out.print(f"wrote {output}: {t.size:,} samples over {duration:g} s, regressor condition number {cond:.1f}")
    out.print("joint ranges covered [rad]: " + ", ".join(f"{j} {r:.2f}" for j, r in zip(robot.joint_names, span,
                                                                                      strict=True)), markup=False)
    out.print(f"peak speed {np.abs(dq).max():.2f} rad/s, peak acceleration {np.abs(ddq).max():.2f} rad/s²")


@app.command()
def simulate(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (.toml).")],
    out_dir: Annotated[Path, typer.Option("--out", help="Output folder.")],
    engine: Annotated[str, typer.Option(help="mujoco (independent physics) or kane (ours).")] = "mujoco",
) -> None:
    """Simulate a recording with known contacts: log.csv, log.parquet, log.mcap and truth.csv.

    Example:

        collide simulate samples/scenarios/pushes.toml --out sim
    """
    from pipeline.scenario import load_scenario, run_scenario, write_recording

    with user_errors():
        sc = load_scenario(scenario)
        rec = run_scenario(sc, engine)
        files = write_recording(out_dir, sc, rec)
    out.print(f"simulated {rec.columns['t'].size:,} samples ({sc.duration_s:g} s at {sc.rate_hz:g} Hz, engine "
              f"{engine}) with {len(rec.truth)} contacts")
    for f in files:
        out.print(f"wrote {f}")


@app.command("model")
def show_model(
    model: ModelOpt,
    sensor_pose: SensorPoseOpt = None,
    sensor_mount: SensorMountOpt = None,
    sensor_sign: SensorSignOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the model as the project's JSON model file.")] = False,
) -> None:
    """Describe a robot model: joints, bodies, masses, surfaces, sensor mount.

    Example:

        collide model -m samples/models/aubo_i5.urdf
    """
    from pipeline.model import model_to_dict

    with user_errors():
        robot = _model(model, sensor_pose, sensor_mount, sensor_sign)
    if as_json:
        print(json.dumps(model_to_dict(robot), indent=2))
        return
    table = Table(title=f"{robot.name}: {robot.n_joints} joints, {robot.total_mass:.3f} kg",
                  title_justify="left")
    for col in ("body", "joint", "type", "mass [kg]", "surfaces"):
        table.add_column(col)
    notes = []
    for i, body in enumerate(robot.bodies):
        joint = robot.joints[i - 1] if i else None
        kinds = ", ".join(s.kind + ("*" if s.note else "") for s in body.surfaces) or "-"
        unusable = [m for m in body.meshes if m.problem]
        if unusable:
            kinds += f" (+{len(unusable)} mesh not usable for localization)"
        notes += [f"{body.name}: * {s.note}" for s in body.surfaces if s.note]
        notes += [f"{body.name}: mesh {m.filename}: {m.problem}" for m in unusable]
        table.add_row(body.name, joint.name if joint else "(base)", joint.kind if joint else "fixed",
                      f"{body.mass:.4f}", kinds)
    out.print(table)
    for note in notes:
        out.print(note, markup=False, highlight=False)
    T = np.asarray(robot.sensor.T_B_S)
    out.print(f"sensor: origin {T[:3, 3].round(4).tolist()} in B, sign {robot.sensor.sign:+d}; "
              f"gravity {np.asarray(robot.gravity).tolist()}")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
