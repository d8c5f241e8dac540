"""The report's documents: report.md, the self-contained report.html, and annotations.csv."""

from __future__ import annotations

import base64
import csv
import html
import io


def _fmt(v, digits: int = 3) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def _mm(v) -> str:
    return "–" if v is None else f"{1000 * v:.1f}"


def summary_rows(summary: dict) -> list[tuple[str, str]]:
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


def event_rows(report: dict) -> tuple[list[str], list[list[str]]]:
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


def baseline_rows(report: dict) -> tuple[list[str], list[list[str]]]:
    """The baseline shifts and payload changes, as a table."""
    head = ["kind", "from [s]", "recognized [s]", "what"]
    rows = []
    for sh in (report.get("baseline") or {}).get("shifts", []):
        if sh["kind"] == "payload":
            com = ", ".join(f"{1000 * v:.1f}" for v in sh["com_m"])
            what = (f"{'taken up' if sh['mass_kg'] > 0 else 'put down'}: {abs(sh['mass_kg']):.3f} kg on {sh['link']}, "
                    f"centre of mass ({com}) mm; carried after: {sh['carried_kg']:.3f} kg")
        else:
            d = sh["delta"]
            what = (f"force ({d[0]:+.2f}, {d[1]:+.2f}, {d[2]:+.2f}) N, moment ({d[3]:+.3f}, {d[4]:+.3f}, "
                    f"{d[5]:+.3f}) N·m")
        rows.append([sh["kind"], f"{sh['t_start']:.3f}", f"{sh['t_detected']:.3f}", what])
    return head, rows


def geometry_sentence(report: dict) -> str:
    """Which links' contacts were located on mesh triangles and which on primitives."""
    g = report.get("geometry") or {}
    parts = []
    if g.get("meshes"):
        parts.append("on their collision meshes' triangles: " + ", ".join(
            f"{name} ({n:,} triangles)" for name, n in g["meshes"].items()))
    if g.get("primitives"):
        parts.append("on surface primitives: " + ", ".join(
            f"{name} ({', '.join(kinds)})" for name, kinds in g["primitives"].items()))
    return ("Contacts are located " + "; ".join(parts) + ".") if parts else ""


def markdown(report: dict) -> str:
    s = report["summary"]
    lines = ["# collide report", "",
             f"Input: `{report['source']['input']}` ({report['source']['kind']}); model: `{report['source']['model']}`"]
    if s.get("truth"):
        lines.append(f"Ground truth: `{s['truth']}`")
    lines += ["", "## Summary", "", "| figure | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in summary_rows(s)]
    head, body = event_rows(report)
    lines += ["", "## Events", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    if s.get("missed_ids"):
        lines += ["", "Missed true contacts: " + ", ".join(s["missed_ids"])]
    head, rows = baseline_rows(report)
    if rows:
        lines += ["", "## Baseline shifts and payloads (not collisions)", "", "| " + " | ".join(head) + " |",
                  "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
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
              "coordinate).", "", geometry_sentence(report), ""]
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
    parts += [f"<tr><th>{esc(k)}</th><td>{esc(v)}</td></tr>" for k, v in summary_rows(s)]
    parts.append("</table>")
    head, body = event_rows(report)
    parts.append("<h2>Events</h2><table><tr>" + "".join(f"<th>{esc(h)}</th>" for h in head) + "</tr>")
    parts += ["<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in body]
    parts.append("</table>")
    head, rows = baseline_rows(report)
    if rows:
        parts.append("<h2>Baseline shifts and payloads (not collisions)</h2><table><tr>"
                     + "".join(f"<th>{esc(h)}</th>" for h in head) + "</tr>")
        parts += ["<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in rows]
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
    if geometry_sentence(report):
        parts.append(f"<p>{esc(geometry_sentence(report))}</p>")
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
