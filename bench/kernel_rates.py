"""The base wrench kernel's rate on one core, against numpy, Pinocchio's Python loop and its C++ batch; flops and
memory traffic.

A section of `make bench` (bench/run.py).
"""

from __future__ import annotations

import numpy as np
from common import ROOT, _clock_ghz, _vector_lanes, best_rate, pinocchio_loop_rate, states

from ftcollide.robot import kernels
from ftcollide.robot.dynamics import base_wrench_parts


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
