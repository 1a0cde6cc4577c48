"""Lane vectors for numba: four float64 values, one per rotor, as one LLVM ``<4 x double>``
(methods §6.5, "Four rotors in SIMD lanes").

:data:`lanes` is a numba type whose data model is the LLVM vector type. The arithmetic
operators, :func:`fma`, ``abs``, ``math.sqrt`` (each one IEEE-754 instruction per lane), and
``math.cos``, ``math.sin``, ``math.asin``, ``math.atan2`` (the scalar libm call, once per lane:
vector libm would give other bits) are overloaded for it, with a float64 operand broadcast to
every lane. Per lane every operation is the one scalar code performs, so every lane's bits are
the scalar result's, and the branch-free helpers of :mod:`.primitives` serve lanes and scalars
alike (numba compiles them once per type).

:func:`fma` is the kernel's one fused multiply-add (``llvm.fma.f64`` on scalars,
``llvm.fma.v4f64`` on lanes). A lane division is IEEE's (``x/0`` is ``±inf`` or NaN, unchecked),
since a select may discard a lane's value (:mod:`.stages`).
"""

from __future__ import annotations

import math
import operator

from llvmlite import ir
from numba.core import types as nbt
from numba.extending import intrinsic, models, overload, register_model
from numba.np.arrayobj import make_array

__all__ = ["WIDTH", "Lanes", "lanes", "fma", "pack", "lane", "splat", "like", "load_row", "vstore", "vload",
           "where_lt", "where_gt", "where_eq", "where_ne", "any_zero"]

#: Rotors per lane vector (AVX2 ``ymm``: four doubles; eight, ``zmm``, measured slower).
WIDTH = 4
_i32 = ir.IntType(32)
_D = ir.DoubleType()
_VT = ir.VectorType(_D, WIDTH)


class Lanes(nbt.Type):
    """Four float64 lanes."""

    def __init__(self):
        super().__init__(name=f"Lanes{WIDTH}")


lanes = Lanes()


@register_model(Lanes)
class _LanesModel(models.PrimitiveModel):
    def __init__(self, dmm, fe_type):
        super().__init__(dmm, fe_type, _VT)


def _is_real(t) -> bool:
    return t == nbt.float64 or isinstance(t, nbt.Integer)


def _accepts(*tys) -> bool:
    """Some operand is lanes, the rest lanes or scalars."""
    return any(isinstance(t, Lanes) for t in tys) and all(isinstance(t, Lanes) or _is_real(t) for t in tys)


def _as_vec(context, builder, ty, v):
    """``v`` (lanes or a scalar, broadcast) as a vector value."""
    if isinstance(ty, Lanes):
        return v
    if ty != nbt.float64:
        v = context.cast(builder, v, ty, nbt.float64)
    out = ir.Constant(_VT, ir.Undefined)
    for i in range(WIDTH):
        out = builder.insert_element(out, v, ir.Constant(_i32, i))
    return out


def _intrinsic_fn(builder, name: str, ret, args):
    fn = builder.module.globals.get(name)
    if fn is None:
        fn = ir.Function(builder.module, ir.FunctionType(ret, args), name)
    return fn


# --------------------------------------------------------------------------- arithmetic


def _binary(instr: str):
    @intrinsic
    def op(typingctx, a, b):
        if not _accepts(a, b):
            return None

        def codegen(context, builder, sig, args):
            x, y = (_as_vec(context, builder, t, v) for t, v in zip(sig.args, args, strict=True))
            return getattr(builder, instr)(x, y)

        return lanes(a, b), codegen

    return op


_vadd, _vsub, _vmul, _vdiv = _binary("fadd"), _binary("fsub"), _binary("fmul"), _binary("fdiv")


def _overload_binary(op, fn):
    @overload(op)
    def ov(a, b):
        if _accepts(a, b):
            return lambda a, b: fn(a, b)


for _op, _fn in ((operator.add, _vadd), (operator.sub, _vsub), (operator.mul, _vmul),
                 (operator.truediv, _vdiv)):
    _overload_binary(_op, _fn)


@intrinsic
def _vneg(typingctx, a):
    if not isinstance(a, Lanes):
        return None

    def codegen(context, builder, sig, args):
        return builder.fneg(args[0])

    return lanes(a), codegen


@overload(operator.neg)
def _ov_neg(a):
    if isinstance(a, Lanes):
        return lambda a: _vneg(a)


@intrinsic
def fma(typingctx, a, b, c):
    """``round(a·b + c)`` with one rounding: ``llvm.fma.f64`` on three float64, else
    ``llvm.fma.v4f64`` lane by lane (scalars broadcast)."""
    if a == b == c == nbt.float64:
        def scalar(context, builder, sig, args):
            return builder.fma(*args)

        return nbt.float64(a, b, c), scalar
    if not _accepts(a, b, c):
        return None

    def codegen(context, builder, sig, args):
        x, y, z = (_as_vec(context, builder, t, v) for t, v in zip(sig.args, args, strict=True))
        return builder.call(_intrinsic_fn(builder, f"llvm.fma.v{WIDTH}f64", _VT, [_VT] * 3), [x, y, z])

    return lanes(a, b, c), codegen


def _vector_unary(name: str):
    """A correctly rounded (or exact) LLVM operation on the whole vector: same bits per lane."""
    @intrinsic
    def op(typingctx, a):
        if not isinstance(a, Lanes):
            return None

        def codegen(context, builder, sig, args):
            return builder.call(_intrinsic_fn(builder, f"llvm.{name}.v{WIDTH}f64", _VT, [_VT]), [args[0]])

        return lanes(a), codegen

    return op


def _lanewise(builder, name: str, vecs):
    """``name`` (a scalar function of doubles) once per lane of the vectors ``vecs``."""
    fn = _intrinsic_fn(builder, name, _D, [_D] * len(vecs))
    out = ir.Constant(_VT, ir.Undefined)
    for i in range(WIDTH):
        k = ir.Constant(_i32, i)
        out = builder.insert_element(out, builder.call(fn, [builder.extract_element(v, k) for v in vecs]), k)
    return out


def _per_lane(name: str):
    """The scalar LLVM intrinsic or libm function ``name`` once per lane (what numba lowers the
    ``math`` function to for a float64)."""
    @intrinsic
    def op(typingctx, a):
        if not isinstance(a, Lanes):
            return None

        def codegen(context, builder, sig, args):
            return _lanewise(builder, name, [args[0]])

        return lanes(a), codegen

    return op


@intrinsic
def _vatan2(typingctx, y, x):
    if not _accepts(y, x):
        return None

    def codegen(context, builder, sig, args):
        return _lanewise(builder, "atan2", [_as_vec(context, builder, t, v) for t, v in zip(sig.args, args, strict=True)])

    return lanes(y, x), codegen


_vabs, _vsqrt = _vector_unary("fabs"), _vector_unary("sqrt")
# numba.cpython.mathimpl: cos/sin as the llvm intrinsics, asin/atan2 as libm calls
_vcos, _vsin, _vasin = _per_lane("llvm.cos.f64"), _per_lane("llvm.sin.f64"), _per_lane("asin")


def _overload_unary(fn, impl):
    @overload(fn)
    def ov(a):
        if isinstance(a, Lanes):
            return lambda a: impl(a)


for _f, _impl in ((abs, _vabs), (math.sqrt, _vsqrt), (math.cos, _vcos), (math.sin, _vsin), (math.asin, _vasin)):
    _overload_unary(_f, _impl)


@overload(math.atan2)
def _ov_atan2(y, x):
    if _accepts(y, x):
        return lambda y, x: _vatan2(y, x)


# --------------------------------------------------------------------------- selects


def _where(pred: str, ordered: bool, doc: str):
    @intrinsic
    def op(typingctx, u, v, x, y):
        if not (_accepts(u, v) and _accepts(x, y)):
            return None

        def codegen(context, builder, sig, args):
            uu, vv, xx, yy = (_as_vec(context, builder, t, a) for t, a in zip(sig.args, args, strict=True))
            cmp = builder.fcmp_ordered if ordered else builder.fcmp_unordered
            return builder.select(cmp(pred, uu, vv), xx, yy)

        return lanes(u, v, x, y), codegen

    op.__doc__ = doc
    return op


# ``x if u OP v else y`` per lane, with Python's comparison of floats (lanes or scalars broadcast)
where_lt = _where("<", True, "``x if u < v else y`` per lane (False for NaN).")
where_gt = _where(">", True, "``x if u > v else y`` per lane (False for NaN).")
where_eq = _where("==", True, "``x if u == v else y`` per lane (False for NaN).")
where_ne = _where("!=", False, "``x if u != v else y`` per lane (True for NaN, as Python's ``!=``).")


@intrinsic
def any_zero(typingctx, v):
    """True if some lane of ``v`` is ±0.0."""
    if not isinstance(v, Lanes):
        return None

    def codegen(context, builder, sig, args):
        zero = _as_vec(context, builder, nbt.float64, ir.Constant(_D, 0.0))
        m = builder.fcmp_ordered("==", args[0], zero)
        out = builder.extract_element(m, ir.Constant(_i32, 0))
        for i in range(1, WIDTH):
            out = builder.or_(out, builder.extract_element(m, ir.Constant(_i32, i)))
        return out

    return nbt.boolean(v), codegen


# --------------------------------------------------------------------------- in and out


@intrinsic
def pack(typingctx, a, b, c, d):
    """Lanes ``(a, b, c, d)``."""
    if not all(t == nbt.float64 for t in (a, b, c, d)):
        return None

    def codegen(context, builder, sig, args):
        out = ir.Constant(_VT, ir.Undefined)
        for i, v in enumerate(args):
            out = builder.insert_element(out, v, ir.Constant(_i32, i))
        return out

    return lanes(a, b, c, d), codegen


@intrinsic
def splat(typingctx, x):
    """``x`` in every lane (lanes are themselves)."""
    if not (_is_real(x) or isinstance(x, Lanes)):
        return None

    def codegen(context, builder, sig, args):
        return _as_vec(context, builder, sig.args[0], args[0])

    return lanes(x), codegen


@intrinsic
def like(typingctx, x, ref):
    """The scalar ``x`` as ``ref`` holds values: itself beside a float64, in every lane beside lanes
    (so that both branches of a helper's scalar test give one type on lanes)."""
    if not (_is_real(x) and (ref == nbt.float64 or isinstance(ref, Lanes))):
        return None
    if ref == nbt.float64:
        def same(context, builder, sig, args):
            return context.cast(builder, args[0], sig.args[0], nbt.float64)

        return nbt.float64(x, ref), same

    def codegen(context, builder, sig, args):
        return _as_vec(context, builder, sig.args[0], args[0])

    return lanes(x, ref), codegen


@intrinsic
def lane(typingctx, v, i):
    """Lane ``i`` of ``v`` (a float64 ``v`` is itself in every lane)."""
    if not isinstance(i, nbt.Integer):
        return None
    if v == nbt.float64:
        def same(context, builder, sig, args):
            return args[0]

        return nbt.float64(v, i), same
    if not isinstance(v, Lanes):
        return None

    def codegen(context, builder, sig, args):
        return builder.extract_element(args[0], builder.trunc(args[1], _i32) if args[1].type.width > 32
                                       else args[1])

    return nbt.float64(v, i), codegen


def _flat_ptr(context, builder, aty, aval, row, col):
    """Address of element ``col`` of row ``row`` of a C-contiguous float64 array (its first axis)."""
    arr = make_array(aty)(context, builder, value=aval)
    stride = builder.extract_value(arr.strides, 0)
    base = builder.ptrtoint(arr.data, ir.IntType(64))
    off = builder.add(builder.mul(row, stride), builder.mul(col, ir.Constant(ir.IntType(64), 8)))
    return builder.inttoptr(builder.add(base, off), _D.as_pointer())


@intrinsic
def load_row(typingctx, A, rr, j):
    """Lanes ``A[rr[l]].flat[j]`` for the four rows ``rr`` (C-contiguous float64 ``A``)."""
    if not (isinstance(A, nbt.Array) and A.dtype == nbt.float64 and A.layout == "C"
            and isinstance(rr, nbt.UniTuple) and rr.count == WIDTH and isinstance(j, nbt.Integer)):
        return None

    def codegen(context, builder, sig, args):
        col = context.cast(builder, args[2], sig.args[2], nbt.int64)
        out = ir.Constant(_VT, ir.Undefined)
        for i in range(WIDTH):
            row = context.cast(builder, builder.extract_value(args[1], i), sig.args[1].dtype, nbt.int64)
            ptr = _flat_ptr(context, builder, sig.args[0], args[0], row, col)
            out = builder.insert_element(out, builder.load(ptr, align=8), ir.Constant(_i32, i))
        return out

    return lanes(A, rr, j), codegen


def _vec_ptr(context, builder, aty, aval, j):
    """Address of ``g[WIDTH·j]`` of a 1-d C-contiguous float64 array, as a vector pointer."""
    arr = make_array(aty)(context, builder, value=aval)
    base = builder.ptrtoint(arr.data, ir.IntType(64))
    off = builder.mul(context.cast(builder, j, nbt.intp, nbt.int64), ir.Constant(ir.IntType(64), 8 * WIDTH))
    return builder.inttoptr(builder.add(base, off), _VT.as_pointer())


@intrinsic
def vstore(typingctx, g, j, v):
    """``g[4j : 4j+4] = v`` (1-d C-contiguous float64 ``g``; no bounds check)."""
    if not (isinstance(g, nbt.Array) and g.ndim == 1 and g.dtype == nbt.float64 and g.layout == "C"
            and isinstance(v, Lanes) and isinstance(j, nbt.Integer)):
        return None

    def codegen(context, builder, sig, args):
        jj = context.cast(builder, args[1], sig.args[1], nbt.intp)
        builder.store(args[2], _vec_ptr(context, builder, sig.args[0], args[0], jj), align=8)
        return context.get_dummy_value()

    return nbt.none(g, j, v), codegen


@intrinsic
def vload(typingctx, g, j):
    """Lanes ``g[4j : 4j+4]`` (as :func:`vstore`)."""
    if not (isinstance(g, nbt.Array) and g.ndim == 1 and g.dtype == nbt.float64 and g.layout == "C"
            and isinstance(j, nbt.Integer)):
        return None

    def codegen(context, builder, sig, args):
        jj = context.cast(builder, args[1], sig.args[1], nbt.intp)
        return builder.load(_vec_ptr(context, builder, sig.args[0], args[0], jj), align=8)

    return lanes(g, j), codegen
