# SPDX-License-Identifier: Apache-2.0
"""Fused numba kernels for the batch engine: K Euler--Maruyama steps of B paths at once.

The numpy step functions of :mod:`braitenberg_ros.model.dynamics` are the reference
(the ROS nodes use them); the kernels here evaluate the *same formulas in the same
order* per path, without temporaries, and add each grid state (with cos theta and
sin theta, already computed for the step) into per-time shifted sums
(:func:`block_stats`), so no trajectory is stored except the kept paths.

The kernel steps a chunk of paths one step at a time with branch-free loops over the
paths (SIMD) and the polynomial :func:`_vexp` / :func:`_vsincos` (within 1 ulp /
2.2e-16 of libm; libm's scalar sincos/exp, which numba calls otherwise, cost ~32 ns per
path-step and do not vectorise).  The numpy backend is the reference it is tested against.

* SDE model, eq. (6) corrected (Ito), with dW_k = sqrt(h) xi_k::

      a = D- xi_r sqrt(h),  b = D+ xi_l sqrt(h),  u = F(S) h + (a + b)/2
      x' = x + u cos th,  y' = y + u sin th,  th' = th + w h + (a - b)/d
      w = -(delta/d) F'(S) q,  q = grad S . e_p,
      D-+ = F' sigma -+ (delta/2) q (F'' sigma + F' sigma')

  all at the midpoint x (m), th (rad); h in s.
* sensor model: readings s_k = S(x_k) + sigma(S(x_k)) xi_k / sqrt(h) at the sensors
  x -/+ (delta/2) e_p, wheel speeds F(s_k) (m/s), twist v = (v_r + v_l)/2,
  omega = (v_r - v_l)/d held for the step: x' = x + v cos th h, ..., th' = th + omega h.

Model objects are translated to plain parameters (:class:`KernelParams`: type codes
and float arrays) by :func:`kernel_params`; supported are the stimuli
:class:`~braitenberg_ros.model.stimulus.Constant`, ``LinearGradient``, ``Gaussian``
and ``Sum`` of these, the connections ``Linear`` and ``Exponential`` and the noise
laws ``Additive`` and ``Vanishing``.

The noise is *not* drawn here: the engine draws each path's normals from its own
stream (the reproducibility contract) and passes them in, shape (B, K, 2), [..., 0]
right and [..., 1] left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..model.connection import Connection, Exponential, Linear
from ..model.noise import Additive, NoiseLaw, Vanishing
from ..model.stimulus import Constant, Gaussian, LinearGradient, Stimulus, Sum
from ..model.vehicle import Vehicle

try:  # numba is optional at import time: the engine falls back to numpy without it
    import numba as _nb

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only without numba
    _nb = None  # type: ignore[assignment]
    HAVE_NUMBA = False

__all__ = ["HAVE_NUMBA", "KernelParams", "block_stats", "kernel_params", "run_block"]

# type codes
STIM_CONSTANT, STIM_LINEAR, STIM_GAUSSIAN = 0, 1, 2
CONN_LINEAR, CONN_EXPONENTIAL = 0, 1
NOISE_ADDITIVE, NOISE_VANISHING = 0, 1
MODEL_CODES = {"sde": 0, "sensor": 1}


@dataclass(frozen=True)
class KernelParams:
    """A scenario's model as plain numbers for the kernels.

    Attributes
    ----------
    stim_kind : int64 array (P,)
        Type code of each stimulus part (0 constant, 1 linear, 2 Gaussian); S = sum of parts.
    stim_par : float64 array (P, 4)
        Constant: (level, -, -, -); linear: (g_x [1/m], g_y [1/m], offset, -);
        Gaussian: (A, c_x [m], c_y [m], L [m]).
    conn_kind : int
        0 linear F = a0 - a1 s; 1 exponential F = a0 exp(-s / scale).
    conn_par : float64 array (2,)
        (a0 [m/s], a1 [m/s per stimulus]) or (a0 [m/s], scale).
    noise_kind : int
        0 additive sigma = sigma0; 1 vanishing sigma = sigma0 max(0, 1 - s / s_zero).
    noise_par : float64 array (2,)
        (sigma0, -) or (sigma0, s_zero); sigma in stimulus * sqrt(s).
    wheelbase, sensor_separation : float
        d and delta in m.
    """

    stim_kind: NDArray[np.int64]
    stim_par: NDArray[np.float64]
    conn_kind: int
    conn_par: NDArray[np.float64]
    noise_kind: int
    noise_par: NDArray[np.float64]
    wheelbase: float
    sensor_separation: float


def _stim_parts(stim: Stimulus) -> list[tuple[int, tuple[float, float, float, float]]]:
    if isinstance(stim, Sum):
        out: list[tuple[int, tuple[float, float, float, float]]] = []
        for p in stim.parts:
            out += _stim_parts(p)
        return out
    if isinstance(stim, Constant):
        return [(STIM_CONSTANT, (float(stim.level), 0.0, 0.0, 0.0))]
    if isinstance(stim, LinearGradient):
        gx, gy = stim.slope
        return [(STIM_LINEAR, (float(gx), float(gy), float(stim.offset), 0.0))]
    if isinstance(stim, Gaussian):
        cx, cy = stim.center
        return [(STIM_GAUSSIAN, (float(stim.amplitude), float(cx), float(cy), float(stim.length)))]
    raise TypeError(f"stimulus {stim!r}: the numba kernels support Constant, LinearGradient, "
                    "Gaussian and Sum of these")


def kernel_params(
    stimulus: Stimulus, connection: Connection, noise: NoiseLaw, vehicle: Vehicle
) -> KernelParams:
    """Translate model objects to :class:`KernelParams`; ``TypeError`` for unsupported types.

    A nested ``Sum`` is flattened (the kernels add the parts left to right, as ``Sum`` does).
    An empty ``Sum`` is S = 0, represented as one constant part of level 0.
    """
    parts = _stim_parts(stimulus) or [(STIM_CONSTANT, (0.0, 0.0, 0.0, 0.0))]
    kind = np.array([k for k, _ in parts], dtype=np.int64)
    par = np.array([p for _, p in parts], dtype=np.float64).reshape(len(parts), 4)
    if isinstance(connection, Linear):
        ck, cp = CONN_LINEAR, (connection.a0, connection.a1)
    elif isinstance(connection, Exponential):
        ck, cp = CONN_EXPONENTIAL, (connection.a0, connection.scale)
    else:
        raise TypeError(
            f"connection {connection!r}: the numba kernels support Linear and Exponential"
        )
    if isinstance(noise, Additive):
        nk, npar = NOISE_ADDITIVE, (noise.sigma0, 0.0)
    elif isinstance(noise, Vanishing):
        nk, npar = NOISE_VANISHING, (noise.sigma0, noise.s_zero)
    else:
        raise TypeError(f"noise {noise!r}: the numba kernels support Additive and Vanishing")
    return KernelParams(kind, par, ck, np.array(cp, dtype=np.float64), nk,
                        np.array(npar, dtype=np.float64), float(vehicle.wheelbase),
                        float(vehicle.sensor_separation))


# ---- the kernels ----------------------------------------------------------------------
# Written once as plain Python; compiled with numba when it is available.  Arithmetic is
# in the order of the numpy reference so that the two backends agree to round-off.


if HAVE_NUMBA:
    _jit = _nb.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")
    # helpers inlined at the numba IR level: no calls and no array refcounting per step
    _inl = _nb.njit(cache=True, nogil=True, fastmath=False, error_model="numpy",
                    inline="always")


def run_block(
    model: str,
    p: KernelParams,
    h: float,
    state: NDArray[np.float64],
    xi: NDArray[np.float64],
    kk: int,
    rec_at: NDArray[np.int64],
    row0: int,
    ref: NDArray[np.float64],
    acc: NDArray[np.float64],
    kept: NDArray[np.float64],
    first: bool = True,
) -> None:
    """Advance B paths by ``kk`` steps in place and accumulate their grid states.

    Parameters
    ----------
    model : {"sde", "sensor"}
    p : KernelParams
    h : float
        Step in s.
    state : float64 array (B, 3)
        (x [m], y [m], theta [rad]) at the start of the block; overwritten with the state
        after ``kk`` steps.
    xi : float64 array (B, >= kk, 2)
        Standard normals, [j, k, 0] right and [j, k, 1] left sensor of path j at step k.
    kk : int
        Steps to take.
    rec_at : int64 array (R,)
        Increasing local step indices in 0..kk whose states go to grid rows row0, row0 + 1, ...
    row0 : int
        Grid row of ``rec_at[0]``.
    ref, acc : float64 arrays (T, 3) and (T, 13)
        Shift and shifted sums of each grid row, updated in place (:func:`block_stats`);
        ``acc`` must start at zero, ``ref`` is set by path 0 when ``first``.
    kept : float64 array (k, T, 3)
        The grid states of paths 0..k-1 of these B paths (k may be 0).
    first : bool
        These B paths begin the batch (their path 0 sets ``ref``).  A batch may be
        passed in chunks of paths with the same ``ref`` and ``acc``.
    """
    _run_block_vec_jit(MODEL_CODES[model], p.stim_kind, p.stim_par, p.conn_kind, p.conn_par,
                       p.noise_kind, p.noise_par, p.wheelbase, p.sensor_separation, float(h),
                       state, xi, int(kk), rec_at, int(row0), ref, acc, kept, bool(first))


def block_stats(
    n: int, ref: NDArray[np.float64], acc: NDArray[np.float64]
) -> tuple[
    NDArray[np.float64], NDArray[np.float64], NDArray[np.complex128], NDArray[np.complex128]
]:
    """Statistics of a batch of ``n`` paths from the kernel's shifted sums.

    With r the state of the batch's first path at that time (a shift close to the
    data, so that no sum-of-squares cancellation occurs), d_p = s_p - r,
    S1 = sum_p d_p and S2 = sum_p d_p d_p^T::

        mean = r + S1 / n,   M2 = S2 - S1 S1^T / n,

    the shifted-data two-moment formula (exact algebra; error O(eps) relative to the
    spread, not to |mean|).  Batches are then combined with Chan's update.

    Parameters
    ----------
    n : int
        Paths in the batch.
    ref : (T, 3)
    acc : (T, 13)
        Columns: S1 (3), S2 upper triangle (xx, xy, xt, yy, yt, tt), sum cos theta,
        sum sin theta, sum (cos^2 - sin^2), sum cos sin.

    Returns
    -------
    mean : (T, 3)
        Mean of (x [m], y [m], theta [rad]).
    m2 : (T, 3, 3)
        Centred scatter sum_p (s_p - mean)(s_p - mean)^T.
    c1, c2 : complex (T,)
        sum_p e^{i theta_p} and sum_p e^{2 i theta_p}.
    """
    s1 = acc[:, :3]
    iu = np.triu_indices(3)
    s2 = np.empty((len(acc), 3, 3))
    s2[:, iu[0], iu[1]] = acc[:, 3:9]
    s2[:, iu[1], iu[0]] = acc[:, 3:9]
    mean = ref + s1 / n
    m2 = s2 - np.einsum("ti,tj->tij", s1, s1) / n
    return mean, m2, acc[:, 9] + 1j * acc[:, 10], acc[:, 11] + 2j * acc[:, 12]


# ---- the kernel -------------------------------------------------------------------------
# Runs a chunk of paths step by step with branch-free inner loops over the paths that LLVM
# vectorises, using the polynomial exp and sincos below (<= ~1 ulp from libm for the
# arguments met here).  Arithmetic follows the numpy reference's order.

_LN2_HI = 6.93147180369123816490e-01  # fdlibm: ln 2 split so that n * LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00
_PIO2_1 = 1.57079632673412561417e00  # fdlibm: pi/2 in three parts (33 + 33 + 53 bits)
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_PIO2_3T = 8.47842766036889956997e-32
_TWO_OVER_PI = 6.36619772367581382433e-01
_INV_FACT = [1.0 / math.factorial(k) for k in range(20)]
(_F2, _F3, _F4, _F5, _F6, _F7, _F8, _F9, _F10, _F11, _F12, _F13, _F14, _F15, _F16,
 _F17) = _INV_FACT[2:18]


def _i2f(i):  # type: ignore[no-untyped-def]  # replaced by a bitcast intrinsic under numba
    return float(np.array([i], dtype=np.int64).view(np.float64)[0])


def _vexp(x):  # type: ignore[no-untyped-def]
    """exp(x): x = n ln2 + r, |r| <= ln2/2, Taylor to r^13 (truncation < 1e-17), times 2^n."""
    x = min(max(x, -1400.0), 1400.0)
    n = math.floor(x * _INV_LN2 + 0.5)
    fn = float(n)
    r = (x - fn * _LN2_HI) - fn * _LN2_LO
    p = _F13
    p = p * r + _F12
    p = p * r + _F11
    p = p * r + _F10
    p = p * r + _F9
    p = p * r + _F8
    p = p * r + _F7
    p = p * r + _F6
    p = p * r + _F5
    p = p * r + _F4
    p = p * r + _F3
    p = p * r + _F2
    p = p * r + 1.0
    p = p * r + 1.0
    h1 = n >> 1
    h2 = n - h1
    return p * _i2f((h1 + 1023) << 52) * _i2f((h2 + 1023) << 52)


def _vsincos(t):  # type: ignore[no-untyped-def]
    """(sin t, cos t): t = n pi/2 + r (Cody-Waite, 3 parts), |r| <= pi/4, Taylor polynomials."""
    n = math.floor(t * _TWO_OVER_PI + 0.5)
    fn = float(n)
    r = ((t - fn * _PIO2_1) - fn * _PIO2_2) - fn * (_PIO2_3 + _PIO2_3T)
    z = r * r
    ps = _F17
    ps = ps * z - _F15
    ps = ps * z + _F13
    ps = ps * z - _F11
    ps = ps * z + _F9
    ps = ps * z - _F7
    ps = ps * z + _F5
    ps = ps * z - _F3
    sn = r + r * z * ps
    pc = _F16
    pc = pc * z - _F14
    pc = pc * z + _F12
    pc = pc * z - _F10
    pc = pc * z + _F8
    pc = pc * z - _F6
    pc = pc * z + _F4
    cs = 1.0 - 0.5 * z + z * z * pc
    q = n & 3
    swap = (q & 1) == 1
    ss = 1.0 - 2.0 * float((q >> 1) & 1)
    sc = 1.0 - 2.0 * float(((q + 1) >> 1) & 1)
    s_out = ss * (cs if swap else sn)
    c_out = sc * (sn if swap else cs)
    return s_out, c_out


def _v_stim(kind, par, x, y, S, gx, gy, grad):  # type: ignore[no-untyped-def]
    """S (and grad S if ``grad``) at the points (x, y); loops over paths inside each part."""
    n = x.shape[0]
    for j in range(n):
        S[j] = 0.0
    if grad:
        for j in range(n):
            gx[j] = 0.0
            gy[j] = 0.0
    for p in range(kind.shape[0]):
        k = kind[p]
        if k == 0:
            lvl = par[p, 0]
            for j in range(n):
                S[j] += lvl
        elif k == 1:
            a, b, off = par[p, 0], par[p, 1], par[p, 2]
            for j in range(n):
                S[j] += off + a * x[j] + b * y[j]
            if grad:
                for j in range(n):
                    gx[j] += a
                    gy[j] += b
        else:
            A, cx, cy = par[p, 0], par[p, 1], par[p, 2]
            l2 = par[p, 3] ** 2
            den = 2.0 * l2
            if grad:
                for j in range(n):
                    dx = x[j] - cx
                    dy = y[j] - cy
                    v = A * _vexp(-(dx * dx + dy * dy) / den)
                    S[j] += v
                    kk = -v / l2
                    gx[j] += kk * dx
                    gy[j] += kk * dy
            else:
                for j in range(n):
                    dx = x[j] - cx
                    dy = y[j] - cy
                    S[j] += A * _vexp(-(dx * dx + dy * dy) / den)


def _v_record(row, x, y, th, c, s, ref, acc, kept, first):  # type: ignore[no-untyped-def]
    n = x.shape[0]
    if first:
        ref[row, 0] = x[0]
        ref[row, 1] = y[0]
        ref[row, 2] = th[0]
    r0, r1, r2 = ref[row, 0], ref[row, 1], ref[row, 2]
    s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = s8 = s9 = s10 = s11 = s12 = 0.0
    for j in range(n):
        a = x[j] - r0
        b = y[j] - r1
        t = th[j] - r2
        s0 += a
        s1 += b
        s2 += t
        s3 += a * a
        s4 += a * b
        s5 += a * t
        s6 += b * b
        s7 += b * t
        s8 += t * t
        s9 += c[j]
        s10 += s[j]
        s11 += c[j] * c[j] - s[j] * s[j]
        s12 += c[j] * s[j]
    acc[row, 0] += s0
    acc[row, 1] += s1
    acc[row, 2] += s2
    acc[row, 3] += s3
    acc[row, 4] += s4
    acc[row, 5] += s5
    acc[row, 6] += s6
    acc[row, 7] += s7
    acc[row, 8] += s8
    acc[row, 9] += s9
    acc[row, 10] += s10
    acc[row, 11] += s11
    acc[row, 12] += s12
    for j in range(kept.shape[0]):
        kept[j, row, 0] = x[j]
        kept[j, row, 1] = y[j]
        kept[j, row, 2] = th[j]


def _run_block_vec(  # type: ignore[no-untyped-def]
    model, stim_kind, stim_par, conn_kind, conn_par, noise_kind, noise_par,
    d, delta, h, state, xi, kk, rec_at, row0, ref, acc, kept, first,
):
    n = state.shape[0]
    n_rec = rec_at.shape[0]
    rh = math.sqrt(h)
    inv = 1.0 / math.sqrt(h)
    half = 0.5 * delta
    w_fac = -(delta / d)
    a0, a1 = conn_par[0], conn_par[1]
    sg0, sz = noise_par[0], noise_par[1]
    x = state[:, 0].copy()
    y = state[:, 1].copy()
    th = state[:, 2].copy()
    c = np.empty(n)
    s = np.empty(n)
    S = np.empty(n)
    gx = np.empty(n)
    gy = np.empty(n)
    S2 = np.empty(n)
    px = np.empty(n)
    py = np.empty(n)
    qx = np.empty(n)
    qy = np.empty(n)
    F = np.empty(n)
    Fp = np.empty(n)
    Fpp = np.empty(n)
    sig = np.empty(n)
    dsig = np.empty(n)
    g = 0
    for k in range(kk + 1):
        for j in range(n):
            sn, cs = _vsincos(th[j])
            s[j] = sn
            c[j] = cs
        if g < n_rec and rec_at[g] == k:
            _v_record(row0 + g, x, y, th, c, s, ref, acc, kept, first)
            g += 1
        if k == kk:
            break
        if model == 0:
            _v_stim(stim_kind, stim_par, x, y, S, gx, gy, True)
            if conn_kind == 0:
                for j in range(n):
                    F[j] = a0 - a1 * S[j]
                    Fp[j] = -a1
                    Fpp[j] = 0.0
            else:
                for j in range(n):
                    f = a0 * _vexp(-S[j] / a1)
                    F[j] = f
                    Fp[j] = -f / a1
                    Fpp[j] = f / a1 ** 2
            if noise_kind == 0:
                for j in range(n):
                    sig[j] = sg0
                    dsig[j] = 0.0
            else:
                for j in range(n):
                    sig[j] = sg0 * max(0.0, 1.0 - S[j] / sz)
                    dsig[j] = (-sg0 / sz) if S[j] < sz else 0.0
            for j in range(n):
                q = -gx[j] * s[j] + gy[j] * c[j]
                D1 = Fp[j] * sig[j]
                D2 = half * q * (Fpp[j] * sig[j] + Fp[j] * dsig[j])
                w = w_fac * Fp[j] * q
                a = (D1 - D2) * xi[j, k, 0] * rh
                b = (D1 + D2) * xi[j, k, 1] * rh
                along = F[j] * h + 0.5 * (a + b)
                x[j] = x[j] + along * c[j]
                y[j] = y[j] + along * s[j]
                th[j] = th[j] + w * h + (a - b) / d
        else:
            for j in range(n):
                ox = -half * s[j]
                oy = half * c[j]
                px[j] = x[j] - ox
                py[j] = y[j] - oy
                qx[j] = x[j] + ox
                qy[j] = y[j] + oy
            _v_stim(stim_kind, stim_par, px, py, S, gx, gy, False)
            _v_stim(stim_kind, stim_par, qx, qy, S2, gx, gy, False)
            if noise_kind == 0:
                for j in range(n):
                    sig[j] = sg0
                    dsig[j] = sg0
            else:
                for j in range(n):
                    sig[j] = sg0 * max(0.0, 1.0 - S[j] / sz)
                    dsig[j] = sg0 * max(0.0, 1.0 - S2[j] / sz)
            for j in range(n):  # readings
                S[j] = S[j] + sig[j] * inv * xi[j, k, 0]
                S2[j] = S2[j] + dsig[j] * inv * xi[j, k, 1]
            if conn_kind == 0:
                for j in range(n):
                    F[j] = a0 - a1 * S[j]
                    Fp[j] = a0 - a1 * S2[j]
            else:
                for j in range(n):
                    F[j] = a0 * _vexp(-S[j] / a1)
                    Fp[j] = a0 * _vexp(-S2[j] / a1)
            for j in range(n):
                v = 0.5 * (F[j] + Fp[j])
                om = (F[j] - Fp[j]) / d
                x[j] = x[j] + v * c[j] * h
                y[j] = y[j] + v * s[j] * h
                th[j] = th[j] + om * h
    for j in range(n):
        state[j, 0] = x[j]
        state[j, 1] = y[j]
        state[j, 2] = th[j]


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

    _i2f = _i2f_intr  # type: ignore[assignment]  # noqa: F811 - intrinsic replaces bitcast
    _vexp = _inl(_vexp)
    _vsincos = _inl(_vsincos)
    _v_stim = _inl(_v_stim)
    _v_record = _jit(_v_record)  # once per recorded step: a call is cheap
    _run_block_vec_jit = _jit(_run_block_vec)
else:  # pragma: no cover
    _run_block_vec_jit = _run_block_vec  # type: ignore[assignment]
