"""Detected events against a ground-truth table: matching, errors, detection figures.

Matching is one-to-one by time: an event and a true contact may pair when
the event's onset falls in ``[t_start − tolerance, t_end]``; among the
possible pairs the assignment maximizes the overlap of their intervals
(``scipy.optimize.linear_sum_assignment``). Unpaired events are false
alarms, unpaired contacts misses.

Position errors compare like with like. The robot moves during a contact,
so a point in B depends on when it is taken: when the truth gives the point
in its link's frame (``x_link y_link z_link``, as `ftcollide.sim.simulate`
writes), it is moved into B at the event's peak, the instant the estimate
is reported at; otherwise the truth's ``x y z`` are used as they are.

Errors per matched event: the absolute error per axis (m), the paper's
per-axis relative error ``|Δ|/|x_true|`` (undefined near a zero coordinate:
read it beside the Euclidean error), the Euclidean error (m), and that
error relative to the true point's distance from the sensor origin (say so
when quoting: published figures use undefined denominators). With a true
force: its magnitude error (N) and direction error (degrees).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
from scipy.optimize import linear_sum_assignment

from ..base.errors import InputError, check_input_file
from ..robot.kinematics import forward_kinematics
from ..robot.model import RobotModel
from ..stages.events import EventRecord, EventsDocument
from ..stages.geometry import line_distance

REQUIRED = ("event_id", "t_start", "t_end", "x", "y", "z")
FORCE_BINS_N = (0.0, 10.0, 20.0, 40.0, 80.0, np.inf)


@dataclass(frozen=True)
class Truth:
    rows: list[dict]
    source: str

    def __len__(self) -> int:
        return len(self.rows)


def read_truth(path: str | Path, model: RobotModel | None = None) -> Truth:
    """Read and check a ground-truth table (CSV or Parquet, docs/reference.md, "Formats").

    Raises:
        InputError: missing columns, non-numeric or non-finite values, t_end < t_start,
            duplicate ids, unknown links.
    """
    path = check_input_file(path, "a ground-truth table with a header (.csv or .parquet)")
    source = str(path)
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            table = pq.read_table(path)
        elif path.suffix.lower() == ".csv":
            table = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(
                column_types={"event_id": pa.string(), "link": pa.string()}))
        else:
            raise InputError(source, "", "a ground-truth table ending in .csv or .parquet")
    except (pa.ArrowInvalid, pa.ArrowException, OSError) as exc:
        if path.suffix.lower() == ".csv":
            _ragged_line(path, source)
        raise InputError(source, "", f"a readable table ({str(exc).splitlines()[0]})") from None
    missing = [c for c in REQUIRED if c not in table.column_names]
    if missing:
        raise InputError(source, "header", f"columns {', '.join(REQUIRED)}; missing {', '.join(missing)}")
    rows = table.to_pylist()
    place = (lambda i: f"line {i + 2}") if path.suffix.lower() == ".csv" else (lambda i: f"row {i + 1}")
    seen = set()
    numeric = ["t_start", "t_end", "x", "y", "z"] + [c for c in ("fx", "fy", "fz", "t_point", "x_link", "y_link",
                                                              "z_link") if c in table.column_names]
    for i, r in enumerate(rows):
        for c in numeric:
            v = r.get(c)
            if c in REQUIRED and (v is None or not isinstance(v, int | float) or not np.isfinite(v)):
                got = "an empty cell, or a text read as missing (nan, NULL, N/A …)" if v is None else repr(v)
                raise InputError(source, f"{place(i)} column {c}", f"a finite number, got {got}")
        if r["t_end"] < r["t_start"]:
            raise InputError(source, f"{place(i)} column t_end", f"t_end >= t_start ({r['t_start']!r})")
        key = str(r["event_id"])
        if key in seen:
            raise InputError(source, f"{place(i)} column event_id", f"unique ids, '{key}' repeats")
        seen.add(key)
        r["event_id"] = key
        if model is not None and r.get("link"):
            if r["link"] not in model.frames:
                raise InputError(source, f"{place(i)} column link",
                                 f"a link of the model ({', '.join(sorted(model.frames))}), got '{r['link']}'")
    return Truth(rows, source)


def _ragged_line(path: Path, source: str) -> None:
    """Name the first CSV line whose count of values differs from the header's (the reader says only which)."""
    import csv

    with open(path, newline="", encoding="utf-8-sig", errors="replace") as fh:
        rows = csv.reader(fh)
        header = next(rows, [])
        for line, row in enumerate(rows, start=2):
            if row and len(row) != len(header):
                raise InputError(source, f"line {line}", f"{len(header)} comma-separated values as in the header "
                                 f"({', '.join(header)}), got {len(row)}")


def match_events(events: list[EventRecord], truth: Truth, tolerance_s: float = 0.1) -> list[tuple[int, int]]:
    """One-to-one pairs (event index, truth index) by time, maximizing interval overlap."""
    if not events or not len(truth):
        return []
    E, T = len(events), len(truth)
    cost = np.full((E, T), 1e9)
    for i, e in enumerate(events):
        for j, tr in enumerate(truth.rows):
            if tr["t_start"] - tolerance_s <= e["t_onset"] <= tr["t_end"]:
                overlap = min(e["t_end"], tr["t_end"]) - max(e["t_onset"], tr["t_start"])
                cost[i, j] = -overlap + 1e-3 * abs(e["t_onset"] - tr["t_start"])
    rows, cols = linear_sum_assignment(cost)
    return [(int(i), int(j)) for i, j in zip(rows, cols, strict=True) if cost[i, j] < 1e8]


def true_point_at_peak(model, event, tr) -> np.ndarray:
    """The true point in B at the event's peak: from the link-frame truth and the event's ``q_peak`` when both exist."""
    p = np.array([tr["x"], tr["y"], tr["z"]], dtype=float)
    has_link_point = all(isinstance(tr.get(k), int | float) for k in ("x_link", "y_link", "z_link"))
    if model is None or event.get("q_peak") is None or not tr.get("link") or not has_link_point:
        return p
    body, T_body_link = model.frames[tr["link"]]
    R, o = forward_kinematics(model, np.asarray(event["q_peak"], dtype=float)[None])
    local = np.asarray(T_body_link)[:3, :3] @ [tr["x_link"], tr["y_link"], tr["z_link"]] + np.asarray(
        T_body_link)[:3, 3]
    return R[0, body] @ local + o[0, body]


def _stats(values) -> dict:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"median": None, "p95": None, "max": None}
    return {"median": float(np.median(v)), "p95": float(np.quantile(v, 0.95)), "max": float(v.max())}


def body_name(model: RobotModel | None, link: str | None) -> str | None:
    """The body a link belongs to: links that fixed joints join into one body count as that body."""
    if model is None or not link or link not in model.frames:
        return link
    return model.bodies[model.frames[link][0]].name


def same_body(model: RobotModel | None, a: str | None, b: str | None) -> bool:
    """Whether two link names are the same rigid body (e.g. ``panda_hand`` and ``panda_link7``)."""
    return a is not None and b is not None and body_name(model, a) == body_name(model, b)


def truth_time_warning(truth: Truth, t_first: float | None, t_last: float | None) -> str | None:
    """A warning when no true contact falls within the log's time span: the two use different time bases.

    Seconds from the start of a recording against a bag's epoch stamps is the
    usual cause; every event would otherwise be a false alarm and every
    contact a miss, without a word.
    """
    if not truth.rows or t_first is None or t_last is None:
        return None
    starts = [float(r["t_start"]) for r in truth.rows]
    ends = [float(r["t_end"]) for r in truth.rows]
    if any(e >= t_first and s <= t_last for s, e in zip(starts, ends, strict=True)):
        return None
    hint = ""
    if t_first > 1e8 > max(ends):
        hint = ": the log's times look like seconds since the epoch and the truth's like seconds from its start"
    elif max(ends) > 1e8 > t_first:
        hint = ": the truth's times look like seconds since the epoch and the log's like seconds from its start"
    return (f"{truth.source}: none of its {len(truth.rows)} true contacts "
            f"(t {min(starts):.10g} to {max(ends):.10g} s) falls within the log's time span "
            f"({t_first:.10g} to {t_last:.10g} s){hint}; every event counts as a false alarm and every contact "
            "as missed")


OFF_SURFACE_M = 0.03  # a true contact farther than this from every link's surface is not on this arm
OFF_LINE_M = 0.05  # ... farther than this from its event's line of action is not that event's contact
FAR_ERROR_M = 0.1  # a matched point this far from the truth's: the truth is likely another log's


def surface_distance(model: RobotModel, q: np.ndarray, point: np.ndarray) -> float:
    """How far ``point`` (in B, m) is from the nearest outer surface of any body at the joint positions ``q``:
    its primitives, and its collision meshes' triangles."""
    import trimesh.triangles

    from ..stages.geometry import signed_distance

    R, o = forward_kinematics(model, np.asarray(q, dtype=float)[None])
    best = np.inf
    for b, body in enumerate(model.bodies):
        local = R[0, b].T @ (np.asarray(point, dtype=float) - o[0, b])  # in the body's frame
        for s in body.surfaces:
            T = np.asarray(s.pose)
            p = T[:3, :3].T @ (local - T[:3, 3])
            best = min(best, abs(float(signed_distance(s.kind, p, s.radius, s.length, s.size))))
        for ref in body.collision_meshes:
            T = np.asarray(ref.pose)
            tris = ref.loaded.triangles
            p = T[:3, :3].T @ (local - T[:3, 3])
            near = trimesh.triangles.closest_point(tris, np.broadcast_to(p, (tris.shape[0], 3)))
            best = min(best, float(np.linalg.norm(near - p, axis=1).min()))
    return best


def truth_fit_warning(truth: Truth, events: list, pairs: list[tuple[int, int]], model: RobotModel | None,
                      span: tuple[float | None, float | None] | None) -> str | None:
    """A warning when the truth looks like another log's: contacts outside the log's span, off their event's
    line of action (a contact's force passes through its point, whatever surface it was located on), off every
    link's surface at their time, or mostly without an event near them (None when none of these holds;
    `truth_time_warning` says it when no contact at all falls within the span)."""
    rows, n = truth.rows, len(truth.rows)
    if n == 0:
        return None
    said = []
    if span is not None and span[0] is not None and span[1] is not None:
        outside = [r for r in rows if float(r["t_end"]) < span[0] or float(r["t_start"]) > span[1]]
        if 0 < len(outside) < n:
            said.append(f"{len(outside)} of its {n} true contacts fall outside the log's time span "
                        f"({span[0]:.10g} to {span[1]:.10g} s)")
    lines, off = [], []
    for i, j in pairs:
        e, tr = events[i], rows[j]
        if not all(isinstance(tr.get(k), int | float) for k in ("x", "y", "z")):
            continue
        p_true = true_point_at_peak(model, e, tr)
        if e.get("force") is not None and e.get("moment") is not None and not e.get("saturated"):
            lines.append(line_distance(p_true, e["force"], e["moment"]))
        has_link_point = all(isinstance(tr.get(k), int | float) for k in ("x_link", "y_link", "z_link"))
        if model is not None and e.get("q_peak") is not None and not has_link_point:  # (a link point is on it)
            off.append(surface_distance(model, np.asarray(e["q_peak"]), p_true))
    for figures, limit, what in ((lines, OFF_LINE_M, "their event's line of action"),
                                 (off, OFF_SURFACE_M, "every link's surface at their event's peak")):
        far = [d for d in figures if d > limit]
        if far:
            said.append(f"{len(far)} of its {len(figures)} matched true contacts {_lie(far)} off {what}")
    dist = [events[i]["distance_error"] for i, _ in pairs if events[i].get("distance_error") is not None]
    far_points = [d for d in dist if d > FAR_ERROR_M]
    if far_points and not lines:
        said.append(f"{len(far_points)} of the matched events' points {_lie(far_points)} from the truth's")
    missed = n - len({j for _, j in pairs})
    if n >= 2 and 2 * missed > n and 2 * (len(events) - len(pairs)) > len(events):
        said.append(f"{missed} of its {n} true contacts have no event near them, and {len(events) - len(pairs)} of "
                    f"the {len(events)} events no true contact")
    if not said:
        return None
    return (f"{truth.source} may belong to another log: " + "; ".join(said) + ": check that the truth table is "
            "this recording's, in its time base and its base frame (its errors are not the method's)")


def _lie(distances: list[float]) -> str:
    """``lies 508 mm`` or ``lie 120 to 631 mm``, of distances in m."""
    if len(distances) == 1:
        return f"lies {1000 * distances[0]:.0f} mm"
    return f"lie {1000 * min(distances):.0f} to {1000 * max(distances):.0f} mm"


def evaluate(report: EventsDocument, truth: Truth, model: RobotModel | None = None, tolerance_s: float = 0.1,
             span: tuple[float | None, float | None] | None = None) -> EventsDocument:
    """The events document evaluated against the truth: each event with its truth fields, and the summary
    of summary.json. ``report`` itself is left as it was.

    Args:
        report: an events.json document.
        truth: the ground truth.
        model: the robot, to move link-frame truth to each event's peak (its ``q_peak``).
        span: the log's first and last time; truth outside it gives the summary a warning.

    Returns:
        A new document: the events gain ``truth_id``, ``abs_error``, …; ``summary`` is replaced.
    """
    report = copy.deepcopy(report)
    events = report["events"]
    pairs = match_events(events, truth, tolerance_s)
    matched_truth = {j for _, j in pairs}
    sensor_origin = np.asarray(model.sensor.T_B_S)[:3, 3] if model is not None else np.zeros(3)
    for e in events:
        e.update({"truth_id": None, "abs_error": None, "rel_error": None, "distance_error": None,
                  "distance_error_rel_range": None, "latency_s": None, "alarm_latency_s": None, "force_error_n": None,
                  "force_direction_error_deg": None, "on_true_link": None})
    latencies, alarms, dist, rel_rows = [], [], [], []
    per_link: dict[str, list[float]] = {}
    per_force: dict[str, list[float]] = {}
    on_link = 0
    with_link = 0
    for i, j in pairs:
        e, tr = events[i], truth.rows[j]
        e["truth_id"] = tr["event_id"]
        e["latency_s"] = e["t_onset"] - tr["t_start"]
        latencies.append(e["latency_s"])
        if e.get("t_alarm") is not None:  # causal runs: when a monitor would have fired
            e["alarm_latency_s"] = e["t_alarm"] - tr["t_start"]
            alarms.append(e["alarm_latency_s"])
        true_f = np.array([tr.get("fx"), tr.get("fy"), tr.get("fz")], dtype=float) \
            if all(isinstance(tr.get(k), int | float) for k in ("fx", "fy", "fz")) else None
        if true_f is not None:
            est = np.asarray(e["force"])
            e["force_error_n"] = float(np.linalg.norm(est) - np.linalg.norm(true_f))
            cos = est @ true_f / max(np.linalg.norm(est) * np.linalg.norm(true_f), 1e-300)
            e["force_direction_error_deg"] = float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
        if tr.get("link"):
            with_link += 1
            e["on_true_link"] = same_body(model, e["link"], tr["link"])
            on_link += bool(e["on_true_link"])
        if e["point"] is None:
            continue
        p_true = true_point_at_peak(model, e, tr)
        d = np.asarray(e["point"]) - p_true
        e["abs_error"] = [float(x) for x in np.abs(d)]
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = np.abs(d) / np.abs(p_true)
        e["rel_error"] = [float(x) if np.isfinite(x) else None for x in rel]
        e["distance_error"] = float(np.linalg.norm(d))
        e["distance_error_rel_range"] = float(np.linalg.norm(d)) / max(float(np.linalg.norm(p_true - sensor_origin)),
                                                                       1e-9)
        dist.append(e["distance_error"])
        rel_rows.append(rel)
        key = body_name(model, tr.get("link")) or e["link"] or "?"
        per_link.setdefault(key, []).append(float(np.linalg.norm(d)))
        mag = np.linalg.norm(true_f) if true_f is not None else e["peak_force"]
        k = int(np.searchsorted(FORCE_BINS_N, mag, side="right") - 1)
        label = f"{FORCE_BINS_N[k]:g}-{FORCE_BINS_N[k + 1]:g} N" if np.isfinite(FORCE_BINS_N[k + 1]) \
            else f">= {FORCE_BINS_N[k]:g} N"
        per_force.setdefault(label, []).append(float(np.linalg.norm(d)))
    detected, matched = len(events), len(pairs)
    duration = report["summary"]["duration_s"]
    rel_max = None
    if rel_rows:
        stack = np.vstack(rel_rows)
        rel_max = [float(np.nanmax(np.where(np.isfinite(stack[:, k]), stack[:, k], np.nan)))
                   if np.isfinite(stack[:, k]).any() else None for k in range(3)]
    summary = {
        "detected": detected,
        "matched": matched,
        "missed": len(truth) - len(matched_truth),
        "false_alarms": detected - matched,
        "precision": matched / detected if detected else None,
        "recall": matched / len(truth) if len(truth) else None,
        "false_alarms_per_hour": (detected - matched) / (duration / 3600.0) if duration > 0 else None,
        "latency_s": _stats(latencies),
        "alarm_latency_s": _stats(alarms),
        "distance_error_m": _stats(dist),
        "rel_error_max": rel_max,
        "link_accuracy": on_link / with_link if with_link else None,
        "located": sum(e["point"] is not None for e in events),
        "duration_s": duration,
        "truth": truth.source,
        "causal": bool(report["summary"].get("causal", False)),
        "by_link": {k: {"n": len(v), **_stats(v)} for k, v in sorted(per_link.items())},
        "by_force": {k: {"n": len(v), **_stats(v)} for k, v in per_force.items()},
        "missed_ids": [tr["event_id"] for j, tr in enumerate(truth.rows) if j not in matched_truth],
    }
    if report.get("derivatives"):
        summary["derivatives"] = report["derivatives"]
    if "model_fit" in report["summary"]:  # measured on the log, not on the truth: kept
        summary["model_fit"] = report["summary"]["model_fit"]
    mismatch = truth_time_warning(truth, *span) if span is not None else None
    if mismatch is None:
        mismatch = truth_fit_warning(truth, events, pairs, model, span)
    if "wrench_delay_s" in report["summary"]:
        summary["wrench_delay_s"] = report["summary"]["wrench_delay_s"]
    warnings = [*report["summary"].get("warnings", []), *([mismatch] if mismatch else [])]
    if warnings:
        summary["warnings"] = warnings
    report["summary"] = summary
    return report
