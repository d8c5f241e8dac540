"""The package as a library: one installed name, a public API that imports lightly, typed results."""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pandas as pd
import pytest
from conftest import DEMO, DEMO_TRUTH, ROOT

import ftcollide


def test_every_public_name_is_listed_and_resolves():
    assert set(ftcollide.__all__) == set(ftcollide._EXPORTS)
    for name in ftcollide.__all__:
        assert getattr(ftcollide, name) is not None, name
    with pytest.raises(AttributeError):
        ftcollide.no_such_name  # noqa: B018


def test_importing_the_package_loads_none_of_the_heavy_libraries():
    code = ("import sys, ftcollide; heavy = ('numpy', 'numba', 'pyarrow', 'scipy', 'pandas', 'matplotlib');"
            "print([m for m in heavy if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.slow
def test_the_readme_python_example_runs_as_written_and_prints_the_demo_events():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"```python\n(.*?)```", text, re.S)
    assert block is not None, "README.md has a ```python block"
    out = subprocess.run([sys.executable, "-c", block.group(1)], capture_output=True, text=True, cwd=ROOT,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    truth = pd.read_csv(DEMO_TRUTH)
    for link in truth["link"]:
        assert link in out.stdout  # every true contact's link, as located
    assert re.search(r"\be4\b", out.stdout) and not re.search(r"\be5\b", out.stdout)  # the demo's four events


@pytest.fixture(scope="module")
def demo_events(model):
    return ftcollide.locate(DEMO, model, ftcollide.RunOptions(locate=ftcollide.LocateOptions(draws=0)))


def test_located_events_are_typed_records_with_the_document_behind_them(demo_events):
    assert len(demo_events) == len(demo_events.document["events"]) >= 1
    for e, record in zip(demo_events, demo_events.document["events"], strict=True):
        assert isinstance(e, ftcollide.Event)
        assert e.id == record["id"] and e.record is record
        assert e.force_n == tuple(record["force"]) and e.peak_force_n == record["peak_force"]
        assert e.point_m is None or e.point_m == tuple(record["point"])
        assert e.truth_id is None and e.distance_error_m is None  # not evaluated yet


def test_the_frame_holds_the_table_of_events_csv(demo_events):
    from ftcollide.stages.events import to_csv

    frame = demo_events.to_frame()
    written = pd.read_csv(__import__("io").StringIO(to_csv(demo_events.document)))
    assert list(frame.columns) == list(written.columns)
    pd.testing.assert_frame_equal(frame[["t_onset", "peak_force", "point_x"]], written[["t_onset", "peak_force",
                                                                                         "point_x"]])


def test_evaluate_returns_new_events_and_leaves_its_input_as_it_was(demo_events, model):
    before = copy.deepcopy(demo_events.document)
    evaluated = ftcollide.evaluate(demo_events, DEMO_TRUTH, model)
    assert demo_events.document == before
    assert evaluated.summary["matched"] == len(pd.read_csv(DEMO_TRUTH))
    assert all(e.truth_id is not None and e.distance_error_m < 0.005 for e in evaluated)
    assert json.loads(evaluated.to_json())["events"][0]["truth_id"] == evaluated[0].truth_id


def test_a_run_result_gives_its_events_as_records(tmp_path, model):
    options = ftcollide.RunOptions(locate=ftcollide.LocateOptions(draws=0), residual=False, events_mcap=False)
    result = ftcollide.run_pipeline(DEMO, model, tmp_path / "out", DEMO_TRUTH, options)
    assert [e.id for e in result.events] == [e["id"] for e in result.report["events"]]
    assert not (tmp_path / "out" / "residual.parquet").exists() and not (tmp_path / "out" / "events.mcap").exists()


def test_a_bad_option_names_its_field_as_the_library_spells_it():
    with pytest.raises(ftcollide.OptionError) as caught:
        ftcollide.ReadOptions(angles="grad")
    assert caught.value.field == "read.angles" and "`read.angles`" in str(caught.value)


def test_every_package_folder_is_installed():
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    folders = {"ftcollide." + ".".join(p.parent.relative_to(ROOT / "pipeline").parts)
               for p in (ROOT / "pipeline").rglob("__init__.py")}
    folders = {f.rstrip(".") for f in folders} | {"ftcollide.cli"}
    data = set(config["package-data"])  # folders of data files, packages to setuptools as well
    assert all((ROOT / "pipeline" / Path(*d.split(".")[1:])).is_dir() for d in data)
    assert set(config["packages"]) == folders | data
    assert config["package-dir"] == {"ftcollide": "pipeline", "ftcollide.cli": "cli"}


@pytest.mark.slow
def test_the_wheel_installs_one_distinctively_named_package(tmp_path):
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(ROOT)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    [wheel] = tmp_path.glob("ftcollide-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names} == {"ftcollide", wheel.name.split("-")[0] + "-" +
                                                 wheel.name.split("-")[1] + ".dist-info"}
    assert "ftcollide/cli/main.py" in names and "ftcollide/stages/compensate/stream.py" in names
    entry = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith("entry_points.txt"))).decode()
    assert "collide = ftcollide.cli.main:run" in entry



def test_the_command_line_starts_without_importing_any_stage():
    code = ("import sys, ftcollide.cli.main; heavy = ('numba', 'scipy', 'pyarrow', 'matplotlib', 'ftcollide.run', "
            "'ftcollide.stages.detect', 'ftcollide.stages.compensate'); print([m for m in heavy if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"  # its flags' defaults come from the light option modules


def test_a_dataframe_or_a_mapping_of_columns_is_located_as_its_file_would_be(demo_events, model):
    frame = pd.read_parquet(DEMO)
    options = ftcollide.RunOptions(locate=ftcollide.LocateOptions(draws=0))
    for given in (frame, {c: frame[c].to_numpy() for c in frame.columns}):
        events = ftcollide.locate(given, model, options)
        assert [e.point_m for e in events] == [e.point_m for e in demo_events]


def test_data_in_memory_gets_the_checks_and_messages_of_a_file(model):
    frame = pd.read_parquet(DEMO)
    with pytest.raises(ftcollide.InputError, match="the DataFrame given: column fx: numbers, got object values"):
        ftcollide.locate(frame.assign(fx=frame["fx"].astype(str)), model)
    with pytest.raises(ftcollide.InputError, match="the columns given: column fx: as many rows as column t"):
        ftcollide.locate({c: frame[c].to_numpy()[: 100 if c == "fx" else None] for c in frame.columns}, model)
    bad = frame.copy()
    bad.loc[5, "t"] = bad.loc[4, "t"] - 1.0
    with pytest.raises(ftcollide.InputError, match="the DataFrame given: row 6 column t: time strictly increasing"):
        ftcollide.locate(bad, model)
    with pytest.raises(ftcollide.InputError, match="a path, a pandas DataFrame or a mapping"):
        ftcollide.locate(42, model)


def test_compensate_log_and_run_pipeline_take_a_dataframe(model, tmp_path):
    frame = pd.read_parquet(DEMO)
    result = ftcollide.compensate_log(frame, model)
    assert result.samples == len(frame)
    run = ftcollide.run_pipeline(frame, model, tmp_path / "out", DEMO_TRUTH,
                                 ftcollide.RunOptions(locate=ftcollide.LocateOptions(draws=0), events_mcap=False))
    assert run.report["summary"]["matched"] == 4 and run.report["source"]["input"] == "the DataFrame given"


@pytest.mark.parametrize("given", ["log", "residual"])
def test_an_input_is_opened_once_and_its_kind_decided_once(model, tmp_path, monkeypatch, given):
    from ftcollide.io import residual, source, tables

    path = DEMO
    if given == "residual":
        path = tmp_path / "residual.parquet"
        ftcollide.compensate_log(DEMO, model, out=path)
    opened, decided = [], []
    real_init, real_table = tables.TableFile.__init__, source._table

    def counting_init(self, *args, **kwargs):
        opened.append(args[0])
        real_init(self, *args, **kwargs)

    def counting_table(*args, **kwargs):
        decided.append(args[0])
        return real_table(*args, **kwargs)

    monkeypatch.setattr(tables.TableFile, "__init__", counting_init)
    monkeypatch.setattr(source, "_table", counting_table)
    monkeypatch.setattr(residual, "residual_wrench", None)  # (locate reads no residual outside the reader)
    events = ftcollide.locate(path, model, ftcollide.RunOptions(locate=ftcollide.LocateOptions(draws=0)))
    assert len(events) == 4
    assert len(opened) == 1 and len(decided) == 1
