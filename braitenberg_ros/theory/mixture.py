# SPDX-License-Identifier: Apache-2.0
"""The Gaussian-sum closure: components propagated by the unscented rule, split where needed.

The law of X is approximated by sum_k w_k N(mu_k, Sigma_k); each component follows the EM
moment map with the 6-point cubature rule (:mod:`.closures`), and the mixture's moments are
mu = sum w_k mu_k, Sigma = sum w_k (Sigma_k + (mu_k - mu)(mu_k - mu)^T) (closures.md s. 3).

Split rule (closures.md section 3; it keeps the mixture's mean and covariance exactly and
the moments along a to order 5): component k split along a (a principal axis of
Sigma_k times the square root of its eigenvalue) becomes three with weights
w_k (1/6, 2/3, 1/6), means mu_k + (-r, 0, r) a, r = sqrt(3 (1 - s^2)), and the common
covariance Sigma_k - (1 - s^2) a a^T, s^2 = 1/4 (the spread along a halves).

Split trigger: accumulated bending (adaptive; one dimensionless constant for every
scenario).  Let Sigma_k = V diag(lambda) V^T, L_j = sqrt(lambda_j) v_j, and evaluate f at
the centre and the unscented points mu_k +- sqrt(3) L_j (the centre is the only point
added to the propagation's six).  The second difference

    e_kj = f(mu_k + sqrt(3) L_j) + f(mu_k - sqrt(3) L_j) - 2 f(mu_k) = 3 lambda_j d^2f/dv_j^2 + ...

is the drift's departure from linearity across the component along axis j: zero for a
linear f, for which a Gaussian stays Gaussian and every Gaussian closure is exact.  In a
time dt the points move by f dt, so the image of the component bends away from the
ellipse that the best linear map would give, by e_kj dt / 2 at points sqrt(3) standard
deviations out; in the component's own standard deviations (whitened by
L^+ = diag(lambda^-1/2) V^T, directions of zero spread ignored) that is a rate

    b_kj = |L^+ e_kj| / (2 sqrt(3))   [1/s].

The bending accumulated since the component was made, B_k = integral of max_j b_kj dt, is
how far (in its own standard deviations) the law it stands for has been bent out of the
Gaussian shape the closure keeps assuming; the closure's error grows with it.  Component
k is split when B_k > :data:`BEND`, along the axis j of largest b_kj, and its three
children start with B = 0.  B is dimensionless and is measured in each component's own
spread and time, so it needs no length, time or noise scale of the scenario, and no
metric: one value serves every scenario.  Splits are taken largest B first while the
mixture has at most :data:`K_MAX` components.

At the bound (``saturated``), up to :func:`split_cap` splits per step (k_max // 8 = 30 at
:data:`K_MAX`) are paid for by merging pairs of other components, each pair into one with
the pair's weight, mean and covariance (so the mixture's mean and covariance are kept
exactly).  The pairs merged are those with the smallest Runnalls (2007) cost, the upper
bound B_ij = 1/2 [(w_i + w_j) log det Sigma_ij - w_i log det Sigma_i - w_j log det
Sigma_j] on the Kullback--Leibler divergence the merge causes, among each component's
:data:`NEIGHBOURS` nearest neighbours: components that have come to overlap (paths that
have converged, e.g. to the stable heading of Fig. 4b) are merged nearly for free, and
the freed slots go where the drift still bends.

BEND = 0.02 (docs/theory.md, "Slow drift of the mean").  The Gaussian closure's error of
a component grows with its bend, and the heading noise regrows each component's heading
spread within its life, so the error per component does not vanish as the components
multiply unless they are split while still nearly Gaussian: with BEND = 0.3 and 4 splits
per step the mean drifted on sharper stimuli with the same sign on every seed (mean_x
+3.7 .. +5.8 SE at 20 s on Fig. 3 with L = 1.2 m, a1 = 2, sigma0 = 0.2, 15 000 paths,
seeds 3 / 101 / 202), and Fig. 2b (7.4 s of 10) and Fig. 4b seed 14 (5.6 s of 20) left the
band.  Measured on the same cases (max |z| of the three means at 10 s and 20 s, three
seeds, three drift cases): BEND 0.15 / 0.1 / 0.05 / 0.02 with the cap scaled give 4.4 /
3.6 / 2.6 / 2.4, and every shipped scenario stays in band the whole run with 0.02.  The
bound is then soon spent, and on Fig. 3 about 6 components split per step (each paid for
by two merges; the cap of 30 seldom binds, 60 gives the same figures), at 1.7-2x the
cost of BEND = 0.3.  Earlier choices: BEND = 0.2 / 0.3 / 0.5 on the
shipped scenarios alone (0.5 lost Fig. 4b at 1.0 s: its central component, held at the
unstable heading, is then split too late).

The fixed threshold of closures.md (split where lambda_max(N^(1/2) Sigma_k N^(1/2)) > tau
in the metric N = diag(1/L^2, 1/L^2, 1 rad^-2), L the Gaussian source's length; a linear
or constant stimulus N = diag(1e-6, 1e-6, 1)) is kept for comparison (``tau``): tau = 0.1
stays in band 10 / 9.4 / 10 s on Fig. 3 but 0.88 s on Fig. 4b.

Non-Gaussian per-step noise (the sensor model with a nonlinear F, e.g. exponential: the
wheel speed F(S + sigma xi / sqrt(h)) is lognormal, skewness 6.18 at sigma^2/(c^2 h) = 1).
A large speed makes v and |omega| large together, so the law gets a third cumulant
(kappa_y,theta,theta > 0) that no Gaussian component has, and C = E[(X - mu)(f - E f)^T]
misses its term 1/2 kappa : E[d^2 f] (C_yy 5x too small on Fig. 3 with F = e^(-s)).  Where
the per-step noise is skewed (``Coefficients.skewness`` not None), each component carries
its third cumulant kappa (3 x 3 x 3) beside (w, mu, Sigma):

* covariance: Sigma' += h (dC + dC^T), dC_im = 1/2 kappa_iab E[d_a d_b f_m] (the Edgeworth
  term, first order in kappa), the Hessian along the component's principal axes from the
  centre, the 6 unscented points and 6 mixed points mu +- (L_p + L_q);
* third cumulant, the exact map of X' = X + h f + sqrt(h) G xi' to first order in h:
  kappa' = kappa + h 3 sym(U) + h^(3/2) sum_j gamma_j E[G_j^(x)3] with
  U_abc = kappa_abd J_cd + (L H~_c L^T)_ab + E[(X - mu)_a (G G^T)_bc] (J = E df/dX; the
  second term is E[(X - mu)(X - mu)(f - E f)] of the Gaussian part, by Stein's lemma;
  gamma_j the skewness of column j's per-step noise at the component's centre);
* a split (the bending trigger above, unchanged) moves the third cumulant along its axis,
  m3 = kappa(u, u, u) with u = v / sqrt(lambda) (clipped to +-:data:`M3_MAX`), into the
  children: means mu + (-r_-, 0, r_+) a and weights (p_-, 1 - p_- - p_+, p_+),
  r_+- = R +- m3 / (2 q), p_+- = q / (2 R r_+-), q = 1 - s^2, and third cumulant
  kappa - m3 a^(x)3 (:func:`split_skewed`): mean, covariance and third cumulant are kept
  exactly, and the children's nonlinear propagation then carries the skewness the
  truncated cumulant equations cannot (the lognormal's heavy tail);
* a merge keeps the pair's third cumulant (:func:`merge_kappa`).

One step from a point mass is exact in mean, covariance and third cumulant.  Where the
per-step noise is Gaussian (the SDE model, the sensor model with a linear F) no kappa is
carried and the closure is the one above, bit for bit: the drift's own third cumulant is
left to the splitting, as before.  It is carried where the noise seeds a kappa, because
drift and noise skewness cannot be told apart once they interact.  Measured on Fig. 3 with
F = exp(-s), sensor model, 15 000 paths, seeds 3 / 101 / 202 (z of the report's band):
without kappa 0.39 / 0.41 / 0.45 s; the noise's kappa alone (transport and noise source)
0.81 / 0.67 / 0.72 s; all first-order sources 7.9 / 8.2 / 6.8 s; with the skewed split
the whole run (10 s) on all three, for M3_MAX = 0.8, 1.2 or 1.6.  Tried and dropped: a
fourth cumulant carried the same way (lognormal excess kurtosis 111; 3.8-3.9 s, the
cumulant hierarchy does not converge for so heavy a tail), the third cumulant's share
1/6 kappa : E[d^3 f] of E f (mean_x 8-11 SE off at 10 s), and a split triggered by the
standardised skewness (2 s).

Units: x, y in m, theta in rad, h in s.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from braitenberg_ros.model import Constant, Gaussian, LinearGradient, Scenario

from .closures import UNSCENTED, moment_map_values
from .coefficients import ClosureError, Coefficients

__all__ = [
    "BEND",
    "K_MAX",
    "M3_MAX",
    "MAX_SPLITS",
    "NEIGHBOURS",
    "SPLIT_SHARE",
    "S_MIX",
    "Mixture",
    "merge_kappa",
    "merge_pairs",
    "mixture_metric",
    "split_along",
    "split_cap",
    "split_component",
    "split_skewed",
    "step_together",
]

FloatArray = NDArray[np.float64]

#: Accumulated bending (in the component's own standard deviations) that triggers a split.
BEND = 0.02
#: Most components the mixture may hold.
K_MAX = 243
#: At the bound, at most k_max // SPLIT_SHARE splits per step (:func:`split_cap`), each
#: paid for by merges.
SPLIT_SHARE = 8
#: The cap at the default bound, K_MAX // SPLIT_SHARE = 30.
MAX_SPLITS = K_MAX // SPLIT_SHARE
#: Merge candidates: each component with this many nearest neighbours.
NEIGHBOURS = 6
_S2 = 0.25
_R = float(np.sqrt(3.0 * (1.0 - _S2)))
_SPLIT_W = np.array([1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0])
_BLOCK = 8192  # float64 values (64 kB) in a block of the merge candidates' distances


def split_cap(k_max: int) -> int:
    """Return the most splits per step at the bound ``k_max``: max(1, k_max // SPLIT_SHARE).

    A share of the bound, not a fixed number: with the fine :data:`BEND` most components
    want to split within a few steps of their birth, and a fixed cap (4, as before) left a
    larger bound waiting to split (40-55 % of the weight at 729 components, docs/theory.md).
    """
    return max(1, int(k_max) // SPLIT_SHARE)


def mixture_metric(scenario: Scenario) -> FloatArray:
    """Return the diagonal of closures.md's split metric N (module docstring).

    Raises
    ------
    ClosureError
        For a stimulus type without a length scale the split rule knows.
    """
    stim = scenario.stimulus
    if isinstance(stim, Gaussian):
        return np.array([stim.length**-2, stim.length**-2, 1.0])
    if isinstance(stim, (LinearGradient, Constant)):
        return np.array([1e-6, 1e-6, 1.0])
    raise ClosureError(
        f"closure 'mixture': no split metric for stimulus {stim!r} of "
        f"scenario {scenario.source!r} (supported: gaussian, linear, constant)"
    )


def _points(mu: FloatArray, lam: FloatArray, V: FloatArray) -> FloatArray:
    """Return the centre and the 6 unscented points of each component (K, 7, 3).

    From the eigen pairs (lam >= 0, V) of each Sigma_k (:meth:`Mixture.eigen`): the
    centre, then mu_k + sqrt(3) L_j and mu_k - sqrt(3) L_j (the nodes of
    :data:`~.closures.UNSCENTED`, in their order), L_j = sqrt(lambda_j) v_j.
    """
    r3 = UNSCENTED.nodes[0, 0]  # the nodes are +-r3 e_j, r3 = sqrt(3)
    step = np.swapaxes(V * np.sqrt(lam)[:, None, :], 1, 2) * r3  # row j: sqrt(3) L_j
    X = np.empty((len(mu), 7, 3))
    X[:, 0] = mu
    np.add(mu[:, None, :], step, out=X[:, 1:4])
    np.subtract(mu[:, None, :], step, out=X[:, 4:7])
    return X


def _eigh_sym(cov: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Eigen pairs of the symmetric parts 1/2 (Sigma + Sigma^T) of (K, 3, 3) matrices."""
    lam, V = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, 1, 2)))
    return lam, V


def _bending(f: FloatArray, lam: FloatArray, V: FloatArray) -> FloatArray:
    """b_kj = |L_k^+ (f(+j) + f(-j) - 2 f(0))| / (2 sqrt 3), per unit time, (K, 3)."""
    e = f[:, 1:4] + f[:, 4:7] - 2.0 * f[:, :1]  # (K, 3 axes, 3 components)
    floor = 1e-12 * np.maximum(lam[:, -1:], 1e-300)
    inv = np.where(lam > floor, 1.0 / np.sqrt(np.maximum(lam, floor)), 0.0)  # (K, 3)
    w = np.einsum("kia,kji->kja", V, e) * inv[:, None, :]  # whitened, (K, axis, 3)
    return np.linalg.norm(w, axis=2) / (2.0 * np.sqrt(3.0))


#: Offset of the mixed-difference points mu + S_MIX (+-L_p +- L_q), in standard deviations.
S_MIX = 1.0
_PAIRS = ((0, 1), (0, 2), (1, 2))
_SIGNS = ((1.0, 1.0), (-1.0, -1.0))


def _mixed_points(mu: FloatArray, lam: FloatArray, V: FloatArray) -> FloatArray:
    """Return the 6 points mu +- S_MIX (L_p + L_q), p < q, of each component (K, 6, 3)."""
    L = V * np.sqrt(lam)[:, None, :]
    off = []
    for p, q in _PAIRS:
        for sp, sq in _SIGNS:
            off.append(S_MIX * (sp * L[:, :, p] + sq * L[:, :, q]))
    return mu[:, None, :] + np.stack(off, axis=1)


def _whitened_derivatives(
    f: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Return the first (K, m, p) and second (K, m, p, q) derivatives of f along the axes L_p.

    From f at the centre, the 6 unscented points (columns 1-6) and the 6 mixed points
    (columns 7-12): d f / dz_p = (f(+p) - f(-p)) / (2 sqrt 3),
    d^2 f / dz_p^2 = (f(+p) + f(-p) - 2 f(0)) / 3 and, for p != q,
    d^2 f / dz_p dz_q = (f(++) + f(--) - 2 f(0)) / (2 S_MIX^2) - (f_pp + f_qq) / 2
    (each exact for a quadratic f).
    """
    K = f.shape[0]
    D1 = (f[:, 1:4] - f[:, 4:7]) / (2.0 * np.sqrt(3.0))  # (K, p, m)
    H = np.empty((K, 3, 3, 3))  # (K, m, p, q)
    for p in range(3):
        H[:, :, p, p] = (f[:, 1 + p] + f[:, 4 + p] - 2.0 * f[:, 0]) / 3.0
    for n, (p, q) in enumerate(_PAIRS):
        e = (f[:, 7 + 2 * n] + f[:, 8 + 2 * n] - 2.0 * f[:, 0]) / (2.0 * S_MIX**2)
        H[:, :, p, q] = H[:, :, q, p] = e - 0.5 * (H[:, :, p, p] + H[:, :, q, q])
    return np.swapaxes(D1, 1, 2), H


def _sandwich(T: FloatArray, A: FloatArray) -> FloatArray:
    """T_ipq = sum_ab A_pa T_iab A_qb for T (K, 3, 3, 3) and A (K, 3, 3), by two matmuls."""
    K = len(T)
    t = (T.reshape(K, 9, 3) @ np.swapaxes(A, 1, 2)).reshape(K, 3, 3, 3)  # (i, a, q)
    t = A @ t.transpose(0, 2, 1, 3).reshape(K, 3, 9)  # (p, i q)
    return t.reshape(K, 3, 3, 3).transpose(0, 2, 1, 3)


def _skew_step(
    h: float,
    f: FloatArray,
    G: FloatArray,
    gamma: FloatArray,
    lam: FloatArray,
    V: FloatArray,
    cov: FloatArray,
    kappa: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Add the third cumulant's term to the covariance map and step the third cumulant.

    Parameters
    ----------
    h : float
        Step in s.
    f : (K, 13, 3)
        Drift at the centre, the 6 unscented and the 6 mixed points of each component.
    G : (K, 6, 3, 2)
        The noise matrix at the 6 unscented points.
    gamma : (K, 2)
        The skewness of each column's per-step noise at each component's centre.
    lam, V : (K, 3), (K, 3, 3)
        Eigenvalues and vectors of each component's covariance.
    cov : (K, 3, 3)
        The covariance after the Gaussian (unscented) moment map.
    kappa : (K, 3, 3, 3)
        Each component's third cumulant before the step.

    Returns
    -------
    cov', kappa' : the covariance with h (dC + dC^T) added, and the stepped kappa
        (module docstring, "Non-Gaussian per-step noise").
    """
    K = len(lam)
    floor = 1e-12 * np.maximum(lam[:, -1:], 1e-300)
    inv = np.where(lam > floor, 1.0 / np.sqrt(np.maximum(lam, floor)), 0.0)
    Lp = np.swapaxes(V, 1, 2) * inv[:, :, None]  # L^+ (K, p, a)
    L = V * np.sqrt(lam)[:, None, :]  # (K, a, p)
    D1, H = _whitened_derivatives(f)  # (K, m, p), (K, m, p, q)
    # dC_im = 1/2 sum_pq kappa~_ipq H_mpq, kappa~ with its last two indices whitened
    kw = _sandwich(kappa, Lp)
    dC = 0.5 * kw.reshape(K, 3, 9) @ np.swapaxes(H.reshape(K, 3, 9), 1, 2)
    cov = cov + h * (dC + np.swapaxes(dC, 1, 2))
    # 3 sym of U_abc = E[a_a a_b (f_c - E f_c)] + E[a_a (G G^T)_bc]: the transport
    # kappa_abd J_cd (J = D1 L^+ the mean Jacobian), Stein's L H~_c L^T for the Gaussian
    # part, and E[a (G G^T)] by the 6 points
    J = D1 @ Lp
    U = (kappa.reshape(K, 9, 3) @ np.swapaxes(J, 1, 2)).reshape(K, 3, 3, 3)
    U += _sandwich(H, L).transpose(0, 2, 3, 1)
    GG = G[:, :, :, None, 0] * G[:, :, None, :, 0] + G[:, :, :, None, 1] * G[:, :, None, :, 1]
    dGG = (GG[:, :3] - GG[:, 3:]).reshape(K, 3, 9)
    U += (L @ dGG).reshape(K, 3, 3, 3) * (np.sqrt(3.0) / 6.0)
    kappa = kappa + h * (U + U.transpose(0, 2, 3, 1) + U.transpose(0, 3, 1, 2))
    # the per-step noise's own third cumulant, h^(3/2) sum_j gamma_j E[G_j^(x)3]
    Gc = np.swapaxes(G, 2, 3).reshape(K, 12, 3)  # (point, column) pairs
    P = Gc * np.tile(gamma, (1, 6)).reshape(K, 12, 1)
    outer = (Gc[:, :, :, None] * Gc[:, :, None, :]).reshape(K, 12, 9)
    src = (np.swapaxes(P, 1, 2) @ outer).reshape(K, 3, 3, 3) / G.shape[1]
    return cov, kappa + h**1.5 * src


def split_along(
    w: float,
    mu: FloatArray,
    cov: FloatArray,
    axis: int,
    eig: tuple[FloatArray, FloatArray] | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Split one component into three along its principal axis ``axis`` (0..2, by eigenvalue).

    ``eig``: the eigen pairs (lam (3,), V (3, 3)) of 1/2 (cov + cov^T), if already computed.
    """
    lam, V = np.linalg.eigh(0.5 * (cov + cov.T)) if eig is None else eig
    a = V[:, axis] * np.sqrt(max(lam[axis], 0.0))
    means = mu[None, :] + np.array([-_R, 0.0, _R])[:, None] * a[None, :]
    c = cov - (1.0 - _S2) * np.outer(a, a)
    return w * _SPLIT_W, means, np.repeat(c[None], 3, axis=0)


def _split_rows(
    w: FloatArray,
    mu: FloatArray,
    cov: FloatArray,
    lam: FloatArray,
    V: FloatArray,
    rows: NDArray[np.int_],
    axes: NDArray[np.int_],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`split_along` of each component ``rows[n]`` along ``axes[n]``, in one go.

    The same operations element by element (so the same bits), the children of each in
    turn: weights (3 n,), means (3 n, 3), covariances (3 n, 3, 3).
    """
    lv = lam[rows, axes]
    a = V[rows, :, axes] * np.sqrt(np.maximum(lv, 0.0))[:, None]  # (n, 3)
    means = mu[rows][:, None, :] + np.array([-_R, 0.0, _R])[None, :, None] * a[:, None, :]
    c = cov[rows] - (1.0 - _S2) * (a[:, :, None] * a[:, None, :])
    return (
        (w[rows][:, None] * _SPLIT_W).reshape(-1),
        means.reshape(-1, 3),
        np.repeat(c, 3, axis=0),
    )


def split_component(
    w: float, mu: FloatArray, cov: FloatArray, metric: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Split one component into three along its principal axis in the metric N.

    Returns the weights (3,), means (3, 3) and covariances (3, 3, 3) of the module
    docstring's rule; their mixture has the same mean and covariance as (w, mu, cov).
    """
    rn = np.sqrt(metric)
    lam, V = np.linalg.eigh(rn[:, None] * cov * rn[None, :])
    a = V[:, -1] * np.sqrt(max(lam[-1], 0.0)) / rn
    means = mu[None, :] + np.array([-_R, 0.0, _R])[:, None] * a[None, :]
    c = cov - (1.0 - _S2) * np.outer(a, a)
    return w * _SPLIT_W, means, np.repeat(c[None], 3, axis=0)


#: Largest standardised third cumulant a skewed split moves into the children's means.
M3_MAX = 1.2


def split_skewed(
    w: float,
    mu: FloatArray,
    cov: FloatArray,
    kappa: FloatArray,
    axis: int,
    eig: tuple[FloatArray, FloatArray] | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Split along principal axis ``axis`` into three that carry the skewness along it.

    With a = sqrt(lambda) v and m3 = kappa (v / sqrt(lambda))^3 (clipped to +-M3_MAX), the
    children sit at mu + (-r_-, 0, r_+) a, r_+- = R +- m3 / (2 q), q = 1 - s^2,
    R = sqrt(3 q), with weights w (p_-, 1 - p_- - p_+, p_+), p_+- = q / (2 R r_+-),
    covariance Sigma - (1 - s^2) a a^T and third cumulant kappa - m3 a^(x)3:
    their mixture keeps the mean, the covariance and the third cumulant of (w, mu, cov,
    kappa) exactly.  m3 = 0 is the symmetric split of :func:`split_along`.  ``eig``: the
    eigen pairs of 1/2 (cov + cov^T), if already computed (as for :func:`split_along`).
    """
    lam, V = np.linalg.eigh(0.5 * (cov + cov.T)) if eig is None else eig
    lv = max(lam[axis], 0.0)
    v = V[:, axis]
    u = v / np.sqrt(lv) if lv > 1e-12 * max(lam[-1], 1e-300) else np.zeros(3)
    m3 = float(np.clip(kappa @ u @ u @ u, -M3_MAX, M3_MAX))
    a = v * np.sqrt(lv)
    q = 1.0 - _S2
    rp, rm = _R + m3 / (2.0 * q), _R - m3 / (2.0 * q)
    pp, pm = q / (2.0 * _R * rp), q / (2.0 * _R * rm)
    ww = np.array([pm, 1.0 - pp - pm, pp])
    means = mu[None, :] + np.array([-rm, 0.0, rp])[:, None] * a[None, :]
    c = cov - q * np.outer(a, a)
    k = kappa - m3 * (a[:, None, None] * a[None, :, None] * a[None, None, :])
    return w * ww, means, np.repeat(c[None], 3, axis=0), np.repeat(k[None], 3, axis=0)


@dataclass
class Mixture:
    """A Gaussian sum (w (K,), mu (K, 3), cov (K, 3, 3)) and its adaptive propagation.

    Attributes
    ----------
    w, mu, cov : arrays
        Weights (summing to 1), means and covariances of the components.
    metric : (3,) array
        Diagonal of closures.md's metric N (used only with ``tau``).
    bend : float or (K,) array
        Accumulated bending that triggers a split (:data:`BEND`); 0 never splits.  An
        array gives each component its own threshold (the first-passage theory splits
        finer near the goal disc, :mod:`.first_passage`).
    k_max : int
        Most components (:data:`K_MAX`).
    saturated : bool
        The mixture reached ``k_max`` components (splits from then on are paid for by
        merges, or refused with ``merge`` off).
    merge : bool
        Merge the cheapest pairs at the bound (default); off: refuse the splits.
    max_splits : int
        At the bound, the most splits per step (:func:`split_cap` of ``k_max``; the
        first-passage theory keeps its own, :mod:`.first_passage`).
    kappa : (K, 3, 3, 3) array or None
        Each component's third cumulant (m^3, m^2 rad, ...), carried where the per-step
        noise is skewed (module docstring); None: Gaussian components, as before.
    """

    w: FloatArray
    mu: FloatArray
    cov: FloatArray
    metric: FloatArray
    bend: float | FloatArray = BEND
    k_max: int = K_MAX
    saturated: bool = False
    tau: float | None = None
    merge: bool = True
    bent: FloatArray = field(default_factory=lambda: np.zeros(1))
    max_splits: int = MAX_SPLITS
    kappa: FloatArray | None = None
    #: (cov, lam, V): the eigen pairs of each row of ``cov`` as it was; see :meth:`eigen`.
    _eig: tuple[FloatArray, FloatArray, FloatArray] | None = field(
        default=None, init=False, repr=False, compare=False
    )

    @classmethod
    def start(
        cls,
        mu0: FloatArray,
        cov0: FloatArray,
        metric: FloatArray,
        bend: float = BEND,
        k_max: int = K_MAX,
        skew: bool = False,
        max_splits: int | None = None,
    ) -> Mixture:
        """One component N(mu0, cov0); ``skew``: carry the noise's third cumulant (kappa).

        ``max_splits``: the most splits per step at the bound (default
        :func:`split_cap` of ``k_max``).
        """
        return cls(
            np.ones(1),
            np.asarray(mu0, float)[None].copy(),
            np.asarray(cov0, float)[None].copy(),
            metric,
            bend,
            k_max,
            kappa=np.zeros((1, 3, 3, 3)) if skew else None,
            max_splits=split_cap(k_max) if max_splits is None else int(max_splits),
        )

    def moments(self) -> tuple[FloatArray, FloatArray]:
        """Return the mixture's mean (3,) and covariance (3, 3)."""
        m = self.w @ self.mu
        d = self.mu - m
        c = np.einsum("k,kij->ij", self.w, self.cov) + np.einsum("k,ki,kj->ij", self.w, d, d)
        return m, 0.5 * (c + c.T)

    def eigen(self) -> tuple[FloatArray, FloatArray]:
        """Return the eigen pairs lam (K, 3) (ascending), V (K, 3, 3) of every Sigma_k.

        Of the symmetric part 1/2 (Sigma_k + Sigma_k^T).  Rows whose covariance is, bit for
        bit, the one last decomposed are reused: a step decomposes its new covariances once,
        for its splits and the next step's points.
        """
        cov = self.cov
        cache = self._eig
        if cache is None or cache[0].shape != cov.shape:
            lam, V = _eigh_sym(cov)
        else:
            old, lam, V = cache
            stale = np.nonzero(np.any(old != cov, axis=(1, 2)))[0]
            if stale.size == len(cov):
                lam, V = _eigh_sym(cov)
            elif stale.size:
                lam, V = lam.copy(), V.copy()
                lam[stale], V[stale] = _eigh_sym(cov[stale])
        self._eig = (cov.copy(), lam, V)
        return lam, V

    def _keep_eig(self, rows: NDArray[np.int_], new: int) -> None:
        """Reorder the cache as the components were (``rows``), ``new`` undecomposed after."""
        if self._eig is None:
            return
        old, lam, V = self._eig
        self._eig = (
            np.concatenate([old[rows], np.full((new, 3, 3), np.nan)]),
            np.concatenate([lam[rows], np.zeros((new, 3))]),
            np.concatenate([V[rows], np.zeros((new, 3, 3))]),
        )

    def step(self, coef: Coefficients) -> None:
        """Propagate every component one step, then split where the trigger says so."""
        if self.kappa is None or coef.skewness is None:
            step_together((self,), coef)
            return
        lam, V = self.eigen()
        lam = np.maximum(lam, 0.0)
        f, G, mu6, cov6 = _propagate(coef, self.mu, self.cov, lam, V, mixed=True)
        cov6, self.kappa = _skew_step(
            coef.h, f, G[:, 1:7], coef.skewness(self.mu), lam, V, cov6, self.kappa
        )
        want, axis = self._advance(coef.h, f[:, :7], lam, V, mu6, cov6)
        if want.size:
            self._split(want, axis)

    def _advance(
        self,
        h: float,
        f: FloatArray,
        lam: FloatArray,
        V: FloatArray,
        mu6: FloatArray,
        cov6: FloatArray,
        b: FloatArray | None = None,
    ) -> tuple[NDArray[np.int_], NDArray[np.int_] | None]:
        """Take the stepped moments (mu6, cov6); return the components to split and the axes.

        The components whose trigger fired, largest first, from f at the centre and the 6
        unscented points (or ``b``, their bending rates if already computed); the caller
        splits them (:meth:`_split`).
        """
        K = len(self.w)
        want = np.zeros(0, dtype=int)
        axis: NDArray[np.int_] | None = np.full(K, 2)
        if self.tau is not None:  # closures.md's fixed threshold, for comparison
            rn = np.sqrt(self.metric)
            lamn = np.linalg.eigvalsh(rn[:, None] * cov6 * rn[None, :])[:, -1]
            want = np.nonzero(lamn > self.tau)[0]
            want = want[np.argsort(-lamn[want])]
            axis = None
        elif np.any(np.asarray(self.bend) > 0):
            if b is None:
                b = _bending(f, lam, V)  # (K, 3) per unit time
            axis = np.argmax(b, axis=1)
            self.bent = self.bent + h * b[np.arange(K), axis]
            want = np.nonzero(self.bent > self.bend)[0]
            want = want[np.argsort(-self.bent[want])]
        self.mu, self.cov = mu6, cov6
        return want, axis

    def _split(self, order: NDArray[np.int_], axis: NDArray[np.int_] | None) -> None:
        room = (self.k_max - len(self.w)) // 2
        if room < len(order):
            self.saturated = True
            if self.merge and axis is not None:
                order, axis = self._make_room(order, axis)
                room = (self.k_max - len(self.w)) // 2
        order = order[: max(room, 0)]
        if not order.size:
            return
        keep = np.ones(len(self.w), bool)
        keep[order] = False
        ws, mus, covs = [self.w[keep]], [self.mu[keep]], [self.cov[keep]]
        kappas = [] if self.kappa is None else [self.kappa[keep]]
        lam, V = self.eigen() if axis is not None else (np.zeros((0, 3)), np.zeros((0, 3, 3)))
        if self.kappa is None and axis is not None:  # split_along of each, in one go
            sw, smu, scov = _split_rows(self.w, self.mu, self.cov, lam, V, order, axis[order])
            ws.append(sw)
            mus.append(smu)
            covs.append(scov)
            order = order[:0]
        for k in order:
            if axis is None:
                a, b, c = split_component(self.w[k], self.mu[k], self.cov[k], self.metric)
            elif self.kappa is not None:
                a, b, c, kk = split_skewed(
                    self.w[k], self.mu[k], self.cov[k], self.kappa[k], int(axis[k]), (lam[k], V[k])
                )
                kappas.append(kk)
            ws.append(a)
            mus.append(b)
            covs.append(c)
        kept = np.nonzero(keep)[0]
        self.w = np.concatenate(ws)
        self.mu = np.concatenate(mus)
        self.cov = np.concatenate(covs)
        if self.kappa is not None:
            self.kappa = np.concatenate(kappas)
        new = len(self.w) - len(kept)
        self._keep_eig(kept, new)
        self.bent = np.concatenate([self.bent[kept], np.zeros(new)])

    def _make_room(
        self, order: NDArray[np.int_], axis: NDArray[np.int_]
    ) -> tuple[NDArray[np.int_], NDArray[np.int_]]:
        """Merge the cheapest pairs of other components so that up to ``max_splits`` can split.

        Returns the new indices of the components to split (first in the arrays) and
        their axes.
        """
        top = order[: self.max_splits]
        need = 2 * len(top) - (self.k_max - len(self.w))
        free = np.ones(len(self.w), bool)
        free[top] = False
        rest = np.nonzero(free)[0]  # the others, ascending
        if need <= 0 or len(rest) < 2:
            return order, axis
        _, tot = self.moments()
        pi, pj = _cheapest_pairs(
            self.w[rest],
            self.mu[rest],
            self.cov[rest],
            np.sqrt(np.maximum(np.diag(tot), 1e-300)),
            need,
        )
        i, j = rest[pi], rest[pj]
        w, m, c = merge_pairs(
            self.w[i], self.mu[i], self.cov[i], self.w[j], self.mu[j], self.cov[j]
        )
        free[i] = free[j] = False
        alone = np.nonzero(free)[0]  # neither split nor merged, ascending
        rows = np.concatenate([top, alone])
        self._keep_eig(rows, len(w))
        if self.kappa is not None:
            km = merge_kappa(
                self.w[i],
                self.mu[i],
                self.cov[i],
                self.kappa[i],
                self.w[j],
                self.mu[j],
                self.cov[j],
                self.kappa[j],
            )
            self.kappa = np.concatenate([self.kappa[rows], km])
        self.w = np.concatenate([self.w[rows], w])
        self.mu = np.concatenate([self.mu[rows], m])
        self.cov = np.concatenate([self.cov[rows], c])
        self.bent = np.concatenate([self.bent[rows], np.zeros(len(w))])
        new_axis = np.zeros(len(self.w), dtype=int)
        new_axis[: len(top)] = axis[top]
        return np.arange(len(top)), new_axis


def _propagate(
    coef: Coefficients,
    mu: FloatArray,
    cov: FloatArray,
    lam: FloatArray,
    V: FloatArray,
    mixed: bool,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Step K components by the unscented moment map, from their eigen pairs (lam >= 0, V).

    Returns f (K, P, 3) and G (K, P, 3, 2) at the centre and the 6 unscented points (and
    the 6 mixed points if ``mixed``; P = 7 or 13), and the stepped mu' (K, 3), Sigma'
    (K, 3, 3) of the EM moment map (:func:`~.closures.moment_map_values`).
    """
    X = _points(mu, lam, V)
    if mixed:
        X = np.concatenate([X, _mixed_points(mu, lam, V)], axis=1)
    K = len(mu)
    f, G = coef.evaluate(X.reshape(-1, 3))
    f = f.reshape(K, -1, 3)
    G = G.reshape(K, -1, 3, 2)
    mu6, cov6 = moment_map_values(
        coef.h,
        X[:, 1:7],
        UNSCENTED.weights,
        mu,
        cov,
        f[:, 1:7],
        G[:, 1:7],
    )
    return f, G, mu6, cov6


def _eigen_all(mixes: Sequence[Mixture]) -> list[tuple[FloatArray, FloatArray]]:
    """:meth:`Mixture.eigen` of each mixture, the rows to decompose of all in one call.

    numpy's eigh decomposes each matrix of a stack on its own, so the pairs are those of
    one call per mixture, bit for bit, at the per-call cost of one.
    """
    if len(mixes) == 1:
        return [mixes[0].eigen()]
    stale: list[NDArray[np.intp]] = []
    olds: list[tuple[FloatArray, FloatArray, FloatArray] | None] = []
    for m in mixes:
        cache = m._eig
        if cache is None or cache[0].shape != m.cov.shape:
            stale.append(np.arange(len(m.cov)))
            olds.append(None)
        else:
            stale.append(np.nonzero(np.any(cache[0] != m.cov, axis=(1, 2)))[0])
            olds.append(cache)
    todo = [
        m.cov if r.size == len(m.cov) else m.cov[r]
        for m, r in zip(mixes, stale, strict=True)
        if r.size
    ]
    lam_new, V_new = np.zeros((0, 3)), np.zeros((0, 3, 3))
    if todo:
        lam_new, V_new = _eigh_sym(todo[0] if len(todo) == 1 else np.concatenate(todo))
    out = []
    at = 0
    for m, rows, cache in zip(mixes, stale, olds, strict=True):
        n = rows.size
        if cache is None or n == len(m.cov):
            lam, V = lam_new[at : at + n], V_new[at : at + n]
        else:
            lam, V = cache[1], cache[2]
            if n:
                lam, V = lam.copy(), V.copy()
                lam[rows], V[rows] = lam_new[at : at + n], V_new[at : at + n]
        at += n
        m._eig = (m.cov.copy(), lam, V)
        out.append((lam, V))
    return out


def step_together(mixes: Sequence[Mixture], coef: Coefficients) -> None:
    """Step Gaussian-sum mixtures (no third cumulant) as one batch of components.

    The same, bit for bit, as :meth:`Mixture.step` of each in turn (every operation of a
    step is row by row: the points, f and G, the moment map, the bending, eigh), with
    numpy's per-call cost paid once for all: at a few dozen components a step costs mostly
    that (the first-passage theory steps its survivors and its free law together).  Then
    each mixture splits (and merges) on its own; the new covariances of those that split
    are decomposed in one call (:func:`_eigen_all`), for the splits and the next step.
    """
    eig = _eigen_all(mixes)
    sizes = [len(m.w) for m in mixes]
    if len(mixes) == 1:
        mu, cov, lam, V = mixes[0].mu, mixes[0].cov, eig[0][0], eig[0][1]
    else:
        mu = np.concatenate([m.mu for m in mixes])
        cov = np.concatenate([m.cov for m in mixes])
        lam = np.concatenate([e[0] for e in eig])
        V = np.concatenate([e[1] for e in eig])
    lam = np.maximum(lam, 0.0)
    f, _, mu6, cov6 = _propagate(coef, mu, cov, lam, V, mixed=False)
    bends = any(m.tau is None and np.any(np.asarray(m.bend) > 0) for m in mixes)
    b = _bending(f, lam, V) if bends else None  # (K, 3), row by row
    splits = []
    at = 0
    for m, n in zip(mixes, sizes, strict=True):
        part = slice(at, at + n)
        bp = None if b is None else b[part]
        want, axis = m._advance(coef.h, f[part], lam[part], V[part], mu6[part], cov6[part], bp)
        if want.size:
            splits.append((m, want, axis))
        at += n
    if len(splits) > 1:  # the new covariances of those that split, in one call (else _split's)
        _eigen_all([m for m, _, _ in splits])
    for m, want, axis in splits:
        m._split(want, axis)


def _det3(c: FloatArray) -> FloatArray:
    """Return the determinants of (..., 3, 3) matrices (the explicit formula, fast for many)."""
    return (
        c[..., 0, 0] * (c[..., 1, 1] * c[..., 2, 2] - c[..., 1, 2] * c[..., 2, 1])
        - c[..., 0, 1] * (c[..., 1, 0] * c[..., 2, 2] - c[..., 1, 2] * c[..., 2, 0])
        + c[..., 0, 2] * (c[..., 1, 0] * c[..., 2, 1] - c[..., 1, 1] * c[..., 2, 0])
    )


def merge_pairs(
    wi: FloatArray,
    mi: FloatArray,
    ci: FloatArray,
    wj: FloatArray,
    mj: FloatArray,
    cj: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Moment-preserving merges of component pairs: the weight, mean and covariance of each."""
    w = wi + wj
    a, b = (wi / w)[:, None], (wj / w)[:, None]
    m = a * mi + b * mj
    d = mi - mj
    c = a[..., None] * ci + b[..., None] * cj + (a * b)[..., None] * d[:, :, None] * d[:, None, :]
    return w, m, c


def merge_kappa(
    wi: FloatArray,
    mi: FloatArray,
    ci: FloatArray,
    ki: FloatArray,
    wj: FloatArray,
    mj: FloatArray,
    cj: FloatArray,
    kj: FloatArray,
) -> FloatArray:
    """Third cumulant of each merged pair: that of the pair's two-component law (K, 3, 3, 3).

    kappa = sum_c a_c [kappa_c + 3 sym(d_c (x) Sigma_c) + d_c (x) d_c (x) d_c], with
    a_c = w_c / (w_i + w_j) and d_c = mu_c - mu the offsets from the merged mean, so that
    the merge keeps the pair's moments to third order.
    """
    a = (wi / (wi + wj))[:, None]
    b = 1.0 - a
    m = a * mi + b * mj
    out = np.zeros_like(ki)
    for wc, mc, cc, kc in ((a, mi, ci, ki), (b, mj, cj, kj)):
        d = mc - m
        t = d[:, :, None, None] * cc[:, None, :, :]
        t = t + t.transpose(0, 2, 1, 3) + t.transpose(0, 2, 3, 1)
        t = t + d[:, :, None, None] * d[:, None, :, None] * d[:, None, None, :]
        out += wc[:, :, None, None] * (kc + t)
    return out


_P9 = np.repeat(np.arange(3), 3)  # row p of entry 3 p + q of a flattened 3 x 3 matrix
_Q9 = np.tile(np.arange(3), 3)  # its column q


def _merge_costs(
    w: FloatArray, mu: FloatArray, cov: FloatArray, i: NDArray[np.int_], j: NDArray[np.int_]
) -> FloatArray:
    """Runnalls' cost B_ij of merging each pair (i, j) (:func:`_cheapest_pairs`), in nats.

    The merged covariance is :func:`merge_pairs`' and the determinants :func:`_det3`'s,
    operation for operation (so bit for bit), on the entries laid out as 9 rows of one
    value per pair: numpy's loops then run along the pairs, not along 3 x 3 matrices.
    """
    tiny = 1e-300
    ld = np.log(np.maximum(_det3(cov), tiny))
    wi, wj = w[i], w[j]
    wm = wi + wj
    a, b = wi / wm, wj / wm
    muT = np.ascontiguousarray(mu.T)
    d = muT.take(i, axis=1) - muT.take(j, axis=1)  # (3, pairs)
    covT = np.ascontiguousarray(cov.reshape(-1, 9).T)  # (9, K)
    c = a * covT.take(i, axis=1)
    c += b * covT.take(j, axis=1)
    ad = (a * b) * d
    c += ad[_P9] * d[_Q9]  # the merged covariances, entry 3 p + q in row 3 p + q
    det = c[0] * (c[4] * c[8] - c[5] * c[7])
    det -= c[1] * (c[3] * c[8] - c[5] * c[6])
    det += c[2] * (c[3] * c[7] - c[4] * c[6])
    return 0.5 * (wm * np.log(np.maximum(det, tiny)) - wi * ld[i] - wj * ld[j])


def _cheapest_pairs(
    w: FloatArray, mu: FloatArray, cov: FloatArray, sd: FloatArray, need: int
) -> tuple[NDArray[np.int_], NDArray[np.int_]]:
    """``need`` disjoint pairs (i, j) with the smallest merging cost, among near neighbours.

    The cost is Runnalls' (2007) upper bound on the Kullback-Leibler divergence that
    merging i and j (keeping their joint mean and covariance) causes,
    B = 1/2 [(w_i + w_j) log det Sigma_ij - w_i log det Sigma_i - w_j log det Sigma_j];
    candidates are each component's NEIGHBOURS nearest means (in units of the mixture's
    standard deviations).
    """
    K = len(w)
    z = mu / sd
    zz = np.einsum("ki,ki->k", z, z)
    k = min(NEIGHBOURS, K - 1)
    # Each row's k nearest: those within its k-th smallest squared distance (np.partition
    # of the values is several times faster than np.argpartition's indices), in blocks of
    # rows of at most 64 kB: a K x K temporary (0.5 MB at K = 243) is above malloc's mmap
    # threshold, so every step paid its page faults again.  (The blocks also fix the
    # matmul's shapes, and so its bits: BLAS may round a block's products differently.)
    rows = max(1, _BLOCK // K)
    near = np.empty((K, K), bool)  # j is among i's k nearest (bool: 57 kB at K = 243)
    for a in range(0, K, rows):
        b = min(a + rows, K)
        dist = zz[a:b, None] + zz[None, :] - 2.0 * (z[a:b] @ z.T)  # squared distances
        r = np.arange(b - a)
        dist[r, r + a] = np.inf  # not one's own neighbour
        kth = np.partition(dist, k - 1, axis=1)[:, k - 1]
        np.less_equal(dist, kth[:, None], out=near[a:b])
    # the pairs i < j with j among i's or i among j's nearest, each once, ascending (row
    # order of the symmetrised relation: the sorted unique pairs, without a sort)
    i, j = np.divmod(np.flatnonzero(near | near.T), K)
    upper = i < j
    i, j = i[upper], j[upper]
    order = np.argsort(_merge_costs(w, mu, cov, i, j))
    used = [False] * K
    out_i: list[int] = []
    out_j: list[int] = []
    for a, b in zip(i[order].tolist(), j[order].tolist(), strict=True):
        if used[a] or used[b]:
            continue
        used[a] = used[b] = True
        out_i.append(a)
        out_j.append(b)
        if len(out_i) == need:
            break
    return np.array(out_i, dtype=int), np.array(out_j, dtype=int)
