# SPDX-License-Identifier: Apache-2.0
"""One Euler--Maruyama step of the two models of vehicle 3a (vectorised over paths).

Two different models (model-notes, "Discretisation"):

* **sensor model** -- what a real robot (and the ROS loop) computes: each sensor at
  its true position reads ``S(x_s) + sigma(S(x_s)) xi / sqrt(h)`` (white noise of
  intensity sigma sampled at step h), each wheel runs at ``F(reading)``
  (ipsilateral), and the body twist ``v = (v_r + v_l)/2, omega = (v_r - v_l)/d`` is
  held for the step.  :func:`sensor_readings`, :func:`wheel_twist` and
  :func:`integrate_pose` are the three stages, shared verbatim by the batch engine
  and the ROS nodes (simulator: readings and pose; controller: twist).
* **SDE model** -- eq. (6) of the paper, corrected (Ito)::

      dx  = F cos th dt + 1/2 (D- dW_r + D+ dW_l) cos th
      dy  = F sin th dt + 1/2 (D- dW_r + D+ dW_l) sin th
      dth = -(delta/d) F'(S) q dt + (D- dW_r - D+ dW_l) / d

  with q = grad S . e_p, G = F' sigma, D1 = G (the printed delta^2 term dropped),
  D2 = (delta/2) q G', G' = F'' sigma + F' sigma', D- = D1 - D2, D+ = D1 + D2, all
  at the midpoint.  :func:`sde_step` implements it with dW = sqrt(h) xi.

For linear F, additive noise and a linear stimulus the two coincide exactly.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .connection import Connection
from .noise import NoiseLaw
from .stimulus import Stimulus
from .vehicle import Vehicle

__all__ = [
    "integrate_pose",
    "sde_coefficients",
    "sde_drift",
    "sde_step",
    "sensor_drift",
    "sensor_readings",
    "sensor_step",
    "wheel_twist",
]

FloatArray = NDArray[np.float64]


def sensor_readings(
    stimulus: Stimulus,
    noise: NoiseLaw,
    vehicle: Vehicle,
    h: float,
    x: FloatArray,
    y: FloatArray,
    theta: FloatArray,
    xi_r: FloatArray,
    xi_l: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Noisy readings of the right and left sensors, held for one step.

    s_k = S(x_k) + sigma(S(x_k)) xi_k / sqrt(h), k in {r, l}, with the sensors at
    x -/+ (delta/2) e_p.

    Returns
    -------
    s_r, s_l : arrays
        The readings.
    var_r, var_l : arrays
        Their per-sample noise variances sigma(S_k)^2 / h.
    """
    xr, yr, xl, yl = vehicle.sensor_positions(x, y, theta)
    sr = stimulus.value(xr, yr)
    sl = stimulus.value(xl, yl)
    inv = 1.0 / math.sqrt(h)
    sig_r = noise.sigma(sr)
    sig_l = noise.sigma(sl)
    return sr + sig_r * inv * xi_r, sl + sig_l * inv * xi_l, sig_r * sig_r / h, sig_l * sig_l / h


def wheel_twist(
    connection: Connection, vehicle: Vehicle, s_r: FloatArray, s_l: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Vehicle 3a controller: v_r = F(s_r), v_l = F(s_l) -> (v [m/s], omega [rad/s])."""
    return vehicle.twist(connection.F(s_r), connection.F(s_l))


def integrate_pose(
    x: FloatArray, y: FloatArray, theta: FloatArray, v: FloatArray, omega: FloatArray, h: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Euler step of the unicycle with the twist held: x += v cos th h, ..., th += omega h.

    theta is *not* wrapped, so it stays continuous (unwrapped) along a path.
    """
    return x + v * np.cos(theta) * h, y + v * np.sin(theta) * h, theta + omega * h


def sensor_step(
    stimulus: Stimulus,
    connection: Connection,
    noise: NoiseLaw,
    vehicle: Vehicle,
    h: float,
    x: FloatArray,
    y: FloatArray,
    theta: FloatArray,
    xi_r: FloatArray,
    xi_l: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One step of the sensor model: readings -> F -> twist -> Euler pose update."""
    s_r, s_l, _, _ = sensor_readings(stimulus, noise, vehicle, h, x, y, theta, xi_r, xi_l)
    v, omega = wheel_twist(connection, vehicle, s_r, s_l)
    return integrate_pose(x, y, theta, v, omega, h)


def _midpoint_terms(
    stimulus: Stimulus, connection: Connection, x: FloatArray, y: FloatArray, theta: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """cos th, sin th, S, q = grad S . e_p and F'(S) at the midpoint."""
    c = np.cos(theta)
    s = np.sin(theta)
    S = stimulus.value(x, y)
    gx, gy = stimulus.gradient(x, y)
    return c, s, S, -gx * s + gy * c, connection.dF(S)


def _turn_rate(vehicle: Vehicle, Fp: FloatArray, q: FloatArray) -> FloatArray:
    """Drift turn rate of eq. (6): -(delta/d) F'(S) q [rad/s]."""
    return -(vehicle.sensor_separation / vehicle.wheelbase) * Fp * q


def sde_coefficients(
    stimulus: Stimulus,
    connection: Connection,
    noise: NoiseLaw,
    vehicle: Vehicle,
    x: FloatArray,
    y: FloatArray,
    theta: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Drift speed and noise coefficients of eq. (6), corrected.

    Returns
    -------
    F, w : arrays
        Speed F(S) [m/s] and drift turn rate w = -(delta/d) F'(S) q [rad/s].
    cos_th, sin_th : arrays
        Heading components.
    Dm, Dp : arrays
        D- = D1 - D2 and D+ = D1 + D2 (D1 = F' sigma, D2 = (delta/2) q (F'' sigma + F' sigma')).
    """
    c, s, S, q, Fp = _midpoint_terms(stimulus, connection, x, y, theta)
    sig = noise.sigma(S)
    D1 = Fp * sig
    D2 = (0.5 * vehicle.sensor_separation) * q * (connection.d2F(S) * sig + Fp * noise.dsigma(S))
    return connection.F(S), _turn_rate(vehicle, Fp, q), c, s, D1 - D2, D1 + D2


def sde_step(
    stimulus: Stimulus,
    connection: Connection,
    noise: NoiseLaw,
    vehicle: Vehicle,
    h: float,
    x: FloatArray,
    y: FloatArray,
    theta: FloatArray,
    xi_r: FloatArray,
    xi_l: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One Euler--Maruyama step of eq. (6), corrected, with dW_k = sqrt(h) xi_k."""
    F, w, c, s, Dm, Dp = sde_coefficients(stimulus, connection, noise, vehicle, x, y, theta)
    rh = math.sqrt(h)
    a = Dm * xi_r * rh
    b = Dp * xi_l * rh
    along = F * h + 0.5 * (a + b)
    return x + along * c, y + along * s, theta + w * h + (a - b) / vehicle.wheelbase


def sde_drift(
    stimulus: Stimulus, connection: Connection, vehicle: Vehicle, state: FloatArray
) -> FloatArray:
    """Drift f(x, y, th) = (F cos th, F sin th, -(delta/d) F' q) of eq. (6); ``state`` (3, ...)."""
    x, y, th = state
    c, s, S, q, Fp = _midpoint_terms(stimulus, connection, x, y, th)
    F = connection.F(S)
    w = _turn_rate(vehicle, Fp, q)
    return np.stack([F * c, F * s, w])


def sensor_drift(
    stimulus: Stimulus, connection: Connection, vehicle: Vehicle, state: FloatArray
) -> FloatArray:
    """Noiseless sensor-model velocity: v = (F(S_r) + F(S_l))/2, omega = (F(S_r) - F(S_l))/d."""
    x, y, th = state
    xr, yr, xl, yl = vehicle.sensor_positions(x, y, th)
    v, w = vehicle.twist(connection.F(stimulus.value(xr, yr)), connection.F(stimulus.value(xl, yl)))
    return np.stack([v * np.cos(th), v * np.sin(th), w])
