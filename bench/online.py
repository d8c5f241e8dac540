"""Benchmarks of the derivative filter tuned on the log, and of the causal (online-equivalent) mode.

Run by `bench/run.py` (``make bench``); every recording is made here with MuJoCo.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from ftcollide.robot.load import load_model
from ftcollide.robot.model import frozen
from ftcollide.run import RunOptions

ROOT = Path(__file__).resolve().parents[1]
AUBO = ROOT / "samples" / "models" / "aubo_i5.toml"
UR5E = ROOT / "samples/robots/ur5e/ur_description/urdf/ur5e.urdf"
NOISE = np.array([0.2, 0.2, 0.2, 0.02, 0.02, 0.02])
AXES = ("fx", "fy", "fz", "mx", "my", "mz")


def heavy_arm(nominal, seed: int = 0):
    """The 'real' arm: 2.4x the nominal masses and inertias, centres of mass moved by up to 2 cm per axis."""
    rng = np.random.default_rng(seed)
    bodies = [dataclasses.replace(b, mass=2.4 * b.mass, com=frozen(np.asarray(b.com) + rng.uniform(-0.02, 0.02, 3)),
                                  inertia=frozen(2.4 * np.asarray(b.inertia))) for b in nominal.bodies]
    return dataclasses.replace(nominal, base=bodies[0], links=tuple(bodies[1:]))


def _ratio(path, model, derivatives) -> tuple[np.ndarray, dict]:
    """Per-axis residual std over the sensor noise after compensating ``path`` (the first 2 s, at rest, left out)."""
    from ftcollide.stages.compensate import CompensationOptions, compensate_log

    result = compensate_log(path, model, CompensationOptions(derivatives=derivatives), keep=True)
    r = result.residual
    moving = r["t"] >= r["t"][0] + 2.0
    res = np.stack([r[c][moving] for c in AXES])
    return res.std(axis=1) / NOISE, result.derivatives


def bench_tuning(quick: bool) -> None:
    """The derivative window chosen on the log (``auto``) against the fixed 50 ms, on heavy fast motion."""
    from ftcollide.sim.simulate import SensorModel, fourier_excitation, simulate
    from ftcollide.stages.derivatives import DerivativeOptions
    from ftcollide.stages.identify import CalibrationOptions, calibrate_logs

    duration = 60.0 if quick else 180.0
    print(f"\n## Derivative filter tuned on the log (auto) against the fixed 50 ms / order 3: MuJoCo AUBO-i5 with "
          f"2.4x its URDF's masses, centres of mass moved 1-2 cm, {duration:.0f} s of fast excitation "
          "(to 7.6 rad/s, 30 rad/s²), noise 0.2 N / 0.02 N·m, 19-bit encoders, q only, 1 kHz")
    nominal = load_model(AUBO)
    real = heavy_arm(nominal)
    rng = np.random.default_rng(3)
    t = np.arange(int(duration * 1000)) / 1000.0
    q, dq, ddq, _ = fourier_excitation(nominal, t, harmonics=5, candidates=6, amplitude=1.2, base_hz=0.2)
    rec = simulate(real, t, q, dq, ddq, [], SensorModel(noise=tuple(NOISE)), rng,
                   encoder_step=2 * np.pi / 2**19, with_dq=False)
    fixed = DerivativeOptions(0.05, 3)
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "heavy.parquet"
        pq.write_table(pa.table(rec.columns), log)
        print("  residual std / sensor noise per axis (fx fy fz mx my mz); 1.00 is the noise itself")
        rows = []
        for label, model, opts in (("true parameters, fixed 50 ms / 3", real, fixed),
                                   ("true parameters, auto", real, DerivativeOptions()),
                                   ("true parameters, causal, auto", real, DerivativeOptions(causal=True))):
            t0 = time.perf_counter()
            ratio, chosen = _ratio(log, model, opts)
            rows.append((label, ratio, chosen, time.perf_counter() - t0))
        for label, derivs in (("after calibrate from the URDF, fixed 50 ms / 3", fixed),
                              ("after calibrate from the URDF, auto", DerivativeOptions())):
            t0 = time.perf_counter()
            cal = calibrate_logs(nominal, [log], CalibrationOptions(), derivs)
            ratio, chosen = _ratio(log, cal.model, derivs)
            rows.append((label, ratio, chosen, time.perf_counter() - t0))
        for label, ratio, chosen, secs in rows:
            print(f"  {label:<48} {'  '.join(f'{v:5.2f}' for v in ratio)}   worst {ratio.max():5.2f}x  "
                  f"({chosen['window_s']:g} s, order {chosen['order']}; {secs:.1f} s)")
        print("  (calibrated and compensated on the same log; the residual's first 2 s, at rest, left out)")
    _tuning_on_meshes(3 if not quick else 1)


def _tuning_on_meshes(recordings: int) -> None:
    """Localization with the tuned filter and with the fixed 50 ms one, on the vendor-mesh campaigns in motion."""
    from ftcollide.report.evaluate import evaluate, read_truth
    from ftcollide.run import locate_input
    from ftcollide.sim.campaigns import moving_contacts
    from ftcollide.stages.compensate import CompensationOptions
    from ftcollide.stages.derivatives import DerivativeOptions
    from ftcollide.stages.locate import LocateOptions

    panda = ROOT / "samples/robots/panda/example-robot-data/robots/panda_description/urdf/panda.urdf"
    print(f"  vendor meshes in motion (steps and impacts, q only), {recordings} recordings of 100 contacts each; "
          "position error, auto against fixed 50 ms / 3:")
    with tempfile.TemporaryDirectory() as d:
        log, truth = Path(d) / "log.parquet", Path(d) / "truth.csv"
        for name, path in (("UR5e", UR5E), ("Panda", panda)):
            model = load_model(path)
            errors: dict[str, list[float]] = {"auto": [], "fixed": []}
            for seed in range(11, 11 + recordings):
                rec, _ = moving_contacts(model, 100, seed=seed)
                pq.write_table(pa.table(rec.columns), log)
                _truth_csv(rec, truth)
                for key, opts in (("fixed", DerivativeOptions(0.05, 3)), ("auto", DerivativeOptions())):
                    report, *_ = locate_input(log, model, RunOptions(locate=LocateOptions(),
                                                                     compensation=CompensationOptions(derivatives=opts)))
                    report = evaluate(report, read_truth(truth, model), model)
                    errors[key] += [e["distance_error"] for e in report["events"] if e.get("distance_error")
                                    is not None]
            a, f = (1000 * np.asarray(errors[k]) for k in ("auto", "fixed"))
            print(f"    {name:<6} auto  median {np.median(a):5.3f} p95 {np.quantile(a, 0.95):5.3f} max "
                  f"{a.max():6.2f} mm ({a.size} located) | fixed median {np.median(f):5.3f} p95 "
                  f"{np.quantile(f, 0.95):5.3f} max {f.max():6.2f} mm | auto/fixed median "
                  f"{np.median(a) / np.median(f):.3f}, p95 {np.quantile(a, 0.95) / np.quantile(f, 0.95):.3f}")


def _truth_csv(rec, path: Path) -> None:
    pacsv.write_csv(pa.table({k: [r[k] for r in rec.truth] for k in rec.truth[0]}), path)


def _campaign_rows(model, log: Path, truth: Path, kinds: dict[str, str], label: str) -> None:
    """Offline and causal runs of one recording: recall, onset error, alarm latency, position error, per kind."""
    from ftcollide.report.evaluate import evaluate, read_truth
    from ftcollide.run import locate_input
    from ftcollide.stages.compensate import CompensationOptions
    from ftcollide.stages.derivatives import DerivativeOptions
    from ftcollide.stages.locate import LocateOptions

    for mode, causal in (("offline", False), ("causal", True)):
        comp = CompensationOptions(derivatives=DerivativeOptions(causal=causal))
        report, *_ = locate_input(log, model, RunOptions(locate=LocateOptions(draws=0), compensation=comp))
        report = evaluate(report, read_truth(truth, model), model)
        summary = report["summary"]
        by_kind: dict[str, dict[str, list]] = {}
        for e in report["events"]:
            if e.get("truth_id") is None:
                continue
            k = by_kind.setdefault(kinds[e["truth_id"]], {"onset": [], "alarm": [], "dist": []})
            k["onset"].append(e["latency_s"])
            k["alarm"].append(e.get("alarm_latency_s"))
            if e.get("distance_error") is not None:
                k["dist"].append(e["distance_error"])
        total = {k: sum(1 for v in kinds.values() if v == k) for k in set(kinds.values())}
        print(f"  {label}, {mode}: recall {100 * summary['recall']:5.1f} %, false alarms {summary['false_alarms']}")
        for kind, v in sorted(by_kind.items()):
            onset = 1000 * np.asarray(v["onset"])
            dist = 1000 * np.asarray(v["dist"])
            alarm = "" if not causal else (
                "  alarm latency median {:5.1f} p95 {:5.1f} max {:6.1f} ms".format(
                    *(1000 * np.array([np.median(v["alarm"]), np.quantile(v["alarm"], 0.95), np.max(v["alarm"])]))))
            print(f"    {kind:<22} found {len(v['onset']):3d}/{total[kind]:<3d} onset error median "
                  f"{np.median(onset):5.1f} ms{alarm}  position error median {np.median(dist):5.2f} p95 "
                  f"{np.quantile(dist, 0.95):5.2f} mm")


def bench_causal(quick: bool) -> None:
    """Causal mode on the MuJoCo contact benchmark (UR5e meshes): alarm latency beside the offline onset error."""
    from ftcollide.run import locate_input
    from ftcollide.sim.campaigns import ENCODER_STEP, RATE_HZ, SENSOR, joint_sines, moving_contacts, static_pushes
    from ftcollide.sim.simulate import simulate
    from ftcollide.stages.compensate import CompensationOptions
    from ftcollide.stages.derivatives import DerivativeOptions
    from ftcollide.stages.locate import LocateOptions

    n = 20 if quick else 100
    free_s = 60.0 if quick else 600.0
    model = load_model(UR5E)
    print(f"\n## Causal mode (past samples only) against offline, MuJoCo UR5e on its meshes: {n} contacts of 20-80 N "
          "per campaign; noise 0.2 N / 0.02 N·m, quantization, bias; 19-bit encoders")
    print("  alarm latency: t_alarm (the sample a detector seeing only the past fires at) minus the true start; "
          "onset error: the refined onset minus the true start (offline, looks back)")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for label, make in (("in motion, steps and impacts (q only)", lambda: moving_contacts(model, n, seed=21)),
                            ("at rest, steps and ramps", lambda: static_pushes(model, n, seed=22,
                                                                               profiles=("step", "ramp")))):
            rec, contacts = make()
            log, truth = tmp / "log.parquet", tmp / "truth.csv"
            pq.write_table(pa.table(rec.columns), log)
            _truth_csv(rec, truth)
            names = {"step": "steps", "half-sine": "impacts (60 ms)", "ramp": "ramps (0.3 s rise)"}
            kinds = {c.id: names[c.profile] for c in contacts}
            _campaign_rows(model, log, truth, kinds, label)
        t = np.arange(int(free_s * RATE_HZ)) / RATE_HZ
        q, dq, ddq = joint_sines(model, t, seed=23)
        rec = simulate(model, t, q, dq, ddq, [], SENSOR, np.random.default_rng(24), encoder_step=ENCODER_STEP,
                       with_dq=False)
        pq.write_table(pa.table(rec.columns), tmp / "free.parquet")
        for mode, causal in (("offline", False), ("causal", True)):
            comp = CompensationOptions(derivatives=DerivativeOptions(causal=causal))
            report, *_ = locate_input(tmp / "free.parquet", model, RunOptions(locate=LocateOptions(draws=0),
                                                                              compensation=comp))
            print(f"  contact-free motion, {free_s / 60:.0f} min, q only, {mode}: {len(report['events'])} false "
                  f"alarms (on-level {report['thresholds']['on_n']:.2f} N; {report['derivatives']['note']})")
