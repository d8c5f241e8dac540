"""`collide compensate` end to end: Parquet to Parquet, the lean table, the code before; start-up; the realistic log's
rates.

A section of `make bench` (bench/run.py).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from common import MODEL_PATH, ROOT, pinocchio_loop_rate, states, synthetic_log

_E2E_CHILD = """
import inspect, json, os, sys, time; sys.path.insert(0, {root!r})
from pathlib import Path
from {pkg}.robot.load import load_model
from {pkg}.stages.compensate import CompensationOptions, compensate_log
from {ground}.memory import retain_freed_memory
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
    if isinstance(fixed, (list, tuple)):  # the filter a tuning picks: its window and order given
        return CompensationOptions(derivatives=DerivativeOptions(*fixed))
    return CompensationOptions(derivatives=DerivativeOptions(0.05, 3))


def io_only(out):
    # the floor: the same log read and checked, the same lean table written (the wrench as its residual),
    # with the reader and the writer on their own threads as in compensate, and nothing computed
    import numpy as np
    from {pkg}.io.logs import LogReader
    from {ground}.contract import WRENCH_COLUMNS as names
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


warmed = set()
for label, fixed, stages in settings:  # warm: kernel cache, imports, the process's memory (each kind once)
    kind = "given filter" if isinstance(fixed, (list, tuple)) else repr((fixed, stages))
    if kind not in warmed:
        warmed.add(kind)
        once("warm", fixed, stages, 0)
for rep in range({reps}):
    for label, fixed, stages in settings:  # interleaved: a slow spell of the machine hits every setting alike
        once(label, fixed, stages, rep)
"""


BASELINE_COMMIT = "1abcd93f7d622d664dbfec813abdc444f9e30b9e"  # the code before the lean table and the overlap


def _e2e_child(root: Path, retain: bool, log: Path, tmp: Path, settings, reps: int = 5) -> dict[str, list[dict]]:
    import json

    pkg = _package(root)
    ground = f"{pkg}.base" if pkg == "ftcollide" else pkg  # where its ground modules live
    code = _E2E_CHILD.format(root=str(root), pkg=pkg, ground=ground, retain=retain, model=str(MODEL_PATH),
                             log=str(log), tmp=str(tmp), settings=settings, reps=reps)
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


# the filters a tuning picks on users' logs (window s, order): every order at the longest candidate window, and
# the low and high orders at a shorter window and a longer one
TUNED_FILTERS = [(0.45, p) for p in range(2, 8)] + [(w, p) for w in (0.22, 0.9) for p in (2, 3, 5, 7)]


def bench_realistic_compensate(quick: bool, tmp: Path) -> None:
    """`collide compensate` on a log like a user's: slow noisy motion, q only, a long tuned filter; and with
    each filter a tuning picks on other logs (orders 2 to 7, windows 0.22 to 0.9 s), against the fixed filter
    and the Pinocchio loop timed in the same round."""
    N = 600_000 if quick else 6_000_000
    print(f"\n## collide compensate on a realistic log: {N / 1000:.0f} s at 1 kHz of slow motion (0.1-0.4 rad/s "
          "joint frequencies), sensor noise, 19-bit encoders, q only")
    log = tmp / "realistic.parquet"
    synthetic_log(log, N, speed=0.15)
    q, dq, ddq = states(50_000)
    fixed = ("filter fixed at 50 ms / 3", True, False)
    settings = [("default (filter tuned on the log)", False, False), fixed,
                ("default, long windows by FFT blocks", "fft", False),
                ("default, long windows summed directly", "direct", False)]
    tuned = [(f"{w:.2f} s, order {p}", (w, p), False) for w, p in (TUNED_FILTERS[:4] if quick else TUNED_FILTERS)]
    runs: dict[str, list[dict]] = {}
    pin_rates = []
    for _ in range(1 if quick else 3):  # rounds, the Pinocchio loop in each: this machine's speed drifts
        pin_rates.append(pinocchio_loop_rate(q, dq, ddq, 50_000))
        for label, rows in _e2e_child(ROOT, True, log, tmp, settings, reps=1).items():
            runs.setdefault(label, []).extend(rows)
        # each tuned filter right after a run of the fixed one: the machine's drift over the round cancels
        paired = [s for t in tuned for s in ((f"fixed before {t[0]}", True, False), t)]
        for label, rows in _e2e_child(ROOT, True, log, tmp, paired, reps=1).items():
            runs.setdefault(label, []).extend(rows)
    pin_rate = float(np.median(pin_rates))
    chosen = runs[settings[0][0]][0]["filter"] or {}
    print(f"  the tuned filter: {chosen.get('window_s', float('nan')):.2f} s, order {chosen.get('order')} "
          f"({2 * round(chosen.get('window_s', 0) * 500) + 1} taps)")
    rates = {label: N / float(np.median([r["wall"] for r in rows])) for label, rows in runs.items()}
    for label, _, _ in settings:
        r = rates[label]
        print(f"  {label:<36} {r / 1e6:5.2f} M samples/s, {r / pin_rate:5.1f}x the Pinocchio per-sample loop "
              f"({pin_rate / 1e6:.3f} M samples/s, this process, median of its rounds)")
    each = [f"{f['wall'] / d['wall']:.0%}" for d, f in zip(runs[settings[0][0]], runs[settings[1][0]], strict=True)]
    print(f"  the default runs at {rates[settings[0][0]] / rates[settings[1][0]]:.0%} of the fixed filter's rate "
          f"(round by round {', '.join(each)}), "
          f"{rates[settings[0][0]] / rates[settings[2][0]]:.2f}x the rate with its long windows by FFT blocks, "
          f"{rates[settings[0][0]] / rates[settings[3][0]]:.2f}x summed directly")
    from ftcollide.stages.fftfir import method
    from ftcollide.stages.options import DerivativeOptions

    print("  the defaults with each filter a tuning picks (its window and order given; the tuning's own cost is in "
          "the first row), each against the fixed filter run just before it in the same round:")
    print("    filter             taps  summed   M samples/s   x Pinocchio   of the fixed filter: median (rounds)")
    for label, (w, p), _ in tuned:
        rows, base = runs[label], runs[f"fixed before {label}"]
        W = 2 * DerivativeOptions(w, p).half_width(1e-3) + 1
        ratios = [f["wall"] / d["wall"] for d, f in zip(rows, base, strict=True)]
        each = ", ".join(f"{r:.0%}" for r in ratios)
        print(f"    {label:<18} {W:5d}  {method(W, p):<7} {rates[label] / 1e6:9.2f}   {rates[label] / pin_rate:9.1f}x"
              f"     {float(np.median(ratios)):.0%} ({each})")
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
