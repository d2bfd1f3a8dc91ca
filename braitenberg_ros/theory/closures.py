# SPDX-License-Identifier: Apache-2.0
"""The Euler--Maruyama moment map and the Taylor and unscented closures that evaluate it.

For one step X' = X + h f(X) + sqrt(h) G(X) xi' (either model, :mod:`.coefficients`) the
first two moments map *exactly* as (closures.md section 3)::

    mu'    = mu + h E[f]
    Sigma' = Sigma + h (C + C^T) + h^2 Cov[f] + h E[G G^T],   C = E[(X - mu)(f - E f)^T]

whatever the law of X.  A closure only says how these expectations are taken over the
unknown law.  Propagating on this map with the data's h (rather than integrating the
continuous limit mu_dot = E f, Sigma_dot = C + C^T + E[G G^T]) makes the first step from
a point mass exact for every closure, and removes the O(h^2) local error of EM that made
the continuous equations "leave the band" at t = h.

* :func:`taylor_step` -- the corrected (13)-(14) on the map: E f = f(mu) + 1/2 tr(H_i Sigma)
  (the 1/2 the paper omits), C = Sigma J^T, Cov f = J Sigma J^T, E GG^T = G(mu) G(mu)^T,
  J and H_i by central differences of f.  As h -> 0 it tends, at order 1, to the
  continuous (13)-(14) of :func:`~braitenberg_ros.theory.moment_equations`.
* :func:`gaussian_step` with :data:`UNSCENTED` -- every expectation over N(mu, Sigma) by the
  6-point cubature rule X = mu + sqrt(3) L (+-e_j), weight 1/6 each, with L = V
  diag(sqrt(lambda)) from Sigma = V diag(lambda) V^T: the points lie on the principal axes
  (a singular Sigma at the deterministic start works).  It is exact for cubic f; the
  7-point rule of closures.md has weight 0 at its centre, which is therefore not
  evaluated.  The choice of L matters beyond degree 3: on Fig. 3 the symmetric root
  L V^T stays in band 3.07 / 2.16 / 1.60 s (seeds 3 / 101 / 202), the principal axes
  3.04 / 2.91 / 3.13 s, as Gauss--Hermite 7^3 (3.03 / 2.90 / 3.12 s).

Units: x, y in m, theta in rad, h in s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .coefficients import Coefficients

__all__ = [
    "UNSCENTED",
    "Rule",
    "gaussian_step",
    "map_expectations",
    "moment_map",
    "moment_map_values",
    "sqrtm_psd",
    "taylor_step",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Rule:
    """A cubature rule for E g(Z), Z ~ N(0, I_3): nodes (Q, 3) and weights (Q,) summing to 1."""

    nodes: FloatArray
    weights: FloatArray


def _unscented() -> Rule:
    e = np.sqrt(3.0) * np.eye(3)
    return Rule(np.concatenate([e, -e]), np.full(6, 1.0 / 6.0))


#: The unscented (cubature) rule: +-sqrt(3) e_j, weight 1/6 (exact to degree 3).
UNSCENTED = _unscented()


def sqrtm_psd(cov: FloatArray, symmetric: bool = False) -> FloatArray:
    """Return a square root L L^T = Sigma of positive semi-definite matrices (..., 3, 3).

    From the eigen decomposition Sigma = V diag(lambda) V^T: L = V diag(sqrt(max(lambda, 0)))
    (columns along the principal axes; the default), or its symmetric form L V^T.  Either
    works when Sigma is singular (a deterministic start) or slightly indefinite by round-off.
    """
    lam, V = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, -1, -2)))
    L = V * np.sqrt(np.maximum(lam, 0.0))[..., None, :]
    return L @ np.swapaxes(V, -1, -2) if symmetric else L


def moment_map(
    coef: Coefficients,
    X: FloatArray,
    w: FloatArray,
    mu: FloatArray,
    cov: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """One step of the exact EM moment map with expectations from weighted points.

    Parameters
    ----------
    coef : Coefficients
        f and G G^T of the model, and h.
    X : (K, Q, 3)
        Points of K laws (the components of a mixture, or one Gaussian).
    w : (Q,)
        Their weights.
    mu, cov : (K, 3), (K, 3, 3)
        The means and covariances the points represent.

    Returns
    -------
    mu', cov' : (K, 3), (K, 3, 3)
    """
    K, Q, _ = X.shape
    f, G = coef.evaluate(X.reshape(K * Q, 3))
    return moment_map_values(coef.h, X, w, mu, cov, f.reshape(K, Q, 3), G.reshape(K, Q, 3, 2))


def moment_map_values(
    h: float,
    X: FloatArray,
    w: FloatArray,
    mu: FloatArray,
    cov: FloatArray,
    f: FloatArray,
    G: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """:func:`moment_map` from f (K, Q, 3) and G (K, Q, 3, 2) already evaluated at X."""
    ef, C, cf, egg = map_expectations(X, w, mu, f, G)
    new = cov + h * (C + np.swapaxes(C, 1, 2)) + (h * h) * cf + h * egg
    return mu + h * ef, 0.5 * (new + np.swapaxes(new, 1, 2))


def map_expectations(
    X: FloatArray, w: FloatArray, mu: FloatArray, f: FloatArray, G: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Return the expectations of the EM moment map (closures.md section 3) over weighted points.

    Parameters
    ----------
    X, w : (K, Q, 3), (Q,)
        Points of K laws and their weights.
    mu : (K, 3)
        The means the points represent.
    f, G : (K, Q, 3), (K, Q, 3, 2)
        Drift [m/s, m/s, rad/s] and noise matrix evaluated at X.

    Returns
    -------
    E f (K, 3), C = E[(X - mu)(f - E f)^T] (K, 3, 3), Cov f (K, 3, 3), E[G G^T] (K, 3, 3)
    """
    K, Q, _ = X.shape
    ef = w @ f  # (K, 3)
    df = f - ef[:, None, :]
    wdf = df * w[None, :, None]
    C = np.swapaxes(X - mu[:, None, :], 1, 2) @ wdf  # E[(X - mu)(f - E f)^T]
    cf = np.swapaxes(df, 1, 2) @ wdf
    Gw = (G * np.sqrt(w)[None, :, None, None]).transpose(0, 2, 1, 3).reshape(K, 3, 2 * Q)
    egg = Gw @ np.swapaxes(Gw, 1, 2)  # E[G G^T]
    return ef, C, cf, egg


def gaussian_points(rule: Rule, mu: FloatArray, cov: FloatArray) -> FloatArray:
    """Nodes of ``rule`` for N(mu_k, cov_k): mu_k + L_k z_q, shape (K, Q, 3)."""
    L = sqrtm_psd(cov)
    return mu[:, None, :] + np.einsum("kij,qj->kqi", L, rule.nodes)


def gaussian_step(
    coef: Coefficients, mu: FloatArray, cov: FloatArray, rule: Rule = UNSCENTED
) -> tuple[FloatArray, FloatArray]:
    """One EM moment-map step with every expectation over N(mu_k, cov_k) by ``rule``."""
    return moment_map(coef, gaussian_points(rule, mu, cov), rule.weights, mu, cov)


def _stencil_pattern() -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray]:
    """Rows, columns and signs of the offsets of :func:`_stencil`'s 19 points."""
    rows, cols, signs = [], [], []
    r = 1
    for j in range(3):
        for sg in (1.0, -1.0):
            rows.append(r)
            cols.append(j)
            signs.append(sg)
            r += 1
    for i in range(3):
        for j in range(i + 1, 3):
            for si in (1.0, -1.0):
                for sj in (1.0, -1.0):
                    rows += [r, r]
                    cols += [i, j]
                    signs += [si, sj]
                    r += 1
    return np.array(rows), np.array(cols), np.array(signs)


_ST_ROWS, _ST_COLS, _ST_SIGNS = _stencil_pattern()
_EPS_QUARTER = float(np.finfo(float).eps ** 0.25)
_DIAG = np.arange(3)
_PAIR_I, _PAIR_J = np.array([0, 0, 1]), np.array([1, 2, 2])


def _stencil(mu: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Central-difference points around mu (19, 3) and the steps (3,).

    Steps eps^(1/4) max(1, |mu_j|) balance truncation O(s^2) and round-off O(eps/s^2) of
    the second differences (~1e-8 relative).  The points: mu, mu +- s_j e_j (j = 0, 1, 2),
    then mu +- s_i e_i +- s_j e_j for i < j.
    """
    s = _EPS_QUARTER * np.maximum(1.0, np.abs(mu))
    pts = np.repeat(mu[None, :], 19, axis=0)
    pts[_ST_ROWS, _ST_COLS] += _ST_SIGNS * s[_ST_COLS]
    return pts, s


def taylor_step(
    coef: Coefficients, mu: FloatArray, cov: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """One step of the corrected (13)-(14) on the EM map, for one Gaussian (mu (3,), cov (3, 3)).

    E f = f(mu) + 1/2 tr(H_i Sigma), C = Sigma J^T, Cov f = J Sigma J^T,
    E G G^T = G(mu) G(mu)^T, with J and H_i from central differences of f (:func:`_stencil`).
    """
    pts, s = _stencil(mu)
    f, G = coef.evaluate(pts)
    f0 = f[0]
    fp, fm = f[1:7:2], f[2:7:2]  # f(mu +- s_j e_j), row j
    J = np.ascontiguousarray(((fp - fm) / (2.0 * s)[:, None]).T)
    H = np.empty((3, 3, 3))
    H[:, _DIAG, _DIAG] = ((fp - 2.0 * f0 + fm) / (s * s)[:, None]).T
    # the pairs (i, j) = (0, 1), (0, 2), (1, 2): rows 7 + 4 n + (0, 1, 2, 3) = ++, +-, -+, --
    fpp, fpm, fmp, fmm = f[7::4], f[8::4], f[9::4], f[10::4]
    mixed = ((fpp - fpm - fmp + fmm) / (4.0 * s[_PAIR_I] * s[_PAIR_J])[:, None]).T
    H[:, _PAIR_I, _PAIR_J] = H[:, _PAIR_J, _PAIR_I] = mixed
    h = coef.h
    ef = f0 + 0.5 * np.einsum("ijk,jk->i", H, cov)
    C = cov @ J.T
    new = cov + h * (C + C.T) + (h * h) * (J @ cov @ J.T) + h * (G[0] @ G[0].T)
    return mu + h * ef, 0.5 * (new + new.T)
