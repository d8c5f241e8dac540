"""Staged compensation on MuJoCo-simulated logs: what each stage removes, streaming, signs, units."""

from __future__ import annotations

import math

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from simlog import COLUMNS, simulated_log, write_log

from ftcollide.base.errors import InputError
from ftcollide.io.logs import ReadOptions
from ftcollide.stages.compensate import CompensationOptions, compensate_log

BIAS = np.array([4.0, -2.5, 11.0, 0.4, -0.3, 0.06])


def residual(result):
    return np.column_stack([result.residual[c] for c in COLUMNS])


def test_with_exact_derivatives_the_residual_is_round_off(aubo, tmp_path):
    path, *_, wrench = simulated_log(aubo, tmp_path / "log.parquet", speed=2.0, with_dq=True, with_ddq=True)
    opts = CompensationOptions(stages=("gravity", "inertia"))
    result = compensate_log(path, aubo, opts, keep=True)
    dynamic = np.abs(result.residual["inertia_fx"]).max()
    assert np.abs(residual(result)).max() <= 1e-6 * max(dynamic, 1.0)


def test_with_derivatives_from_q_at_1khz_the_residual_stays_under_one_percent(aubo, tmp_path):
    path, *_ = simulated_log(aubo, tmp_path / "log.parquet", speed=2.0)
    result = compensate_log(path, aubo, CompensationOptions(stages=("gravity", "inertia")), keep=True)
    assert result.derivatives_estimated
    inertia = np.column_stack([result.residual[f"inertia_{c}"] for c in COLUMNS])
    peak = np.abs(inertia).max(axis=0)
    assert np.all(np.abs(residual(result)).max(axis=0) <= 0.01 * peak)


def test_each_stage_lowers_the_residual(aubo, tmp_path):
    path, *_ = simulated_log(aubo, tmp_path / "log.parquet", speed=2.0, bias=BIAS, noise=(0.2, 0.02))
    norms = []
    for stages in [(), ("gravity",), ("bias", "gravity"), ("bias", "gravity", "inertia")]:
        result = compensate_log(path, aubo, CompensationOptions(stages=stages), keep=True)
        norms.append(np.sqrt((residual(result) ** 2).mean()))
    assert norms[0] > norms[1] > norms[2] > norms[3]
    # what is left is the sensor noise, not model error
    assert norms[3] < 1.3 * np.sqrt((3 * 0.2**2 + 3 * 0.02**2) / 6)


def test_bias_is_estimated_from_the_rest_window(aubo, tmp_path):
    path, *_ = simulated_log(aubo, tmp_path / "log.parquet", bias=BIAS, noise=(0.2, 0.02), rest_s=0.6)
    result = compensate_log(path, aubo, CompensationOptions(bias_window_s=0.5))
    assert np.all(np.abs(result.bias - BIAS) <= np.repeat([0.05, 0.005], 3))
    assert result.warnings == []


def test_given_bias_is_used_as_is(aubo, tmp_path):
    path, *_ = simulated_log(aubo, tmp_path / "log.parquet", bias=BIAS)
    result = compensate_log(path, aubo, CompensationOptions(bias=tuple(BIAS)), keep=True)
    assert result.bias_source == "given"
    np.testing.assert_array_equal(result.residual["bias_fz"], BIAS[2])


def test_bias_window_longer_than_the_log_is_refused(aubo, tmp_path):
    path, *_ = simulated_log(aubo, tmp_path / "log.parquet", duration_s=0.3)
    with pytest.raises(InputError, match="longer than the 0.5 s rest window"):
        compensate_log(path, aubo, CompensationOptions(bias_window_s=0.5))


def test_streaming_in_small_chunks_gives_the_whole_log_result(aubo, tmp_path):
    path, *_ = simulated_log(aubo, tmp_path / "log.parquet", speed=2.0, bias=BIAS, noise=(0.2, 0.02))
    whole = compensate_log(path, aubo, keep=True)
    chunked = compensate_log(path, aubo, keep=True, chunk_rows=777)  # cuts filter windows
    for key in whole.residual:
        np.testing.assert_allclose(chunked.residual[key], whole.residual[key], rtol=0, atol=1e-12)
    np.testing.assert_allclose(chunked.stats.rms, whole.stats.rms, rtol=1e-12)


def test_csv_and_parquet_logs_give_the_same_residual(aubo, tmp_path):
    path, *_ = simulated_log(aubo, tmp_path / "log.parquet", bias=BIAS)
    table = pq.read_table(path).to_pydict()
    csv = write_log(tmp_path / "log.csv", {k: np.asarray(v) for k, v in table.items()})
    a = compensate_log(path, aubo, keep=True)
    b = compensate_log(csv, aubo, keep=True)
    np.testing.assert_allclose(residual(b), residual(a), atol=1e-9)


def test_a_sensor_reporting_the_opposite_sign_is_handled_by_the_model(aubo, tmp_path):
    from ftcollide.robot.model import SensorMount

    plain, *_ = simulated_log(aubo, tmp_path / "plain.parquet", bias=BIAS)
    flipped, *_ = simulated_log(aubo, tmp_path / "flipped.parquet", bias=BIAS, sign=-1)
    flipped_model = aubo.with_sensor(SensorMount(aubo.sensor.T_B_S, sign=-1))
    a = compensate_log(plain, aubo, keep=True)
    b = compensate_log(flipped, flipped_model, keep=True)
    np.testing.assert_allclose(residual(b), residual(a), atol=1e-12)


def test_degrees_are_accepted_only_when_declared(aubo, tmp_path):
    # with sensor noise: on a noise-free log every filter leaves round-off, and which one the tuning keeps
    # then turns on the last bit of q (the degrees' conversion)
    path, *_ = simulated_log(aubo, tmp_path / "log.parquet", noise=(0.2, 0.02))
    table = {k: np.asarray(v) for k, v in pq.read_table(path).to_pydict().items()}
    for k in range(6):
        table[f"q{k + 1}"] = np.degrees(table[f"q{k + 1}"])
    deg = write_log(tmp_path / "deg.parquet", table)
    with pytest.raises(InputError, match="look like degrees: pass `read.angles='deg'`"):
        compensate_log(deg, aubo)
    a = compensate_log(path, aubo, keep=True)
    b = compensate_log(deg, aubo, keep=True, read=ReadOptions(angles="deg"))
    np.testing.assert_allclose(residual(b), residual(a), atol=1e-9)


def test_with_stage_columns_the_table_has_every_stage_of_the_contract(aubo, tmp_path):
    path, *_ = simulated_log(aubo, tmp_path / "log.parquet")
    out = tmp_path / "out" / "residual.parquet"
    result = compensate_log(path, aubo, out=out, stage_columns=True)
    table = pq.read_table(out)
    expected = ["t", *(f"q{k}" for k in range(1, 7)), *COLUMNS]
    expected += [f"{s}_{c}" for s in ("bias", "gravity", "inertia") for c in COLUMNS]
    assert table.column_names == expected
    assert table.num_rows == result.samples
    assert math.isclose(table.column("t")[0].as_py(), 0.0)


def test_a_failure_midway_leaves_no_output(aubo, tmp_path):
    path, *_ = simulated_log(aubo, tmp_path / "log.parquet")
    table = {k: np.asarray(v) for k, v in pq.read_table(path).to_pydict().items()}
    table["fy"][2500] = np.nan
    bad = write_log(tmp_path / "bad.parquet", table)
    out = tmp_path / "residual.parquet"
    with pytest.raises(InputError, match="row 2501 column fy"):
        compensate_log(bad, aubo, out=out, chunk_rows=1000, read=ReadOptions(strict=True))
    assert not out.exists()
    assert list(tmp_path.glob(".residual*")) == []


def test_residual_rows_satisfy_the_schema(aubo, tmp_path):
    import json

    import jsonschema
    from conftest import ROOT

    schema = json.loads((ROOT / "schemas" / "residual.schema.json").read_text())
    path, *_ = simulated_log(aubo, tmp_path / "log.parquet", duration_s=1.0)
    out = tmp_path / "residual.csv"
    compensate_log(path, aubo, out=out)
    import pyarrow.csv as pacsv

    rows = pacsv.read_csv(out).to_pylist()
    for row in rows[:: max(1, len(rows) // 50)]:
        jsonschema.validate(row, schema)
    bad = dict(rows[0], extra=1.0)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)


def test_parquet_output_compresses_only_the_columns_that_compress(aubo, tmp_path):
    path, *_ = simulated_log(aubo, tmp_path / "log.parquet")
    out = tmp_path / "residual.parquet"
    result = compensate_log(path, aubo, out=out, keep=True, stage_columns=True)
    meta = pq.ParquetFile(out).metadata.row_group(0)
    codec = {meta.column(i).path_in_schema: meta.column(i).compression for i in range(meta.num_columns)}
    # the bias and the gravity force (M g in any pose) are constant; t and the rest are left plain
    snappy = {*(f"bias_{c}" for c in COLUMNS), "gravity_fx", "gravity_fy", "gravity_fz"}
    assert {c for c, v in codec.items() if v == "SNAPPY"} >= snappy
    assert all(codec[c] == "UNCOMPRESSED" for c in ("t", "fx", "q2", "inertia_mx", "gravity_mx"))
    table = pq.read_table(out)
    for name, values in result.residual.items():
        assert np.array_equal(table.column(name).to_numpy(), np.broadcast_to(values, (result.samples,)))


def test_the_default_residual_table_is_lean_and_still_read_as_a_residual(aubo, tmp_path):
    from ftcollide.io.source import open_input
    from ftcollide.stages.stream import residual_chunks

    path, *_ = simulated_log(aubo, tmp_path / "log.parquet", duration_s=1.0)
    for suffix in (".parquet", ".csv"):
        lean, full = tmp_path / f"lean{suffix}", tmp_path / f"full{suffix}"
        result = compensate_log(path, aubo, out=lean)
        compensate_log(path, aubo, out=full, stage_columns=True)
        if suffix == ".parquet":
            names = pq.read_schema(lean).names
        else:
            names = open(lean).readline().strip().replace('"', "").split(",")
        assert names == ["t", *(f"q{k + 1}" for k in range(aubo.n_joints)), *COLUMNS, *(f"bias_{c}" for c in COLUMNS)]
        opened = open_input(lean)
        assert opened.kind == "residual"
        np.testing.assert_array_equal(opened.residual.bias, result.bias)
        (_, q_lean, w_lean, *_), = list(residual_chunks(lean, aubo, chunk_rows=1 << 20))
        (_, q_full, w_full, *_), = list(residual_chunks(full, aubo, chunk_rows=1 << 20))
        np.testing.assert_array_equal(w_lean, w_full)
        np.testing.assert_array_equal(q_lean, q_full)
    assert pq.read_schema(tmp_path / "lean.parquet").metadata[b"collide.format"] == b"collide-residual/2"


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 300), min_size=1, max_size=25), st.sampled_from([(0, 0, 0), (26, 26, 52), (51, 0, 52),
                                                                                 (101, 101, 202)]),
       st.sampled_from([0, 1, 37, 400]))
def test_pieces_tile_the_log_once_with_their_context_for_any_chunk_sizes(sizes, margins, align):
    from ftcollide.io.logs import LogChunk
    from ftcollide.stages.compensate.pieces import with_margins

    before, after, span = margins
    n = sum(sizes)
    t = np.arange(n) * 1e-3
    q = np.vstack([t, -t])
    w = np.vstack([t * k for k in range(6)])
    bounds = np.cumsum([0, *sizes])
    chunks = (LogChunk(t[a:b], q[:, a:b], None, None, w[:, a:b], int(a))
              for a, b in zip(bounds[:-1], bounds[1:], strict=True))
    done = 0
    for piece in with_margins(chunks, before, after, span, align):
        kept = piece.t[piece.lo:piece.hi]
        assert piece.origin == done - piece.lo
        if align and not piece.ends[1]:
            assert (done + kept.size) % align == 0  # every piece but the last ends on a block
        np.testing.assert_array_equal(kept, t[done:done + kept.size])  # in order, each sample once
        np.testing.assert_array_equal(piece.wrench, w[:, done:done + kept.size])
        first = done - piece.lo  # the context is the log's own samples around them
        np.testing.assert_array_equal(piece.t, t[first:first + piece.t.size])
        np.testing.assert_array_equal(piece.q, q[:, first:first + piece.t.size])
        assert piece.lo >= min(before, done) and piece.t.size - piece.hi >= min(after, n - done - kept.size)
        assert piece.ends[0] == (first == 0)  # the fit at the log's start is wanted where the context begins there
        assert not piece.ends[1] or first + piece.t.size == n
        assert piece.t.size >= min(span, n)  # a whole filter window, where the log has one
        done += kept.size
        last = piece
    assert done == n
    assert last.ends[1] or not after  # the log's last samples are fitted at its end


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize(("causal", "window"), [(False, 0.1), (True, 0.1), (False, 0.35), (True, 0.35)],
                         ids=["centred", "causal", "centred, long window (FFT)", "causal, long window (FFT)"])
def test_a_log_with_a_gap_and_late_timestamps_gives_the_same_bits_for_any_chunking(aubo, tmp_path, causal, window,
                                                                                   backend):
    import pyarrow as pa

    from ftcollide.stages.derivatives import DerivativeOptions

    rng = np.random.default_rng(2)
    n = 12000
    t = np.arange(n) / 1000.0
    t[5000:] += 0.5  # a dropout
    late = rng.choice(np.arange(8000, 11000), 40, replace=False)
    t[late] += 3e-4  # some samples stamped late
    q = 0.5 * np.sin(np.outer(t, [0.7, 1.1, 0.9, 1.7, 2.1, 2.9]))
    cols = {"t": t} | {f"q{k + 1}": q[:, k] for k in range(6)} | {c: rng.normal(size=n) for c in COLUMNS}
    log = tmp_path / "log.parquet"
    pq.write_table(pa.table(cols), log)
    options = CompensationOptions(bias=(0.0,) * 6, derivatives=DerivativeOptions(window, 3, causal), backend=backend)
    runs = [compensate_log(log, aubo, options, keep=True, chunk_rows=rows).residual for rows in (97, 1000, 1 << 20)]
    assert np.isfinite(runs[0]["fx"]).all()
    for run in runs[1:]:
        for key in COLUMNS:
            np.testing.assert_array_equal(run[key], runs[0][key])


DEMO = __import__("conftest").ROOT / "samples" / "logs" / "demo.parquet"


@pytest.mark.parametrize(("column", "factor", "words"), [(None, 1.0, None), ("my", -1.0, "opposite sign"),
                                                         ("fx", 1000.0, "a unit a thousand times too small"),
                                                         ("mx", 0.0, "does not measure this axis")],
                         ids=["as recorded", "an axis negated", "fx in mN", "a dead channel"])
def test_an_axis_that_does_not_follow_the_robots_own_wrench_is_said(aubo, tmp_path, column, factor, words):
    import pyarrow as pa

    table = pq.read_table(DEMO)
    if column is not None:  # a constant offset too: the bias takes it, the scale is what is judged
        at = table.schema.get_field_index(column)
        table = table.set_column(at, column, pa.array(table[column].to_numpy() * factor + 5.0))
    pq.write_table(table, tmp_path / "log.parquet")
    runs = [compensate_log(tmp_path / "log.parquet", aubo, chunk_rows=rows) for rows in (997, 1 << 17)]
    assert runs[0].axis_scale == runs[1].axis_scale  # the same samples for any chunking
    scale = np.array(runs[0].axis_scale, dtype=float)
    said = [w for w in runs[0].warnings if "scale far from 1" in w]
    if column is None:  # the sample's four pushes are left out: each axis follows within 1 %
        np.testing.assert_allclose(scale, 1.0, atol=0.01)
        assert said == []
        return
    k = COLUMNS.index(column)
    want = {-1.0: (-1.5, -0.8), 1000.0: (900.0, 3000.0), 0.0: (-0.1, 0.1)}[factor]
    assert want[0] < scale[k] < want[1]
    assert np.all(np.abs(np.delete(scale, k) - 1.0) < 0.01)  # the others are not blamed
    assert len(said) == 1 and column in said[0] and words in said[0]


@pytest.mark.slow
def test_small_chunks_are_written_in_row_groups_of_a_useful_size_with_the_same_bits(aubo, tmp_path):
    from ftcollide.io.residual import GROUP_ROWS

    path, *_ = simulated_log(aubo, tmp_path / "log.parquet", duration_s=150.0, noise=(0.2, 0.02))
    whole = compensate_log(path, aubo, out=tmp_path / "whole.parquet")
    small = compensate_log(path, aubo, out=tmp_path / "small.parquet", chunk_rows=4096)
    groups = pq.ParquetFile(tmp_path / "small.parquet").metadata
    rows = [groups.row_group(k).num_rows for k in range(groups.num_row_groups)]
    assert sum(rows) == small.samples == whole.samples == 150_000
    assert len(rows) > 1 and all(r >= GROUP_ROWS // 2 for r in rows[:-1])  # not one group per 4096-row chunk
    assert pq.read_table(tmp_path / "small.parquet").equals(pq.read_table(tmp_path / "whole.parquet"))
