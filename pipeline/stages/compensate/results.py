"""What compensation yields and measures: each piece of the stream, the stages' statistics, the run's result."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from ...base.contract import WRENCH_COLUMNS


class CompensatedPiece(NamedTuple):
    """One piece of a log, compensated: what `CompensationStream` yields.

    Arrays are axis-major: ``t`` (N,) s; ``q``, ``dq``, ``ddq`` (n, N) rad,
    rad/s, rad/s²; ``residual`` (6, N), the estimated external wrench in S
    (contract sign, N and N·m); ``parts`` maps each subtracted stage to its
    prediction, (6, N), or (6, 1) for the constant bias. ``t_ns``: the samples'
    exact stamps in integer ns, for a recording that has them (MCAP, bag; less
    any lag applied), else None.
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    residual: np.ndarray
    parts: dict[str, np.ndarray]
    t_ns: np.ndarray | None = None


@dataclass
class StageStats:
    """Running RMS and peak of |residual| per axis after each stage (folded in by `sums.subtract_stages`)."""

    names: tuple[str, ...]
    count: int = 0
    sumsq: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    peak: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))

    def __post_init__(self) -> None:
        self.sumsq = np.zeros((len(self.names), 6))
        self.peak = np.zeros((len(self.names), 6))

    @property
    def rms(self) -> np.ndarray:
        return np.sqrt(self.sumsq / max(self.count, 1))

    def as_dict(self) -> dict:
        return {name: {"rms": dict(zip(WRENCH_COLUMNS, map(float, self.rms[k]), strict=True)),
                       "peak": dict(zip(WRENCH_COLUMNS, map(float, self.peak[k]), strict=True))}
                for k, name in enumerate(self.names)}


@dataclass
class Timings:
    """Where a compensation run's time went (s), per stage; threads that overlap are timed on their own.

    ``read`` and ``write`` are the reader and writer threads' CPU time (decoding
    and checking the log; encoding the table); ``read_wait`` and ``write_wait``
    the main thread's time spent waiting for them. The rest are wall times:
    ``tuning`` (opening the log, choosing the derivative filter), ``bias`` (the
    rest window), ``derivatives`` (on their own thread, a piece ahead),
    ``dynamics`` (the kernel), ``residual`` (stages subtracted, statistics,
    the sensor-offset fit), ``table`` (the output's columns); ``wall`` is the
    whole run.
    """

    wall: float = 0.0
    tuning: float = 0.0
    bias: float = 0.0
    read: float = 0.0
    read_wait: float = 0.0
    derivatives: float = 0.0
    dynamics: float = 0.0
    residual: float = 0.0
    table: float = 0.0
    write: float = 0.0
    write_wait: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


@dataclass
class CompensationResult:
    """What a compensation run measured (the table itself went to the output file)."""

    samples: int
    t_start: float
    t_end: float
    bias: np.ndarray
    bias_source: str
    derivatives_estimated: bool
    stats: StageStats
    warnings: list[str]
    notes: list[str] = field(default_factory=list)  # how the log was read: columns by alias, rows skipped
    columns: dict[str, str] = field(default_factory=dict)  # role -> column, where a column's name is not canonical
    saturation: list[tuple[int, float, float]] = field(default_factory=list)  # (axis, t0, t1) at the range
    delay: dict[str, Any] = field(default_factory=dict)  # the wrench stream's lag behind the joints (s), and its source
    derivatives: dict[str, Any] = field(default_factory=dict)  # the filter used and how it was chosen (`Tuning`)
    timings: Timings = field(default_factory=Timings)
    residual: dict[str, np.ndarray] | None = None  # kept only when asked (small logs)
    sensor_offset: dict[str, Any] | None = None  # what the moment residual says of the sensor's origin (`OffsetFit`)
    axis_scale: list[float | None] | None = None  # per axis, how the reading follows the model (`ScaleFit`)
    reading_step: list[float] | None = None  # per axis, the reading's quantization step (0: none seen)
    model_checks: list[str] = field(default_factory=list)  # the warnings (among ``warnings``) of the sensor's
    # origin, its axes' scales and the pose, which hold for a model that fits the arm

    @property
    def duration_s(self) -> float:
        return self.t_end - self.t_start
