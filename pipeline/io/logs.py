"""Reading canonical logs (CSV or Parquet) in chunks, validated against the data contract.

A log has one row per sample: ``t`` (s, strictly increasing), ``q1…qN``
(rad, or ``q_<joint name>``), optionally ``dq…`` and ``ddq…``, and the
wrench ``fx fy fz mx my mz`` (N, N·m, in S). `LogReader` is a context
manager that streams `LogChunk`s; every defect is an `InputError` naming
the file, the row (CSV: its line number) and what was expected.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..base.errors import InputError, check_input_file, option
from ..robot.model import RobotModel
from .columns import ColumnMap, resolve_columns
from .options import FORCE_UNITS, MOMENT_UNITS, TIME_UNITS, ReadOptions  # noqa: F401  (ReadOptions: re-exported)
from .tables import MemoryTable, TableFile

if TYPE_CHECKING:
    from .bags import BagStream
    from .mcap import McapStream

WRENCH_COLUMNS = ("fx", "fy", "fz", "mx", "my", "mz")
DEFAULT_CHUNK_ROWS = 1 << 17
# bytes a sample takes at least, to guess a log's length from its size: a CSV row (six joints: 290 in the sample
# log, 100 with fewer digits), the two messages of a sample in an MCAP file or a bag (60 in the zstd sample)
BYTES_PER_ROW = {"csv": 100, "messages": 40}
# A revolute joint may overshoot its limits by this much (rad) before the log is refused.
LIMIT_SLACK = 0.1
ABSURD = 1e9  # no joint (rad, m) or sensor (N, N·m) reads a value this large: damaged data, like a NaN
# joints read as degrees that never leave ±0.05 rad (±2.9°) while they move (by more than 1 mrad) were radians
DEGREES_TWICE_RAD = 0.05
DEGREES_MOVING_RAD = 1e-3


@dataclass(frozen=True)
class LogChunk:
    """Consecutive samples of a log, axis-major: ``q`` is (n, N), ``wrench`` (6, N).

    Axis-major is how the columns arrive and what the kernels read, so no
    transposes happen on the hot path. ``first_row`` is the 0-based index of
    the first sample in the log.
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray | None
    ddq: np.ndarray | None
    wrench: np.ndarray
    first_row: int

    def __len__(self) -> int:
        return self.t.shape[0]




STAMP_KEY = "\0stamp_ns"  # an aligned batch's exact stamps (no file column can be named so)


class Stamps:
    """The exact stamps (integer ns) of the samples a reader has handed on, in order, until taken.

    A recording's stamps (MCAP, bag) are exact integers; seconds in float64 are
    not (at epoch times, to a few hundred ns). The reader puts each chunk's
    stamps here as it validates it; whoever consumes the samples in the same
    order takes as many (`take`). Thread-safe for one putter and one taker.
    """

    def __init__(self) -> None:
        from collections import deque

        self._parts: deque[np.ndarray] = deque()
        self.seen = False  # whether any stamps were put: the source has exact stamps

    def put(self, stamps: np.ndarray) -> None:
        self.seen = True
        self._parts.append(np.asarray(stamps, dtype=np.int64))

    def take(self, n: int) -> np.ndarray | None:
        """The next ``n`` stamps (None when the source gives none)."""
        if not self.seen:
            return None
        out, got = [], 0
        while got < n:
            part = self._parts.popleft()
            if part.size > n - got:
                self._parts.appendleft(part[n - got:])
                part = part[:n - got]
            out.append(part)
            got += part.size
        return out[0] if len(out) == 1 else np.concatenate(out) if out else np.zeros(0, np.int64)


LOG_SUFFIXES = {".csv": "csv", ".gz": "csv", ".parquet": "parquet", ".pq": "parquet", ".mcap": "mcap"}


def log_kind(path: Path) -> str:
    """What kind of log a path names: ``csv`` (``.csv``, ``.csv.gz``), ``parquet``, ``mcap`` or ``bag`` (a
    rosbag2 folder, ``.db3``, a ROS 1 ``.bag``).

    Raises:
        InputError: no such file, a folder of other files, or a name of no log kind.
    """
    from .bags import is_bag

    source = str(path)
    if not path.exists():
        if path.is_symlink():
            raise InputError(source, "", "a log file; this is a symbolic link that loops or leads nowhere")
        raise InputError(source, "", "a log file; there is none by that name (not found)")
    if is_bag(path):
        return "bag"
    if path.is_dir():
        raise InputError(source, "", "a log file, or a rosbag2 folder (with its metadata.yaml), not a folder of "
                         "other files")
    suffix = path.suffix.lower()
    kind = LOG_SUFFIXES.get(suffix)
    if kind is None or (suffix == ".gz" and not path.name.lower().endswith(".csv.gz")):
        raise InputError(source, "", "a log ending in .csv, .parquet, .mcap, .db3 or .bag, or a rosbag2 folder (a "
                         "CSV may be gzip-compressed: .csv.gz)")
    return kind


class LogReader:
    """Stream a canonical CSV or Parquet log in validated chunks.

    Args:
        path: the log (CSV, Parquet, MCAP, a bag), or a table opened already (`TableFile`, `MemoryTable`:
            `ftcollide.io.source.open_input` opens an input once and hands it on).
        model: the robot, for the joint count, names and limits.
        read: the joint columns' unit, and separate streams (`ReadOptions`).
        chunk_rows: samples per chunk.

    Raises:
        InputError: on opening (missing file, unknown format, bad header) or
            while iterating (NaN, time not increasing, angles out of range).
    """

    def __init__(
        self,
        path: str | Path | TableFile | MemoryTable,
        model: RobotModel,
        read: ReadOptions | None = None,
        chunk_rows: int = DEFAULT_CHUNK_ROWS,
    ) -> None:
        self.read = read if read is not None else ReadOptions()
        self._given: TableFile | MemoryTable | None = None  # a table opened already (`ftcollide.io.source`)
        if isinstance(path, TableFile | MemoryTable):
            self._given = path
            self.path = Path(path.source) if path.path is None else path.path
            self.source = path.source
        else:
            self.path = Path(path)
            self.source = str(self.path)
        self.mcap_log: SplitStream | McapStream | BagStream | None = None
        self.model = model
        self.angle_scale = math.pi / 180.0 if self.read.angles == "deg" else 1.0
        f, m = FORCE_UNITS[self.read.force_unit], MOMENT_UNITS[self.read.moment_unit]
        self.wrench_scale = None if f == m == 1.0 else np.array([f, f, f, m, m, m])[:, None]
        self.angles = self.read.angles
        self.chunk_rows = int(chunk_rows)
        self.stamps = Stamps()  # the exact stamps of the samples handed on, for sources that have them
        self.kind = self._given.kind if self._given is not None else log_kind(self.path)
        self.columns: ColumnMap | None = None
        self.table: TableFile | MemoryTable | None = None
        self._last_t: float | None = None
        self._last_row: np.ndarray | None = None  # the last kept sample's values, to tell an exact repeat
        self._rows = 0  # samples kept so far
        self._read = 0  # data rows read so far (kept or dropped)
        self.drops: dict[str, list] = {}  # why rows were dropped: kind -> [count, first place, what]
        self._q_top = 0.0  # the largest |q| of a revolute joint read (rad, converted), and its range
        self._q_low: np.ndarray | None = None
        self._q_high: np.ndarray | None = None

    # -- context manager ------------------------------------------------
    def __enter__(self) -> LogReader:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def open(self) -> None:
        if self._given is None and self.path.is_file() and self.path.stat().st_size == 0:
            raise InputError(self.source, "", "a log with a header and data rows; the file is empty")
        if self.kind in ("mcap", "bag") or self.read.wrench_file is not None:
            from .mcap import McapStream

            o = self.read
            if o.wrench_file is not None and self.kind in ("mcap", "bag"):
                raise InputError(self.source, "", f"a CSV or Parquet joint log with {option('read.wrench_file')}; an "
                                 "MCAP recording carries both streams: give it alone (choose topics with "
                                 f"{option('read.joint_topic')} and {option('read.wrench_topic')})")
            if o.wrench_file is not None:  # both files streamed in chunks
                self.mcap_log = SplitStream(self.path, Path(o.wrench_file), self.model, self._joint_shift,
                                            self.chunk_rows, given=self.given_columns)
            elif self.kind == "bag":
                from .bags import BagStream

                self.mcap_log = BagStream(self.path, self.model, o.joint_topic, o.wrench_topic, self._joint_shift)
            else:  # streamed: one group of chunks at a time
                self.mcap_log = McapStream(self.path, self.model, o.joint_topic, o.wrench_topic, self._joint_shift)
            self.mcap_log.strict = bool(o.strict)
            self._pieces = iter(self.mcap_log)
            self._first_piece = next(self._pieces, None)  # its velocities decide the columns
            if self._first_piece is None:
                raise InputError(self.source, "", "wrench samples within the joint stream's time span "
                                 "(the two streams do not overlap in time)")
            n = self.model.n_coordinates
            names = ["t", *(f"q{k + 1}" for k in range(n))]
            if self._first_piece[2] is not None:
                names += [f"dq{k + 1}" for k in range(n)]
            self.columns = resolve_columns([*names, *WRENCH_COLUMNS], self.model, self.source)
            return
        self.table = self._given if self._given is not None else TableFile(self.path)
        self.columns = resolve_columns(self.table.names, self.model, self.source, self.given_columns,
                                       from_file=self.file_roles)
        self.table.time_column = self.columns.t
        self.table.time_divisor = TIME_UNITS[self.read.time_unit]
        self.table.nulls_as_nan = not self.read.strict  # dropped by `_kept`, counted and said

    @property
    def _joint_shift(self) -> float:
        """How far the joints' stamps are moved back to meet the wrench's: the joint delay, less the wrench's
        (the wrench's lag moves the joints forward onto its stamps, then every time back, `_aligned_batches`)."""
        return self.read.joint_delay_s - (self.read.wrench_delay_s or 0.0)

    @property
    def given_columns(self) -> dict[str, str]:
        """The columns named for roles: the model file's ``[columns]``, then ``read.columns`` over them."""
        return dict(self.model.columns) | dict(self.read.columns)

    @property
    def file_roles(self) -> frozenset[str]:
        """The roles whose column the model file's ``[columns]`` table names (not overridden by ``read.columns``)."""
        return frozenset(r for r, _c in self.model.columns) - {r for r, _c in self.read.columns}

    @property
    def notes(self) -> list[str]:
        """What reading the log took that the user should know: columns read by alias, rows skipped."""
        notes = list(self.table.notes) if self.table is not None else []
        mapping = self.columns.note() if self.columns is not None else None
        return notes + ([f"{self.source}: {mapping}"] if mapping else [])

    def close(self) -> None:
        self.table = None
        if self.mcap_log is not None and hasattr(self.mcap_log, "close"):
            self.mcap_log.close()

    @property
    def n_rows(self) -> int | None:
        """Number of samples when the format says so up front (Parquet, split files), else None."""
        if self.mcap_log is not None:
            return int(self.mcap_log.t.size) if hasattr(self.mcap_log, "t") else None
        return self.table.rows if self.table is not None else None

    def size_hint(self) -> int:
        """About how many samples the log holds, once open: `n_rows` where the format says so, else from its
        bytes on disk (`BYTES_PER_ROW`: rather too many than too few)."""
        rows = self.n_rows
        if rows is not None:
            return rows
        files = [self.path] + ([Path(self.read.wrench_file)] if self.read.wrench_file is not None else [])
        size = 0
        for f in files:
            inside = f.rglob("*") if f.is_dir() else [f]  # a rosbag2 folder: its files
            size += sum(x.stat().st_size for x in inside if x.is_file())
        return size // BYTES_PER_ROW["csv" if self.kind == "csv" else "messages"]

    def place(self, row: int) -> str:
        """Where 0-based data row ``row`` is, as the user would look it up."""
        if self.mcap_log is not None:
            return f"aligned sample {row + 1}"
        assert self.table is not None, "the reader is open"
        return self.table.place(row)

    # -- iteration --------------------------------------------------------
    def _chunks(self) -> Iterator[dict[str, np.ndarray]]:
        if self.mcap_log is not None:
            yield from self._aligned_batches()
            return
        assert self.table is not None and self.columns is not None, "the reader is open"
        yield from self.table.chunks(self.columns.all, self.chunk_rows)

    def _aligned_batches(self) -> Iterator[dict[str, np.ndarray]]:
        """Record batches of ``chunk_rows`` from the aligned pieces of an MCAP stream or split files."""
        n = self.model.n_coordinates
        assert self._first_piece is not None, "the stream is open"
        with_dq = self._first_piece[2] is not None
        shift = self.read.wrench_delay_s or 0.0  # every time onto the joints' clock
        held: list[dict[str, np.ndarray]] = []
        count = 0
        pieces = [self._first_piece]
        self._first_piece = None
        shift_ns = int(round(shift * 1e9))
        for piece in _chain(pieces, self._pieces):
            t, q, dq, w, stamps_ns = piece
            if with_dq and dq is None:
                raise InputError(self.source, f"near t = {t[0]:.9f} s",
                                 "velocities in every JointState message, as in the first ones")
            cols = {"t": t - shift} | {f"q{k + 1}": q[k] for k in range(n)}
            if stamps_ns is not None:
                cols[STAMP_KEY] = stamps_ns - shift_ns
            if with_dq:
                cols |= {f"dq{k + 1}": dq[k] for k in range(n)}
            cols |= {c: w[i] for i, c in enumerate(WRENCH_COLUMNS)}
            held.append(cols)
            count += t.size
            while count >= self.chunk_rows:
                joined = {k: np.concatenate([h[k] for h in held]) for k in held[0]}
                yield {k: v[:self.chunk_rows] for k, v in joined.items()}
                rest = {k: v[self.chunk_rows:] for k, v in joined.items()}
                count -= self.chunk_rows
                held = [rest] if count else []
        if held:
            yield {k: np.concatenate([h[k] for h in held]) for k in held[0]}

    def __iter__(self) -> Iterator[LogChunk]:
        if self.columns is None:
            self.open()
        cm = self.columns
        assert cm is not None, "the reader is open"
        empty = True
        for cols in self._chunks():
            if cols[cm.t].size == 0:
                continue
            empty = False
            chunk = self._validate(cols, cm)
            self._refuse_repeated_times()
            if chunk is None:
                continue
            self._rows += len(chunk)
            yield chunk
        if empty:
            raise InputError(self.source, "", "at least one data row after the header")

    def _refuse_repeated_times(self) -> None:
        """Refuse a log where most rows repeat the time of the row before: not a few duplicated samples to drop
        but a time column that does not increase (every value equal, or a unit far coarser than the samples).

        Raises:
            InputError: more than half of the rows read so far repeat the time before them, naming the first.
        """
        repeats = [self.drops[k] for k in ("exact", "time") if k in self.drops]
        count = sum(r[0] for r in repeats)
        if count * 2 <= self._read or count < 2:
            return
        assert self.columns is not None, "the reader is open"
        place = min((r[1] for r in repeats), key=lambda p: int(p.split()[-1]))
        raise InputError(self.source, f"{place} column {self.columns.t}",
                         f"time increasing from row to row; {count:,} of the {self._read:,} rows read repeat the time "
                         "of the row before them (a time column that does not change, or in a unit far coarser "
                         f"than the samples: {option('read.time_unit')})")

    def _drop(self, kind: str, rows: np.ndarray, first: int, what: str) -> None:
        """Count rows dropped for ``kind``; the first one's place is kept for the warning."""
        entry = self.drops.setdefault(kind, [0, self.place(first + int(rows[0])), what])
        entry[0] += int(rows.size)

    def _kept(self, cols: dict[str, np.ndarray], cm: ColumnMap, first: int) -> np.ndarray | None:
        """The rows to keep (None: all): a row with a value that is not finite, or repeating the time of the
        row before it, is dropped and counted; with ``read.strict`` it is refused."""
        names = cm.all
        finite = np.ones(cols[cm.t].size, dtype=bool)
        for name in names:
            x = cols[name]
            bad = ~np.isfinite(x) if name == cm.t else ~(np.abs(x) <= ABSURD)  # NaN compares False: bad too
            if bad.any():
                if self.read.strict or name == cm.t:
                    r = int(np.argmax(bad))
                    raise InputError(self.source, f"{self.place(first + r)} column {name}",
                                     f"a finite number{'' if name == cm.t else f' of at most {ABSURD:g} in size'}, "
                                     f"got {cols[name][r]}")
                newly = bad & finite  # a row blank in several columns is counted once, at the first
                if newly.any():
                    self._drop("value", np.flatnonzero(newly), first, f"column {name}")
                finite &= ~bad
        rows = np.flatnonzero(finite)
        t = cols[cm.t][rows]
        previous = np.r_[self._last_t if self._last_t is not None else -np.inf, t[:-1]]
        repeat = t == previous
        if repeat.any():
            k = int(np.argmax(repeat))
            if self.read.strict:
                r = int(rows[k])
                raise InputError(self.source, f"{self.place(first + r)} column {cm.t}",
                                 f"time strictly increasing, got a duplicate ({float(t[k])!r} after "
                                 f"{float(previous[k])!r})")
            values = np.stack([cols[n][rows] for n in names], axis=1)
            before = np.vstack([self._last_row if self._last_row is not None else np.full(len(names), np.nan),
                                values[:-1]])
            exact = repeat & np.all(values == before, axis=1)
            if exact.any():
                self._drop("exact", rows[exact], first, "")
            if (repeat & ~exact).any():
                self._drop("time", rows[repeat & ~exact], first, "")
            finite[rows[repeat]] = False
        if finite.all():
            return None
        return finite

    def angles_warning(self) -> str | None:
        """A warning when the joint columns read as degrees stay within ±`DEGREES_TWICE_RAD` of zero while the
        joints move: radians converted as degrees (a log whose joints turn by tenths of a radian then reads as
        hundredths), which leaves the model a robot that barely moves. None otherwise."""
        if self.angles != "deg" or self._q_low is None or self._q_high is None:
            return None
        moving = float(np.max(self._q_high - self._q_low)) > DEGREES_MOVING_RAD
        if not moving or self._q_top > DEGREES_TWICE_RAD:
            return None
        return (f"{self.source}: with {option('read.angles', 'deg')} every joint stays within "
                f"±{self._q_top:.3g} rad ({math.degrees(self._q_top):.2g}°) over the log while they move: the columns "
                "look like radians already; without the option they are read as radians")

    def dropped_warning(self) -> str | None:
        """The warning for rows dropped while reading (None when none were), naming the first of each kind."""
        if not self.drops:
            return None
        words = {"value": f"with a missing, non-finite or absurd (above {ABSURD:g}) value",
                 "exact": "repeating the row before them",
                 "time": "repeating the time of the row before them with other values"}
        parts = [f"{count:,} {words[kind]} (the first at {place}{' ' + what if what else ''})"
                 for kind, (count, place, what) in self.drops.items()]
        total = sum(c for c, _p, _w in self.drops.values())
        return (f"{self.source}: {total:,} row(s) dropped: {'; '.join(parts)}; pass {option('read.strict', True)} "
                "to refuse such a log instead")

    def _validate(self, cols: dict[str, np.ndarray], cm: ColumnMap) -> LogChunk | None:
        first = self._read  # the data row (of the file) of this chunk's first row
        self._read += cols[cm.t].size
        keep = self._kept(cols, cm, first)
        index = np.arange(cols[cm.t].size)
        if keep is not None:
            index = np.flatnonzero(keep)
            if index.size == 0:
                return None
            cols = {k: v[keep] for k, v in cols.items()}
        if STAMP_KEY in cols:
            self.stamps.put(cols[STAMP_KEY])
        t = cols[cm.t]
        steps = np.diff(t)
        if self._last_t is not None and t[0] < self._last_t:
            raise InputError(self.source, f"{self.place(first + int(index[0]))} column {cm.t}",
                             f"time strictly increasing, got {float(t[0])!r} after {float(self._last_t)!r}")
        if steps.size and np.any(steps < 0):
            k = 1 + int(np.argmax(steps < 0))
            raise InputError(self.source, f"{self.place(first + int(index[k]))} column {cm.t}",
                             f"time strictly increasing, got a decrease ({float(t[k])!r} after "
                             f"{float(t[k - 1])!r})")
        self._last_t = float(t[-1])
        self._last_row = np.array([cols[n][-1] for n in cm.all])
        first_kept = self._rows
        scale = self.angle_scale
        q = np.stack([cols[c] for c in cm.q])
        if scale != 1.0:
            q *= scale
        self._check_angles(q, cols, cm, first, index)
        if self.angles == "deg" and q.size:
            revolute = [k for k, i in enumerate(self.model.coordinates) if not self.model.joints[i].is_prismatic]
            r = q[revolute]
            self._q_top = max(self._q_top, float(np.abs(r).max()) if r.size else 0.0)
            lo, hi = r.min(axis=1), r.max(axis=1)
            self._q_low = lo if self._q_low is None else np.minimum(self._q_low, lo)
            self._q_high = hi if self._q_high is None else np.maximum(self._q_high, hi)
        dq = np.stack([cols[c] for c in cm.dq]) * scale if cm.dq else None
        ddq = np.stack([cols[c] for c in cm.ddq]) * scale if cm.ddq else None
        wrench = np.stack([cols[c] for c in cm.wrench])
        if self.wrench_scale is not None:
            wrench *= self.wrench_scale
        m = self.model  # mimic joints follow their leaders; without any, the arrays pass as they are
        return LogChunk(t, m.expand(q), None if dq is None else m.expand(dq, rates=True),
                        None if ddq is None else m.expand(ddq, rates=True), wrench, first_kept)

    def _check_angles(self, q: np.ndarray, cols, cm: ColumnMap, first: int, index: np.ndarray) -> None:
        for k, joint in enumerate(self.model.joints[i] for i in self.model.coordinates):
            if joint.is_prismatic:
                continue
            lo = joint.lower if joint.lower is not None else -2 * math.pi
            hi = joint.upper if joint.upper is not None else 2 * math.pi
            if joint.kind == "continuous":
                continue  # may wind any number of turns
            col = q[k]
            out = (col < lo - LIMIT_SLACK) | (col > hi + LIMIT_SLACK)
            if not out.any():
                continue
            r = int(np.argmax(out))
            value = cols[cm.q[k]][r]
            hint = ""
            if self.angles == "rad":
                as_rad = np.abs(col).max() * math.pi / 180.0
                if as_rad <= max(abs(lo), abs(hi)) + LIMIT_SLACK:
                    hint = f"; the values look like degrees: pass {option('read.angles', 'deg')}"
            raise InputError(self.source, f"{self.place(first + int(index[r]))} column {cm.q[k]}",
                             f"an angle in rad within the joint's limits [{lo:.3g}, {hi:.3g}], "
                             f"got {float(value)!r}{hint}")


def read_log(path: str | Path | TableFile | MemoryTable, model: RobotModel,
             read: ReadOptions | None = None) -> LogChunk:
    """The whole log in one chunk (for small logs and tests)."""
    with LogReader(path, model, read) as reader:
        return joined(list(reader))


def joined(chunks: list[LogChunk]) -> LogChunk:
    """Consecutive chunks of a log as one."""
    if len(chunks) == 1:
        return chunks[0]
    cat = lambda xs: None if xs[0] is None else np.concatenate(xs, axis=1)  # noqa: E731
    return LogChunk(
        np.concatenate([c.t for c in chunks]), np.concatenate([c.q for c in chunks], axis=1),
        cat([c.dq for c in chunks]), cat([c.ddq for c in chunks]),
        np.concatenate([c.wrench for c in chunks], axis=1), 0,
    )


def column_names(path: str | Path) -> list[str]:
    """The header of a CSV or Parquet log, without reading its rows.

    Raises:
        InputError: the file cannot be read as either.
    """
    from .bags import is_bag

    path = Path(path)
    if path.suffix.lower() == ".mcap" or is_bag(path):
        return ["t", "q", *WRENCH_COLUMNS]  # a raw recording, never a residual table
    check_input_file(path, "a log with a header and data rows")
    return TableFile(path).names


def _chain(first: list, rest: Iterator) -> Iterator:
    yield from first
    yield from rest


def split_columns(joints: Path, wrench: Path, model: RobotModel,
                  given: Mapping[str, str] | None = None) -> tuple[ColumnMap, ColumnMap]:
    """The columns of a joint file and of its wrench file, each found as in a log (aliases, ``given``).

    Raises:
        InputError: a file without its columns, saying so when the two look swapped.
    """
    joint_names, wrench_names = column_names(joints), column_names(wrench)

    def fits(names: list[str], source: str, part: str) -> bool:
        try:
            resolve_columns(names, model, source, given, part=part)
            return True
        except InputError:
            return False

    try:
        jm = resolve_columns(joint_names, model, str(joints), given, part="joints")
    except InputError as exc:
        if fits(joint_names, str(joints), "wrench") and fits(wrench_names, str(wrench), "joints"):
            raise InputError(joints, "header", f"a joint log (t, q1…); it holds a wrench, and {wrench} the "
                             f"joints: the two look swapped (LOG is the joint log, {option('read.wrench_file')} "
                             "the wrench)") from None
        raise exc from None
    try:
        wm = resolve_columns(wrench_names, model, str(wrench), given, part="wrench")
    except InputError as exc:
        raise InputError(wrench, exc.place, f"{exc.expected} (the wrench file, {option('read.wrench_file')}, "
                         "holds t and the wrench)") from None
    return jm, wm


class RowDrops:
    """Rows of a table dropped for a missing or non-finite value: how many, and where the first was."""

    def __init__(self) -> None:
        self.count = 0
        self.first: str | None = None

    def note(self, source: str) -> str | None:
        if not self.count:
            return None
        return (f"{source}: {self.count:,} row(s) with a missing or non-finite value dropped (the first at "
                f"{self.first}); pass {option('read.strict', True)} to refuse such a log instead")


def _table_chunks(path: Path, columns: list[str], rows: int, time: str = "t",
                  drops: RowDrops | None = None) -> Iterator[dict[str, np.ndarray]]:
    """A CSV or Parquet table's ``columns`` in chunks of about ``rows``: finite, the ``time`` column strictly
    increasing. With ``drops``, a row with a missing or non-finite value (the time's excepted) is dropped and
    counted there; without, it is refused.

    Raises:
        InputError: unreadable, a column missing, a value not finite (a time, or any without ``drops``), time
            not increasing.
    """
    check_input_file(path, "a table with a header and rows")
    table = TableFile(path)
    table.time_column = time
    table.nulls_as_nan = drops is not None
    source = table.source
    missing = [c for c in columns if c not in table.names]
    if missing:
        raise InputError(source, "header", f"columns {', '.join(columns)}; missing {', '.join(missing)}")
    done, last_t = 0, None
    for cols in table.chunks(columns, rows):
        read = cols[time].size
        keep = np.ones(read, dtype=bool)
        for c in columns:
            bad = ~np.isfinite(cols[c])
            if bad.any():
                if drops is None or c == time:
                    raise InputError(source, f"{table.place(done + int(np.argmax(bad)))} column {c}",
                                     "a finite number")
                if drops.first is None:
                    drops.first = f"{table.place(done + int(np.argmax(bad)))} column {c}"
                keep &= ~bad
        index = np.flatnonzero(keep)  # the kept rows' places in the chunk
        if not keep.all():
            drops.count += int((~keep).sum())  # type: ignore[union-attr]  # drops is given: checked above
            cols = {c: v[keep] for c, v in cols.items()}
        t = cols[time]
        steps = np.diff(np.r_[last_t, t]) if last_t is not None else np.diff(t)
        if np.any(steps <= 0):
            k = int(np.argmax(steps <= 0)) + (0 if last_t is not None else 1)
            raise InputError(source, f"{table.place(done + int(index[k]))} column {time}",
                             "time strictly increasing")
        done += read
        if t.size:
            last_t = float(t[-1])
            yield cols


class SplitStream:
    """A joint log and a wrench log at their own rates, joints brought onto the wrench times, in pieces.

    Both files are read in chunks; the alignment is that of MCAP recordings (cubic
    splines per stretch between dropouts, in windows). Units are converted later,
    with every other log, in `LogReader._validate`. After iterating, ``notes``.
    """

    def __init__(self, joints: Path, wrench: Path, model: RobotModel, delay_s: float, rows: int = DEFAULT_CHUNK_ROWS,
                 gap_factor: float = 5.0, given: Mapping[str, str] | None = None) -> None:
        self.cm, self.wm = split_columns(joints, wrench, model, given)
        self.joints, self.wrench, self.model, self.delay_s = joints, wrench, model, delay_s
        self.rows, self.gap_factor = rows, gap_factor
        self.notes: list[str] = []
        self.strict = False  # refuse rows with a value that is not finite instead of dropping them (read.strict)

    def close(self) -> None:
        pass

    def __iter__(self):
        from .mcap import COMPILED_MIN_BYTES, OVERLAP_KNOTS, Aligner

        cm, n = self.cm, self.model.n_coordinates
        jt, wm = cm.t, self.wm
        drops = {"joints": None if self.strict else RowDrops(), "wrench": None if self.strict else RowDrops()}
        jit = _table_chunks(self.joints, [jt, *cm.q, *(cm.dq or [])], self.rows, jt, drops["joints"])
        small = os.path.getsize(self.joints) + os.path.getsize(self.wrench) < COMPILED_MIN_BYTES
        aligner = Aligner(n, self.gap_factor, plain=small)  # small files: the splines in numpy, no scipy to load
        counts = [0, 0]
        joints_left = True
        no_wrench = (np.zeros(0), [np.zeros((0, 6))])
        for wc in _table_chunks(self.wrench, [wm.t, *wm.wrench], self.rows, wm.t, drops["wrench"]):
            # joints until they reach past this wrench chunk by the spline's overlap, or run out
            while joints_left and (aligner.tj.size <= OVERLAP_KNOTS + 1
                                   or aligner.tj[-OVERLAP_KNOTS - 1] < wc[wm.t][-1]):
                jc = next(jit, None)
                if jc is None:
                    joints_left = False
                    break
                counts[0] += jc[jt].size
                q = np.column_stack([jc[c] for c in cm.q])
                v = np.column_stack([jc[c] for c in cm.dq]) if cm.dq else None
                aligner.add(jc[jt] - self.delay_s, [q, v], *no_wrench)
            counts[1] += wc[wm.t].size
            aligner.add(np.zeros(0), None, wc[wm.t], [np.column_stack([wc[c] for c in wm.wrench])])
            piece = aligner.emit(final=False)
            if piece is not None:
                yield piece
        if counts[0] < 2 or counts[1] < 2:
            raise InputError(str(self.joints), "", "at least 2 joint samples and 2 wrench samples")
        piece = aligner.emit(final=True)
        if piece is not None:
            yield piece
        for path, dropped in ((self.joints, drops["joints"]), (self.wrench, drops["wrench"])):
            said = None if dropped is None else dropped.note(str(path))
            if said is not None:
                self.notes.append(said)
        if aligner.gaps:
            self.notes.append(f"{len(aligner.gaps)} joint dropout(s) longer than {self.gap_factor:g} periods: not "
                              f"interpolated, {aligner.dropped} wrench samples outside joint coverage dropped")
        elif aligner.dropped:
            self.notes.append(f"{aligner.dropped} wrench samples outside the joint stream's time span dropped")


MAX_PERIOD_S = 0.5  # a log sampled more slowly has its times in another unit than seconds (no arm logs at 2 Hz)
PERIOD_SAMPLES = 1000  # the sample period is the median step over the log's first samples


def checked_period(source: str, t_head: np.ndarray) -> float:
    """The median step of a log's first samples (s), refused when the times cannot be seconds.

    Raises:
        InputError: samples more than `MAX_PERIOD_S` apart, naming the unit that fits and the option for it.
    """
    dt = float(np.median(np.diff(t_head[:PERIOD_SAMPLES + 1]))) if t_head.size > 1 else 0.0
    if dt >= MAX_PERIOD_S:  # t not in seconds: every time constant (filter, bias window) would be off
        raise InputError(source, "column t", f"times in seconds, samples at most {MAX_PERIOD_S:g} s apart; they "
                         f"are {dt:g} s apart: {time_unit_hint(dt)}")
    return dt


def time_unit_hint(step: float) -> str:
    """What to pass when a log's sample step reads ``step`` "seconds": the unit that makes the period
    nearest 1 ms (arms log at 100 Hz to 10 kHz)."""
    unit = min(("ms", "us", "ns"), key=lambda u: abs(math.log10(max(step, 1e-300) / TIME_UNITS[u]) + 3.0))
    name = {"ms": "milliseconds", "us": "microseconds", "ns": "nanoseconds"}[unit]
    return f"if t is in {name}, pass {option('read.time_unit', unit)}"

