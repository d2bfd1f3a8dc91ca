# SPDX-License-Identifier: Apache-2.0
"""The in-band test: calibrated on an exact "theory", and sharp on a wrong one.

Calibration: one random half of a seeded ensemble is the "theory" of the other half (its
standard errors added in quadrature), so any exit is a false alarm.  Over 200 random
halvings of 4 000 paths the family-wise exit rate of the test *as the reports use it*
(every step of 0.01 s from t0 = 0.1 s, the default z, with and without the 10 %
allowance) must not exceed its nominal 5 % by more than the binomial noise;
``benchmarks/calibrate_band.py`` measures it at 15 000 paths on several scenarios.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from scipy.special import ndtr, ndtri

from braitenberg_ros.analysis.band import (
    ALPHA,
    ENTRIES,
    PAIRS,
    clump_fraction,
    family_level,
    family_z,
    half_split_scores,
    in_band,
    neighbour_correlations,
    neighbour_z,
)
from braitenberg_ros.analysis.report import band_correlations
from braitenberg_ros.engines import EnsembleStats, simulate_ensemble
from braitenberg_ros.model import load_scenario
from braitenberg_ros.theory import coefficients
from braitenberg_ros.theory.coefficients import Coefficients

CONFIG = Path(__file__).resolve().parents[1] / "config"
FIG3 = load_scenario(CONFIG / "fig3_moments.yaml")


@pytest.fixture(scope="module")
def fig3_paths():
    res = simulate_ensemble(FIG3, 4000, "sde", seed=21, record_every=20, keep_paths=4000)
    return res.t, res.paths.transpose(1, 2, 0)  # (T, 3, n)


@pytest.fixture(scope="module")
def fig3_report():
    res = simulate_ensemble(FIG3, 4000, "sde", seed=22, keep_paths=4000)
    return res.t, np.ascontiguousarray(res.paths.transpose(1, 2, 0)), res.stats


def _test(t, a, b, z, relative=0.0):
    return in_band(
        t,
        FIG3.step,
        b.n,
        b.mean,
        b.cov,
        b.mean_se,
        b.cov_se,
        a.mean,
        a.cov,
        theory_mean_se=a.mean_se,
        theory_cov_se=a.cov_se,
        z=z,
        relative=relative,
    )


def test_the_calibration_scores_are_the_band_test_itself(fig3_paths):
    # half_split_scores is the smallest z at which in_band would keep half A in band
    t, traj = fig3_paths
    n = traj.shape[2]
    for rel in (0.0, 0.1):
        score = half_split_scores(
            traj, 1, np.random.default_rng(1), relative=(rel,), rows=t >= 0.1 - 1e-12
        )[0, 0]
        perm = np.random.default_rng(1).permutation(n)
        a = EnsembleStats.from_paths(traj[:, :, perm[: n // 2]])
        b = EnsembleStats.from_paths(traj[:, :, perm[n // 2 :]])
        # the scores take the fourth moments about the whole ensemble's mean: O(1/n)
        assert _test(t, a, b, score * (1 - 2e-3), rel).first_exit_time is not None
        assert _test(t, a, b, score * (1 + 2e-3), rel).first_exit_time is None


def _allowance_in_se(st, rows):
    # the 10 % allowance in SEs of the difference of two halves (SE(half) = sqrt(2) SE)
    ratio = np.zeros((int(rows.sum()), 9))
    for e, (i, j) in enumerate(PAIRS):
        ratio[:, 3 + e] = 0.1 * np.abs(st.cov[rows, i, j]) / (2 * st.cov_se[rows, i, j])
    return ratio


@pytest.mark.slow
def test_exact_theory_leaves_the_band_at_the_nominal_family_wise_rate(fig3_report):
    # the test as the reports use it: every step from t0, z from Fig. 3's own neighbour
    # correlations, with and without the 10 % allowance
    t, traj, st = fig3_report
    rows = t >= 0.1 - 1e-12
    reps = 200
    scores = half_split_scores(traj, reps, np.random.default_rng(0), relative=(0.0, 0.1), rows=rows)
    coef = coefficients(FIG3.model, "sde", FIG3.step)
    rho = neighbour_correlations(coef, t[rows], st.mean[rows], st.cov[rows], st.cov_se[rows], st.n)
    ratio = _allowance_in_se(st, rows)
    z0, m0 = neighbour_z(rho)
    z1, m1 = neighbour_z(rho, ratio)
    assert z1 < z0 and m1 < m0 < int(rows.sum()) * 9
    rate0, rate1 = np.mean(scores[0] > z0), np.mean(scores[1] > z1)
    print(
        f"family-wise false exits: {rate0:.3f} (z = {z0:.2f}), with the allowance "
        f"{rate1:.3f} (z = {z1:.2f})"
    )
    # binomial SE of a 5 % rate from 200 trials: 1.5 %; within 3 SE on either side
    # (the rule in times and entries alone was at 2 % here: too conservative)
    assert 0.005 < rate0 <= 0.10 and 0.005 < rate1 <= 0.10, (rate0, rate1)
    assert family_z(int(rows.sum()), 9) > z0 + 0.1
    # and the fixed z = 3.5 on this grid, without the allowance, is above its level
    assert np.mean(scores[0] > 3.5) > rate0
    assert np.mean(scores[0] > 2.5) >= 0.3  # the test has power: half the splits at 2.5


def test_the_rule_is_sidak_over_all_tests_for_independent_times_and_over_entries_for_equal():
    T, E, z = 300, 9, 3.7
    p = 2 * ndtr(-z)
    independent = family_level(z, np.zeros((T - 1, E)))
    assert independent == pytest.approx(-np.expm1(T * E * np.log1p(-p)), rel=1e-12)
    same = family_level(z, np.ones((T - 1, E)))
    assert same == pytest.approx(-np.expm1(E * np.log1p(-p)), rel=1e-12)
    # NaN (an entry without variance) and negative correlations count as independent
    assert family_level(z, np.full((T - 1, E), np.nan)) == pytest.approx(independent, rel=1e-12)
    assert family_level(z, np.full((T - 1, E), -0.5)) == pytest.approx(independent, rel=1e-12)

    def sidak(m):
        return float(ndtri(1 - 0.5 * -np.expm1(np.log1p(-ALPHA) / m)))

    z_ind, m_ind = neighbour_z(np.zeros((T - 1, E)))
    assert z_ind == pytest.approx(sidak(T * E), abs=1e-5) and m_ind == pytest.approx(T * E, 1e-3)
    z_one, m_one = neighbour_z(np.ones((T - 1, E)))
    assert z_one == pytest.approx(sidak(E), abs=1e-5) and m_one == pytest.approx(E, rel=1e-3)
    # in between, monotone in the correlation
    zs = [neighbour_z(np.full((T - 1, E), r))[0] for r in (0.0, 0.9, 0.999, 0.99999, 1.0)]
    assert all(a > b for a, b in itertools.pairwise(zs)), zs
    # an allowance of many SEs on the covariances leaves the three means
    ratio = np.zeros((T, E))
    ratio[:, 3:] = 50.0
    assert neighbour_z(np.zeros((T - 1, E)), ratio)[0] == pytest.approx(sidak(3 * T), abs=1e-5)


def test_clump_fraction_limits_and_siegmunds_series():
    assert clump_fraction(np.array([np.inf]))[0] == 1.0
    assert clump_fraction(np.array([0.0]))[0] == 0.0
    x = np.array([1e-3, 1e-2])
    np.testing.assert_allclose(clump_fraction(x) / (x**2 / 2), 1.0, atol=0.01)
    # g = x^2 nu(x) / 2, nu(x) = 2 x^-2 exp(-2 sum_n Phi(-x sqrt(n) / 2) / n): within 2.5 %
    n = np.arange(1, 400001)
    for v in (0.05, 0.5, 1.0, 2.0, 4.0):
        series = np.exp(-2 * np.sum(ndtr(-v * np.sqrt(n) / 2) / n))
        assert clump_fraction(np.array([v]))[0] == pytest.approx(series, rel=0.025), v


def _constant_coefficients(h, drift):
    g = np.array([[0.3, 0.0], [0.0, 0.2], [0.1, -0.1]])

    def evaluate(X):
        return drift(X), np.broadcast_to(g, (len(X), 3, 2)).copy()

    return Coefficients("sde", h, evaluate), g @ g.T


def test_neighbour_correlations_are_exact_for_a_linear_gaussian_process():
    # dX = -lam X dt + G dW: the EM map is linear, the law Gaussian, so the cross-time
    # covariance (1 - lam h)^m Sigma_t and the Gaussian formulas are exact
    h, lam = 0.01, 0.7
    coef, N = _constant_coefficients(h, lambda X: -lam * X)
    steps = 600
    cov = np.zeros((steps + 1, 3, 3))
    for k in range(steps):
        cov[k + 1] = (1 - lam * h) ** 2 * cov[k] + h * N
    t = h * np.arange(steps + 1)
    for every in (1, 7):
        rows = np.arange(10, steps + 1, every)
        rho = neighbour_correlations(coef, t[rows], np.zeros((len(rows), 3)), cov[rows])
        S, S2 = cov[rows[:-1]], cov[rows[1:]]
        C = (1 - lam * h) ** every * S
        for e, name in enumerate(ENTRIES):
            if e < 3:
                want = C[:, e, e] / np.sqrt(S[:, e, e] * S2[:, e, e])
            else:
                a, b = PAIRS[e - 3]
                want = (C[:, a, a] * C[:, b, b] + C[:, a, b] ** 2) / np.sqrt(
                    (S[:, a, a] * S[:, b, b] + S[:, a, b] ** 2)
                    * (S2[:, a, a] * S2[:, b, b] + S2[:, a, b] ** 2)
                )
            np.testing.assert_allclose(1 - rho[:, e], 1 - want, rtol=1e-6, err_msg=name)
        # Gaussian fourth moments in the data's SEs leave the covariances' unscaled
        n = 1000
        se = np.zeros_like(cov[rows])
        for a, b in PAIRS:
            v = cov[rows, a, a] * cov[rows, b, b] + cov[rows, a, b] ** 2
            se[:, a, b] = se[:, b, a] = np.sqrt(v / n)
        scaled = neighbour_correlations(coef, t[rows], np.zeros((len(rows), 3)), cov[rows], se, n)
        np.testing.assert_allclose(1 - scaled, 1 - rho, rtol=1e-9)
        # a law with half the Gaussian variance of a_i a_j: 1 - Corr twice as large
        half = neighbour_correlations(
            coef, t[rows], np.zeros((len(rows), 3)), cov[rows], se / np.sqrt(2), n
        )
        np.testing.assert_allclose(1 - half[:, 3:], 2 * (1 - rho[:, 3:]), rtol=1e-9)
        np.testing.assert_allclose(half[:, :3], rho[:, :3], rtol=1e-12)


def test_the_models_neighbour_correlations_give_the_paths_z(fig3_paths):
    # the z of the rule from the model's correlations and from those measured on the
    # paths (Corr over paths of a_i(t), a_i(t') and of a_i a_j) agree: Fig. 3, 0.2 s grid
    t, traj = fig3_paths
    st = EnsembleStats.from_paths(traj)
    rows = t >= 0.1 - 1e-12
    coef = coefficients(FIG3.model, "sde", FIG3.step)
    rho = neighbour_correlations(coef, t[rows], st.mean[rows], st.cov[rows], st.cov_se[rows], st.n)
    x = traj[rows]
    a = x - x.mean(axis=2, keepdims=True)
    q = np.concatenate([a, np.stack([a[:, i] * a[:, j] for i, j in PAIRS], axis=1)], axis=1)
    q = q - q.mean(axis=2, keepdims=True)
    num = np.sum(q[:-1] * q[1:], axis=2)
    paths = num / np.sqrt(np.sum(q[:-1] ** 2, axis=2) * np.sum(q[1:] ** 2, axis=2))
    z_model, z_paths = neighbour_z(rho)[0], neighbour_z(paths)[0]
    print(f"z from the model {z_model:.3f}, from the paths {z_paths:.3f}")
    assert z_model == pytest.approx(z_paths, abs=0.05)


def test_in_band_states_the_rule_and_uses_only_tested_neighbours(fig3_paths):
    t, traj = fig3_paths
    st = EnsembleStats.from_paths(traj)
    rows = t >= 0.1 - 1e-12
    coef = coefficients(FIG3.model, "sde", FIG3.step)
    rho = neighbour_correlations(coef, t, st.mean, st.cov, st.cov_se, st.n)
    res = in_band(t, FIG3.step, st.n, st.mean, st.cov, st.mean_se, st.cov_se, st.mean, st.cov)
    assert res.rule == "times" and res.effective_tests is None
    res = in_band(
        t, FIG3.step, st.n, st.mean, st.cov, st.mean_se, st.cov_se, st.mean, st.cov, rho=rho
    )
    pairs = rows[:-1] & rows[1:]
    se = np.concatenate([st.mean_se, np.stack([st.cov_se[:, i, j] for i, j in PAIRS], 1)], 1)
    d = np.stack([st.cov[:, i, j] for i, j in PAIRS], 1)
    ratio = np.zeros((len(t), 9))
    ratio[:, 3:] = 0.1 * np.abs(d) / (se[:, 3:] + 1e-9 * (1 + np.abs(d)))
    z, m = neighbour_z(rho[pairs], ratio[rows])
    assert res.rule == "neighbour" and res.z == pytest.approx(z, abs=1e-9)
    assert res.effective_tests == pytest.approx(m, abs=0.01)
    assert res.min_neighbour_correlation == pytest.approx(np.nanmin(rho[pairs]), abs=1e-6)
    assert res.as_dict()["rule"] == "neighbour"


def test_band_correlations_of_a_report_ensemble():
    ens = simulate_ensemble(FIG3.replace(duration=1.0), 200, "sensor", seed=3)
    rho = band_correlations(ens)  # the sensor model's coefficients for sensor paths
    assert rho.shape == (len(ens.t) - 1, 9)
    late = ens.t[1:] >= 0.1
    assert np.all((rho[late] > 0.5) & (rho[late] < 1.0))


def test_a_wrong_theory_leaves_and_names_the_entry(fig3_paths):
    t, traj = fig3_paths
    st = EnsembleStats.from_paths(traj)
    mean, cov = st.mean.copy(), st.cov.copy()
    late = t >= 2.0
    mean[late, 1] += 6 * st.mean_se[late, 1]  # mean_y off by 6 SE from t = 2 s
    res = in_band(t, FIG3.step, st.n, st.mean, st.cov, st.mean_se, st.cov_se, mean, cov)
    assert res.first_exit_time == pytest.approx(t[late][0])
    assert res.entry == "mean_y"
    cov2 = st.cov.copy()
    cov2[late, 0, 2] *= 1.1 + 4 * st.cov_se[late, 0, 2] / np.abs(st.cov[late, 0, 2])
    res = in_band(t, FIG3.step, st.n, st.mean, st.cov, st.mean_se, st.cov_se, st.mean, cov2)
    assert res.first_exit_time == pytest.approx(t[late][0]) and res.entry == "cov_xtheta"
    exact = in_band(t, FIG3.step, st.n, st.mean, st.cov, st.mean_se, st.cov_se, st.mean, st.cov)
    assert exact.first_exit_time is None and exact.time_in_band == pytest.approx(t[-1])
    assert exact.t0 == pytest.approx(0.1)


def test_in_band_starts_testing_at_max_10h_and_0_1s(fig3_paths):
    t, traj = fig3_paths
    st = EnsembleStats.from_paths(traj)
    mean = st.mean.copy()
    mean[t < 0.1, 0] += 1.0  # wildly off before t0 = 0.1 s: not tested
    res = in_band(t, FIG3.step, st.n, st.mean, st.cov, st.mean_se, st.cov_se, mean, st.cov)
    assert res.first_exit_time is None
    res = in_band(t, 0.05, st.n, st.mean, st.cov, st.mean_se, st.cov_se, mean, st.cov)
    assert res.t0 == pytest.approx(0.5)
