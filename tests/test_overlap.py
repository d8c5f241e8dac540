"""Contacts that overlap in time: an event cut into the contacts whose lines of action explain it, each
located on its own; one contact, however its force changes, never cut. Closed-form wrenches, then MuJoCo."""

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


def edges(a: float, b: float, rise: float, fall: float, vary: float = 0.0, hz: float = 0.7):
    """A hand's push: raised-cosine edges of ``rise`` and ``fall`` s (0: a step), held between, varying by
    ``vary`` of itself."""
    def shape(t):
        up = np.clip((t - a) / max(rise, 1e-9), 0.0, 1.0) if rise > 0 else (t >= a).astype(float)
        down = np.clip((b - t) / max(fall, 1e-9), 0.0, 1.0) if fall > 0 else (t < b).astype(float)
        s = np.minimum(0.5 - 0.5 * np.cos(np.pi * up), 0.5 - 0.5 * np.cos(np.pi * down))
        return np.where((t >= a) & (t < b), s * (1.0 + vary * np.sin(2 * np.pi * hz * (t - a))), 0.0)
    return shape


def reaches_the_arm(wrench_b, _k) -> int:
    """An arm of 1 m about B's origin, one body: a line of action meets it when it passes within 1 m."""
    f, m = wrench_b[:3], wrench_b[3:]
    return 0 if np.linalg.norm(np.cross(f, m)) / max(float(f @ f), 1e-300) <= 1.0 else -1


def split(t, w, **kw):
    """`split_event` on an arm at rest (one body, at B's origin), the on-level 6 N."""
    n = t.size
    R, o = np.broadcast_to(np.eye(3), (n, 1, 3, 3)), np.zeros((n, 1, 3))
    return split_event(t, w, SIGMA, OverlapOptions(**kw), 6.0, np.eye(4), R, o, reaches_the_arm)


def share_of(part, wrench):
    """How much of ``wrench``'s direction a part's own wrench holds (its mean's |cos| with it, in σ units)."""
    mean = part.own.mean(axis=1) / SIGMA
    ref = wrench / SIGMA
    return abs(float(mean @ ref)) / (np.linalg.norm(mean) * np.linalg.norm(ref))


C = wrench([0.2, -0.3, 0.3], [-5.0, 20.0, -30.0])


@pytest.mark.parametrize("rise", [0.0, 0.04, 0.1, 0.3, 0.4], ids=["step", "40ms", "100ms", "300ms", "400ms"])
def test_two_overlapping_pushes_are_two_parts_whatever_their_edges(rise):
    t, w = residual((A, edges(0.2, 2.0, rise, rise, vary=0.3)), (B, edges(0.9, 2.8, rise, rise, vary=0.3, hz=1.1)))
    got = split(t, w)
    assert got.reason is None and len(got.parts) == 2, got.reason
    first, second = sorted(got.parts, key=lambda p: p.start)
    assert share_of(first, A) > 0.999 and share_of(second, B) > 0.999
    assert abs(t[first.start] - 0.2) < rise + 0.05 and abs(t[second.start] - 0.9) < rise + 0.05
    assert first.source == second.source == "alone"  # each has a stretch without the other
    assert first.others == [got.parts.index(second)] and second.others == [got.parts.index(first)]


def test_a_second_push_beginning_during_the_first_ones_rise_is_separated():
    t, w = residual((A, edges(0.2, 2.2, 0.4, 0.2)), (B, edges(0.4, 2.8, 0.3, 0.3)))
    got = split(t, w)
    assert len(got.parts) == 2, got.reason
    assert {round(share_of(p, A), 3) > 0.999 for p in got.parts} == {True, False}


def test_a_push_begun_and_ended_within_another_is_unmixed_from_it():
    t, w = residual((A, edges(0.2, 2.8, 0.1, 0.1, vary=0.3)), (B, edges(1.0, 2.0, 0.1, 0.1)))
    got = split(t, w)
    assert len(got.parts) == 2, got.reason
    inner = min(got.parts, key=lambda p: p.end - p.start)
    assert inner.source == "unmixed" and share_of(inner, B) > 0.999


def test_three_contacts_at_once_are_three_parts():
    t, w = residual((A, edges(0.2, 2.2, 0.1, 0.1)), (B, edges(0.8, 2.6, 0.1, 0.2)), (C, edges(1.3, 2.9, 0.2, 0.1)),
                    seconds=3.2)
    got = split(t, w)
    assert len(got.parts) == 3, got.reason
    for part, wr in zip(sorted(got.parts, key=lambda p: p.start), (A, B, C), strict=True):
        assert share_of(part, wr) > 0.995


def turning(point, force, start, end, angle_rad):
    """A push at one point whose direction turns by ``angle_rad`` about z while held (the same contact)."""
    def wrenches(t):
        th = angle_rad * np.clip((t - start) / (end - start), 0.0, 1.0)
        f = np.stack([np.cos(th) * force[0] - np.sin(th) * force[1], np.sin(th) * force[0] + np.cos(th) * force[1],
                      np.full_like(t, force[2])])
        on = ((t >= start) & (t < end)).astype(float)
        return np.vstack([f, np.cross(np.asarray(point)[:, None], f, axis=0)]) * on
    return wrenches


@pytest.mark.parametrize("case", ["presses harder and eases off", "turns at its point", "a weight that sways",
                                  "an impact", "slow edges"])
def test_one_contact_however_it_changes_is_never_cut_and_carries_no_reason(case):
    t = np.arange(int(3.0 * RATE)) / RATE
    w = np.random.default_rng(1).normal(size=(6, t.size)) * SIGMA[:, None]
    if case == "presses harder and eases off":
        w += np.outer(A, edges(0.2, 2.8, 0.2, 0.2, vary=0.45, hz=0.6)(t))
    elif case == "turns at its point":
        w += turning([0.3, 0.1, 0.5], [0.0, -40.0, 5.0], 0.3, 2.7, 0.6)(t)
    elif case == "a weight that sways":  # a pull down from a string: its direction swings about the knot
        sway = 0.15 * np.sin(2 * np.pi * 0.9 * t)
        f = np.vstack([30.0 * np.sin(sway), np.zeros_like(t), -30.0 * np.cos(sway)]) * edges(0.2, 2.8, 0.5, 0.02)(t)
        w += np.vstack([f, np.cross(np.array([0.4, 0.0, 0.6])[:, None], f, axis=0)])
    elif case == "an impact":
        w += np.outer(B * 3.0, np.where((t >= 1.0) & (t < 1.03), np.sin(np.pi * (t - 1.0) / 0.03), 0.0))
    else:
        w += np.outer(B, edges(0.2, 2.8, 0.4, 0.4, vary=0.2, hz=0.4)(t))
    got = split(t, w)
    assert got.parts == [] and got.reason is None


def test_a_wrench_no_contacts_explain_is_not_separated_and_says_why_in_one_line():
    # a moment about the push's own direction, as a screwdriver's: no point contact (alone or with another)
    # puts a moment along its force (a moment across it would be the same push moved to another line)
    couple = np.r_[0.0, 0.0, 0.0, 3.0 * A[:3] / np.linalg.norm(A[:3])]
    t, w = residual((A, edges(0.2, 2.8, 0.1, 0.1)), (couple, edges(1.0, 2.0, 0.2, 0.2)))
    got = split(t, w)
    assert got.parts == [] and got.reason is not None and "not separated" in got.reason and "\n" not in got.reason


def test_one_push_seen_through_a_sensor_with_cross_talk_is_not_cut_in_two():
    # a sensor's axes leak 2 % into each other: one push's wrench is then no longer pure, and two lines with
    # one magnitude between them would fit it, but two hands do not come and go together
    leak = np.eye(6) + 0.02 * np.random.default_rng(4).uniform(-1.0, 1.0, size=(6, 6))
    t = np.arange(int(3.0 * RATE)) / RATE
    w = np.random.default_rng(2).normal(size=(6, t.size)) * SIGMA[:, None]
    w += np.outer(leak @ A, edges(0.2, 2.8, 0.2, 0.3, vary=0.4, hz=0.8)(t))
    got = split(t, w)
    assert got.parts == [], [(p.start, p.end) for p in got.parts]


def test_separation_can_be_turned_off():
    t, w = residual((A, edges(0.2, 2.0, 0.1, 0.1)), (B, edges(0.8, 2.8, 0.1, 0.1)))
    assert split(t, w, enabled=False).parts == []


@pytest.mark.slow
def test_two_hands_on_a_moving_arm_are_separate_events_each_at_its_own_point(tmp_path):
    import jsonschema

    from ftcollide.run import run_pipeline
    from ftcollide.sim.campaigns import overlapping_pairs

    model = load_model(MODEL)
    rec, groups = overlapping_pairs(model, 4, 2, seed=3, edges_s=(0.04, 0.3))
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
    assert separated == sum(len(g) == 2 for g in groups)  # every pair, as in the benchmark (docs/measured.md)
