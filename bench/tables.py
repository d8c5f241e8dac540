"""`make tables`: the source paper's Tables 1–6 and Figures 8–10, 13, measured again on our own data.

    python bench/tables.py [--out tables] [--quick]

Every number is our measurement on simulated data (MuJoCo as the independent
physics, a KWR200X-class sensor model, 19-bit encoders); the paper's own
table values were lost in extraction, so its headline figures (5.6 %, 5.8 %)
are set beside ours. Each table is written as ``tableN.md`` with a ``tableN.csv``
twin holding the same rows; the figures are PNG files beside them.
``--quick`` shortens the timing runs of Table 1 only (the suite runs it).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from common import best_rate, states  # noqa: E402

from ftcollide.robot import kernels  # noqa: E402
from ftcollide.robot.dynamics import base_wrench, from_sensor_frame, kane_joint_torques, to_sensor_frame  # noqa: E402
from ftcollide.robot.kinematics import forward_kinematics  # noqa: E402
from ftcollide.robot.load import load_model  # noqa: E402
from ftcollide.robot.model import RobotModel  # noqa: E402
from ftcollide.run import RunOptions  # noqa: E402
from ftcollide.sim.simulate import (  # noqa: E402
    RECTANGLE_Q0,
    RECTANGLE_SIDES,
    RECTANGLE_SPEEDS,
    Contact,
    SensorModel,
    rectangle_motion,
    rectangle_path,
    simulate,
    surface_point,
)
from ftcollide.stages.geometry import intersect_cylinder, line_of_action, signed_distance  # noqa: E402

MODEL_PATH = ROOT / "samples" / "models" / "aubo_i5.toml"
URDF_PATH = ROOT / "samples" / "models" / "aubo_i5.urdf"
RATE_HZ = 1000.0
REST_S = 1.0  # at rest before the lap: the sensor bias is estimated there
LAP_S = 8.0
FULL_SCALE = np.array([2000.0, 2000.0, 4000.0, 200.0, 200.0, 200.0])  # N, N·m: a KWR200X-class range
KWR200X = SensorModel(bias=(3.1, -1.7, 12.4, 0.35, -0.22, 0.05), noise=(0.2, 0.2, 0.2, 0.02, 0.02, 0.02),
                      resolution=tuple(3e-4 * FULL_SCALE))  # 0.03 % FS
ENCODER_STEP = 2 * np.pi / 2**19
PAPER_FORCE_ERROR = 0.056  # Table 4: largest relative error of the base force/torque
PAPER_POSITION_ERROR = 0.058  # Tables 5-6: largest per-axis relative position error
AXES = ("fx", "fy", "fz", "mx", "my", "mz")
# Table 4 leaves out the z-moment as the paper does; δ is taken where the axis carries load (see table4)
DELTA_AXES = ("fx", "fy", "fz", "mx", "my")
LOADED = 0.2
POSE_56 = (0.6, -0.6, 1.6, 0.4, 1.57, 0.0)  # the arm's pose for the hung weights (the paper's was lost)
POSITIONS = (("α", "wrist1_Link", 0.3), ("β", "foreArm_Link", 0.5), ("γ", "upperArm_Link", 0.15))
MASSES_KG = (1.0, 2.0, 3.0, 5.0)
G = 9.80665

SIMULATED = ("Our measurement on simulated data (MuJoCo physics, AUBO-i5 sample model, KWR200X-class sensor "
             "model), not the paper's numbers.")


def write_table(out: Path, name: str, title: str, rows: list[dict], notes: list[str]) -> pd.DataFrame:
    """``name.md`` (title, notes, the rows) and ``name.csv`` (the same rows)."""
    frame = pd.DataFrame(rows)
    frame.to_csv(out / f"{name}.csv", index=False)
    head = "| " + " | ".join(frame.columns) + " |"
    rule = "|" + "|".join("---" for _ in frame.columns) + "|"
    body = ["| " + " | ".join(_cell(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    text = [f"# {title}", "", *notes, "", head, rule, *body, ""]
    (out / f"{name}.md").write_text("\n".join(text), encoding="utf-8")
    return frame


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


# ---------------------------------------------------------------------------------------------- Table 1

def table1(model: RobotModel, out: Path, quick: bool) -> pd.DataFrame:
    """Cost per sample of Kane's method (ours), Newton–Euler (Pinocchio) and a Lagrangian form (Pinocchio)."""
    import pinocchio as pin

    N = 20_000 if quick else 200_000
    n_loop = 2_000 if quick else 20_000
    q, dq, ddq = states(N)
    pm = pin.buildModelFromUrdf(str(URDF_PATH))
    pm.gravity.linear[:] = [0, 0, -9.80665]
    pd_ = pm.createData()
    tau_kane = kane_joint_torques(model, q[:n_loop], dq[:n_loop], ddq[:n_loop])
    mod = kernels.kernel_module(model)
    qT, dqT, ddqT = (np.ascontiguousarray(x.T) for x in (q, dq, ddq))
    grav, iner = np.empty((6, N)), np.empty((6, N))
    mod.base_wrench_kernel(qT[:, :64], dqT[:, :64], ddqT[:, :64], grav[:, :64], iner[:, :64])

    def rnea_loop(out_tau):
        for i in range(n_loop):
            out_tau[i] = pin.rnea(pm, pd_, q[i], dq[i], ddq[i])
            f = pd_.liMi[1].act(pd_.f[1])
            _ = -f.linear, -f.angular

    def lagrange_loop(out_tau):
        for i in range(n_loop):  # τ = M(q) q̈ + C(q, q̇) q̇ + g(q)
            M = pin.crba(pm, pd_, q[i])
            M = np.triu(M) + np.triu(M, 1).T
            C = pin.computeCoriolisMatrix(pm, pd_, q[i], dq[i])
            out_tau[i] = M @ ddq[i] + C @ dq[i] + pin.computeGeneralizedGravity(pm, pd_, q[i])

    def kane_numpy():
        for lo in range(0, n_loop, 4096):
            kane_joint_torques(model, q[lo:lo + 4096], dq[lo:lo + 4096], ddq[lo:lo + 4096])

    tau_ne, tau_lg = np.empty((n_loop, 6)), np.empty((n_loop, 6))
    pool = pin.ModelPool(pm, 1)
    tau_par = np.empty((6, N), order="F")
    qF, dqF, ddqF = (np.asfortranarray(x.T) for x in (q, dq, ddq))
    scale = np.abs(tau_kane).max()

    def agree(tau):
        return f"{np.abs(tau - tau_kane).max() / scale:.1e}"

    rates = [
        ("Kane (ours)", "generated numba kernel, specialised to the model, 64-sample blocks",
         "base wrench (gravity + inertia)", best_rate(lambda: mod.base_wrench_kernel(qT, dqT, ddqT, grav, iner), N),
         "reference"),
        ("Kane (ours)", "numpy reference path, batched over 4096 samples", "joint torques",
         best_rate(kane_numpy, n_loop, repeat=2), "reference"),
        ("Newton–Euler", "Pinocchio rneaInParallel, C++ batch, 1 thread", "joint torques",
         best_rate(lambda: pin.rneaInParallel(1, pool, qF, dqF, ddqF, tau_par), N),
         agree(np.asarray(tau_par).T[:n_loop])),
        ("Newton–Euler", "Pinocchio rnea, per-sample Python loop", "joint torques + base wrench",
         best_rate(lambda: rnea_loop(tau_ne), n_loop, repeat=2), None),
        ("Lagrange", "Pinocchio crba + computeCoriolisMatrix + computeGeneralizedGravity, per-sample Python loop",
         "joint torques (M q̈ + C q̇ + g)", best_rate(lambda: lagrange_loop(tau_lg), n_loop, repeat=2), None),
    ]
    kane = rates[0][3]
    rows, timings = [], []
    order = sorted(range(len(rates)), key=lambda k: -rates[k][3])
    for k, (method, impl, computes, rate, agreement) in enumerate(rates):
        if agreement is None:
            agreement = agree(tau_ne if method == "Newton–Euler" else tau_lg)
        rows.append({"method": method, "implementation": impl, "computes": computes,
                     "speed_rank": order.index(k) + 1, "agrees_with_Kane_torques": agreement})
        timings.append({"method": method, "implementation": impl, "us_per_sample": 1e6 / rate,
                        "M_samples_per_s": rate / 1e6, "Kane_kernel_speedup": kane / rate})
    # the timings change with every run: beside the table, not in it (tables/table1_timings.* is not committed)
    write_table(out, "table1_timings", "Table 1, timings of this run", timings, [
        "Measured by the `make tables` run that wrote this file, on its machine; not committed, since every run "
        "differs. Table 1 keeps the ranking, which does not."])
    return write_table(out, "table1", "Table 1. Cost per sample of three formulations of the dynamics", rows, [
        SIMULATED.replace("on simulated data (MuJoCo physics, AUBO-i5 sample model, KWR200X-class sensor model)",
                          "on this machine, one core, AUBO-i5 sample model, random states"),
        f"Timed on {N:,} random states (the Python loops on {n_loop:,}); best of 2-3 runs in one process. "
        "The paper's Table 1 compared operation counts; its claim (Kane's method is the cheapest) is checked "
        "here by timing. The per-sample Python loops pay the interpreter per call, so Newton–Euler and "
        "Lagrange are compared with each other there, and Kane with Newton–Euler between the two batch rows.",
        "The agreement column is the largest torque difference from our Kane torques, relative to the largest "
        "torque (the kernel computes the base wrench; its torques are the numpy reference's). The timings of the "
        "run are in table1_timings.md beside this file (speed_rank 1: the fastest)."])


# ---------------------------------------------------------------------------------------------- Table 2

def cylinder_lines(radius: float, length: float) -> list[tuple[str, str, tuple, tuple, tuple | None]]:
    """One line per cylinder scenario, in the cylinder's frame: (case, condition, point, direction, entry)."""
    R, H = radius, 0.5 * length
    return [
        ("side-side", "Δ > 0, both crossings within the length", (0, 0, 0.5 * H), (1, 0, 0), (-R, 0, 0.5 * H)),
        ("side-bottom", "Δ > 0, enters the bottom disc, leaves the side", (0, 0, -H), (1, 0, 1), (0, 0, -H)),
        ("side-top", "Δ > 0, enters the side, leaves the top disc", (R, 0, H - 0.5 * R), (-1, 0, 1),
         (R, 0, H - 0.5 * R)),
        ("bottom-top", "Δ > 0, both side crossings beyond the ends: through both discs", (0, 0, 0),
         (0.5 * R / H, 0, 1), (-0.5 * R, 0, -H)),
        ("axial", "a = 0 (parallel to the axis), inside the radius", (0.4 * R, 0.2 * R, 0), (0, 0, 1),
         (0.4 * R, 0.2 * R, -H)),
        ("tangent", "Δ = 0 within the length: touches the side", (R, 0, 0), (0, 1, 0), (R, 0, 0)),
        ("miss-beyond-ends", "Δ > 0, both crossings beyond the ends, misses the discs", (0, 0, 1.5 * H),
         (1, 0, 0), None),
        ("miss-parallel", "a = 0, outside the radius", (2 * R, 0, 0), (0, 0, 1), None),
        ("miss", "Δ < 0: passes beside the cylinder", (2 * R, 0, 0), (0, 1, 0), None),
    ]


def table2(model: RobotModel, out: Path) -> pd.DataFrame:
    """The nine cylinder scenarios on the AUBO-i5's upper arm, from a wrench in S to a point in B."""
    link, force_n = "upperArm_Link", 30.0
    b = model.body_index(link)
    surface = next(s for s in model.bodies[b].surfaces if s.kind == "cylinder")
    q = np.asarray(RECTANGLE_Q0)[None]
    Rb, ob = forward_kinematics(model, q)
    Rs = Rb[0, b] @ surface.pose[:3, :3]  # the cylinder's frame in B
    os_ = Rb[0, b] @ surface.pose[:3, 3] + ob[0, b]
    rows = []
    for case, condition, point, direction, entry in cylinder_lines(surface.radius, surface.length):
        e_b = Rs @ (np.asarray(direction, float) / np.linalg.norm(direction))
        p_b = Rs @ np.asarray(point, float) + os_
        f_b = force_n * e_b
        wrench_s = to_sensor_frame(model, np.concatenate([f_b, np.cross(p_b, f_b)])[None])[0]
        # what the locator does: the reading back in B, its line of action, into the cylinder's frame
        w_b = from_sensor_frame(model, wrench_s[None])[0]
        line = line_of_action(w_b[None, :3], w_b[None, 3:])
        p0 = (line.point - os_) @ Rs
        e = line.direction @ Rs
        crossing = intersect_cylinder(p0, e, surface.radius, surface.length)
        found = crossing.point_in(p0, e)[0] if crossing.hit[0] else None
        point_b = Rs @ found + os_ if found is not None else None
        expected_b = Rs @ np.asarray(entry, float) + os_ if entry is not None else None
        a = e[0, 0] ** 2 + e[0, 1] ** 2
        bq = 2 * (p0[0, 0] * e[0, 0] + p0[0, 1] * e[0, 1])
        c = p0[0, 0] ** 2 + p0[0, 1] ** 2 - surface.radius**2
        rows.append({
            "case": case, "condition": condition, "computed_case": crossing.case[0],
            "fx_N": wrench_s[0], "fy_N": wrench_s[1], "fz_N": wrench_s[2],
            "mx_Nm": wrench_s[3], "my_Nm": wrench_s[4], "mz_Nm": wrench_s[5],
            "a": a, "delta": bq * bq - 4 * a * c,
            "x_mm": _mm(point_b, 0), "y_mm": _mm(point_b, 1), "z_mm": _mm(point_b, 2),
            "error_mm": (float(np.linalg.norm(point_b - expected_b)) * 1e3 if point_b is not None
                         and expected_b is not None else ("none expected" if point_b is None and expected_b is None
                                                          else "WRONG")),
        })
    return write_table(out, "table2", "Table 2. The nine cylinder scenarios, one constructed example each", rows, [
        f"A {force_n:g} N push along a constructed line, on the AUBO-i5 upper arm's cylinder (radius "
        f"{surface.radius * 1e3:.0f} mm, length {surface.length * 1e3:.0f} mm) at the rectangle's start pose "
        f"q = {list(RECTANGLE_Q0)} rad. The wrench (f, p × f) is moved into the sensor frame S (the reading the "
        "locator gets); the locator forms its line of action (PAPER §1), moves it into the cylinder's frame, "
        "classifies it (a, Δ in the cylinder's frame, axis along z) and returns the entry point in B (PAPER §4).",
        "error_mm: distance from the point the line was built through; 'none expected' where the line misses. "
        "The paper's Table 2 pictures were lost; the nine cases are ours, from its text."])


def _mm(p, k):
    return float(p[k]) * 1e3 if p is not None else "none"


# ---------------------------------------------------------------------------------------------- Table 3

def table3(model: RobotModel, out: Path) -> pd.DataFrame:
    """The end point's driving functions of the three speeds, with the peaks they reach."""
    from ftcollide.robot.kinematics import jacobian

    t = np.arange(int((REST_S + LAP_S) * RATE_HZ)) / RATE_HZ
    R0, o0 = forward_kinematics(model, np.asarray(RECTANGLE_Q0)[None])
    x0, y0, z0 = o0[0, -1]
    rows = []
    for speed, (side, dwell) in RECTANGLE_SPEEDS.items():
        off, vel, acc = rectangle_path(t, speed, rest_s=REST_S)
        q, dq, ddq = rectangle_motion(model, t, speed, rest_s=REST_S)
        _, o = forward_kinematics(model, q)
        track = np.abs(o[:, -1] - (o0[0, -1] + off)).max()
        cond = np.linalg.cond(jacobian(model, q)[0]).max()
        for k, (sx, sy) in enumerate(RECTANGLE_SIDES):
            t0 = REST_S + k * (side + dwell)
            axis, sign, dist = ("x", sx, 0.2) if sx else ("y", sy, 0.3)
            on = (t >= t0) & (t <= t0 + side)
            rows.append({
                "speed": speed, "side": k + 1, "t_from_s": t0, "t_to_s": t0 + side, "dwell_s": dwell,
                "driving_function": f"{axis}(t) = {axis}_{k} {'+' if sign > 0 else '−'} {dist:.3f}·S5((t − {t0:g})/"
                                    f"{side:g}) m",
                "peak_speed_m_s": float(np.linalg.norm(vel[on], axis=1).max()),
                "peak_acc_m_s2": float(np.linalg.norm(acc[on], axis=1).max()),
                "peak_joint_speed_rad_s": float(np.abs(dq[on]).max()),
                "peak_joint_acc_rad_s2": float(np.abs(ddq[on]).max()),
                "ik_tracking_error_m": float(track), "jacobian_condition_max": float(cond),
            })
    return write_table(out, "table3", "Table 3. End-point driving functions", rows, [
        "Our reconstruction (the paper's functions were lost): the end point (the wrist3_Link origin) runs a "
        f"rectangle 200 mm along x and 300 mm along y, one lap in {LAP_S:g} s at every speed, after {REST_S:g} s "
        f"at rest; start point ({x0 * 1e3:.1f}, {y0 * 1e3:.1f}, {z0 * 1e3:.1f}) mm in B from q = "
        f"{list(RECTANGLE_Q0)} rad, the tool's orientation held. Sides −x, +y, +x, −y (the +x side is 4–6 s "
        "into the slow lap, as in the paper).",
        "S5(u) = 10u³ − 15u⁴ + 6u⁵ on [0, 1] (ADAMS' STEP5: zero speed and acceleration at both ends); "
        "fast = 1 s per side and 1 s dwell (stop and start), medium = 1.5 s + 0.5 s, slow = 2 s and no dwell. "
        "Joint motion from damped-Newton inverse kinematics; q̇ and q̈ from the same Jacobian, exact."])


# ---------------------------------------------------------------------------------------------- Table 4

def perturbed(model: RobotModel, seed: int = 11, mass=0.02, com_m=0.003, inertia=0.05) -> RobotModel:
    """'The real robot': every link's mass, centre of mass and inertia off the nominal values."""
    rng = np.random.default_rng(seed)
    bodies = []
    for body in model.bodies:
        bodies.append(dataclasses.replace(
            body, mass=body.mass * (1 + mass * rng.standard_normal()),
            com=np.asarray(body.com) + rng.uniform(-com_m, com_m, 3),
            inertia=np.asarray(body.inertia) * (1 + inertia * rng.standard_normal())))
    return dataclasses.replace(model, base=bodies[0], links=tuple(bodies[1:]))


def relative_error(sim: np.ndarray, exp: np.ndarray, th: np.ndarray) -> np.ndarray:
    """PAPER §5: ``δ = (|F_sim − F_th| + |F_exp − F_th|) / (|F_sim| + |F_exp|)``, per sample and axis."""
    return (np.abs(sim - th) + np.abs(exp - th)) / np.maximum(np.abs(sim) + np.abs(exp), 1e-300)


def force_comparison(model: RobotModel, speed: str, tmp: Path) -> dict:
    """Theory (our compensation), simulation (MuJoCo, nominal) and a simulated experiment on one lap."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ftcollide.stages.compensate import CompensationOptions, compensate_log

    t = np.arange(int((REST_S + LAP_S) * RATE_HZ)) / RATE_HZ
    q, dq, ddq = rectangle_motion(model, t, speed, rest_s=REST_S)
    sim = simulate(model, t, q, dq, ddq).wrench_true
    rng = np.random.default_rng(list(RECTANGLE_SPEEDS).index(speed) + 1)
    real = perturbed(model)
    experiment = simulate(real, t, q, dq, ddq, [], KWR200X, rng, encoder_step=ENCODER_STEP, with_dq=False)
    log = tmp / f"rectangle-{speed}.parquet"
    pq.write_table(pa.table(experiment.columns), log)
    result = compensate_log(log, model, CompensationOptions(bias_window_s=0.8 * REST_S), keep=True)
    r = result.residual
    th = np.stack([r[f"gravity_{a}"] + r[f"inertia_{a}"] for a in AXES], axis=1)
    bias = np.array([r[f"bias_{a}"][0] for a in AXES])
    exp = np.stack([experiment.columns[a] for a in AXES], axis=1) - bias
    planned = base_wrench(model, q, dq, ddq)  # the paper's theory: the planned motion's exact derivatives
    return {"t": t, "sim": sim, "exp": exp, "th": th, "planned": planned, "lap": t >= REST_S}


def _loaded(sim: np.ndarray, exp: np.ndarray, peak: np.ndarray) -> np.ndarray:
    return (np.abs(sim) + np.abs(exp)) >= LOADED * 2 * peak


def _steps(x: np.ndarray, size: int) -> np.ndarray:
    """Means over consecutive blocks of ``size`` samples (the paper's 400 output steps of 20 ms)."""
    n = x.shape[0] // size * size
    return x[:n].reshape(-1, size, x.shape[1]).mean(axis=1)


def table4(model: RobotModel, out: Path, tmp: Path) -> tuple[pd.DataFrame, dict]:
    """Largest relative errors of the base force/torque between theory, simulation and experiment."""
    rows, runs = [], {}
    step = int(RATE_HZ * LAP_S / 400)
    for speed in RECTANGLE_SPEEDS:
        run = force_comparison(model, speed, tmp)
        runs[speed] = run
        lap = run["lap"]
        sim, exp, th = run["sim"][lap], run["exp"][lap], run["th"][lap]
        peak = np.abs(th).max(axis=0)
        measures = {}
        planned = run["planned"][lap]
        for name, (s_, e_, t_) in (("δ max, 1 kHz samples, where loaded", (sim, exp, th)),
                                   ("δ max, the paper's 400 steps (20 ms means), where loaded",
                                    (_steps(sim, step), _steps(exp, step), _steps(th, step))),
                                   ("δ max, 1 kHz, theory from the planned motion (exact q̇, q̈)",
                                    (sim, exp, planned))):
            delta, loaded = relative_error(s_, e_, t_), _loaded(s_, e_, peak)
            measures[name] = [float(np.max(delta[loaded[:, k], k])) if loaded[:, k].any() else float("nan")
                              for k in range(6)]
            if name.startswith("δ max, 1 kHz samples"):
                share = loaded.mean(axis=0)
        measures["peak |F_exp − F_th| / peak |F_th|"] = list(np.abs(exp - th).max(axis=0) / peak)
        measures["share of the lap where loaded"] = list(share)
        measures["peak |F_th| (N, N·m)"] = list(peak)
        for name, values in measures.items():
            row = {"speed": speed, "measure": name}
            for k, a in enumerate(AXES):
                row[a] = "left out" if a not in DELTA_AXES and name.startswith("δ") else values[k]
            row["worst_of_fz_mx_my"] = max(values[2:5]) if name.startswith(("δ", "peak |F_exp")) else ""
            row["worst_of_all"] = max(values[:5]) if name.startswith(("δ", "peak |F_exp")) else ""
            rows.append(row)
    rows.append({"speed": "paper (ADAMS, AUBO-i5)", "measure": "δ max", **{a: "" for a in AXES},
                 "worst_of_fz_mx_my": PAPER_FORCE_ERROR, "worst_of_all": PAPER_FORCE_ERROR})
    resolution = np.asarray(KWR200X.resolution)
    frame = write_table(out, "table4", "Table 4. Largest relative errors of the base force and moment", rows, [
        SIMULATED,
        "Theory: our staged compensation (Kane, nominal AUBO-i5 parameters) from the logged 19-bit joint "
        "positions alone, q̇ and q̈ estimated (Savitzky–Golay, 50 ms), bias from the first 0.8 s at rest. "
        "Simulation: MuJoCo's base wrench for the exact motion with the nominal parameters. Experiment: MuJoCo "
        "with every link's mass off by 2 % (σ), centre of mass by up to 3 mm and inertia by 5 % (σ), "
        "read through the sensor model (bias, 0.2 N / 0.02 N·m noise, 0.03 % FS quantization: "
        f"{resolution[0]:g} N on fx, fy, {resolution[2]:g} N on fz, {resolution[3]:g} N·m), bias removed.",
        f"δ = (|F_sim − F_th| + |F_exp − F_th|) / (|F_sim| + |F_exp|) per sample (PAPER §5), largest value over "
        f"the {LAP_S:g} s lap. Where an axis passes through zero δ is noise over noise, so it is taken where "
        f"|F_sim| + |F_exp| is at least {LOADED:.0%} of twice the axis's peak (the share of the lap kept is a row "
        "of its own); the peak-error row needs no such choice. The z-moment is left out of δ, as in the paper. "
        "The 400-step rows compare 20 ms means, as the paper's 8 s / 400-step simulation output would be. "
        "The planned-motion rows take the theory from the exact q̇ and q̈ of the planned motion, as the paper's "
        "theory does, instead of estimating them from the logged positions.",
        f"Against the paper's {PAPER_FORCE_ERROR:.1%}: fz, mx and my meet it at every speed. fx and fy do not: "
        "on this 9.9 kg model arm their dynamic load peaks at a few newtons (see the peak row), a few steps of "
        "the sensor's resolution, and the sensor's noise is a large share of it: with the planned motion's "
        "exact derivatives (its own row) δ barely changes, so the model is not what sets it."])
    return frame, runs


def figures_8_10(runs: dict, out: Path, speed: str = "fast") -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = runs[speed]
    t = run["t"] - REST_S
    lap = run["lap"]
    files = []
    for name, axes, unit in (("figure8_forces.png", (0, 1, 2), "N"), ("figure9_moments.png", (3, 4, 5), "N·m")):
        fig, plots = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for ax, k in zip(plots, axes, strict=True):
            ax.plot(t[lap], run["exp"][lap, k], lw=0.6, color="0.6", label="experiment (MuJoCo + sensor model)")
            ax.plot(t[lap], run["sim"][lap, k], lw=1.2, label="simulation (MuJoCo)")
            ax.plot(t[lap], run["th"][lap, k], lw=1.0, ls="--", label="theory (our compensation)")
            ax.set_ylabel(f"{AXES[k]} ({unit})")
        plots[0].legend(fontsize=7, loc="upper right")
        plots[-1].set_xlabel(f"time into the {speed} lap (s)")
        fig.suptitle(f"Base {'forces' if axes[0] == 0 else 'moments'} on the sensor, {speed} rectangle "
                     "(our simulated data)")
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(out / name)
    fig, ax = plt.subplots(figsize=(8, 4))
    for speed_name, r in runs.items():
        lp = r["lap"]
        d = relative_error(r["sim"][lp], r["exp"][lp], r["th"][lp])
        loaded = _loaded(r["sim"][lp], r["exp"][lp], np.abs(r["th"][lp]).max(axis=0))
        with np.errstate(all="ignore"):
            worst = np.nanmax(np.where(loaded[:, 2:5], d[:, 2:5], np.nan), axis=1)
        ax.plot(r["t"][lp] - REST_S, 100 * worst, lw=0.7, label=f"{speed_name}: largest δ of fz, mx, my")
    ax.axhline(100 * PAPER_FORCE_ERROR, color="k", ls=":", label="paper's bound, 5.6 %")
    ax.set_xlabel("time into the lap (s)")
    ax.set_ylabel("δ (%)")
    ax.legend(fontsize=7)
    ax.set_title("Relative error of the base force/moment (our simulated data)")
    fig.tight_layout()
    fig.savefig(out / "figure10_relative_error.png", dpi=110)
    plt.close(fig)
    return [*files, out / "figure10_relative_error.png"]


# ---------------------------------------------------------------------------------------------- Tables 5-6

def hanging_point(model: RobotModel, q: np.ndarray, link: str, along: float):
    """The lowest point of the link's cylinder at ``along``, where a rope hangs free below it."""
    b = model.body_index(link)
    R, o = forward_kinematics(model, q[None])
    best = None
    for angle in np.linspace(-np.pi, np.pi, 721):
        point, inward = surface_point(model, link, 0, angle, along)
        up = (R[0, b] @ inward)[2]  # the inward normal points up at the bottom of the surface
        if best is None or up > best[0]:
            best = (up, angle, point)
    _, angle, point = best
    p_b = R[0, b] @ point + o[0, b]
    below = p_b + np.linspace(2e-3, 1.5, 750)[:, None] * np.array([0.0, 0.0, -1.0])
    for k, body in enumerate(model.bodies):  # the rope must not run through the robot
        for s in body.surfaces:
            local = ((below - o[0, k]) @ R[0, k] - s.pose[:3, 3]) @ s.pose[:3, :3]
            if np.any(signed_distance(s.kind, local, radius=s.radius, length=s.length, size=s.size) < 0):
                raise ValueError(f"a rope hung from {link} at {along} runs through {body.name}")
    return point, p_b


def hung_weights(model: RobotModel, tmp: Path) -> list[dict]:
    """Weights hung at α, β, γ and cut; each cut located by `collide run` (and by one sample, the paper's way)."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    from ftcollide.run import run_pipeline
    from ftcollide.stages.locate import LocateOptions

    q_pose = np.asarray(POSE_56)
    results = []
    for p_i, (label, link, along) in enumerate(POSITIONS):
        point, p_b = hanging_point(model, q_pose, link, along)
        contacts = []
        for k, mass in enumerate(MASSES_KG):
            t0 = REST_S + 0.5 + k * 2.5
            contacts.append(Contact(f"{label}-{mass:g}kg", link, tuple(point), (0.0, 0.0, -1.0), mass * G,
                                    t0, t0 + 1.5, frame="base", profile="cut"))
        duration = contacts[-1].t_end + 1.0
        t = np.arange(int(duration * RATE_HZ)) / RATE_HZ
        q = np.tile(q_pose, (t.size, 1))
        rec = simulate(model, t, q, np.zeros_like(q), np.zeros_like(q), contacts, KWR200X,
                       np.random.default_rng(100 + p_i), encoder_step=ENCODER_STEP, with_dq=False)
        log, truth = tmp / f"hung-{p_i}.parquet", tmp / f"hung-{p_i}-truth.csv"
        pq.write_table(pa.table(rec.columns), log)
        pacsv.write_csv(pa.Table.from_pylist(rec.truth), truth)
        found = {}
        for method, plateau in (("collide", 0.7), ("one sample", 1.0)):
            res = run_pipeline(log, model, tmp / f"out-{p_i}-{plateau}", truth=truth,
                               options=RunOptions(events_mcap=False, locate=LocateOptions(contact="pull",
                                                                                          plateau=plateau, draws=0)))
            found[method] = {e["truth_id"]: e for e in res.report["events"] if e.get("truth_id") is not None}
        for c in contacts:
            e = found["collide"].get(c.id)
            single = found["one sample"].get(c.id)
            results.append({"position": label, "link": link, "mass_kg": c.magnitude_n / G, "force_n": c.magnitude_n,
                            "true": p_b, "event": e, "single": single})
    return results


def table5(model: RobotModel, results: list[dict], out: Path) -> pd.DataFrame:
    rows, seen = [], set()
    for r in results:
        if r["position"] in seen:
            continue
        seen.add(r["position"])
        p = r["true"]
        rows.append({"position": r["position"], "link": r["link"], "x_mm": p[0] * 1e3, "y_mm": p[1] * 1e3,
                     "z_mm": p[2] * 1e3, "distance_to_sensor_mm": float(np.linalg.norm(
                         p - np.asarray(model.sensor.T_B_S)[:3, 3])) * 1e3})
    return write_table(out, "table5", "Table 5. Collision positions (where the weights hang)", rows, [
        SIMULATED,
        f"The arm holds q = {list(POSE_56)} rad (the paper's pose was lost). Each weight hangs from the "
        "underside of a link's cylinder (the lowest point of its cross-section at that place, with nothing of "
        "the robot below it), in B; the distance is to the sensor's origin."])


def table6(results: list[dict], out: Path) -> pd.DataFrame:
    rows = []
    for r in results:
        e, s = r["event"], r["single"]
        row = {"position": r["position"], "mass_kg": r["mass_kg"], "force_N": r["force_n"]}
        if e is None or e.get("point") is None:
            row |= {"found": "no"}
        else:
            p, ae, re = np.asarray(e["point"]), np.asarray(e["abs_error"]), np.asarray(e["rel_error"])
            row |= {"found": "yes", "link_right": e["link"] == r["link"],
                    "x_mm": p[0] * 1e3, "y_mm": p[1] * 1e3, "z_mm": p[2] * 1e3,
                    "abs_x_mm": ae[0] * 1e3, "abs_y_mm": ae[1] * 1e3, "abs_z_mm": ae[2] * 1e3,
                    "rel_x": re[0], "rel_y": re[1], "rel_z": re[2], "rel_max": float(re.max()),
                    "euclidean_mm": e["distance_error"] * 1e3,
                    "one_sample_euclidean_mm": (s["distance_error"] * 1e3 if s and s.get("distance_error")
                                                is not None else "none")}
        rows.append(row)
    worst = max((row["rel_max"] for row in rows if "rel_max" in row), default=float("nan"))
    return write_table(out, "table6", "Table 6. Results of collision localization at α, β and γ", rows, [
        SIMULATED,
        f"Weights of {', '.join(f'{m:g}' for m in MASSES_KG)} kg hung at each position for 1.5 s, then cut; "
        "`collide run --contact pull` on the recording (bias from the first 0.5 s; each event's plateau averaged "
        "in the link's frame; a hung weight pulls, so the point is the line's last exit from the robot). The "
        "last column locates the same events from one sample at the peak, as the paper does.",
        "rel_*: the paper's per-axis |Δ|/|x_true| (it explodes near a zero coordinate; the Euclidean error "
        "beside it does not). The paper's Table 6 shows α only; β and γ are here too (its Figure 13).",
        f"Largest per-axis relative error here: {worst:.2%}. Paper: below {PAPER_POSITION_ERROR:.1%}."])


def figure_13(results: list[dict], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
    for label in dict.fromkeys(r["position"] for r in results):
        rs = [r for r in results if r["position"] == label and r["event"] and r["event"].get("point")]
        f = [r["force_n"] for r in rs]
        a1.plot(f, [r["event"]["distance_error"] * 1e3 for r in rs], "o-", label=label)
        a2.plot(f, [100 * max(r["event"]["rel_error"]) for r in rs], "o-", label=label)
    a1.set_xlabel("force (N)")
    a1.set_ylabel("Euclidean error (mm)")
    a2.set_xlabel("force (N)")
    a2.set_ylabel("largest per-axis relative error (%)")
    a2.axhline(100 * PAPER_POSITION_ERROR, color="k", ls=":", label="paper's bound, 5.8 %")
    a2.legend(fontsize=7)
    fig.suptitle("Hung weights cut at α, β, γ (our simulated data)")
    fig.tight_layout()
    fig.savefig(out / "figure13_position_errors.png", dpi=110)
    plt.close(fig)
    return out / "figure13_position_errors.png"


def make_tables(out: Path, quick: bool = False, skip: tuple[str, ...] = ()) -> dict[str, pd.DataFrame]:
    """Write every table and figure into ``out``; ``skip=("table1",)`` leaves out the timing table."""
    out.mkdir(parents=True, exist_ok=True)
    model = load_model(MODEL_PATH)
    tables = {} if "table1" in skip else {"table1": table1(model, out, quick)}
    tables |= {"table2": table2(model, out), "table3": table3(model, out)}
    with tempfile.TemporaryDirectory() as d:
        tables["table4"], runs = table4(model, out, Path(d))
        figures_8_10(runs, out)
        results = hung_weights(model, Path(d))
    tables["table5"] = table5(model, results, out)
    tables["table6"] = table6(results, out)
    figure_13(results, out)
    return tables


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "tables")
    parser.add_argument("--quick", action="store_true", help="shorter timing runs for Table 1")
    args = parser.parse_args()
    tables = make_tables(args.out, args.quick)
    for name, frame in tables.items():
        print(f"\n## {name}\n{frame.to_string(index=False, max_colwidth=40)}")


if __name__ == "__main__":
    main()
