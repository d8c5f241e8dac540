"""The demo log written out the way real loggers export it: each variant gives the canonical run's events.

Every variant is made from ``samples/logs/demo.parquet`` with pandas, and
must give the same events as the canonical log (count, and each point
within 1 mm) with no option, or with the one option its message names.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from conftest import DEMO, MODEL
from typer.testing import CliRunner

import ftcollide
from ftcollide.cli.main import app

AXES = ("fx", "fy", "fz", "mx", "my", "mz")
EPOCH_S = 1_766_000_000  # a recording made in 2025, stamped in seconds since the epoch


@pytest.fixture(scope="module")
def demo() -> pd.DataFrame:
    return pd.read_parquet(DEMO)


def _points(log, model, options=None):
    events = ftcollide.locate(log, model, options or ftcollide.RunOptions(locate=ftcollide.LocateOptions(draws=0)))
    return np.array([e.point_m for e in events]), events


@pytest.fixture(scope="module")
def reference(model):
    return _points(DEMO, model)[0]


def _renamed(df: pd.DataFrame, time: str, joint: str, vel: str, wrench: tuple[str, ...]) -> pd.DataFrame:
    names = {"t": time} | {c: w for c, w in zip(AXES, wrench, strict=True)}
    names |= {f"q{k}": joint.format(k=k) for k in range(1, 7)} | {f"dq{k}": vel.format(k=k) for k in range(1, 7)}
    return df.rename(columns=names)


VARIANTS = {
    "time_and_joint_n": lambda d: _renamed(d, "time", "joint_{k}", "joint_{k}_vel", ("Fx", "Fy", "Fz", "Tx", "Ty",
                                                                                     "Tz")),
    "timestamp_force_dot": lambda d: _renamed(d, "timestamp", "j{k}", "j{k}_vel", (
        "force.x", "force.y", "force.z", "torque.x", "torque.y", "torque.z")),
    "upper_case": lambda d: d.rename(columns=str.upper),
    "ros_style": lambda d: _renamed(d, "header.stamp", "position_{k}", "velocity_{k}", tuple(
        f"wrench.{kind}.{a}" for kind in ("force", "torque") for a in "xyz")),
    "joint_names": lambda d: d.rename(columns={f"q{k}": n for k, n in enumerate(
        ("shoulder_joint", "upperArm_joint", "foreArm_joint", "wrist1_joint", "wrist2_joint", "wrist3_joint"), 1)}
        | {f"dq{k}": f"{n}_velocity" for k, n in enumerate(
        ("shoulder_joint", "upperArm_joint", "foreArm_joint", "wrist1_joint", "wrist2_joint", "wrist3_joint"), 1)}),
    "units_in_names": lambda d: d.rename(columns={"t": "t [s]"} | {c: f"{c} [N]" for c in AXES[:3]}
                                         | {c: f"{c} [Nm]" for c in AXES[3:]}),
}


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_a_loggers_column_names_are_recognised(demo, model, reference, tmp_path, name):
    path = tmp_path / f"{name}.csv"
    VARIANTS[name](demo).to_csv(path, index=False)
    points, events = _points(path, model)
    assert len(points) == len(reference)
    assert np.abs(points - reference).max() < 1e-3
    assert events.document["source"]["columns"]  # the mapping is recorded


def test_a_users_own_names_work_through_the_mapping(demo, model, reference, tmp_path):
    odd = demo.rename(columns={"t": "zeit", "fx": "kraft_1"})
    path = tmp_path / "odd.csv"
    odd.to_csv(path, index=False)
    with pytest.raises(ftcollide.InputError, match="zeit"):  # the message lists the header
        ftcollide.locate(path, model)
    read = ftcollide.ReadOptions(columns={"t": "zeit", "fx": "kraft_1"})
    points, events = _points(path, model, ftcollide.RunOptions(read=read, locate=ftcollide.LocateOptions(draws=0)))
    assert np.abs(points - reference).max() < 1e-3
    assert events.document["source"]["columns"] == {"t": "zeit", "fx": "kraft_1"}
    result = CliRunner().invoke(app, ["locate", str(path), "-m", str(MODEL), "-o", str(tmp_path / "e.json"),
                                      "--column", "t=zeit", "--column", "fx=kraft_1", "--draws", "0"])
    assert result.exit_code == 0, result.stderr


def test_two_columns_for_one_role_are_an_error_naming_both(demo, model, tmp_path):
    both = demo.rename(columns={"t": "time"}).assign(timestamp=demo["t"])
    path = tmp_path / "both.csv"
    both.to_csv(path, index=False)
    with pytest.raises(ftcollide.InputError, match="found 2 that fit: time, timestamp"):
        ftcollide.locate(path, model)
    result = CliRunner().invoke(app, ["locate", str(path), "-m", str(MODEL), "-o", str(tmp_path / "e.json")])
    assert result.exit_code == 2 and "--column t=time" in result.stderr


def test_canonical_names_win_over_aliases_beside_them(demo, model, reference, tmp_path):
    path = tmp_path / "extra.csv"
    demo.assign(timestamp=demo["t"] + 5.0, Fx=0.0).to_csv(path, index=False)  # extra columns are ignored
    assert np.abs(_points(path, model)[0] - reference).max() < 1e-3


@pytest.mark.parametrize("unit, scale", [("ms", 10**3), ("us", 10**6), ("ns", 10**9)])
def test_times_in_another_unit_are_read_with_the_option_the_message_names(demo, model, reference, tmp_path, unit,
                                                                         scale):
    stamped = demo.assign(t=np.round((demo["t"] + EPOCH_S) * scale).astype(np.int64))
    path = tmp_path / f"{unit}.parquet"
    stamped.to_parquet(path)
    with pytest.raises(ftcollide.InputError, match=f"pass `read.time_unit='{unit}'`"):
        ftcollide.locate(path, model)
    options = ftcollide.RunOptions(read=ftcollide.ReadOptions(time_unit=unit), locate=ftcollide.LocateOptions(draws=0))
    points, events = _points(path, model, options)
    assert np.abs(points - reference).max() < 1e-3
    assert events[0].t_onset == pytest.approx(EPOCH_S + ftcollide.locate(DEMO, model)[0].t_onset, abs=1e-6)


def test_integer_nanosecond_stamps_are_divided_exactly(tmp_path):
    from ftcollide.io.tables import _seconds

    ns = np.array([1_766_000_000_123_456_789, 1_766_000_000_123_457_789], dtype=np.int64)
    s = _seconds(ns, 10**9)
    assert s[1] - s[0] == pytest.approx(1e-6, abs=5e-7)  # float seconds carry ~0.24 µs here, not a float's ns
    assert s[0] == float(1_766_000_000) + 0.123456789


def test_a_european_spreadsheet_and_a_tab_separated_export_are_read(demo, model, reference, tmp_path):
    semicolons = tmp_path / "semicolons.csv"
    demo.to_csv(semicolons, index=False, sep=";", decimal=",")
    tabs = tmp_path / "tabs.csv"
    demo.to_csv(tabs, index=False, sep="\t")
    for path in (semicolons, tabs):
        assert np.abs(_points(path, model)[0] - reference).max() < 1e-3, path


def test_a_comment_line_and_a_units_row_are_skipped_with_a_note(demo, model, reference, tmp_path):
    path = tmp_path / "annotated.csv"
    units = ",".join(["s", *["rad"] * 6, *["rad/s"] * 6, "N", "N", "N", "Nm", "Nm", "Nm"])
    path.write_text("# exported by the cell's logger\n" + demo.to_csv(index=False).replace("\n", f"\n{units}\n", 1))
    assert np.abs(_points(path, model)[0] - reference).max() < 1e-3
    result = ftcollide.compensate_log(path, model)
    assert any("comment" in n for n in result.notes) and any("units" in n for n in result.notes)
    bad = tmp_path / "bad_cell.csv"
    lines = path.read_text().splitlines()
    cells = lines[10].split(",")
    cells[2] = "oops"
    lines[10] = ",".join(cells)
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(ftcollide.InputError, match="line 11 column q2: a number, got 'oops'"):
        ftcollide.compensate_log(bad, model)  # lines counted as the file has them, comment and units included


@pytest.fixture(scope="module")
def streams(demo):
    from mcaplogs import streams_from_columns

    cols = {c: demo[c].to_numpy() for c in demo.columns} | {"t": demo["t"].to_numpy() + EPOCH_S}
    names = ["shoulder_joint", "upperArm_joint", "foreArm_joint", "wrist1_joint", "wrist2_joint", "wrist3_joint"]
    return streams_from_columns(cols, names)


@pytest.mark.parametrize("kind", ["mcap", "sqlite3", "bare_db3", "ros1"])
def test_a_ros_bag_as_recorded_gives_the_demo_events(streams, model, reference, tmp_path, kind):
    from mcaplogs import write_bag

    joints, wrenches = streams
    if kind == "ros1":
        path = write_bag(tmp_path / "demo.bag", joints, wrenches, "ros1")
    else:
        path = write_bag(tmp_path / "bag", joints, wrenches, "mcap" if kind == "mcap" else "sqlite3")
        if kind == "bare_db3":  # the .db3 alone, without its folder's metadata.yaml
            [db3] = path.glob("*.db3")
            path = db3.rename(tmp_path / "alone.db3")
    points, events = _points(path, model)
    assert len(points) == len(reference)
    assert np.abs(points - reference).max() < 1e-3
    assert events[0].t_onset > EPOCH_S  # the header stamps, in the bag's own time base


def test_inspect_says_what_run_says_of_each_variant(demo, model, tmp_path):
    from ftcollide.io.inspect import inspect_log

    ms = tmp_path / "ms.parquet"
    demo.assign(t=demo["t"] * 1000.0).to_parquet(ms)
    degrees = tmp_path / "degrees.parquet"
    demo.assign(**{f"q{k}": np.degrees(demo[f"q{k}"]) for k in range(1, 7)}).to_parquet(degrees)
    aliased = tmp_path / "aliased.csv"
    VARIANTS["time_and_joint_n"](demo).to_csv(aliased, index=False)
    for path in (ms, degrees):
        with pytest.raises(ftcollide.InputError) as refused:
            ftcollide.compensate_log(path, model)
        findings = inspect_log(path, model)["findings"]
        assert f"collide run refuses it: {refused.value}" in findings
    findings = inspect_log(aliased, model)["findings"]
    assert any(f.startswith("reads as collide run reads it: 10,000 samples") for f in findings)
    assert any("columns read as t = time" in f for f in findings)


def test_inspect_lists_a_bags_topics(streams, model, tmp_path):
    from mcaplogs import write_bag

    from ftcollide.io.inspect import inspect_log

    joints, wrenches = streams
    info = inspect_log(write_bag(tmp_path / "bag", joints, wrenches, "sqlite3"), model)
    assert {s["name"]: s["count"] for s in info["streams"]} == {"/joint_states": 10000, "/wrench": 10000}
    assert any(f.startswith("reads as collide run reads it") for f in info["findings"])


def test_a_residual_located_with_another_model_or_mount_says_so(model, tmp_path):
    from ftcollide.robot.load import load_model

    residual = tmp_path / "residual.parquet"
    ftcollide.compensate_log(DEMO, model, out=residual)
    same = ftcollide.locate(residual, model)
    assert "warnings" not in same.summary
    bare = load_model(MODEL.with_suffix(".urdf"))  # the URDF alone: S = B, not the mount the table was made with
    other = ftcollide.locate(residual, bare)
    [warning] = other.summary["warnings"]
    assert "another sensor mount" in warning and str(residual) in warning
    result = CliRunner().invoke(app, ["locate", str(residual), "-m", str(MODEL.with_suffix(".urdf")), "-o",
                                      str(tmp_path / "e.json"), "--draws", "0"])
    assert result.exit_code == 0 and "another sensor mount" in result.stderr


def test_bad_rows_are_dropped_counted_and_said_or_refused_with_strict(demo, model, reference, tmp_path):
    bad = demo.copy()
    bad.loc[300, "q3"] = np.nan  # a missing joint value (an empty cell in the CSV)
    bad.loc[4500, "fz"] = np.nan
    rows = bad.to_dict("records")
    rows.insert(701, dict(rows[700]))  # an exact repeated row
    repeated_time = dict(rows[901])
    repeated_time["fx"] += 0.5
    rows.insert(902, repeated_time | {"t": rows[901]["t"]})  # a repeated timestamp with other values
    path = tmp_path / "rows.csv"
    pd.DataFrame(rows).to_csv(path, index=False)
    result = ftcollide.compensate_log(path, model)
    [warning] = [w for w in result.warnings if "dropped" in w]
    assert "4 row(s) dropped" in warning
    assert "2 with a missing, non-finite or absurd (above 1e+09) value (the first at line 302 column q3)" in warning
    assert "1 repeating the row before them (the first at line 703)" in warning
    assert "1 repeating the time of the row before them with other values (the first at line 904)" in warning
    assert "`read.strict=True`" in warning
    assert result.samples == len(demo) - 2
    assert np.abs(_points(path, model)[0] - reference).max() < 1e-3
    with pytest.raises(ftcollide.InputError, match="line 302 column q3: a number, found an empty cell"):
        ftcollide.compensate_log(path, model, read=ftcollide.ReadOptions(strict=True))
    cli = CliRunner().invoke(app, ["compensate", str(path), "-m", str(MODEL), "-o", str(tmp_path / "r.parquet")])
    assert cli.exit_code == 0 and "4 row(s) dropped" in cli.stderr and "--strict" in cli.stderr


def test_split_files_take_a_loggers_names_and_say_when_they_are_swapped(demo, model, reference, tmp_path):
    joints = tmp_path / "joints.csv"
    wrench = tmp_path / "wrench.csv"
    demo[["t", *[f"q{k}" for k in range(1, 7)], *[f"dq{k}" for k in range(1, 7)]]].rename(
        columns={"t": "timestamp", **{f"q{k}": f"joint_{k}" for k in range(1, 7)},
                 **{f"dq{k}": f"joint_{k}_vel" for k in range(1, 7)}}).to_csv(joints, index=False)
    demo[["t", *AXES]].rename(columns={"t": "time", "fx": "Fx", "fy": "Fy", "fz": "Fz", "mx": "Tx", "my": "Ty",
                                       "mz": "Tz"}).to_csv(wrench, index=False)
    read = ftcollide.ReadOptions(wrench_file=wrench)
    points, _ = _points(joints, model, ftcollide.RunOptions(read=read, locate=ftcollide.LocateOptions(draws=0)))
    assert np.abs(points - reference).max() < 1e-3
    swapped = ftcollide.RunOptions(read=ftcollide.ReadOptions(wrench_file=joints))
    with pytest.raises(ftcollide.InputError, match="the two look swapped"):
        ftcollide.locate(wrench, model, swapped)
    result = CliRunner().invoke(app, ["compensate", str(joints), "-m", str(MODEL), "-o", str(tmp_path / "r.parquet"),
                                      "--wrench-file", str(joints)])
    assert result.exit_code == 2 and "the wrench file, --wrench-file" in result.stderr
    assert "fx, fy, fz" not in result.stderr.split("missing")[0]  # the joint file is not asked for a wrench


def test_a_wrench_in_millinewtons_is_said_and_read_with_the_options_named(demo, model, reference, tmp_path):
    path = tmp_path / "milli.parquet"
    demo.assign(**{c: demo[c] * 1000.0 for c in AXES}).to_parquet(path)
    warned = ftcollide.compensate_log(path, model).warnings
    assert any("`read.force_unit='mN'`" in w and "`read.moment_unit='Nmm'`" in w for w in warned)
    read = ftcollide.ReadOptions(force_unit="mN", moment_unit="Nmm")
    points, _ = _points(path, model, ftcollide.RunOptions(read=read, locate=ftcollide.LocateOptions(draws=0)))
    assert np.abs(points - reference).max() < 1e-3
    result = CliRunner().invoke(app, ["compensate", str(path), "-m", str(MODEL), "-o", str(tmp_path / "r.parquet")])
    assert "--force-unit mN" in result.stderr and "--moment-unit Nmm" in result.stderr


def test_a_model_file_can_name_the_cells_columns(demo, reference, tmp_path):
    from ftcollide.robot.modelfile import model_to_dict

    text = (MODEL.read_text(encoding="utf-8").replace('urdf = "aubo_i5.urdf"', f'urdf = "{MODEL.with_suffix(".urdf")}"')
            + '\n[columns]\nt = "zeit"\nfx = "kraft_1"\n')
    cell = tmp_path / "cell.toml"
    cell.write_text(text, encoding="utf-8")
    robot = ftcollide.load_model(cell)
    assert dict(robot.columns) == {"t": "zeit", "fx": "kraft_1"} and model_to_dict(robot)["columns"]["t"] == "zeit"
    path = tmp_path / "odd.csv"
    demo.rename(columns={"t": "zeit", "fx": "kraft_1"}).to_csv(path, index=False)
    assert np.abs(_points(path, robot)[0] - reference).max() < 1e-3


@pytest.mark.slow
def test_a_wrench_stream_stamped_late_is_found_corrected_and_said(model, tmp_path):
    from mcaplogs import streams_from_columns, write_bag
    from simlog import moving_recording

    rec, _ = moving_recording(model, 3, 30.0, 10)
    truth = tmp_path / "truth.csv"
    pd.DataFrame(rec.truth).to_csv(truth, index=False)
    joints, wrenches = streams_from_columns(rec.columns, list(model.coordinate_names), joint_every=2)  # 500 Hz
    on_time = write_bag(tmp_path / "on_time", joints, wrenches, "mcap")
    late = write_bag(tmp_path / "late", joints, [(t + 0.008, w) for t, w in wrenches], "mcap")
    options = ftcollide.RunOptions(locate=ftcollide.LocateOptions(draws=0))
    reference = ftcollide.evaluate(ftcollide.locate(on_time, model, options), truth, model)
    assert abs(reference.document["delay"]["wrench_delay_s"]) == 0.0  # nothing significant: nothing applied
    found = ftcollide.evaluate(ftcollide.locate(late, model, options), truth, model)
    assert found.summary["wrench_delay_s"] == pytest.approx(0.008, abs=5e-4)
    assert found.summary["recall"] == 1.0 and found.summary["false_alarms"] == 0
    assert found.summary["distance_error_m"]["median"] <= reference.summary["distance_error_m"]["median"] + 1e-4
    assert found.summary["latency_s"]["max"] < 1e-3  # onsets on the corrected clock, not 8 ms late
    assert any("ms behind the joints" in w and "corrected" in w for w in found.summary["warnings"])
    kept = ftcollide.RunOptions(read=ftcollide.ReadOptions(wrench_delay_s=0.0), locate=ftcollide.LocateOptions(draws=0))
    as_stamped = ftcollide.evaluate(ftcollide.locate(late, model, kept), truth, model)
    assert as_stamped.summary["latency_s"]["median"] == pytest.approx(0.008, abs=1e-4)
    assert as_stamped.summary["distance_error_m"]["median"] > 2 * found.summary["distance_error_m"]["median"]


def test_an_event_during_which_a_channel_sat_at_the_sensors_range_is_flagged_saturated(demo, tmp_path):
    """fx clipped at a stated ±40 N range: only e3 (55.8 N on fx in the demo) sat there."""
    clipped = tmp_path / "clipped.parquet"
    demo.assign(fx=demo["fx"].clip(-40.0, 40.0)).to_parquet(clipped)
    text = MODEL.read_text(encoding="utf-8").replace('urdf = "aubo_i5.urdf"', f'urdf = "{MODEL.with_suffix(".urdf")}"')
    text = text.replace("sign = 1", "sign = 1\nrange = [40.0, 400.0, 800.0, 40.0, 40.0, 40.0]")
    cell = tmp_path / "cell.toml"
    cell.write_text(text, encoding="utf-8")
    robot = ftcollide.load_model(cell)
    assert robot.sensor.range == (40.0, 400.0, 800.0, 40.0, 40.0, 40.0)
    events = ftcollide.locate(clipped, robot, ftcollide.RunOptions(locate=ftcollide.LocateOptions(draws=0)))
    flags = {e.id: e.record["saturated"] for e in events}
    assert flags == {"e1": False, "e2": False, "e3": True, "e4": False}
    [e3] = [e for e in events if e.id == "e3"]
    assert e3.record["saturation"]["axes"] == ["fx"] and 0 < e3.record["saturation"]["duration_s"] < 0.4
    unstated = ftcollide.locate(clipped, ftcollide.load_model(MODEL),
                                ftcollide.RunOptions(locate=ftcollide.LocateOptions(draws=0)))
    assert all(e.record["saturated"] is False for e in unstated)  # no range stated: nothing can be told


@pytest.mark.slow
def test_a_lag_the_models_errors_mimic_is_not_applied_and_is_said(model, tmp_path):
    """An arm 2.4x heavier than its model, on time: the residual is the model's error, not a lag."""
    from mcaplogs import streams_from_columns, write_bag
    from simlog import heavy_fast_recording

    heavy, rec = heavy_fast_recording(model)
    joints, wrenches = streams_from_columns(rec.columns, list(model.coordinate_names), joint_every=2)
    bag = write_bag(tmp_path / "bag", joints, wrenches, "mcap")
    result = ftcollide.compensate_log(bag, model)  # the light nominal model
    assert result.delay["wrench_delay_s"] == 0.0 and result.delay["source"].startswith("not applied")
    assert any("could not be told from the model's errors" in w for w in result.warnings)
    assert ftcollide.compensate_log(bag, heavy).delay["wrench_delay_s"] == 0.0  # the right model: no lag either


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_every_export_variant_runs_without_a_warning_and_fits_the_model(demo, model, tmp_path, name):
    log = tmp_path / f"{name}.parquet"
    VARIANTS[name](demo).to_parquet(log)
    _, events = _points(log, model)
    assert events.summary["model_fit"]["fits"] and not events.summary.get("warnings")


@pytest.mark.parametrize("log", ["demo.parquet", "demo.csv", "demo.mcap"])
def test_the_bundled_demo_runs_without_a_warning_in_every_format(model, log):
    _, events = _points(DEMO.with_name(log), model)
    said = events.summary.get("warnings") or []
    # the recording's joints (500 Hz) end before its last wrench samples (1 kHz): those are dropped, and said
    expected = ["3 wrench samples outside the joint stream's time span dropped"] if log.endswith(".mcap") else []
    assert events.summary["model_fit"]["fits"] and said == expected
