"""`collide inspect`: the first thing to run on an unknown log.

For MCAP: every channel with its schema, encoding, message count, rate,
duration and gaps (from log times), the joint names of JointState channels
and whether they cover the model's joints. For CSV/Parquet: the columns,
rows, rate, duration, gaps, and which of the contract's columns are there.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..base.errors import InputError, check_input_file
from ..robot.model import RobotModel
from .columns import find_time_column
from .logs import ReadOptions
from .options import TIME_UNITS
from .tables import TableFile

GAP_FACTOR = 5.0


def _timing(t: np.ndarray) -> dict:
    if t.size < 2:
        return {"rate_hz": None, "duration_s": 0.0, "gaps": [], "start": float(t[0]) if t.size else None}
    dt = np.diff(t)
    med = float(np.median(dt))
    gaps = [[float(t[k]), float(t[k + 1])] for k in np.flatnonzero(dt > GAP_FACTOR * med)]
    return {"rate_hz": 1.0 / med if med > 0 else None, "duration_s": float(t[-1] - t[0]), "gaps": gaps,
            "start": float(t[0]), "non_increasing": int(np.sum(dt <= 0))}


def inspect_log(path: str | Path, model: RobotModel | None = None, read: ReadOptions | None = None) -> dict:
    """Describe a log without compensating it; with a model, also read it as `collide run` reads it.

    With ``model``, the findings end with what reading the log as a run does says: its samples, or the
    very line a run would refuse it with, and the notes and warnings of the reading (the same words).

    Raises:
        InputError: the file cannot be read at all.
    """
    from .bags import is_bag

    path = Path(path)
    if not path.exists():
        raise InputError(path, "", "a log file; there is none (not found)")
    size = sum(p.stat().st_size for p in path.iterdir()) if path.is_dir() else path.stat().st_size
    info: dict[str, Any] = {"file": str(path), "size_bytes": size, "streams": [], "findings": []}
    if is_bag(path):
        _inspect_bag(path, model, info)
    elif not path.is_file():
        raise InputError(path, "", "a log file, or a rosbag2 folder (with its metadata.yaml), not a folder of "
                         "other files")
    elif path.suffix.lower() == ".mcap":
        _inspect_mcap(path, model, info)
    elif path.suffix.lower() in (".csv", ".parquet", ".pq") or path.name.lower().endswith(".csv.gz"):
        _inspect_table(path, info, read)
    else:
        raise InputError(path, "", "a log ending in .csv, .parquet, .mcap, .db3 or .bag, or a rosbag2 folder")
    if model is not None:
        _as_a_run_reads_it(path, model, read, info)
    return info


def _inspect_table(path: Path, info: dict, read: ReadOptions | None) -> None:
    info["format"] = path.suffix.lower().lstrip(".")
    check_input_file(path, "a log with a header and data rows")
    table = TableFile(path)
    names = table.names
    read = read or ReadOptions()
    time = find_time_column(names, dict(read.columns))
    if time is not None:
        table.time_column = time
        table.time_divisor = TIME_UNITS[read.time_unit]  # the rate and duration in the unit given
        parts = [c[time] for c in table.chunks([time], 1 << 20)]
        t = np.concatenate(parts) if parts else np.zeros(0)
        info["streams"].append({"name": "rows", "type": f"{len(names)} columns", "count": int(t.size), **_timing(t)})
    info["columns"] = names
    info["findings"] += table.notes
    for st in info["streams"]:
        if st.get("non_increasing"):
            info["findings"].append(f"{st['non_increasing']} non-increasing time steps in {time}")
        if st["gaps"]:
            info["findings"].append(f"{len(st['gaps'])} gaps longer than {GAP_FACTOR:g} sample periods")


def _inspect_bag(path: Path, model: RobotModel | None, info: dict) -> None:
    from .bags import BagStream

    info["format"] = "ROS 1 bag" if path.suffix.lower() == ".bag" else "rosbag2"
    with BagStream(path, model) if model is not None else _NoModel(path) as bag:
        for topic, count, kind in bag.topic_counts():
            info["streams"].append({"name": topic, "type": kind, "count": count, "rate_hz": None, "duration_s": None,
                                    "gaps": []})


class _NoModel:
    """A bag's topics without a model to match joints with."""

    def __init__(self, path: Path) -> None:
        from .bags import open_bag

        self._bag = open_bag(path)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self._bag.close()

    def topic_counts(self):
        return self._bag.topic_counts()


def _as_a_run_reads_it(path: Path, model: RobotModel, read: ReadOptions | None, info: dict) -> None:
    """Read the log with the model as `collide run` does; the refusal or the notes, in its words."""
    from .logs import LogReader, checked_period

    try:
        with LogReader(path, model, read) as reader:
            samples = 0
            head: list[np.ndarray] = []
            for chunk in reader:
                samples += len(chunk)
                if sum(h.size for h in head) <= 1000:
                    head.append(chunk.t)
            checked_period(str(path), np.concatenate(head))
            notes = reader.notes + (reader.mcap_log.notes if reader.mcap_log is not None else [])
            notes += [w for w in [reader.dropped_warning()] if w is not None]
            cm = reader.columns
    except InputError as exc:
        info["findings"].append(f"collide run refuses it: {exc}")
        return
    extra = "with" if cm is not None and cm.dq else "without"
    info["findings"].append(f"reads as collide run reads it: {samples:,} samples of the model's "
                            f"{model.n_coordinates} joints ({extra} dq)")
    info["findings"] += [n for n in notes if n not in info["findings"]]


def _inspect_mcap(path: Path, model: RobotModel | None, info: dict) -> dict:
    from .cdr import parse_joint_state
    from .mcap_records import JOINT_STATE, WRENCH_STAMPED, scan

    info["format"] = "mcap"
    data = scan(path)
    if data.truncated:
        info["findings"].append(f"damaged file: {data.truncated}; {data.messages} complete messages readable")
    for cid, ch in sorted(data.channels.items()):
        r = data.times.get(cid)
        times = r.times_s() if r is not None else np.zeros(0)
        # compensation takes header.stamp where a message has one (else its log time): so does the timing here
        shown = r.stamp_times_s() if r is not None else None
        if shown is not None and np.array_equal(shown, times):
            shown = None  # stamps equal to the log times, or none set: the log times say it
        entry = {"name": ch.topic, "type": ch.schema_name or f"({ch.message_encoding}, no schema)",
                 "encoding": ch.message_encoding, "schema_encoding": ch.schema_encoding, "count": int(times.size),
                 "time_source": "header.stamp" if shown is not None else "log time",
                 **_timing(times if shown is None else shown)}
        if shown is not None and entry.get("non_increasing"):
            info["findings"].append(f"{ch.topic}: {entry['non_increasing']} header stamps do not increase (in log "
                                    "time order): compensation drops or refuses those samples")
        if ch.schema_name in (JOINT_STATE, "sensor_msgs/JointState") and r is not None and r.first is not None:
            names = parse_joint_state(r.first, str(path), ch.topic)["names"]
            entry["joint_names"] = names
            if model is not None:
                missing = [j for j in model.coordinate_names if j not in names]
                info["findings"].append(f"{ch.topic}: " + ("joint names cover the model" if not missing else
                                                           f"missing model joints {', '.join(missing)}"))
        info["streams"].append(entry)
        if entry["gaps"]:
            info["findings"].append(f"{ch.topic}: {len(entry['gaps'])} gaps longer than {GAP_FACTOR:g} periods")
    if not data.channels:
        info["findings"].append("no channels: the recording holds no messages collide could use")
    kinds = {e["type"] for e in info["streams"]}
    if JOINT_STATE not in kinds:
        info["findings"].append("no sensor_msgs/msg/JointState channel (JSON or schema-less channels are matched "
                                "by topic name)")
    if WRENCH_STAMPED not in kinds:
        info["findings"].append("no geometry_msgs/msg/WrenchStamped channel")
    return info
