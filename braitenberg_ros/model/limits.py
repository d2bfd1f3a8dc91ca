# SPDX-License-Identifier: Apache-2.0
"""Speed limits: whether F over the reachable readings can exceed the twist limits.

The simulator refuses a command with ``|v| > max_linear_speed`` or ``|omega| >
max_angular_speed`` (and holds the last good one), so a scenario whose connection F asks
for more runs a different vehicle than the batch model, silently (issue 11, item 5: with
``a0: 150`` every command was refused and the run differed from ``simulate`` by 1 237 m).
:func:`check_speed_limits` says so before anything runs.

The controller of vehicle 3a commands (model-notes; :func:`~.dynamics.wheel_twist`)::

    v = (F(s_r) + F(s_l)) / 2,    omega = (F(s_r) - F(s_l)) / d

with the readings s_k = S(x_k) + sigma(S(x_k)) xi_k / sqrt(h).  F is decreasing, so over
readings in [s_lo, s_hi] the wheel speeds lie in [F(s_hi), F(s_lo)], ``|v| <= max(|F(s_lo)|,
|F(s_hi)|)`` and ``|omega| <= (F(s_lo) - F(s_hi)) / d``.  The readings' range is the
stimulus's range widened by ``k`` noise standard deviations, ``k max sigma / sqrt(h)``
(default k = 6: a reading beyond it has probability 2e-9).  The stimulus's range is known
where S is bounded: a constant (s0) and a Gaussian source ([0, A]).  A linear gradient is
unbounded; there only the readings at the initial pose are checked (``bounded=False``): a
violation found there is certain, and the run's count of refused commands covers the rest.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .connection import Connection
from .errors import ScenarioError
from .noise import Additive, NoiseLaw, Vanishing
from .schema import RUNTIME_PARAMS, TYPED_SECTIONS
from .stimulus import Constant, Gaussian, LinearGradient

__all__ = ["NOISE_SDS", "SpeedCheck", "check_speed_limits", "speed_check"]

#: Noise standard deviations added to the stimulus range (P(|xi| > 6) = 2e-9).
NOISE_SDS = 6.0


@dataclass(frozen=True)
class SpeedCheck:
    """Bounds on the commanded twist of a scenario and what exceeds the limits.

    Attributes
    ----------
    readings : (float, float)
        The range of sensor readings considered (stimulus range +/- k sigma / sqrt(h)).
    bounded : bool
        True: the stimulus's global range; False: only the readings at the initial pose
        (an unbounded stimulus, the linear gradient).
    speed : float
        Bound on |v| in m/s.
    turn_rate : float
        Bound on |omega| in rad/s.
    max_linear_speed, max_angular_speed : float
        The limits checked against (m/s, rad/s).
    problems : tuple of str
        One message per exceeded limit, naming the keys; empty when within the limits.
    """

    readings: tuple[float, float]
    bounded: bool
    speed: float
    turn_rate: float
    max_linear_speed: float
    max_angular_speed: float
    problems: tuple[str, ...]

    @property
    def ok(self) -> bool:
        """Whether no limit can be exceeded (within the range considered)."""
        return not self.problems


def _F(connection: Connection, s: float) -> float:
    try:
        value = float(connection.F(s))
    except OverflowError:
        return math.inf
    return value if not math.isnan(value) else math.inf


def _stimulus_range(scenario: Any) -> tuple[float, float, bool, str]:
    stim = scenario.stimulus
    if isinstance(stim, Constant):
        return stim.level, stim.level, True, f"stimulus.value = {stim.level:g}"
    if isinstance(stim, Gaussian):
        return 0.0, stim.amplitude, True, f"a Gaussian source in [0, {stim.amplitude:g}]"
    x, y, th = scenario.initial_pose
    xr, yr, xl, yl = scenario.vehicle.sensor_positions(x, y, th)
    s = [float(stim.value(xr, yr)), float(stim.value(xl, yl))]
    what = "unbounded" if isinstance(stim, LinearGradient) else type(stim).__name__
    return min(s), max(s), False, f"{what} stimulus, at the initial pose [{min(s):g}, {max(s):g}]"


def _sigma_max(noise: NoiseLaw, s_lo: float) -> float:
    if isinstance(noise, Additive):
        return float(noise.sigma0)
    if isinstance(noise, Vanishing):  # largest at the smallest stimulus
        return float(noise.sigma0) * max(0.0, 1.0 - s_lo / noise.s_zero)
    return float(noise.sigma(s_lo))


def speed_check(
    scenario: Any,
    runtime: Mapping[str, Any] | None = None,
    *,
    noise_sds: float = NOISE_SDS,
) -> SpeedCheck:
    """Bound the commanded twist of ``scenario`` and compare it with the speed limits.

    Parameters
    ----------
    scenario : Scenario
        Stimulus, connection, noise law, vehicle, initial pose and step h.
    runtime : mapping, optional
        ``max_linear_speed`` [m/s] and ``max_angular_speed`` [rad/s]; default the
        scenario's runtime keys, else the schema defaults.
    noise_sds : float
        k, the noise standard deviations added to the stimulus range.

    Returns
    -------
    SpeedCheck
    """
    limits = {p.key: p.default for p in RUNTIME_PARAMS}
    limits.update(scenario.runtime)
    limits.update(runtime or {})
    v_lim, w_lim = float(limits["max_linear_speed"]), float(limits["max_angular_speed"])
    s_lo, s_hi, bounded, what = _stimulus_range(scenario)
    margin = noise_sds * _sigma_max(scenario.noise, s_lo) / math.sqrt(scenario.step)
    lo, hi = s_lo - margin, s_hi + margin
    f_fast, f_slow = _F(scenario.connection, lo), _F(scenario.connection, hi)
    speed = max(abs(f_fast), abs(f_slow))
    turn = (f_fast - f_slow) / scenario.vehicle.wheelbase if math.isfinite(speed) else math.inf
    conn = scenario.types["connection"]
    keys = ", ".join(f"connection.{p.key}" for p in TYPED_SECTIONS["connection"][conn])
    keys += ", noise.sigma0"
    where = (
        f"{scenario.source}: readings in [{lo:.6g}, {hi:.6g}] ({what}, +/- {noise_sds:g} "
        f"noise sd {margin / noise_sds if noise_sds else 0.0:.3g})"
    )
    problems = []
    if not speed <= v_lim:
        problems.append(
            f"{where} give |v| = |F_r + F_l|/2 up to {speed:.6g} m/s > "
            f"max_linear_speed = {v_lim:g} m/s: commands would be refused "
            f"(change {keys} or the limit)"
        )
    if not turn <= w_lim:
        problems.append(
            f"{where} give |omega| = |F_r - F_l|/d up to {turn:.6g} rad/s > "
            f"max_angular_speed = {w_lim:g} rad/s: commands would be refused "
            f"(change {keys}, vehicle.wheelbase or the limit)"
        )
    return SpeedCheck((lo, hi), bounded, speed, turn, v_lim, w_lim, tuple(problems))


def check_speed_limits(
    scenario: Any, runtime: Mapping[str, Any] | None = None, *, noise_sds: float = NOISE_SDS
) -> SpeedCheck:
    """:func:`speed_check`, raising :class:`ScenarioError` with every problem if any."""
    result = speed_check(scenario, runtime, noise_sds=noise_sds)
    if result.problems:
        raise ScenarioError("; ".join(result.problems))
    return result
