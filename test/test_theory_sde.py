# SPDX-License-Identifier: Apache-2.0
"""Constant-gradient theory against Monte Carlo of the *full* SDE model (Fig. 4a, 4b).

The heading theory (von Mises, circular-moment hierarchy) is derived from the decoupled
heading equation; here it is checked against the real 3-d SDE model: coupled runs at h and 2h
of the engine's numpy backend (:mod:`coupled_mc`, Fig. 4a) and the engine
``simulate_ensemble(..., model="sde")`` (Fig. 4b).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from coupled_mc import coupled_samples

from braitenberg_ros.model import load_scenario
from braitenberg_ros.theory import GradientTheory, wrap_angle

CONFIG = Path(__file__).resolve().parents[1] / "config"


@pytest.fixture(scope="module")
def fig4a_mc():
    """40 000 SDE-model paths of Fig. 4a (h = 0.01) and a coupled run at 2h; wrapped phi."""
    sc = load_scenario(CONFIG / "fig4a_gradient_up.yaml")
    th = GradientTheory.from_scenario(sc)
    times = (1.0, 2.0, 6.0, 7.0, 8.0, 9.0, 10.0)
    a, b = coupled_samples(sc, 40000, 4, times)
    out_a = {t: wrap_angle(a[t][2] - th.psi) for t in times}
    out_b = {t: wrap_angle(b[t][2] - th.psi) for t in times}
    return sc, th, out_a, out_b


@pytest.mark.slow
def test_fig4a_heading_transient(fig4a_mc):
    sc, th, A, B = fig4a_mc
    t = np.array([1.0, 2.0, 10.0])
    w = th.wrapped_variance(t, sc.initial_pose[2] - th.psi)
    m1 = th.circular_moments(t, sc.initial_pose[2] - th.psi, n_max=1)[:, 1]
    for j, tj in enumerate(t):
        phi, phib = A[tj], B[tj]
        n = phi.size
        for est, estb, se, exact in (
            ((phi**2).mean(), (phib**2).mean(), (phi**2).std() / np.sqrt(n), w[j]),
            (np.cos(phi).mean(), np.cos(phib).mean(), np.cos(phi).std() / np.sqrt(n), m1[j].real),
        ):
            assert abs(est - exact) < 4 * se + 2 * abs(est - estb), (tj, est, exact, se)


@pytest.mark.slow
def test_fig4a_stationary_wrapped_variance_is_von_mises_not_eq17(fig4a_mc):
    _sc, th, A, B = fig4a_mc
    times = (6.0, 7.0, 8.0, 9.0, 10.0)  # >= 6 time constants tau = 1 s
    exact = th.wrapped_variance(np.array(times))
    vm = th.von_mises_wrapped_variance
    gap = np.abs(exact - vm)
    assert np.all(gap < 1e-3)
    # the gap relaxes at ~ 1/tau (0.91/tau at kappa = 12.5: slightly slower than linearised)
    rate = -np.polyfit(times, np.log(gap), 1)[0]
    assert rate * th.time_constant == pytest.approx(1.0, rel=0.15)
    per_path = np.mean([A[t] ** 2 for t in times], axis=0)  # paths are independent
    est = per_path.mean()
    se = per_path.std() / np.sqrt(per_path.size)
    bias = abs(est - np.mean([B[t] ** 2 for t in times]))
    assert abs(est - exact.mean()) < 4 * se + 2 * bias
    assert abs(est - vm) < 4 * se + 2 * bias + abs(exact.mean() - vm)
    # eq. (17) (= 1/kappa = 0.08) is 4 % low and the Monte Carlo resolves that
    assert abs(est - th.eq17_variance) > 6 * se + 2 * bias


@pytest.mark.slow
def test_fig4b_turns_round():
    engines = pytest.importorskip("braitenberg_ros.engines")
    sc = load_scenario(CONFIG / "fig4b_gradient_down.yaml").replace(duration=20.0)
    th = GradientTheory.from_scenario(sc)
    res = engines.simulate_ensemble(sc, 20000, model="sde", seed=21, record_every=100, workers=2)
    phi0 = sc.initial_pose[2] - th.psi
    m = th.circular_moments(res.t, phi0, n_max=2)
    # E e^{i theta} = e^{i psi} m_1
    exact = (np.exp(1j * th.psi) * m[:, 1]).real
    mc = res.circ_m1.real
    var_cos = np.maximum((1 + res.circ_m2.real) / 2 - mc**2, 0.0)  # cos^2 = (1 + cos 2th)/2
    se = np.sqrt(var_cos / res.n)
    # Euler weak bias allowance: a time shift of one step h along the exact curve
    slope = np.abs(np.gradient(exact, res.t))
    assert np.all(np.abs(mc - exact) < 4 * se + sc.step * slope + 1e-9), np.abs(mc - exact) / se
    assert mc[0] == pytest.approx(-1.0)
    assert mc[-1] == pytest.approx(th.von_mises_mean_resultant, abs=0.01)  # von Mises I1/I0
    # it turns round: mean cos goes from -1 through 0 to near I1/I0 = 0.959
    assert np.any(mc < -0.5) and np.any(np.abs(mc) < 0.2) and mc[-1] > 0.94
