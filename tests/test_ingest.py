"""Reading logs: memory stays bounded even when a Parquet file is one huge row group."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from conftest import AUBO_URDF, ROOT

CHILD = """
import sys; sys.path.insert(0, {root!r})
from ftcollide.robot.load import load_model
from ftcollide.io.logs import LogReader
def hwm():
    return [int(x.split()[1]) for x in open("/proc/self/status") if x.startswith("VmHWM")][0] * 1024
m = load_model({model!r})
with LogReader({log!r}, m, chunk_rows=1 << 16) as r:
    base = hwm()  # imports and the open file
    n = sum(len(c) for c in r)
print(n, hwm() - base)
"""


@pytest.mark.slow
def test_a_single_row_group_log_is_read_in_chunks_not_whole(tmp_path):
    n = 3_000_000
    rng = np.random.default_rng(0)
    t = np.arange(n) / 1000.0
    cols = {"t": t} | {f"q{k}": 0.5 * np.sin(0.1 * k * t) for k in range(1, 7)}
    cols |= {c: rng.normal(size=n) for c in ("fx", "fy", "fz", "mx", "my", "mz")}  # noise: no compression
    log = tmp_path / "one_row_group.parquet"
    pq.write_table(pa.table(cols), log, row_group_size=n, compression="none", use_dictionary=False)
    assert pq.ParquetFile(log).metadata.num_row_groups == 1
    code = CHILD.format(root=str(ROOT), model=str(AUBO_URDF), log=str(log))
    rows, growth = map(int, subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                           check=True).stdout.split())
    assert rows == n
    # the row group is 13 columns x 24 MB = 312 MB; reading it into memory whole, as pyarrow's
    # pre-buffering did, grew the peak by 330 MB; read in 1 MB buffers, by about 140 MB
    assert growth < 0.7 * log.stat().st_size, f"peak RSS grew {growth / 1e6:.0f} MB while reading"
