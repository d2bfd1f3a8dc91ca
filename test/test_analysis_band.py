# SPDX-License-Identifier: Apache-2.0
"""The in-band test: calibrated on an exact "theory", and sharp on a wrong one.

Calibration (closures.md section 4): one random half of a large seeded ensemble is the
"theory" of the other half (its standard errors added in quadrature), so any exit is a
false alarm.  Over many random halvings the family-wise exit rate at z = 3.5 must be
about the nominal 5 % (the 95 % quantile of max |z| over 9 entries and 10 s is
3.44-3.49), and the rates at z = 2.5 and 3 about 50 % and 20 %.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from braitenberg_ros.analysis.band import in_band
from braitenberg_ros.engines import EnsembleStats, simulate_ensemble
from braitenberg_ros.model import load_scenario

CONFIG = Path(__file__).resolve().parents[1] / "config"
FIG3 = load_scenario(CONFIG / "fig3_moments.yaml")


@pytest.fixture(scope="module")
def fig3_paths():
    res = simulate_ensemble(FIG3, 4000, "sde", seed=21, record_every=20, keep_paths=4000)
    return res.t, res.paths.transpose(1, 2, 0)  # (T, 3, n)


def _test(t, a, b, z, relative=0.0):
    return in_band(t, FIG3.step, b.n, b.mean, b.cov, b.mean_se, b.cov_se, a.mean, a.cov,
                   theory_mean_se=a.mean_se, theory_cov_se=a.cov_se, z=z, relative=relative)


@pytest.mark.slow
def test_exact_theory_leaves_the_band_at_the_nominal_family_wise_rate(fig3_paths):
    t, traj = fig3_paths
    n = traj.shape[2]
    rng = np.random.default_rng(0)
    reps = 200
    exits = {2.5: 0, 3.0: 0, 3.5: 0}
    for _ in range(reps):
        perm = rng.permutation(n)
        a = EnsembleStats.from_paths(traj[:, :, perm[: n // 2]])
        b = EnsembleStats.from_paths(traj[:, :, perm[n // 2 :]])
        zmax = _test(t, a, b, 3.5).max_abs_z
        for z in exits:
            exits[z] += zmax > z
    rate = {z: k / reps for z, k in exits.items()}
    print("family-wise exit rates of an exact theory:", rate)
    # binomial SE of a rate p from 200 trials: sqrt(p (1 - p) / 200) <= 3.5 %
    assert 0.005 <= rate[3.5] <= 0.12, rate
    assert 0.08 <= rate[3.0] <= 0.34, rate
    assert 0.3 <= rate[2.5] <= 0.7, rate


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
