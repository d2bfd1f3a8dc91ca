# SPDX-License-Identifier: Apache-2.0
"""Moment equations (9), (13), (14) of the SDE model, *corrected*, for any scenario.

The SDE model (eq. 6 corrected, Ito; see :mod:`braitenberg_ros.model.dynamics`) is

    dX = f(X) dt + G(X) dW,    X = (x, y, theta),  W = (W_r, W_l),

with drift ``f = (F cos th, F sin th, -(delta/d) F'(S) q)``, ``q = grad S . e_p``, and the
3x2 noise matrix (columns for dW_r and dW_l, read off :func:`~braitenberg_ros.model.sde_step`)

    G = [[ D-/2 cos th,  D+/2 cos th],
         [ D-/2 sin th,  D+/2 sin th],
         [ D-/d,        -D+/d       ]].

Expanding f about the mean mu (to second order in the mean equation, to first order in
the covariance equation), evaluating G at the mean and dropping third and higher central
moments (the closure) gives

    mu_dot_i  = f_i(mu) + 1/2 tr(H_i(mu) Sigma),                 i = x, y, theta   (9), (13)
    Sigma_dot = J(mu) Sigma + Sigma J(mu)^T + G(mu) G(mu)^T                        (14)

with J = df/dX the Jacobian and H_i = d^2 f_i / dX^2 the Hessian of component i.

Corrections to the paper (model-notes.md): the printed mean equation omits the factor 1/2
in front of the trace term (without it the closure leaves the Monte Carlo band far
sooner), and the noise matrix uses the corrected D1 = F' sigma (the printed delta^2 term
of eq. 5 dropped).  mu and Sigma are integrated *together*, as one ODE system of
dimension 3 + 9.  The closure is an approximation: for nonlinear drift it drifts away
from the true moments over time, and that divergence is real, not sampling error.

Measured on Fig. 3 (Gaussian source, sigma0 = 0.1, 4000 Monte Carlo paths of the SDE
model, test_theory_moments.py): the mean stays inside the 4 SE band up to at least 2 s;
the covariance is inside it up to ~1 s and leaves it by 1.5-2 s (cov_xy, cov_yy,
cov_ytheta; ~15 SE by 3 s).  The relative closure error grows like sigma0^2.  With the
factor 1 (as printed) or 0 instead of 1/2 the mean is > 6 SE off already at 1 s.

Units: x, y in m, theta in rad, t in s; Sigma in m^2, m rad, rad^2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from braitenberg_ros.model import Model, Scenario, sde_coefficients, sde_drift

__all__ = [
    "MomentSolution",
    "drift",
    "drift_hessian",
    "drift_jacobian",
    "moment_equations",
    "moment_rhs",
    "noise_matrix",
]

FloatArray = NDArray[np.float64]


def drift(model: Model, mu: ArrayLike) -> FloatArray:
    """Return the drift f(mu) of the SDE model, shape (3,) (a thin wrapper of ``sde_drift``)."""
    return np.asarray(sde_drift(model, np.asarray(mu, dtype=float)), dtype=float)


def drift_jacobian(model: Model, mu: ArrayLike) -> FloatArray:
    """Analytic Jacobian J = df/dX of the SDE-model drift at one state, shape (3, 3).

    With c = cos th, s = sin th, S_x, S_y the gradient, S_xx, S_xy, S_yy the Hessian of the
    stimulus, q = -S_x s + S_y c and p = grad S . e = S_x c + S_y s::

        d(F c)/dx = F' S_x c     d(F c)/dy = F' S_y c     d(F c)/dth = -F s
        d(F s)/dx = F' S_x s     d(F s)/dy = F' S_y s     d(F s)/dth =  F c
        w = -(delta/d) F' q:
        dw/dx  = -(delta/d) (F'' S_x q + F' (-S_xx s + S_xy c))
        dw/dy  = -(delta/d) (F'' S_y q + F' (-S_xy s + S_yy c))
        dw/dth =  (delta/d) F' p

    Units: rows (m/s, m/s, rad/s), columns (m, m, rad).
    """
    stimulus, connection, vehicle = model.stimulus, model.connection, model.vehicle
    x, y, th = (float(v) for v in np.asarray(mu, dtype=float))
    c, s = np.cos(th), np.sin(th)
    S = float(stimulus.value(x, y))
    gx, gy = (float(v) for v in stimulus.gradient(x, y))
    hxx, hxy, hyy = (float(v) for v in stimulus.hessian(x, y))
    F = float(connection.F(S))
    F1 = float(connection.dF(S))
    F2 = float(connection.d2F(S))
    r = vehicle.sensor_separation / vehicle.wheelbase
    q = -gx * s + gy * c
    p = gx * c + gy * s
    return np.array(
        [
            [F1 * gx * c, F1 * gy * c, -F * s],
            [F1 * gx * s, F1 * gy * s, F * c],
            [
                -r * (F2 * gx * q + F1 * (-hxx * s + hxy * c)),
                -r * (F2 * gy * q + F1 * (-hxy * s + hyy * c)),
                r * F1 * p,
            ],
        ]
    )


def _fd_steps(mu: FloatArray) -> FloatArray:
    # central differences of an analytic Jacobian: truncation O(h^2), round-off O(eps/h);
    # h ~ eps^(1/3) balances them (~1e-10 relative error).
    return np.cbrt(np.finfo(float).eps) * np.maximum(1.0, np.abs(mu))


def drift_hessian(model: Model, mu: ArrayLike) -> FloatArray:
    """Hessians H_i = d^2 f_i / dX^2 of the drift at one state, shape (3, 3, 3) as H[i, j, k].

    Computed by central differences of the analytic :func:`drift_jacobian` (step
    eps^(1/3) max(1, |mu_j|), error ~1e-10 relative) and symmetrised in (j, k).  Finite
    differences are used because the analytic Hessian of the turn rate needs F''' and
    third derivatives of S, which the model layer does not provide.
    """
    mu = np.asarray(mu, dtype=float)
    steps = _fd_steps(mu)
    H = np.empty((3, 3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = steps[k]
        jp = drift_jacobian(model, mu + e)
        jm = drift_jacobian(model, mu - e)
        H[:, :, k] = (jp - jm) / (2.0 * steps[k])
    return 0.5 * (H + H.transpose(0, 2, 1))


def noise_matrix(model: Model, mu: ArrayLike) -> FloatArray:
    """Return the 3x2 noise matrix G(mu) of corrected eq. (6): columns for dW_r and dW_l.

    ``G[:, 0] = (D-/2 cos th, D-/2 sin th, D-/d)``, ``G[:, 1] = (D+/2 cos th, D+/2 sin th,
    -D+/d)`` with D-/+ = D1 -/+ D2 from :func:`~braitenberg_ros.model.sde_coefficients`
    (the same signs as :func:`~braitenberg_ros.model.sde_step`).
    """
    x, y, th = (float(v) for v in np.asarray(mu, dtype=float))
    c, s, Dm, Dp = (float(v) for v in sde_coefficients(model, (x, y, th))[2:])
    d = model.vehicle.wheelbase
    return np.array([[0.5 * Dm * c, 0.5 * Dp * c], [0.5 * Dm * s, 0.5 * Dp * s], [Dm / d, -Dp / d]])


def moment_rhs(model: Model, mu: ArrayLike, cov: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Right-hand side of the corrected moment equations (9), (13), (14).

    Returns
    -------
    mu_dot : (3,) array
        f(mu) + 1/2 tr(H_i(mu) Sigma) (the 1/2 is missing in the paper).
    cov_dot : (3, 3) array
        J Sigma + Sigma J^T + G G^T, all at the mean.
    """
    mu = np.asarray(mu, dtype=float)
    cov = np.asarray(cov, dtype=float)
    f = drift(model, mu)
    J = drift_jacobian(model, mu)
    H = drift_hessian(model, mu)
    G = noise_matrix(model, mu)
    mu_dot = f + 0.5 * np.einsum("ijk,jk->i", H, cov)
    JS = J @ cov
    return mu_dot, JS + JS.T + G @ G.T


@dataclass(frozen=True)
class MomentSolution:
    """Solution of the moment equations.

    Attributes
    ----------
    t : (T,) array
        Times in s.
    mean : (T, 3) array
        mu(t) = (x [m], y [m], theta [rad]) (theta unwrapped).
    cov : (T, 3, 3) array
        Sigma(t), symmetric.
    success : bool
        Whether ``solve_ivp`` reached the end.
    message : str
        ``solve_ivp``'s message.
    """

    t: FloatArray
    mean: FloatArray
    cov: FloatArray
    success: bool
    message: str


def moment_equations(
    scenario: Scenario,
    t_eval: ArrayLike | None = None,
    *,
    cov0: ArrayLike | None = None,
    method: str = "LSODA",
    rtol: float = 1e-9,
    atol: float = 1e-12,
) -> MomentSolution:
    """Integrate the corrected moment equations (9), (13), (14) jointly for a scenario.

    Solves, as one ODE system of dimension 12 (mu and the full 3x3 Sigma)::

        mu_dot_i  = f_i(mu) + 1/2 tr(H_i(mu) Sigma)
        Sigma_dot = J(mu) Sigma + Sigma J(mu)^T + G(mu) G(mu)^T

    from mu(0) = ``scenario.initial_pose`` and Sigma(0) = ``cov0`` (default 0, a
    deterministic start), with f, J, H the drift of the SDE model (eq. 6 corrected), its
    Jacobian and Hessians, and G the 3x2 noise matrix (:func:`noise_matrix`).

    Corrections to the printed paper: the factor 1/2 in the trace term, D1 = F' sigma
    without the delta^2 term.  The closure is exact only when f is linear in the state and
    G is constant; otherwise it is a small-noise approximation that drifts away from the
    true moments over time (the SDE model, not the sensor model, is approximated).

    Parameters
    ----------
    scenario : Scenario
        Any scenario (stimulus, connection, noise law, vehicle, initial pose, duration).
    t_eval : array_like, optional
        Output times in s, increasing, starting at >= 0; default the scenario's step grid
        ``0, h, ..., duration``.
    cov0 : (3, 3) array_like, optional
        Initial covariance (default zeros).
    method, rtol, atol :
        Passed to :func:`scipy.integrate.solve_ivp` (LSODA or RK45 with tight tolerances).

    Returns
    -------
    MomentSolution
        ``.t``, ``.mean`` (T, 3), ``.cov`` (T, 3, 3), ``.success``, ``.message``.
    """
    if t_eval is None:
        t_eval = np.arange(scenario.n_steps + 1) * scenario.step
    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.ndim != 1 or t_eval.size == 0:
        raise ValueError("t_eval must be a non-empty 1-d array of times")
    if np.any(np.diff(t_eval) < 0) or t_eval[0] < 0:
        raise ValueError("t_eval must be increasing and >= 0")
    model = scenario.model
    mu0 = np.asarray(scenario.initial_pose, dtype=float)
    S0 = np.zeros((3, 3)) if cov0 is None else np.asarray(cov0, dtype=float).reshape(3, 3)

    def rhs(_t: float, z: FloatArray) -> FloatArray:
        mu = z[:3]
        cov = z[3:].reshape(3, 3)
        cov = 0.5 * (cov + cov.T)
        mu_dot, cov_dot = moment_rhs(model, mu, cov)
        return np.concatenate([mu_dot, cov_dot.ravel()])

    z0 = np.concatenate([mu0, S0.ravel()])
    t_end = float(t_eval[-1])
    if t_end == 0.0:
        n = t_eval.size
        return MomentSolution(
            t_eval, np.tile(mu0, (n, 1)), np.tile(S0, (n, 1, 1)), True, "t_eval is all zero"
        )
    sol = solve_ivp(rhs, (0.0, t_end), z0, method=method, t_eval=t_eval, rtol=rtol, atol=atol)
    Y = sol.y.T
    mean = Y[:, :3]
    cov = Y[:, 3:].reshape(-1, 3, 3)
    cov = 0.5 * (cov + cov.transpose(0, 2, 1))
    return MomentSolution(np.asarray(sol.t), mean, cov, bool(sol.success), str(sol.message))
