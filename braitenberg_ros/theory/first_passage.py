# SPDX-License-Identifier: Apache-2.0
"""First passage to the goal disc |p - c| < R from the Gaussian-sum closure with the disc absorbing.

The probability P(tau_R <= t) that a path has been within R of the source c at one of the
grid times 0, h, ..., t (the Monte Carlo's definition: the first recorded row with
|(x, y) - c| <= R) is propagated with the *survivors'* law, a Gaussian sum
sum_k w_k N(mu_k, Sigma_k) of total mass 1 - P(tau_R <= t):

1. Each step every component follows the EM moment map and splits where it bends
   (:class:`~braitenberg_ros.theory.mixture.Mixture`, the ``mixture`` closure), with
   the finer thresholds :data:`BEND_FP` and, within :data:`NEAR_SD` positional standard
   deviations of the disc's edge, :data:`BEND_NEAR`.
2. Then the disc absorbs: the mass P_k of component k inside the disc moves to the
   "reached" counter, and the component is replaced by the Gaussian with the mean and
   covariance of its part outside the disc (moment matching; its weight w_k (1 - P_k)).

The in-disc mass and moments of a component are a quadrature over the component itself.
With Sigma = L L^T and the SVD L[:2] V = U diag(s0, s1) (s0 >= s1), X = mu + L V u with
u ~ N(0, I_3) and the position p = m + s0 u0 U_0 + s1 u1 U_1 depends on u0, u1 only.  For
each of 32 nodes u1_q across the disc's shadow on axis 1 (Gauss--Legendre in phi with
Phi(u1) = mid + half sin phi, which makes the normal's mass uniform and removes the
square-root edges of the shadow) the chord of the disc along u0 is an interval
[lo, hi] (the roots of |q + s0 u0 U_0|^2 = R^2, q = m - c + s1 u1_q U_1), on which the
standard normal's mass and first two moments are closed forms::

    M0 = Phi(hi) - Phi(lo),  M1 = phi(lo) - phi(hi),  M2 = M0 + lo phi(lo) - hi phi(hi)

so P = sum_q w_q M0, E[u0 1_in] = sum_q w_q M1, E[u1 1_in] = sum_q w_q u1_q M0, ... and
the outside part's moments are the whole's minus the inside's.  Integrating the larger
axis in closed form makes a rank-one component (and a point mass) exact.

Cost: one more mixture propagation (the survivors' mixture is not the moments' mixture:
the moments of ``theory.csv`` are those of all paths, absorbed or not) plus the
quadrature, O(32 K) per step.

Units: x, y, R in m; theta in rad; t in s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial.legendre import leggauss
from numpy.typing import NDArray

from braitenberg_ros.model import Gaussian, Scenario

from .closures import sqrtm_psd
from .coefficients import ClosureError, coefficients
from .mixture import K_MAX, Mixture
from .propagate import check_step

__all__ = [
    "BEND_FP",
    "BEND_NEAR",
    "NEAR_SD",
    "FirstPassage",
    "disc_split",
    "first_passage",
    "goal_disc",
    "quantile_time",
]

FloatArray = NDArray[np.float64]

_GL_X, _GL_W = leggauss(32)
_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)
#: Split threshold (accumulated bending) of the survivors' components, and of those near
#: the disc's edge (finer than the moments' mixture, :data:`~.mixture.BEND` = 0.3: the
#: in-disc mass is a marginal, not a moment, and the absorbed edge of a component
#: re-fitted by a Gaussian is the approximation; measured on Fig. 3, SDE model, 16 384
#: paths: sup |gap| 0.040 with 0.3 everywhere, 0.014 with 0.1, 0.011 with these two).
BEND_FP = 0.15
BEND_NEAR = 0.05
#: "Near": the component's mean within this many of its largest positional sds of the edge.
NEAR_SD = 4.0
#: A component with less than this fraction outside the disc is absorbed whole.
_GONE = 1e-12


@dataclass(frozen=True)
class FirstPassage:
    """The theory's first-passage curve.

    Attributes
    ----------
    t : (T,) array
        0, h, ..., duration [s].
    reached : (T,) array
        P(tau_R <= t): the probability of having been within ``radius`` of ``center`` at
        one of the grid times up to t.
    center : (float, float)
        The source c [m].
    radius : float
        R [m].
    model : str
        ``sde`` or ``sensor``.
    components : (T,) int array
        Components of the survivors' mixture.
    """

    t: FloatArray
    reached: FloatArray
    center: tuple[float, float]
    radius: float
    model: str
    components: NDArray[np.int_]

    def median(self) -> float | None:
        """Return the median first-passage time [s] (first grid time with P >= 1/2), or None."""
        return quantile_time(self.t, self.reached, 0.5)


def quantile_time(t: FloatArray, reached: FloatArray, q: float) -> float | None:
    """First grid time at which the curve ``reached`` is >= q, or None if it never is."""
    i = np.nonzero(np.asarray(reached) >= q)[0]
    return float(t[i[0]]) if i.size else None


def goal_disc(scenario: Scenario, radius: float | None = None) -> tuple[tuple[float, float], float]:
    """Return the source c and the radius R (default the source's ``length``).

    Raises
    ------
    ClosureError
        For a stimulus without a source (not ``gaussian``) or a radius that is not > 0.
    """
    stim = scenario.stimulus
    if not isinstance(stim, Gaussian):
        raise ClosureError(
            f"first passage: scenario {scenario.source!r} has no source "
            f"(stimulus {type(stim).__name__.lower()}; only a gaussian "
            "stimulus has a centre to reach)"
        )
    r = float(stim.length if radius is None else radius)
    if not (np.isfinite(r) and r > 0):
        raise ClosureError(f"first passage: radius {radius!r}: must be a number > 0 (m)")
    return (float(stim.center[0]), float(stim.center[1])), r


def _chord_moments(
    s0: FloatArray, b: FloatArray, cc: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """M0, M1, M2 of u0 ~ N(0, 1) over {s0^2 u0^2 + 2 s0 b u0 + cc < 0}, elementwise."""
    from scipy.special import ndtr  # on first use: importing the theory needs no scipy

    disc = b * b - cc
    inside = disc > 0
    root = np.sqrt(np.where(inside, disc, 0.0))
    safe = np.maximum(s0, 1e-300)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        lo = np.clip((-b - root) / safe, -40.0, 40.0)
        hi = np.clip((-b + root) / safe, -40.0, 40.0)
    lo = np.where(inside, lo, 0.0)
    hi = np.where(inside, hi, 0.0)
    plo = np.exp(-0.5 * lo * lo) * _INV_SQRT_2PI
    phi = np.exp(-0.5 * hi * hi) * _INV_SQRT_2PI
    m0 = ndtr(hi) - ndtr(lo)
    return m0, plo - phi, m0 + lo * plo - hi * phi


def _u1_nodes(c1: FloatArray, s1: FloatArray, radius: float) -> tuple[FloatArray, FloatArray]:
    """Nodes and weights (K, Q) for E g(u1), u1 ~ N(0, 1), over the disc's shadow on axis 1.

    g vanishes outside |c1 + s1 u1| < R and has square-root edges there.  In v = Phi(u1)
    the normal's mass is uniform; v = mid + half sin(phi) with Gauss--Legendre in phi
    removes the edges, and g = 1 integrates to Phi(hi) - Phi(lo) to round-off.  The
    shadow is clipped to |u1| <= 8 (a tail mass of 1e-15).
    """
    from scipy.special import ndtr, ndtri

    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        safe = np.maximum(s1, 1e-300)
        lo = ndtr(np.clip((-radius - c1) / safe, -8.0, 8.0))
        hi = ndtr(np.clip((radius - c1) / safe, -8.0, 8.0))
    mid, half = 0.5 * (hi + lo), 0.5 * np.maximum(hi - lo, 0.0)
    phi = 0.5 * np.pi * _GL_X[None, :]
    v = mid[:, None] + half[:, None] * np.sin(phi)
    w = (0.5 * np.pi * _GL_W)[None, :] * half[:, None] * np.cos(phi)
    return ndtri(np.clip(v, 1e-300, 1.0 - 1e-16)), w


def disc_split(
    mu: FloatArray,
    cov: FloatArray,
    center: tuple[float, float],
    radius: float,
    root: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Mass inside the disc and moments of the part outside it, for K Gaussians.

    Parameters
    ----------
    mu, cov : (K, 3), (K, 3, 3)
        The components (x, y, theta).
    center, radius :
        The disc |(x, y) - c| < R.
    root : (K, 3, 3), optional
        ``sqrtm_psd(cov)`` if already computed (the mixture's eigen pairs).

    Returns
    -------
    p_in : (K,)
        P(|p - c| < R) under each component.
    mu_out, cov_out : (K, 3), (K, 3, 3)
        Mean and covariance of each component conditioned on being outside (where
        1 - p_in < 1e-12 they are the component's own; such a component is absorbed whole).
    """
    L = sqrtm_psd(cov) if root is None else root  # (K, 3, 3)
    U, s, Vt = np.linalg.svd(L[:, :2, :], full_matrices=True)  # U (K,2,2), s (K,2), Vt (K,3,3)
    B = L @ np.swapaxes(Vt, 1, 2)  # X = mu + B u, position from u0, u1 only
    q0 = mu[:, :2] - np.asarray(center)[None, :]
    u1, w = _u1_nodes(np.einsum("ki,ki->k", q0, U[:, :, 1]), s[:, 1], radius)  # (K, Q)
    q = q0[:, None, :] + (s[:, 1, None] * u1)[..., None] * U[:, None, :, 1]  # (K, Q, 2)
    b = np.einsum("kqi,ki->kq", q, U[:, :, 0])
    cc = np.einsum("kqi,kqi->kq", q, q) - radius * radius
    m0, m1, m2 = _chord_moments(s[:, 0, None], b, cc)
    p = (w * m0).sum(1)
    e0 = (w * m1).sum(1)
    e1 = (w * u1 * m0).sum(1)
    e00 = (w * m2).sum(1)
    e11 = (w * u1 * u1 * m0).sum(1)
    e01 = (w * u1 * m1).sum(1)
    out = np.maximum(1.0 - p, _GONE)
    K = len(mu)
    mean_u = np.zeros((K, 3))
    mean_u[:, 0], mean_u[:, 1] = -e0 / out, -e1 / out
    second = np.zeros((K, 3, 3))
    second[:, 0, 0] = (1.0 - e00) / out
    second[:, 1, 1] = (1.0 - e11) / out
    second[:, 0, 1] = second[:, 1, 0] = -e01 / out
    second[:, 2, 2] = 1.0
    cov_u = second - mean_u[:, :, None] * mean_u[:, None, :]
    mu_out = mu + np.einsum("kij,kj->ki", B, mean_u)
    cov_out = B @ cov_u @ np.swapaxes(B, 1, 2)
    cov_out = 0.5 * (cov_out + np.swapaxes(cov_out, 1, 2))
    keep = (1.0 - p) >= _GONE
    mu_out = np.where(keep[:, None], mu_out, mu)
    cov_out = np.where(keep[:, None, None], cov_out, cov)
    return np.clip(p, 0.0, 1.0), mu_out, cov_out


def _thresholds(
    mix: Mixture, center: tuple[float, float], radius: float, bend: float, near: float
) -> FloatArray:
    """Split threshold of each component: ``near`` within NEAR_SD sds of the disc's edge."""
    d = np.hypot(mix.mu[:, 0] - center[0], mix.mu[:, 1] - center[1]) - radius
    sd = np.sqrt(np.maximum(np.linalg.eigvalsh(mix.cov[:, :2, :2])[:, -1], 1e-300))
    return np.where(np.abs(d) < NEAR_SD * sd, near, bend)


def _absorb(mix: Mixture, center: tuple[float, float], radius: float) -> float:
    """Absorb the in-disc mass of every component; return the fraction of survivors absorbed."""
    p = np.zeros(len(mix.w))
    mu, cov = mix.mu.copy(), mix.cov.copy()
    # only components within 9 positional sds of the disc can hold mass in it (> 1e-18)
    d = np.hypot(mix.mu[:, 0] - center[0], mix.mu[:, 1] - center[1]) - radius
    sd = np.sqrt(np.maximum(mix.cov[:, 0, 0] + mix.cov[:, 1, 1], 0.0))  # >= the largest sd
    near = np.nonzero(d < 9.0 * sd + 1e-12)[0]
    if near.size:
        lam, V = mix.eigen()  # the step's own decomposition: sqrtm_psd of each component
        root = V[near] * np.sqrt(np.maximum(lam[near], 0.0))[:, None, :]
        p[near], mu[near], cov[near] = disc_split(mix.mu[near], mix.cov[near], center, radius, root)
    gone = float(mix.w @ p)
    keep = (1.0 - p) >= _GONE
    if gone >= 1.0 - _GONE or not keep.any():
        return 1.0
    w = mix.w * (1.0 - p)
    mix.w = w[keep] / w[keep].sum()
    mix.mu, mix.cov, mix.bent = mu[keep], cov[keep], mix.bent[keep]
    return gone


def first_passage(
    scenario: Scenario,
    model: str,
    radius: float | None = None,
    step: float | None = None,
    *,
    bend: float = BEND_FP,
    near: float = BEND_NEAR,
    k_max: int = K_MAX,
    monitored: NDArray[np.int64] | None = None,
) -> FirstPassage:
    """P(tau_R <= t) of ``model`` for ``scenario`` from the Gaussian sum with the disc absorbing.

    Parameters
    ----------
    scenario : Scenario
        A scenario with a Gaussian source (its centre is the goal).
    model : {"sde", "sensor"}
    radius : float, optional
        R in m (default the source's ``length``).
    step : float, optional
        h in s (default the scenario's; must divide the duration).
    bend, near, k_max :
        The split thresholds far from and near the disc's edge, and the maximum number of
        components (:mod:`.mixture`).
    monitored : int array, optional
        The step indices at which the disc is checked (default every step): a Monte Carlo
        recorded every r-th step sees only those, and so reaches the disc later.

    Raises
    ------
    ClosureError
        No source, a radius <= 0, a bad step or model (the message says which).
    """
    center, r = goal_disc(scenario, radius)
    h, n = check_step(scenario, step)
    mu0 = np.asarray(scenario.initial_pose, dtype=float)
    coef = coefficients(scenario.model, model, h, start=mu0)
    reached = np.zeros(n + 1)
    comps = np.zeros(n + 1, dtype=int)
    check = np.ones(n + 1, bool)
    if monitored is not None:
        idx = np.asarray(monitored, dtype=np.int64)
        check[:] = False
        check[idx[(idx >= 0) & (idx <= n)]] = True
    mix = Mixture.start(mu0, np.zeros((3, 3)), np.ones(3), bend, k_max)
    alive = 1.0 - (_absorb(mix, center, r) if check[0] else 0.0)
    reached[0], comps[0] = 1.0 - alive, len(mix.w)
    for k in range(n):
        if alive <= 0.0:
            reached[k + 1 :] = 1.0
            break
        mix.bend = _thresholds(mix, center, r, bend, near)
        mix.step(coef)
        if check[k + 1]:
            alive *= 1.0 - _absorb(mix, center, r)
        reached[k + 1], comps[k + 1] = 1.0 - alive, len(mix.w)
    t = np.arange(n + 1, dtype=np.float64) * h
    return FirstPassage(t, reached, center, r, str(model), comps)
