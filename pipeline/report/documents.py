"""The report's documents: report.md, the self-contained report.html, and annotations.csv."""

from __future__ import annotations

import base64
import csv
import html
import io
from typing import Any

from ..stages.events import EventsDocument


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
            ("onset error median / p95 / max (not an alarm latency)",
             f"{_mm(lat['median'])} / {_mm(lat['p95'])} / {_mm(lat['max'])} ms"),
            *([("alarm latency median / p95 / max (causal: t_alarm − true start)",
                f"{_mm(al['median'])} / {_mm(al['p95'])} / {_mm(al['max'])} ms")]
              if (al := summary.get("alarm_latency_s")) and summary.get("causal") else []),
            ("position error median / p95 / max (Euclidean)",
             f"{_mm(dist['median'])} / {_mm(dist['p95'])} / {_mm(dist['max'])} mm"),
            ("per-axis relative error max (x, y, z; the paper's measure)",
             ", ".join("–" if v is None else f"{100 * v:.1f} %" for v in (summary["rel_error_max"] or [None] * 3))),
            ("share of matched events on the true link", _fmt(summary["link_accuracy"])),
        ]
    if summary.get("derivatives"):
        rows.append(("derivatives", summary["derivatives"]["note"]))
    if summary.get("wrench_delay_s") is not None:
        rows.append(("wrench stream's lag behind the joints (corrected)",
                     f"{1000 * summary['wrench_delay_s']:.2f} ms"))
    rows += [("warning", w) for w in summary.get("warnings", [])]
    return rows


def event_rows(report: EventsDocument) -> tuple[list[str], list[list[str]]]:
    truth = any(e.get("truth_id") is not None for e in report["events"])
    head = ["id", "onset [s]", "peak [N]", "link", "case", "point in B [m]", "1σ [mm]"]
    causal = any("t_alarm" in e for e in report["events"])
    if causal:
        head.insert(2, "alarm [s]")
    if truth:
        head += ["truth", "error [mm]", "onset error [ms]"] + (["alarm latency [ms]"] if causal else [])
    body = []
    for e in report["events"]:
        pt = "–" if e["point"] is None else " ".join(f"{v:+.4f}" for v in e["point"])
        row = [e["id"], f"{e['t_onset']:.3f}", f"{e['peak_force']:.1f}", e["link"] or "–",
               e["case"] + (f" ({e['reason']})" if e.get("reason") else "")
               + (f" (saturated: {', '.join(e['saturation']['axes'])})" if e.get("saturated") else "")
               + (f" (overlapped {', '.join(e['overlap']['with'])}; located "
                  + ("alone" if e["overlap"]["located_from"] == "alone" else "less the others' shares") + ")"
                  if e.get("overlap") else "")
               + (f" (not separated: {e['not_separated']})" if e.get("not_separated") else ""),
               pt, _mm(e["uncertainty_m"])]
        if causal:
            row.insert(2, f"{e['t_alarm']:.3f}")
        if truth:
            latency, alarm = e.get("latency_s"), e.get("alarm_latency_s")
            row += [str(e.get("truth_id") or "false alarm"), _mm(e.get("distance_error")),
                    "–" if latency is None else f"{1000 * latency:.1f}"]
            if causal:
                row.append("–" if alarm is None else f"{1000 * alarm:.1f}")
        body.append(row)
    return head, body


def baseline_rows(report: EventsDocument) -> tuple[list[str], list[list[str]]]:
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


def geometry_sentence(report: EventsDocument) -> str:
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


def breakdowns(summary: dict) -> list[tuple[str, list[str], list[list[str]]]]:
    """The position error by link and by force: (title, header, rows) each, when there is truth."""
    out = []
    for name, key in (("by link", "by_link"), ("by force", "by_force")):
        if summary.get(key):
            rows = [[k, str(v["n"]), _mm(v["median"]), _mm(v["p95"]), _mm(v["max"])] for k, v in summary[key].items()]
            out.append((f"Position error {name}", ["", "n", "median [mm]", "p95 [mm]", "max [mm]"], rows))
    return out


def method_text(report: EventsDocument) -> str:
    th, noise = report["thresholds"], report["noise"]
    return (f"Thresholds on |f|: on {th['on_n']:.3f} N, off {th['off_n']:.3f} N (noise: {noise['source']}). "
            "Positions are in the base frame B at each event's peak; errors are Euclidean, and the per-axis "
            "relative error |Δ|/|x_true| is given because the paper uses it (it is undefined near a zero "
            "coordinate).")


def markdown(report: EventsDocument) -> str:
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
    for title, head, rows in breakdowns(s):
        lines += ["", f"## {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
    lines += ["", "## Method", "", method_text(report), "", geometry_sentence(report), ""]
    return "\n".join(lines)


STYLE = ("body{font-family:system-ui,sans-serif;margin:1.5em auto;max-width:1150px;padding:0 1em;color:#222;"
         "line-height:1.4}table{border-collapse:collapse;font-size:14px}td,th{border:1px solid #ccc;"
         "padding:4px 8px;text-align:left;white-space:nowrap}th{background:#f2f2f2}"
         ".box{overflow-x:auto;max-width:100%;margin:1em 0}.figs{display:flex;flex-wrap:wrap;gap:8px}"
         "table.wrap th,table.wrap td{white-space:normal}img{display:block;max-width:100%;height:auto}"
         "code{overflow-wrap:anywhere}p,li{overflow-wrap:anywhere}"
         "tr[data-event]{cursor:pointer}tr.chosen td{background:#fdebd0}"
         ".plot{width:100%;height:320px}.plot3d{width:100%;height:min(75vh,560px);border:1px solid #ddd}"
         ".pick{display:flex;flex-wrap:wrap;gap:.5em;align-items:center;margin:.5em 0}"
         ".pick select{max-width:100%;min-width:0;flex:1 1 12em}.hint{color:#555;font-size:14px}"
         "@media (max-width:600px){body{margin:.5em auto}h1{font-size:1.5em}"
         "table.cards,table.cards tbody,table.cards tr,table.cards td{display:block;width:auto}"
         "table.cards tr:first-child{display:none}table.cards tr{border:1px solid #ccc;margin:0 0 .6em;"
         "padding:.2em 0}table.cards td{border:none;white-space:normal;padding:2px 8px}"
         "table.cards td::before{content:attr(data-label) ': ';font-weight:600;color:#555}"
         "td,th{white-space:normal;overflow-wrap:anywhere}.box{overflow-x:visible}.plot{height:260px}}"
         "@media print{.plot,.plot3d,.pick,.hint{display:none}}")


def _png_size(png: bytes) -> tuple[int, int]:
    """Pixel width and height of a PNG (its IHDR chunk)."""
    return int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")


def _table(head: list[str], rows: list[list[str]], th_rows: bool = False, row_ids: list[str] | None = None) -> str:
    """A table; one with a header is read as one card per row on a narrow screen (each cell labelled)."""
    esc = html.escape
    kind = "wrap" if th_rows else "cards" if head else ""
    out = [f"<div class='box'><table class='{kind}'>"]
    if head:
        out.append("<tr>" + "".join(f"<th>{esc(h)}</th>" for h in head) + "</tr>")
    labels = head or [""] * max((len(r) for r in rows), default=0)
    for n, r in enumerate(rows):
        mark = f" data-event='{esc(row_ids[n], quote=True)}'" if row_ids else ""
        label = esc(labels[0], quote=True)
        first = f"<th>{esc(r[0])}</th>" if th_rows else f"<td data-label='{label}'>{esc(r[0])}</td>"
        out.append(f"<tr{mark}>" + first + "".join(f"<td data-label='{esc(h, quote=True)}'>{esc(c)}</td>"
                                                  for h, c in zip(labels[1:], r[1:], strict=False)) + "</tr>")
    out.append("</table></div>")
    return "".join(out)


def _figure(png: bytes, alt: str) -> str:
    """A figure drawn at 2x, shown at its natural size where the screen is wide enough, scaled to its width
    where not."""
    w, h = _png_size(png)
    data = base64.b64encode(png).decode()
    return (f"<div class='box'><img alt='{html.escape(alt, quote=True)}' width='{w // 2}' height='{h // 2}' "
            f"src='data:image/png;base64,{data}'></div>")


def html_document(report: EventsDocument, figures: list[tuple[str, bytes]], interactive: str | None = None) -> str:
    """The self-contained report.html: what report.md holds, with the figures; readable at 390 px and at 1280 px.

    ``interactive``: the timeline and 3D view (`ftcollide.report.interactive`), after the events.
    """
    s = report["summary"]
    esc = html.escape
    parts = ["<!doctype html><html lang='en'><head><meta charset='utf-8'>",
             "<meta name='viewport' content='width=device-width, initial-scale=1'>",
             f"<title>collide report</title><style>{STYLE}</style></head><body>",
             "<h1>collide report</h1>",
             f"<p>Input <code>{esc(report['source']['input'])}</code> ({esc(report['source']['kind'])}), "
             f"model <code>{esc(report['source']['model'])}</code>"
             + (f", ground truth <code>{esc(s['truth'])}</code>" if s.get("truth") else "") + ".</p>",
             "<h2>Summary</h2>", _table([], [list(r) for r in summary_rows(s)], th_rows=True)]
    head, body = event_rows(report)
    ids = [e["id"] for e in report["events"]] if len(body) == len(report["events"]) else None
    parts += ["<h2>Events</h2>", _table(head, body, row_ids=ids)]
    if s.get("missed_ids"):
        parts.append(f"<p>Missed true contacts: {esc(', '.join(s['missed_ids']))}</p>")
    head, rows = baseline_rows(report)
    if rows:
        parts += ["<h2>Baseline shifts and payloads (not collisions)</h2>", _table(head, rows)]
    for title, head, rows in breakdowns(s):
        parts += [f"<h2>{esc(title)}</h2>", _table(head, rows)]
    if interactive:
        parts.append(interactive)
    by_name = dict(figures)
    if "timeline" in by_name:
        parts += ["<h2>Residual over time</h2>",
                  _figure(by_name["timeline"], "The residual force and moment norms over the log, with the on- and "
                          "off-levels, the detected events shaded and the true contacts marked; below, the tracked "
                          "sensor bias")]
    if "errors" in by_name:
        parts += ["<h2>Error distributions</h2>",
                  _figure(by_name["errors"], "Histograms of the position errors (mm) and of the detection latencies "
                          "(ms) of the matched events")]
    events = {e["id"]: e for e in report["events"]}
    others = [(n, p) for n, p in figures if n not in ("timeline", "errors")]
    if others:
        parts.append("<h2>Events in the robot's pose</h2><p>Link surfaces in grey (the located link in red), the "
                     "line of action in blue, the estimated point as an orange dot, the true point as a purple "
                     "cross drawn over it.</p><div class='figs'>")
        for n, p in others:
            e: dict[str, Any] = dict(events.get(n, {}))
            alt = (f"Event {n} at t = {e.get('t_peak', 0):.3f} s on {e.get('link') or 'no link'}: the robot in its "
                   "pose at the peak, the line of action, the estimated point" +
                   (" and the true point" if e.get("truth_id") else ""))
            parts.append(_figure(p, alt))
        parts.append("</div>")
    parts += ["<h2>Method</h2>", f"<p>{esc(method_text(report))}</p>"]
    if geometry_sentence(report):
        parts.append(f"<p>{esc(geometry_sentence(report))}</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def annotations_csv(report: EventsDocument) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["start", "end", "label"])
    for e in report["events"]:
        label = f"{e['id']} {e['link'] or 'no point'} {e['peak_force']:.0f} N"
        w.writerow([repr(e["t_onset"]), repr(e["t_end"]), label])
    return buf.getvalue()
