"""Contacts that overlap in time: an event cut at the steps of its wrench, each contact located on its own."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from conftest import MODEL, ROOT
from simlog import write_log

from ftcollide.robot.load import load_model
from ftcollide.stages.options import OverlapOptions
from ftcollide.stages.overlap import split_event

SIGMA = np.array([0.2, 0.2, 0.2, 0.02, 0.02, 0.02])
RATE = 1000.0


def wrench(point, force) -> np.ndarray:
    f = np.asarray(force, dtype=float)
    return np.r_[f, np.cross(point, f)]


A = wrench([0.3, 0.1, 0.5], [0.0, -40.0, 5.0])
B = wrench([-0.1, 0.2, 0.8], [25.0, 10.0, 0.0])


def residual(*pieces, seconds: float = 3.0, seed: int = 0):
    """Noise, plus for each ``(wrench, shape)`` the wrench times its shape (a function of t)."""
    t = np.arange(int(seconds * RATE)) / RATE
    w = np.random.default_rng(seed).normal(size=(6, t.size)) * SIGMA[:, None]
    for wr, shape in pieces:
        w += np.outer(wr, shape(t))
    return t, w


def box(a, b):
    return lambda t: ((t >= a) & (t < b)).astype(float)


def test_two_overlapping_pushes_are_two_parts_each_located_where_it_is_alone():
    t, w = residual((A, box(0.0, 2.0)), (B, box(0.8, 3.0)))
    split = split_event(t, w, SIGMA, OverlapOptions())
    assert split.reason is None and len(split.parts) == 2
    first, second = split.parts
    assert abs(split.steps[0] - 800) <= 2 and abs(split.steps[1] - 2000) <= 2
    assert (first.start, second.end) == (0, t.size - 1) and abs(first.end - 2000) <= 2 and abs(second.start - 800) <= 2
    assert first.source == second.source == "alone"
    assert first.hi < 800 and second.lo > 2000  # each on a stretch where it is the only contact
    assert first.others == [1] and second.others == [0]


def test_a_push_begun_and_ended_on_top_of_another_is_located_from_the_increment():
    t, w = residual((A, box(0.0, 3.0)), (B, box(1.0, 2.0)))
    split = split_event(t, w, SIGMA, OverlapOptions())
    held, inner = split.parts
    assert held.source == "alone" and inner.source == "increment"
    np.testing.assert_allclose(inner.level, A, atol=0.1)  # what the held push put there just before
    increment = w[:, inner.lo:inner.hi + 1].mean(axis=1) - inner.level
    np.testing.assert_allclose(increment, B, atol=0.1)


@pytest.mark.parametrize("shape", [
    lambda t: np.clip(t / 2.5, 0.0, 1.0),  # a slow squeeze, rising to full
    lambda t: 0.7 + 0.3 * np.sin(2 * np.pi * 0.8 * t),  # a push that varies slowly
    lambda t: 0.5 + 0.5 * (t >= 1.5),  # the same hand pressing harder: one line of action, scaled
], ids=["ramp", "slowly-varying", "pressing-harder"])
def test_one_contact_that_changes_is_not_cut(shape):
    t, w = residual((A, shape))
    split = split_event(t, w, SIGMA, OverlapOptions())
    assert split.parts == [] and split.reason is None


def test_an_impact_on_a_held_push_is_not_separated_and_says_why():
    impact = lambda t: np.where((t >= 1.2) & (t < 1.26), np.sin(np.pi * (t - 1.2) / 0.06), 0.0)  # noqa: E731
    t, w = residual((A, box(0.0, 3.0)), (B, impact))
    split = split_event(t, w, SIGMA, OverlapOptions())
    assert split.parts == [] and split.reason is not None and "not separated" in split.reason


def test_separation_can_be_turned_off():
    t, w = residual((A, box(0.0, 2.0)), (B, box(0.8, 3.0)))
    assert split_event(t, w, SIGMA, OverlapOptions(enabled=False)).parts == []


@pytest.mark.slow
def test_two_hands_on_a_moving_arm_are_separate_events_each_at_its_own_point(tmp_path):
    import jsonschema

    from ftcollide.run import run_pipeline
    from ftcollide.sim.campaigns import overlapping_pairs

    model = load_model(MODEL)
    rec, groups = overlapping_pairs(model, 4, 2, seed=3)
    log = write_log(tmp_path / "two_hands.parquet", rec.columns)
    truth = tmp_path / "truth.csv"
    pd.DataFrame(rec.truth).to_csv(truth, index=False)
    run_pipeline(log, model, tmp_path / "out", truth=truth)
    doc = json.loads((tmp_path / "out" / "events.json").read_text())
    jsonschema.validate(doc, json.loads((ROOT / "schemas" / "events.schema.json").read_text()))
    by_truth = {e["truth_id"]: e for e in doc["events"] if e.get("truth_id")}
    assert len(doc["events"]) == sum(len(g) for g in groups)  # no contact lost, none made up
    separated = 0
    for group in groups:
        events = [by_truth[c.id] for c in group]
        if len(group) == 2:
            first, second = events
            assert first["overlap"]["with"] == [second["id"]] and second["overlap"]["with"] == [first["id"]]
            separated += all(e["distance_error"] <= 0.01 for e in events)
        else:
            assert "overlap" not in events[0] and events[0]["distance_error"] <= 0.002
    # most pairs, not all, as in the benchmark (docs/measured.md): here one pair's first push is put on the
    # next link (its line, at the pose it is located at, meets that link first; its wrench is right to 1.3 N)
    assert separated >= 3
