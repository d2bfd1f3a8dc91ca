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
metric: one value serves every scenario.  BEND = 0.3 was chosen on all shipped scenarios
at once (Fig. 3 seeds 3 / 101 / 202, SDE model, 15 000 paths, z = 3.5: BEND = 0.2 stays in
band 9.2 / 7.8 / 9.6 s and Fig. 4b 4.8 s of 20; 0.3: 10 / 9.0 / 10 s and 5.3 s; 0.5:
10 / 8.2 / 10 s but Fig. 4b only 1.0 s, because its central component, held at the
unstable heading, is then split too late).  Splits are taken largest B first while the
mixture has at most :data:`K_MAX` components.

At the bound (``saturated``), up to :data:`MAX_SPLITS` splits per step are paid for by
merging pairs of other components, each pair into one with the pair's weight, mean and
covariance (so the mixture's mean and covariance are kept exactly).  The pairs merged are
those with the smallest Runnalls (2007) cost, the upper bound
B_ij = 1/2 [(w_i + w_j) log det Sigma_ij - w_i log det Sigma_i - w_j log det Sigma_j] on the
Kullback--Leibler divergence the merge causes, among each component's :data:`NEIGHBOURS`
nearest neighbours: components that have come to overlap (paths that have converged,
e.g. to the stable heading of Fig. 4b) are merged nearly for free, and the freed slots
go where the drift still bends.  Measured (15 000 paths, z = 3.5): Fig. 3 goes from
10 / 9.0 / 10 s to the whole run for all three seeds, Fig. 4b (seeds 12 / 13 / 14) from
5.3 / 5.4 / 5.5 s to 20 / 20 / 6.4 s of 20.

The fixed threshold of closures.md (split where lambda_max(N^(1/2) Sigma_k N^(1/2)) > tau
in the metric N = diag(1/L^2, 1/L^2, 1 rad^-2), L the Gaussian source's length; a linear
or constant stimulus N = diag(1e-6, 1e-6, 1)) is kept for comparison (``tau``): tau = 0.1
stays in band 10 / 9.4 / 10 s on Fig. 3 but 0.88 s on Fig. 4b.

Units: x, y in m, theta in rad, h in s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from braitenberg_ros.model import Constant, Gaussian, LinearGradient, Scenario

from .closures import UNSCENTED, moment_map_values
from .coefficients import ClosureError, Coefficients

__all__ = [
    "BEND",
    "K_MAX",
    "MAX_SPLITS",
    "NEIGHBOURS",
    "Mixture",
    "merge_pairs",
    "mixture_metric",
    "split_along",
    "split_component",
]

FloatArray = NDArray[np.float64]

#: Accumulated bending (in the component's own standard deviations) that triggers a split.
BEND = 0.3
#: Most components the mixture may hold.
K_MAX = 243
#: At the bound, at most this many splits per step, each paid for by merges.
MAX_SPLITS = 4
#: Merge candidates: each component with this many nearest neighbours.
NEIGHBOURS = 6
_S2 = 0.25
_R = float(np.sqrt(3.0 * (1.0 - _S2)))
_SPLIT_W = np.array([1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0])
_BLOCK = 8192  # float64 values (64 kB) in a block of the merge candidates' distances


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

    From the eigen pairs (lam, V) of each Sigma_k (:meth:`Mixture.eigen`).
    """
    L = V * np.sqrt(np.maximum(lam, 0.0))[:, None, :]
    nodes = np.concatenate([np.zeros((1, 3)), UNSCENTED.nodes])
    return mu[:, None, :] + np.einsum("kij,qj->kqi", L, nodes)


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
    ) -> Mixture:
        """One component N(mu0, cov0)."""
        return cls(
            np.ones(1),
            np.asarray(mu0, float)[None].copy(),
            np.asarray(cov0, float)[None].copy(),
            metric,
            bend,
            k_max,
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
        bit, the one last decomposed are reused: a step decomposes its new covariances once
        for its splits, the next step's points and the first-passage quadrature.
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
        stale = np.full((new, 3, 3), np.nan)
        self._eig = (
            np.concatenate([old[rows], stale]),
            np.concatenate([lam[rows], np.zeros((new, 3))]),
            np.concatenate([V[rows], np.zeros((new, 3, 3))]),
        )

    def step(self, coef: Coefficients) -> None:
        """Propagate every component one step, then split where the trigger says so."""
        lam, V = self.eigen()
        X = _points(self.mu, lam, V)
        f, G = coef.evaluate(X.reshape(-1, 3))
        K = len(self.w)
        f = f.reshape(K, 7, 3)
        mu6, cov6 = moment_map_values(
            coef.h,
            X[:, 1:],
            UNSCENTED.weights,
            self.mu,
            self.cov,
            f[:, 1:],
            G.reshape(K, 7, 3, 2)[:, 1:],
        )
        want = np.zeros(0, dtype=int)
        axis: NDArray[np.int_] | None = np.full(K, 2)
        if self.tau is not None:  # closures.md's fixed threshold, for comparison
            rn = np.sqrt(self.metric)
            lamn = np.linalg.eigvalsh(rn[:, None] * cov6 * rn[None, :])[:, -1]
            want = np.nonzero(lamn > self.tau)[0]
            want = want[np.argsort(-lamn[want])]
            axis = None
        elif np.any(np.asarray(self.bend) > 0):
            b = _bending(f, lam, V)  # (K, 3) per unit time
            axis = np.argmax(b, axis=1)
            self.bent = self.bent + coef.h * b[np.arange(K), axis]
            want = np.nonzero(self.bent > self.bend)[0]
            want = want[np.argsort(-self.bent[want])]
        self.mu, self.cov = mu6, cov6
        if want.size:
            self._split(want, axis)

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
        lam, V = self.eigen() if axis is not None else (None, None)
        for k in order:
            if axis is None or lam is None or V is None:
                a, b, c = split_component(self.w[k], self.mu[k], self.cov[k], self.metric)
            else:
                a, b, c = split_along(
                    self.w[k], self.mu[k], self.cov[k], int(axis[k]), (lam[k], V[k])
                )
            ws.append(a)
            mus.append(b)
            covs.append(c)
        self._keep_eig(np.nonzero(keep)[0], 3 * len(order))
        self.w = np.concatenate(ws)
        self.mu = np.concatenate(mus)
        self.cov = np.concatenate(covs)
        self.bent = np.concatenate([self.bent[keep], np.zeros(3 * len(order))])

    def _make_room(
        self, order: NDArray[np.int_], axis: NDArray[np.int_]
    ) -> tuple[NDArray[np.int_], NDArray[np.int_]]:
        """Merge the cheapest pairs of other components so that up to MAX_SPLITS can split.

        Returns the new indices of the components to split (first in the arrays) and
        their axes.
        """
        top = order[:MAX_SPLITS]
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
        self.w = np.concatenate([self.w[rows], w])
        self.mu = np.concatenate([self.mu[rows], m])
        self.cov = np.concatenate([self.cov[rows], c])
        self.bent = np.concatenate([self.bent[rows], np.zeros(len(w))])
        new_axis = np.zeros(len(self.w), dtype=int)
        new_axis[: len(top)] = axis[top]
        return np.arange(len(top)), new_axis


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
    # threshold, so every step paid its page faults again (2-3x the time of the blocks).
    rows = max(1, _BLOCK // K)
    found = []
    for a in range(0, K, rows):
        b = min(a + rows, K)
        gram = z[a:b] @ z.T
        gram *= 2.0
        dist = zz[a:b, None] + zz[None, :]
        dist -= gram
        r = np.arange(b - a)
        dist[r, r + a] = np.inf  # not one's own neighbour
        kth = np.partition(dist, k - 1, axis=1)[:, k - 1]
        found.append(np.flatnonzero(dist <= kth[:, None]) + a * K)
    ij = np.concatenate(found)
    i, j = np.divmod(ij, K)
    ij = np.sort(np.minimum(i, j) * K + np.maximum(i, j))
    first = np.empty(len(ij), bool)
    first[:1] = True
    np.not_equal(ij[1:], ij[:-1], out=first[1:])
    i, j = np.divmod(ij[first], K)  # the candidate pairs i < j, each once, ascending
    tiny = 1e-300
    ld = np.log(np.maximum(_det3(cov), tiny))
    wm, _, cm = merge_pairs(
        w[i], mu[i], np.take(cov, i, axis=0), w[j], mu[j], np.take(cov, j, axis=0)
    )
    cost = 0.5 * (wm * np.log(np.maximum(_det3(cm), tiny)) - w[i] * ld[i] - w[j] * ld[j])
    used = np.zeros(K, bool)
    out_i, out_j = [], []
    for q in np.argsort(cost):
        a, b = int(i[q]), int(j[q])
        if used[a] or used[b]:
            continue
        used[a] = used[b] = True
        out_i.append(a)
        out_j.append(b)
        if len(out_i) == need:
            break
    return np.array(out_i, dtype=int), np.array(out_j, dtype=int)
