"""A wrong set-up is said, never silently computed: another arm's model, joints converted twice, a model
calibrated on another arm, another log's truth; and messages in the user's words (flags, not fields).

Each case is one a new user meets with the bundled files; each warns in one line naming the figure.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from conftest import DEMO, DEMO_TRUTH, MODEL, ROOT, UR5E_URDF
from typer.testing import CliRunner

from ftcollide.cli.main import app
from ftcollide.cli.options import FIELD_FLAGS

runner = CliRunner()
EXCITATION = ROOT / "samples" / "logs" / "excitation.parquet"
MISFIT = re.compile(r"the model does not fit the arm in this log: its residual is (\w+) ([0-9.]+)×")


def _run(tmp_path: Path, *args: str) -> tuple[dict, str]:
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", *args, "--out", str(out), "--no-mcap", "--draws", "0"])
    assert result.exit_code == 0, result.stderr
    return json.loads((out / "summary.json").read_text()), result.stderr


def test_the_demo_and_its_bundled_model_fit_and_say_nothing_of_it(tmp_path):
    summary, stderr = _run(tmp_path, str(DEMO), "-m", str(MODEL), "--truth", str(DEMO_TRUTH))
    assert summary["model_fit"]["fits"] and max(summary["model_fit"]["ratio"].values()) < 1.5
    assert "does not fit" not in stderr and "warning" not in stderr


@pytest.mark.slow
def test_joints_in_radians_read_as_degrees_warn_of_the_misfit_and_of_the_unit(tmp_path):
    summary, stderr = _run(tmp_path, str(DEMO), "-m", str(MODEL), "--angles", "deg")
    worst = MISFIT.search(stderr)
    assert worst and float(worst.group(2)) > 100  # the figure: the residual against the noise
    assert "with --angles deg every joint stays within ±0.0297 rad" in stderr and "radians already" in stderr
    assert not summary["model_fit"]["fits"]
    assert "scaled channel" not in stderr  # the sensor checks speak of a model that fits: not said
    assert "the robot does not move in the log (10 s)" in summary["derivatives"]["note"]  # not "10 minutes"
    assert all("`" not in w for w in summary["warnings"])  # flags, as printed, not the library's field names


@pytest.mark.slow
def test_another_robots_model_on_the_demo_is_said_to_misfit(tmp_path):
    summary, stderr = _run(tmp_path, str(DEMO), "-m", str(UR5E_URDF))
    worst = MISFIT.search(stderr)
    assert worst and float(worst.group(2)) > 10 and summary["model_fit"]["worst_axis"] == worst.group(1)


@pytest.mark.slow
def test_a_model_calibrated_on_another_arm_is_said_to_misfit_naming_that_arm(tmp_path):
    calibrated = tmp_path / "heavy.toml"
    done = runner.invoke(app, ["calibrate", str(EXCITATION), "-m", str(MODEL), "-o", str(calibrated)])
    assert done.exit_code == 0, done.stderr
    assert "1.5 times heavier" in calibrated.read_text()  # what the sample says it recorded, carried over
    _summary, stderr = _run(tmp_path, str(DEMO), "-m", str(calibrated), "--truth", str(DEMO_TRUTH))
    assert MISFIT.search(stderr) and "this model was calibrated on" in stderr and "1.5 times heavier" in stderr


def test_the_excitation_sample_says_what_it_recorded():
    import pyarrow.parquet as pq

    said = pq.read_schema(EXCITATION).metadata[b"collide.recording"].decode()
    assert "1.5 times heavier" in said and "AUBO-i5" in said
    assert "1.5 times heavier" in (ROOT / "samples" / "README.md").read_text()


@pytest.mark.slow
def test_another_recordings_truth_is_said_not_to_belong_to_the_log(tmp_path):
    sim = tmp_path / "sim"
    done = runner.invoke(app, ["simulate", str(ROOT / "samples" / "scenarios" / "pushes.toml"), "--out", str(sim)])
    assert done.exit_code == 0, done.stderr
    summary, stderr = _run(tmp_path, str(DEMO), "-m", str(MODEL), "--truth", str(sim / "truth.csv"))
    [said] = [w for w in summary["warnings"] if "may belong to another log" in w]
    assert re.search(r"\d+ of its \d+ matched true contacts lies? [0-9 to]+ mm off their event's line of action",
                     said)
    assert "may belong to another log" in stderr


def test_every_option_a_library_message_names_has_a_flag():
    """A message the command line prints names flags: every option field a library message or option check
    names has one (`for_command_line` rewrites them); the few without are set from Python only."""
    python_only = {"baseline.k", "calibration.cell_gain", "compensation.backend", "detection.band_k"}
    names = set()
    for path in (ROOT / "pipeline").rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        for pattern in (r"option\(['\"]([a-z_.]+)['\"]", r"OptionError\(['\"]([a-z_.]+)['\"]",
                        r"check_number\(['\"]([a-z_.]+)['\"]"):
            names |= set(re.findall(pattern, text))
    missing = sorted(n for n in names if n not in FIELD_FLAGS and n not in python_only
                     and not n.startswith("locate.overlap."))
    assert missing == []


def test_inspect_with_a_time_unit_shows_the_rate_and_duration_in_it():
    result = runner.invoke(app, ["inspect", str(DEMO.with_suffix(".csv")), "--time-unit", "ms", "--json"])
    assert result.exit_code == 0, result.stderr
    [rows] = [s for s in json.loads(result.stdout)["streams"] if s["name"] == "rows"]
    assert rows["rate_hz"] == pytest.approx(1e6) and rows["duration_s"] == pytest.approx(9.999e-3)


def test_a_log_without_a_time_column_is_told_to_name_it_with_column(tmp_path):
    text = DEMO.with_suffix(".csv").read_text().splitlines()
    log = tmp_path / "zeit.csv"
    log.write_text("\n".join([text[0].replace('"t"', '"zeit"', 1), *text[1:300]]) + "\n")
    result = runner.invoke(app, ["run", str(log), "-m", str(MODEL), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "name it with --column t=NAME" in result.stderr


def test_a_column_named_by_the_model_file_is_said_to_come_from_its_columns_table(tmp_path):
    cell = tmp_path / "cell.toml"
    cell.write_text(f'urdf = "{MODEL.with_suffix(".urdf")}"\n[columns]\nt = "zeit"\n')
    result = runner.invoke(app, ["run", str(DEMO), "-m", str(cell), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "named for t by the model file's [columns] table" in result.stderr and "--column" not in result.stderr


def test_locate_on_a_log_without_a_wrench_says_what_it_takes(tmp_path):
    text = DEMO.with_suffix(".csv").read_text().splitlines()
    log = tmp_path / "joints.csv"
    log.write_text("\n".join(",".join(line.split(",")[:13]) for line in text[:300]) + "\n")
    result = runner.invoke(app, ["locate", str(log), "-m", str(MODEL), "-o", str(tmp_path / "e.json")])
    assert result.exit_code == 2
    assert "missing fx" in result.stderr and "collide compensate" in result.stderr and "collide run" in result.stderr


def _readme_error_rows() -> list[tuple[str, str]]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## When something goes wrong", 1)[1].split("\n## ", 1)[0]
    return [(m.group(1), m.group(2)) for m in re.finditer(r"^\| `([^`]+)` \| (.+) \|$", section, re.M)]


README_ROWS = _readme_error_rows()


def test_the_readme_lists_its_errors():
    assert len(README_ROWS) >= 8


@pytest.mark.slow
@pytest.mark.parametrize("message", [m for m, _ in README_ROWS])
def test_every_row_of_the_readmes_error_table_is_what_the_tool_prints(message, tmp_path):
    """Each abridged message (its parts between the ellipses) appears, in that order, in what the tool prints
    for the case the row names."""
    args, expect_exit = _case(message, tmp_path)
    result = runner.invoke(app, args)
    assert result.exit_code == expect_exit, result.stderr
    printed = " ".join(result.stderr.split())
    parts = [p.strip() for p in message.split("…") if p.strip(" :")]
    at = 0
    for part in parts:
        found = printed.find(" ".join(part.split()), at)
        assert found >= 0, f"{part!r} not in {printed!r}"
        at = found + len(part)


def _case(message: str, tmp: Path) -> tuple[list[str], int]:
    """The command that prints ``message``, and its exit status."""
    demo_csv = DEMO.with_suffix(".csv")
    lines = demo_csv.read_text().splitlines()
    out = ["--out", str(tmp / "out")]
    if "none by that name" in message:
        return ["run", str(tmp / "nope.csv"), "-m", str(MODEL), *out], 2
    if "ground-truth table" in message:
        return ["run", str(DEMO_TRUTH), "-m", str(MODEL), *out], 2
    if "look like degrees" in message:
        import numpy as np
        import pandas as pd

        frame = pd.read_parquet(DEMO)
        for k in range(1, 7):
            frame[f"q{k}"] = np.degrees(frame[f"q{k}"])
        frame.to_parquet(tmp / "deg.parquet")
        return ["run", str(tmp / "deg.parquet"), "-m", str(MODEL), *out], 2
    if "sensor-sign" in message:
        import pandas as pd

        frame = pd.read_parquet(DEMO)
        for c in ("fx", "fy", "fz", "mx", "my", "mz"):
            frame[c] = -frame[c]
        frame.to_parquet(tmp / "flipped.parquet")
        return ["run", str(tmp / "flipped.parquet"), "-m", str(MODEL), *out], 2
    if "times in seconds" in message:
        log = tmp / "ms.csv"
        header, *rows = lines
        log.write_text("\n".join([header, *(",".join([str(1000 * float(r.split(",")[0])), *r.split(",")[1:]])
                                            for r in rows[:3000])]) + "\n")
        return ["run", str(log), "-m", str(MODEL), *out], 2
    if "time increasing from row to row" in message:
        log = tmp / "frozen.csv"
        header, *rows = lines
        log.write_text("\n".join([header, *("0," + r.split(",", 1)[1] for r in rows)]) + "\n")
        return ["run", str(log), "-m", str(MODEL), *out], 2
    if "residual table" in message:
        residual = tmp / "residual.parquet"
        runner.invoke(app, ["compensate", str(DEMO), "-m", str(MODEL), "-o", str(residual)])
        return ["run", str(residual), "-m", str(MODEL), *out], 2
    if "states no sensor mount" in message:
        return ["run", str(DEMO), "-m", str(MODEL.with_suffix(".urdf")), *out, "--no-mcap", "--draws", "0"], 0
    if "row(s) dropped" in message:
        log = tmp / "blank.csv"
        header, *rows = lines
        cells = rows[499].split(",")
        names = header.replace('"', "").split(",")
        for c in ("fx", "fy", "fz", "mx", "my", "mz"):
            cells[names.index(c)] = ""
        rows[499] = ",".join(cells)
        log.write_text("\n".join([header, *rows]) + "\n")
        return ["run", str(log), "-m", str(MODEL), *out, "--no-mcap", "--draws", "0"], 0
    raise AssertionError(f"no case for the README's row {message!r}: add one")


def test_every_link_in_the_readme_and_the_docs_leads_to_a_file():
    broken = []
    for page in [ROOT / "README.md", *(ROOT / "docs").glob("*.md"), ROOT / "samples" / "README.md"]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text(encoding="utf-8")):
            if target.startswith(("http://", "https://", "mailto:")):
                continue
            if not (page.parent / target).exists():
                broken.append(f"{page.relative_to(ROOT)} -> {target}")
    assert broken == []


def test_the_readme_reads_in_five_minutes():
    assert (ROOT / "README.md").stat().st_size <= 15_000
