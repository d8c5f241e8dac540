"""`make bench`: speed and accuracy figures, each beside a baseline run in the same process.

Prints:
1. base-wrench samples/s for N = 1e6 on one core: the compiled kernel, the
   numpy reference path, Pinocchio's per-sample Python loop (rnea + base
   wrench extraction) and Pinocchio's C++ batch ``rneaInParallel`` (joint
   torques only, one thread), with ratios;
2. end to end, ``compensate_log`` on a Parquet log of 1e6 samples, start-up excluded;
3. peak memory of compensating a 1e7-sample log (in a child process), and a synthetic
   24-hour 1 kHz stream through compensation, detection and localization (rate, memory);
4. the derivative window's accuracy/lag trade-off on a quantized-encoder trajectory;
5. detection and localization on MuJoCo recordings: false alarms in contact-free
   motion, recall and position errors, beside the paper's single-sample method;
6. MCAP decoding messages/s, file to aligned arrays, beside mcap-ros2-support's decoder,
   and the peak memory of compensating bags of growing length (flat: MCAP streams).

Run from the repository root: ``python bench/run.py [--quick]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ftcollide.robot import kernels  # noqa: E402
from ftcollide.robot.dynamics import base_wrench_parts  # noqa: E402
from ftcollide.robot.load import load_model  # noqa: E402
from ftcollide.run import RunOptions  # noqa: E402
from ftcollide.stages.compensate import CompensationOptions  # noqa: E402
from ftcollide.stages.derivatives import DerivativeOptions, savgol_derivatives  # noqa: E402
from ftcollide.stages.detect import DetectionOptions  # noqa: E402
from ftcollide.stages.tuning import tune_derivatives  # noqa: E402

sys.path.insert(0, str(ROOT / "bench"))
from online import bench_causal, bench_tuning  # noqa: E402

MODEL_PATH = ROOT / "samples" / "models" / "aubo_i5.toml"


def best_rate(fn, n: int, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n / best


def states(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-3, 3, (n, 6)), rng.uniform(-2, 2, (n, 6)), rng.uniform(-5, 5, (n, 6))


def pinocchio_loop_rate(q, dq, ddq, n_loop: int) -> float:
    """Samples per second of Pinocchio in a per-sample Python loop: rnea, then the base wrench (AUBO-i5)."""
    import pinocchio as pin

    pm = pin.buildModelFromUrdf(str(ROOT / "samples" / "models" / "aubo_i5.urdf"))
    pm.gravity.linear[:] = [0, 0, -9.80665]
    pd = pm.createData()

    def pin_loop():
        for i in range(n_loop):
            pin.rnea(pm, pd, q[i], dq[i], ddq[i])
            f = pd.liMi[1].act(pd.f[1])  # base wrench: first joint's force, in the base frame
            _ = -f.linear, -f.angular

    return best_rate(pin_loop, n_loop, repeat=2)


def bench_kernels(model, N: int) -> None:
    import pinocchio as pin

    print(f"\n## Base wrench, N = {N:,} random states, one core (AUBO-i5)")
    q, dq, ddq = states(N)
    qT, dqT, ddqT = (np.ascontiguousarray(x.T) for x in (q, dq, ddq))
    mod = kernels.kernel_module(model)
    grav, iner = np.empty((6, N)), np.empty((6, N))
    mod.base_wrench_kernel(qT[:, :64], dqT[:, :64], ddqT[:, :64], grav[:, :64], iner[:, :64])  # warm
    rates = {}
    rates["collide kernel (numba, model-specialised)"] = best_rate(  # best of 5: this machine's clock wanders
        lambda: mod.base_wrench_kernel(qT, dqT, ddqT, grav, iner), N, repeat=5)

    def numpy_ref():
        for lo in range(0, N, 4096):
            base_wrench_parts(model, q[lo:lo + 4096], dq[lo:lo + 4096], ddq[lo:lo + 4096])

    n_np = min(N, 200_000)
    rates["collide numpy reference (4096-sample chunks)"] = best_rate(
        lambda: [base_wrench_parts(model, q[lo:lo + 4096], dq[lo:lo + 4096], ddq[lo:lo + 4096])
                 for lo in range(0, n_np, 4096)], n_np, repeat=2)

    rates["Pinocchio per-sample Python loop (rnea + base wrench)"] = pinocchio_loop_rate(q, dq, ddq, min(N, 50_000))
    pm = pin.buildModelFromUrdf(str(ROOT / "samples" / "models" / "aubo_i5.urdf"))
    pool = pin.ModelPool(pm, 1)
    tau = np.empty((6, N), order="F")
    qF, dqF, ddqF = (np.asfortranarray(x.T) for x in (q, dq, ddq))
    rates["Pinocchio rneaInParallel, 1 thread (C++ batch, torques only)"] = best_rate(
        lambda: pin.rneaInParallel(1, pool, qF, dqF, ddqF, tau), N, repeat=5)
    base = rates["collide kernel (numba, model-specialised)"]
    width = max(map(len, rates))
    for name, r in rates.items():
        ratio = "" if r == base else f"   kernel is {base / r:6.1f}x this"
        print(f"  {name:<{width}}  {r / 1e6:8.2f} M samples/s{ratio}")
    g_ref, i_ref = base_wrench_parts(model, q[:2000], dq[:2000], ddq[:2000])
    err = np.abs(grav[:, :2000].T + iner[:, :2000].T - g_ref - i_ref).max() / np.abs(g_ref + i_ref).max()
    print(f"  kernel vs numpy reference: largest relative difference {err:.1e}")
    flops, instructions, body, per_sincos, n_sincos = kernel_flops(model)
    achieved = base * flops / 1e9
    lanes, ghz = _vector_lanes(), _clock_ghz()
    print(f"  generated code, counted statically: {flops:,} flops per sample in {instructions:,} floating-point "
          f"operations (a fused multiply-add is 2 flops in 1; {body:,} flops in the dynamics body, {n_sincos} sincos "
          f"of {per_sincos}); at the kernel's rate at most {achieved:.1f} GFLOP/s")
    touch = _traffic_only()
    touch(qT[:, :64], dqT[:, :64], ddqT[:, :64], grav[:, :64], iner[:, :64])
    moved = best_rate(lambda: touch(qT, dqT, ddqT, grav, iner), N, repeat=5)
    n_bytes = 8 * (3 * model.n_joints + 12)
    print(f"  memory traffic: {n_bytes} bytes per sample ({3 * model.n_joints} input rows, 12 output rows), "
          f"{base * n_bytes / 1e9:.1f} GB/s at the kernel's rate; the same traffic with next to no arithmetic "
          f"runs at {moved / 1e6:.1f} M samples/s, so the kernel is {100 * base / moved:.0f} % of the way to "
          "what memory alone allows")
    if lanes and ghz:
        bound = 2 * lanes * ghz * flops / instructions  # two vector ports, one operation each per cycle
        print(f"  this core's bound for that mix ({lanes} doubles per vector, 2 ports, {ghz:.2f} GHz): {bound:.1f} "
              f"GFLOP/s, so {100 * achieved / bound:.0f} % of it; an upper estimate, as the compiler may fold some "
              "of the counted operations")


def _traffic_only():
    """A compiled pass with the kernel's memory traffic and next to no arithmetic (reads q, dq, ddq; writes
    12 rows): how fast this core moves those bytes."""
    from numba import njit

    @njit(cache=False, nogil=True, boundscheck=False)
    def touch(q, dq, ddq, grav, iner):
        n, N = q.shape
        for r in range(6):
            a, b, c = q[r % n], dq[r % n], ddq[r % n]
            for j in range(N):
                grav[r, j] = a[j] + b[j]
                iner[r, j] = c[j] - a[j]
        for k in range(6, n):  # the rows of the other joints are read too
            for j in range(N):
                grav[0, j] += q[k, j] + dq[k, j] + ddq[k, j]

    return touch


def kernel_flops(model) -> tuple[int, int, int, int, int]:
    """Floating-point operations per sample of the generated kernel, counted on its source (ast).

    Returns ``(flops, operations, flops of the dynamics body, flops per sincos, sincos calls)``: a fused
    multiply-add (``fma``) is two flops in one operation; index arithmetic is left out.
    """
    import ast

    tree = ast.parse(kernels.generate_source(model))
    functions = {f.name: f for f in tree.body if isinstance(f, ast.FunctionDef)}

    def count(fn) -> tuple[int, int, int]:
        index = {id(x) for n in ast.walk(fn) if isinstance(n, ast.Subscript) for x in ast.walk(n.slice)}
        ops = sum(1 for n in ast.walk(fn) if isinstance(n, ast.BinOp) and id(n) not in index
                  and isinstance(n.op, ast.Add | ast.Sub | ast.Mult | ast.Div))
        called = [getattr(n.func, "id", "") for n in ast.walk(fn) if isinstance(n, ast.Call)]
        return ops, called.count("fma"), called.count("sincos")

    ops, fmas, n_sincos = count(functions["_block"])
    per_sincos, _, _ = count(functions["sincos"])
    body = ops + 2 * fmas
    return (body + n_sincos * per_sincos, ops + fmas + n_sincos * per_sincos, body, per_sincos, n_sincos)


def _vector_lanes() -> int | None:
    """Doubles per vector register of this CPU (AVX-512: 8, AVX2: 4), from /proc/cpuinfo."""
    try:
        flags = next(line for line in open("/proc/cpuinfo") if line.startswith("flags")).split()
    except (OSError, StopIteration):
        return None
    return 8 if "avx512f" in flags else 4 if "avx2" in flags else 2


def _cpu_name() -> str:
    """This CPU's model name, as /proc/cpuinfo gives it (the figures hold for it only)."""
    try:
        line = next(line for line in open("/proc/cpuinfo") if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or "an unknown CPU"
    return line.split(":", 1)[1].strip()


def _clock_ghz() -> float | None:
    try:
        return float(next(line for line in open("/proc/cpuinfo") if line.startswith("cpu MHz")).split(":")[1]) / 1e3
    except (OSError, StopIteration, ValueError):
        return None


def synthetic_log(path: Path, N: int, rate_hz: float = 1000.0, chunk: int = 1 << 20, speed: float = 1.0) -> None:
    """A contact-free Parquet log written chunk by chunk (wrench from our own model: speed only).

    With a real sensor's noise (0.2 N / 0.02 N·m) and 19-bit encoders, so that the
    derivative filter tuned on it is the one a recorded log would get. ``speed``
    scales the joints' frequencies (1: 0.7 … 2.9 rad/s; slower motion tunes a longer filter).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    model = load_model(MODEL_PATH)
    rng = np.random.default_rng(0)
    step = 2 * np.pi / 2**19
    writer = None
    w = speed * np.array([0.7, 1.1, 0.9, 1.7, 2.1, 2.9])
    for lo in range(0, N, chunk):
        t = (np.arange(lo, min(N, lo + chunk)) / rate_hz)
        q = 0.8 * np.sin(np.outer(t, w))
        g, i = kernels.base_wrench_fast(model, q, 0.8 * w * np.cos(np.outer(t, w)),
                                        -0.8 * w**2 * np.sin(np.outer(t, w)))
        wrench = g + i + rng.standard_normal((t.size, 6)) * np.array([0.2, 0.2, 0.2, 0.02, 0.02, 0.02])
        cols = {"t": t} | {f"q{k + 1}": np.round(q[:, k] / step) * step for k in range(6)}
        cols |= {c: wrench[:, k] for k, c in enumerate(("fx", "fy", "fz", "mx", "my", "mz"))}
        table = pa.table(cols)
        if writer is None:
            writer = pq.ParquetWriter(path, table.schema)
        writer.write_table(table)
    writer.close()


_E2E_CHILD = """
import inspect, json, os, sys, time; sys.path.insert(0, {root!r})
from pathlib import Path
from {pkg}.robot.load import load_model
from {pkg}.stages.compensate import CompensationOptions, compensate_log
from {pkg}.memory import retain_freed_memory
if {retain}:
    retain_freed_memory()
m, log, tmp = load_model({model!r}), {log!r}, Path({tmp!r})
settings = {settings!r}
lean = "stage_columns" in inspect.signature(compensate_log).parameters  # older versions wrote every stage


def options(fixed):
    if {pkg!r} == "ftcollide":  # the ways a window may be summed: all of them, or those a setting names
        import {pkg}.stages.fftfir as fftfir
        fftfir.METHODS = {{"direct": ("direct",), "fft": ("direct", "fft")}}.get(fixed, ("direct", "split", "fft"))
    if fixed in ("direct", "fft"):  # the default filter, its long windows summed directly, or by FFT blocks
        return CompensationOptions()
    if not fixed:
        return CompensationOptions()
    from {pkg}.stages.derivatives import DerivativeOptions
    return CompensationOptions(derivatives=DerivativeOptions(0.05, 3))


def io_only(out):
    # the floor: the same log read and checked, the same lean table written (the wrench as its residual),
    # with the reader and the writer on their own threads as in compensate, and nothing computed
    import numpy as np
    from {pkg}.io.logs import LogReader
    from {pkg}.contract import WRENCH_COLUMNS as names
    from {pkg}.io.residual import ResidualWriter
    from {pkg}.stages.compensate.pieces import ReadAhead
    with LogReader(log, m) as reader, ResidualWriter(out) as write:
        ahead = ReadAhead(reader)
        for c in ahead:
            table = {{"t": c.t}} | {{f"q{{k + 1}}": c.q[k] for k in range(c.q.shape[0])}}
            table |= {{n: c.wrench[i] for i, n in enumerate(names)}}
            write(table | {{f"bias_{{n}}": np.zeros(len(c)) for n in names}})
    return type("R", (), {{"samples": reader._rows}})()


def once(label, fixed, stages, rep):
    out = tmp / f"e2e_{{label}}_{{rep}}.parquet"  # a new file each time, as a user's run writes
    extra = {{"stage_columns": stages}} if lean else {{}}
    c0, t0 = os.times(), time.perf_counter()
    r = io_only(out) if fixed is None else compensate_log(log, m, options(fixed), out=out, **extra)
    dt, c1 = time.perf_counter() - t0, os.times()
    size = out.stat().st_size
    out.unlink()
    timings = r.timings.as_dict() if hasattr(r, "timings") else {{}}
    print(json.dumps({{"label": label, "n": r.samples, "wall": dt, "cpu": c1.user - c0.user + c1.system - c0.system,
                      "bytes": size, "timings": timings, "filter": getattr(r, "derivatives", None)}}), flush=True)


for label, fixed, stages in settings:  # warm: kernel cache, imports, the process's memory
    once("warm", fixed, stages, 0)
for rep in range({reps}):
    for label, fixed, stages in settings:  # interleaved: a slow spell of the machine hits every setting alike
        once(label, fixed, stages, rep)
"""

BASELINE_COMMIT = "1abcd93f7d622d664dbfec813abdc444f9e30b9e"  # the code before the lean table and the overlap


def _e2e_child(root: Path, retain: bool, log: Path, tmp: Path, settings, reps: int = 5) -> dict[str, list[dict]]:
    import json

    code = _E2E_CHILD.format(root=str(root), pkg=_package(root), retain=retain, model=str(MODEL_PATH), log=str(log),
                             tmp=str(tmp), settings=settings, reps=reps)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root)
    runs: dict[str, list[dict]] = {}
    for line in res.stdout.splitlines():
        row = json.loads(line)
        if row["label"] != "warm":
            runs.setdefault(row["label"], []).append(row)
    return runs


def _package(root: Path) -> str:
    """The name a checkout's library imports as: ``ftcollide``, or ``pipeline`` (its folder) before it was one."""
    return "ftcollide" if root == ROOT else "pipeline"


def _baseline_tree(tmp: Path) -> Path | None:
    """A checkout of `BASELINE_COMMIT` beside this one (a git worktree), or None without the history."""
    tree = tmp / "baseline"
    done = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), BASELINE_COMMIT],
                          capture_output=True, text=True)
    return tree if done.returncode == 0 else None


def bench_end_to_end(model, N: int, tmp: Path) -> None:
    """`compensate` Parquet to Parquet: the lean table against every stage's columns and against the code before."""
    print(f"\n## collide compensate end to end, Parquet log of {N:,} samples (q only: dq, ddq estimated)")
    print("  read + derivatives + dynamics + residual table written to a new Parquet file on this disk; start-up")
    print("  excluded (a warm run of each first); child processes, as `collide` runs; median of 6, interleaved,")
    print("  this code's children and the code before's in turn")
    log = tmp / "e2e.parquet"
    synthetic_log(log, N)
    settings = [("default: lean table, filter tuned (auto)", False, False),
                ("lean table, filter fixed at 50 ms / 3", True, False),
                ("--stage-columns, filter fixed at 50 ms / 3", True, True)]
    floor = ("the floor: read and write only, nothing computed", None, False)
    tree = _baseline_tree(tmp)
    runs: dict[str, list[dict]] = {}
    before: list[dict] = []
    glibc: dict[str, list[dict]] = {}
    try:
        # rounds of this code's children and the code before's, in turn: the machine's slow spells (its
        # clock wanders by ±10 % here) hit both alike, and the ratios hold
        for _ in range(3):
            for label, rows in _e2e_child(ROOT, True, log, tmp, [*settings, floor], reps=2).items():
                runs.setdefault(label, []).extend(rows)
            if tree is not None:
                before += _e2e_child(tree, True, log, tmp, [("before", True, True)], reps=2)["before"]
            for label, rows in _e2e_child(ROOT, False, log, tmp, settings[:1], reps=1).items():
                glibc.setdefault(label, []).extend(rows)
    finally:
        if tree is not None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)
    before = before or None

    def rate(rows):
        return N / float(np.median([r["wall"] for r in rows])) / 1e6

    base = rate(before) if before else None
    if before:
        b = before[len(before) // 2]
        print(f"  the code before ({BASELINE_COMMIT[:7]}: every stage's columns, 50 ms / 3, no overlap): "
              f"{base:.2f} M samples/s ({b['bytes'] / N:.0f} bytes per sample)")
    else:
        print(f"  the code before ({BASELINE_COMMIT[:7]}) is not in this clone's history: no ratio to it")
    for label, *_ in settings:
        rows = runs[label]
        ratio = f", {rate(rows) / base:.2f}x the code before" if base else ""
        cores = float(np.median([r["cpu"] / r["wall"] for r in rows]))
        print(f"  {label:<44} {rate(rows):5.2f} M samples/s{ratio} (CPU {cores:.2f} cores; "
              f"{rows[0]['bytes'] / N:.0f} bytes per sample)")
    rows = runs[floor[0]]
    cores = float(np.median([r["cpu"] / r["wall"] for r in rows]))
    print(f"  {floor[0]:<44} {rate(rows):5.2f} M samples/s (CPU {cores:.2f} cores): the default runs at "
          f"{rate(runs[settings[0][0]]) / rate(rows):.0%} of it")
    print(f"  default, glibc's own memory setting instead of collide's: {rate(glibc[settings[0][0]]):.2f} M samples/s")
    t = runs[settings[1][0]]
    keys = ("read", "read_wait", "tuning", "bias", "derivatives", "dynamics", "residual", "table", "write",
            "write_wait")
    med = {k: float(np.median([r["timings"][k] for r in t])) for k in keys}
    print("  where the time goes (lean table, 50 ms), ns per sample; reader and writer threads overlap the rest:")
    print("   " + "  ".join(f"{k} {1e9 * med[k] / N:.0f}" for k in keys))
    auto = {k: float(np.median([r["timings"][k] for r in runs[settings[0][0]]])) for k in ("tuning", "derivatives")}
    print(f"  the default (filter tuned): tuning {1e3 * auto['tuning']:.0f} ms (the log's first chunk read, 78 "
          f"candidate filters), derivatives {1e9 * auto['derivatives'] / N:.0f} ns per sample")


def bench_memory(N: int, tmp: Path) -> None:
    print(f"\n## Peak memory compensating a {N:,}-sample log (child process)")
    log = tmp / "big.parquet"
    synthetic_log(log, N)
    code = (
        "import sys, time; sys.path.insert(0, {!r})\n"
        "from ftcollide.robot.load import load_model; from ftcollide.stages.compensate import compensate_log\n"
        "from ftcollide.base.memory import retain_freed_memory; retain_freed_memory()  # as collide runs\n"
        "m = load_model({!r}); t0 = time.perf_counter()\n"
        "r = compensate_log({!r}, m, out={!r})\n"
        # VmHWM, not ru_maxrss: ru_maxrss survives execve and would report the parent's peak
        "hwm = [int(x.split()[1]) for x in open('/proc/self/status') if x.startswith('VmHWM')][0]\n"
        "print(r.samples, time.perf_counter() - t0, hwm)\n"
    ).format(str(ROOT), str(MODEL_PATH), str(log), str(tmp / "big_residual.parquet"))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    samples, seconds, rss_kb = res.stdout.split()
    print(f"  {int(samples):,} samples in {float(seconds):.1f} s: {int(samples) / float(seconds) / 1e6:.2f} M/s, "
          f"peak RSS (VmHWM) {int(rss_kb) / 1024:.0f} MiB (log on disk {log.stat().st_size / 2**20:.0f} MiB)")


def bench_fleet_stream(hours: float, tmp: Path) -> None:
    """A synthetic day at 1 kHz streamed through compensation, detection and localization (child processes),
    this code and the code before in turn."""
    n = int(hours * 3600 * 1000)
    print(f"\n## Streaming a synthetic {hours:g} h log at 1 kHz ({n:,} samples, generated on the fly, never on "
          "disk) through compensation, detection and localization (child processes)")

    def day(root: Path) -> tuple:
        code = (
            "import sys; sys.path.insert(0, {!r}); sys.path.insert(0, {!r})\n"
            "from {}.memory import retain_freed_memory; retain_freed_memory()  # as collide runs\n"
            "import run; print(*run.stream_day({!r}))\n"
        ).format(str(root), str(root / "bench"), _package(root), n)
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root)
        samples, events, pushes, found, total_s, gen_rate, hwm_kb = res.stdout.split()
        return int(samples), events, pushes, found, float(total_s), float(gen_rate), int(hwm_kb)

    tree = _baseline_tree(tmp)
    try:
        samples, events, pushes, found, total_s, gen_rate, hwm_kb = day(ROOT)
        before = day(tree) if tree is not None else None
    finally:
        if tree is not None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)
    print(f"  {samples:,} samples in {total_s:.1f} s: {samples / total_s / 1e6:.2f} M samples/s end to end, "
          f"generating the data included (generating alone, same process: {gen_rate / 1e6:.2f} M/s)")
    print(f"  peak RSS (VmHWM) {hwm_kb / 1024:.0f} MiB; {events} events, {found} of the {pushes} pushes "
          "found on the right link within 10 mm")
    if before is not None:
        print(f"  the code before ({BASELINE_COMMIT[:7]}), run next: {before[4]:.1f} s, peak RSS "
              f"{before[6] / 1024:.0f} MiB, {before[3]} of {before[2]} pushes: this code takes "
              f"{total_s / before[4]:.2f}x its time")


def stream_day(n: int, chunk: int = 1 << 17, seed: int = 4):
    """Generate ``n`` samples of sines with a 40 N push every 10 minutes and run the streaming pipeline."""
    from ftcollide.io.logs import LogChunk
    from ftcollide.robot.dynamics import to_sensor_frame
    from ftcollide.robot.kinematics import forward_kinematics
    from ftcollide.sim.simulate import surface_point
    from ftcollide.stages.compensate import CompensationStream
    from ftcollide.stages.locate import LocateOptions
    from ftcollide.stages.stream import EventStream

    model = load_model(MODEL_PATH)
    rng = np.random.default_rng(seed)
    w = np.array([0.7, 1.1, 0.9, 1.7, 2.1, 2.9]) * 0.5
    body = model.body_index("upperArm_Link")
    point, inward = surface_point(model, "upperArm_Link", 0, 0.3, 0.6)
    every, length = 600_000, 300  # samples: a push every 10 minutes, 0.3 s long
    pushes = []

    sigma = np.array([0.2, 0.2, 0.2, 0.02, 0.02, 0.02])[:, None]

    def chunks(limit=n, record=True):
        for lo in range(0, limit, chunk):
            i = np.arange(lo, min(limit, lo + chunk))
            t = i / 1000.0
            phase = np.outer(w, t)  # axis-major throughout, as the kernels read it
            s, c = np.sin(phase), np.cos(phase)
            q, dq, ddq = 0.6 * s + 0.3, 0.6 * w[:, None] * c, -0.6 * (w**2)[:, None] * s
            g, iner = kernels.base_wrench_joint_major(model, q, dq, ddq)
            wrench = g + iner + rng.standard_normal((6, t.size)) * sigma
            on = ((i % every) >= every // 2) & ((i % every) < every // 2 + length)
            if on.any():
                R, o = forward_kinematics(model, q[:, on].T)
                f = 40.0 * (R[:, body] @ inward)
                p = R[:, body] @ point + o[:, body]
                wrench[:, on] += to_sensor_frame(model, np.concatenate([f, np.cross(p, f)], axis=1)).T
                if record:
                    pushes.extend(t[np.flatnonzero(np.diff(np.r_[0, on.astype(int)]) == 1)])
            yield LogChunk(t, q, dq, None, wrench, int(lo))

    t0 = time.perf_counter()
    sample = min(n, 3_600_000)
    for _ in chunks(sample, record=False):
        pass
    gen_rate = sample / (time.perf_counter() - t0)
    start = time.perf_counter()
    stream = EventStream(model, DetectionOptions(), LocateOptions(draws=0), "synthetic day")
    for piece in CompensationStream(chunks(), model, CompensationOptions(bias=(0.0,) * 6)):
        stream.feed(piece.t, piece.q, piece.residual)
    _, located = stream.finish()
    total = time.perf_counter() - start
    found = 0
    for t_push in pushes:  # compared in the link's frame: the point moves with the arm
        hit = [loc for loc in located if loc.point is not None and abs(loc.event.t_onset - t_push) < 0.1]
        if hit and hit[0].link == "upperArm_Link":
            R, o = forward_kinematics(model, hit[0].q_peak[None])
            found += np.linalg.norm(R[0, body].T @ (hit[0].point - o[0, body]) - point) < 0.01
    hwm = [int(x.split()[1]) for x in open("/proc/self/status") if x.startswith("VmHWM")][0]
    return n, len(located), len(pushes), found, total, gen_rate, hwm


def bench_mcap_stream(minutes: tuple[float, ...]) -> None:
    """Peak memory of compensating ROS 2 bags of growing length (child processes): flat if MCAP streams."""
    print("\n## Compensating ROS 2 MCAP bags of growing length (WrenchStamped 1 kHz, JointState 250 Hz; "
          "child processes, peak RSS)")
    with tempfile.TemporaryDirectory() as d:
        for m in minutes:
            path = Path(d) / f"bag-{m:g}min.mcap"
            synthetic_bag(path, int(m * 60_000))
            code = (
                f"import sys, time; sys.path.insert(0, {str(ROOT)!r})\n"
                "from ftcollide.robot.load import load_model; from ftcollide.stages.compensate import compensate_log\n"
                "from ftcollide.base.memory import retain_freed_memory; retain_freed_memory()  # as collide runs\n"
                f"m = load_model({str(MODEL_PATH)!r}); t0 = time.perf_counter(); r = compensate_log({str(path)!r}, m)\n"
                "hwm = [int(x.split()[1]) for x in open('/proc/self/status') if x.startswith('VmHWM')][0]\n"
                "print(r.samples, time.perf_counter() - t0, hwm)\n"
            )
            res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
            samples, seconds, hwm = res.stdout.split()
            print(f"  {m:6g} min ({path.stat().st_size / 2**20:6.0f} MiB): {int(samples) / float(seconds) / 1e6:.2f} "
                  f"M samples/s, peak RSS (VmHWM) {int(hwm) / 1024:.0f} MiB")


def synthetic_bag(path: Path, n: int) -> None:
    """A contact-free ROS 2 bag of ``n`` wrench samples at 1 kHz, joints at 250 Hz (our model's wrench + noise)."""
    from ftcollide.sim.scenario import write_mcap
    from ftcollide.sim.simulate import Recording

    model = load_model(MODEL_PATH)
    t = np.arange(n) / 1000.0
    w = np.array([0.7, 1.1, 0.9, 1.7, 2.1, 2.9]) * 0.5
    q = 0.6 * np.sin(np.outer(t, w)) + 0.3
    g, i = kernels.base_wrench_fast(model, q, 0.6 * w * np.cos(np.outer(t, w)), -0.6 * w**2 * np.sin(np.outer(t, w)))
    wrench = g + i + np.random.default_rng(0).normal(size=(n, 6)) * [0.2, 0.2, 0.2, 0.02, 0.02, 0.02]
    cols = {"t": t} | {f"q{k + 1}": q[:, k] for k in range(6)}
    cols |= {c: wrench[:, j] for j, c in enumerate(("fx", "fy", "fz", "mx", "my", "mz"))}
    write_mcap(path, Recording(cols, [], wrench, None), model, 250.0)


def bench_realistic_compensate(quick: bool, tmp: Path) -> None:
    """`collide compensate` on a log like a user's: slow noisy motion, q only, a long tuned filter."""
    N = 600_000 if quick else 6_000_000
    print(f"\n## collide compensate on a realistic log: {N / 1000:.0f} s at 1 kHz of slow motion (0.1-0.4 rad/s "
          "joint frequencies), sensor noise, 19-bit encoders, q only")
    log = tmp / "realistic.parquet"
    synthetic_log(log, N, speed=0.15)
    q, dq, ddq = states(50_000)
    settings = [("default (filter tuned on the log)", False, False), ("filter fixed at 50 ms / 3", True, False),
                ("default, long windows by FFT blocks", "fft", False),
                ("default, long windows summed directly", "direct", False)]
    runs: dict[str, list[dict]] = {}
    pin_rates = []
    for _ in range(1 if quick else 3):  # rounds, the Pinocchio loop in each: this machine's speed drifts
        pin_rates.append(pinocchio_loop_rate(q, dq, ddq, 50_000))
        for label, rows in _e2e_child(ROOT, True, log, tmp, settings, reps=1).items():
            runs.setdefault(label, []).extend(rows)
    pin_rate = float(np.median(pin_rates))
    chosen = runs[settings[0][0]][0]["filter"] or {}
    print(f"  the tuned filter: {chosen.get('window_s', float('nan')):.2f} s, order {chosen.get('order')} "
          f"({2 * round(chosen.get('window_s', 0) * 500) + 1} taps)")
    rates = {label: N / float(np.median([r["wall"] for r in rows])) for label, rows in runs.items()}
    for label, r in rates.items():
        print(f"  {label:<36} {r / 1e6:5.2f} M samples/s, {r / pin_rate:5.1f}x the Pinocchio per-sample loop "
              f"({pin_rate / 1e6:.3f} M samples/s, this process, median of its rounds)")
    each = [f"{f['wall'] / d['wall']:.0%}" for d, f in zip(runs[settings[0][0]], runs[settings[1][0]], strict=True)]
    print(f"  the default runs at {rates[settings[0][0]] / rates[settings[1][0]]:.0%} of the fixed filter's rate "
          f"(round by round {', '.join(each)}), "
          f"{rates[settings[0][0]] / rates[settings[2][0]]:.2f}x the rate with its long windows by FFT blocks, "
          f"{rates[settings[0][0]] / rates[settings[3][0]]:.2f}x summed directly")
    small = tmp / "small.parquet"
    synthetic_log(small, 2000, speed=0.15)
    exe = Path(sys.executable).with_name("collide")
    compiled = ("import sys; from ftcollide.cli.main import run; from ftcollide.stages.options import "
                "CompensationOptions as C; C.for_log = lambda self, n: self; sys.argv[0] = 'collide'; run()")
    commands = {"collide compensate": [str(exe), "compensate"],
                "the same, compiled kernels forced": [sys.executable, "-c", compiled, "compensate"]}
    walls: dict[str, list[float]] = {"collide --version": [], **{k: [] for k in commands}}
    for _ in range(7):  # interleaved: the machine's speed drifts
        t0 = time.perf_counter()
        subprocess.run([str(exe), "--version"], capture_output=True, check=True)
        walls["collide --version"].append(time.perf_counter() - t0)
        for label, command in commands.items():
            t0 = time.perf_counter()
            subprocess.run([*command, str(small), "-m", str(MODEL_PATH), "-o", str(tmp / "small_r.parquet")],
                           capture_output=True, check=True)
            walls[label].append(time.perf_counter() - t0)
    print("  on a 2,000-sample log (best of 7, median), start-up included:")
    for label, w in walls.items():
        print(f"    {label:<36} {min(w):.2f} s, {float(np.median(w)):.2f} s")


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


def _filter_ways(q: np.ndarray, W: int, order: int, pos: int, first: int, stop: int) -> dict:
    """The three ways to sum one window over ``q``'s outputs ``first … stop − 1``, each ``fn(dq, ddq)``."""
    from ftcollide.stages import fftfir, fir
    from ftcollide.stages.derivatives import savgol_weights
    from ftcollide.stages.splitfir import split_plan

    c1, c2 = savgol_weights(W, order, 1, pos, 1e-3), savgol_weights(W, order, 2, pos, 1e-3)
    plan = split_plan(W, order, pos, 1e-3)
    return {"direct": lambda a, b: fir.correlate_two_range(q, c1, c2, pos, a, b, first, stop),
            "teeth": lambda a, b: fir.correlate_split(q, plan.moments, plan.offsets, plan.w1, plan.w2, W, pos,
                                                      plan.span, plan.tile, a, b, first, stop),
            "FFT": lambda a, b: fftfir.correlate_blocks(q, c1, c2, pos, a, b, 0, first, stop)}


def bench_filter_ways(quick: bool) -> None:
    """The derivative filter's three ways to sum a window (direct, cut into teeth, FFT blocks): rate and
    rounding against a long-double direct sum, and the way the cost model picks."""
    from ftcollide.stages import fftfir
    from ftcollide.stages.derivatives import savgol_weights

    N = 100_000 if quick else 400_000
    print(f"\n## The derivative filter's ways to sum a window: six rows of {N:,} samples of 19-bit encoder positions, "
          "one core, best of 3; error: largest |output - long-double direct sum| over the output's rms, "
          "velocity / acceleration")
    t = np.arange(N) / 1000
    w = 0.15 * np.array([0.7, 1.1, 0.9, 1.7, 2.1, 2.9])
    step = 2 * np.pi / 2**19
    q = np.ascontiguousarray(np.round(0.8 * np.sin(np.outer(w, t)) / step) * step)
    print("  taps  order   direct: M samples/s, error       teeth: M samples/s, error       FFT blocks: M samples/s, "
          "error       picked")
    for W, order in [(51, 3), (101, 3), (201, 3), (301, 2), (451, 2), (451, 3), (451, 5), (451, 7), (901, 3)]:
        pos = (W - 1) // 2
        c1, c2 = savgol_weights(W, order, 1, pos, 1e-3), savgol_weights(W, order, 2, pos, 1e-3)
        first, stop = pos + 20_000, N - 20_000  # whole FFT blocks on both sides
        idx = np.arange(first, stop, 101)
        windows = q.astype(np.longdouble)[:, idx[:, None] - pos + np.arange(W)]
        refs = [(windows * c.astype(np.longdouble)).sum(-1) for c in (c1, c2)]
        ways = _filter_ways(q, W, order, pos, first, stop)
        cells = []
        for way, fn in ways.items():
            if way == "FFT" and W < fftfir.FFT_MIN_TAPS:  # shorter windows than its blocks are made for
                cells.append("—")
                continue
            d1, d2 = np.zeros_like(q), np.zeros_like(q)
            rate = best_rate(lambda: fn(d1, d2), stop - first)  # noqa: B023
            errs = [float(np.abs(d[:, idx] - r).max() / np.sqrt(np.mean(r.astype(float) ** 2)))
                    for d, r in zip((d1, d2), refs, strict=True)]
            cells.append(f"{rate / 1e6:6.1f}, {errs[0]:.0e} / {errs[1]:.0e}")
        how = {"direct": "direct", "split": "teeth", "fft": "FFT"}[fftfir.method(W, order)]
        print(f"  {W:4d}  {order:5d}   {cells[0]:<28} {cells[1]:<31} {cells[2]:<34} {how}")


def bench_derivatives(model) -> None:
    print("\n## Derivative window: accuracy vs noise (1 kHz, 19-bit encoder quantization, AUBO-i5 sines)")
    t = np.arange(20_000) / 1000.0
    w = 2 * np.pi * np.array([0.23, 0.31, 0.17, 0.41, 0.37, 0.29]) * 2
    q = 0.6 * np.sin(np.outer(t, w))
    dq = 0.6 * w * np.cos(np.outer(t, w))
    ddq = -0.6 * w**2 * np.sin(np.outer(t, w))
    step = 2 * np.pi / 2**19
    q_enc = np.round(q / step) * step
    g_true, i_true = base_wrench_parts(model, q, dq, ddq)
    peak = np.abs(i_true).max(axis=0)
    print(f"  peak inertial wrench: force {peak[:3].max():.2f} N, moment {peak[3:].max():.2f} N·m")
    print("  window                     ddq rms err   residual rms (force, moment)   worst axis / its peak")
    tuned = tune_derivatives(model, {"t": t, "q": q_enc.T.copy(), "dq": None, "wrench": (g_true + i_true).T.copy()},
                             DerivativeOptions()).options
    settings = [(0.011, 3, ""), (0.025, 3, ""), (0.051, 3, " (fixed default)"), (0.101, 3, ""), (0.201, 3, ""),
                (tuned.window_s, tuned.order, f", order {tuned.order} (auto)")]
    for window, order, note in settings:
        dq_e, ddq_e = savgol_derivatives(t, q_enc, DerivativeOptions(window, order))
        g, i = base_wrench_parts(model, q_enc, dq_e, ddq_e)
        res = (g + i - g_true - i_true)[200:-200]
        rms = np.sqrt((res**2).mean(axis=0))
        worst = (np.abs(res).max(axis=0) / peak).max()
        ddq_rms = np.sqrt(((ddq_e - ddq)[200:-200] ** 2).mean())
        label = f"{window * 1000:5.0f} ms{note}"
        print(f"  {label:<26} {ddq_rms:9.4f} rad/s²   {rms[:3].max():8.4f} N  {rms[3:].max():8.4f} N·m"
              f"          {100 * worst:6.2f} %")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run)")
    args = parser.parse_args()
    model = load_model(MODEL_PATH)
    print(f"collide bench on {os.cpu_count()} cores of {_cpu_name()} ({_clock_ghz() or 0:.2f} GHz, "
          f"{_vector_lanes()} doubles a vector); model {model.name} ({model.total_mass:.2f} kg)")
    bench_startup()
    N = 100_000 if args.quick else 1_000_000
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        bench_kernels(model, N)
        bench_end_to_end(model, N, tmp)
        bench_filter_ways(args.quick)
        bench_realistic_compensate(args.quick, tmp)
        bench_memory(200_000 if args.quick else 10_000_000, tmp)
    with tempfile.TemporaryDirectory() as d:
        bench_fleet_stream(0.25 if args.quick else 24.0, Path(d))
    bench_derivatives(model)
    bench_localization(model, args.quick)
    bench_mesh_localization(args.quick)
    bench_real_sensors(args.quick)
    bench_mcap(model, args.quick)
    bench_mcap_stream((5.0, 15.0) if args.quick else (10.0, 60.0))
    bench_tuning(args.quick)
    bench_causal(args.quick)
    bench_cabled_cell(args.quick)
    bench_overlapping(args.quick)
    bench_recorder_stamps(args.quick)
    print(f"\npeak RSS of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")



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
            report, *_ = locate_input(tmp / "contacts.parquet", model, RunOptions(locate=opts, compensation=comp))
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
    from ftcollide.stages.detect import DetectionOptions, detect_events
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


def bench_startup() -> None:
    """How long `collide --help` and `--version` take from the shell, and what the import costs (fresh processes)."""
    exe = Path(sys.executable).with_name("collide")
    print("\n## Start-up (fresh processes, best of 5)")
    for args in (["--version"], ["--help"], ["run", "--help"]):
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            subprocess.run([str(exe), *args], capture_output=True, check=True)
            times.append(time.perf_counter() - t0)
        print(f"  collide {' '.join(args):<12} {1000 * min(times):6.0f} ms")
    done = subprocess.run([sys.executable, "-X", "importtime", "-c", "import cli.main"], capture_output=True,
                          text=True, cwd=ROOT)
    rows = [ln.split("|") for ln in done.stderr.splitlines() if ln.startswith("import time:") and "|" in ln]
    total = max(int(r[1]) for r in rows[1:]) / 1000 if len(rows) > 1 else float("nan")
    print(f"  importing the command line: {total:.0f} ms (python -X importtime; the pipeline's modules are "
          "imported by the command that runs)")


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


def bench_mcap(model, quick: bool) -> None:
    """MCAP decoding, file to aligned arrays, beside mcap-ros2-support's decoder on the same file."""
    sys.path.insert(0, str(ROOT / "tests"))
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from mcaplogs import write_mcap_ros2

    from ftcollide.io.mcap import load_mcap

    seconds = 30.0 if quick else 300.0
    t = np.arange(int(seconds * 1000)) / 1000.0
    w = np.array([0.7, 1.1, 0.9, 1.7, 2.1, 2.9])
    q = 0.8 * np.sin(np.outer(t, w))
    wrench = np.column_stack([np.sin(t * (k + 1)) for k in range(6)])
    names = list(model.joint_names)[::-1]  # the recorder's order, not the model's
    joints = [(t[i], names, q[i, ::-1], None) for i in range(0, t.size, 4)]  # 250 Hz
    wrenches = [(t[i], wrench[i]) for i in range(t.size)]  # 1 kHz
    print(f"\n## MCAP decoding ({len(joints):,} JointState at 250 Hz + {len(wrenches):,} WrenchStamped at 1 kHz, "
          "zstd chunks, written by mcap-ros2-support)")
    with tempfile.TemporaryDirectory() as d:
        path = write_mcap_ros2(Path(d) / "b.mcap", joints, wrenches)
        n = len(joints) + len(wrenches)
        log = load_mcap(path, model)  # warm: numba's framing pass compiles once (then cached on disk)
        ours = best_rate(lambda: load_mcap(path, model), n)
        t0 = time.perf_counter()
        count = 0
        with open(path, "rb") as fh:
            for _s, _c, _m, _decoded in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                count += 1
        theirs = count / (time.perf_counter() - t0)
        print(f"  collide (chunks + numpy decode + alignment, file to arrays, best of 3): {ours / 1e6:6.2f} M msgs/s")
        print(f"  mcap-ros2-support iter_decoded_messages (decode only, one pass):      {theirs / 1e6:6.3f} M msgs/s"
              f"   collide is {ours / theirs:.0f}x faster")
        print(f"  aligned samples: {log.t.size:,}")


if __name__ == "__main__":
    main()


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
                         resolution=(0.05, 0.05, 0.1, 0.005, 0.005, 0.005), hum=(0.3, 0.3, 0.3, 0.0, 0.0, 0.0),
                         resonance_hz=18.0)
    fz_range = round(model.total_mass * 9.80665 + 80.0)  # the arm's weight and 80 N: impacts clip, pushes do not
    test_sensor = dataclasses.replace(sensor, full_scale=(2000.0, 2000.0, fz_range, 200.0, 200.0, 200.0))
    commission_s, test_s, n = (120.0, 120.0, 10) if quick else (300.0, 1200.0, 30)
    print(f"\n## A cabled cell: {commission_s:g} s of contact-free excitation to commission on, {test_s:g} s of "
          f"other motion with {n} pushes, three of them impacts of 150-250 N in 50 ms (MuJoCo; cable 3.4-9 N, "
          f"0.3 N hum at 50 Hz, 18 Hz mount mode; in the test, fz reads at most ±{fz_range} N, the arm's weight "
          "and 80 N)")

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
        clipped = {c.id for c in pushes
                   if np.any(np.abs(fz[int(c.t_start * 1000):int(c.t_end * 1000) + 20]) >= fz_range - 1e-9)}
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


def bench_overlapping(quick: bool) -> None:
    """Two hands on the arm: pairs of pushes that overlap in time, each to be its own event at its own point;
    against the same runs with separation turned off (one event a pair, as before it existed)."""
    import dataclasses
    import json

    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ftcollide.options import RunOptions
    from ftcollide.run import run_pipeline
    from ftcollide.sim.campaigns import overlapping_pairs
    from ftcollide.stages.options import LocateOptions, OverlapOptions

    model = load_model(MODEL_PATH)
    seeds = (0,) if quick else (0, 1, 2)
    print(f"\n## Overlapping contacts: 12 pairs (the second push 0.4-0.9 s after the first, overlapping it by "
          f"0.4-1.0 s, on another link) and 8 single pushes a recording, slow motion and holds; seeds {seeds}")
    print("| separation | pairs separated | pair error median / p95 mm | singles median mm | false alarms |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        runs = []
        for seed in seeds:
            rec, groups = overlapping_pairs(model, 12, 8, seed=seed)
            log = tmp / f"pairs{seed}.parquet"
            pq.write_table(pa.table(rec.columns), log)
            pd.DataFrame(rec.truth).to_csv(tmp / f"truth{seed}.csv", index=False)
            runs.append((log, tmp / f"truth{seed}.csv", groups))
        for label, enabled in (("off (baseline)", False), ("on", True)):
            options = RunOptions(locate=dataclasses.replace(LocateOptions(), overlap=OverlapOptions(enabled=enabled)))
            separated, pairs, pair_err, single_err, false_alarms = 0, 0, [], [], 0
            for log, truth, groups in runs:
                out = tmp / f"out-{enabled}"
                run_pipeline(log, model, out, truth=truth, options=options)
                doc = json.loads((out / "events.json").read_text())
                false_alarms += json.loads((out / "summary.json").read_text())["false_alarms"]
                by_truth = {e["truth_id"]: e for e in doc["events"] if e.get("truth_id")}
                for group in groups:
                    errs = [by_truth.get(c.id, {}).get("distance_error") for c in group]
                    errs = [np.inf if x is None else x for x in errs]
                    if len(group) == 2:
                        pairs += 1
                        separated += all(x <= 0.01 for x in errs)
                        pair_err += errs
                    else:
                        single_err += errs
            finite = [x for x in pair_err if np.isfinite(x)]
            print(f"| {label} | {separated} of {pairs} | {1000 * np.median(finite):.2f} / "
                  f"{1000 * np.percentile(finite, 95):.1f} ({len(pair_err) - len(finite)} unmatched) | "
                  f"{1000 * np.median(single_err):.2f} | {false_alarms} |")
