"""The command line's options: each flag names the library option field it sets, and takes its default there.

The library's option objects (`ftcollide.RunOptions` and the stage options in
it) hold every default once. A `Flag` says which field a flag sets and how
its text becomes the field's value; `with_flags` gives a command those flags
and hands it the `RunOptions` they make. `FIELD_FLAGS` maps each field to
its flag, so that a library message naming ``detection.k_on`` reaches the
user as ``--k-on`` (`for_command_line`), in this one place.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from collections.abc import Callable, Mapping
from inspect import Parameter, signature
from pathlib import Path
from typing import Annotated, Any

import typer

from ftcollide.io.options import ReadOptions
from ftcollide.options import RunOptions
from ftcollide.stages.options import (
    BaselineOptions,
    CompensationOptions,
    DerivativeOptions,
    DetectionOptions,
    LocateOptions,
)

LogArg = Annotated[Path, typer.Argument(metavar="LOG", help="Log: CSV or Parquet (t, q1..qN, fx..mz), or a ROS 2 / "
                                        "JSON MCAP recording.")]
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
SensorRangeOpt = Annotated[
    tuple[float, float, float, float, float, float] | None,
    typer.Option("--sensor-range", metavar="FX FY FZ MX MY MZ | F M",
                 help="The sensor's range (N, N·m), six limits or one force and one moment limit: an event "
                 "during which a channel sat there is flagged saturated (default: the model's [sensor] range)."),
]
SensorSignOpt = Annotated[
    int | None, typer.Option("--sensor-sign", help="-1 for a sensor reporting the opposite sign.")
]
Ros1Opt = Annotated[bool, typer.Option("--ros1", help="Also write events.bag: the same content as ROS 1 messages, "
                                       "for `rosbag play` into ROS 1 RViz (Noetic).")]
StageColumnsOpt = Annotated[bool, typer.Option("--stage-columns", help="Also write each stage's prediction "
                                               "(gravity_fx … inertia_mz) to the residual table, for diagnosis.")]
Ros2Opt = Annotated[bool, typer.Option("--ros2", help="Also write events_ros2/: the same content as ROS 2 messages "
                                       "in a rosbag2 folder, for `ros2 bag play` into RViz.")]

Six = tuple[float, float, float, float, float, float]


def _auto(value: object) -> str:
    """A field's value as a flag's text: None (tuned on the log) is ``auto``."""
    return "auto" if value is None else str(value)


def _number_or_auto(kind: type, field: str, expected: str) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        if str(text).strip().lower() == "auto":
            return None
        try:
            return kind(text)
        except ValueError:
            from ftcollide.base.errors import OptionError

            raise OptionError(field, f"{expected} or auto, got {text!r}") from None
    return parse


def _as_is(value: Any) -> Any:
    return value


@dataclasses.dataclass(frozen=True)
class Flag:
    """One flag: its parameter name (Typer spells it ``--name-with-dashes``), its Typer type, and the library
    option field it sets (``group.field`` of `RunOptions`; ``compensation.derivatives.window_s`` nests).

    ``shown`` turns the field's default into the flag's; ``parsed`` the flag's value into the field's;
    ``defaults`` makes the object whose fields hold the defaults.
    """

    name: str
    kind: Any
    field: str
    shown: Callable[[Any], Any] = _as_is
    parsed: Callable[[Any], Any] = _as_is
    defaults: Callable[[], Any] = RunOptions

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    @property
    def default(self) -> Any:
        value: Any = self.defaults()
        for part in self.field.split("."):
            value = getattr(value, part)
        return self.shown(value)


def option_type(kind: Any, help: str, **kw: Any) -> Any:  # noqa: A002 - Typer's own word
    """``kind`` annotated with its Typer option: a `Flag`'s type."""
    return Annotated[kind, typer.Option(help=help, **kw)]


ANGLES = Flag("angles", option_type(str, "Unit of the joint columns of a raw log: rad or deg."), "read.angles")
TIME_UNIT = Flag("time_unit", option_type(str, "Unit of a table's time column: s, ms, us or ns (integer stamps are "
                                          "read exactly)."), "read.time_unit")


def _column_pairs(given: list[str] | None) -> tuple[tuple[str, str], ...]:
    pairs = []
    for text in given or ():
        role, sep, column = text.partition("=")
        if not sep or not role.strip() or not column.strip():
            from ftcollide.base.errors import OptionError

            raise OptionError("read.columns", f"ROLE=COLUMN (t=stamp, q1=shoulder, fx=Force_X), got {text!r}")
        pairs.append((role.strip(), column.strip()))
    return tuple(pairs)


COLUMNS = Flag("column", option_type(list[str] | None, "A table column for a role, ROLE=COLUMN (t=stamp, "
                                     "q1=shoulder, fx=Force_X); repeat it for more. Common names (timestamp, "
                                     "joint_1, Fx, force.x, …) are recognised without it.", metavar="ROLE=COLUMN"),
               "read.columns", lambda pairs: [f"{r}={c}" for r, c in pairs] or None, _column_pairs)
STRICT = Flag("strict", Annotated[bool, typer.Option("--strict", help="Refuse a table with a row that has a missing "
                                                     "or non-finite value or repeats the time before it, or a "
                                                     "recording with a message repeating the stamp before it (by "
                                                     "default such rows and messages are dropped, counted and "
                                                     "said).")],
               "read.strict")
FORCE_UNIT = Flag("force_unit", option_type(str, "Unit of the force columns: N, mN or kN."), "read.force_unit")
MOMENT_UNIT = Flag("moment_unit", option_type(str, "Unit of the moment columns: Nm, Nmm or mNm."),
                   "read.moment_unit")
READ_FLAGS = (ANGLES, TIME_UNIT, FORCE_UNIT, MOMENT_UNIT, COLUMNS, STRICT)
JOINT_TOPIC = Flag("joint_topic", option_type(str | None, "MCAP topic of the joint states (default: by schema)."),
                   "read.joint_topic")
WRENCH_TOPIC = Flag("wrench_topic", option_type(str | None, "MCAP topic of the wrench (default: by schema)."),
                    "read.wrench_topic")
WRENCH_FILE = Flag("wrench_file", option_type(Path | None,
                                              "Separate wrench log (t, fx..mz); LOG is then the joint log."),
                   "read.wrench_file")
WRENCH_DELAY = Flag(
    "wrench_delay", option_type(str, "How late the wrench stream is stamped against the joints (s), for logs of "
                                "two streams (MCAP, bags, --wrench-file); auto: estimated from the robot's own "
                                "motion and corrected, every time on the joints' clock; 0: stamps as they are.",
                                metavar="SECONDS|auto"),
    "read.wrench_delay_s", _auto, _number_or_auto(float, "read.wrench_delay_s", "a lag in seconds"))
JOINT_DELAY = Flag("joint_delay", option_type(float, "How late the joint timestamps are against the wrench's (s)."),
                   "read.joint_delay_s")
DERIV_WINDOW = Flag(
    "deriv_window",
    option_type(str, "Savitzky-Golay window for dq/ddq from q (s); auto: the one that leaves the least residual "
                "on the log's motion.", metavar="SECONDS|auto"),
    "compensation.derivatives.window_s", _auto,
    _number_or_auto(float, "derivatives.window_s", "a window in seconds"))
DERIV_ORDER = Flag(
    "deriv_order", option_type(str, "Savitzky-Golay polynomial order; auto: tuned with the window.",
                               metavar="ORDER|auto"),
    "compensation.derivatives.order", _auto, _number_or_auto(int, "derivatives.order", "an integer order"))
CAUSAL = Flag("causal", Annotated[bool, typer.Option("--causal", help="Past samples only, as a monitor beside the "
                                                     "robot: one-sided derivatives, and each event's alarm time "
                                                     "t_alarm.")], "compensation.derivatives.causal")
BIAS = Flag("bias", option_type(Six | None, "Known sensor offset at the start (N, N·m); estimated when absent.",
                         metavar="FX FY FZ MX MY MZ"), "compensation.bias")
BIAS_WINDOW = Flag("bias_window", option_type(float, "Rest window at the start for the sensor bias (s)."),
                   "compensation.bias_window_s")
THREADS = Flag("threads", option_type(int, "Threads for the dynamics kernel."), "compensation.threads")
STAGES = Flag("stages", option_type(str, "Stages to subtract, comma-separated."), "compensation.stages", ",".join,
              lambda text: tuple(s.strip() for s in text.split(",") if s.strip()))

COMPENSATION_FLAGS = (BIAS_WINDOW, DERIV_WINDOW, DERIV_ORDER, CAUSAL, THREADS, BIAS)

# the options `locate`, `run` and `batch` share, in --help order
STAGE_FLAGS = (
    *READ_FLAGS,
    Flag("threshold", option_type(float | None, "Absolute on-level of |f| (N); default k_on x noise."),
         "detection.threshold_n"),
    Flag("threshold_off", option_type(float | None, "Absolute off-level of |f| (N)."), "detection.threshold_off_n"),
    Flag("k_on", option_type(float, "Automatic on-level in units of the force noise."), "detection.k_on"),
    Flag("k_off", option_type(float, "Automatic off-level in units of the force noise."), "detection.k_off"),
    Flag("moment_threshold", option_type(float | None, "Also trigger on |m| above this (N·m)."),
         "detection.moment_threshold_nm"),
    Flag("min_duration", option_type(float, "Least time above the on-level (s)."), "detection.min_duration_s"),
    Flag("merge_gap", option_type(float, "Events closer than this are merged (s)."), "detection.merge_gap_s"),
    Flag("quiet_window", option_type(float, "Contact-free window at the start for the noise (s)."),
         "detection.quiet_window_s"),
    Flag("noise", option_type(Six | None, "Known residual noise σ per axis (N, N·m).",
                              metavar="SFX SFY SFZ SMX SMY SMZ"),
         "detection.noise"),
    Flag("contact", option_type(str, "push: first entry along the force; pull: last exit."), "locate.contact"),
    Flag("plateau", option_type(float, "Samples with |f| >= plateau x peak form the wrench."), "locate.plateau"),
    Flag("min_force", option_type(float, "Below this force (N) no point is given."), "locate.min_force_n"),
    Flag("max_pitch", option_type(float, "Above this |pitch| (m) no point is given."), "locate.max_pitch_m"),
    Flag("miss_tolerance", option_type(float, "Largest line-to-surface distance (m) for a point."),
         "locate.miss_tolerance_m"),
    Flag("draws", option_type(int, "Monte Carlo draws for the uncertainty (0: skip)."), "locate.draws"),
    *COMPENSATION_FLAGS,
    Flag("bias_mode", option_type(str, "track: follow the sensor's drift, tell steps and payloads from contacts; "
                           "constant: the bias of the start throughout."), "baseline.mode"),
    Flag("max_contact", option_type(float, "A change lasting this long is a baseline shift or a payload, not a contact "
                             "(s)."), "baseline.max_contact_s"),
    Flag("payload_link", option_type(str | None, "The link a payload rides on (default: the last revolute joint's "
                              "child)."), "baseline.payload_link"),
    JOINT_TOPIC,
    WRENCH_TOPIC,
    JOINT_DELAY,
    WRENCH_DELAY,
)

# `locate` and `run` read one log, which may come as two files
LOG_FLAGS = (*STAGE_FLAGS, WRENCH_FILE)
# `compensate`: how the log is read and compensated, nothing of detection
COMPENSATE_FLAGS = (*READ_FLAGS, STAGES, *COMPENSATION_FLAGS, JOINT_TOPIC, WRENCH_TOPIC, JOINT_DELAY, WRENCH_DELAY,
                    WRENCH_FILE)


def _calibration() -> Any:
    from types import SimpleNamespace

    from ftcollide.stages.options import CalibrationOptions

    return SimpleNamespace(calibration=CalibrationOptions())


# `inspect`: how the log is read
INSPECT_FLAGS = (*READ_FLAGS, JOINT_TOPIC, WRENCH_TOPIC, JOINT_DELAY, WRENCH_DELAY, WRENCH_FILE)

# `calibrate`: how the logs are read, the derivative filter, the fit
CALIBRATE_FLAGS = (
    *READ_FLAGS, DERIV_WINDOW, DERIV_ORDER,
    Flag("regularization", option_type(float, "Ridge toward the nominal model (relative)."),
         "calibration.regularization",
         defaults=_calibration),
    Flag("outlier_k", option_type(float, "Reject samples beyond this many σ."), "calibration.outlier_k",
         defaults=_calibration),
    Flag("stride", option_type(int, "Use every k-th sample."), "calibration.stride", defaults=_calibration),
    Flag("cell", option_type(str, "Fit a cell term (cables, hoses: a wrench the pose sets) with the parameters: "
                             "auto keeps it where it takes a tenth of some axis's residual; on; off."),
         "calibration.cell", defaults=_calibration),
    Flag("cell_degree", option_type(int, "The cell term's degree in the joints' cosines and sines (1 or 2)."),
         "calibration.cell_degree", defaults=_calibration),
)

# fields the library names in its messages that are not among the flags above: the flags that set them
OTHER_FLAGS = {
    "sensor_pose": "--sensor-pose",
    "sensor_mount": "--sensor-mount",
    "sensor_sign": "--sensor-sign",
    "sensor_range": "--sensor-range",
    "truth": "--truth",
    "derivatives.window_s": "--deriv-window",
    "derivatives.order": "--deriv-order",
    "engine": "--engine",
    **{f"excitation.{field}": flag for field, flag in (
        ("duration_s", "--duration"), ("rate_hz", "--rate"), ("harmonics", "--harmonics"), ("base_hz", "--base-hz"),
        ("amplitude", "--amplitude"), ("candidates", "--candidates"), ("seed", "--seed"),
        ("max_speed_rad_s", "--max-speed"))},
    "scheduler": "--scheduler",
}
FIELD_FLAGS = {f.field: f.flag for f in COMPENSATE_FLAGS + LOG_FLAGS + CALIBRATE_FLAGS} | OTHER_FLAGS
_NAMED = re.compile(r"`([A-Za-z_][\w.]*)(?:=([^`]*))?`")


def for_command_line(message: str) -> str:
    """A library message with each option field it names (```detection.k_on```, ```read.angles='deg'```)
    written as the flag that sets it (``--k-on``, ``--angles deg``); fields without a flag stay as they are."""
    def flag(m: re.Match[str]) -> str:
        name = FIELD_FLAGS.get(m.group(1))
        if name is None:
            return m.group(0)
        value = m.group(2)
        if value is None:
            return name
        if value == "True":  # a switch: the flag alone
            return name
        if value.startswith("{"):  # a mapping of roles to columns: one flag per pair
            import ast

            pairs = ast.literal_eval(value)
            return " ".join(f"{name} {k}={v}" for k, v in pairs.items())
        return f"{name} {value.strip(chr(39) + chr(34))}"

    return _NAMED.sub(flag, message)


RANGE_FLAG = "--sensor-range"


def expand_short_range(args: list[str]) -> list[str]:
    """``--sensor-range F M`` (one force and one moment limit) written out as the six limits the flag takes;
    six numbers, or anything else, pass as they are (the flag's parser says what is wrong)."""
    out = list(args)
    k = 0
    while k < len(out):
        if out[k] == RANGE_FLAG:
            numbers = 0
            while numbers < 6 and k + 1 + numbers < len(out) and _is_number(out[k + 1 + numbers]):
                numbers += 1
            if numbers == 2:
                f, m = out[k + 1], out[k + 2]
                out[k + 1:k + 3] = [f, f, f, m, m, m]
        k += 1
    return out


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return not text.startswith("--")


def run_options(values: Mapping[str, Any] | None, flags: tuple[Flag, ...], **outputs: Any) -> RunOptions:
    """The `RunOptions` that the command line's ``values`` of ``flags`` make (flags not given and other
    fields: their defaults).

    ``outputs``: the fields of `RunOptions` itself that the command sets (``residual``, ``events_mcap``, …).
    """
    groups: dict[str, dict[str, Any]] = {}
    for f in flags:
        *path, leaf = f.field.split(".")
        groups.setdefault(".".join(path), {})[leaf] = f.parsed((values or {}).get(f.name, f.default))
    derivatives = DerivativeOptions(**groups.pop("compensation.derivatives", {}))
    kinds = {"read": ReadOptions, "detection": DetectionOptions, "locate": LocateOptions,
             "baseline": BaselineOptions}  # groups outside RunOptions (calibration) are the command's own
    made: dict[str, Any] = {k: kinds[k](**v) for k, v in groups.items() if k in kinds}
    made["compensation"] = CompensationOptions(derivatives=derivatives, **groups.get("compensation", {}))
    return RunOptions(**made, **outputs)


def with_flags(flags: tuple[Flag, ...]):
    """Give a command ``flags``; it receives their values as one dict named ``given`` (see `run_options`).

    Typer reads a command's options from its signature and annotations, so
    the wrapper presents the command's own parameters followed by the flags,
    each with the library's default.
    """
    def decorate(command):
        sig = signature(command, eval_str=True)  # annotations as objects: a given __signature__ is not evaluated
        own = [p for name, p in sig.parameters.items() if name != "given"]
        extra = [Parameter(f.name, Parameter.KEYWORD_ONLY, annotation=f.kind, default=f.default) for f in flags]

        @functools.wraps(command)
        def wrapper(**values):
            given = {f.name: values.pop(f.name) for f in flags}
            return command(**values, given=given)

        wrapper.__signature__ = sig.replace(parameters=[*own, *extra])
        annotations = {k: v for k, v in command.__annotations__.items() if k != "given"}
        wrapper.__annotations__ = annotations | {f.name: f.kind for f in flags}
        del wrapper.__wrapped__  # Typer must see the wrapper's signature, not the command's
        return wrapper

    return decorate
