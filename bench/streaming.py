"""Bounded memory: a 1e7-sample log, a day-long 1 kHz stream, and bags of growing length.

A section of `make bench` (bench/run.py).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from common import MODEL_PATH, ROOT, synthetic_log
from throughput import BASELINE_COMMIT, _baseline_tree, _package

from ftcollide.robot import kernels
from ftcollide.robot.load import load_model
from ftcollide.stages.compensate import CompensationOptions
from ftcollide.stages.detect import DetectionOptions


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
            "import {} as bench; print(*bench.stream_day({!r}))\n"
        ).format(str(root), str(root / "bench"), "ftcollide.base" if root == ROOT else _package(root),
                 "streaming" if root == ROOT else "run", n)  # (the code before kept every section in run.py)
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
