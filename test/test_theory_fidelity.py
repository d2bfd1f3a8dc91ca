# SPDX-License-Identifier: Apache-2.0
"""Fidelity of every closure against a seeded Monte Carlo, within z SE and no relative allowance.

These are the tests that must fail on a wrong closure (``benchmarks/mutants.py`` plants
plausible single-line bugs and checks that each is caught).  Unlike the report's band
they carry **no relative allowance**: every entry (3 means, 6 covariances) must agree
with 20 000 seeded paths within z SE alone, at every step from t0 = 0.1 s, where the
closure's own error is below the Monte Carlo noise.  z is the family-wise value of
:func:`~braitenberg_ros.analysis.band.neighbour_z` for the tested times and entries and
the scenario's own neighbour correlations (a 5 % false-exit rate for an exact theory,
as the reports choose it).

Where each closure is that accurate was measured (seed 5, 20 000 paths, largest |z| over
the entries): ``unscented`` and ``mixture`` on Fig. 3 (both models) to 1 s, max |z| 2.2,
and on Fig. 4a (heading up a constant gradient) to 1 s, 2.6; the mixture on Fig. 3 to
2 s, 2.0 (the unscented closure is at 5.1 by then), and held at 7 components (merging
from 1.6 s on) 2.2.  ``taylor`` evaluates G G^T at the
mean, so it misses the noise-driven variance across the heading (E cos^2 theta =
Var theta where cos mu = 0: cov_xx on Fig. 3, cov_yy on Fig. 4a, 6-11 SE); its other
entries stay within 2.2 SE to 0.5 s on Fig. 3 and 2.1 to 1 s on Fig. 4a, and its means
within 2.1 SE to 1 s.  With an exponential F and the sensor model at a mild
sigma^2 / (c^2 h) = 0.36 (scale 0.5, sigma0 = 0.03) every closure stays within
2.1 SE to 1 s; at sigma^2 / (c^2 h) = 1 (issue 16) the Gaussian closures are 13-18 SE
off by 0.5 s (the mixture with the third cumulant: test_theory_skew.py).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from braitenberg_ros.analysis.band import ENTRIES, neighbour_z
from braitenberg_ros.analysis.report import band_correlations
from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import load_scenario
from braitenberg_ros.theory import closure_moments
from braitenberg_ros.theory.closures import gaussian_step, taylor_step
from braitenberg_ros.theory.coefficients import Coefficients

CONFIG = Path(__file__).resolve().parents[1] / "config"
FIG3 = load_scenario(CONFIG / "fig3_moments.yaml").replace(duration=2.0)
FIG4A = load_scenario(CONFIG / "fig4a_gradient_up.yaml").replace(duration=1.0)
#: Fig. 3 with an exponential F and a mild lognormal speed noise, sigma^2 / (c^2 h) = 0.36
EXP = FIG3.replace(
    **{
        "connection.type": "exponential",
        "connection.a0": 1.0,
        "connection.scale": 0.5,
        "noise.sigma0": 0.03,
        "duration": 1.0,
    }
)
PATHS = 20000
_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def _entries(mean, cov):
    return np.concatenate([mean, np.stack([cov[:, a, b] for a, b in _PAIRS], axis=1)], axis=1)


@pytest.fixture(scope="module")
def ensembles():
    return {
        ("fig3", "sde"): simulate_ensemble(FIG3, PATHS, "sde", seed=5),
        ("fig3", "sensor"): simulate_ensemble(FIG3, PATHS, "sensor", seed=5),
        ("fig4a", "sde"): simulate_ensemble(FIG4A, PATHS, "sde", seed=5),
        ("exp", "sensor"): simulate_ensemble(EXP, PATHS, "sensor", seed=5),
    }


def _worst(ens, scn, model, closure, t_max, entries=ENTRIES, **kw):
    """Return max |theory - MC| / SE over t in [0.1, t_max] and ``entries``, and z."""
    sol = closure_moments(scn, model, closure, **kw)
    st = ens.stats
    data = _entries(st.mean, st.cov)
    se = _entries(st.mean_se, st.cov_se)
    dev = np.abs(_entries(sol.mean, sol.cov) - data)
    rows = (ens.t >= 0.1 - 1e-12) & (ens.t <= t_max + 1e-9)
    cols = [ENTRIES.index(e) for e in entries]
    dev, se = dev[np.ix_(rows, cols)], se[np.ix_(rows, cols)]
    zs = np.where(np.isfinite(dev), dev / se, np.inf)
    i, j = np.unravel_index(np.argmax(zs), zs.shape)
    where = f"{closure}: |z| = {zs[i, j]:.2f} at t = {ens.t[rows][i]:.2f} s ({entries[j]})"
    pairs = rows[:-1] & rows[1:]
    z, _ = neighbour_z(band_correlations(ens)[np.ix_(pairs, cols)])
    return float(zs.max()), z, where


@pytest.mark.slow
@pytest.mark.parametrize("model", ["sde", "sensor"])
@pytest.mark.parametrize("closure", ["unscented", "mixture"])
def test_gaussian_closures_match_fig3_to_1s_within_z_se(ensembles, model, closure):
    worst, z, where = _worst(ensembles[("fig3", model)], FIG3, model, closure, 1.0)
    assert worst < z, where


@pytest.mark.slow
@pytest.mark.parametrize("model", ["sde", "sensor"])
def test_mixture_matches_fig3_to_2s_within_z_se(ensembles, model):
    worst, z, where = _worst(ensembles[("fig3", model)], FIG3, model, "mixture", 2.0)
    assert worst < z, where


@pytest.mark.slow
def test_a_mixture_that_merges_every_step_matches_fig3_to_2s(ensembles):
    # held at 7 components it is saturated from 1.6 s on, so every split is paid for by
    # a merge: a merge that did not keep the pair's covariance would show (15 SE)
    sol = closure_moments(FIG3, "sde", "mixture", k_max=7)
    assert sol.saturated and sol.components.max() <= 7
    worst, z, where = _worst(ensembles[("fig3", "sde")], FIG3, "sde", "mixture", 2.0, k_max=7)
    assert worst < z, where


@pytest.mark.slow
@pytest.mark.parametrize("closure", ["unscented", "mixture"])
def test_gaussian_closures_match_fig4a_within_z_se(ensembles, closure):
    worst, z, where = _worst(ensembles[("fig4a", "sde")], FIG4A, "sde", closure, 1.0)
    assert worst < z, where


@pytest.mark.slow
@pytest.mark.parametrize("model", ["sde", "sensor"])
def test_taylor_matches_fig3_where_its_expansion_holds(ensembles, model):
    ens = ensembles[("fig3", model)]
    others = tuple(e for e in ENTRIES if e != "cov_xx")
    worst, z, where = _worst(ens, FIG3, model, "taylor", 0.5, others)
    assert worst < z, where
    worst, z, where = _worst(ens, FIG3, model, "taylor", 1.0, ENTRIES[:3])
    assert worst < z, where


@pytest.mark.slow
def test_taylor_matches_fig4a_where_its_expansion_holds(ensembles):
    others = tuple(e for e in ENTRIES if e != "cov_yy")
    worst, z, where = _worst(ensembles[("fig4a", "sde")], FIG4A, "sde", "taylor", 1.0, others)
    assert worst < z, where


@pytest.mark.slow
@pytest.mark.parametrize("closure", ["taylor", "unscented", "mixture"])
def test_every_closure_matches_a_mild_lognormal_speed_noise(ensembles, closure):
    worst, z, where = _worst(ensembles[("exp", "sensor")], EXP, "sensor", closure, 1.0)
    assert worst < z, where


@pytest.mark.slow
def test_taylor_misses_the_variance_across_the_heading(ensembles):
    # the known limit of G(mu) G(mu)^T: a test that passed it would be too weak to trust
    worst, z, _ = _worst(ensembles[("fig3", "sde")], FIG3, "sde", "taylor", 0.5, ("cov_xx",))
    assert worst > 2 * z


def _smooth_coefficients(h):
    """Return a smooth nonlinear drift with constant noise, for the small-Sigma limit."""
    G0 = np.array([[0.3, 0.1], [0.0, 0.2], [0.5, -0.4]])

    def evaluate(X):
        x, y, t = X.T
        f = np.stack([np.sin(y) + x * x, np.cos(x) * t + y, x * y * t + np.sin(t)], axis=-1)
        return f, np.repeat(G0[None], len(X), axis=0)

    return Coefficients("smooth", h, evaluate)


def test_taylor_and_unscented_maps_agree_to_second_order_in_sigma():
    # both are exact to first order in Sigma (E f, C = E[(X - mu)(f - E f)^T], Cov f and
    # E G G^T for constant G): their one-step maps differ by O(Sigma^2), a factor 100 per
    # decade of Sigma; a term of order h^2 Sigma or Sigma missing in either would not
    coef = _smooth_coefficients(0.01)
    mu = np.array([0.3, -0.7, 1.1])
    A = np.array([[1.0, 0.2, 0.1], [0.2, 0.8, -0.3], [0.1, -0.3, 0.6]])
    diffs = []
    for eps in (1e-4, 1e-5):
        m1, c1 = taylor_step(coef, mu, eps * A @ A.T)
        m2, c2 = gaussian_step(coef, mu[None], eps * (A @ A.T)[None])
        diffs.append((np.abs(m1 - m2[0]).max(), np.abs(c1 - c2[0]).max()))
    for k in range(2):
        assert 60.0 < diffs[0][k] / diffs[1][k] < 160.0, diffs
    assert diffs[0][1] < 1e-9, diffs  # 7e-11 measured: O(Sigma^2), not O(h^2 Sigma) = 1e-8
