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

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from ..base.fused import fma, splat, vector_fma

LANES = 8  # doubles per vector
VECTORS = 4  # vectors per filter in a tile: eight independent chains hide the multiply-add's latency
TILE = LANES * VECTORS  # consecutive outputs computed together


def _contiguous(*arrays) -> bool:
    return all(isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C" and a.dtype == types.float64
               for a in arrays)


def _emit_fir(builder: ir.IRBuilder, x, weights: list, width, bases: list, stride: int, offsets=None) -> list:
    """The tap loop: vector ``v`` of each filter ``c`` of ``weights`` sums ``c[j] · x[bases[v] + j · stride …
    + LANES]`` over j (``x[bases[v] + offsets[j] …]`` where ``offsets`` points to the taps' offsets).

    Returns the ``len(weights) · len(bases)`` sums, filter by filter, each a vector of LANES.
    """
    i64 = ir.IntType(64)
    vec = ir.VectorType(ir.DoubleType(), LANES)
    vfma = vector_fma(builder.module, vec)
    zero = ir.Constant(vec, [0.0] * LANES)
    count = len(bases)
    sums = len(weights) * count

    entry = builder.basic_block
    loop = builder.append_basic_block("fir.loop")
    done = builder.append_basic_block("fir.done")
    builder.cbranch(builder.icmp_signed(">", width, ir.Constant(i64, 0)), loop, done)

    builder.position_at_end(loop)
    j = builder.phi(i64)
    acc = [builder.phi(vec) for _ in range(sums)]
    j.add_incoming(ir.Constant(i64, 0), entry)
    for a in acc:
        a.add_incoming(zero, entry)
    w = [splat(builder, builder.load(builder.gep(c, [j])), vec) for c in weights]
    step = builder.mul(j, ir.Constant(i64, stride)) if offsets is None else builder.load(builder.gep(offsets, [j]))
    new = [None] * sums
    for v, base in enumerate(bases):
        p = builder.gep(x, [builder.add(base, step)])
        xv = builder.load(builder.bitcast(p, vec.as_pointer()), align=8)
        for f, wf in enumerate(w):
            new[f * count + v] = builder.call(vfma, [wf, xv, acc[f * count + v]])
    j_next = builder.add(j, ir.Constant(i64, 1))
    body_end = builder.basic_block
    j.add_incoming(j_next, body_end)
    for a, n in zip(acc, new, strict=True):
        a.add_incoming(n, body_end)
    builder.cbranch(builder.icmp_signed("<", j_next, width), loop, done)

    builder.position_at_end(done)
    final = [builder.phi(vec) for _ in range(sums)]
    for f, n in zip(final, new, strict=True):
        f.add_incoming(zero, entry)
        f.add_incoming(n, body_end)
    return final


def _store(builder: ir.IRBuilder, out, at, value) -> None:
    p = builder.gep(out, [at])
    builder.store(value, builder.bitcast(p, ir.VectorType(ir.DoubleType(), LANES).as_pointer()), align=8)


def _pointers(context, builder, signature, args, which):
    return [context.make_array(signature.args[k])(context, builder, args[k]).data for k in which]


def _tile_codegen(x: int, weights: tuple, outs: tuple, base: int, at: int, offsets: int | None = None):
    """The code of a tile: `TILE` consecutive outputs of each filter (the arguments ``weights``) over the row
    (argument ``x``) from ``base``, stored at ``at`` in the arguments ``outs``; the taps at the offsets in
    argument ``offsets``, else consecutive."""
    def codegen(context, builder, signature, args):
        px, = _pointers(context, builder, signature, args, (x,))
        pw = _pointers(context, builder, signature, args, weights)
        po = _pointers(context, builder, signature, args, outs)
        poff = None if offsets is None else _pointers(context, builder, signature, args, (offsets,))[0]
        width = builder.extract_value(context.make_array(signature.args[weights[0]])(context, builder,
                                                                                      args[weights[0]]).shape, 0)
        i64 = ir.IntType(64)
        bases = [builder.add(args[base], ir.Constant(i64, v * LANES)) for v in range(VECTORS)]
        final = _emit_fir(builder, px, pw, width, bases, 1, poff)
        for f, out in enumerate(po):
            for v in range(VECTORS):
                _store(builder, out, builder.add(args[at], ir.Constant(i64, v * LANES)), final[f * VECTORS + v])
        return context.get_dummy_value()

    return codegen


@intrinsic
def _fir_tile(typingctx, row, base, c1, c2, out1, out2, at):
    """``out1[at + l] = Σ_j c1[j] x[base + l + j]`` (and ``out2`` with ``c2``) for the `TILE` lanes l."""
    if not _contiguous(row, c1, c2, out1, out2):
        return None  # the pointer arithmetic below assumes contiguous float64 rows
    return types.void(row, base, c1, c2, out1, out2, at), _tile_codegen(0, (2, 3), (4, 5), 1, 6)


@intrinsic
def _fir_tile_one(typingctx, row, base, c, out, at):
    """`_fir_tile` with one filter: ``out[at + l] = Σ_j c[j] x[base + l + j]`` (an odd moment filter left over)."""
    if not _contiguous(row, c, out):
        return None
    return types.void(row, base, c, out, at), _tile_codegen(0, (2,), (3,), 1, 4)


@intrinsic
def _sparse_tile(typingctx, row, base, offsets, c1, c2, out1, out2, at):
    """``out1[at + l] = Σ_t c1[t] x[base + l + offsets[t]]`` (and ``out2`` with ``c2``) for the `TILE` lanes l:
    `_fir_tile` with taps at any offsets (the second pass of `correlate_split`)."""
    if not _contiguous(row, c1, c2, out1, out2) or not (isinstance(offsets, types.Array) and offsets.ndim == 1
                                                        and offsets.layout == "C" and offsets.dtype == types.int64):
        return None
    return types.void(row, base, offsets, c1, c2, out1, out2, at), _tile_codegen(0, (3, 4), (5, 6), 1, 7, 2)


@intrinsic
def _fir_points(typingctx, x, b0, b1, b2, b3, c1, c2, out1, out2, at):
    """Four samples of sample-major rows of `LANES` channels (``x[s · LANES + channel]``) at once:
    ``out1[(at + v) · LANES + channel] = Σ_j c1[j] x[b_v + j · LANES + channel]`` (``out2`` with ``c2``)."""
    if not _contiguous(x, c1, c2, out1, out2):
        return None
    sig = types.void(x, b0, b1, b2, b3, c1, c2, out1, out2, at)

    def codegen(context, builder, signature, args):
        px, pc1, pc2, po1, po2 = _pointers(context, builder, signature, args, (0, 5, 6, 7, 8))
        width = builder.extract_value(context.make_array(signature.args[5])(context, builder, args[5]).shape, 0)
        final = _emit_fir(builder, px, [pc1, pc2], width, list(args[1:5]), LANES)
        i64 = ir.IntType(64)
        for v in range(4):
            place = builder.mul(builder.add(args[9], ir.Constant(i64, v)), ir.Constant(i64, LANES))
            _store(builder, po1, place, final[v])
            _store(builder, po2, place, final[4 + v])
        return context.get_dummy_value()

    return sig, codegen


def sample_major(q: np.ndarray) -> np.ndarray:
    """(n, N) rows as `correlate_at` reads them: ``(groups, N · LANES)``, a sample of `LANES` joints after another."""
    n, N = q.shape
    groups = -(-n // LANES)
    x = np.zeros((groups, N, LANES))
    for g in range(groups):
        part = q[g * LANES:(g + 1) * LANES]
        x[g, :, :part.shape[0]] = part.T
    return x.reshape(groups, N * LANES)


@njit(cache=True, nogil=True)
def correlate_at(x, n, c1, c2, pos, points, d1, d2):  # pragma: no cover - compiled
    """Both filters of ``n`` rows (given `sample_major`) at the samples ``points`` only, each with a whole
    window there: ``d1[k, m] = Σ_j c1[j] q[k, points[m] − pos + j]`` (``d2`` with ``c2``).

    One vector holds a sample of `LANES` joints, and four points go at a time.
    """
    P = points.shape[0]
    o1 = np.empty(((P + 3) // 4 * 4) * LANES)
    o2 = np.empty_like(o1)
    b = np.empty(4, np.int64)
    for g in range(x.shape[0]):
        row = x[g]
        for m in range(0, P, 4):
            for v in range(4):
                b[v] = (points[min(m + v, P - 1)] - pos) * LANES
            _fir_points(row, b[0], b[1], b[2], b[3], c1, c2, o1, o2, m)
        for m in range(P):
            for k in range(LANES):
                joint = g * LANES + k
                if joint < n:
                    d1[joint, m] = o1[m * LANES + k]
                    d2[joint, m] = o2[m * LANES + k]


@njit(cache=True, nogil=True)
def correlate_two_range(q, c1, c2, pos, d1, d2, first, stop):  # pragma: no cover - compiled
    """Both filters over each contiguous row of ``q`` (n, N) for the outputs ``first ≤ i < stop`` (within the
    whole windows): ``d1[k, i] = Σ_j c1[j] q[k, i − pos + j]`` (``d2`` likewise with ``c2``); other columns are
    left as they are. Each output has the same bits whatever the range it is computed in."""
    W = c1.shape[0]
    n = q.shape[0]
    count = stop - first
    if count <= 0:
        return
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


@njit(cache=True, nogil=True)
def weigh_windows(x, m, out, first):  # pragma: no cover - compiled
    """``out[k, first + c] = Σ_j m[c, j] · x[k, j]``, summed in the order of ``j`` with fused multiply-adds.

    The filter's value at window positions without a whole window around them
    (the ends of a log, the sides of a gap): ``x`` is the (n, W) window, ``m``
    the (positions, W) weights. Not a matrix product: BLAS splits the sum in
    ways that depend on its thread count (OpenBLAS gave other last bits with
    ``OPENBLAS_NUM_THREADS=1``, which Dask's workers set), and the bits must
    not depend on where the log is run.
    """
    n, W = x.shape
    for k in range(n):
        for c in range(m.shape[0]):
            a = 0.0
            for j in range(W):
                a = fma(m[c, j], x[k, j], a)
            out[k, first + c] = a


@njit(cache=True, nogil=True)
def _two_sums(x, start, offsets, c1, c2):  # pragma: no cover - compiled
    """``(Σ_t c1[t] x[start + offsets[t]], the same with c2)``, in the order of t with fused multiply-adds:
    one lane of `_sparse_tile` (and, with consecutive offsets, of `_fir_tile`)."""
    a = 0.0
    b = 0.0
    for t in range(offsets.shape[0]):
        v = x[start + offsets[t]]
        a = fma(c1[t], v, a)
        b = fma(c2[t], v, b)
    return a, b


@njit(cache=True, nogil=True)
def correlate_split(q, moments, offsets, w1, w2, W, pos, span, tile, d1, d2, first, stop):  # pragma: no cover
    """``d1[k, i] = Σ_j c1[j] q[k, i − pos + j]`` (``d2`` with ``c2``) for ``first ≤ i < stop``, the window
    cut into teeth (`ftcollide.stages.splitfir`): ``moments`` are the first pass's filters, ``offsets``,
    ``w1`` and ``w2`` the second pass's taps and their weights.

    The outputs go ``tile`` at a time. For each tile a buffer holds each
    moment filter over the samples the tile's windows reach (``span`` of
    them, one filter after the other), then the samples themselves (the
    tile's outputs + W − 1, for the taps left over after the teeth). Every
    sum runs over its taps in their order with fused multiply-adds, whichever
    lane, tile or piece computes it: the same bits for any chunking.
    """
    n = q.shape[0]
    nm, M = moments.shape
    count = stop - first
    if count <= 0:
        return
    taps = np.arange(M)
    z = np.zeros(nm * span + tile + W)
    for k in range(n):
        row = q[k]
        o1 = d1[k]
        o2 = d2[k]
        for i0 in range(first, stop, tile):
            cnt = min(tile, stop - i0)
            s_lo = i0 - pos
            ns = cnt + span - tile  # first-pass outputs the tile needs
            for m in range(0, nm, 2):  # two moments at a time, an odd one left on its own
                za = z[m * span:(m + 1) * span]
                pair = m + 1 < nm
                zb = z[(m + 1) * span:(m + 2) * span] if pair else za
                if ns >= TILE:
                    i = 0
                    while i < ns:
                        at = min(i, ns - TILE)
                        if pair:
                            _fir_tile(row, s_lo + at, moments[m], moments[m + 1], za, zb, at)
                        else:
                            _fir_tile_one(row, s_lo + at, moments[m], za, at)
                        i = at + TILE
                else:  # too few for a tile: the same sums, one output at a time
                    for i in range(ns):
                        za[i], zb[i] = _two_sums(row, s_lo + i, taps, moments[m], moments[m + 1 if pair else m])
            z[nm * span:nm * span + cnt + W - 1] = row[s_lo:s_lo + cnt + W - 1]
            if cnt >= TILE:
                i = 0
                while i < cnt:
                    at = min(i, cnt - TILE)
                    _sparse_tile(z, at, offsets, w1, w2, o1, o2, i0 + at)
                    i = at + TILE
            else:
                for i in range(cnt):
                    o1[i0 + i], o2[i0 + i] = _two_sums(z, i, offsets, w1, w2)
