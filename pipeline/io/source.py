"""One input, opened once, its kind decided once: a recording to compensate, or a residual table.

`open_input` takes what a user hands over: a path (a CSV or Parquet log, possibly gzip-compressed; an
MCAP recording; a bag; a joint log with ``read.wrench_file``), a pandas DataFrame, or a mapping of column
names to arrays. It opens it once and decides once, from what it holds, whether it is a **recording** (the
sensor's reading, to compensate) or a **residual** table of `collide compensate` (the robot's own wrench
taken off already, to locate). Every reader of the `Input` reuses what was opened here: a table's header,
its Parquet metadata, the residual's bias and derivative record are read once, whatever asks for them.

The kinds are a table (`OPENERS`): a path's kind picks its opener, and a source that is not a path is
data in memory. A new kind of log is one more row there, and the stream does not change.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ..base.errors import InputError
from ..robot.model import RobotModel
from .logs import DEFAULT_CHUNK_ROWS, LogChunk, LogReader, joined, log_kind
from .options import ReadOptions
from .residual import ResidualInfo, has_stage_columns, residual_info
from .tables import MemoryTable, TableFile

Kind = Literal["recording", "residual"]


@dataclass
class Input:
    """An input opened once (`open_input`).

    Attributes:
        name: how messages name it (its path, or ``the DataFrame given``).
        kind: ``"recording"`` (a sensor's reading) or ``"residual"`` (a residual table of `collide compensate`).
        path: the file, or None for data in memory.
        table: the CSV, Parquet or in-memory table, opened (None for recordings of two streams: MCAP, bags,
            split files, which their reader opens).
        residual: what a residual table says of itself (its bias, derivatives, model and frame), or None.
        names: the table's column names (empty for recordings of two streams).
    """

    name: str
    kind: Kind
    path: Path | None
    table: TableFile | MemoryTable | None = None
    residual: ResidualInfo | None = None
    names: list[str] = field(default_factory=list)
    _handed: bool = False  # the opened table went to a reader already

    def reader(self, model: RobotModel, read: ReadOptions | None = None,
               chunk_rows: int = DEFAULT_CHUNK_ROWS) -> LogReader:
        """A reader of the input from its start (not opened yet). The table opened here goes to the first
        reader; a second pass over a file (the bias window read again, a log read again on a corrected
        clock) gets its own handle on it, since two readers may run at once on two threads."""
        if self.table is None:
            assert self.path is not None, "an input is a table or a file"
            return LogReader(self.path, model, read, chunk_rows)
        table = self.table
        if self._handed and isinstance(table, TableFile):
            table = TableFile(table.path)
        self._handed = True
        return LogReader(table, model, read, chunk_rows)

    def read_all(self, model: RobotModel, read: ReadOptions | None = None) -> LogChunk:
        """The whole input in one chunk (for small logs: calibration, tests)."""
        with self.reader(model, read) as reader:
            return joined(list(reader))

    def refuse_residual(self) -> None:
        """Refuse to compensate (or calibrate on) a residual table: its wrench is the robot's own wrench taken off
        already, and taking it off again gave the demo's residual table half its events and 130 mm errors.

        Raises:
            InputError: the input is a residual table.
        """
        if self.kind == "residual":
            raise InputError(self.name, "columns bias_fx …", "a raw log (the sensor's reading); this is a residual "
                             "table of collide compensate, the robot's own wrench taken off already: locate its "
                             "events with `collide locate`, or give the log it was made from")


Source = str | Path | Input | Any  # a path, an opened input, a DataFrame or a mapping of columns


def _table(table: TableFile | MemoryTable, path: Path | None) -> Input:
    """A CSV, Parquet or in-memory table: a residual table when it has stage columns (``bias_fx`` …)."""
    names = list(table.names)
    if has_stage_columns(names):
        return Input(table.source, "residual", path, table, residual_info(table), names)
    return Input(table.source, "recording", path, table, None, names)


def _csv_or_parquet(path: Path, read: ReadOptions) -> Input:
    if read.wrench_file is not None:  # two files: the reader joins them
        return Input(str(path), "recording", path)
    if path.stat().st_size == 0:
        raise InputError(path, "", "a log with a header and data rows; the file is empty")
    return _table(TableFile(path), path)


def _recording(path: Path, read: ReadOptions) -> Input:
    """MCAP recordings and bags: always a sensor's reading (a residual table is a table)."""
    return Input(str(path), "recording", path)


# a path's kind (`ftcollide.io.logs.log_kind`) -> how it is opened
OPENERS: dict[str, Callable[[Path, ReadOptions], Input]] = {
    "csv": _csv_or_parquet,
    "parquet": _csv_or_parquet,
    "mcap": _recording,
    "bag": _recording,
}


def open_input(source: Source, read: ReadOptions | None = None, name: str | None = None) -> Input:
    """The input ``source``, opened once, its kind decided (see the module docstring).

    Args:
        source: a path, an `Input` (returned as it is), a pandas DataFrame or a mapping of column names to 1-D
            arrays (``t``, ``q1``…, ``fx``…; the columns a CSV log would have).
        read: how it is read; ``read.wrench_file`` makes a path the joint log of two files.
        name: how messages name data in memory (default: ``the DataFrame given``, ``the columns given``).

    Raises:
        InputError: no such file, a name of no log kind, an empty file, a table that cannot be read, data in
            memory that is not columns of numbers.
    """
    if isinstance(source, Input):
        return source
    read = read if read is not None else ReadOptions()
    if isinstance(source, str | Path):
        path = Path(source)
        return OPENERS[log_kind(path)](path, read)
    if read.wrench_file is not None:
        raise InputError(name or "the table given", "", "a joint log file with `read.wrench_file`; data in memory "
                         "holds the wrench beside the joints (t, q1…, fx…mz)")
    if isinstance(source, Mapping):
        label = name or "the columns given"
    elif hasattr(source, "columns"):
        label = name or "the DataFrame given"
    else:
        label = name or "the log given"
    return _table(MemoryTable(source, label), None)


def is_input(source: object) -> bool:
    """Whether ``source`` is something `open_input` takes (a path, an `Input`, a DataFrame, a mapping of
    columns) rather than chunks of a stream."""
    return isinstance(source, str | Path | Input | Mapping) or hasattr(source, "columns")
