"""The derivative filter: its ways of summing long windows side by side, and its accuracy/lag trade-off.

A section of `make bench` (bench/run.py).
"""

from __future__ import annotations

import numpy as np
from common import best_rate

from ftcollide.robot.dynamics import base_wrench_parts
from ftcollide.stages.derivatives import DerivativeOptions, savgol_derivatives
from ftcollide.stages.tuning import tune_derivatives


def _filter_ways(q: np.ndarray, W: int, order: int, pos: int, first: int, stop: int) -> dict:
    """The ways to sum one window over ``q``'s outputs ``first … stop − 1``, each ``fn(dq, ddq)``."""
    from ftcollide.stages import fftfir, fir
    from ftcollide.stages.derivatives import savgol_weights
    from ftcollide.stages.splitfir import split_plan

    c1, c2 = savgol_weights(W, order, 1, pos, 1e-3), savgol_weights(W, order, 2, pos, 1e-3)
    plan = split_plan(W, order, pos, 1e-3)
    return {"direct": lambda a, b: fir.correlate_two_range(q, c1, c2, pos, a, b, first, stop),
            "teeth": lambda a, b: fir.correlate_split(q, plan.moments, plan.offsets, plan.w1, plan.w2, W, pos,
                                                      plan.span, plan.tile, a, b, first, stop),
            "FFT": lambda a, b: fftfir.correlate_blocks(q, c1, c2, pos, a, b, 0, first, stop),
            "numpy FFT": lambda a, b: fftfir.correlate_blocks(q, c1, c2, pos, a, b, 0, first, stop, compiled=False)}


def _beside_python(fn, count: int) -> float:
    """``fn``'s rate (outputs per second) while another thread runs Python: a reader's, a writer's or the main
    thread's bookkeeping, which holds the interpreter's lock whenever the filter gives it back."""
    import threading
    import time

    stop = threading.Event()

    def spin() -> None:
        x = 0
        while not stop.is_set():
            for i in range(1000):
                x += i

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        time.sleep(0.02)
        runs, t0 = 0, time.perf_counter()
        while runs < 3 or time.perf_counter() - t0 < 0.5:
            fn()
            runs += 1
        return runs * count / (time.perf_counter() - t0)
    finally:
        stop.set()
        thread.join()


def bench_filter_ways(quick: bool) -> None:
    """The derivative filter's ways to sum a window (direct, cut into teeth, FFT blocks compiled, and numpy's
    transform a block at a time as the uncompiled path does): rate and rounding against a long-double direct
    sum, the way the cost model picks, and the rates beside a thread running Python."""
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
          "error       numpy's FFT, one call a block     picked")
    for W, order, causal in [(51, 3, False), (101, 3, False), (201, 3, False), (301, 2, False), (451, 2, False),
                             (451, 3, False), (451, 5, False), (451, 7, False), (451, 7, True), (901, 3, False),
                             (901, 7, False), (1801, 3, False)]:
        pos = W - 1 if causal else (W - 1) // 2
        c1, c2 = savgol_weights(W, order, 1, pos, 1e-3), savgol_weights(W, order, 2, pos, 1e-3)
        first, stop = pos + 20_000, N - 20_000  # whole FFT blocks on both sides
        idx = np.arange(first, stop, 101)
        windows = q.astype(np.longdouble)[:, idx[:, None] - pos + np.arange(W)]
        refs = [(windows * c.astype(np.longdouble)).sum(-1) for c in (c1, c2)]
        ways = _filter_ways(q, W, order, pos, first, stop)
        cells = []
        for way, fn in ways.items():
            if "FFT" in way and W < fftfir.FFT_MIN_TAPS:  # shorter windows than its blocks are made for
                cells.append("—")
                continue
            d1, d2 = np.zeros_like(q), np.zeros_like(q)
            rate = best_rate(lambda: fn(d1, d2), stop - first)  # noqa: B023
            errs = [float(np.abs(d[:, idx] - r).max() / np.sqrt(np.mean(r.astype(float) ** 2)))
                    for d, r in zip((d1, d2), refs, strict=True)]
            cells.append(f"{rate / 1e6:6.1f}, {errs[0]:.0e} / {errs[1]:.0e}")
        how = {"direct": "direct", "split": "teeth", "fft": "FFT"}[fftfir.method(W, order)]
        label = f"{order:d}{' causal' if causal else ''}"
        print(f"  {W:4d}  {label:<8}   {cells[0]:<28} {cells[1]:<31} {cells[2]:<34} {cells[3]:<33} {how}")
    print("  beside a thread running Python (M samples/s; the filter runs on its own thread in `collide compensate`):")
    first, stop = 20_000 + 225, N - 20_000
    for order in (5, 7):
        ways = _filter_ways(q, 451, order, 225, first, stop)
        d1, d2 = np.zeros_like(q), np.zeros_like(q)
        rates = {way: _beside_python(lambda fn=fn, a=d1, b=d2: fn(a, b), stop - first) for way, fn in ways.items()
                 if way != "direct"}
        print(f"    451 taps, order {order}: " + ", ".join(f"{way} {r / 1e6:.1f}" for way, r in rates.items()))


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
