"""The commands around the pipeline: `inspect`, `calibrate`, `excite`, `simulate` and `model`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from ftcollide.base.errors import CollideError

from .app import app, out, robot_from_options, user_errors
from .options import (
    CALIBRATE_FLAGS,
    INSPECT_FLAGS,
    Flag,
    ModelOpt,
    SensorMountOpt,
    SensorPoseOpt,
    SensorRangeOpt,
    SensorSignOpt,
    option_type,
    run_options,
    with_flags,
)


@app.command()
@with_flags(INSPECT_FLAGS)
def inspect(
    log: Annotated[Path, typer.Argument(metavar="LOG", help="A log: CSV, Parquet, MCAP, a ROS bag (.db3, .bag) or "
                                        "a rosbag2 folder.")],
    model: Annotated[Path | None, typer.Option("--model", "-m", help="Also read it as `collide run` would: what "
                                               "run refuses or warns of, in its words.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the findings as JSON.")] = False,
    given: dict | None = None,  # the values of INSPECT_FLAGS (with_flags)
) -> None:
    """What is in a log: topics or columns, counts, rates, duration, gaps, joint names.

    Example:

        collide inspect samples/logs/demo.mcap -m samples/models/aubo_i5.toml
    """
    from ftcollide.io.inspect import inspect_log
    from ftcollide.robot.load import load_model

    with user_errors():
        robot = load_model(model) if model is not None else None
        info = inspect_log(log, robot, run_options(given, INSPECT_FLAGS).read)
    if as_json:
        print(json.dumps(info, indent=2))
        return
    out.print(f"[bold]{info['file']}[/bold] ({info['format']}, {info['size_bytes']:,} bytes)")
    table = Table(show_header=True)
    for col in ("stream", "type", "count", "rate [Hz]", "duration [s]", "gaps"):
        table.add_column(col)
    for st in info["streams"]:
        table.add_row(st["name"], st["type"], f"{st['count']:,}", _fmt_num(st["rate_hz"]),
                      _fmt_num(st["duration_s"]), str(len(st["gaps"])))
    out.print(table)
    for line in info["findings"]:
        out.print(f"- {line}", markup=False, highlight=False)


def _fmt_num(v) -> str:
    return "–" if v is None else f"{v:.3f}"


@app.command()
@with_flags(CALIBRATE_FLAGS)
def calibrate(
    logs: Annotated[list[Path], typer.Argument(metavar="LOGS", help="Contact-free logs (CSV, Parquet or MCAP).")],
    model: ModelOpt,
    output: Annotated[Path, typer.Option("--output", "-o", "--out", help="Calibrated model file (.toml).")],
    holdout: Annotated[Path | None, typer.Option(help="A further log to check the fit on (not fitted).")] = None,
    sensor_pose: SensorPoseOpt = None,
    sensor_mount: SensorMountOpt = None,
    sensor_sign: SensorSignOpt = None,
    sensor_range: SensorRangeOpt = None,
    show_combinations: Annotated[bool, typer.Option("--show-combinations", help="List the identifiable parameter "
                                                    "combinations.")] = False,
    fit_mount: Annotated[bool, typer.Option("--fit-mount", help="Also fit the sensor origin's translation "
                                            "(the mount), in turn with the inertial parameters.")] = False,
    given: dict | None = None,  # the values of CALIBRATE_FLAGS (with_flags)
) -> None:
    """Fit the robot's inertial parameters and the sensor bias to contact-free logs.

    Writes a model file every command takes, with a header saying what it was fitted on.

    Example:

        collide calibrate samples/logs/excitation.parquet \\
            -m samples/models/aubo_i5.toml -o calibrated.toml
    """
    from ftcollide.base.atomic import check_writable, write_text_atomic
    from ftcollide.base.contract import WRENCH_COLUMNS
    from ftcollide.robot.load import load_model
    from ftcollide.stages.compensate import CompensationOptions, compensate_log
    from ftcollide.stages.identify import CalibrationOptions, calibrate_logs, calibrated_model_text

    with user_errors():
        robot = robot_from_options(model, sensor_pose, sensor_mount, sensor_sign, sensor_range)
        if output.suffix.lower() != ".toml":
            raise CollideError(f"{output}: a model file ending in .toml")
        check_writable(output)
        assert given is not None  # with_flags passes them
        options = CalibrationOptions(regularization=given["regularization"], outlier_k=given["outlier_k"],
                                     stride=given["stride"])
        read = run_options(given, CALIBRATE_FLAGS)
        derivatives = read.compensation.derivatives
        cal = calibrate_logs(robot, logs, options, derivatives, read=read.read, fit_mount=fit_mount)
        names = [str(p) for p in logs]
        write_text_atomic(output, calibrated_model_text(cal, robot, names))
        held = None
        if holdout is not None:
            comp = CompensationOptions(derivatives=derivatives)
            before = compensate_log(holdout, robot, comp, read=read.read)
            after = compensate_log(holdout, load_model(output), comp, read=read.read)
            held = (before.stats.rms[-1], after.stats.rms[-1])
            write_text_atomic(output, calibrated_model_text(cal, robot, names, (str(holdout), *held)))
    table = Table(title=f"Calibration: {cal.rank} identifiable combinations, condition number "
                  f"{cal.condition_number:.1f}, {cal.samples_used:,} samples", title_justify="left")
    table.add_column("residual RMS")
    for c in WRENCH_COLUMNS:
        table.add_column(c, justify="right")
    table.add_row("fit log, nominal", *(f"{v:.3f}" for v in cal.rms_before))
    table.add_row("fit log, calibrated", *(f"{v:.3f}" for v in cal.rms_after))
    if held is not None:
        table.add_row("held-out, nominal", *(f"{v:.3f}" for v in held[0]))
        table.add_row("held-out, calibrated", *(f"{v:.3f}" for v in held[1]))
    out.print(table)
    out.print("masses [kg]: " + ", ".join(f"{b.name} {b.mass:.3f}" for b in cal.model.bodies))
    for note in cal.notes:
        out.print(f"note: {note}", markup=False, highlight=False)
    if show_combinations:
        out.print(f"{cal.rank} identifiable combinations (weights relative to the largest):")
        for k, combo in enumerate(cal.combinations, start=1):
            out.print(f"  {k:2d}. " + " ".join(f"{w:+.2f}·{name}" for name, w in combo.items()), markup=False,
                      highlight=False)
    out.print(f"wrote {output}")


def _excitation():
    from types import SimpleNamespace

    from ftcollide.sim.options import ExcitationOptions

    return SimpleNamespace(excitation=ExcitationOptions())


EXCITE_FLAGS = tuple(
    Flag(name, option_type(kind, text), f"excitation.{field}", defaults=_excitation)
    for name, kind, field, text in (
        ("duration", float, "duration_s", "Length of the trajectory (s)."),
        ("rate", float, "rate_hz", "Sample rate of the trajectory (Hz)."),
        ("harmonics", int, "harmonics", "Harmonics of the Fourier series."),
        ("base_hz", float, "base_hz", "Fundamental frequency (Hz)."),
        ("amplitude", float, "amplitude", "Fraction of each joint's half range."),
        ("candidates", int, "candidates", "Random candidates; the best conditioned is kept."),
        ("seed", int, "seed", "Random seed (same seed, same trajectory)."),
        ("max_speed", float, "max_speed_rad_s", "Largest joint speed allowed (rad/s)."),
    )
)


@app.command()
@with_flags(EXCITE_FLAGS)
def excite(
    model: ModelOpt,
    output: Annotated[Path, typer.Option("--output", "-o", "--out", help="Trajectory to execute (.csv or .parquet).")],
    given: dict | None = None,  # the values of EXCITE_FLAGS (with_flags)
) -> None:
    """Write an excitation trajectory for `collide calibrate`: what to have the robot run and record.

    A finite Fourier series per joint, within the joint limits, at rest for the first second
    (so the bias shows), chosen among candidates for the lowest condition number of the
    base-wrench regressor. Check it against your cell's workspace before running it.

    Example:

        collide excite -m samples/models/aubo_i5.toml -o excitation.csv \\
            --duration 120
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    from ftcollide.base.atomic import atomic_path, check_writable
    from ftcollide.robot.load import load_model
    from ftcollide.sim.simulate import ExcitationOptions, excitation_trajectory

    with user_errors():
        robot = load_model(model)
        if output.suffix.lower() not in (".csv", ".parquet"):
            raise CollideError(f"{output}: an output ending in .csv or .parquet")
        check_writable(output)
        assert given is not None  # with_flags passes them
        options = ExcitationOptions(**{f.field.split(".")[1]: given[f.name] for f in EXCITE_FLAGS})
        t, q, dq, ddq, cond = excitation_trajectory(robot, options)
        cols = {"t": t} | {f"q{k + 1}": q[:, k] for k in range(robot.n_joints)}
        cols |= {f"dq{k + 1}": dq[:, k] for k in range(robot.n_joints)}
        cols |= {f"ddq{k + 1}": ddq[:, k] for k in range(robot.n_joints)}
        with atomic_path(output) as tmp:
            table = pa.table(cols)
            pq.write_table(table, tmp) if output.suffix.lower() == ".parquet" else pacsv.write_csv(table, tmp)
    span = np.ptp(q, axis=0)
    out.print(f"wrote {output}: {t.size:,} samples over {options.duration_s:g} s, regressor condition number "
              f"{cond:.1f}")
    out.print("joint ranges covered [rad]: " + ", ".join(f"{j} {r:.2f}" for j, r in zip(robot.joint_names, span,
                                                                                      strict=True)), markup=False)
    out.print(f"peak speed {np.abs(dq).max():.2f} rad/s, peak acceleration {np.abs(ddq).max():.2f} rad/s²")


@app.command()
def simulate(
    scenario: Annotated[Path, typer.Argument(metavar="SCENARIO", help="Scenario file (.toml).")],
    out_dir: Annotated[Path, typer.Option("--out", "-o", "--output", help="Output folder.")],
    engine: Annotated[str, typer.Option(help="mujoco (independent physics) or kane (ours).")] = "mujoco",
) -> None:
    """Simulate a recording with known contacts: log.csv, log.parquet, log.mcap and truth.csv.

    Example:

        collide simulate samples/scenarios/pushes.toml --out sim
    """
    from ftcollide.sim.scenario import load_scenario, run_scenario, write_recording

    with user_errors():
        sc = load_scenario(scenario)
        rec = run_scenario(sc, engine)
        files = write_recording(out_dir, sc, rec)
    out.print(f"simulated {rec.columns['t'].size:,} samples ({sc.duration_s:g} s at {sc.rate_hz:g} Hz, engine "
              f"{engine}) with {len(rec.truth)} contacts")
    for f in files:
        out.print(f"wrote {f}")


def _mesh_note(body: str, ref) -> str:
    b = ref.mesh.bound
    return (f"{body}: mesh {ref.filename}: contacts are located on its triangles; its bounding {b.kind} "
            f"(r {1000 * b.radius:.1f} mm, {1000 * b.length:.1f} mm long) lies {1000 * b.gap_median:.1f} mm off it "
            f"(median; 95 %: {1000 * b.gap_p95:.1f} mm)")


@app.command("model")
def show_model(
    model: ModelOpt,
    sensor_pose: SensorPoseOpt = None,
    sensor_mount: SensorMountOpt = None,
    sensor_sign: SensorSignOpt = None,
    sensor_range: SensorRangeOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the model as the project's JSON model file.")] = False,
) -> None:
    """Describe a robot model: joints, bodies, masses, surfaces, sensor mount.

    Example:

        collide model -m samples/models/aubo_i5.urdf
    """
    from ftcollide.robot.modelfile import model_to_dict

    with user_errors():
        robot = robot_from_options(model, sensor_pose, sensor_mount, sensor_sign, sensor_range)
    if as_json:
        print(json.dumps(model_to_dict(robot), indent=2))
        return
    table = Table(title=f"{robot.name}: {robot.n_joints} joints, {robot.total_mass:.3f} kg",
                  title_justify="left")
    for col in ("body", "joint", "type", "mass [kg]", "surfaces"):
        table.add_column(col)
    notes = []
    for i, body in enumerate(robot.bodies):
        joint = robot.joints[i - 1] if i else None
        parts = [s.kind + ("*" if s.note else "") for s in body.surfaces]
        parts += [f"mesh ({m.loaded.triangles.shape[0]:,} triangles)" for m in body.collision_meshes]
        unusable = [m for m in body.meshes if m.problem]
        kinds = ", ".join(parts) or "-"
        if unusable:
            kinds += f" (+{len(unusable)} mesh not usable for localization)"
        notes += [f"{body.name}: * {s.note}" for s in body.surfaces if s.note]
        notes += [_mesh_note(body.name, m) for m in body.collision_meshes]
        notes += [f"{body.name}: mesh {m.filename}: {m.problem}" for m in unusable]
        mimic = f" (mimics {robot.joints[joint.mimic[0]].name})" if joint is not None and joint.mimic else ""
        table.add_row(body.name, (joint.name + mimic) if joint else "(base)", joint.kind if joint else "fixed",
                      f"{body.mass:.4f}", kinds)
    out.print(table)
    for note in notes:
        out.print(note, markup=False, highlight=False)
    T = np.asarray(robot.sensor.T_B_S)
    out.print(f"sensor: origin {T[:3, 3].round(4).tolist()} in B, sign {robot.sensor.sign:+d}; "
              f"gravity {np.asarray(robot.gravity).tolist()}")
