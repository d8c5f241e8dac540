"""Options the commands share: the model and sensor mount, and the stage options of `locate`, `run`, `batch`."""

from __future__ import annotations

import functools
from inspect import Parameter, signature
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    from ftcollide.io.logs import StreamOptions
    from ftcollide.robot.model import RobotModel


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
DerivWindowOpt = Annotated[str, typer.Option(metavar="SECONDS|auto", help="Savitzky-Golay window for dq/ddq from "
                                             "q (s); auto: the one that leaves the least residual on the log's "
                                             "motion.")]
DerivOrderOpt = Annotated[str, typer.Option(metavar="ORDER|auto", help="Savitzky-Golay polynomial order; auto: "
                                            "tuned with the window.")]
StageColumnsOpt = Annotated[bool, typer.Option("--stage-columns", help="Also write each stage's prediction "
                                               "(gravity_fx … inertia_mz) to the residual table, for diagnosis.")]
CausalOpt = Annotated[bool, typer.Option("--causal", help="Past samples only, as a monitor beside the robot: "
                                         "one-sided derivatives, and each event's alarm time t_alarm.")]
ThreadsOpt = Annotated[int, typer.Option(help="Threads for the dynamics kernel.")]
BiasOpt = Annotated[
    tuple[float, float, float, float, float, float] | None,
    typer.Option(metavar="FX FY FZ MX MY MZ", help="Known sensor offset at the start (N, N·m); estimated when "
                 "absent."),
]


BiasModeOpt = Annotated[str, typer.Option(help="track: follow the sensor's drift, tell steps and payloads from "
                                          "contacts; constant: the bias of the start throughout.")]
MaxContactOpt = Annotated[float, typer.Option(help="A change lasting this long is a baseline shift or a payload, "
                                              "not a contact (s).")]
PayloadLinkOpt = Annotated[str | None, typer.Option(help="The link a payload rides on (default: the last "
                                                    "revolute joint's child).")]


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
    ("deriv_window", DerivWindowOpt, "auto"),
    ("deriv_order", DerivOrderOpt, "auto"),
    ("causal", CausalOpt, False),
    ("threads", ThreadsOpt, 1),
    ("bias", BiasOpt, None),
    ("bias_mode", BiasModeOpt, "track"),
    ("max_contact", MaxContactOpt, 10.0),
    ("payload_link", PayloadLinkOpt, None),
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
        from ftcollide.stages.compensate import CompensationOptions
        from ftcollide.stages.detect import DetectionOptions
        from ftcollide.stages.locate import LocateOptions

        return (
            CompensationOptions(bias=self.bias, bias_window_s=self.bias_window, threads=self.threads,
                                derivatives=derivative_options(self.deriv_window, self.deriv_order, self.causal)),
            DetectionOptions(threshold_n=self.threshold, threshold_off_n=self.threshold_off, k_on=self.k_on,
                             k_off=self.k_off, moment_threshold_nm=self.moment_threshold,
                             min_duration_s=self.min_duration, merge_gap_s=self.merge_gap,
                             quiet_window_s=self.quiet_window, noise=self.noise),
            LocateOptions(contact=self.contact, plateau=self.plateau, min_force_n=self.min_force,
                          max_pitch_m=self.max_pitch, miss_tolerance_m=self.miss_tolerance, draws=self.draws),
        )

    def baseline(self):
        """The `BaselineOptions` of these options."""
        from ftcollide.stages.baseline import BaselineOptions

        return BaselineOptions(mode=self.bias_mode, max_contact_s=self.max_contact, payload_link=self.payload_link)

    def streams(self, wrench_file: Path | None = None) -> StreamOptions:
        from ftcollide.io.logs import StreamOptions

        return StreamOptions(self.joint_topic, self.wrench_topic, self.joint_delay, wrench_file)


def derivative_options(window: str, order: str = "auto", causal: bool = False):
    """`DerivativeOptions` from ``--deriv-window``, ``--deriv-order`` (a number or ``auto``) and ``--causal``."""
    from ftcollide.errors import InputError
    from ftcollide.stages.derivatives import DerivativeOptions

    def parse(name: str, text: str, kind, expected: str):
        if str(text).strip().lower() == "auto":
            return None
        try:
            return kind(text)
        except ValueError:
            raise InputError(name, "", f"{expected} or auto, got {text!r}") from None

    return DerivativeOptions(parse("--deriv-window", window, float, "a window in seconds"),
                             parse("--deriv-order", order, int, "an integer order"), causal)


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


def robot_from_options(model: Path, sensor_pose=None, sensor_mount=None, sensor_sign=None) -> RobotModel:
    """The model with the sensor options applied; says so on stderr when nothing states the sensor mount."""
    from ftcollide.robot.load import load_model

    from .app import warn_later

    robot = load_model(model, sensor_pose=sensor_pose, sensor_mount=sensor_mount, sensor_sign=sensor_sign)
    if robot.mount_warning():
        warn_later(robot.mount_warning())
    return robot
