"""Real cells: sensor drift and payloads, a cabled cell commissioned by calibrate (its clipped impacts), and stamps a
recorder put on.

A section of `make bench` (bench/run.py).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from common import MODEL_PATH, ROOT

from ftcollide.robot.load import load_model
from ftcollide.run import RunOptions


def bench_real_sensors(quick: bool) -> None:
    """A drifting sensor, a payload, a noise-free log: MuJoCo recordings, tracked against a constant bias."""
    sys.path.insert(0, str(ROOT / "tests"))
    from test_baseline import NOISY, moving_pushes, run, write

    from ftcollide.sim.campaigns import payload_recording
    from ftcollide.sim.simulate import SensorModel

    model = load_model(ROOT / "samples/models/aubo_i5.toml")
    minutes = 5.0 if quick else 30.0
    n = int(minutes)
    print(f"\n## Real sensors (AUBO-i5 in motion, MuJoCo; noise 0.2 N / 0.02 N·m, quantization, bias; {n} pushes "
          f"of 20-80 N over {minutes:g} min)")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        drift = SensorModel(**NOISY, warmup=(4.0, -3.0, 5.0, 0.3, -0.2, 0.1), warmup_tau_s=180.0,
                            wander=(0.3,) * 3 + (0.02,) * 3, wander_tau_s=300.0)
        rows = {}
        for name, sensor in (("constant sensor bias", SensorModel(**NOISY)),
                             ("warm-up 4 N / 0.3 N·m over 10 min + wander", drift)):
            rec, _ = moving_pushes(model, 60.0 * minutes, n, sensor, seed=5)
            log, truth = write(tmp, rec, "log")
            for mode in ("track", "constant"):
                report, s = run(model, log, truth, mode=mode)
                rows[(name, mode)] = s
                e = s["distance_error_m"]
                print(f"  {name:<44} --bias-mode {mode:<8} recall {100 * s['recall']:5.1f} %  false alarms "
                      f"{s['false_alarms']:3d}  error median {1000 * (e['median'] or np.nan):5.2f} mm  p95 "
                      f"{1000 * (e['p95'] or np.nan):6.2f} mm  records {len(report['baseline']['shifts'])}")
        ref = rows[("constant sensor bias", "track")]["distance_error_m"]
        got = rows[("warm-up 4 N / 0.3 N·m over 10 min + wander", "track")]["distance_error_m"]
        print(f"  drift against constant bias (both tracked): median x{got['median'] / ref['median']:.2f}, "
              f"p95 x{got['p95'] / ref['p95']:.2f}")

        payload_minutes = 2.0 if quick else 10.0
        com = np.array([0.01, 0.02, 0.08])
        rec, contacts, part = payload_recording(model, 60.0 * payload_minutes, 2.0, com, 150.0 if not quick else 40.0,
                                                20 if not quick else 8, seed=2)
        log, truth = write(tmp, rec, "payload")
        report, s = run(model, log, truth)
        shifts = report["baseline"]["shifts"]
        t_pick = part.t_pick
        before = [e["distance_error"] for e in report["events"] if e.get("distance_error") is not None
                  and e["t_onset"] < t_pick]
        after = [e["distance_error"] for e in report["events"] if e.get("distance_error") is not None
                 and e["t_onset"] > t_pick]
        print(f"  2 kg payload taken up at rest at {t_pick:g} s, carried for {payload_minutes * 60 - t_pick:.0f} s: "
              f"records {[sh['kind'] for sh in shifts]}")
        for sh in shifts:
            if sh["kind"] == "payload":
                print(f"    mass {sh['mass_kg']:.4f} kg ({100 * (sh['mass_kg'] / 2.0 - 1):+.2f} %), centre of mass "
                      f"{1000 * np.linalg.norm(np.array(sh['com_m']) - com):.2f} mm from the truth, recognized "
                      f"{sh['t_detected'] - sh['t_start']:.1f} s after the pick")
        print(f"    recall {100 * s['recall']:.1f} %, false alarms {s['false_alarms']}; error median before the pick "
              f"{1000 * np.median(before):.2f} mm, after {1000 * np.median(after):.2f} mm")


def _score(model, report, truth) -> dict:
    from ftcollide.robot.kinematics import forward_kinematics

    errors, rel, on_link, found = [], [], 0, 0
    for tr in truth:
        match = [e for e in report["events"] if tr["t_start"] - 0.05 <= e["t_onset"] <= tr["t_end"]]
        if not match:
            continue
        found += 1
        e = match[0]
        if e["point"] is None:
            continue
        on_link += e["link"] == tr["link"]
        b = model.body_index(tr["link"])
        R, o = forward_kinematics(model, np.asarray(e["q_peak"])[None])
        true_b = R[0, b] @ np.array([tr["x_link"], tr["y_link"], tr["z_link"]]) + o[0, b]
        err = np.asarray(e["point"]) - true_b
        errors.append(float(np.linalg.norm(err)))
        rel.append(float(np.max(np.abs(err) / np.abs(true_b))))
    errors = np.array(errors) if errors else np.array([np.nan])
    return {"recall": found / len(truth), "link": on_link / max(found, 1), "median": float(np.median(errors)),
            "p95": float(np.quantile(errors, 0.95)), "max": float(errors.max()), "rel": float(np.max(rel or [np.nan]))}


def bench_cabled_cell(quick: bool) -> None:
    """A cabled cell (a spring from the upper arm to the floor, hum, a mount resonance), commissioned by
    `calibrate` on a separate contact-free log: the run with the calibrated model against the URDF's."""
    import dataclasses
    import json

    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ftcollide.run import run_pipeline
    from ftcollide.sim.campaigns import joint_sines
    from ftcollide.sim.simulate import Cable, SensorModel, exposed_contacts, fourier_excitation, simulate
    from ftcollide.stages.identify import CalibrationOptions, calibrate_logs, calibrated_model_text

    model = load_model(MODEL_PATH)
    cable = Cable("upperArm_Link", (0.0, 0.0, 0.3), (0.0, -0.6, 0.0), 15.0, 0.2, 3.0)
    sensor = SensorModel(bias=(2.0, -1.0, 8.0, 0.2, -0.1, 0.05), noise=(0.2,) * 3 + (0.02,) * 3,
                         resolution=(0.03, 0.03, 0.03, 0.003, 0.003, 0.003), hum=(0.3, 0.3, 0.3, 0.0, 0.0, 0.0),
                         resonance_hz=18.0)
    fz_range = round(model.total_mass * 9.80665 + 80.0)  # the arm's weight and 80 N: impacts clip, pushes do not
    test_sensor = dataclasses.replace(sensor, full_scale=(2000.0, 2000.0, fz_range, 200.0, 200.0, 200.0))
    commission_s, test_s, n = (120.0, 120.0, 10) if quick else (300.0, 1200.0, 30)
    print(f"\n## A cabled cell: {commission_s:g} s of contact-free excitation to commission on, {test_s:g} s of "
          f"other motion with {n} pushes, three of them impacts of 150-250 N in 50 ms (MuJoCo; cable 3.4-9 N, "
          f"0.3 N hum at 50 Hz, 18 Hz mount mode; steps of 0.03 N / 0.003 N·m; in the test, fz clips at "
          f"±{fz_range} N, the arm's weight and 80 N, then reads within a step of it)")

    def write(path, rec):
        pq.write_table(pa.table({k: v for k, v in rec.columns.items() if not k.startswith("dq")}), path)

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        t = np.arange(int(commission_s * 1000)) / 1000.0
        q, dq, ddq, _ = fourier_excitation(model, t, harmonics=5, base_hz=0.05, candidates=5, seed=3, amplitude=1.0)
        write(tmp / "commission.parquet", simulate(model, t, q, dq, ddq, [], sensor, np.random.default_rng(1),
                                                   encoder_step=2 * np.pi / 2**19, cables=(cable,)))
        t = np.arange(int(test_s * 1000)) / 1000.0
        q, dq, ddq = joint_sines(model, t, seed=5, amplitude=0.5)
        rng = np.random.default_rng(2)
        pushes = []
        impacts = {n // 4, n // 2, 3 * n // 4}
        for k in range(n):
            start = 5.0 + k * (test_s - 10.0) / n
            hard = k in impacts
            found = exposed_contacts(model, q[int((start + 0.15) * 1000)], rng, 1, t0=start, spacing=0,
                                     duration=0.05 if hard else 0.3,
                                     magnitudes=(150.0, 250.0) if hard else (20.0, 60.0))
            shape = {"profile": "half-sine"} if hard else {}
            pushes += [dataclasses.replace(found[0], id=f"c{k + 1}", **shape)] if found else []
        rec = simulate(model, t, q, dq, ddq, pushes, test_sensor, np.random.default_rng(3),
                       encoder_step=2 * np.pi / 2**19, cables=(cable,))
        fz = rec.columns["fz"]
        step = test_sensor.resolution[2]  # clipped, then quantized: the reading sits within a step of the range
        clipped = {c.id for c in pushes
                   if np.any(np.abs(fz[int(c.t_start * 1000):int(c.t_end * 1000) + 20]) >= fz_range - step)}
        write(tmp / "test.parquet", rec)
        pd.DataFrame(rec.truth).to_csv(tmp / "truth.csv", index=False)
        began = time.perf_counter()
        cal = calibrate_logs(model, [tmp / "commission.parquet"], CalibrationOptions())
        took = time.perf_counter() - began
        (tmp / "cal.toml").write_text(calibrated_model_text(cal, model, ["commission.parquet"]))
        print(f"calibrate: {took:.0f} s; cell term {'fitted' if cal.model.cell is not None else 'not fitted'}; "
              "residual RMS / noise " + " ".join(f"{v:.2f}" for v in cal.rms_after / np.asarray(sensor.noise)))
        print(f"pushes whose fz reading sat at the range: {', '.join(sorted(clipped)) or 'none'}")
        print("| model | recall | false alarms | median mm | p95 mm | flagged saturated (of those clipped) | "
              "flagged but not clipped |\n|---|---|---|---|---|---|---|")
        from ftcollide.robot.mount import MountMode

        calibrated = load_model(tmp / "cal.toml")
        variants = [("URDF (baseline)", model), ("calibrated", calibrated),
                    ("calibrated, with the mode it found", None)]
        found = None
        for k, (name, m) in enumerate(variants):
            if m is None:  # the user's next step: the mode the run said, stated in the model file
                if found is None:
                    print(f"| {name} | the calibrated run found no ringing |")
                    continue
                m = calibrated.with_sensor(dataclasses.replace(calibrated.sensor, mode=MountMode(
                    found["frequency_hz"], found["damping"])))
            m = m.with_sensor(dataclasses.replace(m.sensor, range=test_sensor.full_scale))  # the sensor's range
            run_pipeline(tmp / "test.parquet", m, tmp / f"run{k}", truth=tmp / "truth.csv")
            summary = json.loads((tmp / f"run{k}" / "summary.json").read_text())
            events = json.loads((tmp / f"run{k}" / "events.json").read_text())["events"]
            if name == "calibrated":
                found = summary.get("mount_ringing")
            flagged = {e.get("truth_id") or e["id"] for e in events if e.get("saturated")}
            err = summary["distance_error_m"]
            fmt = (lambda v: "-" if v is None else f"{1000 * v:.2f}")  # noqa: E731
            print(f"| {name} | {summary['recall']:.2f} | {summary['false_alarms']} | {fmt(err['median'])} | "
                  f"{fmt(err['p95'])} | {len(flagged & clipped)} of {len(clipped)} | {len(flagged - clipped)} |")
        if found is not None:
            print(f"the calibrated run found the mount ringing at {found['frequency_hz']} Hz, damping "
                  f"{found['damping']} ({found['peak_db']} dB, {found['events']} events; the simulated mount: 18 Hz, "
                  f"0.05)")


def _stamps_scenario(path: Path, seconds: float, latency_s: float, recorder: bool) -> None:
    """A fast AUBO-i5 recording's scenario file: sines to 5.8 rad/s, a push every 5.8 s on a random link
    where a push can reach it (no other link in the way at that moment), joints at 500 Hz; the wrench
    stamped ``latency_s`` late and, with ``recorder``, jittered (0.2 ms), 1 % of its messages lost and two
    bursts of 30 ms."""
    from ftcollide.robot.kinematics import forward_kinematics
    from ftcollide.sim.scenario import load_scenario, motion
    from ftcollide.sim.simulate import first_material_along

    rng = np.random.default_rng(11)
    links = ["upperArm_Link", "foreArm_Link", "wrist1_Link", "wrist2_Link", "wrist3_Link"]
    head = [f'model = "{MODEL_PATH}"', f"duration_s = {seconds}", "rate_hz = 1000.0", "seed = 5",
            "[motion]", 'kind = "sines"', "amplitude = 1.0", "speed = 2.0", "rest_s = 1.0",
            "[sensor]", "bias = [3.0, -2.0, 10.0, 0.3, -0.2, 0.1]", "noise = [0.2, 0.2, 0.2, 0.02, 0.02, 0.02]",
            "resolution = [0.6, 0.6, 1.2, 0.06, 0.06, 0.06]", f"latency_s = {latency_s}",
            "[encoders]", "bits = 19", "rate_hz = 500.0"]
    if recorder:
        head += ["[streams]", "jitter_s = 0.0002", "drop = 0.01",
                 f"gaps = [[{seconds / 4:.1f}, 0.03], [{seconds * 0.6:.1f}, 0.03]]"]
    contacts: list[str] = []
    for k in range(int((seconds - 4) // 5.8)):
        t0 = 3.0 + 5.8 * k + rng.uniform(0, 1.5)
        for _ in range(50):  # until a push that nothing else stands in front of
            block = ["[[contacts]]", f'id = "c{k + 1}"', f'link = "{links[rng.integers(len(links))]}"',
                     f"angle = {rng.uniform(0, 2 * np.pi):.3f}", f"along = {rng.uniform(0.3, 0.7):.3f}",
                     f"force_n = {rng.uniform(30, 60):.1f}", f"t_start = {t0:.3f}", f"t_end = {t0 + 0.4:.3f}"]
            path.write_text("\n".join(head + block) + "\n")
            sc = load_scenario(path)
            c = sc.contacts[0]
            q = motion(sc, np.array([t0 + 0.2]))[0][0]
            R, o = forward_kinematics(sc.model, q[None])
            b, T = sc.model.frames[c.link]
            T = np.asarray(T)
            p_b = R[0, b] @ (T[:3, :3] @ np.asarray(c.point_link) + T[:3, 3]) + o[0, b]
            first = first_material_along(sc.model, q, p_b, R[0, b] @ T[:3, :3] @ np.asarray(c.direction))
            if first is not None and np.linalg.norm(first - p_b) < 1e-3:
                contacts += block
                break
    path.write_text("\n".join(head + contacts) + "\n")


def bench_recorder_stamps(quick: bool) -> None:
    """A recorder's stamps (lag, jitter, lost messages) on a fast MuJoCo bag, against the true stamps."""
    import json

    from ftcollide.io.options import ReadOptions
    from ftcollide.run import run_pipeline
    from ftcollide.sim.scenario import load_scenario, run_scenario, write_recording

    seconds = 40.0 if quick else 120.0
    print(f"\n## Recorder stamps: a MuJoCo AUBO-i5, {seconds:.0f} s of fast sines (to 5.8 rad/s), a push every "
          "5.8 s, joints at 500 Hz, wrench at 1 kHz (MCAP), q and dq logged")
    model = load_model(MODEL_PATH)
    cases = [("true stamps", 0.0, False, None),
             ("8 ms late, jittered 0.2 ms, 1 % lost + two 30 ms bursts", 0.008, True, None),
             ("the same, --wrench-delay 0 (lag kept)", 0.008, True, 0.0)]
    print("  stamps                                                  lag found  recall  false  median / p95 / max")
    with tempfile.TemporaryDirectory() as d:
        for label, latency, recorder, delay in cases:
            root = Path(d) / f"{latency}-{recorder}-{delay}"
            root.mkdir()
            _stamps_scenario(root / "s.toml", seconds, latency, recorder)
            scenario = load_scenario(root / "s.toml")
            write_recording(root / "sim", scenario, run_scenario(scenario))
            options = RunOptions(read=ReadOptions(wrench_delay_s=delay), events_mcap=False)
            run_pipeline(root / "sim" / "log.mcap", model, root / "out", root / "sim" / "truth.csv", options)
            s = json.loads((root / "out" / "summary.json").read_text())
            e = s["distance_error_m"]
            lag = s.get("wrench_delay_s")
            lag_text = "—" if delay is not None else f"{1e3 * (lag or 0.0):.2f} ms"
            print(f"  {label:<56} {lag_text:>9}  {s['recall']:6.2f}  {s['false_alarms']:5d}  "
                  f"{1e3 * e['median']:.2f} / {1e3 * e['p95']:.2f} / {1e3 * e['max']:.2f} mm")
