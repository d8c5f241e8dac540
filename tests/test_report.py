"""Evaluation against ground truth, the report folder, and `collide run` / `collide report`."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from conftest import DEMO, MODEL, ROOT
from mcap.reader import make_reader
from typer.testing import CliRunner

from ftcollide.base.errors import InputError
from ftcollide.cli.main import app
from ftcollide.report.evaluate import Truth, evaluate, match_events, read_truth

runner = CliRunner()
TRUTH = ROOT / "samples" / "logs" / "demo_truth.csv"
SCHEMAS = {n: json.loads((ROOT / "schemas" / f"{n}.schema.json").read_text()) for n in ("events", "summary")}


def event(t0, t1, point=(0.0, 0.0, 0.0), link="l", force=(10.0, 0.0, 0.0)):
    return {"t_onset": t0, "t_end": t1, "t_peak": t0, "point": list(point) if point is not None else None,
            "link": link, "force": list(force), "peak_force": float(np.linalg.norm(force))}


def truth(*rows):
    keys = ("event_id", "t_start", "t_end", "x", "y", "z", "link")
    return Truth([dict(zip(keys, r, strict=True)) for r in rows], "truth.csv")


def test_matching_is_one_to_one_and_leaves_extras_and_misses():
    events = [event(1.0, 1.3), event(1.32, 1.4), event(5.0, 5.2), event(9.0, 9.1)]
    tr = truth(("a", 1.0, 1.3, 0, 0, 0, "l"), ("b", 5.0, 5.3, 0, 0, 0, "l"), ("c", 7.0, 7.2, 0, 0, 0, "l"))
    pairs = match_events(events, tr)
    assert sorted(pairs) == [(0, 0), (2, 1)]  # the second piece of contact a is a false alarm, c is missed


def test_error_formulas_against_hand_computed_values():
    events = [event(1.0, 1.3, point=(0.103, -0.2, 0.5015), link="l")]
    tr = Truth([{"event_id": "a", "t_start": 0.99, "t_end": 1.3, "x": 0.1, "y": -0.2, "z": 0.5, "link": "l",
                 "fx": 0.0, "fy": 10.0, "fz": 0.0}], "truth.csv")
    report = {"events": events, "summary": {"duration_s": 3600.0}}
    report = evaluate(report, tr)
    summary = report["summary"]
    e = report["events"][0]
    np.testing.assert_allclose(e["abs_error"], [0.003, 0.0, 0.0015], atol=1e-15)
    np.testing.assert_allclose(e["rel_error"], [0.03, 0.0, 0.003], rtol=1e-12)
    assert e["distance_error"] == pytest.approx(np.hypot(0.003, 0.0015))
    assert e["distance_error_rel_range"] == pytest.approx(np.hypot(0.003, 0.0015) / np.linalg.norm([0.1, -0.2, 0.5]))
    assert e["latency_s"] == pytest.approx(0.01)
    assert e["force_direction_error_deg"] == pytest.approx(90.0)
    assert e["force_error_n"] == pytest.approx(0.0)
    assert summary["precision"] == 1.0 and summary["recall"] == 1.0 and summary["false_alarms_per_hour"] == 0.0


def test_rel_error_is_null_where_the_true_coordinate_is_zero():
    events = [event(1.0, 1.3, point=(0.001, 0.2, 0.5))]
    report = {"events": events, "summary": {"duration_s": 10.0}}
    report = evaluate(report, truth(("a", 1.0, 1.3, 0.0, 0.2, 0.5, "l")))
    assert report["events"][0]["rel_error"][0] is None


@pytest.mark.parametrize("text, words", [
    ("event_id,t_start,t_end,x,y\n", "missing z"),
    ("event_id,t_start,t_end,x,y,z\na,1,0.5,0,0,0\n", "line 2 column t_end: t_end >= t_start"),
    ("event_id,t_start,t_end,x,y,z\na,1,2,0,0,0\na,3,4,0,0,0\n", "line 3 column event_id: unique ids"),
    ("event_id,t_start,t_end,x,y,z,link\na,1,2,0,0,0,elbow\n", "a link of the model"),
    ("event_id,t_start,t_end,x,y,z\na,1,2,,0,0\n", "line 2 column x: a finite number, got an empty cell"),
    ("event_id,t_start,t_end,x,y,z\na,1,2,0,nan,0\n", "line 2 column y: a finite number, got an empty cell, or a "
     "text read as missing"),
    ("", "the file is empty"),
])
def test_bad_truth_tables_are_refused_with_the_place(tmp_path, text, words):
    from ftcollide.robot.load import load_model

    path = tmp_path / "truth.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=words):
        read_truth(path, load_model(MODEL))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    result = runner.invoke(app, ["run", str(DEMO), "-m", str(MODEL), "--truth", str(TRUTH), "--out", str(out)])
    assert result.exit_code == 0, result.stdout + result.stderr
    return out


@pytest.mark.slow
def test_run_writes_every_output_and_they_satisfy_the_schemas(run_dir):
    for name in ("residual.parquet", "events.json", "events.csv", "summary.json", "report.md", "report.html",
                 "annotations.csv", "events.mcap"):
        assert (run_dir / name).is_file(), name
    report = json.loads((run_dir / "events.json").read_text())
    jsonschema.validate(report, SCHEMAS["events"])
    summary = json.loads((run_dir / "summary.json").read_text())
    jsonschema.validate(summary, SCHEMAS["summary"])
    assert summary == report["summary"]
    assert summary["matched"] == 4 and summary["false_alarms"] == 0 and summary["link_accuracy"] == 1.0
    assert summary["distance_error_m"]["max"] < 0.005
    assert "warnings" not in summary


def test_html_report_holds_its_figures_and_needs_no_network(run_dir):
    import re

    page = (run_dir / "report.html").read_text()
    assert page.count("<img alt=") == 2 + 4  # timeline, errors, one view per event (static, for print)
    assert re.search(r"<script[^>]*\bsrc=", page) is None and "<link" not in page  # nothing fetched
    assert re.search(r"<img[^>]*src='(?!data:)", page) is None
    data = json.loads(re.search(r"<script type='application/json' id='collide-data'>(.*?)</script>", page,
                                re.S).group(1).replace("<\\/", "</"))
    assert [e["id"] for e in data["events"]] == ["e1", "e2", "e3", "e4"] and len(data["bodies"]) == 7
    assert all(e["truth"] is not None and len(e["poses"]) == 7 for e in data["events"])


@pytest.mark.slow
def test_mcap_output_replays_residual_events_and_markers_each_valid_against_its_schema(run_dir):
    from ftcollide.robot.load import load_model

    root = load_model(MODEL).base.name
    with open(run_dir / "events.mcap", "rb") as fh:
        counts: dict[str, int] = {}
        names = {}
        for schema, channel, message in make_reader(fh).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            names[channel.topic] = schema.name
            spec = json.loads(schema.data)
            assert spec["title"] == schema.name and spec["type"] == "object" and spec["required"]  # a real schema
            assert _arrays_without_items(spec) == []  # a viewer's parser needs every array's items
            if channel.topic not in ("/collide/residual", "/tf") or counts[channel.topic] <= 200:
                jsonschema.validate(json.loads(message.data), spec)
            if channel.topic == "/collide/markers":
                assert {e["frame_id"] for e in json.loads(message.data)["entities"]} == {root}
            if channel.topic == "/tf":
                frames = {tr["parent_frame_id"] for tr in json.loads(message.data)["transforms"]}
                assert frames == {root}  # every link, and the residual's frame, placed in the base frame
            if channel.topic == "/collide/events":
                meta = json.loads(message.data)["metadata"]
                assert "None" not in meta.values() and isinstance(meta["peak_force"], float)
    # the demo lasts 10 s: the robot at its start and again every second
    assert counts == {"/collide/residual": 10_000, "/tf": 500, "/collide/robot": 10, "/collide/events": 4,
                      "/collide/log": 4, "/collide/markers": 4}
    assert names == {"/collide/residual": "collide.WrenchStamped", "/tf": "foxglove.FrameTransforms",
                     "/collide/robot": "foxglove.SceneUpdate", "/collide/events": "collide.Event",
                     "/collide/log": "foxglove.Log", "/collide/markers": "foxglove.SceneUpdate"}


def _arrays_without_items(spec, at: str = "") -> list[str]:
    found = [at] if isinstance(spec, dict) and spec.get("type") == "array" and "items" not in spec else []
    if isinstance(spec, dict):
        for k, v in spec.items():
            found += _arrays_without_items(v, f"{at}/{k}")
    return found


def test_markers_carry_foxglove_s_published_scene_update_schema():
    from ftcollide.report.mcap_schemas import SCENE_UPDATE

    assert SCENE_UPDATE["title"] == "foxglove.SceneUpdate" and "foxglove-sdk" in SCENE_UPDATE["$comment"]
    entity = SCENE_UPDATE["properties"]["entities"]["items"]
    primitives = {"arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"}
    assert primitives <= set(entity["required"])
    assert _arrays_without_items(SCENE_UPDATE) == []


def test_annotations_have_start_end_label(run_dir):
    lines = (run_dir / "annotations.csv").read_text().splitlines()
    assert lines[0] == "start,end,label" and len(lines) == 5 and "upperArm_Link" in lines[1]


@pytest.mark.slow
def test_reruns_give_identical_bytes(run_dir, tmp_path):
    result = runner.invoke(app, ["run", str(DEMO), "-m", str(MODEL), "--truth", str(TRUTH), "--out", str(tmp_path)])
    assert result.exit_code == 0
    for name in ("events.json", "summary.json", "events.csv", "report.md", "report.html", "annotations.csv",
                 "events.mcap"):
        assert (tmp_path / name).read_bytes() == (run_dir / name).read_bytes(), name


@pytest.mark.slow
def test_report_command_evaluates_a_locate_output(tmp_path):
    events = tmp_path / "events.json"
    assert runner.invoke(app, ["locate", str(DEMO), "-m", str(MODEL), "-o", str(events)]).exit_code == 0
    result = runner.invoke(app, ["report", str(events), "--truth", str(TRUTH), "--out", str(tmp_path / "rep"),
                                 "--no-mcap"])
    assert result.exit_code == 0, result.stderr
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert summary["recall"] == 1.0 and not (tmp_path / "rep" / "events.mcap").exists()


@pytest.mark.slow
@pytest.mark.parametrize("command", ["run", "report"])
def test_truth_in_another_time_base_than_the_log_is_said_not_silently_scored(tmp_path, command):
    import pandas as pd

    shifted = pd.read_csv(TRUTH)
    for col in ("t_start", "t_end", "t_point"):
        shifted[col] += 1.7e9  # epoch stamps against a log timed from its start
    epoch = tmp_path / "epoch_truth.csv"
    shifted.to_csv(epoch, index=False)
    out = tmp_path / "out"
    if command == "run":
        args = ["run", str(DEMO), "-m", str(MODEL), "--truth", str(epoch), "-o", str(out), "--draws", "0"]
    else:
        events = tmp_path / "events.json"
        assert runner.invoke(app, ["locate", str(DEMO), "-m", str(MODEL), "-o", str(events), "--draws", "0"]
                             ).exit_code == 0
        args = ["report", str(events), "--truth", str(epoch), "-o", str(out), "--no-mcap"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.stderr
    assert "none of its 4 true contacts" in result.stderr and "seconds since the epoch" in result.stderr
    summary = json.loads((out / "summary.json").read_text())
    jsonschema.validate(summary, SCHEMAS["summary"])
    assert summary["matched"] == 0 and len(summary["warnings"]) == 1
    assert "none of its 4 true contacts" in (out / "report.md").read_text()


@pytest.mark.slow
def test_report_from_a_raw_log_replays_the_same_residual_as_the_run(run_dir, tmp_path):
    events = tmp_path / "events.json"  # located straight from the raw log: no residual table anywhere
    assert runner.invoke(app, ["locate", str(DEMO), "-m", str(MODEL), "-o", str(events)]).exit_code == 0
    result = runner.invoke(app, ["report", str(events), "--truth", str(TRUTH), "--out", str(tmp_path / "rep")])
    assert result.exit_code == 0, result.stderr

    def residual(path):
        with open(path, "rb") as fh:
            return [(m.log_time, m.data) for _, ch, m in make_reader(fh).iter_messages()
                    if ch.topic == "/collide/residual"]

    replayed = residual(tmp_path / "rep" / "events.mcap")
    assert len(replayed) == 10_000
    assert replayed == residual(run_dir / "events.mcap")


def test_a_failing_run_leaves_no_half_report(tmp_path):
    bad_truth = tmp_path / "truth.csv"
    bad_truth.write_text("event_id,t_start\n")
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(DEMO), "-m", str(MODEL), "--truth", str(bad_truth), "--out", str(out)])
    assert result.exit_code == 2 and "missing" in result.stderr
    assert not out.exists() or list(out.iterdir()) == []


@pytest.mark.parametrize("command", ["run", "report"])
def test_run_and_report_have_help_with_an_example(command):
    result = runner.invoke(app, [command, "--help"])
    assert result.exit_code == 0 and f"collide {command}" in result.stdout and "Example" in result.stdout


def test_a_run_failing_after_compensation_leaves_the_folder_as_it_was(tmp_path, monkeypatch):
    import ftcollide.run as run_module

    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("earlier file")

    def broken(*args, **kwargs):
        raise InputError("x", "", "a working report stage")

    monkeypatch.setattr(run_module, "write_outputs", broken)
    result = runner.invoke(app, ["run", str(DEMO), "-m", str(MODEL), "--out", str(out)])
    assert result.exit_code == 2
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_a_ragged_truth_row_is_named_by_its_line(tmp_path):
    from ftcollide.report.evaluate import read_truth

    path = tmp_path / "truth.csv"
    path.write_text("event_id,t_start,t_end,x,y,z\nc1,2.0,2.4,0.17,-0.02,0.33\nc2,4.0,4.4,0.2,0.1\n")
    with pytest.raises(InputError, match="line 3: 6 comma-separated values as in the header"):
        read_truth(path)


@pytest.mark.slow
def test_the_demo_page_weighs_at_most_2_5_mb_and_a_batch_shares_one_copy_of_its_script(run_dir, tmp_path):
    import shutil

    from ftcollide.batch import run_batch
    from ftcollide.robot.load import load_model

    assert (run_dir / "report.html").stat().st_size <= 2.5e6
    for name in ("a", "b"):
        shutil.copy(DEMO, tmp_path / f"{name}.parquet")
    batch = run_batch([tmp_path / "a.parquet", tmp_path / "b.parquet"], load_model(MODEL), tmp_path / "out",
                      use_dask=False)
    shared = batch.fleet / "plotly-gl3d.min.js"
    assert shared.stat().st_size > 1e6
    for r in batch.logs:
        page = (Path(r.folder) / "report.html").read_text(encoding="utf-8")
        assert "<script src='../fleet/plotly-gl3d.min.js'></script>" in page
        assert len(page) < 0.5 * (run_dir / "report.html").stat().st_size  # not embedded again
        assert (Path(r.folder) / "../fleet/plotly-gl3d.min.js").resolve() == shared.resolve()


def test_every_text_of_the_static_figures_is_legible_on_a_phone(monkeypatch):
    """Shown 358 px wide (a 390 px phone), no text of a figure is under 9 px."""
    import matplotlib.text

    from ftcollide.report import figures
    from ftcollide.robot.load import load_model
    from ftcollide.stages.stream import residual_timeline

    smallest = []

    def measure(fig):
        width_px = fig.get_figwidth() * 72.0  # points across the figure
        sizes = [t.get_fontsize() for t in fig.findobj(matplotlib.text.Text) if t.get_text().strip()]
        smallest.append(min(sizes) * figures.PHONE_PX / width_px)
        import matplotlib.pyplot as plt

        plt.close(fig)
        return b""

    monkeypatch.setattr(figures, "_png", measure)
    model = load_model(MODEL)
    run = ftcollide_run(model)
    timeline = residual_timeline(DEMO, model)
    figures.timeline_figure(timeline, run, None)
    for e in run["events"]:
        figures.event_figure(model, np.asarray(e["q_peak"]), e, None)
    figures.error_figure({"events": [{"distance_error": 0.001, "latency_s": 0.0}] * 3})
    assert len(smallest) == 2 + len(run["events"]) and min(smallest) >= figures.LEGIBLE_PX


def ftcollide_run(model):
    from ftcollide.run import RunOptions, locate_input
    from ftcollide.stages.options import LocateOptions

    report, *_ = locate_input(DEMO, model, RunOptions(locate=LocateOptions(draws=0)))
    return report
