"""Fused multiply-adds for compiled code whose bits must not depend on how it was compiled.

LLVM fuses ``a * b + c`` into one instruction only where it is allowed to
(numba's ``fastmath`` "contract") and then only where its optimizer sees
fit, which differs between a process that compiles a function and one that
loads it from the cache. Calling ``llvm.fma`` says it: rounded once, in
every process, on every lane of a vector (where the core has no FMA unit,
LLVM calls the library's, which rounds the same). The loop vectorizer turns
the scalar call into the vector one.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic


@intrinsic
def fma(typingctx, a, b, c):
    """``a · b + c`` rounded once: LLVM's ``llvm.fma``, never left to the compiler to fuse or not."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


def splat(builder: ir.IRBuilder, value, vec: ir.VectorType):
    """``value`` in every lane of a vector."""
    i32 = ir.IntType(32)
    one = builder.insert_element(ir.Constant(vec, ir.Undefined), value, ir.Constant(i32, 0))
    lanes = ir.Constant(ir.VectorType(i32, vec.count), [0] * vec.count)
    return builder.shuffle_vector(one, ir.Constant(vec, ir.Undefined), lanes)


def vector_fma(module: ir.Module, vec: ir.VectorType) -> ir.Function:
    """LLVM's ``llvm.fma`` on vectors: each lane rounded once, as the scalar one."""
    name = f"llvm.fma.v{vec.count}f64"
    if name in module.globals:
        return module.globals[name]
    return ir.Function(module, ir.FunctionType(vec, [vec, vec, vec]), name)


@intrinsic
def prefer_wide_vectors(typingctx):
    """Ask LLVM to vectorize the calling function with the widest vectors the core has (512 bits with AVX-512).

    LLVM's default for Intel's server cores is 256 bits, against the clock drop
    that 512-bit code once cost on them; for the base-wrench kernel the wide
    vectors are faster on the cores measured (`make bench`), and lanes are
    independent, so the bits are the same at any width. Called as the first
    statement of a compiled function; does nothing at run time.
    """
    sig = types.void()

    def codegen(context, builder, signature, args):
        # a string attribute, which llvmlite's checked set does not list: added to the set itself (an
        # llvmlite whose attributes are no set keeps LLVM's default width: slower, the same bits)
        try:
            set.add(builder.function.attributes, '"prefer-vector-width"="512"')
        except TypeError:
            pass
        return context.get_dummy_value()

    return sig, codegen
