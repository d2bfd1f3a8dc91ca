# SPDX-License-Identifier: Apache-2.0
"""The speed-limit check against first principles and a Monte Carlo of the real commands.

The bounds of :func:`speed_check` must hold for every command the controller computes
(v = (F_r + F_l)/2, omega = (F_r - F_l)/d from real noisy readings along real paths), and
must be refused where the limit is exceeded for certain (``a0: 150``, issue 11 item 5).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import (
    ScenarioError,
    check_speed_limits,
    load_scenario,
    sensor_readings,
    speed_check,
    stream,
    wheel_twist,
)

CONFIG = Path(__file__).resolve().parents[1] / "config"
CONFIGS = sorted(CONFIG.glob("*.yaml"))


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_shipped_scenarios_are_within_the_default_limits(path):
    check = check_speed_limits(load_scenario(path))
    assert check.ok and check.speed < check.max_linear_speed


def test_a0_150_is_refused_with_the_default_limits():
    sc = load_scenario(CONFIG / "fig3_moments.yaml", {"connection.a0": 150.0})
    with pytest.raises(
        ScenarioError,
        match=r"fig3_moments\.yaml: .*\|v\| .* up to 156 m/s > "
        r"max_linear_speed = 100 m/s.*connection\.a0",
    ):
        check_speed_limits(sc)
    # a limit given at run time replaces the scenario's
    assert speed_check(sc, {"max_linear_speed": 200.0}).ok


def test_turn_rate_limit_and_the_exact_bound_for_a_constant_stimulus():
    # constant S = s0, additive noise: readings in s0 +/- k sigma0/sqrt(h), F linear:
    # |v| <= |a0 - a1 (s0 - m)|, |omega| <= 2 a1 m / d with m = k sigma0 / sqrt(h)
    sc = load_scenario(CONFIG / "fig2a_additive.yaml").replace(
        **{
            "stimulus.type": "constant",
            "stimulus.value": 0.5,
            "noise.sigma0": 0.2,
            "connection.a0": 1.0,
            "connection.a1": 2.0,
            "step": 0.01,
            "duration": 1.0,
        }
    )
    m = 6 * 0.2 / np.sqrt(0.01)
    check = speed_check(sc)
    assert check.readings == pytest.approx((0.5 - m, 0.5 + m))
    assert check.speed == pytest.approx(abs(1.0 - 2.0 * (0.5 + m)))
    assert check.turn_rate == pytest.approx(2.0 * 2 * m / sc.vehicle.wheelbase)
    low = speed_check(sc, {"max_angular_speed": 0.5 * check.turn_rate})
    assert not low.ok and "max_angular_speed" in low.problems[0]


@pytest.mark.parametrize(
    "name", ["fig2b_vanishing.yaml", "fig3_moments.yaml", "fig4b_gradient_down.yaml"]
)
def test_every_command_along_real_paths_is_within_the_bound(name):
    """Check fresh readings at 300 sensor-model paths x 200 states against the bound.

    For the unbounded gradient the bound holds at the initial pose only (t = 0).
    """
    sc = load_scenario(CONFIG / name).replace(duration=2.0)
    check = speed_check(sc)
    res = simulate_ensemble(sc, 300, "sensor", keep_paths=300, workers=1, backend="numpy")
    states = res.paths if check.bounded else res.paths[:, :1]
    state = states.reshape(-1, 3).T
    xi = stream(99, 0).standard_normal((2, state.shape[1]))
    readings, _ = sensor_readings(sc.model, sc.step, state, xi)
    v, w = wheel_twist(sc.model, readings)
    assert np.all(readings >= check.readings[0]) and np.all(readings <= check.readings[1])
    assert np.abs(v).max() <= check.speed
    assert np.abs(w).max() <= check.turn_rate
    # and the bound is not vacuous: it is within a factor 20 of what the commands reach
    assert check.speed < 20 * np.abs(v).max() and check.turn_rate < 20 * np.abs(w).max()
