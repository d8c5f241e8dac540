"""The package as a library: one installed name, a public API that imports lightly, typed results."""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys
import zipfile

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
    assert set(config["packages"]) == folders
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
