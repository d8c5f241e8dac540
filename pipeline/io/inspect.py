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

from ..errors import InputError, check_input_file
from ..robot.model import RobotModel
from .logs import WRENCH_COLUMNS, resolve_columns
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


def inspect_log(path: str | Path, model: RobotModel | None = None) -> dict:
    """Describe a log without compensating it.

    Raises:
        InputError: the file cannot be read at all.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(path, "", "a log file; there is none (not found)")
    if not path.is_file():
        raise InputError(path, "", "a log file, not a folder")
    info: dict[str, Any] = {"file": str(path), "size_bytes": path.stat().st_size, "streams": [], "findings": []}
    if path.suffix.lower() == ".mcap":
        return _inspect_mcap(path, model, info)
    if path.suffix.lower() not in (".csv", ".parquet", ".pq"):
        raise InputError(path, "", "a log ending in .csv, .parquet or .mcap")
    info["format"] = path.suffix.lower().lstrip(".")
    check_input_file(path, "a log with a header and data rows")
    table = TableFile(path)
    names = table.names
    if "t" in names:
        parts = [c["t"] for c in table.chunks(["t"], 1 << 20)]
        t = np.concatenate(parts) if parts else np.zeros(0)
        info["streams"].append({"name": "rows", "type": f"{len(names)} columns", "count": int(t.size), **_timing(t)})
    info["columns"] = names
    missing = [c for c in ("t", *WRENCH_COLUMNS) if c not in names]
    if missing:
        info["findings"].append(f"missing contract columns: {', '.join(missing)}")
    if model is not None:
        try:
            cm = resolve_columns(names, model, str(path))
            extra = "with" if cm.dq else "without"
            info["findings"].append(f"joint columns match the model's {model.n_coordinates} joints ({extra} dq)")
        except InputError as exc:
            info["findings"].append(f"does not match the model: {exc.expected}")
    for st in info["streams"]:
        if st.get("non_increasing"):
            info["findings"].append(f"{st['non_increasing']} non-increasing time steps in t")
        if st["gaps"]:
            info["findings"].append(f"{len(st['gaps'])} gaps longer than {GAP_FACTOR:g} sample periods")
    return info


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
