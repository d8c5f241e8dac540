"""A row with blank cells, in any combination of columns, in every kind of log: dropped, counted and said
(or, with ``read.strict``, refused by place), never a crash.

A merged export leaves a row's cells empty where a message was missing; a driver sends NaN where it lost a
reading. The time is the exception: a row without one cannot be placed, so it is always refused.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from conftest import DEMO
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcaplogs import write_bag

from ftcollide.base.errors import InputError
from ftcollide.io.logs import LogReader
from ftcollide.io.options import ReadOptions

ROWS = 300
WRENCH = ("fx", "fy", "fz", "mx", "my", "mz")
JOINTS = tuple(f"q{k}" for k in range(1, 7))
RATES = tuple(f"dq{k}" for k in range(1, 7))
ALL = ("t", *JOINTS, *RATES, *WRENCH)
EXAMPLES = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def demo() -> dict[str, np.ndarray]:
    table = pq.read_table(DEMO).slice(0, ROWS)
    return {c: table.column(c).to_numpy() for c in ALL}


def _read(path, model, strict: bool, wrench_file=None) -> tuple[int, LogReader]:
    read = ReadOptions(strict=strict, wrench_file=wrench_file)
    with LogReader(path, model, read) as reader:
        return sum(len(c) for c in reader), reader


def _csv_with_blanks(path, demo, row: int, blank: set[str]) -> None:
    """The demo's first rows as a CSV, the cells of ``blank`` left empty on data row ``row`` (0-based)."""
    lines = [",".join(ALL)]
    for r in range(ROWS):
        lines.append(",".join("" if (r == row and c in blank) else repr(float(demo[c][r])) for c in ALL))
    path.write_text("\n".join(lines) + "\n")


def _parquet_with_nulls(path, demo, row: int, blank: set[str]) -> None:
    arrays = [pa.array(demo[c], mask=np.arange(ROWS) == row if c in blank else None) for c in ALL]
    pq.write_table(pa.Table.from_arrays(arrays, names=list(ALL)), path)


def _names_one_of(message: str, place: str, blank: set[str]) -> bool:
    """Whether ``message`` names ``place`` and one of the blank columns there."""
    return any(f"{place} column {c}" in message for c in blank)


@EXAMPLES
@given(blank=st.sets(st.sampled_from(ALL), min_size=1), row=st.integers(1, ROWS - 2), kind=st.sampled_from(
    ["csv", "parquet"]), strict=st.booleans())
def test_a_row_with_any_blank_cells_is_dropped_and_said_or_refused_by_place(model, demo, tmp_path, blank, row, kind,
                                                                           strict):
    path = tmp_path / f"blank.{kind}"
    (_csv_with_blanks if kind == "csv" else _parquet_with_nulls)(path, demo, row, blank)
    place = f"line {row + 2}" if kind == "csv" else f"row {row + 1}"
    if strict or "t" in blank:
        with pytest.raises(InputError) as caught:
            _read(path, model, strict)
        assert _names_one_of(str(caught.value), place, {"t"} if "t" in blank else blank), caught.value
        return
    n, reader = _read(path, model, strict)
    assert n == ROWS - 1
    said = reader.dropped_warning()
    assert said is not None and "1 row(s) dropped" in said and _names_one_of(said, f"the first at {place}", blank)


@EXAMPLES
@given(blank=st.sets(st.sampled_from(("t", *JOINTS, *RATES)), min_size=1),
       wrench_blank=st.sets(st.sampled_from(("t", *WRENCH)), min_size=0), row=st.integers(1, ROWS - 2),
       strict=st.booleans())
def test_split_joint_and_wrench_files_drop_or_refuse_rows_with_blank_cells(model, demo, tmp_path, blank,
                                                                            wrench_blank, row, strict):
    joints, wrench = tmp_path / "joints.csv", tmp_path / "wrench.csv"
    jc, wc = ("t", *JOINTS, *RATES), ("t", *WRENCH)
    for path, columns, empty in ((joints, jc, blank), (wrench, wc, wrench_blank)):
        lines = [",".join(columns)] + [",".join("" if (r == row and c in empty) else repr(float(demo[c][r]))
                                                for c in columns) for r in range(ROWS)]
        path.write_text("\n".join(lines) + "\n")
    refused = strict or "t" in blank or "t" in wrench_blank
    if refused:
        with pytest.raises(InputError) as caught:
            _read(joints, model, strict, wrench_file=wrench)
        assert f"line {row + 2} column" in str(caught.value)
        return
    n, reader = _read(joints, model, strict, wrench_file=wrench)
    notes = " ".join(reader.mcap_log.notes)
    assert f"{joints}: 1 row(s) with a missing or non-finite value dropped (the first at line {row + 2}" in notes
    if wrench_blank:
        assert f"{wrench}: 1 row(s)" in notes and n == ROWS - 1
    else:
        assert str(wrench) not in notes and n == ROWS  # a joint sample lost is interpolated over


@pytest.mark.parametrize("kind", ["mcap", "sqlite3", "ros1"])
@pytest.mark.parametrize("strict", [False, True])
def test_a_bag_message_with_non_finite_values_is_dropped_and_said_or_refused(model, demo, tmp_path, kind, strict):
    names = model.joint_names
    q = np.column_stack([demo[c] for c in JOINTS])
    w = np.column_stack([demo[c] for c in WRENCH])
    w[40, [0, 3, 5]] = np.nan  # a wrench message that lost part of its reading
    q[70, 2] = np.nan
    joints = [(t, names, q[i], None) for i, t in enumerate(demo["t"])]
    wrenches = [(t, w[i]) for i, t in enumerate(demo["t"])]
    bag = write_bag(tmp_path / ("bag.bag" if kind == "ros1" else "bag"), joints, wrenches, kind)
    if strict:
        with pytest.raises(InputError) as caught:
            _read(bag, model, strict)
        assert f"at t = {demo['t'][40]:.9f} s" in str(caught.value) or f"at t = {demo['t'][70]:.9f} s" in \
            str(caught.value)
        return
    n, reader = _read(bag, model, strict)
    notes = " ".join(reader.mcap_log.notes)
    assert n == ROWS - 1
    assert f"1 message(s) on /wrench with a missing or non-finite wrench value dropped (the first at t = " \
           f"{demo['t'][40]:.9f} s)" in notes
    assert "1 message(s) on /joint_states with a missing or non-finite joint value dropped" in notes
