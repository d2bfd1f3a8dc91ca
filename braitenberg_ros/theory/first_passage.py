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
3. Beside it the *free* law (nothing absorbed; the same mixture rule) gives
   P(X_t in D), and the curve is

       P(tau_R <= t) = max(1 - survivors' mass, max_{s <= t} P(X_s in D)),

   the exact bound P(tau_R <= t) >= P(X_s in D) (a path in the disc at s has reached
   it by s) imposed on the survivors' figure.

Why the bound is needed (docs/theory.md, "First passage to the source"): re-fitting the
truncated survivors by a Gaussian (assumed-density filtering) loses the density next to
the edge, and the survivors' P(tau_R <= t) lags: on Fig. 3 (SDE model) it fell 0.008
below the same closure's own P(X_t in D) at 4.5 s, which no law can do, while P(X_t in D)
was within 0.005 of 15 000 paths.  The lag does not shrink with more components or
checks of the disc every 20 steps instead of every step, and a one-dimensional drift
towards a barrier with the exact density on a grid shows the same lag (median 4.27 s
against 3.86 s).  Where paths stay in the disc once in (the Gaussian sources) the free
law's term carries the curve; where they pass through and leave (an exponential F) the
survivors' does.

The in-disc mass and moments of a component are a quadrature over the component itself.
With the principal axes U_0, U_1 of the positional covariance (sds s0 >= s1), X = mu + B u
with u ~ N(0, I_3) and the position p = m + s0 u0 U_0 + s1 u1 U_1 depends on u0, u1 only.  For
each of 32 nodes u1_q across the disc's shadow on axis 1 (Gauss--Legendre in phi with
Phi(u1) = mid + half sin phi, which makes the normal's mass uniform and removes the
square-root edges of the shadow) the chord of the disc along u0 is an interval
[lo, hi] (the roots of |q + s0 u0 U_0|^2 = R^2, q = m - c + s1 u1_q U_1), on which the
standard normal's mass and first two moments are closed forms::

    M0 = Phi(hi) - Phi(lo),  M1 = phi(lo) - phi(hi),  M2 = M0 + lo phi(lo) - hi phi(hi)

so P = sum_q w_q M0, E[u0 1_in] = sum_q w_q M1, E[u1 1_in] = sum_q w_q u1_q M0, ... and
the outside part's moments are the whole's minus the inside's.  Integrating the larger
axis in closed form makes a rank-one component (and a point mass) exact.

The positional frame (U, s) of every component is the closed form of the 2x2
eigenproblem (:func:`_frame`), so the quadrature is a few numpy operations over all
components at once.

Cost: two mixtures of at most :data:`K_FP` components (the survivors, and the free law
for the bound), stepped as one batch (:func:`~.mixture.step_together`: one drift
evaluation, moment map and bending for both, the same bits as two), and one quadrature
over the near components of both, O(32 K) per step; about 1.5x the ``mixture`` closure
(243 components) on Fig. 3 (SDE model: 2.1 s against 1.4 s of CPU, minima of 5 at load
1.2-1.5; 2.3 s with the two propagated one after the other, docs/performance.md).

Units: x, y, R in m; theta in rad; t in s.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.typing import NDArray

from braitenberg_ros.model import Gaussian, Scenario

from .coefficients import ClosureError, coefficients
from .mixture import Mixture, step_together
from .propagate import check_step

__all__ = [
    "BEND_FP",
    "BEND_NEAR",
    "K_FP",
    "MAX_SPLITS_FP",
    "NEAR_SD",
    "FirstPassage",
    "disc_split",
    "first_passage",
    "goal_disc",
    "has_source",
    "quantile_time",
]

FloatArray = NDArray[np.float64]

_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)
#: Split threshold (accumulated bending) of the survivors' components, and of those near
#: the disc's edge (chosen when the moments' mixture had :data:`~.mixture.BEND` = 0.3: the
#: in-disc mass is a marginal, not a moment, and the absorbed edge of a component
#: re-fitted by a Gaussian is the approximation; measured on Fig. 3, SDE model, 16 384
#: paths: sup |gap| 0.040 with 0.3 everywhere, 0.014 with 0.1, 0.011 with these two).
#: Kept with the old split cap :data:`MAX_SPLITS_FP` when the moments' mixture moved to
#: BEND = 0.02 and a cap scaled with the bound (first passage did not drift; its
#: figures are unchanged, bit for bit).
BEND_FP = 0.15
BEND_NEAR = 0.05
#: At the bound, the most splits per step of each first-passage mixture (the rule the
#: figures below were measured with; :func:`~.mixture.split_cap` would give 6 at K_FP).
MAX_SPLITS_FP = 4
#: Most components of each of the two mixtures (survivors, free).  The figures do not
#: improve with more (15 000 paths, sup |gap| on Fig. 3 SDE / Fig. 2b SDE / the
#: exponential-F case: 0.010 / 0.009 / 0.013 with 27, 0.011 / 0.006 / 0.014 with 54,
#: 0.009 / 0.007 / 0.013 with 81, 0.009 / 0.006 / 0.019 with 243), and the cost grows:
#: about 0.9x / 1.2x / 1.7x / 3-5x the ``mixture`` closure, whose steps cost about as
#: much as these at the smaller sizes (numpy's per-call overhead).
K_FP = 54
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
    inside : (T,) array
        P(|p - c| < R at t) of the free mixture (paths not absorbed), a lower bound of
        ``reached`` (zeros when the bound is off).
    survivors : (T,) array
        1 - the survivors' mass: the figure of the absorbing mixture alone, before the
        bound (``reached`` = max(survivors, running max of ``inside``)).
    """

    t: FloatArray
    reached: FloatArray
    center: tuple[float, float]
    radius: float
    model: str
    components: NDArray[np.int_]
    inside: FloatArray
    survivors: FloatArray

    def median(self) -> float | None:
        """Return the median first-passage time [s] (first grid time with P >= 1/2), or None."""
        return quantile_time(self.t, self.reached, 0.5)


def quantile_time(t: FloatArray, reached: FloatArray, q: float) -> float | None:
    """First grid time at which the curve ``reached`` is >= q, or None if it never is."""
    i = np.nonzero(np.asarray(reached) >= q)[0]
    return float(t[i[0]]) if i.size else None


def has_source(scenario: Scenario) -> bool:
    """Whether the scenario's stimulus has a source to reach (a ``gaussian`` one)."""
    return isinstance(scenario.stimulus, Gaussian)


def goal_disc(scenario: Scenario, radius: float | None = None) -> tuple[tuple[float, float], float]:
    """Return the source c and the radius R (default the source's ``length``).

    Raises
    ------
    ClosureError
        For a stimulus without a source (not ``gaussian``) or a radius that is not > 0.
    """
    stim = scenario.stimulus
    if not isinstance(stim, Gaussian):  # has_source, spelled for the type checker
        raise ClosureError(
            f"first passage: scenario {scenario.source!r} has no source "
            f"(stimulus {type(stim).__name__.lower()}; only a gaussian "
            "stimulus has a centre to reach)"
        )
    r = float(stim.length if radius is None else radius)
    if not (np.isfinite(r) and r > 0):
        raise ClosureError(f"first passage: radius {radius!r}: must be a number > 0 (m)")
    return (float(stim.center[0]), float(stim.center[1])), r


@cache
def _phi_rule() -> tuple[FloatArray, FloatArray]:
    """Return sin(phi) and the weights (pi/2) w cos(phi) of 32-point Gauss--Legendre in phi.

    The rule of :func:`_u1_nodes`; computed on first use (``theory --no-first-passage``
    needs neither it nor numpy.polynomial).
    """
    from numpy.polynomial.legendre import leggauss

    x, w = leggauss(32)
    return np.sin(0.5 * np.pi * x), 0.5 * np.pi * w * np.cos(0.5 * np.pi * x)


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
    from scipy.special import ndtr, ndtri  # on first use

    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        safe = np.maximum(s1, 1e-300)
        lo = ndtr(np.clip((-radius - c1) / safe, -8.0, 8.0))
        hi = ndtr(np.clip((radius - c1) / safe, -8.0, 8.0))
    sin_phi, w_phi = _phi_rule()
    mid, half = 0.5 * (hi + lo), 0.5 * np.maximum(hi - lo, 0.0)
    v = mid[:, None] + half[:, None] * sin_phi[None, :]
    w = w_phi[None, :] * half[:, None]
    return ndtri(np.clip(v, 1e-300, 1.0 - 1e-16)), w


def _frame(mu: FloatArray, cov: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Positional principal frame of K components, in closed form (no LAPACK per component).

    Returns U (K, 2, 2) (columns: the unit principal axes of the positional block
    P = Sigma[:2, :2], the larger first), s (K, 2) (their standard deviations, s0 >= s1)
    and B (K, 3, 3) with X = mu + B u, u ~ N(0, I_3), and the position depending on
    u0, u1 only::

        B = [[s0 U_0, s1 U_1, 0], [g0, g1, g2]],  g_j = Sigma_{theta p} U_j / s_j,
        g2 = sqrt(Sigma_thth - g0^2 - g1^2),

    so that B B^T = Sigma.  The axes are those of the 2x2 symmetric eigenproblem,
    angle = atan2(2 P_xy, P_xx - P_yy) / 2, lambda_+- = (P_xx + P_yy)/2 +- sqrt(((P_xx -
    P_yy)/2)^2 + P_xy^2) with lambda_- = det P / lambda_+ (no cancellation).  A positional
    axis of spread below 1e-7 of the other's carries no heading correlation (g_j = 0; the
    heading's variance stays in g2): a rank-one or point-mass component is then exact.
    """
    a, b, c = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    ang = 0.5 * np.arctan2(2.0 * b, a - c)
    cs, sn = np.cos(ang), np.sin(ang)
    lam0 = np.maximum(0.5 * (a + c) + np.hypot(0.5 * (a - c), b), 0.0)
    det = np.maximum(a * c - b * b, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam1 = np.where(lam0 > 0, np.minimum(det / lam0, lam0), 0.0)
    s = np.sqrt(np.stack([lam0, lam1], axis=1))
    U = np.empty((len(mu), 2, 2))
    U[:, 0, 0], U[:, 1, 0], U[:, 0, 1], U[:, 1, 1] = cs, sn, -sn, cs
    ctp = cov[:, 2, :2]  # Cov(theta, p)
    proj = np.einsum("ki,kij->kj", ctp, U)  # Sigma_{theta p} U_j
    ok = s > 1e-7 * np.maximum(s[:, :1], 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where(ok & (s > 0), proj / np.where(s > 0, s, 1.0), 0.0)
    B = np.zeros((len(mu), 3, 3))
    B[:, :2, 0] = s[:, 0, None] * U[:, :, 0]
    B[:, :2, 1] = s[:, 1, None] * U[:, :, 1]
    B[:, 2, :2] = g
    B[:, 2, 2] = np.sqrt(np.maximum(cov[:, 2, 2] - (g * g).sum(1), 0.0))
    return U, s, B


def _quadrature(
    mu: FloatArray, U: FloatArray, s: FloatArray, center: tuple[float, float], radius: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Nodes u1 (K, Q), weights (K, Q) and the chord moments M0, M1, M2 (K, Q) of the disc."""
    q0 = mu[:, :2] - np.asarray(center)[None, :]
    c1 = np.einsum("ki,ki->k", q0, U[:, :, 1])
    u1, w = _u1_nodes(c1, s[:, 1], radius)  # (K, Q)
    b0 = np.einsum("ki,ki->k", q0, U[:, :, 0])
    # q = q0 + s1 u1 U_1: b = q . U_0 = b0 (U orthonormal), |q|^2 = |q0|^2 + 2 s1 u1 c1 + s1^2 u1^2
    su = s[:, 1, None] * u1
    qq = np.einsum("ki,ki->k", q0, q0)[:, None] + su * (2.0 * c1[:, None] + su)
    b = np.broadcast_to(b0[:, None], su.shape)
    m0, m1, m2 = _chord_moments(s[:, 0, None], b, qq - radius * radius)
    return u1, w, m0, np.stack([m1, m2])


def disc_split(
    mu: FloatArray, cov: FloatArray, center: tuple[float, float], radius: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Mass inside the disc and moments of the part outside it, for K Gaussians.

    Parameters
    ----------
    mu, cov : (K, 3), (K, 3, 3)
        The components (x, y, theta).
    center, radius :
        The disc |(x, y) - c| < R.

    Returns
    -------
    p_in : (K,)
        P(|p - c| < R) under each component.
    mu_out, cov_out : (K, 3), (K, 3, 3)
        Mean and covariance of each component conditioned on being outside (where
        1 - p_in < 1e-12 they are the component's own; such a component is absorbed whole).
    """
    U, s, B = _frame(mu, cov)  # X = mu + B u, position from u0, u1 only
    u1, w, m0, m12 = _quadrature(mu, U, s, center, radius)
    m1, m2 = m12[0], m12[1]
    p = (w * m0).sum(1)
    e0 = (w * m1).sum(1)
    wu = w * u1
    e1 = (wu * m0).sum(1)
    e00 = (w * m2).sum(1)
    e11 = (wu * u1 * m0).sum(1)
    e01 = (wu * m1).sum(1)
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
    a, b, c = mix.cov[:, 0, 0], mix.cov[:, 0, 1], mix.cov[:, 1, 1]
    sd = np.sqrt(np.maximum(0.5 * (a + c) + np.hypot(0.5 * (a - c), b), 1e-300))  # 2x2 lambda_max
    return np.where(np.abs(d) < NEAR_SD * sd, near, bend)


def _near(mix: Mixture, center: tuple[float, float], radius: float) -> NDArray[np.int_]:
    """Components within 9 positional sds of the disc: only they hold mass in it (> 1e-18)."""
    d = np.hypot(mix.mu[:, 0] - center[0], mix.mu[:, 1] - center[1]) - radius
    sd = np.sqrt(np.maximum(mix.cov[:, 0, 0] + mix.cov[:, 1, 1], 0.0))  # >= the largest sd
    return np.nonzero(d < 9.0 * sd + 1e-12)[0]


def _check(
    mix: Mixture, free: Mixture | None, center: tuple[float, float], radius: float
) -> tuple[float, float]:
    """Absorb the survivors' in-disc mass; return it and the free mixture's P(X in D).

    The near components of both mixtures go through one quadrature (the cost of a
    quadrature at this size is mostly per call, not per component).
    """
    near = _near(mix, center, radius)
    near_free = _near(free, center, radius) if free is not None else near[:0]
    if near.size + near_free.size:
        mu = np.concatenate([mix.mu[near]] + ([free.mu[near_free]] if free else []))
        cov = np.concatenate([mix.cov[near]] + ([free.cov[near_free]] if free else []))
        p_all, mu_all, cov_all = disc_split(mu, cov, center, radius)
    else:
        p_all = mu_all = cov_all = np.zeros((0,))
    inside = 0.0
    if free is not None and near_free.size:
        inside = float(free.w[near_free] @ p_all[near.size :])
    p = np.zeros(len(mix.w))
    mu_out, cov_out = mix.mu.copy(), mix.cov.copy()
    if near.size:
        p[near], mu_out[near], cov_out[near] = (
            p_all[: near.size],
            mu_all[: near.size],
            cov_all[: near.size],
        )
    gone = float(mix.w @ p)
    keep = (1.0 - p) >= _GONE
    if gone >= 1.0 - _GONE or not keep.any():
        return 1.0, inside
    w = mix.w * (1.0 - p)
    mix.w = w[keep] / w[keep].sum()
    mix.mu, mix.cov, mix.bent = mu_out[keep], cov_out[keep], mix.bent[keep]
    return gone, inside


def first_passage(
    scenario: Scenario,
    model: str,
    radius: float | None = None,
    step: float | None = None,
    *,
    bend: float = BEND_FP,
    near: float = BEND_NEAR,
    k_max: int = K_FP,
    monitored: NDArray[np.int64] | None = None,
    bound: bool = True,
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
    bound : bool
        Impose P(tau_R <= t) >= max_{s <= t} P(X_s in D) from the free mixture (module
        docstring, step 3; default).  Off: the survivors' figure alone (half the cost).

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
    cap = MAX_SPLITS_FP
    mix = Mixture.start(mu0, np.zeros((3, 3)), np.ones(3), bend, k_max, max_splits=cap)
    free = (
        Mixture.start(mu0, np.zeros((3, 3)), np.ones(3), bend, k_max, max_splits=cap)
        if bound
        else None
    )
    inside = np.zeros(n + 1)
    absorbed = np.zeros(n + 1)
    alive = 1.0
    if check[0]:
        gone, inside[0] = _check(mix, free, center, r)
        alive = 1.0 - gone
    absorbed[0] = 1.0 - alive
    reached[0], comps[0] = max(absorbed[0], inside[0]), len(mix.w)
    for k in range(n):
        if alive <= 0.0:
            reached[k + 1 :] = absorbed[k + 1 :] = 1.0
            break
        both = (mix, free) if free is not None else (mix,)
        for m in both:
            m.bend = _thresholds(m, center, r, bend, near)
        step_together(both, coef)  # as m.step(coef) for each, bit for bit, at one's per-call cost
        if check[k + 1]:
            gone, inside[k + 1] = _check(mix, free, center, r)
            alive *= 1.0 - gone
        absorbed[k + 1] = 1.0 - alive
        reached[k + 1] = max(absorbed[k + 1], inside[k + 1], reached[k])
        comps[k + 1] = len(mix.w)
    t = np.arange(n + 1, dtype=np.float64) * h
    return FirstPassage(t, reached, center, r, str(model), comps, inside, absorbed)
