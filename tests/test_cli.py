"""The command line: help with examples, the compensate report, and bad input that never crashes."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import AUBO_URDF, DEMO, ROOT
from simlog import simulated_log, write_log
from typer.testing import CliRunner

from ftcollide.cli.main import app

runner = CliRunner()
DEMO_MODEL = ROOT / "samples" / "models" / "aubo_i5.toml"


COMMANDS = ["compensate", "locate", "run", "batch", "report", "inspect", "calibrate", "excite", "simulate", "model",
            "watch", "replay"]


def test_the_command_list_is_complete():
    import typer.main

    assert sorted(typer.main.get_command(app).commands) == sorted(COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_help_with_an_example(command):
    result = runner.invoke(app, [command, "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    assert "Example" in result.stdout and f"collide {command}" in result.stdout
    usage = next(line for line in result.stdout.splitlines() if "Usage:" in line)
    assert "{" not in usage and not any(c.islower() for c in usage.split("[OPTIONS]")[1])  # LOG, not {log}
    assert "<bool>" not in result.stdout  # a flag takes no value


def test_every_command_that_writes_takes_o_out_and_output():
    import typer.main

    commands = typer.main.get_command(app).commands
    writers = [name for name, cmd in commands.items()
               if any("--out" in p.opts or "--output" in p.opts for p in cmd.params)]
    assert {"compensate", "locate", "run", "batch", "report", "calibrate", "excite", "simulate"} <= set(writers)
    for name in writers:
        spellings = [set(p.opts) for p in commands[name].params if "--out" in p.opts or "--output" in p.opts]
        assert spellings == [{"-o", "--out", "--output"}], (name, spellings)


def test_locate_run_and_batch_take_the_same_stage_options(tmp_path):
    import typer.main

    from ftcollide.cli.options import STAGE_FLAGS

    commands = typer.main.get_command(app).commands
    for name in ("locate", "run", "batch"):
        params = {p.name: p for p in commands[name].params}
        for flag in STAGE_FLAGS:
            assert flag.name in params, (name, flag.name)
            assert params[flag.name].default == flag.default, (name, flag.name)
    # and they reach the pipeline: an on-level no push reaches finds nothing
    result = runner.invoke(app, ["locate", str(DEMO), "-m", str(DEMO_MODEL), "-o", str(tmp_path / "e.json"), "--json",
                                 "--threshold", "1e6", "--draws", "0"])
    assert result.exit_code == 0, result.stdout + result.stderr
    assert json.loads(result.stdout)["events"] == []
    # a known offset becomes the baseline's start; a bad thread count is refused by name
    result = runner.invoke(app, ["locate", str(DEMO), "-m", str(DEMO_MODEL), "-o", str(tmp_path / "e.json"), "--json",
                                 "--draws", "0", "--bias", "1", "2", "3", "0.1", "0.2", "0.3", "--threads", "2",
                                 "--deriv-order", "2"])
    assert result.exit_code == 0, result.stdout + result.stderr
    assert json.loads(result.stdout)["baseline"]["start_bias"] == [1, 2, 3, 0.1, 0.2, 0.3]
    result = runner.invoke(app, ["run", str(DEMO), "-m", str(DEMO_MODEL), "-o", str(tmp_path / "run"),
                                 "--threads", "0"])
    assert result.exit_code == 2 and "--threads" in result.stderr
    assert not (tmp_path / "run").exists()


def test_compensate_writes_the_residual_and_prints_stage_figures(tmp_path):
    out = tmp_path / "residual.parquet"
    result = runner.invoke(app, ["compensate", str(DEMO), "-m", str(DEMO_MODEL), "-o", str(out)])
    assert result.exit_code == 0, result.stdout + result.stderr
    assert "inertia" in result.stdout and "wrote" in result.stdout
    assert pq.read_table(out).num_rows == 10_000


def test_compensate_json_is_machine_readable(tmp_path):
    out = tmp_path / "residual.csv"
    result = runner.invoke(app, ["compensate", str(DEMO), "-m", str(DEMO_MODEL), "-o", str(out), "--json"])
    assert result.exit_code == 0
    figures = json.loads(result.stdout)
    assert figures["samples"] == 10_000
    # the demo's true bias in fz is 12.4 N (samples/make_samples.py)
    assert abs(figures["bias"]["fz"] - 12.4) < 0.2
    assert figures["stages"]["inertia"]["rms"]["fz"] < figures["stages"]["raw"]["rms"]["fz"]


@pytest.fixture(scope="module")
def good_columns(tmp_path_factory):
    from ftcollide.robot.urdf import load_urdf

    path, *_ = simulated_log(load_urdf(AUBO_URDF), tmp_path_factory.mktemp("good") / "good.parquet",
                             duration_s=1.0)
    return {k: np.asarray(v) for k, v in pq.read_table(path).to_pydict().items()}


def _corpus(name: str, cols: dict, tmp_path):
    """Each bad file of the corpus, and the words its error must say."""
    c = {k: v.copy() for k, v in cols.items()}
    if name == "missing_column.csv":
        del c["my"]
        return write_log(tmp_path / name, c), "missing my"
    if name == "nan.parquet":
        c["q3"][123] = np.nan
        return write_log(tmp_path / name, c), "row 124 column q3: a finite number"
    if name == "inf.csv":
        c["fz"][10] = np.inf
        return write_log(tmp_path / name, c), "line 12 column fz: a finite number"
    if name == "unsorted.csv":
        c["t"][[40, 41]] = c["t"][[41, 40]]
        return write_log(tmp_path / name, c), "line 43 column t: time strictly increasing, got a decrease"
    if name == "duplicate_time.parquet":
        c["t"][300] = c["t"][299]
        return write_log(tmp_path / name, c), "row 301 column t: time strictly increasing, got a duplicate"
    if name == "degrees.parquet":
        for k in range(6):
            c[f"q{k + 1}"] = np.degrees(c[f"q{k + 1}"])
        return write_log(tmp_path / name, c), "pass --angles deg"
    if name == "empty.csv":
        (tmp_path / name).write_bytes(b"")
        return tmp_path / name, "the file is empty"
    if name == "header_only.csv":
        (tmp_path / name).write_text(",".join(c) + "\n")
        return tmp_path / name, "at least one data row"
    if name == "text_in_numbers.csv":
        path = write_log(tmp_path / name, c)
        lines = path.read_text().splitlines()
        cells = lines[5].split(",")
        cells[3] = "oops"
        lines[5] = ",".join(cells)
        path.write_text("\n".join(lines) + "\n")
        return path, "line 6 column q3: a number, got 'oops'"
    if name == "not_parquet.parquet":
        (tmp_path / name).write_bytes(b"PAR1 this is not really parquet")
        return tmp_path / name, "a readable PARQUET file"
    if name == "log.txt":
        (tmp_path / name).write_text("t,q1\n0,0\n")
        return tmp_path / name, "a log ending in .csv, .parquet, .mcap, .db3 or .bag"
    if name == "no_time.csv":
        c.pop("t")
        return write_log(tmp_path / name, c), "a column 't'"
    if name == "ragged.csv":
        path = write_log(tmp_path / name, c)
        lines = path.read_text().splitlines()
        lines[700] = lines[700] + ",1.0"
        path.write_text("\n".join(lines) + "\n")
        return path, "line 701"
    if name == "too_few_joints.csv":
        del c["q6"]
        return write_log(tmp_path / name, c), "q6"
    raise KeyError(name)


CORPUS = ["missing_column.csv", "nan.parquet", "inf.csv", "unsorted.csv", "duplicate_time.parquet",
          "degrees.parquet", "empty.csv", "header_only.csv", "text_in_numbers.csv", "not_parquet.parquet",
          "log.txt", "no_time.csv", "too_few_joints.csv", "ragged.csv"]


@pytest.mark.parametrize("name", CORPUS)
def test_bad_log_gets_one_clear_line_exit_2_and_no_output(name, good_columns, tmp_path):
    path, words = _corpus(name, good_columns, tmp_path)
    before = hashlib.sha256(path.read_bytes()).hexdigest()
    out_dir = tmp_path / "out"
    result = runner.invoke(app, ["compensate", str(path), "-m", str(AUBO_URDF), "-o", str(out_dir / "r.parquet"),
                                 "--bias-window", "0.2", "--strict"])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"error: {path}") and words in lines[0], lines[0]
    assert "Traceback" not in result.stderr + result.stdout
    assert not out_dir.exists() or list(out_dir.iterdir()) == []  # nothing half-written
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before  # inputs are never modified


def test_a_residual_table_is_refused_where_a_raw_log_is_compensated_and_located_where_it_is_asked(tmp_path):
    """Compensating a residual again took the robot's wrench off twice: the demo's gave half its events."""
    from conftest import MODEL

    residual = tmp_path / "residual.parquet"
    assert runner.invoke(app, ["compensate", str(DEMO), "-m", str(MODEL), "-o", str(residual)]).exit_code == 0
    before = hashlib.sha256(residual.read_bytes()).hexdigest()
    for command in (["run", str(residual), "-m", str(MODEL), "--out", str(tmp_path / "run")],
                    ["compensate", str(residual), "-m", str(MODEL), "-o", str(tmp_path / "again.parquet")],
                    ["calibrate", str(residual), "-m", str(MODEL), "-o", str(tmp_path / "cal.toml")]):
        result = runner.invoke(app, command)
        assert result.exit_code == 2, (command, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and f"error: {residual}" in lines[0] and "collide locate" in lines[0], lines
    assert not (tmp_path / "run").exists() and not (tmp_path / "again.parquet").exists()
    assert not (tmp_path / "cal.toml").exists()
    assert hashlib.sha256(residual.read_bytes()).hexdigest() == before
    located = runner.invoke(app, ["locate", str(residual), "-m", str(MODEL), "-o", str(tmp_path / "events.json")])
    assert located.exit_code == 0, located.stderr
    events = json.loads((tmp_path / "events.json").read_text())["events"]
    assert [round(e["t_onset"], 3) for e in events] == [2.0, 4.0, 6.0, 8.0]  # the demo's four pushes


def test_the_sensor_pose_option_moves_the_sensor_and_keeps_its_range(tmp_path):
    from conftest import MODEL

    from ftcollide.robot.load import load_model

    text = (MODEL.read_text().replace('urdf = "', f'urdf = "{MODEL.parent}/'))
    assert "[sensor]" in text
    text = text.replace("[sensor]", "[sensor]\nrange = [500, 500, 1000, 40, 40, 30]")
    (tmp_path / "m.toml").write_text(text)
    model = load_model(tmp_path / "m.toml", sensor_pose=(0.0, 0.0, -0.03, 0.0, 0.0, 0.0))
    assert model.sensor.range == (500.0, 500.0, 1000.0, 40.0, 40.0, 30.0)
    assert np.allclose(np.asarray(model.sensor.T_B_S)[:3, 3], [0.0, 0.0, -0.03])


@pytest.mark.parametrize("args, words", [
    (["-m", "nope.urdf"], "a URDF (.urdf) or model file"),
    (["-m", str(AUBO_URDF), "--stages", "gravity,magic"], "stages among"),
    (["-m", str(AUBO_URDF), "--angles", "grad"], "'rad' or 'deg'"),
    (["-m", str(AUBO_URDF), "--sensor-sign", "3"], "+1 or -1"),
])
def test_bad_options_get_one_clear_line_and_exit_2(args, words, tmp_path):
    result = runner.invoke(app, ["compensate", str(DEMO), "-o", str(tmp_path / "r.parquet"), *args])
    assert result.exit_code == 2
    assert words in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_model_command_lists_bodies_and_mass():
    result = runner.invoke(app, ["model", "-m", str(AUBO_URDF)])
    assert result.exit_code == 0
    assert "9.883 kg" in result.stdout and "upperArm_Link" in result.stdout


def test_locate_on_a_raw_log_compensates_first(tmp_path):
    out = tmp_path / "events.json"
    result = runner.invoke(app, ["locate", str(DEMO), "-m", str(DEMO_MODEL), "-o", str(out), "--draws", "0",
                                 "--bias-window", "0.4"])
    assert result.exit_code == 0, result.stderr
    report = json.loads(out.read_text())
    assert report["source"]["kind"] == "log" and report["summary"]["detected"] == 4


def test_locate_help_has_an_example():
    result = runner.invoke(app, ["locate", "--help"])
    assert result.exit_code == 0 and "collide locate" in result.stdout and "Example" in result.stdout


@pytest.mark.parametrize("args, words", [
    (["--contact", "shove"], "push or pull"),
    (["--plateau", "1.5"], "at most 1 (a fraction of the peak)"),
    (["--threshold", "-3"], "--threshold: a number above 0 (N), got -3"),
    (["--threshold", "nan"], "--threshold: a number above 0 (N), got nan"),
    (["--draws", "-1"], "--draws: a whole number of at least 0"),
])
def test_locate_bad_options_get_one_clear_line(args, words, tmp_path):
    result = runner.invoke(app, ["locate", str(DEMO), "-m", str(DEMO_MODEL), "-o", str(tmp_path / "e.json"), *args])
    assert result.exit_code == 2 and words in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "e.json").exists()


def test_excite_writes_a_trajectory_within_the_joint_limits(tmp_path):
    out = tmp_path / "excitation.parquet"
    result = runner.invoke(app, ["excite", "-m", str(DEMO_MODEL), "-o", str(out), "--duration", "20",
                                 "--candidates", "3"])
    assert result.exit_code == 0, result.stderr
    table = pq.read_table(out)
    assert table.num_rows == 5000
    q = np.column_stack([table.column(f"q{k}").to_numpy() for k in range(1, 7)])
    assert np.abs(q).max() <= 3.05  # the AUBO-i5's limits
    assert np.ptp(q[:250], axis=0).max() == 0.0  # at rest for the first second
    dq = np.column_stack([table.column(f"dq{k}").to_numpy() for k in range(1, 7)])
    assert np.abs(dq).max() <= 1.5  # the default speed bound


def test_every_flag_takes_its_default_from_the_library_option_it_sets():
    import dataclasses

    import typer.main

    from ftcollide.cli.options import COMPENSATE_FLAGS, LOG_FLAGS
    from ftcollide.run import RunOptions

    commands = typer.main.get_command(app).commands
    for command, flags in (("compensate", COMPENSATE_FLAGS), ("run", LOG_FLAGS)):
        params = {p.name: p for p in commands[command].params}
        for flag in flags:
            value = RunOptions()
            for part in flag.field.split("."):  # the field exists where the flag says
                assert part in {f.name for f in dataclasses.fields(value)}, (flag.name, flag.field)
                value = getattr(value, part)
            assert params[flag.name].default == flag.shown(value), (command, flag.name)


def test_a_library_message_names_option_fields_and_the_command_line_shows_flags():
    from ftcollide.base.errors import OptionError
    from ftcollide.cli.options import for_command_line
    from ftcollide.stages.detect import DetectionOptions

    with pytest.raises(OptionError) as caught:
        DetectionOptions(k_on=2.0, k_off=3.0)
    assert str(caught.value) == "`detection.k_off`: at most `detection.k_on` (2), got 3"
    assert for_command_line(str(caught.value)) == "--k-off: at most --k-on (2), got 3"
    assert for_command_line("pass `read.angles='deg'`") == "pass --angles deg"
    assert for_command_line("`detection.band_k`: a number") == "`detection.band_k`: a number"  # no flag sets it


@pytest.mark.parametrize("command", COMMANDS)
def test_help_at_80_columns_shows_every_option_name_whole(command):
    result = CliRunner().invoke(app, [command, "--help"], env={"COLUMNS": "80"})
    assert result.exit_code == 0
    cut = [line for line in result.stdout.splitlines() if "…" in line and line.lstrip("│ *").startswith("-")]
    assert cut == []
