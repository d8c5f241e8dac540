"""What every section of `make bench` uses: the repository's paths, rates, random states, the Pinocchio loop every rate
is compared with, the machine, a synthetic log.

A section of `make bench` (bench/run.py).
"""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the working tree's package, installed or not

from ftcollide.robot import kernels  # noqa: E402
from ftcollide.robot.load import load_model  # noqa: E402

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
