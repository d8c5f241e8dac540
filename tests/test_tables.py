"""`make tables`, reduced: Tables 2-6 and their figures, checked against the paper's headline figures."""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd
import pytest
from conftest import ROOT

sys.path.insert(0, str(ROOT / "bench"))

import tables  # noqa: E402

# simulations, calibrations, subprocesses: `make check` leaves them out; one worker makes the tables once
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("tables")]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    out = tmp_path_factory.mktemp("tables")
    return out, tables.make_tables(out, quick=True, skip=("table1",))


def test_every_table_has_a_markdown_and_a_csv_with_the_same_rows(made):
    out, frames = made
    for name, frame in frames.items():
        md = (out / f"{name}.md").read_text(encoding="utf-8")
        rows = [line for line in md.splitlines() if line.startswith("| ")]
        assert len(rows) == len(frame) + 1  # the header row
        assert "our" in md.splitlines()[2].lower() or "ours" in md.lower()  # says whose numbers these are
        assert len(pd.read_csv(out / f"{name}.csv")) == len(frame)
    for figure in ("figure8_forces", "figure9_moments", "figure10_relative_error", "figure13_position_errors"):
        assert (out / f"{figure}.png").stat().st_size > 10_000


def test_table2_finds_each_constructed_scenario_and_its_point(made):
    t2 = made[1]["table2"]
    assert list(t2["computed_case"]) == list(t2["case"])
    hits = t2[t2["x_mm"] != "none"]
    assert len(hits) == 6 and (hits["error_mm"].astype(float) < 1e-3).all()


def test_table3_ik_tracks_the_rectangle(made):
    t3 = made[1]["table3"]
    assert (t3["ik_tracking_error_m"] < 1e-9).all() and len(t3) == 12


def test_table4_force_and_moment_errors_meet_the_papers_bound_on_fz_mx_my(made):
    t4 = made[1]["table4"]
    rows = t4[t4["measure"] == "δ max, 1 kHz samples, where loaded"]
    assert len(rows) == 3
    for axis in ("fz", "mx", "my"):
        assert (rows[axis].astype(float) <= tables.PAPER_FORCE_ERROR).all(), axis


def test_table6_positions_are_found_within_the_papers_bound_and_improve_with_force(made):
    t6 = made[1]["table6"]
    assert (t6["found"] == "yes").all() and t6["link_right"].astype(bool).all()
    assert t6["rel_max"].max() <= tables.PAPER_POSITION_ERROR
    for _, group in t6.groupby("position"):
        err = group.sort_values("force_N")["euclidean_mm"].to_numpy()
        assert err[-1] < err[0]
    mean = t6.groupby("position")["euclidean_mm"].mean()
    assert mean["γ"] < mean["α"]  # nearer the sensor, smaller errors (the paper's observation)
    assert np.isfinite(t6["one_sample_euclidean_mm"].astype(float)).all()


def test_the_docs_quote_the_committed_tables():
    import pandas as pd

    doc = (ROOT / "docs" / "tables.md").read_text(encoding="utf-8")
    t6 = pd.read_csv(ROOT / "tables" / "table6.csv")
    assert f"largest per-axis relative error {100 * t6['rel_max'].max():.1f} %" in doc
    assert f"Euclidean error {t6['euclidean_mm'].min():.1f}–{t6['euclidean_mm'].max():.0f} mm" in doc


def test_compensating_a_table_reads_and_writes_it_without_importing_pandas(tmp_path):
    """pyarrow's own conversions import pandas (0.4 s of every command's start); the table's columns go to
    and from NumPy by their buffers instead, with the same values."""
    import subprocess
    import sys

    import pyarrow as pa
    import pyarrow.parquet as pq
    from conftest import DEMO, MODEL

    from ftcollide.io.tables import arrow_table, plain_numpy

    table = pq.read_table(DEMO).slice(0, 3000).replace_schema_metadata(None)
    pq.write_table(table, tmp_path / "log.parquet")
    code = ("import sys; from ftcollide.robot.load import load_model; "
            "from ftcollide.stages.compensate import compensate_log; "
            f"compensate_log({str(tmp_path / 'log.parquet')!r}, load_model({str(MODEL)!r}), "
            f"out={str(tmp_path / 'r.parquet')!r}); print('pandas' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"
    chunked = pa.chunked_array([pa.array([1.0, 2.0]), pa.array([], pa.float64()), pa.array([3.5])])
    np.testing.assert_array_equal(plain_numpy(chunked), [1.0, 2.0, 3.5])
    np.testing.assert_array_equal(plain_numpy(pa.array([1, None, 3])), [1.0, np.nan, 3.0])  # nulls: pyarrow's way
    cols = {"t": np.arange(4.0), "t_ns": np.arange(4, dtype=np.int64) * 10**9, "x": np.arange(8.0)[::2]}
    back = arrow_table(cols)
    assert back.schema.types == [pa.float64(), pa.int64(), pa.float64()]
    for k, v in cols.items():
        np.testing.assert_array_equal(back.column(k).to_numpy(), v)
