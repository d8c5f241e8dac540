"""The FFT blocks of the derivative filter compiled: a radix-4 transform over vectors of eight rows, a whole
piece of the log in one call that holds no lock.

`ftcollide.stages.fftfir` sums a long window of high order by FFT in blocks
fixed on the log's sample index. With numpy's (or scipy's) transforms each
block is half a dozen calls, and each call gives the interpreter's lock back
and takes it again: beside the reader's, the writer's and the main thread's
Python, a block waited for the lock more than it computed (beside a thread
looping in Python, numpy's blocks ran at 0.1–0.2 M samples/s, these at
9–16; `make bench`, "The derivative filter's ways"). Here a piece's blocks
are one compiled call without the lock, as every other sum of the filter.

Layout: the rows (joints) are the lanes of a vector of eight doubles, so each
butterfly works on eight rows at once with no shuffles; real and imaginary
parts are separate arrays, a point's eight lanes contiguous. The transform is
Stockham's (no bit reversal: each pass reads one buffer and writes the other),
radix 4 with one radix-2 pass where the length is an odd power of two. A
block of ``L`` real samples goes as ``L/2`` complex ones (even samples real,
odd imaginary), is split into the real transform's two halves
(`_spectrum`), multiplied by both derivatives' kernels at once (``K₁ + i·s·K₂``:
the inverse's real part is the first derivative, its imaginary part ``s``
times the second, ``s`` a power of two that brings the second's weights to
the first's size, `balance`) and transformed back at length ``L``. The
samples go into the lanes, and the outputs out of them, eight by eight as
transposes in vector registers (`_gather`, `_scatter`). Every operation is the same
whatever piece of the log the block is computed in: the same bits for any
chunking (tested), no fused multiply-adds (none is asked for, so none is
made), rounding as numpy's transform's (tested against a long-double sum).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from ..base.fused import splat

LANES = 8  # rows a vector holds
I64 = ir.IntType(64)


def _vector() -> ir.VectorType:
    return ir.VectorType(ir.DoubleType(), LANES)


def _load(builder: ir.IRBuilder, pointer, at):
    return builder.load(builder.bitcast(builder.gep(pointer, [at]), _vector().as_pointer()), align=8)


def _store(builder: ir.IRBuilder, pointer, at, value) -> None:
    builder.store(value, builder.bitcast(builder.gep(pointer, [at]), _vector().as_pointer()), align=8)


def _times(builder: ir.IRBuilder, xr, xi, wr, wi):
    """``(xr + i·xi)·(wr + i·wi)``, each product rounded, then the sum."""
    return (builder.fsub(builder.fmul(wr, xr), builder.fmul(wi, xi)),
            builder.fadd(builder.fmul(wr, xi), builder.fmul(wi, xr)))


def _data(context, builder, signature, args, which):
    return [context.make_array(signature.args[k])(context, builder, args[k]).data for k in which]


def _twiddle(builder: ir.IRBuilder, table, at, inverse):
    """Entry ``at`` of an interleaved table of ``exp(−2πi·k/n)`` in every lane, conjugated for the inverse."""
    index = builder.mul(at, ir.Constant(I64, 2))
    wr = builder.load(builder.gep(table, [index]))
    wi = builder.load(builder.gep(table, [builder.add(index, ir.Constant(I64, 1))]))
    wi = builder.select(inverse, builder.fneg(wi), wi)
    return splat(builder, wr, _vector()), splat(builder, wi, _vector())


@intrinsic
def _radix4(typingctx, ar, ai, br, bi, p, s, q, t, table, at, inverse):
    """One radix-4 butterfly of Stockham's decimation in frequency: inputs at ``p + {0, 1, 2, 3}·s`` of ``a``,
    outputs at ``q + {0, 1, 2, 3}·t`` of ``b``, twiddles ``table[at·{1, 2, 3}]``."""
    sig = types.void(ar, ai, br, bi, p, s, q, t, table, at, inverse)

    def codegen(context, builder, signature, args):
        b = builder
        par, pai, pbr, pbi, ptw = _data(context, b, signature, args, (0, 1, 2, 3, 8))
        p0, s1, q0, t1, at, inverse = args[4], args[5], args[6], args[7], args[9], args[10]
        ins = [b.add(p0, b.mul(s1, ir.Constant(I64, k))) for k in range(4)]
        xr = [_load(b, par, i) for i in ins]
        xi = [_load(b, pai, i) for i in ins]
        w = [_twiddle(b, ptw, b.mul(at, ir.Constant(I64, k)), inverse) for k in (1, 2, 3)]
        apc = b.fadd(xr[0], xr[2]), b.fadd(xi[0], xi[2])
        amc = b.fsub(xr[0], xr[2]), b.fsub(xi[0], xi[2])
        bpd = b.fadd(xr[1], xr[3]), b.fadd(xi[1], xi[3])
        bmd = b.fsub(xr[1], xr[3]), b.fsub(xi[1], xi[3])
        # ∓i·(b − d): −i forward, +i inverse
        jr = b.select(inverse, b.fneg(bmd[1]), bmd[1])
        ji = b.select(inverse, bmd[0], b.fneg(bmd[0]))
        outs = [b.add(q0, b.mul(t1, ir.Constant(I64, k))) for k in range(4)]
        _store(b, pbr, outs[0], b.fadd(apc[0], bpd[0]))
        _store(b, pbi, outs[0], b.fadd(apc[1], bpd[1]))
        ys = (_times(b, b.fadd(amc[0], jr), b.fadd(amc[1], ji), *w[0]),
              _times(b, b.fsub(apc[0], bpd[0]), b.fsub(apc[1], bpd[1]), *w[1]),
              _times(b, b.fsub(amc[0], jr), b.fsub(amc[1], ji), *w[2]))
        for o, (yr, yi) in zip(outs[1:], ys, strict=True):
            _store(b, pbr, o, yr)
            _store(b, pbi, o, yi)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _radix2(typingctx, ar, ai, br, bi, p, s, q, t, table, at, inverse):
    """One radix-2 butterfly: inputs at ``p``, ``p + s``; outputs at ``q``, ``q + t``; twiddle ``table[at]``."""
    sig = types.void(ar, ai, br, bi, p, s, q, t, table, at, inverse)

    def codegen(context, builder, signature, args):
        b = builder
        par, pai, pbr, pbi, ptw = _data(context, b, signature, args, (0, 1, 2, 3, 8))
        p0, s1, q0, t1, at, inverse = args[4], args[5], args[6], args[7], args[9], args[10]
        p1 = b.add(p0, s1)
        c0r, c0i, c1r, c1i = _load(b, par, p0), _load(b, pai, p0), _load(b, par, p1), _load(b, pai, p1)
        wr, wi = _twiddle(b, ptw, at, inverse)
        _store(b, pbr, q0, b.fadd(c0r, c1r))
        _store(b, pbi, q0, b.fadd(c0i, c1i))
        yr, yi = _times(b, b.fsub(c0r, c1r), b.fsub(c0i, c1i), wr, wi)
        q1 = b.add(q0, t1)
        _store(b, pbr, q1, yr)
        _store(b, pbi, q1, yi)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _spectrum(typingctx, zr, zi, yr, yi, k, h, table, kernel):
    """From the half-length transform ``Z`` of a block (even samples real, odd imaginary), the real transform's
    points ``k`` and ``k + h`` times the kernels: with ``A = Z[k]``, ``B = conj(Z[(h − k) mod h])`` and ``w =
    table[k]`` (``exp(−2πi·k/2h)``), ``X = (A + B) ± w·(−i)·(A − B)`` (twice the transform: the kernels hold the
    half), and ``Y[k] = X[k]·kernel[k]``, ``Y[k + h] = X[k + h]·kernel[k + h]``."""
    sig = types.void(zr, zi, yr, yi, k, h, table, kernel)

    def codegen(context, builder, signature, args):
        b = builder
        pzr, pzi, pyr, pyi, ptw, pk = _data(context, b, signature, args, (0, 1, 2, 3, 6, 7))
        k, h = args[4], args[5]
        lanes = ir.Constant(I64, LANES)
        mirror = b.select(b.icmp_signed("==", k, ir.Constant(I64, 0)), k, b.sub(h, k))
        ar, ai = _load(b, pzr, b.mul(k, lanes)), _load(b, pzi, b.mul(k, lanes))
        br, bi = _load(b, pzr, b.mul(mirror, lanes)), b.fneg(_load(b, pzi, b.mul(mirror, lanes)))
        er, ei = b.fadd(ar, br), b.fadd(ai, bi)
        dr, di = b.fsub(ar, br), b.fsub(ai, bi)
        wr, wi = _twiddle(b, ptw, k, ir.Constant(ir.IntType(1), 0))
        tr, ti = _times(b, di, b.fneg(dr), wr, wi)  # w·(−i)·(A − B)
        vec = _vector()
        for at, (xr, xi) in ((k, (b.fadd(er, tr), b.fadd(ei, ti))), (b.add(k, h), (b.fsub(er, tr), b.fsub(ei, ti)))):
            index = b.mul(at, ir.Constant(I64, 2))
            kr = splat(b, b.load(b.gep(pk, [index])), vec)
            ki = splat(b, b.load(b.gep(pk, [b.add(index, ir.Constant(I64, 1))])), vec)
            yr, yi = _times(b, xr, xi, kr, ki)
            _store(b, pyr, b.mul(at, lanes), yr)
            _store(b, pyi, b.mul(at, lanes), yi)
        return context.get_dummy_value()

    return sig, codegen


def _transpose(builder: ir.IRBuilder, rows: list) -> list:
    """Eight vectors of eight lanes transposed: lane ``c`` of vector ``r`` becomes lane ``r`` of vector ``c``
    (three rounds of shuffles)."""
    i32 = ir.IntType(32)

    def shuffle(a, b, mask):
        return builder.shuffle_vector(a, b, ir.Constant(ir.VectorType(i32, LANES), mask))

    a = [None] * LANES
    for i in range(4):
        a[2 * i] = shuffle(rows[2 * i], rows[2 * i + 1], [0, 8, 2, 10, 4, 12, 6, 14])
        a[2 * i + 1] = shuffle(rows[2 * i], rows[2 * i + 1], [1, 9, 3, 11, 5, 13, 7, 15])
    b = [None] * LANES
    for j in (0, 1, 4, 5):
        b[j] = shuffle(a[j], a[j + 2], [0, 1, 8, 9, 4, 5, 12, 13])
        b[j + 2] = shuffle(a[j], a[j + 2], [2, 3, 10, 11, 6, 7, 14, 15])
    c = [None] * LANES
    for j in range(4):
        c[j] = shuffle(b[j], b[j + 4], [0, 1, 2, 3, 8, 9, 10, 11])
        c[j + 4] = shuffle(b[j], b[j + 4], [4, 5, 6, 7, 12, 13, 14, 15])
    return c


def _matrix(context, builder, signature, args, k):
    """The data pointer and the row length of argument ``k``, a C-contiguous 2-D array."""
    array = context.make_array(signature.args[k])(context, builder, args[k])
    return array.data, builder.extract_value(array.shape, 1)


def _c_matrix(a) -> bool:
    return isinstance(a, types.Array) and a.ndim == 2 and a.layout == "C" and a.dtype == types.float64


@intrinsic
def _gather(typingctx, q, g, rows, col, ref, zr, zi, at):
    """Eight points of a block from rows ``g … g + rows − 1`` of ``q``: point ``j`` holds each row's samples
    ``col + 2j`` (real) and ``col + 2j + 1`` (imaginary) less the row's ``ref``, at ``zr[at + 8j …]``, zero in
    the lanes of no row."""
    if not _c_matrix(q):
        return None
    sig = types.void(q, g, rows, col, ref, zr, zi, at)

    def codegen(context, builder, signature, args):
        b = builder
        pq, width = _matrix(context, b, signature, args, 0)
        pref, pzr, pzi = _data(context, b, signature, args, (4, 5, 6))
        g, rows, col, at = args[1], args[2], args[3], args[7]
        vec = _vector()
        i32 = ir.IntType(32)
        evens, odds = [], []
        for r in range(LANES):
            slot_e = b.alloca(vec)
            slot_o = b.alloca(vec)
            zero = ir.Constant(vec, [0.0] * LANES)
            b.store(zero, slot_e)
            b.store(zero, slot_o)
            with b.if_then(b.icmp_signed("<", ir.Constant(I64, r), rows)):
                start = b.add(b.mul(b.add(g, ir.Constant(I64, r)), width), col)
                v0 = _load(b, pq, start)
                v1 = _load(b, pq, b.add(start, ir.Constant(I64, LANES)))
                base = splat(b, b.load(b.gep(pref, [ir.Constant(I64, r)])), vec)
                even = b.shuffle_vector(v0, v1, ir.Constant(ir.VectorType(i32, LANES), list(range(0, 16, 2))))
                odd = b.shuffle_vector(v0, v1, ir.Constant(ir.VectorType(i32, LANES), list(range(1, 16, 2))))
                b.store(b.fsub(even, base), slot_e)
                b.store(b.fsub(odd, base), slot_o)
            evens.append(b.load(slot_e))
            odds.append(b.load(slot_o))
        for j, (er, oi) in enumerate(zip(_transpose(b, evens), _transpose(b, odds), strict=True)):
            place = b.add(at, ir.Constant(I64, j * LANES))
            _store(b, pzr, place, er)
            _store(b, pzi, place, oi)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _scatter(typingctx, yr, yi, at, d1, d2, g, rows, i0, unscale):
    """Eight outputs from the inverse transform's points ``at``, ``at + 8`` … (lane ``r``: row ``g + r``) to
    ``d1[g + r, i0 … i0 + 7]`` (real parts) and ``d2`` (imaginary parts times ``unscale``), rows below
    ``rows`` only."""
    if not (_c_matrix(d1) and _c_matrix(d2)):
        return None
    sig = types.void(yr, yi, at, d1, d2, g, rows, i0, unscale)

    def codegen(context, builder, signature, args):
        b = builder
        pyr, pyi = _data(context, b, signature, args, (0, 1))
        p1, width = _matrix(context, b, signature, args, 3)
        p2, _ = _matrix(context, b, signature, args, 4)
        at, g, rows, i0 = args[2], args[5], args[6], args[7]
        vec = _vector()
        scale = splat(b, args[8], vec)
        real = _transpose(b, [_load(b, pyr, b.add(at, ir.Constant(I64, j * LANES))) for j in range(LANES)])
        imag = _transpose(b, [_load(b, pyi, b.add(at, ir.Constant(I64, j * LANES))) for j in range(LANES)])
        for r in range(LANES):
            with b.if_then(b.icmp_signed("<", ir.Constant(I64, r), rows)):
                place = b.add(b.mul(b.add(g, ir.Constant(I64, r)), width), i0)
                _store(b, p1, place, real[r])
                _store(b, p2, place, b.fmul(imag[r], scale))
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True, nogil=True)
def _transform(ar, ai, br, bi, table, n, inverse):  # pragma: no cover - compiled
    """The transform of length ``n`` (a power of two) of ``a`` (``n`` points of `LANES` lanes), unnormalized,
    ``b`` its scratch; ``table`` holds ``exp(−2πi·k/n)`` for ``k < n``, interleaved. True where the result
    ended in ``b``."""
    span = n
    m = 1
    flip = False
    while span > 1:
        if flip:
            sr, si, dr, di = br, bi, ar, ai
        else:
            sr, si, dr, di = ar, ai, br, bi
        radix = 4 if span % 4 == 0 else 2  # one radix-2 pass where the length is an odd power of two
        span //= radix
        for j in range(span):
            for k in range(m):
                p, s, q, t = (k + j * m) * LANES, span * m * LANES, (k + radix * j * m) * LANES, m * LANES
                if radix == 4:
                    _radix4(sr, si, dr, di, p, s, q, t, table, j * m, inverse)
                else:
                    _radix2(sr, si, dr, di, p, s, q, t, table, j * m, inverse)
        m *= radix
        flip = not flip
    return flip


@lru_cache(maxsize=16)
def twiddles(n: int) -> np.ndarray:
    """``exp(−2πi·k/n)`` for ``k < n``, real and imaginary parts interleaved."""
    w = np.exp(-2j * np.pi * np.arange(n) / n)
    table = np.ascontiguousarray(np.stack([w.real, w.imag], axis=1).ravel())
    table.setflags(write=False)
    return table


def balance(c1: np.ndarray, c2: np.ndarray) -> float:
    """The power of two that brings the second window's weights to the first's size: in one transform for
    both, each part's rounding reaches the other, and the second derivative's weights are ~1/(window) times
    the first's (measured: unbalanced, a causal order-7 velocity rounded 18 times the direct sum's)."""
    n1, n2 = float(np.linalg.norm(c1)), float(np.linalg.norm(c2))
    return 1.0 if n1 == 0.0 or n2 == 0.0 else float(2.0 ** round(np.log2(n1 / n2)))


@lru_cache(maxsize=64)
def kernel_spectrum(c1: bytes, c2: bytes, L: int) -> tuple[np.ndarray, float]:
    """``(K₁ + i·s·K₂) / (2L)`` over the ``L`` points, interleaved (``s``: `balance`), and ``1/s``: the
    transforms of both windows' weights, reversed (a correlation), the inverse's normalization and the half of
    `_spectrum` folded in."""
    w1, w2 = np.frombuffer(c1), np.frombuffer(c2)
    scale = balance(w1, w2)
    k1 = np.fft.fft(w1[::-1], L)
    k2 = np.fft.fft(w2[::-1] * scale, L)
    both = (k1 + 1j * k2) / (2 * L)
    table = np.ascontiguousarray(np.stack([both.real, both.imag], axis=1).ravel())
    table.setflags(write=False)
    return table, 1.0 / scale


@njit(cache=True, nogil=True)
def correlate_blocks(q, kernel, unscale, half_table, table, W, pos, L, origin, k_lo, k_hi, first, stop, d1,
                     d2):  # pragma: no cover - compiled
    """Both derivatives of the rows of ``q`` (n, N; column 0 the log's sample ``origin``) for ``first ≤ i <
    stop`` from the blocks ``k_lo … k_hi`` of ``B = L − W + 1`` outputs (block ``k``: the log's outputs
    ``k·B …``), each block shifted by its first sample: ``d1[r, i] = Σ_j c1[j] q[r, i − pos + j]`` (``d2`` with
    ``c2``) where ``kernel`` and ``unscale`` are `kernel_spectrum`'s, ``half_table`` `twiddles`
    (L/2) and ``table`` `twiddles` (L).
    """
    n = q.shape[0]
    h = L // 2
    B = L - W + 1
    zr = np.zeros(h * LANES)
    zi = np.zeros(h * LANES)
    sr = np.zeros(h * LANES)
    si = np.zeros(h * LANES)
    yr = np.zeros(L * LANES)
    yi = np.zeros(L * LANES)
    wr = np.zeros(L * LANES)
    wi = np.zeros(L * LANES)
    ref = np.zeros(LANES)
    for g in range(0, n, LANES):
        rows = min(LANES, n - g)
        for k in range(k_lo, k_hi + 1):
            s = k * B - origin  # the block's first output
            a = max(s, first)
            e = min(s + B, stop)
            if e <= a:
                continue
            start = s - pos  # its first sample
            for r in range(LANES):
                ref[r] = q[g + r, start] if r < rows else 0.0
            for t in range(0, h, LANES):  # the block is a whole number of eight points
                _gather(q, g, rows, start + 2 * t, ref, zr, zi, t * LANES)
            if _transform(zr, zi, sr, si, half_table, h, False):
                for t in range(h):
                    _spectrum(sr, si, yr, yi, t, h, table, kernel)
            else:
                for t in range(h):
                    _spectrum(zr, zi, yr, yi, t, h, table, kernel)
            if _transform(yr, yi, wr, wi, table, L, True):
                outr, outi = wr, wi
            else:
                outr, outi = yr, yi
            i = a
            while i + LANES <= e:  # eight outputs at a time, the rest one by one
                _scatter(outr, outi, (W - 1 + i - s) * LANES, d1, d2, g, rows, i, unscale)
                i += LANES
            for r in range(rows):
                for j in range(i, e):
                    at = (W - 1 + j - s) * LANES + r
                    d1[g + r, j] = outr[at]
                    d2[g + r, j] = outi[at] * unscale  # a power of two: exact
