"""Promises held under damaged input, awkward layouts and faults: one line, exit 2, nothing half-written.

Each test is one class of fault; the committed corpus (tests/data/bad) holds the damaged files.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from conftest import DEMO, MODEL, ROOT, write_table
from typer.testing import CliRunner

from ftcollide.cli.main import app, main
from ftcollide.io.logs import read_log
from ftcollide.stages.compensate import CompensationOptions, compensate_log

COLLIDE = [sys.executable, "-m", "ftcollide.cli"]
runner = CliRunner()



@pytest.fixture(scope="module")
def demo_table():
    return pq.read_table(DEMO).slice(0, 4000)


def one_line(result, words: str) -> None:
    assert result.exit_code == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and words in lines[0], lines
    assert "Traceback" not in result.stderr + result.stdout


@pytest.mark.slow
@pytest.mark.parametrize("group_rows", [1, 2, 10])
def test_parquet_row_groups_of_any_size_give_every_sample(demo_table, model, tmp_path, group_rows):
    rows = demo_table.slice(0, 1000)
    pq.write_table(rows, tmp_path / "one.parquet")
    pq.write_table(rows, tmp_path / "groups.parquet", row_group_size=group_rows)
    assert pq.ParquetFile(tmp_path / "groups.parquet").num_row_groups == 1000 // group_rows
    assert len(read_log(tmp_path / "groups.parquet", model)) == 1000
    reference = compensate_log(tmp_path / "one.parquet", model, keep=True).residual
    got = compensate_log(tmp_path / "groups.parquet", model, keep=True).residual
    for column in reference:
        np.testing.assert_array_equal(got[column], reference[column])


def test_a_timestamp_column_t_is_read_as_seconds_since_the_epoch(demo_table, model, tmp_path):
    t0 = 1.7e9
    ns = ((demo_table["t"].to_numpy() + t0) * 1e9).astype("int64")
    stamped = demo_table.set_column(0, "t", pa.array(ns, pa.timestamp("ns")))
    pq.write_table(stamped, tmp_path / "stamped.parquet")
    chunk = read_log(tmp_path / "stamped.parquet", model)
    np.testing.assert_allclose(chunk.t, demo_table["t"].to_numpy() + t0, rtol=0, atol=1e-6)
    # CSV with ISO 8601 times
    iso = pa.array(ns, pa.timestamp("ns", tz="UTC")).cast(pa.string())
    pacsv.write_csv(demo_table.set_column(0, "t", iso), tmp_path / "iso.csv")
    chunk = read_log(tmp_path / "iso.csv", model)
    np.testing.assert_allclose(chunk.t, demo_table["t"].to_numpy() + t0, rtol=0, atol=1e-6)


def test_a_csv_header_with_spaces_after_the_commas_is_read(demo_table, model, tmp_path):
    pacsv.write_csv(demo_table, tmp_path / "plain.csv", pacsv.WriteOptions(quoting_style="none"))
    lines = (tmp_path / "plain.csv").read_text().splitlines()
    lines[0] = ", ".join(lines[0].split(","))
    (tmp_path / "spaced.csv").write_text("\n".join(lines) + "\n")
    a, b = read_log(tmp_path / "plain.csv", model), read_log(tmp_path / "spaced.csv", model)
    np.testing.assert_array_equal(a.wrench, b.wrench)


def test_a_csv_with_a_byte_order_mark_and_windows_line_ends_is_read(demo_table, model, tmp_path):
    pacsv.write_csv(demo_table, tmp_path / "plain.csv")
    text = (tmp_path / "plain.csv").read_text()
    (tmp_path / "excel.csv").write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode())  # as Excel saves
    a, b = read_log(tmp_path / "plain.csv", model), read_log(tmp_path / "excel.csv", model)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.wrench, b.wrench)
    lines = text.splitlines()
    lines[7] = lines[7].replace(",", ",x", 1)  # a damaged cell is still placed right, past the mark
    (tmp_path / "bad.csv").write_bytes(b"\xef\xbb\xbf" + "\n".join(lines).encode())
    one_line(runner.invoke(app, ["compensate", str(tmp_path / "bad.csv"), "-m", str(MODEL), "-o",
                                 str(tmp_path / "r.parquet")]), "line 8 column q1")
    assert not (tmp_path / "r.parquet").exists()


def test_joint_columns_beyond_the_models_joints_are_said_other_columns_not(demo_table, model, tmp_path):
    pq.write_table(demo_table.append_column("q7", demo_table["q1"]), tmp_path / "seven.parquet")
    pq.write_table(demo_table.append_column("temperature", demo_table["q1"]), tmp_path / "extra.parquet")
    seven = compensate_log(tmp_path / "seven.parquet", model)
    extra = compensate_log(tmp_path / "extra.parquet", model)
    assert [w for w in seven.warnings if "beyond the model's 6 joints (q7)" in w]
    assert not [w for w in extra.warnings if "beyond the model" in w]


@pytest.mark.parametrize(("scale", "unit"), [(1e3, "milliseconds"), (1e6, "microseconds"), (1e9, "nanoseconds")])
def test_times_in_another_unit_than_seconds_are_one_line_naming_the_unit(demo_table, tmp_path, scale, unit):
    t = demo_table["t"].to_numpy() * scale
    column = pa.array(t.astype("int64")) if scale > 1e3 else pa.array(t)  # ns and µs stamps are integers
    pq.write_table(demo_table.set_column(0, "t", column), tmp_path / "log.parquet")
    for command in ("compensate", "run"):
        out = tmp_path / ("r.parquet" if command == "compensate" else "out")
        one_line(runner.invoke(app, [command, str(tmp_path / "log.parquet"), "-m", str(MODEL), "-o", str(out)]),
                 f"column t: times in seconds, samples at most 0.5 s apart; they are {1e-3 * scale:g} s apart: "
                 f"if t is in {unit}")
        assert not out.exists()


def test_a_csv_whose_lines_all_end_with_a_comma_is_read_and_one_whose_header_alone_does_is_one_line(
        demo_table, model, tmp_path):
    pacsv.write_csv(demo_table, tmp_path / "plain.csv", pacsv.WriteOptions(quoting_style="none"))
    lines = (tmp_path / "plain.csv").read_text().splitlines()
    (tmp_path / "commas.csv").write_text("\n".join(line + "," for line in lines) + "\n")
    a, b = read_log(tmp_path / "plain.csv", model), read_log(tmp_path / "commas.csv", model)
    np.testing.assert_array_equal(a.wrench, b.wrench)
    np.testing.assert_array_equal(a.q, b.q)
    (tmp_path / "header.csv").write_text("\n".join([lines[0] + ","] + lines[1:]) + "\n")
    one_line(runner.invoke(app, ["compensate", str(tmp_path / "header.csv"), "-m", str(MODEL), "-o",
                                 str(tmp_path / "r.parquet")]), "line 2: 20 comma-separated values as in the header")


def test_a_text_for_a_missing_value_is_one_line_showing_the_text(demo_table, tmp_path):
    pacsv.write_csv(demo_table, tmp_path / "plain.csv", pacsv.WriteOptions(quoting_style="none"))
    lines = (tmp_path / "plain.csv").read_text().splitlines()
    cells = lines[300].split(",")
    cells[3] = "NULL"  # pyarrow reads it (and nan, N/A, …) as a missing value: the message shows the text
    (tmp_path / "null.csv").write_text("\n".join(lines[:300] + [",".join(cells)] + lines[301:]) + "\n")
    result = runner.invoke(app, ["compensate", str(tmp_path / "null.csv"), "-m", str(MODEL), "-o",
                                 str(tmp_path / "r.parquet"), "--strict"])
    one_line(result, "line 301 column q3: a number, found 'NULL'")
    assert not (tmp_path / "r.parquet").exists()


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_an_output_equal_to_the_input_is_refused_and_the_input_kept(demo_table, tmp_path, suffix):
    path = tmp_path / f"log{suffix}"
    (pq.write_table if suffix == ".parquet" else pacsv.write_csv)(demo_table, path)
    before = hashlib.sha256(path.read_bytes()).hexdigest()
    one_line(runner.invoke(app, ["compensate", str(path), "-m", str(MODEL), "-o", str(path)]), "is an input")
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before


def test_an_output_folder_that_is_a_file_or_unwritable_is_one_line(tmp_path):
    blocker = tmp_path / "taken"
    blocker.write_text("not a folder")
    for command in (["run", str(DEMO), "-m", str(MODEL), "--out", str(blocker)],
                    ["compensate", str(DEMO), "-m", str(MODEL), "-o", str(blocker / "r.parquet")]):
        one_line(runner.invoke(app, command), str(blocker))
    assert blocker.read_text() == "not a folder"
    one_line(runner.invoke(app, ["run", str(DEMO), "-m", str(MODEL), "--out", "/proc/collide-out"]), "/proc")


WRITERS = {  # each command that writes, with OUT where its output goes
    "compensate": ["compensate", str(DEMO), "-m", str(MODEL), "-o", "OUT/r.parquet"],
    "locate": ["locate", str(DEMO), "-m", str(MODEL), "-o", "OUT/events.json", "--draws", "0"],
    "run": ["run", str(DEMO), "-m", str(MODEL), "-o", "OUT", "--draws", "0"],
    "batch": ["batch", str(DEMO), "-m", str(MODEL), "-o", "OUT", "--sequential", "--draws", "0"],
    "report": ["report", "EVENTS", "-o", "OUT"],
    "calibrate": ["calibrate", str(ROOT / "samples" / "logs" / "excitation.parquet"), "-m", str(MODEL),
                  "-o", "OUT/c.toml"],
    "excite": ["excite", "-m", str(MODEL), "-o", "OUT/x.csv", "--duration", "10"],
    "simulate": ["simulate", str(ROOT / "samples" / "scenarios" / "pushes.toml"), "-o", "OUT"],
}


@pytest.fixture(scope="module")
def events_json(tmp_path_factory):
    path = tmp_path_factory.mktemp("events") / "events.json"
    assert runner.invoke(app, ["locate", str(DEMO), "-m", str(MODEL), "-o", str(path), "--draws", "0"]).exit_code == 0
    return path


@pytest.mark.slow
@pytest.mark.parametrize("place", ["a file", "unwritable"])
@pytest.mark.parametrize("command", sorted(WRITERS))
def test_every_command_given_an_impossible_output_says_so_in_one_line(tmp_path, events_json, command, place):
    if place == "a file":
        target = tmp_path / "taken"
        target.write_text("not a folder")
    else:
        target = Path("/proc/collide-out")  # not writable, even by root
    args = [a.replace("OUT", str(target)).replace("EVENTS", str(events_json)) for a in WRITERS[command]]
    one_line(runner.invoke(app, args), str(target))
    if place == "a file":
        assert target.read_text() == "not a folder"
        assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]  # nothing left beside it


@pytest.mark.slow
def test_a_run_that_fails_leaves_no_folder_and_a_rerun_no_stale_outputs(tmp_path):
    out = tmp_path / "out"
    bad = ROOT / "tests" / "data" / "bad" / "nan.parquet"
    one_line(runner.invoke(app, ["run", str(bad), "-m", str(MODEL), "--out", str(out), "--strict"]),
             "a finite number")
    assert not out.exists()
    assert runner.invoke(app, ["run", str(DEMO), "-m", str(MODEL), "--out", str(out)]).exit_code == 0
    assert (out / "events.mcap").exists()
    assert runner.invoke(app, ["run", str(DEMO), "-m", str(MODEL), "--out", str(out), "--no-mcap"]).exit_code == 0
    assert not (out / "events.mcap").exists()  # not left over from the first run
    assert not list(tmp_path.glob("out.partial-*"))


@pytest.fixture
def full_disk(tmp_path):
    """A 256 KiB tmpfs filled to its last 8 KiB, unmounted afterwards whatever happens."""
    mount = tmp_path / "small"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root and mount rights)")
    try:
        with open(mount / "filler", "wb", buffering=0) as fh:
            try:
                while True:
                    fh.write(b"\0" * 4096)
            except OSError:
                pass
        (mount / "filler").write_bytes(b"\0" * (os.path.getsize(mount / "filler") - 8192))
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], capture_output=True)


@pytest.mark.slow
@pytest.mark.parametrize("command", ["run", "compensate", "locate", "simulate", "report"])
def test_a_full_disk_is_one_line_and_leaves_nothing(tmp_path, full_disk, command):
    mount = full_disk
    target = mount / "out"
    args = {
        "run": ["run", str(DEMO), "-m", str(MODEL), "--out", str(target)],
        "compensate": ["compensate", str(DEMO), "-m", str(MODEL), "-o", str(target / "r.parquet")],
        "locate": ["locate", str(DEMO), "-m", str(MODEL), "-o", str(target / "events.json")],
        "simulate": ["simulate", str(ROOT / "samples" / "scenarios" / "pushes.toml"), "--out", str(target)],
        "report": None,
    }[command]
    if command == "report":
        ok = tmp_path / "ok"
        assert runner.invoke(app, ["run", str(DEMO), "-m", str(MODEL), "--out", str(ok)]).exit_code == 0
        args = ["report", str(ok / "events.json"), "--out", str(target)]
    result = runner.invoke(app, args)
    one_line(result, "the disk is full")
    assert sorted(p.name for p in mount.iterdir()) == ["filler"]  # no folder made for an output that failed


def _start_run(out: Path, log: Path):
    env = dict(os.environ)
    return subprocess.Popen([*COLLIDE, "run", str(log), "-m", str(MODEL), "--out", str(out)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


@pytest.fixture(scope="module")
def long_log(tmp_path_factory):
    """The demo log repeated to 60 s, so that a run lasts long enough to be stopped half way."""
    table = pq.read_table(DEMO)
    t = table["t"].to_numpy()
    parts = [table.set_column(0, "t", pa.array(t + k * (t[-1] + t[1] - t[0]))) for k in range(6)]
    path = tmp_path_factory.mktemp("long") / "long.parquet"
    pq.write_table(pa.concat_tables(parts), path)
    return path


@pytest.mark.slow
@pytest.mark.parametrize("sig, status", [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_a_stopped_run_leaves_nothing_behind(tmp_path, long_log, sig, status):
    out = tmp_path / "out"
    proc = _start_run(out, long_log)
    time.sleep(3.0)  # inside the run: past the imports, into compensation
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == status, stderr
    assert stderr.decode().strip().splitlines()[-1].startswith("error: stopped by")
    assert not out.exists() and not list(tmp_path.glob("out.partial-*"))


@pytest.mark.slow
def test_what_a_killed_run_left_is_cleaned_by_the_next(tmp_path, long_log):
    out = tmp_path / "out"
    proc = _start_run(out, long_log)
    time.sleep(3.0)
    proc.kill()
    proc.communicate(timeout=30)
    assert not out.exists()  # a killed run may leave its staging folder, never a half output folder
    assert runner.invoke(app, ["run", str(DEMO), "-m", str(MODEL), "--out", str(out)]).exit_code == 0
    assert not list(tmp_path.glob("out.partial-*"))


def test_usage_errors_are_one_line_with_the_help_command(capsys):
    assert main(["run", str(DEMO), "--modle", "x"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: No such option: --modle") and "collide run --help" in err[0]
    assert main(["compensate"]) in (0, 2)  # the command's help


@pytest.mark.parametrize("doc, place", [
    ({"format": "collide-events/1"}, "source"),
    ({"format": "collide-events/1", "source": {"input": "x", "model": "y"}, "events": [{"id": "e1"}], "summary": {},
      "thresholds": {}, "noise": {}}, "events[0]"),
])
def test_an_events_json_missing_keys_is_one_line(tmp_path, doc, place):
    path = tmp_path / "events.json"
    path.write_text(json.dumps(doc))
    one_line(runner.invoke(app, ["report", str(path), "--out", str(tmp_path / "out")]), place)


@pytest.mark.parametrize("top, motion, place", [
    ('seed = "abc"\nduration_s = 2.0', '[motion]\nkind = "static"\nq = [0, 0, 0, 0, 0, 0]', "seed"),
    ("duration_s = 2.0\nmotion = 5", "", "motion"),
    ("duration_s = 1e12", '[motion]\nkind = "static"\nq = [0, 0, 0, 0, 0, 0]', "duration_s"),
])
def test_a_bad_scenario_is_one_line(tmp_path, top, motion, place):
    path = tmp_path / "bad.toml"
    path.write_text(f'model = "{MODEL}"\n{top}\n{motion}\n')
    one_line(runner.invoke(app, ["simulate", str(path), "--out", str(tmp_path / "sim")]), place)
    assert not (tmp_path / "sim").exists()


def test_calibrate_refuses_a_one_row_log_and_a_zero_stride(demo_table, tmp_path):
    pq.write_table(demo_table.slice(0, 1), tmp_path / "one.parquet")
    one_line(runner.invoke(app, ["calibrate", str(tmp_path / "one.parquet"), "-m", str(MODEL), "-o",
                                 str(tmp_path / "c.toml")]), "at least")
    one_line(runner.invoke(app, ["calibrate", str(DEMO), "-m", str(MODEL), "-o", str(tmp_path / "c.toml"),
                                 "--stride", "0"]), "--stride")


def test_without_a_writable_cache_numba_gets_a_folder_of_its_own(monkeypatch, tmp_path):
    import ftcollide.base.cache as cache

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("COLLIDE_CACHE_DIR", "/proc/collide-cache")  # never writable
    real = cache._writable
    monkeypatch.setattr(cache, "_writable", lambda f: False if "__pycache__" in str(f) else real(f))
    cache.ensure_numba_cache()
    folder = Path(os.environ["NUMBA_CACHE_DIR"])
    assert folder.name.startswith("collide-numba-") and cache._writable(folder)


def chain_urdf_and_log(folder: Path, n: int, samples: int) -> tuple[Path, Path]:
    """A serial chain of ``n`` revolute joints (axes turning x, y, z) and a log of it moving."""
    inertial = '<inertial><origin xyz="0 0 0.025"/><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" ' \
               'iyy="1e-5" iyz="0" izz="1e-5"/></inertial>'
    links = [f'<link name="l{k}">{inertial}<collision><origin xyz="0 0 0.025"/><geometry><cylinder radius="0.01" '
             'length="0.05"/></geometry></collision></link>' for k in range(n + 1)]
    joints = [f'<joint name="j{k}" type="revolute"><parent link="l{k - 1}"/><child link="l{k}"/><origin '
              f'xyz="0 0 0.05"/><axis xyz="{("1 0 0", "0 1 0", "0 0 1")[k % 3]}"/><limit lower="-3" upper="3" '
              'effort="1" velocity="1"/></joint>' for k in range(1, n + 1)]
    urdf = folder / "chain.urdf"
    urdf.write_text('<robot name="chain">' + "".join(links + joints) + "</robot>")
    t = np.arange(samples) / 1000.0
    cols = {"t": t} | {f"q{k + 1}": 0.1 * np.sin(t * (1 + k % 7)) for k in range(n)}
    cols |= {c: np.zeros(t.size) for c in ("fx", "fy", "fz", "mx", "my", "mz")}
    log = folder / "chain.parquet"
    pq.write_table(pa.table(cols), log)
    return urdf, log


@pytest.mark.slow
def test_a_200_joint_chain_compensates_in_bounded_memory(tmp_path):
    urdf, log = chain_urdf_and_log(tmp_path, 200, 3000)
    code = (f"import resource, sys; sys.path.insert(0, {str(ROOT)!r})\n"
            "from ftcollide.robot.load import load_model; from ftcollide.stages.compensate import compensate_log\n"
            f"compensate_log({str(log)!r}, load_model({str(urdf)!r}))\n"
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert int(done.stdout.split()[-1]) * 1024 < 2 * 2**30


def _mutants(blob: bytes, rng: np.random.Generator, n: int):
    """``n`` damaged copies: a few bytes changed, sometimes cut short, sometimes a line doubled or dropped."""
    for _ in range(n):
        b = bytearray(blob)
        for _ in range(int(rng.integers(1, 8))):
            b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
        if rng.random() < 0.3:
            b = b[: int(rng.integers(0, len(b)))]
        if rng.random() < 0.2 and b"\n" in b:
            lines = bytes(b).split(b"\n")
            k = int(rng.integers(0, len(lines)))
            lines.insert(k, lines[k]) if rng.random() < 0.5 else lines.pop(k)
            b = bytearray(b"\n".join(lines))
        yield bytes(b)


@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".mcap"])
def test_damaged_logs_give_only_collide_errors_through_every_reader(model, demo_table, tmp_path, suffix):
    """A fixed-seed campaign: every mutant is read by compensation, by the split-file reader and by inspect."""
    from ftcollide.base.errors import CollideError
    from ftcollide.io.inspect import inspect_log
    from ftcollide.io.logs import ReadOptions

    small = demo_table.slice(0, 600)
    source = tmp_path / f"source{suffix}"
    if suffix in (".csv", ".parquet"):
        write_table(small, source)
    else:
        source = ROOT / "tests" / "data" / "good_small.mcap"
        if not source.exists():
            pytest.fail("tests/data/good_small.mcap is missing (tests/data/bad/make_corpus.py writes it)")
    wrench = tmp_path / "wrench.parquet"
    pq.write_table(small.select(["t", "fx", "fy", "fz", "mx", "my", "mz"]), wrench)
    rng = np.random.default_rng(20261215)
    for k, blob in enumerate(_mutants(source.read_bytes(), rng, 40)):
        path = tmp_path / f"m{k}{suffix}"
        path.write_bytes(blob)
        for read in (lambda p: compensate_log(p, model, CompensationOptions(bias_window_s=0.05)),
                     lambda p: inspect_log(p, model),
                     lambda p: compensate_log(p, model, CompensationOptions(bias_window_s=0.05),
                                              read=ReadOptions(wrench_file=wrench)) if suffix != ".mcap" else None):
            try:
                read(path)
            except CollideError:
                pass


def test_a_log_in_milliseconds_is_one_line_saying_so(demo_table, tmp_path):
    path = tmp_path / "ms.parquet"
    pq.write_table(demo_table.set_column(0, "t", pa.array(demo_table["t"].to_numpy() * 1000.0)), path)
    for command in (["run", str(path), "-m", str(MODEL), "--out", str(tmp_path / "out")],
                    ["locate", str(path), "-m", str(MODEL), "-o", str(tmp_path / "e.json")]):
        one_line(runner.invoke(app, command), "if t is in milliseconds")
    assert not (tmp_path / "out").exists() and not (tmp_path / "e.json").exists()


def test_a_symbolic_link_loop_as_the_log_is_one_line_saying_so(tmp_path):
    loop = tmp_path / "loop.csv"
    loop.symlink_to(loop)
    for command in (["compensate", str(loop), "-m", str(MODEL), "-o", str(tmp_path / "r.parquet")],
                    ["run", str(loop), "-m", str(MODEL), "--out", str(tmp_path / "out")]):
        one_line(runner.invoke(app, command), "a symbolic link that loops or leads nowhere")


def test_a_number_python_reads_but_a_csv_reader_does_not_is_named_by_its_line(demo_table, tmp_path):
    pacsv.write_csv(demo_table, tmp_path / "plain.csv", pacsv.WriteOptions(quoting_style="none"))
    lines = (tmp_path / "plain.csv").read_text().splitlines()
    cells = lines[50].split(",")
    cells[3] = "-8_4"  # float("-8_4") is -84 in Python
    lines[50] = ",".join(cells)
    (tmp_path / "underscore.csv").write_text("\n".join(lines) + "\n")
    one_line(runner.invoke(app, ["compensate", str(tmp_path / "underscore.csv"), "-m", str(MODEL), "-o",
                                 str(tmp_path / "r.parquet")]), "line 51 column q3: a number, got '-8_4'")
