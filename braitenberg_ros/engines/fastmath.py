# SPDX-License-Identifier: Apache-2.0
"""Polynomial exp and sincos for the numba kernels: branch-free, so the path loops vectorise.

Why not the library
-------------------
Inside a numba loop, ``math.exp``, ``math.sin`` and ``math.cos`` compile to calls of
libm's scalar routines: about 32 ns per path-step for the exp and sincos of one step
(measured on the Fig. 3 kernel), and the call keeps LLVM from vectorising the loop over
the paths.  The polynomials below are plain arithmetic that LLVM vectorises; with them
the numba backend runs the Fig. 3 ensemble 2.5x (SDE) to 3.4x (sensor) faster than the
numpy baseline (docs/performance.md, benchmarks/bench_engine.py).

Accuracy (measured by ``test_engines_kernels.py::test_polynomial_exp_and_sincos_accuracy``
against numpy's exp, sin and cos on 240 000 arguments, and asserted there)
-----------------------------------------------------------------------------------------
* :func:`vexp`: within 1 ulp of exp for results in the normal range (largest error
  measured: 1.0 ulp), exactly exp's overflow to inf, relative error < 1e-12 for subnormal
  results (x < -708); arguments are clamped to [-1400, 1400].
* :func:`vsincos`: absolute error <= 2.3e-16 for |t| <= 1e4 rad, and within 2 ulp of the
  result where |sin| or |cos| > 1e-3 (largest error measured: 2.0 ulp, not 1); the
  three-part Cody-Waite reduction loses accuracy beyond |t| ~ 1e9 (headings never get
  there: theta grows by at most |omega| h per step).

The polynomials are evaluated by Horner's rule with fused multiply-adds (``llvm.fma``,
one rounding per term; vectorised as ``vfmadd``): about a third fewer operations than a
multiply and an add, with the accuracy above unchanged (re-measured with the fused
form: exp 1.0 ulp, sin and cos 2.0 ulp and 2.2e-16 absolute).  Same process, 128
arguments x 20 000 rounds, thread CPU time, medians of 9, load average 21-25 on 2
cores: exp 1.04 -> 0.65 ns, sincos 1.14 -> 0.78-0.91 ns per argument.  fma is exact
IEEE arithmetic, so the vectorised and the scalar remainder of a loop agree bit for bit.

No conversions between float64 and int64
----------------------------------------
AVX2 (no AVX-512DQ) has no vector conversion between float64 and int64
(``vcvttpd2qq``, ``vcvtqq2pd``): with ``math.floor`` and ``float(n)`` LLVM converted each
lane with a scalar instruction.  So floor(y) is taken by the round-to-integer trick,
``r = (y + M) - M`` with M = 1.5 * 2**52 (exact for |y| < 2**51; then r - 1 where r > y),
and the integer's bits are read from those of ``fn + M`` (= bits(M) + n): the quadrant
``n & 3`` of sincos and the exponent 2**n of exp (n + 2048 >= 0, split in two halves as
before) are integer operations on those bits.  The same n, the same arithmetic: the
results are bit-identical to the conversion form (compared on 1.4 million arguments
including the rounding ties).  Same process, 2 048 arguments x 1 000 rounds, thread CPU
time, best of 15, AMD EPYC (AVX2) at load average 3-4 on 2 cores: exp 4.6 -> 3.5 ns,
sincos 5.2 -> 4.1 ns per argument (``benchmarks/bench_engine.py`` measures the engine).

Compiled, the floor itself is ``llvm.floor`` (one ``vroundpd`` per vector, where the
trick took an add, a subtract, a compare, a subtract and a blend): floor is exact, so
it equals the trick wherever the trick is exact, and y = x c + 0.5 is never -0 (where
the two would differ in the sign of zero); the outputs of :func:`vexp_into` and
:func:`vsincos_into` compared bit for bit on the same 1.4 million arguments (also
|t| up to 1e300).  1 875 arguments x 2 000 rounds, thread CPU time, best of 7, the old
and the new form in alternating processes, load average 3.5-4.5 on 2 cores: exp 1.61 ->
1.41 and 1.71 -> 1.51 ns, sincos 2.18 -> 1.69 and 2.24 -> 1.90 ns per argument.  The
plain-Python body keeps the trick.  In exp's reduction x - n ln2_hi is one fma: n ln2_hi
is exact (|n| <= 2020, ln2_hi has 32 significant bits), so the fused form rounds the same
difference once, as the subtraction did (1.48 -> 1.33 and 1.27 -> 1.24 ns, same runs'
conditions); sincos' n pi/2_1 is exact only for |n| < 2**20, so it keeps its product.

The kernels call these only through numba (``inline="always"``); the plain-Python bodies
are the same arithmetic and run without numba (there ``_fma`` rounds twice).
"""

from __future__ import annotations

import math

import numpy as np

try:
    import numba as _nb

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only without numba
    _nb = None  # type: ignore[assignment]
    HAVE_NUMBA = False

__all__ = ["HAVE_NUMBA", "vexp", "vexp_into", "vsincos", "vsincos_into"]

_LN2_HI = 6.93147180369123816490e-01  # fdlibm: ln 2 split so that n * LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00
_PIO2_1 = 1.57079632673412561417e00  # fdlibm: pi/2 in three parts (33 + 33 + 53 bits)
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_PIO2_3T = 8.47842766036889956997e-32
_TWO_OVER_PI = 6.36619772367581382433e-01
_INV_FACT = [1.0 / math.factorial(k) for k in range(20)]
(_F2, _F3, _F4, _F5, _F6, _F7, _F8, _F9, _F10, _F11, _F12, _F13, _F14, _F15, _F16, _F17) = (
    _INV_FACT[2:18]
)


_MAGIC = 6755399441055744.0  # 1.5 * 2**52: y + _MAGIC rounds y to an integer (|y| < 2**51)
_MAGIC_BITS = np.uint64(0x4338000000000000)  # its bits: bits(n + _MAGIC) = _MAGIC_BITS + n
_EXP_BIAS = _MAGIC_BITS - np.uint64(2048)  # bits(n + _MAGIC) - _EXP_BIAS = n + 2048 >= 0
_U1, _U2, _U3, _S52, _S62 = np.uint64(1), np.uint64(2), np.uint64(3), np.uint64(52), np.uint64(62)


def _u2f_py(i):  # type: ignore[no-untyped-def]
    return float(np.array([i], dtype=np.uint64).view(np.float64)[0])


def _f2u_py(x):  # type: ignore[no-untyped-def]
    return np.array([x], dtype=np.float64).view(np.uint64)[0]


_u2f = _u2f_py  # replaced by bitcast intrinsics under numba
_f2u = _f2u_py


def _floor_py(y):  # type: ignore[no-untyped-def]
    """floor(y) as a float, for |y| < 2**51, without a conversion to an integer.

    Compiled, it is ``llvm.floor`` (:func:`_floor_intr`): the same values.
    """
    r = (y + _MAGIC) - _MAGIC  # y rounded to the nearest integer
    return r - 1.0 if r > y else r


_floor = _floor_py  # replaced by llvm.floor under numba


def _fma_py(a, b, c):  # type: ignore[no-untyped-def]
    return a * b + c  # (rounded twice; compiled, it is one fused multiply-add)


_fma = _fma_py  # replaced by llvm.fma under numba


def _exp_reduce(x):  # type: ignore[no-untyped-def]
    """Return (r, n + 2048): x = n ln2 + r, |r| <= ln2/2, for x clamped to [-1400, 1400]."""
    x = min(max(x, -1400.0), 1400.0)
    fn = _floor(x * _INV_LN2 + 0.5)  # n, |n| <= 2020
    r = _fma(-fn, _LN2_HI, x) - fn * _LN2_LO  # fn ln2_hi is exact: x - fn ln2_hi, one op
    return r, _f2u(fn + _MAGIC) - _EXP_BIAS


def _exp_poly(r):  # type: ignore[no-untyped-def]
    """exp(r), |r| <= ln2/2: Taylor to r^13 (truncation < 1e-17), Horner with fma."""
    p = _F13
    p = _fma(p, r, _F12)
    p = _fma(p, r, _F11)
    p = _fma(p, r, _F10)
    p = _fma(p, r, _F9)
    p = _fma(p, r, _F8)
    p = _fma(p, r, _F7)
    p = _fma(p, r, _F6)
    p = _fma(p, r, _F5)
    p = _fma(p, r, _F4)
    p = _fma(p, r, _F3)
    p = _fma(p, r, _F2)
    p = _fma(p, r, 1.0)
    return _fma(p, r, 1.0)


def _exp_scale(p, u):  # type: ignore[no-untyped-def]
    """p 2**n for u = n + 2048, as p 2**h1 2**(n - h1), h1 = floor(n / 2) (no overflow)."""
    h1 = u >> _U1  # h1 + 1024; the other half n - h1 is u - h1 - 1024
    return p * _u2f((h1 - _U1) << _S52) * _u2f((u - h1 - _U1) << _S52)


def vexp(x):  # type: ignore[no-untyped-def]
    """exp(x): x = n ln2 + r, |r| <= ln2/2, Taylor to r^13 (truncation < 1e-17), times 2^n."""
    r, u = _exp_reduce(x)
    return _exp_scale(_exp_poly(r), u)


def vexp_into(x, out, ubuf):  # type: ignore[no-untyped-def]
    """out[j] = vexp(x[j]), bit for bit, in three loops over j (``out`` may be ``x``).

    ``ubuf`` (uint64, >= len(x)) is scratch.  Why three: LLVM vectorises each loop but
    interleaves (several vectors in flight per iteration) only small ones; in one loop the
    polynomial's chain of 13 fma is then latency-bound.  2 048 arguments, thread CPU
    time, best of 11, AVX2 host at load 4-7 on 2 cores: 2.52 -> 1.58 ns per argument.
    """
    n = x.shape[0]
    for j in range(n):
        r, u = _exp_reduce(x[j])
        out[j] = r
        ubuf[j] = u
    for j in range(n):
        out[j] = _exp_poly(out[j])
    for j in range(n):
        out[j] = _exp_scale(out[j], ubuf[j])


def _sc_reduce(t):  # type: ignore[no-untyped-def]
    """Return (r, n mod 4): t = n pi/2 + r (Cody-Waite, 3 parts), |r| <= pi/4, |t| < 2**50."""
    fn = _floor(t * _TWO_OVER_PI + 0.5)  # n
    r = ((t - fn * _PIO2_1) - fn * _PIO2_2) - fn * (_PIO2_3 + _PIO2_3T)
    return r, _f2u(fn + _MAGIC) & _U3  # n mod 4 (two's complement: also for n < 0)


def _sin_poly(r):  # type: ignore[no-untyped-def]
    """sin r, |r| <= pi/4: Taylor to r^17."""
    z = r * r
    ps = _F17
    ps = _fma(ps, z, -_F15)
    ps = _fma(ps, z, _F13)
    ps = _fma(ps, z, -_F11)
    ps = _fma(ps, z, _F9)
    ps = _fma(ps, z, -_F7)
    ps = _fma(ps, z, _F5)
    ps = _fma(ps, z, -_F3)
    return _fma(r * z, ps, r)


def _cos_poly(r):  # type: ignore[no-untyped-def]
    """cos r, |r| <= pi/4: Taylor to r^16."""
    z = r * r
    pc = _F16
    pc = _fma(pc, z, -_F14)
    pc = _fma(pc, z, _F12)
    pc = _fma(pc, z, -_F10)
    pc = _fma(pc, z, _F8)
    pc = _fma(pc, z, -_F6)
    pc = _fma(pc, z, _F4)
    return _fma(z * z, pc, 1.0 - 0.5 * z)


def _sc_quadrant(sn, cs, q):  # type: ignore[no-untyped-def]
    """(sin t, cos t) from sin r, cos r and the quadrant q = n mod 4 of t = n pi/2 + r.

    sin t is -(sin or cos r) for q = 2, 3 and cos t is -(...) for q = 1, 2: the sign bit
    flipped by xor with bit 1 of q, resp. of q + 1, moved to bit 63 (the product with
    -1.0 that this replaces compiled to the same flip, through compares and blends:
    1.62-1.65 -> 1.56 ns per sincos argument, the same bits, NaN and inf included).
    """
    swap = (q & _U1) == _U1
    a = cs if swap else sn
    b = sn if swap else cs
    return _u2f(_f2u(a) ^ ((q & _U2) << _S62)), _u2f(_f2u(b) ^ (((q + _U1) & _U2) << _S62))


def vsincos(t):  # type: ignore[no-untyped-def]
    """(sin t, cos t): t = n pi/2 + r (Cody-Waite, 3 parts), |r| <= pi/4, Taylor polynomials."""
    r, q = _sc_reduce(t)
    return _sc_quadrant(_sin_poly(r), _cos_poly(r), q)


def vsincos_into(t, s, c, qbuf):  # type: ignore[no-untyped-def]
    """s[j], c[j] = vsincos(t[j]), bit for bit, in small loops over j (see :func:`vexp_into`).

    ``qbuf`` (uint64, >= len(t)) is scratch; ``s`` and ``c`` must not be ``t``.
    """
    n = t.shape[0]
    for j in range(n):
        r, q = _sc_reduce(t[j])
        c[j] = r
        qbuf[j] = q
    for j in range(n):
        s[j] = _sin_poly(c[j])
    for j in range(n):
        c[j] = _cos_poly(c[j])
    for j in range(n):
        s[j], c[j] = _sc_quadrant(s[j], c[j], qbuf[j])


if HAVE_NUMBA:
    from llvmlite import ir as _ir
    from numba.core import types as _types
    from numba.extending import intrinsic as _intrinsic

    @_intrinsic
    def _u2f_intr(typingctx, i):  # type: ignore[no-untyped-def]
        """Reinterpret the bits of a uint64 as a float64."""
        sig = _types.float64(_types.uint64)

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.bitcast(args[0], _ir.DoubleType())

        return sig, codegen

    @_intrinsic
    def _f2u_intr(typingctx, x):  # type: ignore[no-untyped-def]
        """Reinterpret the bits of a float64 as a uint64."""
        sig = _types.uint64(_types.float64)

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.bitcast(args[0], _ir.IntType(64))

        return sig, codegen

    @_intrinsic
    def _fma_intr(typingctx, a, b, c):  # type: ignore[no-untyped-def]
        """Return a * b + c rounded once (llvm.fma: vfmadd, vectorised over the paths)."""
        f64 = _types.float64
        sig = f64(f64, f64, f64)

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            d = _ir.DoubleType()
            fn = builder.module.declare_intrinsic("llvm.fma", [d], _ir.FunctionType(d, [d] * 3))
            return builder.call(fn, args)

        return sig, codegen

    @_intrinsic
    def _floor_intr(typingctx, y):  # type: ignore[no-untyped-def]
        """floor(y) as a float64 (llvm.floor: one vroundpd, vectorised over the paths)."""
        f64 = _types.float64
        sig = f64(f64)

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            d = _ir.DoubleType()
            fn = builder.module.declare_intrinsic("llvm.floor", [d], _ir.FunctionType(d, [d]))
            return builder.call(fn, args)

        return sig, codegen

    _u2f = _u2f_intr  # type: ignore[assignment]  # numba intrinsics, callable when jitted
    _f2u = _f2u_intr  # type: ignore[assignment]
    _fma = _fma_intr  # type: ignore[assignment]
    _inl = _nb.njit(cache=True, nogil=True, fastmath=False, error_model="numpy", inline="always")
    _floor = _floor_intr  # type: ignore[assignment]
    _exp_reduce = _inl(_exp_reduce)
    _exp_poly = _inl(_exp_poly)
    _exp_scale = _inl(_exp_scale)
    _sc_reduce = _inl(_sc_reduce)
    _sin_poly = _inl(_sin_poly)
    _cos_poly = _inl(_cos_poly)
    _sc_quadrant = _inl(_sc_quadrant)
    vexp = _inl(vexp)
    vsincos = _inl(vsincos)
    vexp_into = _inl(vexp_into)
    vsincos_into = _inl(vsincos_into)
