# SPDX-License-Identifier: Apache-2.0
"""Closures on the EM moment map against exact results, first principles and Monte Carlo.

* One step from a point mass: the exact one-step mean and covariance, read off the
  model's own step functions (SDE and sensor model, linear F: X' is affine in the noise;
  exponential F: a 2-d Gauss--Hermite integral of ``sensor_step``), to round-off.
* Constant stimulus: the exact Var theta(t) = 2 F'^2 sigma^2 t / d^2 for every closure.
* Linear F, additive noise, linear stimulus: the sensor-model theory equals the SDE-model
  theory to round-off.
* ``taylor`` on the map tends to the continuous corrected (13)-(14) at order 1 in h.
* A split keeps the mixture's mean and covariance to round-off.
* Fig. 4a (heading up the gradient): every closure stays in the Monte Carlo band of
  15 000 paths for the whole run; Fig. 3: the mixture outlasts the unscented closure.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.polynomial.hermite_e import hermegauss

from braitenberg_ros.analysis.band import in_band
from braitenberg_ros.analysis.report import band_correlations, ensemble_in_band
from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import load_scenario, sde_step, sensor_step
from braitenberg_ros.theory import ConstantTheory, moment_equations
from braitenberg_ros.theory.coefficients import ClosureError, coefficients
from braitenberg_ros.theory.mixture import (
    K_MAX,
    MAX_SPLITS,
    Mixture,
    merge_pairs,
    split_along,
    split_cap,
    split_component,
)
from braitenberg_ros.theory.propagate import CLOSURES, closure_moments

CONFIG = Path(__file__).resolve().parents[1] / "config"
FIG3 = load_scenario(CONFIG / "fig3_moments.yaml")
FIG4A = load_scenario(CONFIG / "fig4a_gradient_up.yaml")
STEPS = {"sde": sde_step, "sensor": sensor_step}


def _one_step(scn, model, xi_r, xi_l):
    state = np.stack([np.full(np.shape(xi_r), v) for v in scn.initial_pose])
    return STEPS[model](scn.model, scn.step, state, np.stack([xi_r, xi_l])).T


@pytest.mark.parametrize("closure", CLOSURES)
@pytest.mark.parametrize("model", ["sde", "sensor"])
def test_one_step_from_a_point_mass_is_exact(model, closure):
    scn = FIG3.replace(duration=0.01)
    # X' is affine in the noise for these models: X' = X(0) + sqrt(h) G xi
    x0 = _one_step(scn, model, np.zeros(1), np.zeros(1))[0]
    G = np.stack(
        [
            _one_step(scn, model, np.ones(1), np.zeros(1))[0] - x0,
            _one_step(scn, model, np.zeros(1), np.ones(1))[0] - x0,
        ],
        axis=1,
    )
    sol = closure_moments(scn, model, closure)
    np.testing.assert_allclose(sol.mean[1], x0, rtol=0, atol=1e-14)
    # the reference differences X(e) - X(0) carry round-off eps |X| ~ 7e-16 m
    np.testing.assert_allclose(sol.cov[1], G @ G.T, rtol=1e-12, atol=1e-12 * np.abs(G).max() ** 2)


def test_one_step_of_the_sensor_model_with_exponential_f_is_exact():
    # the lognormal Fbar and g^2 against a 2-d Gauss-Hermite integral of sensor_step itself
    scn = FIG3.replace(
        **{
            "connection.type": "exponential",
            "connection.a0": 1.0,
            "connection.scale": 0.5,
            "noise.sigma0": 0.03,
            "duration": 0.01,
        }
    )
    z, w = hermegauss(60)
    w = w / w.sum()
    xr, xl = np.meshgrid(z, z, indexing="ij")
    ww = np.outer(w, w).ravel()
    X = _one_step(scn, "sensor", xr.ravel(), xl.ravel())
    mean = ww @ X
    cov = np.einsum("p,pi,pj->ij", ww, X - mean, X - mean)
    for closure in CLOSURES:
        sol = closure_moments(scn, "sensor", closure)
        np.testing.assert_allclose(sol.mean[1], mean, rtol=0, atol=1e-13)
        # the reference's X - mean cancels at |X| ~ 3 m: round-off ~ 1e-12 of the largest entry
        np.testing.assert_allclose(sol.cov[1], cov, rtol=1e-9, atol=1e-12 * np.abs(cov).max())
    # the bias of E F is real: the mean speed is F(S) exp(sigma^2 / (2 c^2 h)) > F(S)
    noiseless = _one_step(scn, "sensor", np.zeros(1), np.zeros(1))[0]
    assert np.linalg.norm(mean[:2] - scn.initial_pose[:2]) > 1.1 * np.linalg.norm(
        noiseless[:2] - scn.initial_pose[:2]
    )


@pytest.mark.parametrize("closure", CLOSURES)
def test_constant_stimulus_heading_variance_is_exact(closure):
    scn = FIG3.replace(**{"stimulus.type": "constant", "stimulus.value": 0.4, "duration": 3.0})
    exact = ConstantTheory.from_scenario(scn)
    sol = closure_moments(scn, "sde", closure)
    np.testing.assert_allclose(
        sol.cov[:, 2, 2], exact.heading_variance(sol.t), rtol=1e-12, atol=1e-15
    )
    np.testing.assert_allclose(sol.mean[:, 2], scn.initial_pose[2], rtol=0, atol=1e-13)


def test_sensor_theory_equals_sde_theory_for_linear_f_additive_noise_linear_stimulus():
    rng = np.random.default_rng(3)
    X = np.column_stack([rng.uniform(-3, 3, 50), rng.uniform(-3, 3, 50), rng.uniform(-7, 7, 50)])
    f_sde, G_sde = coefficients(FIG4A.model, "sde", FIG4A.step).evaluate(X)
    f_sen, G_sen = coefficients(FIG4A.model, "sensor", FIG4A.step).evaluate(X)
    np.testing.assert_allclose(f_sen, f_sde, rtol=0, atol=1e-14)
    gg = np.einsum("pik,pjk->pij", G_sde, G_sde)
    np.testing.assert_allclose(np.einsum("pik,pjk->pij", G_sen, G_sen), gg, rtol=0, atol=1e-15)
    scn = FIG4A.replace(duration=3.0)
    for closure in CLOSURES:
        a = closure_moments(scn, "sde", closure)
        b = closure_moments(scn, "sensor", closure)
        # taylor's finite-difference Hessian turns the coefficients' 1e-16 differences into
        # eps / s^2 ~ 1.5e-8 relative ones (s = eps^(1/4)); over 300 steps that is ~1e-12
        tol = 1e-11 if closure == "taylor" else 1e-15
        # at the bound (BEND = 0.02: from 0.69 s here) the mixture's capped splits and
        # greedy merges choose among mirror-image components of equal bend or cost, and
        # the coefficients' 1e-16 differences decide the ties: to 1e-15 up to the bound,
        # within 1e-6 (m, rad; m^2 ...) after it (2.8e-7 / 4.9e-7 measured)
        k = int(np.argmax(a.components >= K_MAX)) if a.saturated else len(a.t)
        np.testing.assert_allclose(b.mean[:k], a.mean[:k], rtol=0, atol=tol)
        np.testing.assert_allclose(b.cov[:k], a.cov[:k], rtol=0, atol=tol)
        np.testing.assert_allclose(b.mean, a.mean, rtol=0, atol=1e-6 if a.saturated else tol)
        np.testing.assert_allclose(b.cov, a.cov, rtol=0, atol=1e-6 if a.saturated else tol)


def test_taylor_on_the_map_tends_to_the_continuous_equations_at_order_one():
    scn = FIG3.replace(duration=1.0)
    cont = moment_equations(scn, [0.0, 1.0], rtol=1e-11, atol=1e-14)
    errs = []
    for h in (0.01, 0.005, 0.0025):
        sol = closure_moments(scn, "sde", "taylor", step=h)
        errs.append(
            max(
                np.max(np.abs(sol.mean[-1] - cont.mean[-1])),
                np.max(np.abs(sol.cov[-1] - cont.cov[-1])),
            )
        )
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert errs[0] < 1e-2
    assert all(1.8 < r < 2.2 for r in ratios), (errs, ratios)


def test_a_split_keeps_the_mixture_mean_and_covariance():
    rng = np.random.default_rng(9)
    A = rng.standard_normal((3, 3))
    cov = A @ A.T * np.array([[1.0, 0.5, 2.0]]).T * np.array([[1.0, 0.5, 2.0]])
    cov = 0.5 * (cov + cov.T)
    mu = np.array([-3.0, 1.0, 1.5])
    parts = [split_component(0.7, mu, cov, np.array([0.25, 0.25, 1.0]))]
    parts += [split_along(0.7, mu, cov, j) for j in range(3)]
    for w, m, c in parts:
        mix = Mixture(
            np.concatenate([[0.3], w]),
            np.concatenate([[mu + 1.0], m]),
            np.concatenate([[cov], c]),
            np.ones(3),
        )
        ref = Mixture(
            np.array([0.3, 0.7]), np.stack([mu + 1.0, mu]), np.stack([cov, cov]), np.ones(3)
        )
        got, want = mix.moments(), ref.moments()
        np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-14)
        np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-13)
        assert np.all(np.linalg.eigvalsh(c[0]) > -1e-12)  # children stay valid


def test_a_merge_keeps_the_mixture_mean_and_covariance():
    rng = np.random.default_rng(4)
    A = rng.standard_normal((4, 3, 3))
    cov = A @ A.transpose(0, 2, 1)
    mu = rng.standard_normal((4, 3)) * 3
    w = np.array([0.1, 0.2, 0.3, 0.4])
    ref = Mixture(w, mu, cov, np.ones(3)).moments()
    wm, mm, cm = merge_pairs(w[[0, 2]], mu[[0, 2]], cov[[0, 2]], w[[1, 3]], mu[[1, 3]], cov[[1, 3]])
    got = Mixture(wm, mm, cm, np.ones(3)).moments()
    np.testing.assert_allclose(got[0], ref[0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(got[1], ref[1], rtol=0, atol=1e-13)


def test_the_saturated_mixture_keeps_its_bound_and_its_weights():
    scn = FIG3.replace(duration=4.0)
    for k_max in (9, 27):
        sol = closure_moments(scn, "sde", "mixture", k_max=k_max)
        assert sol.saturated and sol.components.max() <= k_max
    mix = Mixture.start(np.array(scn.initial_pose), np.zeros((3, 3)), np.ones(3), k_max=27)
    coef = coefficients(scn.model, "sde", scn.step)
    for _ in range(scn.n_steps):
        mix.step(coef)
    assert len(mix.w) <= 27 and mix.w.sum() == pytest.approx(1.0, abs=1e-13)
    assert np.all(np.linalg.eigvalsh(mix.cov) > -1e-12)


@pytest.mark.parametrize("cap", [1, None])
def test_at_the_bound_no_more_than_the_cap_split_in_a_step(cap):
    # the cap is a share of the bound (k_max // 8: 30 at 243, 3 at 27); each split makes
    # three children and at most two merged components, all with B = 0 after the step
    assert (split_cap(K_MAX), MAX_SPLITS, split_cap(27), split_cap(5)) == (30, 30, 3, 1)
    scn = FIG3.replace(duration=3.0)
    coef = coefficients(scn.model, "sde", scn.step)
    mix = Mixture.start(
        np.array(scn.initial_pose), np.zeros((3, 3)), np.ones(3), k_max=27, max_splits=cap
    )
    assert mix.max_splits == (3 if cap is None else cap)
    fresh = []
    for _ in range(scn.n_steps):
        was = mix.saturated
        mix.step(coef)
        if was:
            fresh.append(int(np.sum(mix.bent == 0.0)))
    assert fresh and max(fresh) <= 5 * mix.max_splits and max(fresh) > 0
    assert len(mix.w) <= 27 and mix.w.sum() == pytest.approx(1.0, abs=1e-13)


def test_exponential_sensor_noise_beyond_floating_point_is_refused():
    scn = FIG3.replace(
        **{
            "connection.type": "exponential",
            "connection.a0": 1.0,
            "connection.scale": 0.01,
            "noise.sigma0": 0.5,
        }
    )
    with pytest.raises(ClosureError, match="overflows"):
        closure_moments(scn, "sensor", "mixture")
    closure_moments(scn.replace(duration=0.1), "sde", "mixture")  # the SDE model is fine


def _band(scn, ens, sol):
    # the test as the reports apply it: z from the scenario's own neighbour correlations
    assert ens.scenario.step == scn.step
    return ensemble_in_band(ens, sol, band_correlations(ens))


@pytest.mark.slow
def test_fig4a_every_closure_stays_in_band_for_the_whole_run():
    ens = simulate_ensemble(FIG4A, 15000, "sde", seed=5)
    for closure in CLOSURES:
        res = _band(FIG4A, ens, closure_moments(FIG4A, "sde", closure))
        assert res.first_exit_time is None, (closure, res)
        assert res.time_in_band == pytest.approx(FIG4A.duration)


@pytest.mark.slow
def test_fig3_mixture_outlasts_the_unscented_closure():
    scn = FIG3.replace(duration=6.0)
    ens = simulate_ensemble(scn, 15000, "sensor", seed=3)
    uns = _band(scn, ens, closure_moments(scn, "sensor", "unscented"))
    mix = _band(scn, ens, closure_moments(scn, "sensor", "mixture"))
    assert 2.0 < uns.time_in_band < 4.5, uns  # closures.md: 2.9-3.2 s
    assert mix.first_exit_time is None, mix


def test_an_unstable_closure_is_reported_as_diverged_not_raised():
    scn = load_scenario(CONFIG / "fig4b_gradient_down.yaml")
    sol = closure_moments(scn, "sde", "taylor")  # Sigma grows without bound at the unstable heading
    assert sol.diverged_at is not None and 5.0 < sol.diverged_at < scn.duration
    k = round(sol.diverged_at / scn.step)
    assert np.all(np.isfinite(sol.cov[:k])) and np.all(np.isnan(sol.cov[k:]))
    assert closure_moments(scn, "sde", "unscented").diverged_at is None
    # a non-finite theory counts as out of band: the data themselves, NaN from step k on
    st = simulate_ensemble(scn, 200, "sde", seed=1).stats
    mean, cov = st.mean.copy(), st.cov.copy()
    mean[k:], cov[k:] = np.nan, np.nan
    res = in_band(sol.t, scn.step, st.n, st.mean, st.cov, st.mean_se, st.cov_se, mean, cov)
    assert res.first_exit_time == pytest.approx(sol.diverged_at)
    assert res.as_dict()["max_abs_z"] is None
