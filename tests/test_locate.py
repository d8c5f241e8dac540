"""Contact localization end to end on MuJoCo-simulated recordings (not our own dynamics)."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest
from conftest import MODEL, ROOT
from simlog import RATE, exposed_contacts, link_frame_errors, moving_recording, static_recording, write_log
from typer.testing import CliRunner

from ftcollide.cli.main import app
from ftcollide.robot.kinematics import forward_kinematics
from ftcollide.run import RunOptions, locate_input
from ftcollide.sim.simulate import Contact, simulate
from ftcollide.stages.compensate import CompensationOptions, compensate_log
from ftcollide.stages.detect import DetectionOptions, detect_events
from ftcollide.stages.events import build_report
from ftcollide.stages.locate import LocateOptions, locate_events

SCHEMA = json.loads((ROOT / "schemas" / "events.schema.json").read_text())



@pytest.mark.parametrize("seed", [1, 2])
def test_static_step_forces_are_found_on_the_right_link_within_half_a_millimetre(model, tmp_path, seed):
    rec, contacts = static_recording(model, seed)
    assert len(contacts) >= 4
    log = write_log(tmp_path / "static.parquet", rec.columns)
    options = RunOptions(detection=DetectionOptions(threshold_n=2.0), locate=LocateOptions(draws=0),
                         compensation=CompensationOptions(stages=("gravity", "inertia")))
    report, *_ = locate_input(log, model, options)
    assert len(report["events"]) == len(contacts)
    errors = link_frame_errors(report, rec.truth)
    assert all(err is not None and err <= 5e-4 for err in errors), errors
    # and in B, at the contact's own time (the robot is still): the same
    for e, tr in zip(report["events"], rec.truth, strict=True):
        assert np.linalg.norm(np.array(e["point"]) - [tr["x"], tr["y"], tr["z"]]) <= 5e-4


@pytest.mark.slow
def test_in_motion_with_sensor_noise_contacts_of_20_n_and_more_are_found_and_located(model, tmp_path):
    rec, contacts = moving_recording(model, seed=7, duration_s=26.0, n_contacts=12)
    log = write_log(tmp_path / "moving.parquet", rec.columns)
    report, *_ = locate_input(log, model, RunOptions(locate=LocateOptions(draws=0)))
    errors = link_frame_errors(report, rec.truth)
    found = [e for e in errors if e is not None]
    assert len(found) / len(contacts) >= 0.95
    false_alarms = [e for e in report["events"]
                    if not any(tr["t_start"] - 0.05 <= e["t_onset"] <= tr["t_end"] for tr in rec.truth)]
    assert false_alarms == []
    assert np.median(found) <= 5e-3


@pytest.mark.slow
def test_contact_free_motion_with_noise_raises_no_event(model, tmp_path):
    rec, _ = moving_recording(model, seed=8, duration_s=60.0, n_contacts=0)
    log = write_log(tmp_path / "free.parquet", rec.columns)
    report, *_ = locate_input(log, model, RunOptions(locate=LocateOptions(draws=0)))
    assert report["events"] == []


def _one_event(model, magnitude, tmp_path, direction_scale=1.0, twist=0.0):
    """A single push, exact readings, plus an optional pure twist about the force (N·m)."""
    q_pose = np.array([0.3, -0.5, 1.0, -0.2, 0.8, 0.1])
    rng = np.random.default_rng(11)
    c = exposed_contacts(model, q_pose, rng, 1, t0=0.6, spacing=0, duration=0.3)[0]
    c = Contact("c1", c.link, c.point_link, c.direction, magnitude, 0.6, 0.9)
    t = np.arange(1200) / RATE
    q = np.tile(q_pose, (t.size, 1))
    z = np.zeros_like(q)
    rec = simulate(model, t, q, z, z, [c], with_dq=True, with_ddq=True)
    res = compensate_log(write_log(tmp_path / "one.parquet", rec.columns), model,
                         CompensationOptions(stages=("gravity", "inertia")), keep=True).residual
    r = np.stack([res[k] for k in ("fx", "fy", "fz", "mx", "my", "mz")])
    if twist:
        on = (t >= 0.6) & (t < 0.9)
        f = r[:3, on]
        r[3:, on] += twist * f / np.linalg.norm(f, axis=0)
    qs = np.stack([res[f"q{k + 1}"] for k in range(6)])
    return t, qs, r, rec, c


def test_small_forces_and_large_pitch_are_flagged_not_forced_into_a_point(model, tmp_path):
    t, q, r, *_ = _one_event(model, 2.0, tmp_path)
    d = detect_events(t, r, DetectionOptions(threshold_n=1.0))
    [loc] = locate_events(model, t, q, r, d, LocateOptions(min_force_n=3.0, draws=0))
    assert loc.point is None and "too small" in loc.reason
    t, q, r, *_ = _one_event(model, 30.0, tmp_path, twist=6.0)  # pitch 0.2 m
    d = detect_events(t, r, DetectionOptions(threshold_n=1.0))
    [loc] = locate_events(model, t, q, r, d, LocateOptions(draws=0))
    assert loc.point is None and "pitch" in loc.reason


def test_uncertainty_shrinks_as_the_force_grows(model, tmp_path):
    spreads = []
    for magnitude in (10.0, 40.0):
        t, q, r, rec, c = _one_event(model, magnitude, tmp_path)
        d = detect_events(t, r, DetectionOptions(threshold_n=1.0, noise=(0.2, 0.2, 0.2, 0.02, 0.02, 0.02)))
        [loc] = locate_events(model, t, q, r, d, LocateOptions(draws=300))
        assert loc.link == c.link and loc.link_probability[c.link] > 0.9
        spreads.append(loc.uncertainty_m)
    assert spreads[1] < spreads[0] / 2


def test_a_pull_is_located_at_the_last_exit(model, tmp_path):
    """The paper's hanging weights: the force leaves the link where the rope is tied."""
    t, q, r, rec, c = _one_event(model, 30.0, tmp_path)
    r_pull = r.copy()
    r_pull[:] *= -1.0  # the same line, the force pulling outward
    d = detect_events(t, r_pull, DetectionOptions(threshold_n=1.0))
    [loc] = locate_events(model, t, q, r_pull, d, LocateOptions(contact="pull", draws=0))
    tr = rec.truth[0]
    assert loc.link == c.link
    assert np.linalg.norm(loc.point - [tr["x"], tr["y"], tr["z"]]) <= 5e-4


def test_a_line_missing_every_surface_gets_the_nearest_point_or_none(model, tmp_path):
    t, q, r, rec, c = _one_event(model, 30.0, tmp_path)
    on = (t >= 0.6) & (t < 0.9)
    f = r[:3, on]
    e = f / np.linalg.norm(f, axis=0)
    # move the line sideways by 20 cm, then by 60 cm: a perpendicular offset δ adds δ × f to the moment
    offset = np.cross(e[:, 0], [0.0, 0.0, 1.0])
    offset /= np.linalg.norm(offset)
    results = []
    for shift in (0.2, 0.6):
        rr = r.copy()
        rr[3:, on] += np.cross(shift * offset, f.T).T
        d = detect_events(t, rr, DetectionOptions(threshold_n=1.0))
        [loc] = locate_events(model, t, q, rr, d, LocateOptions(draws=0, miss_tolerance_m=0.05))
        results.append(loc)
    near, far = results
    assert near.case == "nearest" and near.point is not None and 0.0 < near.line_miss_m <= 0.05
    assert far.point is None and far.line_miss_m > 0.05 and "mm from every surface" in far.reason


def test_cli_locate_writes_a_schema_valid_deterministic_report(tmp_path):
    runner = CliRunner()
    demo = ROOT / "samples" / "logs" / "demo.parquet"
    outs = []
    for k in range(2):
        out = tmp_path / f"run{k}" / "events.json"
        result = runner.invoke(app, ["locate", str(demo), "-m", str(MODEL), "-o", str(out)])
        assert result.exit_code == 0, result.stdout + result.stderr
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
    report = json.loads(outs[0])
    jsonschema.validate(report, SCHEMA)
    assert [e["link"] for e in report["events"]] == ["upperArm_Link", "foreArm_Link", "shoulder_Link", "wrist1_Link"]
    assert (tmp_path / "run0" / "events.csv").read_text().count("\n") == 5


def test_report_links_match_the_link_frame_point(model, tmp_path):
    rec, _ = static_recording(model, 3, n_contacts=3)
    log = write_log(tmp_path / "s.parquet", rec.columns)
    options = RunOptions(detection=DetectionOptions(threshold_n=2.0), locate=LocateOptions(draws=0),
                         compensation=CompensationOptions(stages=("gravity",)))
    report, timeline, detection, located = locate_input(log, model, options)
    again = build_report(model, timeline, detection, located, report["source"], DetectionOptions(threshold_n=2.0),
                         LocateOptions(draws=0), report["baseline"]["start_bias"], report["derivatives"])
    assert all(e.pop("saturated") is False for e in report["events"])  # marked from the reading, after the build
    assert report["summary"].pop("model_fit")["fits"]  # measured with the compensation's result, after the build
    assert again == report
    for e in report["events"]:
        b = model.body_index(e["link"])
        i = int(np.searchsorted(rec.columns["t"], e["t_peak"]))
        np.testing.assert_allclose(e["q_peak"], [rec.columns[f"q{k + 1}"][i] for k in range(model.n_joints)])
        R, o = forward_kinematics(model, np.asarray(e["q_peak"])[None])
        np.testing.assert_allclose(R[0, b] @ e["point_link"] + o[0, b], e["point"], atol=1e-12)


def test_a_force_that_turns_during_the_event_gives_the_least_squares_point(model, tmp_path):
    q_pose = np.array([0.3, -0.5, 1.0, -0.2, 0.8, 0.1])
    rng = np.random.default_rng(12)
    c = exposed_contacts(model, q_pose, rng, 1, t0=0.6, spacing=0, duration=0.3, tilt=0.0)[0]
    inward = np.asarray(c.direction)
    side = np.cross(inward, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    # one continuous push whose direction turns halfway: two contacts back to back at the same point
    turned = inward + 0.6 * side
    pushes = [Contact("a", c.link, c.point_link, tuple(inward), 30.0, 0.6, 0.75),
              Contact("b", c.link, c.point_link, tuple(turned / np.linalg.norm(turned)), 30.0, 0.75, 0.9)]
    t = np.arange(1200) / RATE
    q = np.tile(q_pose, (t.size, 1))
    z = np.zeros_like(q)
    rec = simulate(model, t, q, z, z, pushes, with_dq=True, with_ddq=True)
    log = write_log(tmp_path / "turn.parquet", rec.columns)
    options = RunOptions(detection=DetectionOptions(threshold_n=2.0), locate=LocateOptions(draws=0, plateau=0.5),
                         compensation=CompensationOptions(stages=("gravity", "inertia")))
    report, *_ = locate_input(log, model, options)
    [e] = report["events"]
    true_b = [rec.truth[0]["x"], rec.truth[0]["y"], rec.truth[0]["z"]]
    assert e["lsq_conditioning"] > 1e-3
    assert np.linalg.norm(np.array(e["point_lsq"]) - true_b) <= 5e-4


def test_a_steady_direction_gives_no_least_squares_point(model, tmp_path):
    t, q, r, rec, c = _one_event(model, 30.0, tmp_path)
    d = detect_events(t, r, DetectionOptions(threshold_n=1.0))
    [loc] = locate_events(model, t, q, r, d, LocateOptions(draws=0))
    assert loc.point_lsq is None and loc.lsq_conditioning < 1e-3
