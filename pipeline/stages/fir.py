"""Two FIR filters over the same rows in one pass: the Savitzky–Golay derivatives' inner loop.

Each output is ``Σ_j c[j] · x[i − pos + j]``, summed in the order of ``j`` with
fused multiply-adds, so its bits depend on the weights and the samples alone:
never on where a piece of the log starts, on how many outputs a piece has or
on which lane of a vector computed it. That is what makes compensation
bit-identical for any chunking (tested).

The loop is written in LLVM IR (`_fir_tile`) because neither numba nor LLVM
vectorizes it by themselves without reordering the sums: a tile of 32
consecutive outputs is held in vector registers (four vectors of eight per
filter), and each weight is one unaligned load of 32 samples and eight fused
multiply-adds. On a core without AVX-512, LLVM splits the vectors into the
ones it has; each lane still computes exactly the scalar fused multiply-add.
"""

from __future__ import annotations

from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from ..fused import fma, splat, vector_fma

LANES = 8  # doubles per vector
VECTORS = 4  # vectors per filter in a tile: eight independent chains hide the multiply-add's latency
TILE = LANES * VECTORS  # consecutive outputs computed together


@intrinsic
def _fir_tile(typingctx, row, base, c1, c2, out1, out2, at):
    """``out1[at + l] = Σ_j c1[j] x[base + l + j]`` (and ``out2`` with ``c2``) for the `TILE` lanes l."""
    if any(not isinstance(a, types.Array) or a.ndim != 1 or a.layout != "C" or a.dtype != types.float64
           for a in (row, c1, c2, out1, out2)):
        return None  # the pointer arithmetic below assumes contiguous float64 rows
    sig = types.void(row, base, c1, c2, out1, out2, at)

    def codegen(context, builder, signature, args):
        row_v, base_v, c1_v, c2_v, o1_v, o2_v, at_v = args
        tys = signature.args
        arrays = [context.make_array(tys[k])(context, builder, v) for k, v in ((0, row_v), (2, c1_v), (3, c2_v),
                                                                             (4, o1_v), (5, o2_v))]
        prow, pc1, pc2, po1, po2 = (a.data for a in arrays)
        width = builder.extract_value(arrays[1].shape, 0)
        i64 = ir.IntType(64)
        vec = ir.VectorType(ir.DoubleType(), LANES)
        vfma = vector_fma(builder.module, vec)
        zero = ir.Constant(vec, [0.0] * LANES)

        entry = builder.basic_block
        loop = builder.append_basic_block("fir.loop")
        done = builder.append_basic_block("fir.done")
        builder.cbranch(builder.icmp_signed(">", width, ir.Constant(i64, 0)), loop, done)

        builder.position_at_end(loop)
        j = builder.phi(i64)
        acc = [builder.phi(vec) for _ in range(2 * VECTORS)]
        j.add_incoming(ir.Constant(i64, 0), entry)
        for a in acc:
            a.add_incoming(zero, entry)
        w1 = splat(builder, builder.load(builder.gep(pc1, [j])), vec)
        w2 = splat(builder, builder.load(builder.gep(pc2, [j])), vec)
        start = builder.add(base_v, j)
        new = [None] * (2 * VECTORS)
        for v in range(VECTORS):
            p = builder.gep(prow, [builder.add(start, ir.Constant(i64, v * LANES))])
            x = builder.load(builder.bitcast(p, vec.as_pointer()), align=8)
            new[v] = builder.call(vfma, [w1, x, acc[v]])
            new[VECTORS + v] = builder.call(vfma, [w2, x, acc[VECTORS + v]])
        j_next = builder.add(j, ir.Constant(i64, 1))
        body_end = builder.basic_block
        j.add_incoming(j_next, body_end)
        for a, n in zip(acc, new, strict=True):
            a.add_incoming(n, body_end)
        builder.cbranch(builder.icmp_signed("<", j_next, width), loop, done)

        builder.position_at_end(done)
        final = [builder.phi(vec) for _ in range(2 * VECTORS)]
        for f, n in zip(final, new, strict=True):
            f.add_incoming(zero, entry)
            f.add_incoming(n, body_end)
        for v in range(VECTORS):
            for k, out in ((v, po1), (VECTORS + v, po2)):
                p = builder.gep(out, [builder.add(at_v, ir.Constant(i64, v * LANES))])
                builder.store(final[k], builder.bitcast(p, vec.as_pointer()), align=8)
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True, nogil=True)
def correlate_two(q, c1, c2, pos, d1, d2):  # pragma: no cover - compiled
    """Both filters over each contiguous row of ``q`` (n, N), where the window is whole.

    ``d1[k, i] = Σ_j c1[j] q[k, i − pos + j]`` for ``pos ≤ i < N − (W − 1 − pos)``
    (``d2`` likewise with ``c2``); other columns are left as they are.
    """
    W = c1.shape[0]
    n, N = q.shape
    first = pos
    stop = N - (W - 1 - pos)
    count = stop - first
    for k in range(n):
        row = q[k]
        o1 = d1[k]
        o2 = d2[k]
        if count >= TILE:
            i = first
            while i < stop:
                # the last tile ends at the last output, overlapping the one before: recomputed values are
                # the same bits, and no output is computed another way
                at = min(i, stop - TILE)
                _fir_tile(row, at - pos, c1, c2, o1, o2, at)
                i = at + TILE
        else:
            for i in range(first, stop):
                a = 0.0
                b = 0.0
                for j in range(W):
                    v = row[i - pos + j]
                    a = fma(c1[j], v, a)
                    b = fma(c2[j], v, b)
                o1[i] = a
                o2[i] = b
