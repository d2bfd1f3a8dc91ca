# SPDX-License-Identifier: Apache-2.0
"""Constant stimulus: exact heading variance, mean and covariance vs seeded Monte Carlo.

The Monte Carlo runs the real SDE model (``simulate_ensemble`` with injected noise, through
the coupled-run helper :mod:`coupled_mc`).  In a constant stimulus theta is a Brownian motion
with constant coefficients, so Euler-Maruyama is exact for theta (tolerance 4 SE only);
for the position the Euler step bias is estimated by a coupled run at step 2h with the same
noise.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from coupled_mc import coupled_samples

from braitenberg_ros.model import load_scenario
from braitenberg_ros.theory import ConstantTheory, moment_equations, scalar_results
from braitenberg_ros.theory.constant import _e1, _e2, _e3, _e4

CONFIG = Path(__file__).resolve().parents[1] / "config"


def _constant(**kw):
    base = load_scenario(CONFIG / "fig2a_additive.yaml")
    flat = {
        "stimulus.type": "constant",
        "stimulus.value": 0.5,
        "noise.sigma0": 0.2,
        "duration": 5.0,
    }
    flat.update(kw)
    return base.replace(**flat)


def test_rejects_non_constant_stimulus():
    with pytest.raises(ValueError, match="constant"):
        ConstantTheory.from_scenario(load_scenario(CONFIG / "fig3_moments.yaml"))


def test_coefficients():
    sc = _constant()
    ct = ConstantTheory.from_scenario(sc)
    # F = 1 - 0.5, F' sigma = -1 * 0.2, d = 0.5
    assert ct.speed == pytest.approx(0.5)
    assert ct.diffusion == pytest.approx(0.2**2 / 0.5**2)
    np.testing.assert_allclose(ct.heading_variance([0.0, 2.0]), [0.0, 2 * 0.16 * 2.0])
    assert scalar_results(sc) == {"heading_diffusion_coefficient": pytest.approx(0.16)}
    # nonlinear connection and state-dependent noise: D1 = F'(s0) sigma(s0)
    sc2 = _constant(
        **{
            "connection.type": "exponential",
            "connection.a0": 1.0,
            "connection.scale": 2.0,
            "noise.type": "vanishing",
            "noise.s_zero": 1.0,
        }
    )
    ct2 = ConstantTheory.from_scenario(sc2)
    fp = -np.exp(-0.25) / 2.0
    assert ct2.diffusion == pytest.approx((fp * 0.2 * 0.5 / 0.5) ** 2)
    assert ct2.speed == pytest.approx(np.exp(-0.25))


def test_series_branches_match_closed_forms():
    x = np.array([1e-8, 1e-4, 0.01, 0.049999999, 0.050000001, 0.3, 3.0, 40.0])
    xs = x[x > 0.02]  # closed forms are well conditioned here
    np.testing.assert_allclose(_e1(xs), (1 - np.exp(-xs)) / xs, rtol=1e-12)
    np.testing.assert_allclose(_e2(xs), (xs - 1 + np.exp(-xs)) / xs**2, rtol=1e-10)
    np.testing.assert_allclose(_e3(xs), (1 - np.exp(-xs) * (1 + xs)) / xs**2, rtol=1e-10)
    np.testing.assert_allclose(
        _e4(xs), ((1 - np.exp(-xs)) - (1 - np.exp(-4 * xs)) / 4) / xs**2, rtol=1e-10
    )
    # limits at x -> 0: 1, 1/2, 1/2, 3/2
    np.testing.assert_allclose(
        [f(np.array([1e-12]))[0] for f in (_e1, _e2, _e3, _e4)], [1.0, 0.5, 0.5, 1.5], rtol=1e-10
    )


def test_noiseless_limit_is_the_straight_line():
    sc = _constant(**{"noise.sigma0": 0.0})
    ct = ConstantTheory.from_scenario(sc)
    t = np.linspace(0, 5, 6)
    x0, y0, th0 = sc.initial_pose
    np.testing.assert_allclose(
        ct.mean_position(t),
        np.column_stack([x0 + 0.5 * t * np.cos(th0), y0 + 0.5 * t * np.sin(th0)]),
        atol=1e-14,
    )
    np.testing.assert_allclose(ct.covariance(t), 0.0, atol=1e-14)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["linear_additive", "exponential_vanishing"])
def test_against_monte_carlo(kind):
    if kind == "linear_additive":
        sc = _constant()
    else:
        sc = _constant(
            **{
                "connection.type": "exponential",
                "connection.a0": 1.0,
                "connection.scale": 0.5,
                "noise.type": "vanishing",
                "noise.sigma0": 0.6,
                "noise.s_zero": 1.0,
            }
        )
    ct = ConstantTheory.from_scenario(sc)
    t_rec = [0.5, 2.0, 5.0]
    n = 20000
    a, b = coupled_samples(sc, n, seed=99, t_rec=t_rec)
    mean = ct.mean(t_rec)
    cov = ct.covariance(t_rec)
    assert ct.diffusion * 5.0 > 0.5  # the heading decorrelates: a real test of e^{-D t}
    for j, t in enumerate(t_rec):
        X, Y = a[t], b[t]
        # heading variance: exact in the discretisation, 4 SE only
        v = X[2].var()
        se_v = np.sqrt(np.mean((X[2] - X[2].mean()) ** 4) - v**2) / np.sqrt(n)
        assert abs(v - ct.heading_variance(t)) < 4 * se_v, (t, v, ct.heading_variance(t))
        # mean pose
        m = X.mean(axis=1)
        se = X.std(axis=1) / np.sqrt(n)
        bias = np.abs(m - Y.mean(axis=1))
        assert np.all(np.abs(m - mean[j]) < 4 * se + 2 * bias + 1e-12), (t, m, mean[j], se)
        # full covariance (products of centred samples; SE from their spread)
        d = X - m[:, None]
        dY = Y - Y.mean(axis=1)[:, None]
        for p in range(3):
            for q in range(p, 3):
                prod = d[p] * d[q]
                est, se_c = prod.mean(), prod.std() / np.sqrt(n)
                bias_c = abs(est - (dY[p] * dY[q]).mean())
                assert abs(est - cov[j, p, q]) < 4 * se_c + 2 * bias_c, (
                    t,
                    p,
                    q,
                    est,
                    cov[j, p, q],
                    se_c,
                )


def test_moment_closure_is_exact_for_theta_only():
    # theta is linear with constant noise: mu_theta and Sigma_thth of the moment equations
    # are exact; the position uses cos/sin of theta, so its closure is only O((D t)^2).
    sc = _constant()
    ct = ConstantTheory.from_scenario(sc)
    t = np.array([0.0, 0.1, 0.5, 2.0])
    ms = moment_equations(sc, t)
    assert ms.success
    np.testing.assert_allclose(ms.cov[:, 2, 2], ct.heading_variance(t), rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(ms.mean[:, 2], sc.initial_pose[2], atol=1e-10)
    x = ct.diffusion * t
    err = np.linalg.norm(ms.mean[:, :2] - ct.mean_position(t), axis=1)
    assert err[1] < ct.speed * t[1] * x[1] ** 2  # second-order agreement at small D t
    assert err[-1] > 1e-3  # ... but not exact
