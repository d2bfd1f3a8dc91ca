# SPDX-License-Identifier: Apache-2.0
"""Fourth-moment statistics: merges equal the direct sums; SE(Sigma_ij) matches its spread."""

from __future__ import annotations

import numpy as np
import pytest

from braitenberg_ros.engines.stats import EnsembleStats


def _direct(traj: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    dev = traj - traj.mean(axis=2, keepdims=True)
    m2 = np.einsum("tip,tjp->tij", dev, dev)
    m3 = np.einsum("tip,tjp->tij", dev**2, dev)
    m4 = np.einsum("tip,tjp->tij", dev**2, dev**2)
    return m2, m3, m4


def test_merged_third_and_fourth_sums_equal_the_direct_ones() -> None:
    rng = np.random.default_rng(5)
    # skewed, correlated, offset data (means far from the spread), in uneven batches
    z = rng.standard_normal((4, 3, 1000))
    traj = np.stack([z[:, 0] + 100.0, z[:, 0] * 0.5 + z[:, 1] ** 2, np.exp(z[:, 2]) - 7.0], 1)
    m2, m3, m4 = _direct(traj)
    merged = EnsembleStats.empty(4)
    for a, b in ((0, 1), (1, 40), (40, 333), (333, 1000)):
        merged = merged.merge(EnsembleStats.from_paths(traj[:, :, a:b]))
    assert merged.n == 1000
    np.testing.assert_allclose(merged.mean, traj.mean(axis=2), rtol=1e-14, atol=1e-12)
    for got, want in ((merged.m2, m2), (merged.m3, m3), (merged.m4, m4)):
        np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-11 * np.abs(want).max())


def test_covariance_standard_error_predicts_the_spread_of_covariances() -> None:
    # 400 independent ensembles of 200 correlated, heavy-tailed paths: the sd of their
    # covariance estimates is what cov_se says (to its own sampling error, ~ 1/sqrt(2*400))
    rng = np.random.default_rng(8)
    reps, n = 400, 200
    A = np.array([[1.0, 0.0, 0.0], [0.6, 0.8, 0.0], [0.2, -0.3, 0.5]])
    covs, ses = [], []
    for _ in range(reps):
        z = rng.standard_t(8, size=(3, n))
        x = A @ z
        st = EnsembleStats.from_paths(x[None])
        covs.append(st.cov[0])
        ses.append(st.cov_se[0])
    spread = np.std(np.array(covs), axis=0, ddof=1)
    predicted = np.sqrt(np.mean(np.array(ses) ** 2, axis=0))
    # the relative SE of a sd from 400 replicates is ~ 3.5 % (more with t tails): 0.2 is > 4 SE
    np.testing.assert_allclose(predicted, spread, rtol=0.2)
    se_mean = EnsembleStats.from_paths((A @ rng.standard_normal((3, n)))[None]).mean_se[0]
    np.testing.assert_allclose(se_mean, np.sqrt(np.diag(A @ A.T) / n), rtol=0.2)


def test_compiled_shift_sums_equal_numpy_bit_for_bit() -> None:
    """The compiled twin (used by merges where numba loads) gives numpy's very bits."""
    pytest.importorskip("numba")
    from braitenberg_ros.engines import stats, stats_compiled

    assert stats_compiled.COMPILED_SHIFT and stats._SHIFT[0] is not stats.shift_sums
    compiled = stats._SHIFT[0]
    rng = np.random.default_rng(7)
    for t_len, n, scale in ((1, 1, 1.0), (33, 256, 1e-6), (1001, 15000, 1e4)):
        args = (
            n,
            rng.normal(size=(t_len, 3)) * scale,
            rng.normal(size=(t_len, 3, 3)),
            rng.normal(size=(t_len, 3, 3)) * scale,
            rng.normal(size=(t_len, 3, 3)),
            rng.normal(size=(t_len, 3)) * scale,
        )
        for want, got in zip(stats.shift_sums(*args), compiled(*args), strict=True):
            np.testing.assert_array_equal(got, want)
    # a merge is the same whichever implementation a process has
    a = EnsembleStats.from_paths(rng.normal(size=(50, 3, 40)))
    b = EnsembleStats.from_paths(rng.normal(size=(50, 3, 70)) + 3.0)
    fast = a.merge(b)
    try:
        stats._SHIFT[0] = stats.shift_sums
        slow = a.merge(b)
    finally:
        stats._SHIFT[0] = compiled
    for f in ("mean", "m2", "m3", "m4"):
        np.testing.assert_array_equal(getattr(fast, f), getattr(slow, f))
    # and the check refuses a twin that is off by one ulp anywhere
    assert not stats_compiled._self_check(
        lambda *x: tuple(np.nextafter(o, np.inf) for o in stats.shift_sums(*x))
    )
