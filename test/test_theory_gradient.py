# SPDX-License-Identifier: Apache-2.0
"""Constant-gradient heading theory (Section III-B) against first principles and Monte Carlo.

Nothing here is tested against a printed formula alone: the von Mises law is checked as
the stationary solution of the Fokker-Planck equation, the moment hierarchy against a
seeded Monte Carlo of dphi = -k sin(phi) dt + sqrt(2D) dB (tolerance 4 SE plus the
Euler step bias, estimated by a coupled run at step 2h), and eq. (17) against the exact
von Mises variance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, special

from braitenberg_ros.model import load_scenario
from braitenberg_ros.theory import GradientTheory, scalar_results, wrap_angle

CONFIG = Path(__file__).resolve().parents[1] / "config"


@pytest.fixture(scope="module")
def fig4a():
    return load_scenario(CONFIG / "fig4a_gradient_up.yaml")


@pytest.fixture(scope="module")
def theory(fig4a) -> GradientTheory:
    return GradientTheory.from_scenario(fig4a)


def _theory(kappa: float, k: float = 0.5) -> GradientTheory:
    """Build a theory with the given kappa and k (d = delta = 0.5, a1 = 1, g = k)."""
    sigma0 = np.sqrt(0.25 * k / kappa)
    return GradientTheory(g=k, psi=0.0, a1=1.0, sigma0=sigma0, wheelbase=0.5, sensor_separation=0.5)


def _coupled_phi(th: GradientTheory, phi0: float, n: int, h: float, t_rec, seed: int):
    """Euler-Maruyama of dphi = -k sin phi dt + sqrt(2D) dB at steps h and 2h, same noise.

    Returns dicts time -> samples (wrapped not applied).  The 2h run uses the sum of two
    h increments, so the difference of the two estimates is dominated by the weak O(h)
    step bias, not by sampling noise.
    """
    rng = np.random.default_rng(seed)
    k, s = th.k, np.sqrt(2.0 * th.D)
    steps = {int(round(t / h)): t for t in t_rec}
    assert all(i % 2 == 0 for i in steps)
    a = np.full(n, phi0)
    b = np.full(n, phi0)
    out_a, out_b = {}, {}
    dw_prev = None
    for i in range(1, max(steps) + 1):
        dw = rng.standard_normal(n) * np.sqrt(h)
        a = a - k * np.sin(a) * h + s * dw
        if i % 2 == 0:
            b = b - k * np.sin(b) * 2 * h + s * (dw + dw_prev)
        dw_prev = dw
        if i in steps:
            out_a[steps[i]] = a.copy()
            out_b[steps[i]] = b.copy()
    return out_a, out_b


# ---- construction and coefficients ---------------------------------------------------


def test_coefficients_from_first_principles(fig4a, theory):
    # heading SDE derived by hand for grad S = (0.5, 0), a1 = 1, sigma0 = 0.1, d = delta = 0.5:
    # dth = (delta/d) a1 q dt + ..., q = -g sin th -> k = delta a1 g / d; noise
    # -a1 sigma0 (dW_r - dW_l)/d -> 2D = 2 a1^2 sigma0^2 / d^2
    assert theory.k == pytest.approx(0.5 * 1.0 * 0.5 / 0.5)
    assert theory.D == pytest.approx((1.0 * 0.1 / 0.5) ** 2)
    assert theory.kappa == pytest.approx(theory.k / theory.D)
    assert theory.eq17_variance == pytest.approx(1.0 / theory.kappa)
    assert theory.time_constant == pytest.approx(1.0 / (2.0 * theory.k))
    assert theory.psi == 0.0
    # the decoupled heading drift equals the model's drift for any heading
    from braitenberg_ros.model import sde_drift

    th = np.linspace(-3, 3, 13)
    f = sde_drift(fig4a.model, np.stack([np.zeros_like(th), np.zeros_like(th), th]))
    np.testing.assert_allclose(f[2], -theory.k * np.sin(th - theory.psi), atol=1e-14)


def test_psi_is_gradient_direction(fig4a):
    sc = fig4a.replace(**{"stimulus.gradient": [0.0, -0.5]})
    th = GradientTheory.from_scenario(sc)
    assert th.psi == pytest.approx(-np.pi / 2)
    assert th.kappa == pytest.approx(12.5)


def test_from_scenario_rejects_other_kinds():
    for name in ("fig3_moments.yaml", "fig2b_vanishing.yaml"):
        with pytest.raises(ValueError, match="linear"):
            GradientTheory.from_scenario(load_scenario(CONFIG / name))
    sc = load_scenario(CONFIG / "fig4a_gradient_up.yaml")
    with pytest.raises(ValueError, match="additive"):
        GradientTheory.from_scenario(
            sc.replace(**{"noise.type": "vanishing", "noise.sigma0": 0.1, "noise.s_zero": 1.0})
        )
    with pytest.raises(ValueError, match="sigma0"):
        GradientTheory.from_scenario(sc.replace(**{"noise.sigma0": 0.0}))


def test_scalar_results(fig4a, theory):
    r = scalar_results(fig4a)
    assert set(r) == {
        "eq17_heading_variance",
        "von_mises_kappa",
        "von_mises_wrapped_variance",
        "von_mises_circular_variance",
        "heading_variance_time_constant",
        "effective_heading_diffusion",
    }
    assert r["eq17_heading_variance"] == pytest.approx(0.08)
    assert r["von_mises_kappa"] == pytest.approx(12.5)
    assert r["heading_variance_time_constant"] == pytest.approx(1.0)
    assert all(isinstance(v, float) and np.isfinite(v) for v in r.values())
    assert scalar_results(load_scenario(CONFIG / "fig3_moments.yaml")) == {}


# ---- von Mises stationary law ---------------------------------------------------------


@pytest.mark.parametrize("kappa", [0.3, 2.0, 12.5, 400.0])
def test_von_mises_solves_stationary_fokker_planck(kappa):
    th = _theory(kappa)
    # normalised on a period
    assert integrate.quad(th.von_mises_pdf, -np.pi, np.pi, points=[0.0])[0] == pytest.approx(
        1.0, rel=1e-10
    )
    # zero probability flux: J = -k sin(phi) p - D p' = 0 everywhere (stationary FP with J = 0)
    phi = np.linspace(-np.pi, np.pi, 41)
    eps = 1e-5
    p = th.von_mises_pdf(phi)
    dp = (th.von_mises_pdf(phi + eps) - th.von_mises_pdf(phi - eps)) / (2 * eps)
    flux = -th.k * np.sin(phi) * p - th.D * dp
    assert np.max(np.abs(flux)) <= 1e-7 * th.k * np.max(p)


@pytest.mark.parametrize("kappa", [0.3, 2.0, 12.5, 400.0, 5000.0])
def test_von_mises_moments_against_quadrature(kappa):
    th = _theory(kappa)
    pdf = th.von_mises_pdf
    pts = [0.0]
    e_phi2 = integrate.quad(
        lambda p: p * p * pdf(p), -np.pi, np.pi, points=pts, epsabs=0, epsrel=1e-12, limit=200
    )[0]
    e_cos = integrate.quad(
        lambda p: np.cos(p) * pdf(p), -np.pi, np.pi, points=pts, epsabs=0, epsrel=1e-12, limit=200
    )[0]
    assert th.von_mises_wrapped_variance == pytest.approx(e_phi2, rel=1e-8)
    assert th.von_mises_wrapped_variance == pytest.approx(
        th.von_mises_wrapped_variance_quad(), rel=1e-8
    )
    assert th.von_mises_circular_variance == pytest.approx(1.0 - e_cos, rel=1e-8, abs=1e-14)


def test_eq17_is_the_small_noise_limit_not_a_bound():
    kappas = [12.5, 100.0, 1e3, 1e4, 1e5]
    ratios = [
        _theory(kap).von_mises_wrapped_variance / _theory(kap).eq17_variance for kap in kappas
    ]
    err = np.abs(np.array(ratios) - 1.0)
    assert np.all(np.diff(err) < 0)  # converges monotonically ...
    assert err[-1] < 1e-4  # ... to 1 as sigma0 -> 0 (kappa -> inf)
    # and the error is O(1/kappa): E phi^2 = 1/kappa + 1/(2 kappa^2) + ... for von Mises
    np.testing.assert_allclose(err[1:] * np.array(kappas[1:]), 0.5, rtol=0.05)
    # not an approximation at larger noise, and no bound in either direction:
    th = _theory(12.5)  # the Fig. 4 scenario: eq. (17) *under*estimates by > 4 %
    assert th.von_mises_wrapped_variance > 1.04 * th.eq17_variance
    th = _theory(0.2)  # large noise: eq. (17) = 5 rad^2 exceeds even the uniform pi^2/3
    assert th.eq17_variance > np.pi**2 / 3 > th.von_mises_wrapped_variance


@pytest.mark.slow
def test_effective_diffusion_against_monte_carlo():
    # Lifson-Jackson D / I0(kappa)^2: long-run growth of the *unwrapped* heading variance.
    th = _theory(kappa=1.0, k=1.0)
    expected = th.D / special.i0(1.0) ** 2
    assert th.effective_diffusion == pytest.approx(expected, rel=1e-12)
    rng = np.random.default_rng(2024)
    n, h, t1, t2 = 4000, 0.01, 20.0, 60.0
    phi = np.zeros(n)
    s = np.sqrt(2 * th.D * h)
    snap = None
    for i in range(1, int(round(t2 / h)) + 1):
        phi += -th.k * np.sin(phi) * h + s * rng.standard_normal(n)
        if i == int(round(t1 / h)):
            snap = phi.copy()
    inc = phi - snap  # increment over [t1, t2]: Var = 2 D_eff (t2 - t1) + O(1) correction
    est = inc.var() / (2 * (t2 - t1))
    se = est * np.sqrt(2.0 / n)
    assert abs(est - expected) < 4 * se + 0.02 * expected  # 2 %: O(1)/(t2 - t1) + O(h)
    assert abs(est - th.D) > 10 * se  # and clearly not the bare D


# ---- exact transient: the circular-moment hierarchy ----------------------------------


@pytest.mark.slow
def test_hierarchy_reaches_von_mises(theory):
    for phi0 in (0.0, 2.0, np.pi):
        m = theory.circular_moments([0.0, 60.0], phi0=phi0, n_max=6)
        np.testing.assert_allclose(m[0], np.exp(1j * np.arange(7) * phi0), atol=1e-15)
        ratio = special.ive(np.arange(7), theory.kappa) / special.ive(0, theory.kappa)
        np.testing.assert_allclose(m[1], ratio, atol=1e-9)
        w = theory.wrapped_variance([60.0], phi0=phi0)
        assert w[0] == pytest.approx(theory.von_mises_wrapped_variance, abs=1e-9)


@pytest.mark.slow
def test_hierarchy_truncation_converged(theory):
    t = np.array([0.05, 0.5, 3.0])
    a = theory.circular_moments(t, 1.0, n_max=10)
    b = GradientTheory._solve_hierarchy(theory, t, 1.0, 640)[:, :11]
    np.testing.assert_allclose(a, b, atol=1e-10)


@pytest.mark.slow
def test_hierarchy_small_t_is_linearised_growth(theory):
    t = np.array([0.01, 0.02, 0.05])
    w = theory.wrapped_variance(t, phi0=0.0)
    # E phi^2 = 2 D t (1 - k t + O(t^2)) for a start at phi = 0 (Ito expansion)
    np.testing.assert_allclose(w, 2 * theory.D * t, rtol=1.2 * theory.k * t.max())
    np.testing.assert_allclose(w, theory.linearised_variance(t), rtol=2 * theory.D * t.max())


@pytest.mark.slow
def test_small_noise_transient_is_the_sign_corrected_linearisation():
    # sigma_thth_dot = 2 D - 2 k sigma_thth (corrected (15)-(16)): from the up-gradient
    # heading the variance saturates at D/k with time constant 1/(2k).  kappa = 300.
    th = _theory(kappa=300.0)
    t = np.array([0.25, 0.5, 1.0, 2.0, 5.0])
    w = th.wrapped_variance(t, phi0=0.0)
    lin = th.linearised_variance(t)
    np.testing.assert_allclose(w, lin, rtol=3.0 / th.kappa)
    # the printed sign would give (D/k)(e^{2kt} - 1): already 8x too large at t = 2.5 tau
    printed = (th.D / th.k) * np.expm1(2 * th.k * t)
    assert printed[-1] > 8 * w[-1]
    # ... which is instead what the *down*-gradient heading does (unstable) at first:
    psi2 = th.circular_moments(t[:2], phi0=np.pi)  # variance of wrap(phi - pi)
    n = np.arange(1, psi2.shape[1])
    var_about_pi = np.pi**2 / 3 + (psi2[:, 1:].real * (4.0 / n**2)).sum(axis=1)
    np.testing.assert_allclose(var_about_pi, printed[:2], rtol=0.05)


@pytest.mark.slow
@pytest.mark.parametrize("phi0", [0.0, 2.0])
def test_hierarchy_against_monte_carlo(theory, phi0):
    t_rec = [0.5, 1.0, 2.0, 4.0]
    h = 0.002
    a, b = _coupled_phi(theory, phi0, 20000, h, t_rec, seed=17 + int(10 * phi0))
    m = theory.circular_moments(np.array(t_rec), phi0, n_max=2)
    w = theory.wrapped_variance(np.array(t_rec), phi0)
    for j, t in enumerate(t_rec):
        n = a[t].size
        for name, fa, fb, exact in (
            ("Re m1", np.cos(a[t]), np.cos(b[t]), m[j, 1].real),
            ("Im m1", np.sin(a[t]), np.sin(b[t]), m[j, 1].imag),
            ("Re m2", np.cos(2 * a[t]), np.cos(2 * b[t]), m[j, 2].real),
            ("E phi^2", wrap_angle(a[t]) ** 2, wrap_angle(b[t]) ** 2, w[j]),
        ):
            est = fa.mean()
            se = fa.std() / np.sqrt(n)
            bias = abs(est - fb.mean())  # ~ weak O(h) error of the h run
            assert abs(est - exact) < 4 * se + 2 * bias + 1e-12, (name, t, est, exact, se, bias)


@pytest.mark.slow
def test_circular_moments_input_checks(theory):
    with pytest.raises(ValueError):
        theory.circular_moments([-1.0])
    m = theory.circular_moments([1.0, 0.0, 0.5], phi0=0.3, n_max=3)  # any order of times
    ref = theory.circular_moments([0.0, 0.5, 1.0], phi0=0.3, n_max=3)
    np.testing.assert_allclose(m, ref[[2, 0, 1]], atol=1e-13)
