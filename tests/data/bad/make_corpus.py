"""Regenerate the bad-input corpus: `python tests/data/bad/make_corpus.py` (fixed seed, small files).

Each file breaks the data contract one way; expected.json gives, per file, words its
one-line error must contain. tests/test_corpus.py runs every file through the CLI.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from mcaplogs import streams_from_columns, write_plain  # noqa: E402
from simlog import write_log  # noqa: E402

from pipeline.robot.load import load_model  # noqa: E402
from pipeline.sim.simulate import SensorModel, simulate, sine_motion  # noqa: E402


def main() -> None:
    model = load_model(ROOT / "samples" / "models" / "aubo_i5.toml")
    t = np.arange(300) / 1000.0
    q, dq, ddq = sine_motion(t, model.n_joints, rest_s=0.1)
    cols = simulate(model, t, q, dq, ddq, [], SensorModel(noise=(0.2,) * 3 + (0.02,) * 3),
                    np.random.default_rng(0)).columns
    expected = {}

    def log(name, mutate, words):
        c = {k: v.copy() for k, v in cols.items()}
        mutate(c)
        write_log(HERE / name, c)
        expected[name] = words

    log("missing_column.csv", lambda c: c.pop("my"), "missing my")
    log("nan.parquet", lambda c: c["q3"].__setitem__(123, np.nan), "row 124 column q3: a finite number")
    log("inf.csv", lambda c: c["fz"].__setitem__(10, np.inf), "line 12 column fz: a finite number")
    log("unsorted.csv", lambda c: c["t"].__setitem__([40, 41], c["t"][[41, 40]]),
        "line 43 column t: time strictly increasing, got a decrease")
    log("duplicate_time.parquet", lambda c: c["t"].__setitem__(200, c["t"][199]),
        "row 201 column t: time strictly increasing, got a duplicate")

    def degrees(c):
        for k in range(6):
            c[f"q{k + 1}"] = np.degrees(c[f"q{k + 1}"])

    log("degrees.parquet", degrees, "pass --angles deg")
    log("no_time.csv", lambda c: c.pop("t"), "a column 't'")
    log("too_few_joints.csv", lambda c: c.pop("q6"), "q6")
    (HERE / "empty.csv").write_bytes(b"")
    expected["empty.csv"] = "the file is empty"
    (HERE / "header_only.csv").write_text(",".join(cols) + "\n")
    expected["header_only.csv"] = "at least one data row"
    write_log(HERE / "text_in_numbers.csv", cols)
    lines = (HERE / "text_in_numbers.csv").read_text().splitlines()
    cells = lines[5].split(",")
    cells[3] = "oops"
    lines[5] = ",".join(cells)
    (HERE / "text_in_numbers.csv").write_text("\n".join(lines) + "\n")
    expected["text_in_numbers.csv"] = "line 6 column q3: a number, got 'oops'"
    (HERE / "not_parquet.parquet").write_bytes(b"PAR1 this is not really parquet")
    expected["not_parquet.parquet"] = "a readable PARQUET file"
    (HERE / "log.txt").write_text("t,q1\n0,0\n")
    expected["log.txt"] = "a log ending in .csv, .parquet or .mcap"

    joints, wrenches = streams_from_columns(cols, model.joint_names)
    (HERE / "not_mcap.mcap").write_bytes(b"this is not an mcap file at all" * 4)
    expected["not_mcap.mcap"] = "MCAP magic"
    (HERE / "empty.mcap").write_bytes(b"")
    expected["empty.mcap"] = "the file is empty"
    short = [(tt, names[:-1], qq[:-1], None if d is None else d[:-1]) for tt, names, qq, d in joints]
    write_plain(HERE / "missing_joint.mcap", short, wrenches, compression="none")
    expected["missing_joint.mcap"] = "JointState names including"
    dup = list(wrenches)
    dup[10] = (dup[9][0], dup[10][1])
    write_plain(HERE / "duplicate_time.mcap", joints, dup, compression="none")
    expected["duplicate_time.mcap"] = "distinct timestamps"
    write_plain(HERE / "no_wrench.mcap", joints, [], compression="none")
    expected["no_wrench.mcap"] = "at least 2 messages"
    (HERE / "expected.json").write_text(json.dumps(expected, indent=2, sort_keys=True) + "\n")
    print(f"wrote {len(expected)} files to {HERE}")


if __name__ == "__main__":
    main()
