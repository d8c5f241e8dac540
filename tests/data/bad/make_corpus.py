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

from ftcollide.robot.load import load_model  # noqa: E402
from ftcollide.sim.simulate import SensorModel, simulate, sine_motion  # noqa: E402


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
    expected["log.txt"] = "a log ending in .csv, .parquet, .mcap, .db3 or .bag"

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

    # column layouts
    write_log(HERE / "duplicate_names.csv", cols)
    text = (HERE / "duplicate_names.csv").read_text().splitlines()
    text[0] = text[0].replace('"q2"', '"q1"', 1)
    (HERE / "duplicate_names.csv").write_text("\n".join(text) + "\n")
    expected["duplicate_names.csv"] = "header: each column named once; q1 appear(s) more than once"
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table(cols)
    pq.write_table(table.set_column(table.column_names.index("q2"), "q2",
                                    pa.array([f"{v:.4f}" for v in cols["q2"]])), HERE / "string_column.parquet")
    expected["string_column.parquet"] = "column q2: numbers, got string values"
    pq.write_table(table.set_column(table.column_names.index("fz"), "fz",
                                    pa.array([[float(v)] for v in cols["fz"]])), HERE / "list_column.parquet")
    expected["list_column.parquet"] = "column fz: numbers, got list<"
    write_log(HERE / "latin1_header.csv", cols)
    raw = (HERE / "latin1_header.csv").read_bytes()
    (HERE / "latin1_header.csv").write_bytes(raw.replace(b'"t"', b'"t\xe9"', 1))
    expected["latin1_header.csv"] = "a column 't'"

    # MCAP damage and kinds it does not read
    write_plain(HERE / "crc_flip.mcap", joints, wrenches, compression="zstd")
    data = bytearray((HERE / "crc_flip.mcap").read_bytes())
    data[len(data) // 3] ^= 0x40  # a byte inside the first zstd chunk's data
    (HERE / "crc_flip.mcap").write_bytes(bytes(data))
    expected["crc_flip.mcap"] = "the file is damaged"
    write_ros1(HERE / "ros1.mcap", joints, wrenches)
    expected["ros1.mcap"] = "found ROS 1 messages"
    write_two_channels(HERE / "two_channels.mcap", joints, wrenches)
    expected["two_channels.mcap"] = "one channel per topic, found 2"
    bad_velocity = [(tt, names, qq, None if d is None else d.copy()) for tt, names, qq, d in joints]
    bad_velocity[30][3][2] = np.nan
    write_plain(HERE / "nan_velocity.mcap", bad_velocity, wrenches, compression="none")
    expected["nan_velocity.mcap"] = "finite joint velocities"
    write_plain(HERE.parent / "good_small.mcap", joints, wrenches, compression="zstd")  # the fuzz test's source
    (HERE / "expected.json").write_text(json.dumps(expected, indent=2, sort_keys=True) + "\n")
    print(f"wrote {len(expected)} files to {HERE}")


def write_ros1(path: Path, joints, wrenches) -> None:
    """A valid MCAP whose channels carry ROS 1 messages (the payloads do not matter: they are refused first)."""
    from mcap.writer import CompressionType, Writer

    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.NONE)
        w.start()
        sj = w.register_schema("sensor_msgs/JointState", "ros1msg", b"")
        sw = w.register_schema("geometry_msgs/WrenchStamped", "ros1msg", b"")
        cj = w.register_channel("/joint_states", "ros1", sj)
        cw = w.register_channel("/wrench", "ros1", sw)
        for channel, stream in ((cj, joints), (cw, wrenches)):
            for t, *_ in stream:
                ns = int(round(t * 1e9))
                w.add_message(channel, log_time=ns, publish_time=ns, data=b"\x00" * 16)
        w.finish()


def write_two_channels(path: Path, joints, wrenches) -> None:
    """A bag where the wrench topic has two channels (two recordings merged), each with half the messages."""
    from mcap.writer import CompressionType, Writer
    from mcaplogs import JS, TYPESTORE, WS, joint_msg, wrench_msg

    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.NONE)
        w.start()
        sj = w.register_schema(JS, "ros2msg", b"")
        sw = w.register_schema(WS, "ros2msg", b"")
        cj = w.register_channel("/joint_states", "cdr", sj)
        cw = [w.register_channel("/wrench", "cdr", sw) for _ in range(2)]
        for t, *m in joints:
            ns = int(round(t * 1e9))
            w.add_message(cj, log_time=ns, publish_time=ns, data=bytes(TYPESTORE.serialize_cdr(joint_msg(t, *m), JS)))
        for k, (t, *m) in enumerate(wrenches):
            ns = int(round(t * 1e9))
            w.add_message(cw[k % 2], log_time=ns, publish_time=ns,
                          data=bytes(TYPESTORE.serialize_cdr(wrench_msg(t, *m), WS)))
        w.finish()


if __name__ == "__main__":
    main()
