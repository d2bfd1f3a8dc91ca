# SPDX-License-Identifier: Apache-2.0
"""The mixture with skewed per-step noise (sensor model, nonlinear F; issue 16 item 1).

* The lognormal wheel speed's skewness in closed form against Gauss--Hermite and the
  raw lognormal moments; 0 for a linear F.
* One step from a point mass with lognormal noise: the mixture's mean, covariance and
  third cumulant against a 2-d Gauss--Hermite integral of ``sensor_step`` itself.
* A skewed split keeps the mean, covariance and third cumulant; a merge of its children
  gives the parent back; with no skewness it is the symmetric split.
* Gaussian per-step noise (SDE model, sensor model with a linear F): no third cumulant is
  carried and the mixture is the Gaussian-sum closure unchanged, bit for bit.
* Fig. 3 with F = exp(-s) at sigma^2 / (c^2 h) = 1 against 20 000 seeded paths: the
  mixture stays in the report's band to 3 s (with the shipped split and with the coarse
  one of before) where the Gaussian components leave it by 0.6 s (slow).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.polynomial.hermite_e import hermegauss

from braitenberg_ros.analysis.report import band_correlations, ensemble_in_band
from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import Linear, load_scenario, sensor_step
from braitenberg_ros.theory.coefficients import coefficients, sensor_wheel_skewness
from braitenberg_ros.theory.mixture import (
    M3_MAX,
    Mixture,
    merge_kappa,
    merge_pairs,
    split_along,
    split_skewed,
)
from braitenberg_ros.theory.propagate import closure_moments

CONFIG = Path(__file__).resolve().parents[1] / "config"
FIG3 = load_scenario(CONFIG / "fig3_moments.yaml")
#: Fig. 3 with F = exp(-s): sigma^2 / (c^2 h) = 0.1^2 / 0.01 = 1, lognormal wheel speeds
EXP = FIG3.replace(**{"connection.type": "exponential", "connection.a0": 1.0})


class _Wrapped:
    """An exponential connection the coefficients do not recognise (so: Gauss--Hermite)."""

    def __init__(self, conn):
        self.conn = conn

    def F(self, s):
        return self.conn.F(s)


def test_lognormal_skewness_closed_form():
    conn = EXP.model.connection
    h = 0.01
    S = np.array([0.1, 0.5])
    for sigma in (0.06, 0.1):
        u2 = sigma**2 / (conn.scale**2 * h)
        g = sensor_wheel_skewness(conn, S, np.full(2, sigma), h)
        # raw moments of exp(-u xi): E X^k = exp(k^2 u^2 / 2)
        m1, m2, m3 = (np.exp(k * k * u2 / 2) for k in (1, 2, 3))
        var = m2 - m1**2
        np.testing.assert_allclose(g, (m3 - 3 * m1 * m2 + 2 * m1**3) / var**1.5, rtol=1e-12)
        gh = sensor_wheel_skewness(_Wrapped(conn), S, np.full(2, sigma), h)
        np.testing.assert_allclose(gh, g, rtol=1e-4)
    assert g[0] == pytest.approx(6.1849, abs=1e-4)  # at u^2 = 1
    np.testing.assert_array_equal(sensor_wheel_skewness(Linear(1.0, 1.0), S, S, h), 0.0)


def _one_step(scn, xi_r, xi_l):
    state = np.stack([np.full(np.shape(xi_r), v) for v in scn.initial_pose])
    return sensor_step(scn.model, scn.step, state, np.stack([xi_r, xi_l])).T


def test_one_step_from_a_point_mass_with_lognormal_noise_is_exact():
    scn = EXP.replace(duration=0.01)
    z, w = hermegauss(80)
    w = w / w.sum()
    xr, xl = np.meshgrid(z, z, indexing="ij")
    ww = np.outer(w, w).ravel()
    X = _one_step(scn, xr.ravel(), xl.ravel())
    mean = ww @ X
    a = X - mean
    cov = np.einsum("p,pi,pj->ij", ww, a, a)
    k3 = np.einsum("p,pi,pj,pk->ijk", ww, a, a, a)
    coef = coefficients(scn.model, "sensor", scn.step)
    mix = Mixture.start(
        np.asarray(scn.initial_pose, float), np.zeros((3, 3)), np.ones(3), skew=True
    )
    mix.step(coef)
    assert mix.kappa is not None and len(mix.w) == 1
    np.testing.assert_allclose(mix.mu[0], mean, rtol=0, atol=1e-13)
    np.testing.assert_allclose(mix.cov[0], cov, rtol=1e-9, atol=1e-12 * np.abs(cov).max())
    # the third cumulant: kappa_y,theta,theta ~ 1e-4 is the large one
    np.testing.assert_allclose(mix.kappa[0], k3, rtol=1e-7, atol=1e-10 * np.abs(k3).max())
    assert k3[1, 2, 2] > 0.0


def _random_component(seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 3))
    k = rng.normal(size=(3, 3, 3)) * 0.05
    k = sum(
        k.transpose(p) for p in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0))
    )
    return 0.3, rng.normal(size=3), A @ A.T + 0.1 * np.eye(3), k / 6.0


def _three_moments(w, mu, cov, kappa):
    m = w @ mu / w.sum()
    d = mu - m
    c = (np.einsum("k,kij->ij", w, cov) + np.einsum("k,ki,kj->ij", w, d, d)) / w.sum()
    s = np.einsum("k,ka,kbc->abc", w, d, cov)
    t = np.einsum("k,kabc->abc", w, kappa) + np.einsum("k,ka,kb,kc->abc", w, d, d, d)
    t = t + s + s.transpose(1, 0, 2) + s.transpose(1, 2, 0)
    return w.sum(), m, c, t / w.sum()


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_skewed_split_keeps_three_moments_and_merges_back(axis):
    w, mu, cov, kappa = _random_component(axis)
    lam, V = np.linalg.eigh(cov)
    v = V[:, axis]
    kappa = kappa + 0.6 * lam[axis] ** 1.5 * np.einsum("a,b,c->abc", v, v, v)
    ws, ms, cs, ks = split_skewed(w, mu, cov, kappa, axis)
    assert np.all(ws > 0)
    # the skewness along the split axis moves into the children's means and weights
    m3 = np.einsum("abc,a,b,c->", kappa, v, v, v) / lam[axis] ** 1.5
    assert 0.05 < abs(m3) < M3_MAX
    np.testing.assert_allclose(np.einsum("kabc,a,b,c->k", ks, v, v, v), 0.0, atol=1e-13)
    assert (ws[2] - ws[0]) * m3 < 0  # the longer tail has the smaller weight
    got = _three_moments(ws, ms, cs, ks)
    for a, b in zip(got, (w, mu, cov, kappa), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    # merging the children back, two then the third, gives the parent
    w2, m2, c2 = merge_pairs(ws[:1], ms[:1], cs[:1], ws[1:2], ms[1:2], cs[1:2])
    k2 = merge_kappa(ws[:1], ms[:1], cs[:1], ks[:1], ws[1:2], ms[1:2], cs[1:2], ks[1:2])
    w3, m3, c3 = merge_pairs(w2, m2, c2, ws[2:], ms[2:], cs[2:])
    k3 = merge_kappa(w2, m2, c2, k2, ws[2:], ms[2:], cs[2:], ks[2:])
    for a, b in zip((w3[0], m3[0], c3[0], k3[0]), (w, mu, cov, kappa), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    # no skewness: the symmetric split
    for a, b in zip(
        split_skewed(w, mu, cov, np.zeros((3, 3, 3)), axis)[:3],
        split_along(w, mu, cov, axis),
        strict=True,
    ):
        np.testing.assert_allclose(a, b, rtol=1e-15, atol=1e-15)


@pytest.mark.parametrize(
    ("scn", "model"),
    [(FIG3, "sde"), (FIG3, "sensor"), (EXP, "sde")],
    ids=["fig3-sde", "fig3-sensor-linear", "exp-sde"],
)
def test_gaussian_noise_leaves_the_mixture_unchanged(scn, model):
    scn = scn.replace(duration=1.5)
    coef = coefficients(scn.model, model, scn.step)
    assert coef.skewness is None
    sol = closure_moments(scn, model, "mixture")
    # the Gaussian sum without any third cumulant, stepped by hand
    mix = Mixture.start(np.asarray(scn.initial_pose, float), np.zeros((3, 3)), np.ones(3))
    for k in range(scn.n_steps):
        mix.step(coef)
        m, c = mix.moments()
        np.testing.assert_array_equal(sol.mean[k + 1], m)
        np.testing.assert_array_equal(sol.cov[k + 1], c)
    assert mix.kappa is None and len(mix.w) > 1  # it has split
    assert coefficients(EXP.model, "sensor", EXP.step).skewness is not None


@pytest.mark.slow
def test_the_skewed_mixture_stays_in_the_band_where_gaussian_components_leave():
    scn = EXP.replace(duration=3.0)
    ens = simulate_ensemble(scn, 20000, "sensor", seed=5)
    rho = band_correlations(ens)  # z as the reports choose it

    def band(sol):
        return ensemble_in_band(ens, sol, rho)

    skewed = band(closure_moments(scn, "sensor", "mixture"))
    assert skewed.first_exit_time is None, (skewed.entry, skewed.first_exit_time)
    # the third cumulant, not the splitting, carries the skew: with the coarse split of
    # before (bend 0.3, not 0.02), which leaves the components to bend 15x longer, too
    # (the fine split alone hides a dropped drift share of kappa: benchmarks/mutants.py)
    coarse = band(closure_moments(scn, "sensor", "mixture", bend=0.3))
    assert coarse.first_exit_time is None, (coarse.entry, coarse.first_exit_time)
    # the same Gaussian sum without the third cumulant leaves on cov_yy
    gaussian = band(closure_moments(scn, "sensor", "mixture", skew=False))
    assert gaussian.first_exit_time is not None and gaussian.first_exit_time < 0.6
    assert gaussian.entry == "cov_yy"
