"""Detection and localization on MuJoCo recordings: the AUBO-i5 against the paper's one-sample method, and the vendor
meshes against bounding primitives.

A section of `make bench` (bench/run.py).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from cells import _score
from common import ROOT

from ftcollide.robot.load import load_model
from ftcollide.run import RunOptions
from ftcollide.stages.compensate import CompensationOptions
from ftcollide.stages.derivatives import DerivativeOptions
from ftcollide.stages.detect import DetectionOptions


def bench_localization(model, quick: bool) -> None:
    """Detection and localization on MuJoCo recordings, beside the paper's single-sample method."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ftcollide.run import locate_input
    from ftcollide.sim.simulate import Contact, SensorModel, exposed_contacts, simulate, sine_motion
    from ftcollide.stages.locate import LocateOptions

    sensor = SensorModel(bias=(2.0, -1.0, 8.0, 0.2, -0.1, 0.05), noise=(0.2, 0.2, 0.2, 0.02, 0.02, 0.02),
                         resolution=(0.6, 0.6, 1.2, 0.06, 0.06, 0.06))
    encoder = 2 * np.pi / 2**19
    rate = 1000.0
    free_s = 60.0 if quick else 600.0
    n_contacts = 20 if quick else 100
    print("\n## Detection and localization on MuJoCo recordings (AUBO-i5 in joint-space sines; sensor noise "
          "0.2 N / 0.02 N·m, 0.03 % FS quantization, bias; 19-bit encoders; q and dq logged)")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        rng = np.random.default_rng(5)
        t = np.arange(int(free_s * rate)) / rate
        q, dq, ddq = sine_motion(t, model.n_joints, speed=0.5, rest_s=0.6)
        rec = simulate(model, t, q, dq, ddq, [], sensor, rng, encoder_step=encoder)
        pq.write_table(pa.table(rec.columns), tmp / "free.parquet")
        report, *_ = locate_input(tmp / "free.parquet", model, RunOptions(locate=LocateOptions(draws=0)))
        print(f"  contact-free motion, {free_s / 60:.0f} min: {len(report['events'])} false alarms "
              f"(on-level {report['thresholds']['on_n']:.2f} N)")

        spacing = 3.0
        duration = 2.0 + n_contacts * spacing
        t = np.arange(int(duration * rate)) / rate
        q, dq, ddq = sine_motion(t, model.n_joints, speed=0.5, rest_s=0.6)
        contacts = []
        for k in range(n_contacts):
            t0 = 1.5 + k * spacing
            c = exposed_contacts(model, q[int((t0 + 0.15) * rate)], rng, 1, t0=t0, spacing=0, duration=0.3,
                                 magnitudes=(20.0, 80.0))
            if c:
                contacts.append(Contact(f"c{k + 1}", c[0].link, c[0].point_link, c[0].direction,
                                        c[0].magnitude_n, t0, t0 + 0.3))
        rec = simulate(model, t, q, dq, ddq, contacts, sensor, rng, encoder_step=encoder)
        pq.write_table(pa.table(rec.columns), tmp / "contacts.parquet")
        rows = {}
        fixed = CompensationOptions(derivatives=DerivativeOptions(0.05, 3))
        for name, opts, comp in (
                ("collide (plateau mean in the link frame)", LocateOptions(draws=0), None),
                ("collide, derivative filter fixed at 50 ms", LocateOptions(draws=0), fixed),
                ("paper's method (one sample, at the peak)", LocateOptions(draws=0, plateau=1.0), None)):
            run = RunOptions(locate=opts) if comp is None else RunOptions(locate=opts, compensation=comp)
            report, *_ = locate_input(tmp / "contacts.parquet", model, run)
            rows[name] = _score(model, report, rec.truth)
        print(f"  {len(contacts)} pushes of 20-80 N during motion, each 0.3 s:")
        base = rows["paper's method (one sample, at the peak)"]
        for name, r in rows.items():
            ratio = "" if r is base else f"   median error {base['median'] / r['median']:.1f}x smaller"
            print(f"  {name:<44} recall {100 * r['recall']:5.1f} %  right link {100 * r['link']:5.1f} %  "
                  f"error median {1000 * r['median']:5.2f} mm  p95 {1000 * r['p95']:6.2f} mm  "
                  f"max {1000 * r['max']:7.2f} mm  per-axis rel. max {100 * r['rel']:6.1f} %{ratio}")
        print("  errors: Euclidean, in the link's frame (the point in B at the same instant); per-axis relative "
              "error |Δ|/|x_true| in B as the paper defines it (it explodes near a zero coordinate)")


def as_bounding_primitives(model):
    """The same robot with each collision mesh replaced by its bounding capsule or cylinder (a stand-in)."""
    import dataclasses

    from ftcollide.robot.model import Surface

    def replaced(link):
        prims = [Surface(m.mesh.bound.kind, m.pose @ m.mesh.bound.pose, radius=m.mesh.bound.radius,
                         length=m.mesh.bound.length) for m in link.collision_meshes]
        return dataclasses.replace(link, surfaces=(*link.surfaces, *prims), meshes=())

    return dataclasses.replace(model, base=replaced(model.base), links=tuple(replaced(b) for b in model.links))


def bench_mesh_localization(quick: bool) -> None:
    """Contacts on vendor robots' collision meshes (MuJoCo mesh geoms), located on the triangles."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    from ftcollide.report.evaluate import evaluate, read_truth
    from ftcollide.run import locate_input
    from ftcollide.sim.campaigns import moving_contacts, static_pushes
    from ftcollide.stages.compensate import compensate_log
    from ftcollide.stages.detect import detect_events
    from ftcollide.stages.locate import LocateOptions, locate_events

    robots = {"UR5e": ROOT / "samples/robots/ur5e/ur_description/urdf/ur5e.urdf",
              "Panda": ROOT / "samples/robots/panda/example-robot-data/robots/panda_description/urdf/panda.urdf"}
    n = 20 if quick else 100
    print(f"\n## Localization on vendor collision meshes (MuJoCo mesh geoms; {n} contacts of 20-80 N per campaign; "
          "noise 0.2 N / 0.02 N·m, quantization, bias; 19-bit encoders)")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        cold = tmp / "cold-cache"
        env = {**os.environ, "COLLIDE_CACHE_DIR": str(cold)}
        for name, path in robots.items():
            code = ("import time, sys; from ftcollide.robot.load import load_model; t = time.perf_counter(); "
                    f"load_model({str(path)!r}); print(time.perf_counter() - t)")
            first, again = (float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                                 text=True, check=True).stdout) for _ in range(2))
            model = load_model(path)
            tris = [m.mesh.triangles.shape[0] for b in model.bodies for m in b.collision_meshes]
            print(f"  {name}: {len(tris)} meshes, {sum(tris):,} triangles ({min(tris)}-{max(tris)} per mesh); "
                  f"model load with meshes {1000 * first:.0f} ms from the files, {1000 * again:.0f} ms cached "
                  "(a fresh process each; trimesh is imported only when reading the files)")
            stand_in = as_bounding_primitives(model)
            for kind, make in (("static pushes", static_pushes), ("moving: steps and impacts", moving_contacts)):
                rec, _ = make(model, n, seed=11)
                log, truth = tmp / "log.parquet", tmp / "truth.csv"
                pq.write_table(pa.table(rec.columns), log)
                pacsv.write_csv(pa.table({k: [r[k] for r in rec.truth] for k in rec.truth[0]}), truth)
                rows = {}
                for label, m in (("on the mesh triangles", model), ("on bounding primitives", stand_in)):
                    report, *_ = locate_input(log, m, RunOptions())
                    report = evaluate(report, read_truth(truth, m), m)
                    s = report["summary"]
                    err = np.array([e["distance_error"] for e in report["events"] if e.get("distance_error")
                                    is not None])
                    sig = np.array([e["uncertainty_m"] for e in report["events"] if e.get("distance_error")
                                    is not None], dtype=float)
                    rows[label] = (s, err, float(np.mean(err <= 3 * sig)))
                base = rows["on bounding primitives"][1]
                for label, (s, err, within) in rows.items():
                    ratio = "" if err is base else f"  median error {np.median(base) / np.median(err):.0f}x smaller"
                    print(f"  {name} {kind:<26} {label:<23} recall {100 * s['recall']:5.1f} %  right body "
                          f"{100 * s['link_accuracy']:5.1f} %  error median {1000 * np.median(err):6.2f} mm  "
                          f"p95 {1000 * np.quantile(err, 0.95):6.2f} mm  max {1000 * err.max():7.2f} mm  "
                          f"within 3σ {100 * within:5.1f} %{ratio}")
            if name == "Panda":  # speed of one event with its Monte Carlo draws
                rec, _ = static_pushes(model, 10, seed=12)
                pq.write_table(pa.table(rec.columns), tmp / "speed.parquet")
                r = compensate_log(tmp / "speed.parquet", model, keep=True).residual

                q = np.stack([r[f"q{k + 1}"] for k in range(model.n_coordinates)])
                res = np.stack([r[c] for c in ("fx", "fy", "fz", "mx", "my", "mz")])
                detection = detect_events(r["t"], res, DetectionOptions())
                full = model.expand(q)
                locate_events(model, r["t"], full, res, detection, LocateOptions())  # compile
                for label, m in (("mesh triangles", model), ("bounding primitives", stand_in)):
                    per = []
                    for _ in range(3):
                        t0 = time.perf_counter()
                        locate_events(m, r["t"], full, res, detection, LocateOptions(draws=200))
                        per.append((time.perf_counter() - t0) / len(detection.events))
                    print(f"  Panda, one event with 200 Monte Carlo draws, on {label}: {1000 * min(per):.1f} ms "
                          "(one core, best of 3)")
