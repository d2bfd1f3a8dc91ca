# SPDX-License-Identifier: Apache-2.0
"""Moment equations (9), (13), (14), corrected, against independent computations and MC.

* Jacobian and Hessians of the drift against Richardson-extrapolated finite differences
  of ``sde_drift`` itself (independent of the analytic Jacobian used by the library) and
  against hand-derived formulas for the linear-gradient case.
* The noise matrix against ``sde_step`` (exact identity for any noise sample).
* sigma0 = 0: the moment equations reduce to the noiseless trajectory.
* Linear gradient: Sigma_thth is the (sign-corrected) linearised variance transient.
* Fig. 3 (Gaussian source) vs a seeded Monte Carlo of ``sde_step`` with 4000 paths: inside
  the 4 SE band early on; clearly outside it later (the closure error is real); and the
  1/2 in the trace term is what the Monte Carlo wants (0 and 1 are both rejected).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from coupled_mc import coupled_samples
from scipy.integrate import solve_ivp

from braitenberg_ros.model import (
    Additive,
    Exponential,
    Gaussian,
    Linear,
    LinearGradient,
    Model,
    Vehicle,
    load_scenario,
    sde_drift,
    sde_step,
)
from braitenberg_ros.theory import (
    GradientTheory,
    drift_hessian,
    drift_jacobian,
    moment_equations,
    noise_matrix,
)
from braitenberg_ros.theory.moments import drift

CONFIG = Path(__file__).resolve().parents[1] / "config"
VEH = Vehicle(0.5, 0.4)
CASES = {
    "gaussian-linear": (Gaussian(1.3, (0.2, -0.1), 1.7), Linear(1.0, 0.8)),
    "gaussian-exponential": (Gaussian(1.0, (0.0, 0.0), 2.0), Exponential(1.2, 0.7)),
    "linear-exponential": (LinearGradient((0.3, -0.4), 0.2), Exponential(1.0, 1.5)),
}


def _states(n=6, seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [rng.uniform(-3, 3, n), rng.uniform(-3, 3, n), rng.uniform(-np.pi, np.pi, n)]
    )


def _m(stim, conn):
    """Return the model of (stim, conn) on VEH; the drift does not depend on the noise law."""
    return Model(stim, conn, Additive(0.0), VEH)


def _f(stim, conn, z):
    return sde_drift(_m(stim, conn), np.asarray(z, dtype=float))


def _richardson_jacobian(stim, conn, z, h=1e-3):
    def central(hh):
        J = np.empty((3, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = hh
            J[:, k] = (_f(stim, conn, z + e) - _f(stim, conn, z - e)) / (2 * hh)
        return J

    return (4 * central(h / 2) - central(h)) / 3


def _richardson_hessian(stim, conn, z, h=1e-2):
    def second(hh):
        H = np.empty((3, 3, 3))
        for j in range(3):
            for k in range(3):
                ej = np.zeros(3)
                ek = np.zeros(3)
                ej[j] = hh
                ek[k] = hh
                H[:, j, k] = (
                    _f(stim, conn, z + ej + ek)
                    - _f(stim, conn, z + ej - ek)
                    - _f(stim, conn, z - ej + ek)
                    + _f(stim, conn, z - ej - ek)
                ) / (4 * hh * hh)
        return H

    return (4 * second(h / 2) - second(h)) / 3


@pytest.mark.parametrize("case", sorted(CASES))
def test_jacobian_against_richardson_fd(case):
    stim, conn = CASES[case]
    for z in _states():
        J = drift_jacobian(_m(stim, conn), z)
        ref = _richardson_jacobian(stim, conn, z)
        np.testing.assert_allclose(J, ref, rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("case", sorted(CASES))
def test_hessian_against_richardson_fd(case):
    stim, conn = CASES[case]
    for z in _states(seed=1):
        H = drift_hessian(_m(stim, conn), z)
        ref = _richardson_hessian(stim, conn, z)
        np.testing.assert_allclose(H, ref, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(H, H.transpose(0, 2, 1), atol=0)


def test_hessian_linear_gradient_by_hand():
    # S = c + gx x + gy y, F = a0 - a1 S:  f1 = F cos th, f2 = F sin th,
    # f3 = (delta/d) a1 q, q = -gx sin th + gy cos th.  Hand-derived second derivatives:
    gx, gy, c0, a0, a1 = 0.3, -0.4, 0.2, 1.1, 0.9
    stim, conn = LinearGradient((gx, gy), c0), Linear(a0, a1)
    r = VEH.sensor_separation / VEH.wheelbase
    for x, y, th in _states(seed=2):
        F = a0 - a1 * (c0 + gx * x + gy * y)
        cs, sn = np.cos(th), np.sin(th)
        H = np.zeros((3, 3, 3))
        H[0, 0, 2] = H[0, 2, 0] = a1 * gx * sn
        H[0, 1, 2] = H[0, 2, 1] = a1 * gy * sn
        H[0, 2, 2] = -F * cs
        H[1, 0, 2] = H[1, 2, 0] = -a1 * gx * cs
        H[1, 1, 2] = H[1, 2, 1] = -a1 * gy * cs
        H[1, 2, 2] = -F * sn
        H[2, 2, 2] = r * a1 * (gx * sn - gy * cs)
        np.testing.assert_allclose(drift_hessian(_m(stim, conn), (x, y, th)), H, atol=1e-9)
        J = np.array(
            [
                [-a1 * gx * cs, -a1 * gy * cs, -F * sn],
                [-a1 * gx * sn, -a1 * gy * sn, F * cs],
                [0.0, 0.0, r * a1 * (-gx * cs - gy * sn)],
            ]
        )
        np.testing.assert_allclose(drift_jacobian(_m(stim, conn), (x, y, th)), J, atol=1e-14)


def test_noise_matrix_linear_additive():
    sc = load_scenario(CONFIG / "fig4a_gradient_up.yaml")  # D- = D+ = -a1 sigma0
    G = noise_matrix(sc.model, (0.3, -0.2, 0.7))
    D1 = -1.0 * 0.1
    c, s = np.cos(0.7), np.sin(0.7)
    np.testing.assert_allclose(
        G, [[D1 / 2 * c, D1 / 2 * c], [D1 / 2 * s, D1 / 2 * s], [D1 / 0.5, -D1 / 0.5]], atol=1e-15
    )
    # G G^T of theta: 2 a1^2 sigma0^2 / d^2 = 2 D
    assert (G @ G.T)[2, 2] == pytest.approx(2 * GradientTheory.from_scenario(sc).D)


def test_noise_matrix_matches_sde_step():
    sc = load_scenario(CONFIG / "fig2b_vanishing.yaml")  # state-dependent noise: D- != D+
    rng = np.random.default_rng(3)
    h = 0.01
    for z in _states(seed=4):
        z = z * 0.3  # inside the region where sigma > 0
        G = noise_matrix(sc.model, z)
        f = drift(sc.model, z)
        for _ in range(3):
            xi = rng.standard_normal(2)
            step = np.array(sde_step(sc.model, h, z, xi), dtype=float)
            np.testing.assert_allclose(step, z + f * h + G @ xi * np.sqrt(h), atol=1e-14)


@pytest.mark.parametrize(
    "name", ["fig3_moments.yaml", "fig4b_gradient_down.yaml", "fig2b_vanishing.yaml"]
)
def test_noiseless_limit_is_the_noiseless_trajectory(name):
    # fig4b starts on the unstable (down-gradient) heading: any solver's error grows like
    # e^{k t} (k = 0.5 1/s), so the comparison is well-conditioned only over its first 10 s
    sc = load_scenario(CONFIG / name).replace(**{"noise.sigma0": 0.0})
    sc = sc.replace(duration=min(sc.duration, 10.0))
    t = np.linspace(0.0, sc.duration, 51)
    ms = moment_equations(sc, t)
    assert ms.success and ms.t.shape == (51,) and ms.mean.shape == (51, 3)
    assert ms.cov.shape == (51, 3, 3)
    ref = solve_ivp(
        lambda _t, z: sde_drift(sc.model, z),
        (0, sc.duration),
        np.array(sc.initial_pose),
        method="DOP853",
        t_eval=t,
        rtol=1e-11,
        atol=1e-12,
    ).y.T
    np.testing.assert_allclose(ms.mean, ref, atol=1e-7)
    np.testing.assert_allclose(ms.cov, 0.0, atol=1e-14)


def test_linear_gradient_theta_is_the_linearised_variance():
    sc = load_scenario(CONFIG / "fig4a_gradient_up.yaml")
    th = GradientTheory.from_scenario(sc)
    t = np.linspace(0.0, 10.0, 41)
    ms = moment_equations(sc, t)
    # from the up-gradient heading mu_theta stays 0 and Sigma_thth' = 2D - 2k Sigma_thth
    np.testing.assert_allclose(ms.mean[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(ms.cov[:, 2, 2], th.linearised_variance(t), rtol=1e-7, atol=1e-14)
    # ... which tends to eq. (17) with the time constant d / (2 delta a1 g)
    assert ms.cov[-1, 2, 2] == pytest.approx(th.eq17_variance, rel=2 * np.exp(-10.0))
    # and the covariance stays symmetric positive semi-definite
    assert np.all(np.linalg.eigvalsh(ms.cov[1:]) > -1e-12)


def test_default_grid_and_input_checks():
    sc = load_scenario(CONFIG / "fig4a_gradient_up.yaml").replace(duration=0.5)
    ms = moment_equations(sc)
    np.testing.assert_allclose(ms.t, np.arange(51) * 0.01)
    assert isinstance(ms.message, str)
    with pytest.raises(ValueError):
        moment_equations(sc, [1.0, 0.5])
    one = moment_equations(sc, [0.0])
    np.testing.assert_allclose(one.mean[0], sc.initial_pose)


# ---- against Monte Carlo on the Gaussian source (Fig. 3) -----------------------------

T_REC = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0)
N_PATHS = 4000
PAIRS = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]


@pytest.fixture(scope="module")
def fig3_mc():
    """4000 seeded SDE-model paths of Fig. 3 at h = 0.0025 (and a coupled 2h run)."""
    sc = load_scenario(CONFIG / "fig3_moments.yaml").replace(step=0.0025, duration=3.0)
    return (sc, *coupled_samples(sc, N_PATHS, 31, T_REC))


def _z_scores(X, Y, mean, cov):
    """Return (mean z, cov z): |est - theory| / (SE + 2 |bias| / 4).

    SE comes from the samples; the coupled-2h step bias is taken out of the budget.
    """
    n = X.shape[1]
    m = X.mean(axis=1)
    se = X.std(axis=1) / np.sqrt(n)
    bias = np.abs(m - Y.mean(axis=1))
    zm = np.abs(m - mean) / (se + 0.5 * bias)
    d = X - m[:, None]
    dY = Y - Y.mean(axis=1)[:, None]
    zc = []
    for p, q in PAIRS:
        prod = d[p] * d[q]
        bias_c = abs(prod.mean() - (dY[p] * dY[q]).mean())
        zc.append(abs(prod.mean() - cov[p, q]) / (prod.std() / np.sqrt(n) + 0.5 * bias_c))
    return zm, np.array(zc)


@pytest.mark.slow
def test_fig3_agrees_with_monte_carlo_early(fig3_mc):
    sc, A, B = fig3_mc
    ms = moment_equations(sc, np.array(T_REC))
    for j, t in enumerate(T_REC):
        zm, zc = _z_scores(A[t], B[t], ms.mean[j], ms.cov[j])
        if t <= 2.0:  # the mean stays inside the 4 SE band up to 2 s
            assert np.all(zm < 4), (t, zm)
        if t <= 0.75:  # the covariance up to 0.75 s: its closure error is ~2 SE at 1 s
            assert np.all(zc < 4), (t, zc)  # and > 6 SE (cov_xy) by 1.5-2 s


@pytest.mark.slow
def test_fig3_closure_divergence_is_real(fig3_mc):
    # by 3 s the closure (not the sampling) error dominates: > 6 SE in some component.
    # With 4000 paths: ~15 SE in cov_yy, ~13 SE in cov_xy, ~10 SE in cov_ytheta.
    sc, A, B = fig3_mc
    ms = moment_equations(sc, [3.0])
    _zm, zc = _z_scores(A[3.0], B[3.0], ms.mean[0], ms.cov[0])
    assert zc.max() > 6, zc
    assert np.sum(zc > 6) >= 2, zc


@pytest.mark.slow
@pytest.mark.parametrize("factor", [0.0, 1.0])
def test_trace_factor_one_half_is_required(fig3_mc, factor):
    # The paper's printed mean equation has no 1/2 before tr(H Sigma); dropping the term
    # (factor 0) or the 1/2 (factor 1) both leave the Monte Carlo band by t = 1 s, where
    # the corrected equations (factor 1/2) are inside it (test above).
    sc, A, B = fig3_mc
    mdl = sc.model

    def rhs(_t, z):
        mu, S = z[:3], z[3:].reshape(3, 3)
        J = drift_jacobian(mdl, mu)
        H = drift_hessian(mdl, mu)
        G = noise_matrix(mdl, mu)
        mu_dot = drift(mdl, mu) + factor * np.einsum("ijk,jk->i", H, S)
        return np.concatenate([mu_dot, (J @ S + S @ J.T + G @ G.T).ravel()])

    sol = solve_ivp(
        rhs, (0, 1.0), np.r_[sc.initial_pose, np.zeros(9)], t_eval=[1.0], rtol=1e-9, atol=1e-12
    )
    zm, _ = _z_scores(A[1.0], B[1.0], sol.y[:3, 0], sol.y[3:, 0].reshape(3, 3))
    assert zm.max() > 6, zm


@pytest.mark.slow
def test_closure_error_shrinks_with_the_noise():
    # the closure neglects O(Sigma^2) terms: its *relative* error in the covariance grows
    # like sigma0^2 (measured ratio ~3.5 per doubling of sigma0).  Compare sigma0 = 0.05
    # and 0.2 at t = 2 s (factor 16 in sigma0^2): require a factor > 4.
    rel = []
    for sigma0, seed in ((0.05, 5), (0.2, 6)):
        sc = load_scenario(CONFIG / "fig3_moments.yaml").replace(
            step=0.0025, duration=2.0, **{"noise.sigma0": sigma0}
        )
        A, _ = coupled_samples(sc, N_PATHS, seed, (2.0,))
        ms = moment_equations(sc, [2.0])
        C = np.cov(A[2.0])
        scale = np.sqrt(np.outer(np.diag(C), np.diag(C)))
        rel.append(np.max(np.abs(C - ms.cov[0]) / scale))
    assert rel[1] > 0.3  # sigma0 = 0.2: the closure is off by > 30 % (of sd_i sd_j)
    assert rel[1] > 4 * rel[0], rel
