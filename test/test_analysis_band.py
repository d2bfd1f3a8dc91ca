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

from pathlib import Path

import numpy as np
import pytest

from braitenberg_ros.analysis.band import band_z, family_z, half_split_scores, in_band
from braitenberg_ros.engines import EnsembleStats, simulate_ensemble
from braitenberg_ros.model import load_scenario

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


@pytest.mark.slow
def test_exact_theory_leaves_the_band_at_most_at_the_nominal_family_wise_rate(fig3_report):
    # the test as the reports use it: every step from t0, the default z, with and
    # without the 10 % allowance (Fig. 3 is the conservative end, docs/theory.md)
    t, traj, st = fig3_report
    rows = t >= 0.1 - 1e-12
    reps = 200
    scores = half_split_scores(traj, reps, np.random.default_rng(0), relative=(0.0, 0.1), rows=rows)
    z0 = family_z(int(rows.sum()), 9)
    ratio = np.stack(
        [
            0.1 * np.abs(st.cov[rows, i, j]) / (2 * st.cov_se[rows, i, j])
            for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
        ],
        axis=1,
    )
    z1, entries = band_z(ratio)
    assert 3.0 < entries < 9.0 and z1 < z0
    rate0, rate1 = np.mean(scores[0] > z0), np.mean(scores[1] > z1)
    print(
        f"family-wise false exits: {rate0:.3f} (z = {z0:.2f}), with the allowance "
        f"{rate1:.3f} (z = {z1:.2f})"
    )
    # binomial SE of a 5 % rate from 200 trials: 1.5 %
    assert rate0 <= 0.10 and rate1 <= 0.10, (rate0, rate1)
    # and the fixed z = 3.5 on this grid, without the allowance, is above its level
    assert np.mean(scores[0] > 3.5) > rate0
    assert np.mean(scores[0] > 2.5) >= 0.3  # the test has power: half the splits at 2.5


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
