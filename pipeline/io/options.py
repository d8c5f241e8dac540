"""How a log is read (`ReadOptions`), and the units it may come in. Light: the command line reads its
flags' defaults here when it starts."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from ..base.errors import OptionError, check_number

ANGLE_UNITS = ("rad", "deg")
TIME_UNITS = {"s": 1, "ms": 10**3, "us": 10**6, "ns": 10**9}  # unit: its count in a second
FORCE_UNITS = {"N": 1.0, "mN": 1e-3, "kN": 1e3}  # unit: newtons in one
MOMENT_UNITS = {"Nm": 1.0, "Nmm": 1e-3, "mNm": 1e-3}  # unit: newton-metres in one


@dataclass(frozen=True)
class ReadOptions:
    """How a log is read: the unit of its joint columns, and where joints and wrench come from when they are
    separate streams.

    Attributes:
        angles: unit of the joint columns, ``"rad"`` or ``"deg"`` (converted to rad).
        joint_topic, wrench_topic: MCAP topics (found by schema name when None).
        joint_delay_s: how late the joint timestamps are against the wrench's (s): the joints are moved onto
            the wrench's clock.
        wrench_delay_s: how late the wrench stream's stamps are against the joints' (s), for logs of two
            streams (MCAP, bags, split files): the wrench is moved onto the joints' clock, every output
            time with it. None: estimated from the robot's own motion (`ftcollide.stages.compensate.delay`).
        wrench_file: a separate wrench log (t, fx..mz); the log given is then the joint log
            (t, q.., optionally dq..), at its own rate.
        time_unit: the unit of a table's time column, ``s``, ``ms``, ``us`` or ``ns`` (integer stamps
            are divided exactly, not through a float of the stamp).
        force_unit, moment_unit: the wrench's units, ``N``, ``mN`` or ``kN`` and ``Nm``, ``Nmm`` or
            ``mNm`` (converted to N and N·m).
        strict: refuse a table with a row that has a missing or non-finite value, or repeats the time of the
            row before it, or a recording with a message repeating the stamp before it on its topic (by
            default such rows and messages are dropped, counted and said).
        columns: ``(role, column)`` pairs (or a mapping) naming the columns of a table for roles
            (``t``, ``q1``…, ``dq1``…, ``ddq1``…, ``fx``…``mz``) where the names are a logger's own
            (`ftcollide.io.columns`).
    """

    angles: str = "rad"
    joint_topic: str | None = None
    wrench_topic: str | None = None
    joint_delay_s: float = 0.0
    wrench_delay_s: float | None = None
    wrench_file: str | Path | None = None
    time_unit: str = "s"
    force_unit: str = "N"
    moment_unit: str = "Nm"
    columns: tuple[tuple[str, str], ...] = ()
    strict: bool = False

    def __post_init__(self) -> None:
        if self.angles not in ANGLE_UNITS:
            raise OptionError("read.angles", f"'rad' or 'deg', got {self.angles!r}")
        if self.time_unit not in TIME_UNITS:
            raise OptionError("read.time_unit", f"one of {', '.join(TIME_UNITS)}, got {self.time_unit!r}")
        if self.force_unit not in FORCE_UNITS:
            raise OptionError("read.force_unit", f"one of {', '.join(FORCE_UNITS)}, got {self.force_unit!r}")
        if self.moment_unit not in MOMENT_UNITS:
            raise OptionError("read.moment_unit", f"one of {', '.join(MOMENT_UNITS)}, got {self.moment_unit!r}")
        check_number("read.joint_delay_s", self.joint_delay_s, -60.0, 60.0, what="s")
        if self.wrench_delay_s is not None:
            check_number("read.wrench_delay_s", self.wrench_delay_s, -60.0, 60.0, what="s")
        pairs = self.columns.items() if isinstance(self.columns, Mapping) else self.columns
        try:
            pairs = tuple((str(role), str(column)) for role, column in pairs)
        except (TypeError, ValueError):
            raise OptionError("read.columns", "role=column pairs, e.g. {'t': 'stamp'}") from None
        object.__setattr__(self, "columns", pairs)  # a mapping given is kept as pairs: the options stay hashable
