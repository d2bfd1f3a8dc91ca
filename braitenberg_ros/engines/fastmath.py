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

__all__ = ["HAVE_NUMBA", "vexp", "vsincos"]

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


def _i2f_py(i):  # type: ignore[no-untyped-def]
    return float(np.array([i], dtype=np.int64).view(np.float64)[0])


_i2f = _i2f_py  # replaced by a bitcast intrinsic under numba


def _fma_py(a, b, c):  # type: ignore[no-untyped-def]
    return a * b + c  # (rounded twice; compiled, it is one fused multiply-add)


_fma = _fma_py  # replaced by llvm.fma under numba


def vexp(x):  # type: ignore[no-untyped-def]
    """exp(x): x = n ln2 + r, |r| <= ln2/2, Taylor to r^13 (truncation < 1e-17), times 2^n."""
    x = min(max(x, -1400.0), 1400.0)
    n = math.floor(x * _INV_LN2 + 0.5)
    fn = float(n)
    r = (x - fn * _LN2_HI) - fn * _LN2_LO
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
    p = _fma(p, r, 1.0)
    h1 = n >> 1
    h2 = n - h1
    return p * _i2f((h1 + 1023) << 52) * _i2f((h2 + 1023) << 52)


def vsincos(t):  # type: ignore[no-untyped-def]
    """(sin t, cos t): t = n pi/2 + r (Cody-Waite, 3 parts), |r| <= pi/4, Taylor polynomials."""
    n = math.floor(t * _TWO_OVER_PI + 0.5)
    fn = float(n)
    r = ((t - fn * _PIO2_1) - fn * _PIO2_2) - fn * (_PIO2_3 + _PIO2_3T)
    z = r * r
    ps = _F17
    ps = _fma(ps, z, -_F15)
    ps = _fma(ps, z, _F13)
    ps = _fma(ps, z, -_F11)
    ps = _fma(ps, z, _F9)
    ps = _fma(ps, z, -_F7)
    ps = _fma(ps, z, _F5)
    ps = _fma(ps, z, -_F3)
    sn = _fma(r * z, ps, r)
    pc = _F16
    pc = _fma(pc, z, -_F14)
    pc = _fma(pc, z, _F12)
    pc = _fma(pc, z, -_F10)
    pc = _fma(pc, z, _F8)
    pc = _fma(pc, z, -_F6)
    pc = _fma(pc, z, _F4)
    cs = _fma(z * z, pc, 1.0 - 0.5 * z)
    q = n & 3
    swap = (q & 1) == 1
    ss = 1.0 - 2.0 * float((q >> 1) & 1)
    sc = 1.0 - 2.0 * float(((q + 1) >> 1) & 1)
    s_out = ss * (cs if swap else sn)
    c_out = sc * (sn if swap else cs)
    return s_out, c_out


if HAVE_NUMBA:
    from llvmlite import ir as _ir
    from numba.core import types as _types
    from numba.extending import intrinsic as _intrinsic

    @_intrinsic
    def _i2f_intr(typingctx, i):  # type: ignore[no-untyped-def]
        """Reinterpret the bits of an int64 as a float64."""
        sig = _types.float64(_types.int64)

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.bitcast(args[0], _ir.DoubleType())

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

    _i2f = _i2f_intr  # type: ignore[assignment]  # a numba intrinsic, callable when jitted
    _fma = _fma_intr  # type: ignore[assignment]
    _inl = _nb.njit(cache=True, nogil=True, fastmath=False, error_model="numpy", inline="always")
    vexp = _inl(vexp)
    vsincos = _inl(vsincos)
