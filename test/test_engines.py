# SPDX-License-Identifier: Apache-2.0
"""Batch engines against first principles, exact solutions and seeded Monte Carlo.

Tolerances come from standard errors (4 SE) plus the known step bias; every test is
seeded, so none flakes and none can pass vacuously.
"""

from __future__ import annotations

import math
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from braitenberg_ros.engines import draw_noise, noiseless_trajectory, simulate_ensemble
from braitenberg_ros.engines.stats import EnsembleStats
from braitenberg_ros.model import (
    Exponential,
    Linear,
    LinearGradient,
    Model,
    load_scenario,
    sde_step,
    sensor_readings,
    sensor_step,
    stream,
    wheel_twist,
)

ROOT = Path(__file__).resolve().parents[1]
FIG3 = load_scenario(ROOT / "config" / "fig3_moments.yaml")
FIG4A = load_scenario(ROOT / "config" / "fig4a_gradient_up.yaml")


def constant(s0: float = 0.4, sigma0: float = 0.5, duration: float = 2.0, step: float = 0.01, **kw):
    return FIG3.replace(
        **{
            "stimulus.type": "constant",
            "stimulus.value": s0,
            "noise.sigma0": sigma0,
            "duration": duration,
            "step": step,
            "initial_pose": [0.0, 0.0, 0.3],
            **kw,
        }
    )


# ---- reproducibility contract -------------------------------------------------------
def test_path_depends_only_on_seed_and_index() -> None:
    s = FIG3.replace(duration=0.5)
    a = simulate_ensemble(s, 40, "sensor", keep_paths=40, workers=1, batch_size=7)
    b = simulate_ensemble(s, 25, "sensor", keep_paths=25, workers=2, batch_size=25)
    np.testing.assert_array_equal(a.paths[:25], b.paths)
    c = simulate_ensemble(s, 25, "sensor", seed=s.seed + 1, keep_paths=25, workers=1)
    assert np.abs(c.paths[:, -1] - b.paths[:, -1]).min() > 0  # another seed, other noise


@pytest.mark.slow
def test_result_is_independent_of_worker_count() -> None:
    s = FIG3.replace(duration=0.5)
    a = simulate_ensemble(s, 300, "sde", workers=1, batch_size=64)
    b = simulate_ensemble(s, 300, "sde", workers=2, batch_size=64)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.cov, b.cov)


def test_engine_equals_a_plain_per_step_loop_over_the_model() -> None:
    """The batch engine = one ``stream(seed, i).standard_normal(2)`` per step, right then left."""
    s = FIG3.replace(duration=0.3)
    res = simulate_ensemble(s, 3, "sensor", keep_paths=3, workers=1)
    for i in range(3):
        rng = stream(s.seed, i)
        x, y, th = (np.array([v]) for v in s.initial_pose)
        for _ in range(s.n_steps):
            xi_r, xi_l = rng.standard_normal(2)
            (sr, sl), _ = sensor_readings(
                s.model, s.step, (x, y, th), (np.array([xi_r]), np.array([xi_l]))
            )
            v, w = wheel_twist(s.model, (sr, sl))
            x, y, th = x + v * np.cos(th) * s.step, y + v * np.sin(th) * s.step, th + w * s.step
        np.testing.assert_allclose(res.paths[i, -1], [x[0], y[0], th[0]], rtol=0, atol=1e-12)


def test_draw_noise_matches_per_step_draws() -> None:
    xi = draw_noise(5, 2, 4, 10)
    rng = stream(5, 3)
    for k in range(10):
        np.testing.assert_array_equal(xi[k, :, 1], rng.standard_normal(2))


# ---- online statistics ---------------------------------------------------------------
def test_online_stats_equal_numpy_on_all_paths() -> None:
    s = FIG3.replace(duration=1.0)
    res = simulate_ensemble(s, 500, "sde", keep_paths=500, workers=1, batch_size=64)
    p = res.paths  # (n, T, 3)
    np.testing.assert_allclose(res.mean, p.mean(axis=0), atol=1e-12)
    cov = np.einsum("ptj,ptk->tjk", p - p.mean(0), p - p.mean(0)) / (len(p) - 1)
    np.testing.assert_allclose(res.cov, cov, atol=1e-12)
    np.testing.assert_allclose(res.circ_m1, np.exp(1j * p[:, :, 2]).mean(0), atol=1e-12)
    np.testing.assert_allclose(res.circ_m2, np.exp(2j * p[:, :, 2]).mean(0), atol=1e-12)


def test_chan_merge_is_stable_far_from_the_origin() -> None:
    rng = np.random.default_rng(0)
    traj = 1e8 + rng.standard_normal((5, 3, 1000))
    whole = EnsembleStats.from_paths(traj)
    parts = EnsembleStats.empty(5)
    for a in range(0, 1000, 137):
        parts = parts.merge(EnsembleStats.from_paths(traj[:, :, a : a + 137]))
    # data are quantised at 1e8 * eps ~ 1.5e-8; a naive sum of squares would be off by O(1)
    np.testing.assert_allclose(parts.cov, whole.cov, rtol=0, atol=1e-6)
    np.testing.assert_allclose(parts.cov[:, 0, 0], traj[:, 0].var(axis=1, ddof=1), rtol=1e-6)


def test_memory_does_not_grow_with_the_number_of_paths() -> None:
    s = FIG3.replace(duration=0.5)

    def peak(n: int) -> int:
        tracemalloc.start()
        simulate_ensemble(s, n, "sde", workers=1, batch_size=256)
        _, pk = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return pk

    small, large = peak(512), peak(8192)
    assert large < 1.25 * small, (small, large)


# ---- models against each other and against the exact results -------------------------
def test_sensor_and_sde_models_agree_path_by_path_for_linear_case() -> None:
    """Linear S, linear F, additive noise: raw readings through F are exactly eq. (6)."""
    s = FIG4A.replace(
        **{"stimulus.gradient": [0.3, -0.2], "initial_pose": [0.5, 0.2, 2.0], "duration": 3.0}
    )
    a = simulate_ensemble(s, 50, "sensor", keep_paths=50, workers=1)
    b = simulate_ensemble(s, 50, "sde", keep_paths=50, workers=1)
    np.testing.assert_allclose(a.paths, b.paths, rtol=0, atol=1e-10)


def test_sensor_and_sde_models_differ_for_a_gaussian_source() -> None:
    a = simulate_ensemble(FIG3.replace(duration=2.0), 5, "sensor", keep_paths=5, workers=1)
    b = simulate_ensemble(FIG3.replace(duration=2.0), 5, "sde", keep_paths=5, workers=1)
    assert np.abs(a.paths[:, -1] - b.paths[:, -1]).max() > 1e-6


@pytest.mark.slow
def test_constant_stimulus_heading_variance_and_mean_position_are_exact() -> None:
    """Var th(t) = 2 F'^2 sigma^2 t / d^2 and E(x + iy) = F e^{i th0} h sum_k e^{-D t_k}."""
    s = constant(duration=2.0, step=0.02)
    n = 20000
    res = simulate_ensemble(s, n, "sde", workers=2)
    a1, sig, d = 1.0, 0.5, 0.5
    D = a1**2 * sig**2 / d**2
    t = res.t
    var = res.cov[:, 2, 2]
    se_var = var * math.sqrt(2.0 / (n - 1))  # theta is exactly Gaussian
    assert np.all(np.abs(var - 2 * D * t) <= 4 * se_var + 1e-15)
    # EM is exact in distribution for theta at the grid; x_k is a left Riemann sum of
    # F E cos(theta), so its mean is known exactly at every step size:
    F = 1.0 - 0.4
    k = np.arange(len(t))
    z_disc = F * np.exp(0.3j) * s.step * np.concatenate([[0], np.cumsum(np.exp(-D * t[:-1]))])
    se = np.sqrt(np.diagonal(res.cov, axis1=1, axis2=2)[:, :2] / n)
    assert np.all(np.abs(res.mean[:, 0] - z_disc.real) <= 4 * se[:, 0] + 1e-12)
    assert np.all(np.abs(res.mean[:, 1] - z_disc.imag) <= 4 * se[:, 1] + 1e-12)
    assert k[-1] == s.n_steps


@pytest.mark.slow
def test_weak_order_one_on_the_exact_constant_stimulus_mean() -> None:
    """|E x_h(T) - E x(T)| = C h + o(h): the exact E x + i E y = F e^{i th0}(1 - e^{-DT})/D."""
    sig, T = 1.0, 2.0
    D = sig**2 / 0.5**2
    F = 0.6
    exact = F * np.exp(0.3j) * (1 - math.exp(-D * T)) / D
    errs, ses = [], []
    hs = (0.4, 0.2, 0.1)
    for h in hs:
        res = simulate_ensemble(constant(sigma0=sig, duration=T, step=h), 100000, "sde", workers=2)
        m = res.mean[-1, 0] + 1j * res.mean[-1, 1]
        errs.append(abs(m - exact))
        ses.append(math.sqrt((res.cov[-1, 0, 0] + res.cov[-1, 1, 1]) / res.n))
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 0.7 < slope < 1.3, (errs, ses)
    assert errs[-1] > 4 * ses[-1]  # the bias is resolved, not noise


@pytest.mark.slow
def test_strong_order_one_half() -> None:
    """E|X_h(T) - X_ref(T)| ~ h^{1/2}: coarse EM against fine EM on the same Brownian paths."""
    s = FIG3.replace(**{"noise.sigma0": 0.8, "duration": 1.0})
    mdl = s.model
    n, T, fine = 2000, 1.0, 2**10
    rng = np.random.default_rng(1)
    dW = rng.standard_normal((fine, 2, n)) * math.sqrt(T / fine)

    def solve(m: int) -> np.ndarray:
        h = T / m
        W = dW.reshape(m, fine // m, 2, n).sum(axis=1)
        state = np.stack([np.full(n, v) for v in s.initial_pose])
        for k in range(m):
            state = sde_step(mdl, h, state, W[k] / math.sqrt(h))
        return state

    ref = solve(fine)
    ms = (8, 16, 32, 64)
    errs = [np.mean(np.linalg.norm(solve(m) - ref, axis=0)) for m in ms]
    slope = np.polyfit(np.log([T / m for m in ms]), np.log(errs), 1)[0]
    assert 0.35 < slope < 0.7, errs


@pytest.mark.parametrize("model", ["sde", "sensor"])
def test_noiseless_engines_converge_to_rk45_at_order_one(model: str) -> None:
    base = FIG3.replace(**{"noise.sigma0": 0.0, "duration": 4.0})
    errs = []
    hs = (0.04, 0.02, 0.01)
    for h in hs:
        s = base.replace(step=h)
        res = simulate_ensemble(s, 1, model, keep_paths=1, workers=1)
        _, ref = noiseless_trajectory(s, model, res.t)
        errs.append(np.abs(res.paths[0] - ref).max())
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 0.9 < slope < 1.1, errs


def test_noiseless_models_differ_only_at_order_delta_squared() -> None:
    errs = []
    for delta in (0.05, 0.025):
        s = FIG3.replace(**{"noise.sigma0": 0.0, "vehicle.sensor_separation": delta})
        _, a = noiseless_trajectory(s, "sde")
        _, b = noiseless_trajectory(s, "sensor")
        errs.append(np.abs(a - b).max())
    assert 3.5 < errs[0] / errs[1] < 4.6, errs  # -> 4 as delta -> 0


@pytest.mark.slow
def test_sensor_model_per_sample_noise_scales_as_sigma_over_sqrt_h() -> None:
    """Nonlinear F: E F(S + sigma xi / sqrt h) = F(S) exp(sigma^2 / (2 h scale^2)) exactly.

    So the first-step mean displacement of the sensor model is h cos(th0) of that, which
    fails for any other per-sample scaling of the noise.
    """
    for h in (0.05, 0.02):
        s = constant(s0=0.5, sigma0=0.1, duration=h, step=h).replace(
            **{"connection.type": "exponential", "connection.a0": 1.0, "connection.scale": 1.0}
        )
        res = simulate_ensemble(s, 200000, "sensor", workers=2)
        conn = Exponential(1.0, 1.0)
        ev = float(conn.F(0.5)) * math.exp(0.1**2 / (2 * h))
        dx = res.mean[-1, 0]
        se = math.sqrt(res.cov[-1, 0, 0] / res.n)
        assert abs(dx - h * math.cos(0.3) * ev) < 4 * se
        assert abs(dx - h * math.cos(0.3) * float(conn.F(0.5))) > 4 * se  # the bias is real


def test_linear_gradient_step_functions_agree_directly() -> None:
    stim = LinearGradient((0.4, 0.1), 0.2)
    conn, s = Linear(1.0, 0.7), FIG4A
    rng = np.random.default_rng(3)
    z = rng.standard_normal((5, 100))
    mdl = Model(stim, conn, s.noise, s.vehicle)
    a = sensor_step(mdl, 0.01, z[:3], z[3:])
    b = sde_step(mdl, 0.01, z[:3], z[3:])
    np.testing.assert_allclose(a, b, atol=1e-13)


def test_bad_arguments_are_rejected() -> None:
    with pytest.raises(ValueError, match="model = 'ito'"):
        simulate_ensemble(FIG3, 1, "ito")
    with pytest.raises(ValueError, match="n_paths = 0"):
        simulate_ensemble(FIG3, 0)
    with pytest.raises(ValueError, match="record_every"):
        simulate_ensemble(FIG3, 1, record_every=0)
