# SPDX-License-Identifier: Apache-2.0
"""The fused numba kernel of the batch engine: K Euler--Maruyama steps of B paths at once.

The numpy step functions of :mod:`braitenberg_ros.model.dynamics` are the reference
(the ROS nodes use them); the kernel evaluates the *same formulas in the same order* per
path, without temporaries, and adds each grid state (with cos theta and sin theta,
already computed for the step) into per-time shifted power sums, so no trajectory is
stored except the kept paths.  It steps a chunk of paths one step at a time with
branch-free loops over the paths (SIMD), using the polynomial exp and sincos of
:mod:`.fastmath`.  The numpy backend is the reference it is tested against.

* SDE model, eq. (6) corrected (Ito), with dW_k = sqrt(h) xi_k::

      a = D- xi_r sqrt(h),  b = D+ xi_l sqrt(h),  u = F(S) h + (a + b)/2
      x' = x + u cos th,  y' = y + u sin th,  th' = th + w h + (a - b)/d
      w = -(delta/d) F'(S) q,  q = grad S . e_p,
      D-+ = F' sigma -+ (delta/2) q (F'' sigma + F' sigma')

  all at the midpoint x (m), th (rad); h in s.
* sensor model: readings s_k = S(x_k) + sigma(S(x_k)) xi_k / sqrt(h) at the sensors
  x -/+ (delta/2) e_p, wheel speeds v_k = F(s_k) (m/s), twist v = (v_r + v_l)/2,
  omega = (v_r - v_l)/d held for the step: x' = x + v cos th h, ..., th' = th + omega h.

The model objects arrive as :class:`.kernel_params.KernelParams`.  Each path's normals
come from its own stream (the reproducibility contract): the kernel draws them step by
step from the paths' PCG64 states (:func:`.pcg64_normals.draw_step`, numpy's PCG64 and
ziggurat compiled), so no buffer of normals is written and read back; or, where those
compiled draws failed their import check, the engine passes numpy's normals in, shape
(B, K, 2), [..., 0] right and [..., 1] left.

The accumulator row of a grid time (``acc``, :data:`ACC_WIDTH` columns) holds, with
d = state - ref (ref: the batch's first path at that time, a shift close to the data):
columns 0-2 sum d_i; 3-8 sum d_i d_j (xx, xy, xt, yy, yt, tt); 9-12 sum cos theta,
sum sin theta, sum (cos^2 - sin^2), sum cos sin; 13-21 sum d_i^2 d_j (row-major i, j);
22-27 sum d_i^2 d_j^2 (xx, xy, xt, yy, yt, tt).  :func:`block_stats` turns them into
:class:`~braitenberg_ros.engines.stats.EnsembleStats`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from . import stats_compiled  # noqa: F401  (registers the compiled shift_sums)
from .fastmath import HAVE_NUMBA, vexp_into, vsincos_into
from .goal_scan import scan_goal
from .kernel_params import MODEL_CODES, KernelParams, kernel_params
from .pcg64_normals import draw_step
from .stats import EnsembleStats, fast_shift_sums

__all__ = [
    "ACC_WIDTH",
    "HAVE_NUMBA",
    "KernelParams",
    "block_stats",
    "kernel_params",
    "record_sums",
    "run_block",
]

#: Columns of the per-time accumulator (see the module docstring).
ACC_WIDTH = 28
_IU = np.triu_indices(3)

if HAVE_NUMBA:
    import numba as _nb

    _jit = _nb.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")
    # helpers inlined at the numba IR level: no calls and no array refcounting per step
    _inl = _nb.njit(cache=True, nogil=True, fastmath=False, error_model="numpy", inline="always")


def run_block(
    model: str,
    p: KernelParams,
    h: float,
    state: NDArray[np.float64],
    noise: NDArray[np.float64] | NDArray[np.uint64],
    kk: int,
    rec_at: NDArray[np.int64],
    row0: int,
    ref: NDArray[np.float64],
    acc: NDArray[np.float64],
    kept: NDArray[np.float64],
    first: bool = True,
    goal: tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_], NDArray[np.float64]]
    | None = None,
) -> None:
    """Advance B paths by ``kk`` steps in place and accumulate their grid states.

    Parameters
    ----------
    model : {"sde", "sensor"}
        Which model to step.
    p : KernelParams
        The scenario's model as flat numbers.
    h : float
        Step in s.
    state : float64 array (B, 3)
        (x [m], y [m], theta [rad]) at the start of the block; overwritten with the state
        after ``kk`` steps.
    noise : float64 array (B, >= kk, 2), or uint64 array (B, 4)
        Either the standard normals, [j, k, 0] right and [j, k, 1] left sensor of path j
        at step k; or the paths' PCG64 states (:func:`.pcg64_normals.state_array`), from
        which the kernel draws each step's two normals as it steps the paths
        (:func:`.pcg64_normals.draw_step`: the same numbers as
        :func:`.pcg64_normals.fill_chunk`), advancing them in place.
    kk : int
        Steps to take.
    rec_at : int64 array (R,)
        Increasing local step indices in 0..kk whose states go to grid rows row0, row0 + 1, ...
    row0 : int
        Grid row of ``rec_at[0]``.
    ref, acc : float64 arrays (T, 3) and (T, ACC_WIDTH)
        Shift and shifted sums of each grid row, updated in place (:func:`block_stats`);
        ``acc`` must start at zero, ``ref`` is set by path 0 when ``first``.
    kept : float64 array (k, T, 3)
        The grid states of paths 0..k-1 of these B paths (k may be 0).
    first : bool
        These B paths begin the batch (their path 0 sets ``ref``).  A batch may be
        passed in chunks of paths with the same ``ref`` and ``acc``.
    goal : (goal, hit, late, phi2), optional
        Per-path outcomes updated at every grid row (:func:`.goal_scan.scan_goal`):
        ``goal_vector(...)``, first-passage rows (B,), late rows (T,), late phi^2 sums (B,).
    """
    g = goal if goal is not None else _NO_GOAL
    n = state.shape[0]
    if noise.dtype == np.uint64:
        if noise.shape != (n, 4) or not noise.flags.c_contiguous:
            raise ValueError(f"PCG64 states of shape {noise.shape}: need ({n}, 4), C order")
        words, xi = noise, np.empty((0, 2, n))
    else:  # (B, K, 2) -> (K, 2, B): each step's normals contiguous over the paths
        words, xi = _NO_WORDS, np.ascontiguousarray(noise[:n, :kk].transpose(1, 2, 0))
    _run_block_jit(
        MODEL_CODES[model],
        p.stim_kind,
        p.stim_par,
        p.conn_kind,
        p.conn_par,
        p.noise_kind,
        p.noise_par,
        p.wheelbase,
        p.sensor_separation,
        float(h),
        state,
        words,
        xi,
        int(kk),
        rec_at,
        int(row0),
        ref,
        acc,
        kept,
        bool(first),
        *g,
    )


_NO_GOAL = (np.zeros(4), np.empty(0, np.int64), np.zeros(1, np.bool_), np.empty(0))
_NO_WORDS = np.empty((0, 4), np.uint64)


def block_stats(n: int, ref: NDArray[np.float64], acc: NDArray[np.float64]) -> EnsembleStats:
    """Statistics of a batch of ``n`` paths from the kernel's shifted sums.

    With d_p = s_p - r (r = ref) and the power sums S1..S4 of d (module docstring), the
    mean is r + S1/n and the central sums are those of d + c, c = -S1/n
    (:func:`~braitenberg_ros.engines.stats.shift_sums`): exact algebra, error O(eps)
    relative to the spread, not to |mean|.  Batches are then combined with Chan's update.

    Parameters
    ----------
    n : int
        Paths in the batch.
    ref : (T, 3)
        The shift r of each grid row.
    acc : (T, ACC_WIDTH)
        The kernel's sums.
    """
    t_len = len(acc)
    s1 = acc[:, :3]
    s2 = np.empty((t_len, 3, 3))
    s2[:, _IU[0], _IU[1]] = acc[:, 3:9]
    s2[:, _IU[1], _IU[0]] = acc[:, 3:9]
    s3 = acc[:, 13:22].reshape(t_len, 3, 3)
    s4 = np.empty((t_len, 3, 3))
    s4[:, _IU[0], _IU[1]] = acc[:, 22:28]
    s4[:, _IU[1], _IU[0]] = acc[:, 22:28]
    c = -s1 / n
    m2, m3, m4 = fast_shift_sums(n, s1, s2, s3, s4, c)
    return EnsembleStats(
        n, ref - c, m2, acc[:, 9] + 1j * acc[:, 10], acc[:, 11] + 2j * acc[:, 12], m3, m4
    )


def _v_stim(kind, par, x, y, S, gx, gy, grad, e, ub):  # type: ignore[no-untyped-def]
    """S (and grad S if ``grad``) at the points (x, y); loops over paths inside each part.

    A Gaussian's exp is taken over all paths at once (:func:`.fastmath.vexp_into`, into
    the scratch ``e``, ``ub``), its argument before and its sums after.
    """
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
            for j in range(n):
                dx = x[j] - cx
                dy = y[j] - cy
                e[j] = -(dx * dx + dy * dy) / den
            vexp_into(e, e, ub)
            if grad:
                for j in range(n):
                    dx = x[j] - cx
                    dy = y[j] - cy
                    v = A * e[j]
                    S[j] += v
                    kk = -v / l2
                    gx[j] += kk * dx
                    gy[j] += kk * dy
            else:
                for j in range(n):
                    S[j] += A * e[j]


def _v_sigma(noise_kind, sg0, s_zero, S, out):  # type: ignore[no-untyped-def]
    """sigma(S) of the vanishing law, sigma0 max(0, 1 - S/s_zero).

    The additive law's constant sigma0 is not rewritten each step: :func:`_run_block`
    fills ``out`` with it once (:func:`_constant_coefficients`).
    """
    if noise_kind != 0:
        for j in range(S.shape[0]):
            out[j] = sg0 * max(0.0, 1.0 - S[j] / s_zero)


def record_sums(row, x, y, th, c, s, ref, acc, kept, first):  # type: ignore[no-untyped-def]
    """Add the 28 shifted sums of one recorded grid time (row) over a chunk of paths.

    Public for benchmarks/bench_record.py, which compiles it with and without
    reassociation; the columns are listed in the module docstring.
    """
    n = x.shape[0]
    if first:
        ref[row, 0] = x[0]
        ref[row, 1] = y[0]
        ref[row, 2] = th[0]
    r0, r1, r2 = ref[row, 0], ref[row, 1], ref[row, 2]
    # two passes over the paths (13 and 15 sums): each pass's accumulators fit in the
    # vector registers, where 28 at once spilled to the stack every iteration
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
    # the 15 higher sums in two passes of 9 and 6 (AVX2 has 16 vector registers: 15 at
    # once spilled to the stack every iteration)
    q00 = q01 = q02 = q10 = q11 = q12 = 0.0  # sum d_i^2 d_j
    f00 = f01 = f11 = 0.0  # sum d_i^2 d_j^2
    for j in range(n):
        a = x[j] - r0
        b = y[j] - r1
        t = th[j] - r2
        aa = a * a
        bb = b * b
        q00 += aa * a
        q01 += aa * b
        q02 += aa * t
        q10 += bb * a
        q11 += bb * b
        q12 += bb * t
        f00 += aa * aa
        f01 += aa * bb
        f11 += bb * bb
    q20 = q21 = q22 = f02 = f12 = f22 = 0.0
    for j in range(n):
        a = x[j] - r0
        b = y[j] - r1
        t = th[j] - r2
        tt = t * t
        q20 += tt * a
        q21 += tt * b
        q22 += tt * t
        f02 += (a * a) * tt
        f12 += (b * b) * tt
        f22 += tt * tt
    sums = (
        s0,
        s1,
        s2,
        s3,
        s4,
        s5,
        s6,
        s7,
        s8,
        s9,
        s10,
        s11,
        s12,  # the column order
        q00,
        q01,
        q02,
        q10,
        q11,
        q12,
        q20,
        q21,
        q22,
        f00,
        f01,
        f02,
        f11,
        f12,
        f22,
    )
    for m in range(ACC_WIDTH):
        acc[row, m] += sums[m]
    for j in range(kept.shape[0]):
        kept[j, row, 0] = x[j]
        kept[j, row, 1] = y[j]
        kept[j, row, 2] = th[j]


def _v_given_normals(xi, k, xi_r, xi_l):  # type: ignore[no-untyped-def]
    """Copy step ``k``'s injected normals (right, left) into the step's buffers."""
    for j in range(xi_r.shape[0]):
        xi_r[j] = xi[k, 0, j]
        xi_l[j] = xi[k, 1, j]


def _v_connection(conn_kind, a0, p1, S, F, dF, d2F, ub):  # type: ignore[no-untyped-def]
    """F(S), F'(S), F''(S): linear a0 - a1 S (p1 = a1) or a0 exp(-S / scale) (p1 = scale).

    The linear connection's constant F' = -a1 and F'' = 0 are filled once per block
    (:func:`_constant_coefficients`); only F is computed each step.
    """
    n = S.shape[0]
    if conn_kind == 0:
        a1 = p1
        for j in range(n):
            F[j] = a0 - a1 * S[j]
    else:
        scale = p1
        for j in range(n):
            F[j] = -S[j] / scale
        vexp_into(F, F, ub)
        for j in range(n):
            f = a0 * F[j]
            F[j] = f
            dF[j] = -f / scale
            d2F[j] = f / scale**2


def _v_sde_step(
    stim_kind,
    stim_par,
    conn_kind,
    a0,
    p1,
    noise_kind,
    sg0,
    s_zero,
    d,
    half,
    w_fac,
    h,
    rh,
    x,
    y,
    th,
    c,
    s,
    xi_r,
    xi_l,
    S,
    gx,
    gy,
    F,
    dF,
    d2F,
    sig,
    dsig,
    e,
    ub,
):  # type: ignore[no-untyped-def]
    """One Euler--Maruyama step of eq. (6), corrected, at the midpoint (model-notes)."""
    n = x.shape[0]
    _v_stim(stim_kind, stim_par, x, y, S, gx, gy, True, e, ub)
    _v_connection(conn_kind, a0, p1, S, F, dF, d2F, ub)
    _v_sigma(noise_kind, sg0, s_zero, S, sig)
    if noise_kind != 0:  # additive: dsig = 0, filled once per block
        for j in range(n):
            dsig[j] = (-sg0 / s_zero) if S[j] < s_zero else 0.0
    for j in range(n):
        q = -gx[j] * s[j] + gy[j] * c[j]
        D1 = dF[j] * sig[j]
        D2 = half * q * (d2F[j] * sig[j] + dF[j] * dsig[j])
        w = w_fac * dF[j] * q
        a = (D1 - D2) * xi_r[j] * rh
        b = (D1 + D2) * xi_l[j] * rh
        along = F[j] * h + 0.5 * (a + b)
        x[j] = x[j] + along * c[j]
        y[j] = y[j] + along * s[j]
        th[j] = th[j] + w * h + (a - b) / d


def _v_sensor_step(
    stim_kind,
    stim_par,
    conn_kind,
    a0,
    p1,
    noise_kind,
    sg0,
    s_zero,
    d,
    half,
    h,
    inv,
    x,
    y,
    th,
    c,
    s,
    xi_r,
    xi_l,
    gx,
    gy,
    xr,
    yr,
    xl,
    yl,
    s_r,
    s_l,
    sig_r,
    sig_l,
    v_r,
    v_l,
    e,
    ub,
):  # type: ignore[no-untyped-def]
    """One step of the sensor model: readings at the sensors, F, the twist held (Euler)."""
    n = x.shape[0]
    for j in range(n):
        ox = -half * s[j]
        oy = half * c[j]
        xr[j] = x[j] - ox
        yr[j] = y[j] - oy
        xl[j] = x[j] + ox
        yl[j] = y[j] + oy
    _v_stim(stim_kind, stim_par, xr, yr, s_r, gx, gy, False, e, ub)
    _v_stim(stim_kind, stim_par, xl, yl, s_l, gx, gy, False, e, ub)
    _v_sigma(noise_kind, sg0, s_zero, s_r, sig_r)
    _v_sigma(noise_kind, sg0, s_zero, s_l, sig_l)
    for j in range(n):  # readings: S(x_k) + sigma_k xi_k / sqrt(h)
        s_r[j] = s_r[j] + sig_r[j] * inv * xi_r[j]
        s_l[j] = s_l[j] + sig_l[j] * inv * xi_l[j]
    if conn_kind == 0:
        a1 = p1
        for j in range(n):
            v_r[j] = a0 - a1 * s_r[j]
            v_l[j] = a0 - a1 * s_l[j]
    else:
        scale = p1
        for j in range(n):
            v_r[j] = -s_r[j] / scale
            v_l[j] = -s_l[j] / scale
        vexp_into(v_r, v_r, ub)
        vexp_into(v_l, v_l, ub)
        for j in range(n):
            v_r[j] = a0 * v_r[j]
            v_l[j] = a0 * v_l[j]
    for j in range(n):
        v = 0.5 * (v_r[j] + v_l[j])
        om = (v_r[j] - v_l[j]) / d
        x[j] = x[j] + v * c[j] * h
        y[j] = y[j] + v * s[j] * h
        th[j] = th[j] + om * h


def _constant_coefficients(  # type: ignore[no-untyped-def]
    conn_kind, p1, noise_kind, sg0, dF, d2F, sig, dsig, sig_r, sig_l
):
    """Fill the coefficients that do not depend on the state, once per block.

    Linear connection: F' = -a1, F'' = 0; additive noise: sigma = sigma0 (also at both
    sensors), sigma' = 0.  The same values the steps wrote each step before.
    """
    for j in range(dF.shape[0]):
        if conn_kind == 0:
            dF[j] = -p1
            d2F[j] = 0.0
        if noise_kind == 0:
            sig[j] = sg0
            dsig[j] = 0.0
            sig_r[j] = sg0
            sig_l[j] = sg0


def _run_block(
    model,
    stim_kind,
    stim_par,
    conn_kind,
    conn_par,
    noise_kind,
    noise_par,
    d,
    delta,
    h,
    state,
    words,
    xi,
    kk,
    rec_at,
    row0,
    ref,
    acc,
    kept,
    first,
    goal,
    hit,
    late,
    phi2,
):
    n = state.shape[0]
    n_rec = rec_at.shape[0]
    draw = words.shape[0] > 0  # draw the normals here (else read them from xi)
    sh = words[:, 0].copy()
    sl = words[:, 1].copy()
    ih = words[:, 2].copy()
    il = words[:, 3].copy()
    hits = np.zeros(2, np.int64)
    xi_r = np.empty(n)  # this step's normals, right and left
    xi_l = np.empty(n)
    rr = np.empty(n, np.uint64)  # scratch of the draws
    bad = np.empty(n, np.bool_)
    rh = math.sqrt(h)
    inv = 1.0 / math.sqrt(h)
    half = 0.5 * delta
    w_fac = -(delta / d)
    a0 = conn_par[0]
    p1 = conn_par[1]  # a1 of the linear connection, or the exponential's scale
    sg0, s_zero = noise_par[0], noise_par[1]
    x = state[:, 0].copy()
    y = state[:, 1].copy()
    th = state[:, 2].copy()
    c = np.empty(n)
    s = np.empty(n)
    # SDE model, all at the midpoint
    S = np.empty(n)
    gx = np.empty(n)
    gy = np.empty(n)
    F = np.empty(n)
    dF = np.empty(n)
    d2F = np.empty(n)
    sig = np.empty(n)
    dsig = np.empty(n)
    # sensor model: right (r) and left (l) sensor positions, readings, noise, wheel speeds
    xr = np.empty(n)
    yr = np.empty(n)
    xl = np.empty(n)
    yl = np.empty(n)
    s_r = np.empty(n)
    s_l = np.empty(n)
    sig_r = np.empty(n)
    sig_l = np.empty(n)
    v_r = np.empty(n)
    v_l = np.empty(n)
    e = np.empty(n)  # scratch of the exp and sincos over the paths
    ub = np.empty(n, np.uint64)
    _constant_coefficients(conn_kind, p1, noise_kind, sg0, dF, d2F, sig, dsig, sig_r, sig_l)
    g = 0
    for k in range(kk + 1):
        rec = g < n_rec and rec_at[g] == k
        if k == kk and not rec:
            break
        vsincos_into(th, s, c, ub)
        if rec:
            record_sums(row0 + g, x, y, th, c, s, ref, acc, kept, first)
            if hit.shape[0] or phi2.shape[0]:
                scan_goal(row0 + g, x, y, th, goal, hit, late, phi2)
            g += 1
        if k == kk:
            break
        if draw:
            draw_step(sh, sl, ih, il, xi_r, xi_l, hits, rr, bad)
        else:
            _v_given_normals(xi, k, xi_r, xi_l)
        if model == 0:
            _v_sde_step(
                stim_kind,
                stim_par,
                conn_kind,
                a0,
                p1,
                noise_kind,
                sg0,
                s_zero,
                d,
                half,
                w_fac,
                h,
                rh,
                x,
                y,
                th,
                c,
                s,
                xi_r,
                xi_l,
                S,
                gx,
                gy,
                F,
                dF,
                d2F,
                sig,
                dsig,
                e,
                ub,
            )
        else:
            _v_sensor_step(
                stim_kind,
                stim_par,
                conn_kind,
                a0,
                p1,
                noise_kind,
                sg0,
                s_zero,
                d,
                half,
                h,
                inv,
                x,
                y,
                th,
                c,
                s,
                xi_r,
                xi_l,
                gx,
                gy,
                xr,
                yr,
                xl,
                yl,
                s_r,
                s_l,
                sig_r,
                sig_l,
                v_r,
                v_l,
                e,
                ub,
            )
    for j in range(n):
        state[j, 0] = x[j]
        state[j, 1] = y[j]
        state[j, 2] = th[j]
    if draw:
        for j in range(n):
            words[j, 0] = sh[j]
            words[j, 1] = sl[j]


if HAVE_NUMBA:
    _v_stim = _inl(_v_stim)
    _v_sigma = _inl(_v_sigma)
    _constant_coefficients = _inl(_constant_coefficients)
    _v_given_normals = _inl(_v_given_normals)
    _v_connection = _inl(_v_connection)
    # one call per step for a chunk of paths (too many arguments for numba's inliner)
    _v_sde_step = _jit(_v_sde_step)
    _v_sensor_step = _jit(_v_sensor_step)
    # once per recorded step (a call is cheap); reassociation lets LLVM vectorise the 28
    # sums over the paths: ~12 -> ~4 ns per path and record (benchmarks/bench_record.py);
    # contraction makes the products' sums fused multiply-adds, and the two passes keep
    # the accumulators in registers: 128 paths, thread CPU time, medians of 9, load
    # average 17-20 on 2 cores: 1.41 (one pass, no fma) -> 0.94 ns per path and record
    record_sums = _nb.njit(
        cache=True, nogil=True, fastmath={"reassoc", "contract"}, error_model="numpy"
    )(record_sums)
    _run_block_jit = _jit(_run_block)
else:  # pragma: no cover
    _run_block_jit = _run_block  # type: ignore[assignment]
