"""The event report: ``events.json`` (schema ``schemas/events.schema.json``; docs/reference.md) and ``events.csv``.

Vectors are in the base frame B at the event's peak, except ``point_link``
(the contact point in the link's own frame, which stays put while the robot
moves). The same input and options give the same bytes: no wall-clock
time, no unseeded randomness, keys in a fixed order.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any, TypedDict

import numpy as np

from ..base.atomic import atomic_path
from ..base.contract import WRENCH_COLUMNS
from ..robot.kinematics import forward_kinematics
from ..robot.model import RobotModel
from .detect import Detection, DetectionOptions
from .locate import Located, LocateOptions

FORMAT = "collide-events/1"

Vector = list[float]


class _EventRequired(TypedDict):
    id: str
    t_onset: float
    t_peak: float
    t_end: float
    t_onset_ns: int
    t_peak_ns: int
    t_end_ns: int
    duration_s: float
    peak_force: float
    force: Vector
    moment: Vector
    pitch: float
    samples: int
    link: str | None
    case: str
    point: Vector | None
    point_link: Vector | None
    normal: Vector | None
    line_miss: float | None
    reason: str | None
    point_lsq: Vector | None
    lsq_conditioning: float | None
    uncertainty_m: float | None
    link_probability: dict[str, float]
    q_peak: Vector | None
    baseline: Vector | None
    bias: Vector | None


class EventRecord(_EventRequired, total=False):
    """One entry of ``events`` in events.json (docs/reference.md, "Formats"; ``schemas/events.schema.json``).

    Vectors are in B at the event's peak (``point_link`` in the link's frame);
    times in the log's own time base, s, and as integer ns (``t_onset_ns`` …: the samples' own stamps where
    the recording has them; join on these); ``t_alarm`` in a causal run only; the truth fields once evaluated
    against a ground-truth table.
    """

    t_alarm: float | None
    t_alarm_ns: int
    saturated: bool | None
    saturation: dict[str, Any]
    truth_id: str | int | None
    abs_error: Vector | None
    rel_error: list[float | None] | None
    distance_error: float | None
    distance_error_rel_range: float | None
    latency_s: float | None
    alarm_latency_s: float | None
    force_error_n: float | None
    force_direction_error_deg: float | None
    on_true_link: bool | None
    overlap: dict[str, Any]
    not_separated: str


class EventsDocument(TypedDict, total=False):
    """The whole events.json document: where the events came from, with which options, what was found.

    ``summary`` is summary.json (docs/reference.md), detection's figures before
    evaluation, the truth's after (`ftcollide.report.evaluate.evaluate`).
    """

    format: str
    source: dict[str, Any]
    options: dict[str, dict[str, Any]]
    derivatives: dict[str, Any]
    noise: dict[str, Any]
    thresholds: dict[str, float]
    geometry: dict[str, Any]
    baseline: dict[str, Any]
    delay: dict[str, Any]
    events: list[EventRecord]
    summary: dict[str, Any]


def _vec(v) -> list[float] | None:
    return None if v is None else [float(x) for x in np.asarray(v).ravel()]


def _num(x) -> float | None:
    return None if x is None else float(x)


def event_record(model: RobotModel, index: int, loc: Located, start_bias=None, causal: bool = False,
                 overlaps: tuple[int, ...] = ()) -> EventRecord:
    """One entry of ``events`` (docs/reference.md, "Formats").

    ``baseline`` is the tracked sensor baseline at the onset, relative to the
    bias taken at the start; ``bias`` is the sensor bias the event was
    computed with (start bias plus baseline), when the start bias is known.
    ``overlaps``: the indices of the events it overlapped (contacts cut from one detected event).
    """
    ev = loc.event
    point_link = None
    if loc.point is not None and loc.link is not None:
        b = model.body_index(loc.link)
        R, o = forward_kinematics(model, loc.q_peak[None])
        point_link = R[0, b].T @ (loc.point - o[0, b])
    ns = dict(loc.stamps_ns)
    for name, time in (("onset", ev.t_onset), ("peak", ev.t_peak), ("end", ev.t_end), ("alarm", ev.t_alarm)):
        if name not in ns and time is not None:  # (an event not located in a stream: its times to the ns)
            ns[name] = int(round(time * 1e9))
    alarm = {"t_alarm": ev.t_alarm} if causal else {}  # a causal run adds t_alarm
    alarm_ns = {"t_alarm_ns": ns["alarm"]} if causal and "alarm" in ns else {}
    record: EventRecord = {  # t_alarm, optional, is spliced in at its place in the order
        "id": f"e{index + 1}",
        "t_onset": ev.t_onset,
        "t_peak": ev.t_peak,
        "t_end": ev.t_end,
        **alarm,  # type: ignore[typeddict-item]
        "t_onset_ns": ns["onset"],
        "t_peak_ns": ns["peak"],
        "t_end_ns": ns["end"],
        **alarm_ns,
        "duration_s": ev.t_end - ev.t_onset,
        "peak_force": ev.peak_force_n,
        "force": _vec(loc.force_b),
        "moment": _vec(loc.moment_b),
        "pitch": loc.pitch_m,
        "samples": loc.samples,
        "link": loc.link,
        "case": loc.case,
        "point": _vec(loc.point),
        "point_link": _vec(point_link),
        "normal": _vec(loc.normal),
        "line_miss": _num(loc.line_miss_m),
        "reason": loc.reason,
        "point_lsq": _vec(loc.point_lsq),
        "lsq_conditioning": _num(loc.lsq_conditioning),
        "uncertainty_m": _num(loc.uncertainty_m),
        "link_probability": {k: float(v) for k, v in loc.link_probability.items()},
        "q_peak": _vec(loc.q_peak),
        "baseline": _vec(loc.baseline),
        "bias": None if start_bias is None or loc.baseline is None else _vec(np.asarray(start_bias) + loc.baseline),
    }
    if loc.located_from is not None:
        record["overlap"] = {"with": [f"e{i + 1}" for i in overlaps], "located_from": loc.located_from}
    if loc.not_separated is not None:
        record["not_separated"] = loc.not_separated
    return record


def build_report(
    model: RobotModel,
    timeline,
    detection: Detection,
    located: list[Located],
    source: dict,
    detect_options: DetectionOptions,
    locate_options: LocateOptions,
    start_bias=None,
    derivatives: dict | None = None,
) -> EventsDocument:
    """The whole ``events.json`` document (``timeline``: the log's `Timeline`, for its span).

    ``start_bias``: the sensor bias compensation started from (S), when known.
    ``derivatives``: how dq and ddq were estimated (`Tuning.as_dict`), when the
    log was compensated here; a causal one gives each event its ``t_alarm``.
    """
    causal = bool(derivatives and derivatives.get("causal"))
    index = {id(loc): i for i, loc in enumerate(located)}
    events = [event_record(model, i, loc, start_bias, causal,
                           tuple(index[id(o)] for o in loc.overlap_with if id(o) in index))
              for i, loc in enumerate(located)]
    extra = {"derivatives": derivatives} if derivatives else {}
    return {
        "format": FORMAT,
        "source": source,
        "options": {"detect": _options(detect_options), "locate": _options(locate_options)},
        **extra,  # type: ignore[typeddict-item]
        "noise": {"sigma": dict(zip(WRENCH_COLUMNS, map(float, detection.noise.sigma), strict=True)),
                  "source": detection.noise.source},
        "thresholds": {"on_n": detection.on_n, "off_n": detection.off_n, "band_n": detection.band_n},
        "geometry": surface_geometry(model),
        "baseline": {"mode": detection.baseline_mode,
                     "start_bias": _vec(None if start_bias is None else np.asarray(start_bias)),
                     "shifts": [sh.as_dict() for sh in detection.shifts]},
        "events": events,
        "summary": {
            "detected": len(events),
            "located": sum(e["point"] is not None for e in events),
            "duration_s": float(timeline.duration_s),
            "t_start": timeline.t0,
            "causal": causal,
            **extra,
        },
    }


def surface_geometry(model: RobotModel) -> dict:
    """What each link is located on: mesh triangles (their count) or primitives (their kinds)."""
    meshes = {b.name: sum(int(m.loaded.triangles.shape[0]) for m in b.collision_meshes)
              for b in model.bodies if b.collision_meshes}
    primitives = {b.name: [s.kind for s in b.surfaces] for b in model.bodies if b.surfaces}
    return {"meshes": meshes, "primitives": primitives}


def _options(opts) -> dict:
    d = asdict(opts)
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


VECTOR_FIELDS = ("force", "moment", "point", "point_link", "normal", "abs_error")
CSV_FIELDS = ("id", "t_onset", "t_peak", "t_end", "t_alarm", "duration_s", "peak_force", "force", "moment", "pitch",
              "samples", "link", "case", "point", "point_link", "normal", "line_miss", "uncertainty_m", "reason",
              "saturated", "t_onset_ns", "t_peak_ns", "t_end_ns", "t_alarm_ns")


TRUTH_FIELDS = ("truth_id", "distance_error", "abs_error", "latency_s", "alarm_latency_s", "on_true_link",
                "force_error_n", "force_direction_error_deg")


def mark_saturation(report: EventsDocument, intervals: list[tuple[int, float, float]] | None) -> None:
    """Give every event ``saturated`` (and ``saturation``: which axes, for how long) from the stretches a
    channel of the reading sat at the sensor's range (`ftcollide.stages.compensate.checks.SaturationTracker`);
    None: not known."""
    for e in report["events"]:
        if intervals is None:
            e["saturated"] = None
            continue
        hits = [(a, max(t0, e["t_onset"]), min(t1, e["t_end"])) for a, t0, t1 in intervals
                if t0 <= e["t_end"] and t1 >= e["t_onset"]]
        e["saturated"] = bool(hits)
        if hits:
            e["saturation"] = {"axes": [WRENCH_COLUMNS[a] for a in sorted({a for a, _, _ in hits})],
                               "duration_s": float(sum(t1 - t0 for _, t0, t1 in hits)),
                               "note": "the wrench was clipped: its point and force are degraded"}


def flat_rows(report: EventsDocument) -> tuple[list[str], list[list[Any]]]:
    """The events as a table: ``(header, rows)``, one row per event, vectors split into ``_x _y _z``
    columns (truth fields when evaluated); values as in the document (None where it has none)."""
    fields = CSV_FIELDS + (TRUTH_FIELDS if any("truth_id" in e for e in report["events"]) else ())
    header: list[str] = []
    for f in fields:
        header += [f"{f}_x", f"{f}_y", f"{f}_z"] if f in VECTOR_FIELDS else [f]
    rows = []
    for e in report["events"]:
        row: list[Any] = []
        for f in fields:
            v = e.get(f)
            row += list(v or [None, None, None]) if f in VECTOR_FIELDS else [v]  # type: ignore[call-overload]
        rows.append(row)
    return header, rows


def to_csv(report: EventsDocument) -> str:
    """events.csv: `flat_rows`, floats written to the last digit, an empty cell for None."""
    header, rows = flat_rows(report)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow(["" if v is None else (repr(v) if isinstance(v, float) else v) for v in row])
    return buf.getvalue()


def write_report(report: EventsDocument, json_path: str | Path, csv_path: str | Path | None = None) -> None:
    """Write events.json (and events.csv): both whole, or neither changed (both are renamed once both are written)."""
    text = json.dumps(report, indent=2, allow_nan=False) + "\n"
    with contextlib.ExitStack() as stack:
        j = stack.enter_context(atomic_path(json_path))
        j.write_text(text, encoding="utf-8")
        if csv_path is not None:
            c = stack.enter_context(atomic_path(csv_path))
            c.write_text(to_csv(report), encoding="utf-8")
