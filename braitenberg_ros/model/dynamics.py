# SPDX-License-Identifier: Apache-2.0
"""One Euler--Maruyama step of the two models of vehicle 3a (vectorised over paths).

Every function takes the :class:`~braitenberg_ros.model.value.Model` first.  A *state* is
an array of shape (3, ...) holding x [m], y [m], theta [rad] (theta unwrapped); a *noise*
sample is an array of shape (2, ...) of standard normals in the order (right, left), the
order of the randomness contract (:mod:`.rng`).  The trailing axes are the paths.

Two different models (model-notes, "Discretisation"):

* **sensor model** -- what a real robot (and the ROS loop) computes: each sensor at
  its true position reads ``S(x_s) + sigma(S(x_s)) xi / sqrt(h)`` (white noise of
  intensity sigma sampled at step h), each wheel runs at ``F(reading)``
  (ipsilateral), and the body twist ``v = (v_r + v_l)/2, omega = (v_r - v_l)/d`` is
  held for the step.  :func:`sensor_readings`, :func:`wheel_twist` and
  :func:`integrate_pose` are the three stages; the ROS nodes call them (simulator:
  readings and pose; controller: twist), and so does the *numpy* backend of the batch
  engine through :func:`sensor_step`.  The numba backend re-implements the same
  arithmetic in fused kernels (``engines/kernels.py``), tested against these functions
  to 1e-12; it does not call them.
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
from numpy.typing import ArrayLike, NDArray

from .connection import scalar_F
from .noise import scalar_sigma
from .stimulus import scalar_value
from .value import Model

__all__ = [
    "ScalarModel",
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
    model: Model, h: float, state: ArrayLike, noise: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Noisy readings of the right and left sensors, held for one step.

    s_k = S(x_k) + sigma(S(x_k)) xi_k / sqrt(h), k in {r, l}, with the sensors at
    x -/+ (delta/2) e_p (model-notes, "Discretisation").

    Parameters
    ----------
    model : Model
    h : float
        Step in s (> 0).
    state : array (3, ...)
        x [m], y [m], theta [rad].
    noise : array (2, ...)
        Standard normals (xi_r, xi_l).

    Returns
    -------
    readings : array (2, ...)
        (s_r, s_l), stimulus units.
    variances : array (2, ...)
        Their per-sample noise variances sigma(S_k)^2 / h.
    """
    x, y, theta = np.asarray(state, dtype=np.float64)
    xi_r, xi_l = np.asarray(noise, dtype=np.float64)
    xr, yr, xl, yl = model.vehicle.sensor_positions(x, y, theta)
    sr = model.stimulus.value(xr, yr)
    sl = model.stimulus.value(xl, yl)
    inv = 1.0 / math.sqrt(h)
    sig_r = model.noise.sigma(sr)
    sig_l = model.noise.sigma(sl)
    return (
        np.stack([sr + sig_r * inv * xi_r, sl + sig_l * inv * xi_l]),
        np.stack([sig_r * sig_r / h, sig_l * sig_l / h]),
    )


def wheel_twist(model: Model, readings: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Vehicle 3a controller: v_r = F(s_r), v_l = F(s_l) -> (v [m/s], omega [rad/s]).

    ``readings`` is (s_r, s_l), shape (2, ...); v = (v_r + v_l)/2, omega = (v_r - v_l)/d.
    """
    s_r, s_l = np.asarray(readings, dtype=np.float64)
    return model.vehicle.twist(model.connection.F(s_r), model.connection.F(s_l))


def integrate_pose(
    h: float, state: ArrayLike, v: FloatArray | float, omega: FloatArray | float
) -> FloatArray:
    """Euler step of the unicycle with the twist held: x += v cos th h, ..., th += omega h.

    ``state`` (3, ...) is x [m], y [m], theta [rad]; v in m/s, omega in rad/s, h in s.
    Returns the new state (3, ...).  theta is *not* wrapped, so it stays continuous
    (unwrapped) along a path.
    """
    x, y, theta = np.asarray(state, dtype=np.float64)
    return np.stack([x + v * np.cos(theta) * h, y + v * np.sin(theta) * h, theta + omega * h])


def sensor_step(model: Model, h: float, state: ArrayLike, noise: ArrayLike) -> FloatArray:
    """One step of the sensor model: readings -> F -> twist -> Euler pose update.

    ``state`` (3, ...), ``noise`` (2, ...) standard normals (right, left); returns the new
    state (3, ...).
    """
    readings, _ = sensor_readings(model, h, state, noise)
    v, omega = wheel_twist(model, readings)
    return integrate_pose(h, state, v, omega)


class ScalarModel:
    """The sensor model's three stages for one vehicle, on floats (the ROS nodes' per step).

    :func:`sensor_readings`, :func:`wheel_twist` and :func:`integrate_pose` for a single
    pose, with the same operations in the same order on Python floats (numpy's
    ``exp``, ``sin`` and ``cos``), so that every result equals the array functions' to the
    bit; numpy's per-call cost on scalars (about 50 us a step in all) is what it saves.
    The stimulus, noise law and connection are evaluated through their ``*_scalar``
    methods where they have them (:func:`~.stimulus.scalar_value`, ...).

    Parameters
    ----------
    model : Model
    h : float
        Step in s (> 0).
    """

    def __init__(self, model: Model, h: float) -> None:
        self.model = model
        self.h = float(h)
        self._inv = 1.0 / math.sqrt(h)
        self._half = 0.5 * model.vehicle.sensor_separation
        self._d = model.vehicle.wheelbase
        self._S = scalar_value(model.stimulus)
        self._sigma = scalar_sigma(model.noise)
        self._F = scalar_F(model.connection)

    def readings(
        self, x: float, y: float, theta: float, xi_r: float, xi_l: float
    ) -> tuple[float, float, float, float]:
        """(s_r, s_l, sigma(S_r)^2 / h, sigma(S_l)^2 / h) at the pose (x, y [m], theta [rad]).

        s_k = S(x_k) + sigma(S(x_k)) xi_k / sqrt(h), the sensors at x -/+ (delta/2) e_p,
        e_p = (-sin th, cos th): :func:`sensor_readings` for one pose and the normals
        (xi_r, xi_l).
        """
        ox = -self._half * float(np.sin(theta))
        oy = self._half * float(np.cos(theta))
        sr = self._S(x - ox, y - oy)
        sl = self._S(x + ox, y + oy)
        sig_r = self._sigma(sr)
        sig_l = self._sigma(sl)
        inv, h = self._inv, self.h
        return (
            sr + sig_r * inv * xi_r,
            sl + sig_l * inv * xi_l,
            sig_r * sig_r / h,
            sig_l * sig_l / h,
        )

    def twist(self, s_r: float, s_l: float) -> tuple[float, float]:
        """v = (F(s_r) + F(s_l)) / 2 [m/s], omega = (F(s_r) - F(s_l)) / d [rad/s].

        :func:`wheel_twist` for one pair of readings.
        """
        v_r, v_l = self._F(s_r), self._F(s_l)
        return 0.5 * (v_r + v_l), (v_r - v_l) / self._d

    def pose(
        self, x: float, y: float, theta: float, v: float, omega: float
    ) -> tuple[float, float, float]:
        """Euler step: (x + v cos th h, y + v sin th h, th + omega h), :func:`integrate_pose`."""
        h = self.h
        return (
            x + v * float(np.cos(theta)) * h,
            y + v * float(np.sin(theta)) * h,
            theta + omega * h,
        )


def _midpoint_terms(
    model: Model, x: FloatArray, y: FloatArray, theta: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Return cos th, sin th, S, q = grad S . e_p and F'(S) at the midpoint."""
    c = np.cos(theta)
    s = np.sin(theta)
    both = getattr(model.stimulus, "value_and_gradient", None)  # one exp for a Gaussian
    if both is not None:
        S, (gx, gy) = both(x, y)
    else:
        S = model.stimulus.value(x, y)
        gx, gy = model.stimulus.gradient(x, y)
    return c, s, S, -gx * s + gy * c, model.connection.dF(S)


def _turn_rate(model: Model, Fp: FloatArray, q: FloatArray) -> FloatArray:
    """Drift turn rate of eq. (6): -(delta/d) F'(S) q [rad/s]."""
    return -(model.vehicle.sensor_separation / model.vehicle.wheelbase) * Fp * q


def sde_coefficients(
    model: Model, state: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Drift speed and noise coefficients of eq. (6), corrected, at ``state`` (3, ...).

    Returns
    -------
    F, w : arrays
        Speed F(S) [m/s] and drift turn rate w = -(delta/d) F'(S) q [rad/s].
    cos_th, sin_th : arrays
        Heading components.
    Dm, Dp : arrays
        D- = D1 - D2 and D+ = D1 + D2 (D1 = F' sigma, D2 = (delta/2) q (F'' sigma + F' sigma')).
    """
    x, y, theta = np.asarray(state, dtype=np.float64)
    c, s, S, q, Fp = _midpoint_terms(model, x, y, theta)
    sig = model.noise.sigma(S)
    D1 = Fp * sig
    D2 = (
        (0.5 * model.vehicle.sensor_separation)
        * q
        * (model.connection.d2F(S) * sig + Fp * model.noise.dsigma(S))
    )
    return model.connection.F(S), _turn_rate(model, Fp, q), c, s, D1 - D2, D1 + D2


def sde_step(model: Model, h: float, state: ArrayLike, noise: ArrayLike) -> FloatArray:
    """One Euler--Maruyama step of eq. (6), corrected, with dW_k = sqrt(h) xi_k.

    ``state`` (3, ...), ``noise`` (2, ...) standard normals (right, left); returns the new
    state (3, ...).
    """
    x, y, theta = np.asarray(state, dtype=np.float64)
    xi_r, xi_l = np.asarray(noise, dtype=np.float64)
    F, w, c, s, Dm, Dp = sde_coefficients(model, state)
    rh = math.sqrt(h)
    a = Dm * xi_r * rh
    b = Dp * xi_l * rh
    along = F * h + 0.5 * (a + b)
    d = model.vehicle.wheelbase
    return np.stack([x + along * c, y + along * s, theta + w * h + (a - b) / d])


def sde_drift(model: Model, state: ArrayLike) -> FloatArray:
    """Drift f(x, y, th) = (F cos th, F sin th, -(delta/d) F' q) of eq. (6); ``state`` (3, ...)."""
    x, y, th = np.asarray(state, dtype=np.float64)
    c, s, S, q, Fp = _midpoint_terms(model, x, y, th)
    F = model.connection.F(S)
    w = _turn_rate(model, Fp, q)
    return np.stack([F * c, F * s, w])


def sensor_drift(model: Model, state: ArrayLike) -> FloatArray:
    """Noiseless sensor-model velocity: v = (F(S_r) + F(S_l))/2, omega = (F(S_r) - F(S_l))/d."""
    x, y, th = np.asarray(state, dtype=np.float64)
    xr, yr, xl, yl = model.vehicle.sensor_positions(x, y, th)
    F = model.connection.F
    v, w = model.vehicle.twist(F(model.stimulus.value(xr, yr)), F(model.stimulus.value(xl, yl)))
    return np.stack([v * np.cos(th), v * np.sin(th), w])
