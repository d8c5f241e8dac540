"""The output folder of `collide run` / `collide report`: what a safety engineer hands to a customer.

- ``events.json`` / ``events.csv``: the event report (with truth fields when a truth table is given);
- ``summary.json``: the detection and error figures (also embedded in events.json);
- ``report.md`` and a self-contained ``report.html`` (figures embedded as PNG, no network);
- ``annotations.csv``: start, end, label per event, for plotting tools;
- ``events.mcap``: the residual wrench as a channel, each event as a record shaped like
  Foxglove's Event (start, end, metadata) and scene markers (contact point, line of
  action), to replay beside the original bag.

Every file is written whole (temporary name, then rename); the same inputs
give the same bytes (no timestamps, seeded randomness, fixed key order).
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
from pathlib import Path

import numpy as np

from .atomic import atomic_path, write_text_atomic
from .events import to_csv
from .kinematics import forward_kinematics
from .model import RobotModel

MAX_EVENT_FIGURES = 12


def _fmt(v, digits: int = 3) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def _mm(v) -> str:
    return "–" if v is None else f"{1000 * v:.1f}"


# ---------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------
def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, metadata={"Software": None})
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def timeline_figure(timeline, report: dict, truth_rows: list[dict] | None) -> bytes:
    """The residual's |f| and |m| over the log (largest per time bin) with the levels and events."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, fnorm, mnorm = timeline.series()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 5.5), sharex=True)
    ax1.plot(t, fnorm, lw=0.6, color="#1f4e79", label="|f| residual")
    th = report["thresholds"]
    ax1.axhline(th["on_n"], color="#c0392b", lw=0.8, ls="--", label=f"on {th['on_n']:.2f} N")
    ax1.axhline(th["off_n"], color="#e67e22", lw=0.8, ls=":", label=f"off {th['off_n']:.2f} N")
    ax2.plot(t, mnorm, lw=0.6, color="#145a32", label="|m| residual (about S)")
    for ax in (ax1, ax2):
        for e in report["events"]:
            ax.axvspan(e["t_onset"], e["t_end"], color="#f5b041", alpha=0.35, lw=0)
        for tr in truth_rows or []:
            ax.axvspan(tr["t_start"], tr["t_end"], ymin=0, ymax=0.06, color="#7d3c98", alpha=0.8, lw=0)
    ax1.set_ylabel("force [N]")
    ax2.set_ylabel("moment [N·m]")
    ax2.set_xlabel("t [s] (log time base)")
    ax1.legend(loc="upper right", fontsize=8)
    ax2.legend(loc="upper right", fontsize=8)
    ax1.set_title("Residual after compensation; detected events shaded" +
                  ("; true contacts as purple bars" if truth_rows else ""), fontsize=10)
    fig.tight_layout()
    return _png(fig)


def _cylinder_mesh(s, T_B_body, n=16):
    """Wireframe lines of an axial primitive (or a box / sphere outline) in B."""
    lines = []
    R = T_B_body[:3, :3] @ s.pose[:3, :3]
    o = T_B_body[:3, :3] @ s.pose[:3, 3] + T_B_body[:3, 3]
    a = np.linspace(0, 2 * np.pi, n + 1)
    if s.kind in ("cylinder", "capsule"):
        for z in (-0.5 * s.length, 0.5 * s.length):
            ring = np.column_stack([s.radius * np.cos(a), s.radius * np.sin(a), np.full(a.size, z)])
            lines.append(ring @ R.T + o)
        for ang in a[:-1:2]:
            seg = np.array([[s.radius * np.cos(ang), s.radius * np.sin(ang), -0.5 * s.length],
                            [s.radius * np.cos(ang), s.radius * np.sin(ang), 0.5 * s.length]])
            lines.append(seg @ R.T + o)
    elif s.kind == "sphere":
        for plane in range(3):
            ring = np.zeros((a.size, 3))
            ring[:, plane] = s.radius * np.cos(a)
            ring[:, (plane + 1) % 3] = s.radius * np.sin(a)
            lines.append(ring @ R.T + o)
    else:
        hx, hy, hz = 0.5 * np.asarray(s.size)
        corners = np.array([[x, y, z] for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)])
        for i in range(8):
            for j in range(i + 1, 8):
                if np.sum(np.abs(corners[i] - corners[j]) > 1e-12) == 1:
                    lines.append(corners[[i, j]] @ R.T + o)
    return lines


def event_figure(model: RobotModel, q_peak: np.ndarray, event: dict, true_point) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    R, o = forward_kinematics(model, q_peak[None])
    fig = plt.figure(figsize=(5.2, 5.0))
    ax = fig.add_subplot(111, projection="3d")
    wires: dict[str, list[np.ndarray]] = {"#c0392b": [], "#7f8c8d": []}
    for b, body in enumerate(model.bodies):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R[0, b], o[0, b]
        color = "#c0392b" if body.name == event["link"] else "#7f8c8d"
        wires[color] += [seg for s in body.surfaces for seg in _cylinder_mesh(s, T)]
    for color, segs in wires.items():  # one collection per colour: far faster than a plot call per segment
        if segs:
            ax.add_collection3d(Line3DCollection(segs, colors=color, linewidths=0.6))
    f, m = np.asarray(event["force"]), np.asarray(event["moment"])
    if np.linalg.norm(f) > 0:
        e = f / np.linalg.norm(f)
        r0 = np.cross(f, m) / (f @ f)
        centre = np.asarray(event["point"]) if event["point"] is not None else r0
        line = centre + np.array([-0.5, 0.5])[:, None] * e
        ax.plot(line[:, 0], line[:, 1], line[:, 2], color="#2874a6", lw=1.2, label="line of action")
        ax.quiver(*(centre - 0.15 * e), *(0.12 * e), color="#2874a6", arrow_length_ratio=0.3)
    if event["point"] is not None:
        ax.scatter(*event["point"], color="#e67e22", s=40, label="estimated point", depthshade=False)
    if true_point is not None:
        ax.scatter(*true_point, color="#7d3c98", s=40, marker="x", label="true point", depthshade=False)
    allp = o[0]
    span = max(0.35, float(np.ptp(allp, axis=0).max()) * 0.7)
    mid = allp.mean(axis=0)
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(max(-0.05, mid[2] - span), mid[2] + span)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"{event['id']} at t = {event['t_peak']:.3f} s: {event['link'] or 'no point'}", fontsize=9)
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    return _png(fig)


def error_figure(report: dict) -> bytes | None:
    errs = [e["distance_error"] for e in report["events"] if e.get("distance_error") is not None]
    lat = [e["latency_s"] for e in report["events"] if e.get("latency_s") is not None]
    if not errs and not lat:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.2))
    if errs:
        a1.hist(np.asarray(errs) * 1000, bins=min(30, max(5, len(errs))), color="#1f4e79")
    a1.set_xlabel("position error [mm] (Euclidean)")
    a1.set_ylabel("events")
    if lat:
        a2.hist(np.asarray(lat) * 1000, bins=min(30, max(5, len(lat))), color="#145a32")
    a2.set_xlabel("detection latency [ms] (onset − true start)")
    fig.tight_layout()
    return _png(fig)


# ---------------------------------------------------------------------------
# documents
# ---------------------------------------------------------------------------
def _summary_rows(summary: dict) -> list[tuple[str, str]]:
    rows = [("detected events", _fmt(summary.get("detected"))),
            ("located (with a point)", _fmt(summary.get("located"))),
            ("log duration", f"{summary.get('duration_s', 0):.2f} s")]
    if "matched" in summary:
        lat, dist = summary["latency_s"], summary["distance_error_m"]
        rows += [
            ("true contacts matched / missed", f"{summary['matched']} / {summary['missed']}"),
            ("false alarms", f"{summary['false_alarms']} ({_fmt(summary['false_alarms_per_hour'], 1)} per hour)"),
            ("precision / recall", f"{_fmt(summary['precision'])} / {_fmt(summary['recall'])}"),
            ("detection latency median / p95 / max",
             f"{_mm(lat['median'])} / {_mm(lat['p95'])} / {_mm(lat['max'])} ms"),
            ("position error median / p95 / max (Euclidean)",
             f"{_mm(dist['median'])} / {_mm(dist['p95'])} / {_mm(dist['max'])} mm"),
            ("per-axis relative error max (x, y, z; the paper's measure)",
             ", ".join("–" if v is None else f"{100 * v:.1f} %" for v in (summary["rel_error_max"] or [None] * 3))),
            ("share of matched events on the true link", _fmt(summary["link_accuracy"])),
        ]
    return rows


def _event_rows(report: dict) -> tuple[list[str], list[list[str]]]:
    truth = any(e.get("truth_id") is not None for e in report["events"])
    head = ["id", "onset [s]", "peak [N]", "link", "case", "point in B [m]", "1σ [mm]"]
    if truth:
        head += ["truth", "error [mm]", "latency [ms]"]
    body = []
    for e in report["events"]:
        pt = "–" if e["point"] is None else " ".join(f"{v:+.4f}" for v in e["point"])
        row = [e["id"], f"{e['t_onset']:.3f}", f"{e['peak_force']:.1f}", e["link"] or "–",
               e["case"] + (f" ({e['reason']})" if e.get("reason") else ""), pt, _mm(e["uncertainty_m"])]
        if truth:
            row += [e.get("truth_id") or "false alarm", _mm(e.get("distance_error")),
                    "–" if e.get("latency_s") is None else f"{1000 * e['latency_s']:.1f}"]
        body.append(row)
    return head, body


def markdown(report: dict) -> str:
    s = report["summary"]
    lines = ["# collide report", "",
             f"Input: `{report['source']['input']}` ({report['source']['kind']}); model: `{report['source']['model']}`"]
    if s.get("truth"):
        lines.append(f"Ground truth: `{s['truth']}`")
    lines += ["", "## Summary", "", "| figure | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in _summary_rows(s)]
    head, body = _event_rows(report)
    lines += ["", "## Events", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    if s.get("missed_ids"):
        lines += ["", "Missed true contacts: " + ", ".join(s["missed_ids"])]
    for name, key in (("By link", "by_link"), ("By force", "by_force")):
        if s.get(key):
            lines += ["", f"## Position error {name.lower()}", "", "| | n | median [mm] | p95 [mm] | max [mm] |",
                      "|---|---|---|---|---|"]
            lines += [f"| {k} | {v['n']} | {_mm(v['median'])} | {_mm(v['p95'])} | {_mm(v['max'])} |"
                      for k, v in s[key].items()]
    th, noise = report["thresholds"], report["noise"]
    lines += ["", "## Method", "",
              f"Thresholds on |f|: on {th['on_n']:.3f} N, off {th['off_n']:.3f} N (noise: {noise['source']}). "
              "Positions are in the base frame B at each event's peak; errors are Euclidean, and the per-axis "
              "relative error |Δ|/|x_true| is given because the paper uses it (it is undefined near a zero "
              "coordinate).", ""]
    return "\n".join(lines)


def html_document(report: dict, figures: list[tuple[str, bytes]]) -> str:
    s = report["summary"]
    esc = html.escape
    parts = ["<!doctype html><html lang='en'><head><meta charset='utf-8'><title>collide report</title>",
             "<style>body{font-family:system-ui,sans-serif;margin:2em;max-width:1150px;color:#222}"
             "table{border-collapse:collapse;margin:1em 0;font-size:14px}td,th{border:1px solid #ccc;"
             "padding:4px 8px;text-align:left}th{background:#f2f2f2}img{max-width:100%}"
             ".figs{display:flex;flex-wrap:wrap;gap:8px}.figs img{width:360px}</style></head><body>",
             "<h1>collide report</h1>",
             f"<p>Input <code>{esc(report['source']['input'])}</code> ({esc(report['source']['kind'])}), "
             f"model <code>{esc(report['source']['model'])}</code>"
             + (f", ground truth <code>{esc(s['truth'])}</code>" if s.get("truth") else "") + ".</p>",
             "<h2>Summary</h2><table>"]
    parts += [f"<tr><th>{esc(k)}</th><td>{esc(v)}</td></tr>" for k, v in _summary_rows(s)]
    parts.append("</table>")
    head, body = _event_rows(report)
    parts.append("<h2>Events</h2><table><tr>" + "".join(f"<th>{esc(h)}</th>" for h in head) + "</tr>")
    parts += ["<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in body]
    parts.append("</table>")
    timeline = [f for f in figures if f[0] == "timeline"]
    others = [f for f in figures if f[0] not in ("timeline", "errors")]
    errors = [f for f in figures if f[0] == "errors"]
    for name, png in timeline + errors:
        parts.append(f"<h2>{'Residual over time' if name == 'timeline' else 'Error distributions'}</h2>"
                     f"<img alt='{name}' src='data:image/png;base64,{base64.b64encode(png).decode()}'>")
    if others:
        parts.append("<h2>Events in the robot's pose</h2><p>Link surfaces in grey (the located link in red), "
                     "the line of action in blue, the estimated point orange, the true point purple.</p>"
                     "<div class='figs'>")
        parts += [f"<img alt='{esc(n)}' src='data:image/png;base64,{base64.b64encode(p).decode()}'>"
                  for n, p in others]
        parts.append("</div>")
    parts.append("<p style='color:#777;font-size:12px'>Positions in the base frame B at each event's peak. "
                 "Errors are Euclidean; the per-axis relative error is the paper's measure and is undefined "
                 "near a zero coordinate.</p></body></html>")
    return "\n".join(parts)


def annotations_csv(report: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["start", "end", "label"])
    for e in report["events"]:
        label = f"{e['id']} {e['link'] or 'no point'} {e['peak_force']:.0f} N"
        w.writerow([repr(e["t_onset"]), repr(e["t_end"]), label])
    return buf.getvalue()


def _stamp(t: float) -> dict:
    ns = int(round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _residual_chunks(path: Path):
    import pyarrow.parquet as pq

    from .ingest import WRENCH_COLUMNS

    for batch in pq.ParquetFile(path).iter_batches(batch_size=65536, columns=["t", *WRENCH_COLUMNS]):
        yield (batch.column(0).to_numpy(), np.stack([batch.column(k + 1).to_numpy() for k in range(6)]))


def _residual_source(residual_path: Path | None, model: RobotModel | None):
    """``(t, residual)`` chunks of a residual table (Parquet read directly), or of a raw log compensated again."""
    if residual_path is None:
        return ()
    from .stream import is_residual_table, residual_chunks

    if Path(residual_path).suffix.lower() in (".parquet", ".pq") and is_residual_table(residual_path):
        return _residual_chunks(residual_path)
    if model is None:
        raise ValueError("a raw log or CSV residual table needs the model to be read")
    return ((t, w) for t, _q, w in residual_chunks(residual_path, model))


def write_mcap(path: Path, report: dict, residual_path: Path | None, model: RobotModel | None = None) -> None:
    """events.mcap: the residual wrench (streamed from ``residual_path``), events, scene markers.

    ``residual_path`` is a residual table or a raw log (compensated again with the default options, with
    ``model``); None leaves the residual channel empty.
    """
    from mcap.writer import Writer

    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="collide")
        obj = json.dumps({"type": "object"}).encode()
        wrench_schema = w.register_schema("collide.WrenchStamped", "jsonschema", obj)
        event_schema = w.register_schema("foxglove.Event", "jsonschema", obj)
        scene_schema = w.register_schema("foxglove.SceneUpdate", "jsonschema", obj)
        ch_w = w.register_channel("/collide/residual", "json", wrench_schema)
        ch_e = w.register_channel("/collide/events", "json", event_schema)
        ch_s = w.register_channel("/collide/markers", "json", scene_schema)
        for t, residual_s in _residual_source(residual_path, model):
            for i in range(t.size):
                ns = int(round(t[i] * 1e9))
                r = residual_s[:, i].tolist()
                msg = {"header": {"stamp": _stamp(t[i]), "frame_id": "sensor"},
                       "wrench": {"force": {"x": r[0], "y": r[1], "z": r[2]},
                                  "torque": {"x": r[3], "y": r[4], "z": r[5]}}}
                w.add_message(ch_w, log_time=ns, publish_time=ns, data=json.dumps(msg).encode())
        for e in report["events"]:
            ns = int(round(e["t_onset"] * 1e9))
            meta = {k: str(e.get(k)) for k in ("id", "link", "case", "peak_force", "truth_id", "distance_error")}
            w.add_message(ch_e, log_time=ns, publish_time=ns, data=json.dumps(
                {"start": _stamp(e["t_onset"]), "end": _stamp(e["t_end"]), "metadata": meta}).encode())
            if e["point"] is None:
                continue
            p = e["point"]
            f = np.asarray(e["force"])
            direction = f / max(np.linalg.norm(f), 1e-300)
            a, b = np.asarray(p) - 0.3 * direction, np.asarray(p) + 0.1 * direction
            pose = {"position": {"x": p[0], "y": p[1], "z": p[2]}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}
            entity = {
                "timestamp": _stamp(e["t_peak"]), "frame_id": "base", "id": e["id"],
                "lifetime": _stamp(max(e["t_end"] - e["t_peak"], 0.5)), "frame_locked": False, "metadata": [],
                "spheres": [{"pose": pose, "size": {"x": 0.02, "y": 0.02, "z": 0.02},
                             "color": {"r": 1.0, "g": 0.5, "b": 0.0, "a": 1.0}}],
                "lines": [{"type": 0, "pose": {"position": {"x": 0, "y": 0, "z": 0},
                                               "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
                           "thickness": 0.004, "scale_invariant": False,
                           "points": [{"x": a[0], "y": a[1], "z": a[2]}, {"x": b[0], "y": b[1], "z": b[2]}],
                           "color": {"r": 0.16, "g": 0.45, "b": 0.65, "a": 1.0}, "colors": [], "indices": []}],
                "arrows": [], "cubes": [], "cylinders": [], "triangles": [], "texts": [], "models": [],
            }
            ns_peak = int(round(e["t_peak"] * 1e9))
            w.add_message(ch_s, log_time=ns_peak, publish_time=ns_peak,
                          data=json.dumps({"deletions": [], "entities": [entity]}).encode())
        w.finish()


def write_outputs(out_dir: str | Path, report: dict, model: RobotModel, timeline,
                  truth_rows: list[dict] | None = None, mcap: bool = True,
                  residual_path: Path | None = None) -> list[Path]:
    """Write the report folder; returns the files written.

    Args:
        timeline: the log's `pipeline.stream.Timeline` (the residual's envelope over time).
        residual_path: the residual table or the raw log, streamed into events.mcap's residual channel.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures = [("timeline", timeline_figure(timeline, report, truth_rows))]
    truth_by_id = {tr["event_id"]: tr for tr in truth_rows or []}
    from .evaluate import true_point_at_peak

    for e in report["events"][:MAX_EVENT_FIGURES]:
        tr = truth_by_id.get(e.get("truth_id"))
        true_p = true_point_at_peak(model, e, tr) if tr else None
        figures.append((e["id"], event_figure(model, np.asarray(e["q_peak"]), e, true_p)))
    err_png = error_figure(report)
    if err_png is not None:
        figures.append(("errors", err_png))
    written = []

    def text(name: str, content: str) -> None:
        write_text_atomic(out / name, content)
        written.append(out / name)

    text("events.json", json.dumps(report, indent=2, allow_nan=False) + "\n")
    text("events.csv", to_csv(report))
    text("summary.json", json.dumps(report["summary"], indent=2, allow_nan=False) + "\n")
    text("report.md", markdown(report))
    text("report.html", html_document(report, figures))
    text("annotations.csv", annotations_csv(report))
    if mcap:
        write_mcap(out / "events.mcap", report, residual_path, model)
        written.append(out / "events.mcap")
    return written
