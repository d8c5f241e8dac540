"""Files as real recorders and exports leave them: compressed, with a time that never moves, with topics
advertised and never published on. Each reads as what it holds, or is refused in one line naming the place."""

from __future__ import annotations

import gzip
import shutil

import numpy as np
import pytest
from conftest import DEMO
from mcaplogs import streams_from_columns, write_bag, write_plain

from ftcollide.base.errors import InputError
from ftcollide.io.logs import LogReader, read_log

DEMO_CSV = DEMO.with_suffix(".csv")


@pytest.mark.parametrize("name", ["demo.csv", "demo.csv.gz"])
def test_a_gzip_compressed_csv_reads_as_the_csv_it_holds_and_says_so(model, tmp_path, name):
    packed = tmp_path / name
    with open(DEMO_CSV, "rb") as src, gzip.open(packed, "wb") as dst:
        shutil.copyfileobj(src, dst)
    plain, got = read_log(DEMO_CSV, model), read_log(packed, model)
    assert np.array_equal(got.t, plain.t) and np.array_equal(got.q, plain.q)
    assert np.array_equal(got.wrench, plain.wrench)
    with LogReader(packed, model) as reader:
        assert any("gzip-compressed" in n for n in reader.notes)


def test_a_damaged_gzip_csv_is_one_line_naming_the_compression(model, tmp_path):
    packed = tmp_path / "cut.csv.gz"
    packed.write_bytes(gzip.compress(DEMO_CSV.read_bytes())[:4000])  # cut in the middle of its stream
    with pytest.raises(InputError) as caught:
        read_log(packed, model)
    assert str(caught.value).startswith(str(packed)) and "\n" not in str(caught.value)


def test_a_log_whose_time_never_changes_is_refused_at_its_second_row(model, tmp_path):
    lines = DEMO_CSV.read_text().splitlines()
    header = lines[0].split(",")
    k = header.index('"t"')
    rows = [",".join("0" if i == k else c for i, c in enumerate(line.split(","))) for line in lines[1:]]
    log = tmp_path / "frozen_clock.csv"
    log.write_text("\n".join([lines[0], *rows]) + "\n")
    with pytest.raises(InputError) as caught:
        read_log(log, model)
    assert f"{log}: line 3 column t: time increasing from row to row" in str(caught.value)


def test_a_few_repeated_times_are_still_dropped_not_refused(model, tmp_path):
    lines = DEMO_CSV.read_text().splitlines()
    log = tmp_path / "some_repeats.csv"
    log.write_text("\n".join([*lines[:101], lines[100], *lines[101:]]) + "\n")  # one row twice
    with LogReader(log, model) as reader:
        n = sum(len(c) for c in reader)
        assert n == len(lines) - 1 and "repeating the row before them" in reader.dropped_warning()


@pytest.fixture(scope="module")
def streams(model):
    import pyarrow.parquet as pq

    table = pq.read_table(DEMO).slice(0, 400)
    cols = {c: table.column(c).to_numpy() for c in table.column_names}
    return streams_from_columns(cols, model.joint_names, shuffle_seed=None)


def test_an_mcap_wrench_channel_that_never_published_does_not_count(model, streams, tmp_path):
    joints, wrenches = streams
    path = write_plain(tmp_path / "record_all.mcap", joints, wrenches, silent=("/unused/wrench",))
    with LogReader(path, model) as reader:
        assert sum(len(c) for c in reader) == 400
        assert reader.mcap_log.wrench_topic == "/wrench"


@pytest.mark.parametrize("kind", ["mcap", "sqlite3", "ros1"])
def test_a_bag_wrench_topic_that_never_published_does_not_count(model, streams, tmp_path, kind):
    joints, wrenches = streams
    bag = write_bag(tmp_path / ("b.bag" if kind == "ros1" else "b"), joints, wrenches, kind, silent=("/unused/wrench",))
    with LogReader(bag, model) as reader:
        assert sum(len(c) for c in reader) == 400
        assert reader.mcap_log.wrench_topic == "/wrench"


def test_two_wrench_topics_that_both_published_are_still_a_choice_to_make(model, streams, tmp_path):
    joints, wrenches = streams
    path = write_plain(tmp_path / "two.mcap", joints, wrenches, silent=("/other/wrench",))
    from mcap.writer import Writer  # one message on the second topic: now it is a topic of the recording

    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sj, sw = w.register_schema("sensor_msgs/msg/JointState", "ros2msg", b""), \
            w.register_schema("geometry_msgs/msg/WrenchStamped", "ros2msg", b"")
        w.register_channel("/joint_states", "cdr", sj)
        for topic in ("/wrench", "/other/wrench"):
            cid = w.register_channel(topic, "cdr", sw)
            w.add_message(cid, log_time=1, publish_time=1, data=b"\x00\x01\x00\x00")
        w.finish()
    with pytest.raises(InputError) as caught:
        LogReader(path, model).open()
    assert "one wrench topic, found /other/wrench, /wrench" in str(caught.value)
