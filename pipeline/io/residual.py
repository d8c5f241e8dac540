"""The residual table of `collide compensate` (docs/reference.md, "Formats"): its columns, metadata, writer
and what a reader learns from it. Compensation writes it, detection and the report read it back: one
format, in one place (schema ``schemas/residual.schema.json``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from ..base.atomic import atomic_path
from ..base.contract import STAGES, WRENCH_COLUMNS
from ..base.errors import InputError
from ..robot.model import RobotModel
from .tables import MemoryTable, TableFile, arrow_table, plain_numpy

RESIDUAL_FORMAT = "collide-residual/2"  # Parquet metadata ``collide.format``
GROUP_ROWS = 1 << 17  # rows of a Parquet row group the writer aims at; it hands on at least half as many at once


def residual_columns(t: np.ndarray, q: np.ndarray, residual: np.ndarray, parts: Mapping[str, np.ndarray],
                     stage_columns: bool = False, t_ns: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The residual table's columns for one piece of a compensated log.

    Args:
        t: (N,) times, s.
        q: (n, N) joint positions, rad.
        residual: (6, N) the external wrench in S.
        parts: each subtracted stage's prediction, (6, N) or (6, 1).
        stage_columns: also the gravity and inertia predictions, for diagnosis.
        t_ns: the exact stamps in integer ns, for a recording that has them: the ``t_ns`` column.

    By default the lean table: ``t``, the joint positions, the residual, and the
    bias it was compensated with (``bias_fx`` …, constant: they mark the table
    as a residual, which a CSV has no other way to say, and cost little). The
    gravity and inertia predictions, 12 columns of the 31, are for diagnosis.
    """
    table: dict[str, np.ndarray] = {"t": t}
    if t_ns is not None:
        table["t_ns"] = t_ns
    table |= {f"q{k + 1}": q[k] for k in range(q.shape[0])}  # the pose, for localization
    table |= {c: residual[i] for i, c in enumerate(WRENCH_COLUMNS)}
    parts = dict(parts)
    parts.setdefault("bias", np.zeros((6, 1)))  # not subtracted: zero, still the residual's mark
    for stage in STAGES:
        if stage not in parts or (stage != "bias" and not stage_columns):
            continue
        part = np.broadcast_to(parts[stage], residual.shape)
        table |= {f"{stage}_{c}": part[i] for i, c in enumerate(WRENCH_COLUMNS)}
    return table


def residual_metadata(derivatives: Mapping[str, Any], model: Mapping[str, Any] | None = None,
                      frame_id: str | None = None, reading_step: list[float] | None = None) -> dict[str, str]:
    """The table's Parquet metadata: its format, how its derivatives were estimated (``collide.derivatives``),
    the model and sensor mount it was compensated with (``collide.model``, `model_record`), the sensor
    frame the recording named (``collide.frame_id``, when it did) and the reading's quantization step per
    axis (``collide.reading_step``: what the residual's noise holds beside the sensor's)."""
    meta = {"collide.format": RESIDUAL_FORMAT, "collide.derivatives": json.dumps(dict(derivatives))}
    if model is not None:
        meta["collide.model"] = json.dumps(dict(model))
    if frame_id:
        meta["collide.frame_id"] = frame_id
    if reading_step is not None:
        meta["collide.reading_step"] = json.dumps([float(v) for v in reading_step])
    return meta


def model_record(model: RobotModel) -> dict[str, Any]:
    """What a residual table says of the model that made it: its file, fingerprint and sensor mount."""
    return {"source": model.source or model.name, "fingerprint": model.fingerprint(),
            "T_B_S": np.asarray(model.sensor.T_B_S).round(12).tolist(), "sign": int(model.sensor.sign),
            "cell": None if model.cell is None else model.cell.digest(),
            "mount_mode": None if model.sensor.mode is None else model.sensor.mode.as_dict()}


@dataclass(frozen=True)
class ResidualInfo:
    """What a residual table says of itself, read once when it is opened (`residual_info`).

    Attributes:
        source: the table, as messages name it.
        bias: (6,) the sensor bias it was compensated with (its ``bias_fx`` … columns), or None.
        derivatives: how its derivatives were estimated (``collide.derivatives``), or None (CSV, older tables).
        model: the `model_record` of the model that made it, or None.
        frame_id: the sensor frame its recording named, or None.
        reading_step: the reading's quantization step per axis it was compensated from, or None.
    """

    source: str
    bias: np.ndarray | None
    derivatives: dict[str, Any] | None
    model: dict[str, Any] | None
    frame_id: str | None
    reading_step: list[float] | None = None

    def model_mismatch(self, model: RobotModel) -> str | None:
        """A warning when the table was compensated with another model or sensor mount than ``model``."""
        made, now = self.model, model_record(model)
        if made is None or (made.get("fingerprint") == now["fingerprint"] and made.get("cell") == now["cell"]
                            and _mode(made.get("mount_mode")) == _mode(now["mount_mode"])):
            return None
        if made.get("T_B_S") != now["T_B_S"] or made.get("sign") != now["sign"]:
            what = "another sensor mount (or sign)"
        else:
            what = f"another model ({made.get('source')})"
        return (f"{self.source} was compensated with {what} than the one given ({now['source']}): its residual "
                "holds the errors of that one; compensate again with this model, or locate with that one")


def _mode(record: dict | None) -> tuple | None:
    return None if record is None else (record.get("frequency_hz"), record.get("damping"))


def residual_info(table: TableFile | MemoryTable) -> ResidualInfo:
    """What an opened residual table says of itself: its metadata (Parquet), and the bias of its first row."""
    meta = table.metadata

    def record(key: bytes) -> Any:
        raw = meta.get(key)
        return None if raw is None else json.loads(raw)

    names = [f"bias_{c}" for c in WRENCH_COLUMNS]
    bias = None
    if set(names) <= set(table.names):
        first = next(table.chunks(names, 1), None)
        if first is not None and all(first[n].size for n in names):
            bias = np.array([float(first[n][0]) for n in names])
    frame = meta.get(b"collide.frame_id")
    return ResidualInfo(table.source, bias, record(b"collide.derivatives"), record(b"collide.model"),
                        None if frame is None else frame.decode("utf-8"), record(b"collide.reading_step"))


def has_stage_columns(names: list[str]) -> bool:
    """Whether a table's columns are a residual table's (`is_residual_table`)."""
    return any(n.split("_")[0] in STAGES and n.endswith(WRENCH_COLUMNS) for n in names)


def residual_wrench(path: str | Path, rows: int = 65536, joints: int = 0
                    ) -> Iterator[tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray | None]]:
    """``(t (N,), q (joints, N) or None, wrench (6, N), t_ns (N,) or None)`` chunks of a Parquet residual
    table, read directly (no checks: it is ours); ``joints``: how many joint columns to read with them (0:
    none); ``t_ns``: the exact stamps, when the table has them."""
    qs = [f"q{k + 1}" for k in range(joints)]
    names = set(pq.ParquetFile(path).schema_arrow.names)
    qs = qs if set(qs) <= names else []
    exact = ["t_ns"] if "t_ns" in names else []
    for batch in pq.ParquetFile(path).iter_batches(batch_size=rows, columns=["t", *WRENCH_COLUMNS, *qs, *exact]):
        q = np.stack([batch.column(7 + k).to_numpy() for k in range(len(qs))]) if qs else None
        t_ns = batch.column(7 + len(qs)).to_numpy() if exact else None
        yield (batch.column(0).to_numpy(), q, np.stack([batch.column(k + 1).to_numpy() for k in range(6)]), t_ns)


def _compression(batch: pa.Table) -> dict[str, str]:
    """Snappy for the constant columns, none for the rest, decided on the first chunk.

    Measured floats (poses, residuals, inertial predictions) barely shrink for
    much of the writer thread's time; constant columns (the bias stage, the
    gravity force, which is ``M g`` in any pose) shrink to nearly nothing,
    nearly for free; the evenly spaced ``t`` halves for more writer time than
    it saves in writing (docs/measured.md, "The residual table's encoding").
    """
    choice = {}
    for name in batch.column_names:
        x = plain_numpy(batch.column(name))
        constant = x.size == 0 or bool(np.all(x == x[0]))
        choice[name] = "snappy" if constant else "none"
    return choice


class ResidualWriter:
    """Streams tables into a Parquet or CSV file that appears only when complete.

    Writing runs on a background thread (pyarrow releases the GIL), so the
    next chunk is computed while the previous one is encoded. Parquet has no
    dictionary encoding, snappy only for the columns that compress, and
    statistics for ``t`` only: float residuals do not compress, and trying
    (zstd with dictionaries, pyarrow's default) costs more than the rest of the pipeline.
    """

    def __init__(self, out: str | Path, metadata: Callable[[], dict[str, str]] | None = None,
                 group_rows: int = GROUP_ROWS) -> None:
        self.out = Path(out)
        self.metadata = metadata  # Parquet key-value metadata, asked for at the first write
        suffix = self.out.suffix.lower()
        if suffix not in (".parquet", ".csv"):
            raise InputError(self.out, "", "an output ending in .parquet or .csv")
        self.kind = suffix[1:]
        self.group_rows = group_rows
        self._atomic = atomic_path(self.out)
        self._writer: pq.ParquetWriter | pacsv.CSVWriter | None = None
        self._pool: ThreadPoolExecutor | None = None
        self._pending: Future[None] | None = None
        self._held: list[pa.Table] = []  # tables not yet handed to the writer thread
        self._held_rows = 0
        self.busy = 0.0  # the writer thread's CPU time (s)
        self.waited = 0.0  # the caller's time waiting for it (s)

    def __enter__(self):
        self._tmp = self._atomic.__enter__()
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="collide-writer")
        return self.write

    def _write(self, batch: pa.Table) -> None:
        clock = time.thread_time()
        try:
            self._write_batch(batch)
        finally:
            self.busy += time.thread_time() - clock

    def _write_batch(self, batch: pa.Table) -> None:
        if self._writer is None and self.kind == "parquet" and self.metadata is not None:
            self._schema_metadata = self.metadata()
        if self.kind == "parquet" and self.metadata is not None:
            batch = batch.replace_schema_metadata(self._schema_metadata)
        if self._writer is None:
            if self.kind == "parquet":
                # statistics only where a reader filters (time); no dictionaries, not even for the
                # constant bias columns (hashing each value costs more than plain pages); snappy only
                # where it pays (see _compression); values handed to the encoder 64 Ki at a time
                # (less writer time than 1 Ki, pages still about 1 MB; docs/measured.md).
                self._writer = pq.ParquetWriter(self._tmp, batch.schema, compression=_compression(batch),
                                                use_dictionary=False, write_statistics=["t"],
                                                write_batch_size=1 << 16)
            else:
                self._writer = pacsv.CSVWriter(self._tmp, batch.schema)
        assert self._writer is not None
        self._writer.write_table(batch)

    def write(self, table: dict[str, np.ndarray]) -> None:
        self._held.append(arrow_table(table))
        self._held_rows += self._held[-1].num_rows
        if self._held_rows >= self.group_rows // 2:  # a whole piece of `compensate_log` goes at once: no wait
            self._hand_over()

    def _hand_over(self, counted: bool = True) -> None:
        """The tables held, as one row group (their columns chunked, not copied), to the writer thread."""
        if not self._held:
            return
        batch = self._held[0] if len(self._held) == 1 else pa.concat_tables(self._held)
        self._held, self._held_rows = [], 0
        clock = time.perf_counter()
        if self._pending is not None:
            self._pending.result()  # one group in flight at most: bounded memory
        if counted:
            self.waited += time.perf_counter() - clock
        assert self._pool is not None, "the writer is entered"
        self._pending = self._pool.submit(self._write, batch)

    def __exit__(self, exc_type, exc, tb):
        failure = None
        try:
            if exc_type is None:
                self._hand_over(counted=False)  # the last tables (not the caller's wait: compensate_log's own)
            if self._pending is not None:
                self._pending.result()
        except BaseException as error:  # a failed write (a full disk, …)
            failure = error
        if self._writer is not None:
            try:
                self._writer.close()  # always: an open writer would hold the file (and its disk) after a failure
            except BaseException as error:
                failure = failure or error
        self._pool.shutdown(wait=True)
        if failure is not None:  # drop the temporary file; the error leaves as atomic_path says it (OutputError)
            self._atomic.__exit__(type(failure), failure, failure.__traceback__)
            raise failure
        return self._atomic.__exit__(exc_type, exc, tb)
