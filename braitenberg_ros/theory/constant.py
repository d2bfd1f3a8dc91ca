# SPDX-License-Identifier: Apache-2.0
"""Constant stimulus (grad S = 0): exact mean and covariance of the SDE model.

With S = s0 everywhere, q = 0, so D2 = 0 and D- = D+ = D1 = F'(s0) sigma(s0) (eq. 6
corrected).  The SDE model becomes::

    dtheta = D1 (dW_r - dW_l) / d          -> theta(t) = theta0 + sqrt(2 Dth) B_t
    dz     = e^{i theta} (F dt + dU),       z = x + i y,  dU = D1 (dW_r + dW_l) / 2

with F = F(s0) constant and the angular diffusion coefficient

    Dth = F'(s0)^2 sigma(s0)^2 / d^2   [rad^2/s],   Var theta(t) = 2 Dth t   (exact).

The paper says only that the heading variance is "proportional" to t; the factor 2 comes
from the two independent sensors.  W_r + W_l and W_r - W_l are independent, so U (variance
D1^2 t / 2) is independent of theta, and the Ito integral of dU has zero mean.  With
E e^{i theta(t)} = e^{i theta0 - Dth t} this gives, exactly,

    E z(t) = z0 + F e^{i theta0} (1 - e^{-Dth t}) / Dth.

Second moments (derived from E e^{i(theta_s - theta_u)} = e^{-Dth |s - u|},
E e^{i(theta_s + theta_u - 2 theta0)} = e^{-Dth (3 min + max)} and
E[X e^{iX}] = i v e^{-v/2} for X ~ N(0, v)), with w = z - z0::

    E |w|^2       = 2 F^2 (Dth t - 1 + e^{-Dth t}) / Dth^2 + D1^2 t / 2
    E w^2         = e^{2 i theta0} [ (2 F^2 / (3 Dth^2)) ((1 - e^{-x}) - (1 - e^{-4x})/4)
                                     + D1^2 (1 - e^{-4x}) / (8 Dth) ],   x = Dth t
    E[w (theta - theta0)] = 2 i F e^{i theta0} (1 - e^{-x} (1 + x)) / Dth

from which Var x, Var y, Cov(x, y), Cov(x, theta), Cov(y, theta) follow.  All formulas
are evaluated with series near Dth t = 0 (and reduce to the noiseless straight line when
sigma = 0).  Units: m, rad, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from braitenberg_ros.model import Constant, Scenario

__all__ = ["ConstantTheory"]

FloatArray = NDArray[np.float64]

_SMALL = 0.05  # below this x = Dth t use the power series (20 terms: error << 1e-16)
_TERMS = 20


def _series(x: FloatArray, coef: list[float]) -> FloatArray:
    out = np.zeros_like(x)
    for c in reversed(coef):
        out = out * x + c
    return out


def _e1(x: FloatArray) -> FloatArray:
    """(1 - e^{-x}) / x."""
    coef = [(-1.0) ** (n + 1) / math.factorial(n) for n in range(1, _TERMS + 1)]
    xs = np.where(x < _SMALL, 1.0, x)  # safe argument for the closed form
    return np.where(x < _SMALL, _series(x, coef), -np.expm1(-xs) / xs)


def _e2(x: FloatArray) -> FloatArray:
    """(x - 1 + e^{-x}) / x^2."""
    coef = [(-1.0) ** n / math.factorial(n) for n in range(2, _TERMS + 2)]
    xs = np.where(x < _SMALL, 1.0, x)  # safe argument for the closed form
    return np.where(x < _SMALL, _series(x, coef), (xs + np.expm1(-xs)) / xs**2)


def _e3(x: FloatArray) -> FloatArray:
    """(1 - e^{-x} (1 + x)) / x^2."""
    coef = [(-1.0) ** n * (n - 1) / math.factorial(n) for n in range(2, _TERMS + 2)]
    xs = np.where(x < _SMALL, 1.0, x)  # safe argument for the closed form
    return np.where(x < _SMALL, _series(x, coef), (1.0 - np.exp(-xs) * (1.0 + xs)) / xs**2)


def _e4(x: FloatArray) -> FloatArray:
    """((1 - e^{-x}) - (1 - e^{-4x})/4) / x^2."""
    coef = [
        (-1.0) ** (n + 1) * (1.0 - 4.0 ** (n - 1)) / math.factorial(n) for n in range(2, _TERMS + 2)
    ]
    xs = np.where(x < _SMALL, 1.0, x)  # safe argument for the closed form
    closed = (-np.expm1(-xs) + 0.25 * np.expm1(-4.0 * xs)) / xs**2
    return np.where(x < _SMALL, _series(x, coef), closed)


@dataclass(frozen=True)
class ConstantTheory:
    """Exact moments of the SDE model in a constant stimulus s0.

    Parameters
    ----------
    speed : float
        F(s0) in m/s.
    gain : float
        D1 = F'(s0) sigma(s0), in m/s^(1/2) (its sign is irrelevant).
    wheelbase : float
        d in m.
    initial_pose : (float, float, float)
        (x0 [m], y0 [m], theta0 [rad]).
    """

    speed: float
    gain: float
    wheelbase: float
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> ConstantTheory:
        """Build from a scenario with a constant stimulus (any connection and noise law).

        Raises
        ------
        ValueError
            If the stimulus is not of type 'constant'.
        """
        stim = scenario.stimulus
        if not isinstance(stim, Constant):
            raise ValueError(
                "ConstantTheory needs stimulus type 'constant'; scenario "
                f"{scenario.source!r} has stimulus type {scenario.types['stimulus']!r}"
            )
        s0 = np.asarray(float(stim.level))
        conn, noise = scenario.connection, scenario.noise
        gain = float(conn.dF(s0)) * float(noise.sigma(s0))
        return cls(float(conn.F(s0)), gain, scenario.vehicle.wheelbase, scenario.initial_pose)

    @property
    def diffusion(self) -> float:
        """Angular diffusion coefficient Dth = F'(s0)^2 sigma(s0)^2 / d^2 in rad^2/s."""
        return (self.gain / self.wheelbase) ** 2

    def heading_variance(self, t: ArrayLike) -> FloatArray:
        """Var theta(t) = 2 F'(s0)^2 sigma(s0)^2 t / d^2 = 2 Dth t, exact (rad^2)."""
        return 2.0 * self.diffusion * np.asarray(t, dtype=float)

    def mean_position(self, t: ArrayLike) -> FloatArray:
        """Exact (E x(t), E y(t)) in m, shape (T, 2).

        E x + i E y = (x0 + i y0) + F(s0) e^{i theta0} (1 - e^{-Dth t}) / Dth.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        x0, y0, th0 = self.initial_pose
        z = (x0 + 1j * y0) + self.speed * np.exp(1j * th0) * t * _e1(self.diffusion * t)
        return np.stack([z.real, z.imag], axis=1)

    def mean(self, t: ArrayLike) -> FloatArray:
        """Exact mean (E x, E y, E theta) in (m, m, rad), shape (T, 3); E theta = theta0."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        xy = self.mean_position(t)
        return np.column_stack([xy, np.full(t.shape, self.initial_pose[2])])

    def covariance(self, t: ArrayLike) -> FloatArray:
        """Exact covariance of (x, y, theta), shape (T, 3, 3) (formulas in the module doc)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        th0 = self.initial_pose[2]
        Dth, F, G = self.diffusion, self.speed, self.gain
        x = Dth * t
        m = F * np.exp(1j * th0) * t * _e1(x)  # E w
        abs2 = 2.0 * F**2 * t**2 * _e2(x) + 0.5 * G**2 * t
        # D1^2 (1 - e^{-4x}) / (8 Dth) = D1^2 t (1 - e^{-4x}) / (8 x) = D1^2 t _e1(4x) / 2
        sq = np.exp(2j * th0) * ((2.0 / 3.0) * F**2 * t**2 * _e4(x) + 0.5 * G**2 * t * _e1(4 * x))
        wth = 2j * F * np.exp(1j * th0) * Dth * t**2 * _e3(x)
        tot = abs2 - np.abs(m) ** 2  # Var x + Var y
        dif = sq - m**2  # (Var x - Var y) + 2 i Cov(x, y)
        C = np.empty((t.size, 3, 3))
        C[:, 0, 0] = 0.5 * (tot + dif.real)
        C[:, 1, 1] = 0.5 * (tot - dif.real)
        C[:, 0, 1] = C[:, 1, 0] = 0.5 * dif.imag
        C[:, 0, 2] = C[:, 2, 0] = wth.real
        C[:, 1, 2] = C[:, 2, 1] = wth.imag
        C[:, 2, 2] = self.heading_variance(t)
        return C
