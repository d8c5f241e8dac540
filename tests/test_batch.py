"""`collide batch`: many logs on a local Dask cluster, the same events as `collide run`, failures kept apart."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from conftest import MODEL, ROOT
from typer.testing import CliRunner

from ftcollide.base.errors import InputError
from ftcollide.batch import BATCH_OPTIONS, find_logs, run_batch
from ftcollide.cli.main import app
from ftcollide.robot.load import load_model
from ftcollide.run import RunOptions, run_pipeline

pytestmark = pytest.mark.slow  # simulations, calibrations, subprocesses: `make check` leaves them out

LOGS = ROOT / "samples" / "logs"


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """Two good logs (the demo as Parquet and as MCAP) and a truncated CSV, in nested folders."""
    root = tmp_path_factory.mktemp("fleet")
    (root / "cell-a").mkdir()
    (root / "cell-b" / "day2").mkdir(parents=True)
    shutil.copy(LOGS / "demo.parquet", root / "cell-a" / "arm1.parquet")
    shutil.copy(LOGS / "demo.mcap", root / "cell-b" / "day2" / "arm2.mcap")
    (root / "cell-b" / "broken.csv").write_bytes((LOGS / "demo.csv").read_bytes()[:3000])
    return root


@pytest.fixture(scope="module")
def batched(fleet, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    result = run_batch([fleet], load_model(MODEL), out, BATCH_OPTIONS, workers=2)
    return out, result


def test_a_local_cluster_of_two_workers_runs_every_log(batched):
    _, result = batched
    assert result.mode == "dask, local cluster of 2 worker processes"
    assert {r.log.split("/")[-1]: r.status for r in result.logs} == {
        "arm1.parquet": "done", "arm2.mcap": "done", "broken.csv": "failed"}


def test_each_log_has_the_events_of_a_sequential_collide_run(batched, fleet, tmp_path):
    _, result = batched
    model = load_model(MODEL)
    for r in (r for r in result.logs if r.status == "done"):
        alone = run_pipeline(r.log, model, tmp_path / "alone", options=RunOptions(events_mcap=False)).report
        batch_doc = json.loads((ROOT / r.folder / "events.json").read_text())
        assert batch_doc["events"] == alone["events"] and len(alone["events"]) == 4


def test_a_corrupt_log_is_reported_with_its_message_and_leaves_no_folder(batched):
    out, result = batched
    [bad] = result.failed
    assert "broken.csv" in bad.message and "line" in bad.message
    summary = json.loads((out / "fleet" / "summary.json").read_text())
    assert summary["failed"] == [{"log": _from_fleet(out, bad.log), "message": bad.message}]
    assert not (out / bad.folder).exists()


def _from_fleet(out, path) -> str:
    """A path as the fleet's outputs name it: relative to the fleet folder."""
    import os

    return Path(os.path.relpath(Path(path).resolve(), (out / "fleet").resolve())).as_posix()


def test_the_fleet_table_holds_every_event_with_its_log(batched):
    out, result = batched
    table = pq.read_table(out / "fleet" / "events").to_pandas()
    assert len(table) == 8 and set(table["log"]) == {_from_fleet(out, r.log) for r in result.logs
                                                     if r.status == "done"}
    summary = json.loads((out / "fleet" / "summary.json").read_text())
    assert sum(summary["per_link"].values()) == 8 and summary["per_day"] == {"log time": 8}
    assert "Failed logs" in (out / "fleet" / "report.html").read_text()


def test_a_rerun_skips_the_logs_already_done_and_retries_the_failed(batched, fleet):
    out, _ = batched
    again = run_batch([fleet], load_model(MODEL), out, BATCH_OPTIONS, use_dask=False)
    assert sorted(r.status for r in again.logs) == ["failed", "skipped", "skipped"]
    assert len(pq.read_table(out / "fleet" / "events")) == 8


def test_other_options_are_not_skipped(batched, fleet):
    out, _ = batched
    again = run_batch([fleet / "cell-a"], load_model(MODEL), out, replace(BATCH_OPTIONS, residual=True), use_dask=False)
    assert again.mode.startswith("sequential") and [r.status for r in again.logs] == ["done"]
    assert (out / again.logs[0].folder / "residual.parquet").exists()


def test_the_command_exits_1_when_a_log_failed_and_names_it(fleet, tmp_path):
    result = CliRunner().invoke(app, ["batch", str(fleet / "cell-b" / "*.csv"), str(fleet / "cell-a"), "-m",
                                      str(MODEL), "--out", str(tmp_path / "o"), "--sequential"])
    assert result.exit_code == 1
    assert "broken.csv" in result.stdout and "sequential" in result.stderr


def test_an_input_naming_no_log_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="a log file, a folder holding logs"):
        find_logs([tmp_path / "nothing-*.mcap"])


def test_without_dask_the_logs_run_one_by_one_and_it_says_so(fleet, tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # as if the cluster extra were not installed
    result = run_batch([fleet / "cell-a"], load_model(MODEL), tmp_path, BATCH_OPTIONS)
    assert result.mode == "sequential in this process: Dask is not installed (pip install 'ftcollide[cluster]')"
    assert [r.status for r in result.logs] == ["done"]


def test_tables_beside_the_logs_that_are_not_logs_are_left_out_and_listed(tmp_path):
    shutil.copy(LOGS / "demo.parquet", tmp_path / "arm.parquet")
    shutil.copy(LOGS / "demo_truth.csv", tmp_path / "arm_truth.csv")
    pq.write_table(pq.read_table(LOGS / "excitation.parquet", columns=["t", "q1", "q2", "q3", "q4", "q5", "q6"]),
                   tmp_path / "trajectory.parquet")
    (tmp_path / "cut.csv").write_bytes((LOGS / "demo.csv").read_bytes()[:3000])  # a log, damaged: still taken
    ignored: list = []
    found = find_logs([tmp_path], ignored=ignored)
    assert sorted(p.name for p in found) == ["arm.parquet", "cut.csv"]
    assert sorted(p.name for p in ignored) == ["arm_truth.csv", "trajectory.parquet"]
    assert [p.name for p in find_logs([tmp_path / "arm_truth.csv"])] == ["arm_truth.csv"]  # named: taken
    with pytest.raises(InputError, match="a folder holding logs"):
        find_logs([tmp_path / "*_truth.csv"])


def test_the_fleet_outputs_name_logs_relative_to_their_folder_and_carry_each_logs_warnings(tmp_path):
    """A contact-free excitation log run with the nominal model (the arm it recorded is 1.5x heavier): its
    misfit warning reaches logs.csv, summary.json and the fleet report; no absolute path appears in them."""
    import csv

    logs = tmp_path / "logs"
    logs.mkdir()
    shutil.copy(LOGS / "excitation.parquet", logs / "heavy_arm.parquet")
    shutil.copy(LOGS / "demo.parquet", logs / "demo.parquet")
    out = tmp_path / "out"
    run_batch([logs], load_model(MODEL), out, BATCH_OPTIONS, use_dask=False)
    summary = json.loads((out / "fleet" / "summary.json").read_text())
    assert set(summary["per_log"]) == {"../../logs/demo.parquet", "../../logs/heavy_arm.parquet"}
    [said] = summary["warnings"]["../../logs/heavy_arm.parquet"][:1]
    assert "the model does not fit the arm" in said and "demo.parquet" not in summary["warnings"]
    rows = {r["log"]: r for r in csv.DictReader((out / "fleet" / "logs.csv").open())}
    assert "does not fit" in rows["../../logs/heavy_arm.parquet"]["warnings"]
    page = (out / "fleet" / "report.html").read_text()
    assert "does not fit the arm" in page
    for text in (page, (out / "fleet" / "logs.csv").read_text(), json.dumps(summary)):
        assert str(tmp_path) not in text
