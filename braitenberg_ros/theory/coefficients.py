# SPDX-License-Identifier: Apache-2.0
"""Drift f and noise matrix G of the Euler--Maruyama map of either model, at many points.

Both models step as X' = X + h f(X) + sqrt(h) G(X) xi' with E xi' = 0, Cov xi' = I
(closures.md sections 2-3), so a closure only needs f and G at its quadrature points:

* **SDE model** (eq. 6 corrected): f = (F cos th, F sin th, -(delta/d) F'(S) q) and the
  columns of G are D- (cos th/2, sin th/2, 1/d) and D+ (cos th/2, sin th/2, -1/d), all at
  the midpoint (``sde_coefficients`` of the model layer).
* **sensor model** (what the ROS loop computes): one step from X reads
  s_k = S_k + sigma_k xi_k / sqrt(h) at the true sensor positions and drives with
  v = (F(s_r) + F(s_l))/2, omega = (F(s_r) - F(s_l))/d.  Its conditional moments give::

      f_sen = (vbar cos th, vbar sin th, omegabar),  vbar = (Fbar_r + Fbar_l)/2,
      omegabar = (Fbar_r - Fbar_l)/d,   Fbar_k = E_xi F(S_k + sigma_k xi / sqrt(h)),
      G_sen columns g_r (cos th/2, sin th/2, 1/d) and g_l (cos th/2, sin th/2, -1/d),
      g_k^2 = h Var_xi F(S_k + sigma_k xi / sqrt(h)).

  Linear F = a0 - a1 s: Fbar_k = F(S_k), g_k^2 = a1^2 sigma_k^2, and the sensor model *is*
  the EM discretisation of dX = f_sen dt + G_sen dW, exactly.  Exponential
  F = a0 exp(-s/c): with u^2 = sigma_k^2 / (c^2 h) (lognormal, exact),
  Fbar_k = F(S_k) exp(u^2/2) and g_k^2 = h Fbar_k^2 (exp(u^2) - 1).  Any other F: 40-point
  Gauss--Hermite in xi.  The per-step noise xi' is then not Gaussian; the moment map
  uses only its first two moments, which it has exactly, and the ``mixture`` closure
  also its skewness (``Coefficients.skewness``, :func:`sensor_wheel_skewness`).

For linear F, additive noise and a linear stimulus the two models' coefficients are
equal (the SDE model is the sensor model's expansion about the midpoint, which is exact
there); elsewhere they differ at O(delta^2).  Units: f in (m/s, m/s, rad/s), G in
(m, m, rad) / sqrt(s); h in s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.typing import NDArray

from braitenberg_ros.model import Exponential, Linear, Model, ModelKind, sde_coefficients
from braitenberg_ros.model.connection import Connection

__all__ = [
    "MODELS",
    "ClosureError",
    "Coefficients",
    "coefficients",
    "sensor_wheel_moments",
    "sensor_wheel_skewness",
]

FloatArray = NDArray[np.float64]

#: The models a theory can describe.
MODELS = tuple(str(k) for k in ModelKind)

#: u^2 = sigma^2 / (c^2 h) above which E F^2 = F^2 exp(2 u^2) of the exponential
#: connection overflows a float (exp(709) is the largest).
_MAX_U2 = 350.0


@cache
def _gauss_hermite() -> tuple[FloatArray, FloatArray]:
    """Return the 40-point Gauss--Hermite rule for E g(xi), xi ~ N(0, 1) (weights sum to 1).

    Computed on first use: the linear and exponential connections (closed forms) and
    the start-up of ``braitenberg theory`` need neither it nor numpy.polynomial.
    """
    from numpy.polynomial.hermite_e import hermegauss

    x, w = hermegauss(40)
    return x, w / w.sum()


class ClosureError(ValueError):
    """A scenario, model or closure the theory cannot handle (the message says why)."""


#: f, G at points (P, 3) -> ((P, 3), (P, 3, 2)).
DriftDiffusion = Callable[[FloatArray], tuple[FloatArray, FloatArray]]
#: The skewness of each noise column's xi' at points (P, 3) -> (P, 2).
NoiseSkewness = Callable[[FloatArray], FloatArray]


@dataclass(frozen=True)
class Coefficients:
    """The EM map's coefficients of one model of one scenario at one step h.

    Attributes
    ----------
    model : {"sde", "sensor"}
        Which model.
    h : float
        The step in s (the sensor model's coefficients depend on it).
    evaluate : callable
        ``evaluate(X)`` with X of shape (P, 3) (x [m], y [m], theta [rad]) returns
        f (P, 3) and G (P, 3, 2) (columns for the right and left sensor's noise).
    skewness : callable or None
        ``skewness(X)`` returns gamma (P, 2), the skewness E xi'^3 of each column's
        standardised per-step noise (the two columns are independent), where it is not
        Gaussian: the sensor model with a nonlinear F.  None where the per-step noise is
        exactly Gaussian (the SDE model; the sensor model with a linear F), so that the
        closures are then exactly those of the Gaussian case.
    """

    model: str
    h: float
    evaluate: DriftDiffusion
    skewness: NoiseSkewness | None = None

    def drift(self, X: FloatArray) -> FloatArray:
        """F(X) only, (P, 3)."""
        return self.evaluate(X)[0]


def _columns(c: FloatArray, s: FloatArray, gr: FloatArray, gl: FloatArray, d: float) -> FloatArray:
    """G with columns gr (c/2, s/2, 1/d) and gl (c/2, s/2, -1/d), (P, 3, 2)."""
    G = np.empty((len(c), 3, 2))
    G[:, 0, 0] = 0.5 * gr * c
    G[:, 1, 0] = 0.5 * gr * s
    G[:, 2, 0] = gr / d
    G[:, 0, 1] = 0.5 * gl * c
    G[:, 1, 1] = 0.5 * gl * s
    G[:, 2, 1] = -gl / d
    return G


def sensor_wheel_moments(
    connection: Connection, S: FloatArray, sigma: FloatArray, h: float
) -> tuple[FloatArray, FloatArray]:
    """Fbar = E F(S + sigma xi / sqrt(h)) and g^2 = h Var F(S + sigma xi / sqrt(h)).

    Exact for :class:`~braitenberg_ros.model.Linear` (Fbar = F(S), g^2 = a1^2 sigma^2) and
    :class:`~braitenberg_ros.model.Exponential` (lognormal, module docstring); 40-point
    Gauss--Hermite otherwise.  Units: m/s and m^2/s.
    """
    if isinstance(connection, Linear):
        return np.asarray(connection.F(S), dtype=float), (connection.a1 * sigma) ** 2
    if isinstance(connection, Exponential):
        u2 = sigma * sigma / (connection.scale**2 * h)
        if np.any(u2 > _MAX_U2):
            raise ClosureError(
                "sensor model with an exponential connection: sigma^2 / (scale^2 h) = "
                f"{float(np.max(u2)):.4g} > {_MAX_U2:g}, so E F^2 = F^2 exp(2 sigma^2 / "
                "(scale^2 h)) overflows; use a larger step, a larger connection.scale or "
                "the sde model"
            )
        fbar = connection.F(S) * np.exp(0.5 * u2)
        return fbar, h * fbar * fbar * np.expm1(u2)
    gh_x, gh_w = _gauss_hermite()
    readings = S[..., None] + (sigma / math.sqrt(h))[..., None] * gh_x
    vals = connection.F(readings)
    fbar = vals @ gh_w
    return fbar, h * np.maximum(((vals - fbar[..., None]) ** 2) @ gh_w, 0.0)


def sensor_wheel_skewness(
    connection: Connection, S: FloatArray, sigma: FloatArray, h: float
) -> FloatArray:
    """Skewness of F(S + sigma xi / sqrt(h)), xi ~ N(0, 1): E (F - Fbar)^3 / Var F^(3/2).

    Exponential F = a0 exp(-s/c): F = F(S) exp(-u xi), u^2 = sigma^2 / (c^2 h), is
    lognormal, with skewness (exp(u^2) + 2) sqrt(exp(u^2) - 1) (> 0 whatever the sign
    of u; 6.18 at u^2 = 1).  Linear F: 0.  Any other F: 40-point Gauss--Hermite in xi.
    Where the variance is zero (sigma = 0) the skewness is 0.  Dimensionless.
    """
    if isinstance(connection, Linear):
        return np.zeros(np.shape(S))
    if isinstance(connection, Exponential):
        u2 = np.minimum(sigma * sigma / (connection.scale**2 * h), _MAX_U2)
        e = np.expm1(u2)
        return (e + 3.0) * np.sqrt(e)
    gh_x, gh_w = _gauss_hermite()
    readings = S[..., None] + (sigma / math.sqrt(h))[..., None] * gh_x
    vals = connection.F(readings)
    dev = vals - (vals @ gh_w)[..., None]
    var = (dev**2) @ gh_w
    m3 = (dev**3) @ gh_w
    with np.errstate(divide="ignore", invalid="ignore"):
        g = m3 / var**1.5
    return np.where(var > 0, g, 0.0)


def coefficients(
    model: Model, kind: ModelKind | str, h: float, start: FloatArray | None = None
) -> Coefficients:
    """Return the drift and noise of the ``kind`` model (sde or sensor) of ``model`` at step h.

    ``start`` (3,), if given, is evaluated once so that coefficients that cannot be
    computed fail here, with a message, rather than inside a closure.

    Raises
    ------
    ClosureError
        An unknown model kind, or coefficients that cannot be computed (the message says why).
    """
    if kind not in MODELS:
        raise ClosureError(f"model {kind!r}: must be one of {', '.join(MODELS)}")
    h = float(h)
    skew: NoiseSkewness | None = None
    stim, conn, noise, veh = model.stimulus, model.connection, model.noise, model.vehicle
    d = veh.wheelbase

    if kind == ModelKind.SDE:

        def evaluate(X: FloatArray) -> tuple[FloatArray, FloatArray]:
            F, w, c, s, Dm, Dp = sde_coefficients(model, X.T)
            f = np.stack([F * c, F * s, w], axis=-1)
            return f, _columns(c, s, Dm, Dp, d)
    else:

        def evaluate(X: FloatArray) -> tuple[FloatArray, FloatArray]:
            x, y, th = X[:, 0], X[:, 1], X[:, 2]
            c, s = np.cos(th), np.sin(th)
            xr, yr, xl, yl = veh.sensor_positions(x, y, th)
            S = stim.value(np.concatenate([xr, xl]), np.concatenate([yr, yl]))
            fbar, g2 = sensor_wheel_moments(conn, S, noise.sigma(S), h)
            n = len(x)
            fr, fl = fbar[:n], fbar[n:]
            v = 0.5 * (fr + fl)
            f = np.stack([v * c, v * s, (fr - fl) / d], axis=-1)
            return f, _columns(c, s, np.sqrt(g2[:n]), np.sqrt(g2[n:]), d)

        if not isinstance(conn, Linear):

            def skewness(X: FloatArray) -> FloatArray:
                xr, yr, xl, yl = veh.sensor_positions(X[:, 0], X[:, 1], X[:, 2])
                S = stim.value(np.concatenate([xr, xl]), np.concatenate([yr, yl]))
                g = sensor_wheel_skewness(conn, S, noise.sigma(S), h)
                return np.stack([g[: len(X)], g[len(X) :]], axis=-1)

            skew = skewness

    if start is not None:
        evaluate(np.asarray(start, dtype=float).reshape(1, 3))
    return Coefficients(str(kind), h, evaluate, skew)
