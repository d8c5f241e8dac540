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

import json
from pathlib import Path

import numpy as np

from ..base.atomic import staged_folder
from ..robot.model import RobotModel
from ..stages.events import EventsDocument, to_csv
from .documents import annotations_csv, html_document, markdown
from .evaluate import true_point_at_peak
from .events_mcap import write_mcap
from .figures import error_figure, event_figure, timeline_figure
from .interactive import interactive_section, page_data

MAX_EVENT_FIGURES = 12


REPORT_OUTPUTS = ("events.json", "events.csv", "summary.json", "report.md", "report.html", "annotations.csv",
                  "events.mcap", "events_ros2", "events.bag")


def write_report_folder(out_dir: str | Path, report: EventsDocument, model: RobotModel, timeline,
                        truth_rows: list[dict] | None = None, mcap: bool = True,
                        residual_path: Path | None = None, ros2: bool = False, ros1: bool = False,
                        shared_script: str | None = None) -> list[Path]:
    """`write_outputs` into a staged folder: the report folder appears whole, or stays as it was."""
    with staged_folder(out_dir, REPORT_OUTPUTS) as staging:
        written = write_outputs(staging, report, model, timeline, truth_rows, mcap, residual_path, ros2, ros1,
                                shared_script)
    return [Path(out_dir) / f.name for f in written]


def write_outputs(out_dir: str | Path, report: EventsDocument, model: RobotModel, timeline,
                  truth_rows: list[dict] | None = None, mcap: bool = True,
                  residual_path: Path | None = None, ros2: bool = False, ros1: bool = False,
                  shared_script: str | None = None) -> list[Path]:
    """Write the report's files into ``out_dir`` (a staging folder); returns the files written.

    Args:
        timeline: the log's `ftcollide.stages.stream.Timeline` (the residual's envelope over time).
        residual_path: the residual table or the raw log, streamed into events.mcap's residual channel.
        ros2: also write events_ros2/, the same content as ROS 2 messages (`ftcollide.report.events_ros`).
        ros1: also write events.bag, the same as ROS 1 messages.
        shared_script: report.html loads plotly.js from this relative path instead of embedding it.
    """
    out = Path(out_dir)
    figures = [("timeline", timeline_figure(timeline, report, truth_rows))]
    truth_by_id = {tr["event_id"]: tr for tr in truth_rows or []}
    for e in report["events"][:MAX_EVENT_FIGURES]:
        tr = truth_by_id.get(e.get("truth_id"))
        true_p = true_point_at_peak(model, e, tr) if tr else None
        figures.append((e["id"], event_figure(model, np.asarray(e["q_peak"]), e, true_p)))
    err_png = error_figure(report)
    if err_png is not None:
        figures.append(("errors", err_png))
    written = []

    def text(name: str, content: str) -> None:
        (out / name).write_text(content, encoding="utf-8")  # out is a staging folder: see write_report_folder
        written.append(out / name)

    text("events.json", json.dumps(report, indent=2, allow_nan=False) + "\n")
    text("events.csv", to_csv(report))
    text("summary.json", json.dumps(report["summary"], indent=2, allow_nan=False) + "\n")
    text("report.md", markdown(report))
    true_points = {e["id"]: true_point_at_peak(model, e, truth_by_id[e["truth_id"]]) for e in report["events"]
                   if e.get("truth_id") in truth_by_id}
    explore = interactive_section(page_data(report, model, timeline, true_points, truth_rows), shared_script)
    text("report.html", html_document(report, figures, explore))
    text("annotations.csv", annotations_csv(report))
    if mcap:
        write_mcap(out / "events.mcap", report, residual_path, model, true_points)
        written.append(out / "events.mcap")
    for wanted, name, flavour in ((ros2, "events_ros2", "ros2"), (ros1, "events.bag", "ros1")):
        if wanted:
            from .events_ros import write_rosbag

            write_rosbag(out / name, report, residual_path, model, true_points, flavour)
            written.append(out / name)
    return written
