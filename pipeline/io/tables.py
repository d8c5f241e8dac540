"""CSV and Parquet tables: one place where a table's header, types and values are checked, then read in chunks.

What `TableFile` holds to, for every table collide reads (logs, split joint
and wrench files, residual tables):

- compression: a gzip-compressed CSV (``.csv.gz``, or gzip content under a plain ``.csv`` name) is read
  through gzip, as it would be decompressed;
- the header: names stripped of spaces (``t, q1, …`` is ``t,q1,…``), none
  empty, none twice; a header line that is not UTF-8 is read with its bytes
  replaced, so the message can still name the columns;
- a CSV's dialect: commas, or semicolons (with decimal commas when its
  numbers have them, as a European spreadsheet saves) or tabs; comment lines
  (``#``) before the header and a units row under it (``s, rad, N``) are
  skipped, and `notes` says so;
- the types: the columns used are numbers (Parquet integers or floats); a
  ``t`` column may also be a timestamp (Parquet ``timestamp``, CSV ISO 8601
  text), read as seconds since the Unix epoch; anything else (strings,
  lists, …) is refused by name and type;
- the rows: batches are joined to chunks of the requested size across row
  groups (a Parquet file of 10-row groups reads as one of 100 000-row
  groups), and a cell that is not a number is found and named by line.

Errors are `InputError`s naming the file, the column and the line or row.
"""

from __future__ import annotations

import csv
import gzip
import io
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from ..base.errors import InputError

CSV_BLOCK = 1 << 22
RECORDING_KEY = b"collide.recording"  # a Parquet log's key-value metadata: what it recorded (an arm, a simulation)
MAX_COMMENT_LINES = 20  # comment lines (#) read past before the header
INTEGER_PROBE_ROWS = 50  # a time column whose first rows are all integers is read as integer stamps


_PLAIN = {pa.float64(): np.float64, pa.float32(): np.float32, pa.int64(): np.int64, pa.int32(): np.int32}


def plain_numpy(col: pa.Array | pa.ChunkedArray) -> np.ndarray:
    """A column's values as a NumPy array: read from the buffers themselves for plain numbers without nulls
    (pyarrow's own ``to_numpy`` imports pandas, 0.4 s at the start of every command that reads a table),
    else by ``to_numpy``."""
    chunks = col.chunks if isinstance(col, pa.ChunkedArray) else [col]
    dtype = _PLAIN.get(col.type)
    if dtype is None or col.null_count:
        return col.to_numpy(zero_copy_only=False)
    parts = [np.frombuffer(ch.buffers()[1], dtype=dtype, count=len(ch), offset=ch.offset * np.dtype(dtype).itemsize)
             for ch in chunks if len(ch)]
    if not parts:
        return np.zeros(0, dtype=dtype)
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


_ARROW = {np.dtype(v): k for k, v in _PLAIN.items()}


def arrow_table(columns: dict[str, np.ndarray]) -> pa.Table:
    """Plain NumPy columns as an Arrow table, zero-copy (``pa.table`` imports pandas to look at them)."""
    arrays = []
    for v in columns.values():
        v = np.ascontiguousarray(v)
        kind = _ARROW.get(v.dtype)
        arrays.append(pa.array(v) if kind is None else pa.Array.from_buffers(kind, v.size, [None, pa.py_buffer(v)]))
    return pa.Table.from_arrays(arrays, names=list(columns))


def arrow_message(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else exc.__class__.__name__


def _numeric(t: pa.DataType) -> bool:
    return pa.types.is_integer(t) or pa.types.is_floating(t)


def _seconds(count: np.ndarray, per_second: int) -> np.ndarray:
    """Integer counts of 1/``per_second`` s as float seconds, whole seconds and the rest apart: the one
    rounding is to the float of the result, not first to a float of the count (2^53 ns are 104 days)."""
    count = np.asarray(count, dtype=np.int64)
    whole, rest = np.divmod(count, per_second)
    return whole.astype(np.float64) + rest.astype(np.float64) / per_second


def _looks_like_time(cell: str) -> bool:
    import datetime as dt

    try:
        dt.datetime.fromisoformat(cell.strip().replace("Z", "+00:00"))
        return True
    except ValueError:
        return False


GZIP_MAGIC = b"\x1f\x8b"


def is_gzip(path: str | Path) -> bool:
    """Whether a file's content is gzip-compressed (its first two bytes), whatever its name."""
    try:
        with open(path, "rb") as fh:
            return fh.read(2) == GZIP_MAGIC
    except OSError:
        return False


TRAILING = "\x00 after the last comma"  # the CSV reader's name for an unnamed empty last column


class TableFile:
    """A CSV or Parquet table, its header checked (see the module docstring)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.source = str(self.path)
        self.kind = "parquet" if self.path.suffix.lower() in (".parquet", ".pq") else "csv"
        self._parquet: pq.ParquetFile | None = None
        self._text_times: set[str] = set()  # CSV columns whose first value is an ISO 8601 time
        self.time_column = "t"  # the column that may hold times (the reader names it when it is not t)
        self.time_divisor = 1  # its numbers' count in a second (1000 for milliseconds)
        self.nulls_as_nan = False  # a missing cell: refused by line, or read as NaN for the reader to drop
        self.delimiter, self.decimal = ",", "."
        self._skipped = 0  # comment lines before the header
        self._units = False  # a units row under the header
        self.notes: list[str] = []
        self.compressed = self.kind == "csv" and is_gzip(self.path)
        try:
            if self.kind == "parquet":
                self._parquet = pq.ParquetFile(self.path, pre_buffer=False, buffer_size=1 << 20)
                schema = self._parquet.schema_arrow
                self.names = list(schema.names)
                self.types = {f.name: f.type for f in schema}
            else:
                self.names = self._csv_header()
                self.types = {}
        except (pa.ArrowInvalid, pa.ArrowException, OSError, EOFError) as exc:
            what = "gzip-compressed CSV file" if self.compressed else f"{self.kind.upper()} file"
            raise InputError(self.source, "", f"a readable {what} ({arrow_message(exc)})") from None
        if self.compressed:
            self.notes.append(f"{self.source}: gzip-compressed, read decompressed")
        self._read_names = list(self.names)  # as the file has them, for the CSV reader
        if self.kind == "csv" and len(self.names) > 1 and self.names[-1] == "" and all(self.names[:-1]):
            # every line ends with a comma (some loggers export so): an unnamed empty last column, not read
            self._read_names[-1] = TRAILING
            self.names = self.names[:-1]
        if not any(self.names):
            raise InputError(self.source, "line 1" if self.kind == "csv" else "schema",
                             "a header naming the columns")
        blank = [i + 1 for i, n in enumerate(self.names) if not n]
        if blank:
            raise InputError(self.source, "header", f"a name for every column; column {blank[0]} has none")
        seen, twice = set(), []
        for n in self.names:
            if n in seen and n not in twice:
                twice.append(n)
            seen.add(n)
        if twice:
            raise InputError(self.source, "header", f"each column named once; {', '.join(twice)} appear(s) more "
                             "than once")

    def _text(self) -> io.TextIOBase:
        """The CSV's text (decompressed when it is gzip), for the rare paths that read it line by line."""
        raw = gzip.open(self.path, "rb") if self.compressed else open(self.path, "rb")  # noqa: SIM115
        return io.TextIOWrapper(raw, encoding="utf-8-sig", errors="replace", newline="")

    def _csv_header(self) -> list[str]:
        with (gzip.open(self.path, "rb") if self.compressed else open(self.path, "rb")) as fh:
            lines = [fh.readline().decode("utf-8-sig" if k == 0 else "utf-8", errors="replace").strip("\r\n")
                     for k in range(MAX_COMMENT_LINES + 3)]
        while self._skipped < MAX_COMMENT_LINES and lines[self._skipped].lstrip().startswith("#"):
            self._skipped += 1
        if self._skipped:
            lines_ = "line 1 is a comment" if self._skipped == 1 else f"lines 1-{self._skipped} are comments"
            self.notes.append(f"{self.source}: {lines_} (#), skipped")
        line, rest = lines[self._skipped], lines[self._skipped + 1:]
        if not line.strip():
            return []
        if "," not in line and (";" in line or "\t" in line):
            self.delimiter = ";" if ";" in line else "\t"
        names = [c.strip().strip('"') for c in self._split(line)]
        first = self._split(rest[0]) if rest[0].strip() else []
        if self.delimiter == ";" and any(re.fullmatch(r"[-+]?\d+,\d*([eE][-+]?\d+)?", c.strip()) for c in first):
            self.decimal = ","
        if len(first) == len(names) and first and not any(self._number_or_time(c) for c in first):
            self._units = True  # a row of units (s, rad, N) or of descriptions, not data
            self.notes.append(f"{self.source}: line {self._skipped + 2} ({', '.join(c.strip() for c in first[:6])}"
                              f"{' …' if len(first) > 6 else ''}) holds no numbers: read as units, skipped")
            first = self._split(rest[1]) if rest[1].strip() else []
        if len(first) == len(names):
            for name, cell in zip(names, first, strict=True):
                if not self._number(cell) and _looks_like_time(cell):
                    self._text_times.add(name)
        return names

    @property
    def _integer_times(self) -> bool:
        """A CSV whose time column's first values (`INTEGER_PROBE_ROWS`) are integer literals (stamps: read as
        int64, exactly); a time that starts at 0 and goes on in fractions is not."""
        if self.time_column not in self.names:
            return False
        k = self.names.index(self.time_column)
        with self._text() as fh:
            for _ in range(self.header_lines):
                next(fh, "")
            rows = [self._split(line.rstrip("\r\n")) for _, line in zip(range(INTEGER_PROBE_ROWS), fh, strict=False)]
        cells = [r[k] for r in rows if k < len(r)]
        return bool(cells) and all(re.fullmatch(r"\s*[-+]?\d+\s*", c) is not None for c in cells)

    def _split(self, line: str) -> list[str]:
        return next(csv.reader([line], delimiter=self.delimiter, skipinitialspace=True), [])

    def _number(self, cell: str) -> bool:
        if "_" in cell:  # Python's float() takes 1_000; a CSV reader does not
            return False
        try:
            float(cell.replace(",", ".") if self.decimal == "," else cell)
            return True
        except ValueError:
            return False

    def _number_or_time(self, cell: str) -> bool:
        return not cell.strip() or self._number(cell) or _looks_like_time(cell)

    @property
    def metadata(self) -> dict[bytes, bytes]:
        """A Parquet file's key-value metadata (a residual table's ``collide.*`` records); empty for a CSV."""
        if self._parquet is None:
            return {}
        return dict(self._parquet.schema_arrow.metadata or {})

    @property
    def header_lines(self) -> int:
        """Lines before the first data row: comments, the header, a units row."""
        return self._skipped + 1 + int(self._units)

    @property
    def rows(self) -> int | None:
        return self._parquet.metadata.num_rows if self._parquet is not None else None

    def place(self, row: int) -> str:
        """Where 0-based data row ``row`` is, as the user would look it up."""
        return f"line {row + 1 + self.header_lines}" if self.kind == "csv" else f"row {row + 1}"

    def check_columns(self, columns: list[str]) -> None:
        """The columns to read are numbers (``t`` may be a timestamp)."""
        for c in columns:
            t = self.types.get(c)
            if t is None or _numeric(t) or (c == self.time_column and pa.types.is_timestamp(t)):
                continue
            raise InputError(self.source, f"column {c}", f"numbers, got {t} values")

    def chunks(self, columns: list[str], rows: int) -> Iterator[dict[str, np.ndarray]]:
        """The columns as float64 arrays, ``rows`` per chunk (the last one shorter); ``t`` in s."""
        self.check_columns(columns)
        self._used = set(columns)
        pending: list[pa.RecordBatch] = []
        count = 0
        done = 0
        try:
            for batch in self._batches(columns, rows):
                if batch.num_rows == 0:
                    continue
                pending.append(batch)
                count += batch.num_rows
                while count >= rows:
                    table = pa.Table.from_batches(pending).combine_chunks()
                    yield self._arrays(table.slice(0, rows), columns, done)
                    done += rows
                    rest = table.slice(rows)
                    pending, count = (rest.to_batches() if rest.num_rows else []), rest.num_rows
            if count:
                yield self._arrays(pa.Table.from_batches(pending).combine_chunks(), columns, done)
        except (pa.ArrowInvalid, pa.ArrowException, OSError, EOFError) as exc:
            if self.kind == "csv":
                try:
                    self._raise_csv_problem()
                except (OSError, EOFError):  # the text itself ends early: a compressed stream cut short
                    pass
            if self.compressed:
                raise InputError(self.source, f"after {self.place(done)}" if done else "",
                                 "a complete gzip stream (the file is cut short or damaged: "
                                 f"{arrow_message(exc)})") from None
            raise InputError(self.source, f"after {self.place(done)}" if done else "",
                             f"numbers in every column ({arrow_message(exc)})") from None

    def _batches(self, columns: list[str], rows: int) -> Iterator[pa.RecordBatch]:
        if self._parquet is not None:
            # one row group at a time: iter_batches over the whole file kept earlier groups' buffers alive
            for rg in range(self._parquet.num_row_groups):
                yield from self._parquet.iter_batches(batch_size=rows, row_groups=[rg], columns=columns)
            return
        types = {c: pa.float64() for c in columns}
        if self.time_column in self._text_times and self.time_column in types:
            types[self.time_column] = pa.timestamp("ns", tz="UTC")
        elif self.time_divisor > 1 and self.time_column in types and self._integer_times:
            types[self.time_column] = pa.int64()  # stamps in ns since the epoch exceed a float's 53 bits
        reader = pacsv.open_csv(
            pa.input_stream(str(self.path), compression="gzip" if self.compressed else None),
            read_options=pacsv.ReadOptions(block_size=CSV_BLOCK, column_names=self._read_names,
                                           skip_rows=self.header_lines),
            parse_options=pacsv.ParseOptions(delimiter=self.delimiter),
            convert_options=pacsv.ConvertOptions(column_types=types, include_columns=columns,
                                                 timestamp_parsers=[pacsv.ISO8601], decimal_point=self.decimal),
        )
        yield from reader

    def _arrays(self, table: pa.Table, columns: list[str], done: int) -> dict[str, np.ndarray]:
        to_numpy = plain_numpy
        out = {}
        for c in columns:
            col = table.column(c)
            if pa.types.is_timestamp(col.type):  # a time: seconds since the Unix epoch
                unit = col.type.unit
                ns = col.cast(pa.timestamp(unit)).cast(pa.int64()).to_numpy(zero_copy_only=False)
                out[c] = _seconds(ns, {"s": 1, "ms": 10**3, "us": 10**6, "ns": 10**9}[unit])
            elif c == self.time_column and self.time_divisor > 1 and not col.null_count:
                values = to_numpy(col)
                out[c] = _seconds(values, self.time_divisor) if pa.types.is_integer(col.type) else \
                    values.astype(np.float64) / self.time_divisor
            else:
                if col.null_count and not self.nulls_as_nan:
                    r = done + int(np.argmax(col.is_null().to_numpy(zero_copy_only=False)))
                    raise InputError(self.source, f"{self.place(r)} column {c}", f"a number, found {self._cell(r, c)}")
                out[c] = to_numpy(col).astype(np.float64, copy=False)
        return out

    def _cell(self, row: int, column: str) -> str:
        """What data row ``row`` holds in ``column``, for a message: a CSV's text ('nan', 'NULL' and the like
        read as missing), or an empty cell."""
        if self.kind == "csv":
            with self._text() as fh:
                for line, cells in enumerate(csv.reader(fh, delimiter=self.delimiter, skipinitialspace=True)):
                    if line == row + self.header_lines:
                        at = self.names.index(column) if column in self.names else -1
                        text = cells[at].strip() if 0 <= at < len(cells) else ""
                        return f"{text!r}" if text else "an empty cell"
        return "an empty cell"

    def _raise_csv_problem(self) -> None:
        """Find the first cell that is not a number (rare path: the fast reader only says 'invalid')."""
        separated = {",": "comma", ";": "semicolon", "\t": "tab"}[self.delimiter]
        with self._text() as fh:
            for _ in range(self._skipped):
                next(fh, "")
            header = [c.strip().strip('"') for c in self._split(next(fh, ""))]
            if self._units:
                next(fh, "")
            for line, row in enumerate(csv.reader(fh, delimiter=self.delimiter), start=self.header_lines + 1):
                if len(row) != len(header):
                    raise InputError(self.source, f"line {line}",
                                     f"{len(header)} {separated}-separated values as in the header, got {len(row)}")
                for name, cell in zip(header, row, strict=True):
                    if name not in getattr(self, "_used", header) or (name == self.time_column
                                                                       and name in self._text_times):
                        continue
                    if not self._number(cell):
                        raise InputError(self.source, f"line {line} column {name}", f"a number, got {cell!r}")


class MemoryTable:
    """A table already in memory (a pandas DataFrame, or a mapping of column names to 1-D arrays), read as
    `TableFile` reads a file: the same header and type checks, the same chunks, rows named ``row N``.

    Args:
        data: a DataFrame or a mapping of equal-length 1-D arrays (lists are taken too).
        source: how messages name it.

    Raises:
        InputError: columns of unequal lengths, not one-dimensional, or a header that is not names.
    """

    kind = "memory"

    def __init__(self, data: object, source: str = "the table given") -> None:
        self.path = None
        self.source = source
        self.time_column = "t"
        self.time_divisor = 1
        self.nulls_as_nan = False
        self.compressed = False
        self.notes: list[str] = []
        columns = _memory_columns(data, source)
        self.names = [str(n).strip() for n in columns]
        blank = [i + 1 for i, n in enumerate(self.names) if not n]
        if blank:
            raise InputError(source, "header", f"a name for every column; column {blank[0]} has none")
        if len(set(self.names)) != len(self.names):
            twice = sorted({n for n in self.names if self.names.count(n) > 1})
            raise InputError(source, "header", f"each column named once; {', '.join(twice)} appear(s) more "
                             "than once")
        self._columns = dict(zip(self.names, columns.values(), strict=True))
        lengths = {n: v.shape[0] for n, v in self._columns.items()}
        if len(set(lengths.values())) > 1:
            first = next(iter(lengths))
            other = next(n for n, k in lengths.items() if k != lengths[first])
            raise InputError(source, f"column {other}", f"as many rows as column {first} ({lengths[first]}), "
                             f"got {lengths[other]}")
        self.types = {n: v.dtype for n, v in self._columns.items()}

    metadata: dict[bytes, bytes] = {}  # (a file's key-value metadata: data in memory has none)

    @property
    def rows(self) -> int:
        return next(iter(self._columns.values())).shape[0] if self._columns else 0

    def place(self, row: int) -> str:
        return f"row {row + 1}"

    def check_columns(self, columns: list[str]) -> None:
        """The columns to read are numbers (``t`` may be a datetime)."""
        for c in columns:
            kind = self.types[c].kind
            if kind in "iufb" or (c == self.time_column and kind == "M"):
                continue
            raise InputError(self.source, f"column {c}", f"numbers, got {self.types[c]} values")

    def chunks(self, columns: list[str], rows: int) -> Iterator[dict[str, np.ndarray]]:
        """The columns as float64 arrays, ``rows`` per chunk (the last one shorter); ``t`` in s."""
        self.check_columns(columns)
        for start in range(0, self.rows, rows):
            out = {}
            for c in columns:
                x = self._columns[c][start:start + rows]
                if x.dtype.kind == "M":  # a time: seconds since the Unix epoch
                    out[c] = _seconds(x.astype("datetime64[ns]").astype(np.int64), 10**9)
                elif c == self.time_column and self.time_divisor > 1:
                    out[c] = _seconds(x, self.time_divisor) if x.dtype.kind in "iu" else \
                        x.astype(np.float64) / self.time_divisor
                else:
                    out[c] = x.astype(np.float64, copy=False)
                    if not self.nulls_as_nan and np.isnan(out[c]).any():
                        r = start + int(np.argmax(np.isnan(out[c])))
                        raise InputError(self.source, f"{self.place(r)} column {c}", "a number, found a missing value")
            yield out


def _memory_columns(data: object, source: str) -> dict[object, np.ndarray]:
    """The columns of a DataFrame or a mapping, each a 1-D NumPy array (pandas' missing values as NaN)."""
    frame_columns = getattr(data, "columns", None)
    if frame_columns is not None and hasattr(data, "to_numpy") and hasattr(data, "__getitem__"):
        pairs = [(name, data[name]) for name in frame_columns]
    elif hasattr(data, "items"):
        pairs = list(data.items())
    else:
        raise InputError(source, "", "a log: a path, a pandas DataFrame or a mapping of column names to arrays, "
                         f"got {type(data).__name__}")
    out: dict[object, np.ndarray] = {}
    for name, values in pairs:
        if hasattr(values, "to_numpy"):  # a pandas Series: nullable numbers become floats with NaN
            kind = getattr(getattr(values, "dtype", None), "kind", "O")
            values = values.to_numpy(dtype=float, na_value=np.nan) if kind in "iufb" and getattr(
                values, "hasnans", False) else values.to_numpy()
        try:
            arr = np.asarray(values)
        except (TypeError, ValueError):
            raise InputError(source, f"column {name}", "a 1-D array of numbers") from None
        if arr.ndim != 1:
            raise InputError(source, f"column {name}", f"a 1-D array of numbers, got shape {arr.shape}")
        out[name] = arr
    return out
