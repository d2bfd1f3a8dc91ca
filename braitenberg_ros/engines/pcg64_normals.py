# SPDX-License-Identifier: Apache-2.0
"""numpy's standard normals of many PCG64 streams, drawn for a chunk of paths in one call.

:func:`fill_chunk` continues, for each path of a chunk, the PCG64 stream whose 128-bit
(state, inc) it holds (:func:`state_array`) with *numpy's own algorithms*: the same
numbers as ``Generator(PCG64).standard_normal`` on that state, bit for bit.

* PCG64 (``pcg64.h``, XSL-RR 128/64): ``state = state * M + inc (mod 2**128)``, output
  ``rotr64(hi ^ lo, hi >> 58)`` of the new state; ``next_double = (u >> 11) * 2**-53``.
* the ziggurat of ``random_standard_normal`` (``distributions.c``, the Generator's, not
  the legacy polar method; 256 layers): ``idx = u & 0xff``, ``r = u >> 8``, sign bit
  ``r & 1``, ``rabs = (r >> 1) & (2**52 - 1)``, ``x = +-rabs * wi[idx]``, accepted if
  ``rabs < ki[idx]`` (99.3 %); else for ``idx == 0`` the tail beyond ``R = 3.654...`` by
  Marsaglia's exponential method (``xx = -(1/R) log1p(-U1)``, ``yy = -log1p(-U2)`` until
  ``2 yy > xx**2``, then ``+-(R + xx)``, sign from ``(rabs >> 8) & 1``), for ``idx > 0``
  the wedge test ``(fi[idx-1] - fi[idx]) U + fi[idx] < exp(-x**2/2)``; on rejection a
  new ``u``.  As checked against numpy's source (``numpy/random/src``, 2.x).

Why not the library
    Per path and block, the numpy way (:mod:`.streams`' fallback) swaps the state dict
    of a shared PCG64 (~1 us of Python) and calls ``standard_normal``, whose ziggurat
    reaches PCG64 through a function pointer per draw; numpy has no call that continues
    many streams at once.  ``benchmarks/bench_normals.py`` (one run on the 2-core
    development machine under load, 61 interleaved rounds, medians; chunks of 64 paths x
    1 000 steps x 2 normals): numpy's bare ``standard_normal`` 16.2 ns per normal, with
    the state swaps 19.4 ns, :func:`fill_chunk` 6.0 ns (3.3x faster).  Path after
    path, the 128-bit multiply is LLVM's i128 (one ``mulx``; 32-bit halves were 20 %
    slower).  The kernels draw differently (:func:`draw_step`): all paths of a chunk in
    lock step, one step at a time, the PCG64 step written with 32-bit halves and the
    ziggurat's fast test branch-free, so that LLVM vectorises the pass over the paths
    (AVX-512: ``vpmuludq``, ``vpmullq``, ``vprorvq``, gathers for the tables); the rare
    rejections are finished path by path.  An i128 multiply in that loop was not
    vectorised (8.7 ns per normal, measured before).  Without AVX-512 (AVX2 has no
    64-bit vector multiply and slow gathers) LLVM compiles that pass as scalar code,
    where one ``mulx`` beats the 32-bit halves: :data:`SIMD_DRAWS` picks the form, the
    same integers either way.  ``bench_normals.py`` (128 paths
    x 1 000 steps, 11 interleaved rounds, load average 18-20 on 2 cores): 2.97 ns per
    normal against :func:`fill_chunk`'s 3.42 (thread CPU time, 128 x 1 000 x 15 rounds,
    load 20: 3.95 against 5.00 ns per path-step).

Checked where it runs
    The tables ``wi``, ``ki``, ``fi`` and ``R`` come from numba's private copy of numpy's
    ``ziggurat_constants.h`` (``numba.np.random._constants``), and libm's ``exp`` and
    ``log1p`` are used as numpy uses them.  So at import :func:`_self_check` draws
    200 000 normals of a few streams (63-bit seed, index 2**32 - 1, blocks of 6, 7 and
    the rest) and compares them with ``stream(seed, i).standard_normal``; it also requires
    the wedge and the tail branch to have been taken.  On any mismatch (or without numba
    or its tables) a warning is logged and :data:`FAST_NORMALS` is False:
    :class:`.streams.BatchStreams` then draws through numpy (slower, same numbers).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..model.rng import stream
from .fastmath import HAVE_NUMBA

__all__ = ["FAST_NORMALS", "SIMD_DRAWS", "draw_step", "fill_chunk", "state_array"]

_log = logging.getLogger(__name__)

_M64 = (1 << 64) - 1
_U = np.uint64
_MULT_HI = _U(2549297995355413924)  # PCG_DEFAULT_MULTIPLIER_128 (pcg64.h)
_MULT_LO = _U(4865540595714422341)
_S8, _S11, _S58 = _U(8), _U(11), _U(58)
_ONE, _BYTE, _MANT = _U(1), _U(0xFF), _U(0x000FFFFFFFFFFFFF)
_TO_DOUBLE = 1.0 / 9007199254740992.0  # 2**-53, numpy's uint64_to_double


def _tables() -> (
    tuple[NDArray[np.float64], NDArray[np.uint64], NDArray[np.float64], float, float] | None
):
    """numpy's ziggurat tables (wi, ki, fi, R, 1/R) as numba ships them, or None."""
    try:  # private module: trusted only because _self_check compares the draws
        from numba.np.random import _constants as zc

        wi = np.array(zc.wi_double, dtype=np.float64)
        ki = np.array(zc.ki_double, dtype=np.uint64)
        fi = np.array(zc.fi_double, dtype=np.float64)
        r, inv_r = float(zc.ziggurat_nor_r), float(zc.ziggurat_nor_inv_r)
    except (ImportError, AttributeError, TypeError, ValueError):
        return None
    if not (wi.shape == ki.shape == fi.shape == (256,)):
        return None
    return wi, ki, fi, r, inv_r


def state_array(pairs: Sequence[tuple[int, int]]) -> NDArray[np.uint64]:
    """Return the PCG64 states of :func:`fill_chunk` from (state, inc) pairs (128-bit ints).

    Parameters
    ----------
    pairs : sequence of (int, int)
        ``PCG64.state["state"]``'s ``state`` and ``inc`` per path (e.g.
        :func:`.streams.pcg64_states`).

    Returns
    -------
    uint64 array (n, 4)
        Columns: state high and low 64 bits, inc high and low 64 bits.
    """
    out = np.empty((len(pairs), 4), dtype=np.uint64)
    if len(pairs):
        out[:] = [(s >> 64, s & _M64, i >> 64, i & _M64) for s, i in pairs]
    return out


def fill_chunk(
    states: NDArray[np.uint64], raw: NDArray[np.float64], kk: int, a: int, b: int
) -> tuple[int, int]:
    """Draw the next ``kk`` steps of paths ``a..b-1`` into ``raw[j - a, :kk]`` (in place).

    Path j's ``2 kk`` normals go in the order step 0 right, step 0 left, step 1 right, ...
    (``raw[j - a, k, 0]``, ``raw[j - a, k, 1]``): the numbers of
    ``standard_normal((kk, 2))`` on a numpy PCG64 in state ``states[j]``, which is
    advanced past them.  Only when :data:`FAST_NORMALS` is True.

    Parameters
    ----------
    states : uint64 array (n, 4)
        The paths' PCG64 states (:func:`state_array`), updated in place.
    raw : float64 array (>= b - a, >= kk, 2)
        Output.
    kk : int
        Steps (two normals each) per path.
    a, b : int
        The chunk of paths, 0 <= a <= b <= n.

    Returns
    -------
    (int, int)
        How often the wedge and the tail branch of the ziggurat were taken.
    """
    if not FAST_NORMALS:
        raise RuntimeError("fast normals unavailable (see pcg64_normals.FAST_NORMALS)")
    if not (
        states.ndim == 2
        and states.shape[1] == 4
        and raw.ndim == 3
        and 0 <= a <= b <= states.shape[0]
        and b - a <= raw.shape[0]
        and 0 <= kk <= raw.shape[1]
        and raw.shape[2] == 2
    ):
        raise ValueError(
            f"paths {a}..{b}, {kk} steps do not fit states {states.shape}, raw {raw.shape}"
        )
    wedge, tail = _fill_chunk_jit(states, raw, int(kk), int(a), int(b))
    return int(wedge), int(tail)


def draw_step(sh, sl, ih, il, xr, xl, hits, rr, bad):  # type: ignore[no-untyped-def]
    """One step's two normals of each path of a chunk, from states held as columns.

    For each path j: ``xr[j]``, then ``xl[j]``, the next two normals of the PCG64 stream
    whose 128-bit state is (``sh[j]``, ``sl[j]``) and increment (``ih[j]``, ``il[j]``)
    (uint64 arrays; the state is advanced in place): the numbers of
    :func:`fill_chunk` for one step, so the kernels draw each path's stream as they step
    it (:mod:`.kernels`) instead of reading a buffer of normals.  ``hits`` (int64, 2)
    counts the wedge and tail branches; ``rr`` (uint64) and ``bad`` (bool) are scratch
    of the paths' size.  The right normals of all paths are drawn in one pass that LLVM
    vectorises over the paths (the PCG64 step and the ziggurat's fast test, ~99 % of
    the draws), the rest path by path (:func:`_finish`), then the left ones.  Compiled
    and inlined into its caller; without the tables it raises (the engine then draws
    through numpy, :data:`FAST_NORMALS`).
    """
    raise RuntimeError("fast normals unavailable (see pcg64_normals.FAST_NORMALS)")


_TABLES = _tables() if HAVE_NUMBA else None


def _simd_draws() -> bool:
    """Whether numba's target has AVX-512 (F and DQ): then the draws are vectorised.

    With AVX-512 LLVM vectorises :func:`_draw_lanes` (``vpmullq``, ``vprorvq``); with
    AVX2 it does not (no 64-bit multiply, slow gathers) and compiles it as scalar code,
    where the 32-bit halves of :func:`_next64v` cost more than one ``mulx``.
    """
    if not HAVE_NUMBA:
        return False
    from numba.core import config

    feats = getattr(config, "CPU_FEATURES", None)  # NUMBA_CPU_FEATURES, if set
    if feats is None:
        import llvmlite.binding as llb

        host = llb.get_host_cpu_features()
        return bool(host.get("avx512f", False) and host.get("avx512dq", False))
    return "+avx512f" in feats and "+avx512dq" in feats


#: True where LLVM vectorises the draws over the paths (AVX-512): :func:`_draw_lanes`
#: then steps the PCG64 states with :func:`_next64v`; else, compiled as scalar code, with
#: :func:`_next64` (the 128-bit product one ``mulx``).  The same integers either way.
#: 2 048 paths x 1 000 steps, thread CPU time, medians of 7, AMD EPYC (AVX2, znver3) at
#: load average 3-6 on 2 cores: 12.3 -> 9.2 ns per path-step (2 normals).
SIMD_DRAWS = _simd_draws()

if HAVE_NUMBA and _TABLES is not None:
    import numba as _nb
    from llvmlite import ir as _ir
    from numba.core import types as _types
    from numba.extending import intrinsic as _intrinsic

    _WI, _KI, _FI, _R, _INV_R = _TABLES
    _M32, _S32 = _U(0xFFFFFFFF), _U(32)
    _MLO0, _MLO1 = _MULT_LO & _M32, _MULT_LO >> _S32
    _jit = _nb.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")
    _inl = _nb.njit(cache=True, nogil=True, fastmath=False, error_model="numpy", inline="always")

    @_intrinsic
    def _mulhi(typingctx, a, b):  # type: ignore[no-untyped-def]
        """High 64 bits of the 128-bit product of two uint64."""
        sig = _types.uint64(_types.uint64, _types.uint64)

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            i128 = _ir.IntType(128)
            p = builder.mul(builder.zext(args[0], i128), builder.zext(args[1], i128))
            return builder.trunc(builder.lshr(p, _ir.Constant(i128, 64)), _ir.IntType(64))

        return sig, codegen

    @_inl
    def _next64(sh, sl, ih, il):  # type: ignore[no-untyped-def]
        """One PCG64 step: (new state hi, lo, output) -- pcg_setseq_128_xsl_rr_64."""
        lo = sl * _MULT_LO
        hi = _mulhi(sl, _MULT_LO) + sl * _MULT_HI + sh * _MULT_LO
        nl = lo + il
        nh = hi + ih + _U(nl < lo)  # carry of the low word
        x = nh ^ nl
        rot = nh >> _S58
        return nh, nl, (x >> rot) | (x << ((_U(64) - rot) & _U(63)))

    @_inl
    def _next64v(sh, sl, ih, il):  # type: ignore[no-untyped-def]
        """:func:`_next64` with the high product from 32-bit halves: SIMD over paths.

        The same integers (exact arithmetic mod 2**64); AVX-512 has no 64 x 64 -> 128
        multiply, but LLVM vectorises the 32 x 32 -> 64 products (vpmuludq).
        """
        a0 = sl & _M32
        a1 = sl >> _S32
        t = a1 * _MLO0 + ((a0 * _MLO0) >> _S32)
        w = (t & _M32) + a0 * _MLO1
        lo = sl * _MULT_LO
        hi = (a1 * _MLO1 + (t >> _S32) + (w >> _S32)) + sl * _MULT_HI + sh * _MULT_LO
        nl = lo + il
        nh = hi + ih + _U(nl < lo)
        x = nh ^ nl
        rot = nh >> _S58
        return nh, nl, (x >> rot) | (x << ((_U(64) - rot) & _U(63)))

    @_inl
    def _finish(sh, sl, ih, il, r, hits):  # type: ignore[no-untyped-def]
        """numpy's random_standard_normal from its first 64-bit draw ``r`` on.

        Returns (new state hi, lo, the normal); the state is the one after ``r``.
        """
        while True:
            idx = r & _BYTE
            r = r >> _S8
            rabs = (r >> _ONE) & _MANT
            x = np.int64(rabs) * _WI[idx]  # rabs < 2**52: the signed conversion is exact
            if r & _ONE:
                x = -x
            if rabs < _KI[idx]:
                return sh, sl, x
            if idx == 0:
                hits[1] += 1
                while True:
                    sh, sl, u = _next64(sh, sl, ih, il)
                    xx = -_INV_R * math.log1p(-(np.int64(u >> _S11) * _TO_DOUBLE))
                    sh, sl, u = _next64(sh, sl, ih, il)
                    yy = -math.log1p(-(np.int64(u >> _S11) * _TO_DOUBLE))
                    if yy + yy > xx * xx:
                        if (rabs >> _S8) & _ONE:
                            return sh, sl, -(_R + xx)
                        return sh, sl, _R + xx
            else:
                hits[0] += 1
                sh, sl, u = _next64(sh, sl, ih, il)
                f = (_FI[idx - 1] - _FI[idx]) * (np.int64(u >> _S11) * _TO_DOUBLE) + _FI[idx]
                if f < math.exp(-0.5 * x * x):
                    return sh, sl, x
            sh, sl, r = _next64(sh, sl, ih, il)

    @_inl
    def _normal(sh, sl, ih, il, hits):  # type: ignore[no-untyped-def]
        """numpy's random_standard_normal: (new state hi, lo, the normal)."""
        sh, sl, r = _next64(sh, sl, ih, il)
        return _finish(sh, sl, ih, il, r, hits)

    @_inl
    def _draw_lanes(sh, sl, ih, il, out, rr, bad, hits):  # type: ignore[no-untyped-def]
        """Draw the next normal of every path: a SIMD pass over the paths, then the rest.

        The pass takes each path's first 64-bit draw and the ziggurat's fast test
        (accepted ~99 % of the time); the paths it rejects continue, one by one, with
        :func:`_finish` from that draw: the same numbers as :func:`_normal` per path.
        """
        n = sh.shape[0]
        for j in range(n):
            if SIMD_DRAWS:  # a constant when compiled: one of the two is the loop's
                h, lo, r = _next64v(sh[j], sl[j], ih[j], il[j])
            else:
                h, lo, r = _next64(sh[j], sl[j], ih[j], il[j])
            idx = r & _BYTE
            q = r >> _S8
            rabs = (q >> _ONE) & _MANT
            x = np.int64(rabs) * _WI[idx]
            out[j] = -x if q & _ONE else x
            sh[j] = h
            sl[j] = lo
            rr[j] = r
            bad[j] = rabs >= _KI[idx]
        for j in range(n):
            if bad[j]:
                sh[j], sl[j], out[j] = _finish(sh[j], sl[j], ih[j], il[j], rr[j], hits)

    @_inl
    def draw_step(sh, sl, ih, il, xr, xl, hits, rr, bad):  # type: ignore  # noqa: F811
        """Draw one step of each path (compiled; the stub above documents it)."""
        _draw_lanes(sh, sl, ih, il, xr, rr, bad, hits)  # every path's right normal,
        _draw_lanes(sh, sl, ih, il, xl, rr, bad, hits)  # then its left one

    @_jit
    def _fill_chunk_jit(states, raw, kk, a, b):  # type: ignore[no-untyped-def]
        hits = np.zeros(2, dtype=np.int64)
        for j in range(a, b):
            sh, sl, ih, il = states[j, 0], states[j, 1], states[j, 2], states[j, 3]
            out = raw[j - a]
            for k in range(kk):
                sh, sl, v = _normal(sh, sl, ih, il, hits)
                out[k, 0] = v
                sh, sl, v = _normal(sh, sl, ih, il, hits)
                out[k, 1] = v
            states[j, 0] = sh
            states[j, 1] = sl
        return hits[0], hits[1]

    @_jit
    def _steps_jit(states, out, hits):  # type: ignore[no-untyped-def]
        """``out[j, k]`` = step k's pair of path j through :func:`draw_step` (the check)."""
        sh, sl = states[:, 0].copy(), states[:, 1].copy()
        ih, il = states[:, 2].copy(), states[:, 3].copy()
        xr, xl = np.empty(sh.shape[0]), np.empty(sh.shape[0])
        rr, bad = np.empty(sh.shape[0], np.uint64), np.empty(sh.shape[0], np.bool_)
        for k in range(out.shape[1]):
            draw_step(sh, sl, ih, il, xr, xl, hits, rr, bad)
            out[:, k, 0] = xr
            out[:, k, 1] = xl
elif HAVE_NUMBA:  # pragma: no cover - numba without numpy's ziggurat tables
    import numba as _nb

    draw_step = _nb.njit(inline="always")(draw_step)


#: Draws and tables of the import check: (seed, index, steps) and the steps per block.
_CHECK_CASES = ((0, 0, 25_000), (7, 1, 25_000), (2**63 - 25, 2**32 - 1, 25_000), (3, 12345, 25_000))
_CHECK_SPLITS = (6, 7)


def _self_check() -> bool:
    """Whether :func:`fill_chunk` and :func:`draw_step` equal ``stream(seed, i).standard_normal``.

    200 000 normals of 4 streams, each drawn in blocks of 6, 7 and the remaining steps,
    and again with the 4 streams stepped together by :func:`draw_step`; the wedge and
    the tail branch must both have been taken (as often by both).
    """
    if _TABLES is None or not HAVE_NUMBA:
        return False
    try:
        hits = [0, 0]
        refs: list[NDArray[np.float64]] = []
        starts = []
        for seed, i, n in _CHECK_CASES:
            gen = stream(seed, i)
            pcg = gen.bit_generator.state["state"]
            st = state_array([(pcg["state"], pcg["inc"])])
            ref = gen.standard_normal((n, 2))
            got = []
            for kk in (*_CHECK_SPLITS, n - sum(_CHECK_SPLITS)):
                got.append(np.empty((1, kk, 2)))  # C-contiguous, as the engine's buffer
                w, t = _fill_chunk_jit(st, got[-1], kk, 0, 1)
                hits[0] += w
                hits[1] += t
            if not np.array_equal(np.concatenate(got, axis=1)[0], ref):
                return False
            refs.append(ref)
            starts.append(state_array([(pcg["state"], pcg["inc"])])[0])
        steps = np.empty((len(refs), _CHECK_CASES[0][2], 2))  # all streams in lock step
        h2 = np.zeros(2, np.int64)
        _steps_jit(np.array(starts), steps, h2)
        if not all(np.array_equal(steps[m], r) for m, r in enumerate(refs)):
            return False
        return hits[0] > 0 and hits[1] > 0 and h2[0] == hits[0] and h2[1] == hits[1]
    except Exception:  # noqa: BLE001 - any failure means: do not trust the fast path
        return False


def _check_or_warn() -> bool:
    """Run :func:`_self_check`; log a warning when the compiled draws cannot be used."""
    ok = _self_check()
    if not ok:
        _log.warning(
            "compiled PCG64 normals unavailable or not equal to numpy's with numpy "
            "%s (numba importable: %s): drawing through numpy (slower, same numbers)",
            np.__version__,
            HAVE_NUMBA,
        )
    return ok


#: True when the compiled draws matched ``stream()`` at import (else numpy draws).
FAST_NORMALS = _check_or_warn()
