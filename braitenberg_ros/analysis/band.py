# SPDX-License-Identifier: Apache-2.0
"""The in-band test: whether a theory's mean and covariance stay inside the Monte Carlo band.

closures.md section 4.  At each time t >= t0 = max(10 h, 0.1 s), with the ensemble's
n paths, mean m_i, covariance S_ij and their standard errors::

    means:        |mu_i - m_i|      <= z SE(m_i),               SE(m_i)^2  = S_ii / n
    covariances:  |Sigma_ij - S_ij| <= z SE(S_ij) + rel |S_ij|,
                  SE(S_ij)^2 = (mean[a_i^2 a_j^2] - S_ij^2) / n  (a = X - m)

(9 entries: 3 means, 6 covariances; SE from the fourth-moment sums of
:class:`~braitenberg_ros.engines.EnsembleStats`).

z is chosen for the test as it is used, so that an exact theory leaves the band with a
family-wise probability of 5 % (:data:`ALPHA`): :func:`neighbour_z` from the scenario's
own neighbour correlations of the scores (:func:`neighbour_correlations`, from the
data's moments and the model's drift and noise; the report passes them as ``rho``),
with the relative allowance counted test by test (:func:`family_level`).  Calibrated by
random half-splits (:func:`half_split_scores`, ``benchmarks/calibrate_band.py``,
docs/theory.md): 2.8-7.0 % on five scenarios, three grids, with and without the
allowance (mean 4.8 %).  Without correlations :func:`in_band` falls back to
:func:`family_z` / :func:`band_z`, a rule in the tested times and entries alone fitted
on Fig. 4a, which is conservative where the moments decorrelate slowly (1.5-2.5 % on
Fig. 2a and Fig. 3).  The fixed z = 3.5 used before them was calibrated on a 0.2 s grid
without the allowance: on the reports' 0.01 s grid it gave 8.5 +- 1.4 % without the
allowance and 2.8 +- 0.8 % with it (Fig. 3, 15 000 paths, 400 half-splits).  Earlier than
t0 the per-step wheel-speed noise makes the increments heavy-tailed and the small-spread
SEs unreliable.  When the "theory" is itself an estimate (a second ensemble) its
standard errors add in quadrature (the scores' correlations are the same).

The result is the first exit time (None: in band throughout), the entry that left first
(the largest excess over its band at that time) and the parameters of the measure.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from ..theory.coefficients import Coefficients

__all__ = [
    "ALPHA",
    "ENTRIES",
    "PAIRS",
    "TIMES_A",
    "TIMES_B",
    "BandResult",
    "band_z",
    "clump_fraction",
    "family_level",
    "family_z",
    "half_split_scores",
    "in_band",
    "neighbour_correlations",
    "neighbour_z",
]

FloatArray = NDArray[np.float64]

#: The nine entries, in moments.csv order.
ENTRIES = (
    "mean_x",
    "mean_y",
    "mean_theta",
    "cov_xx",
    "cov_xy",
    "cov_xtheta",
    "cov_yy",
    "cov_ytheta",
    "cov_thetatheta",
)
#: The covariance entries (i, j), i <= j, in moments.csv order.
PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))

#: Nominal family-wise false-exit rate of the band for an exact theory.
ALPHA = 0.05
#: The effective number of independent tests per entry, A times^B (:func:`family_z`).
TIMES_A = 7.49
TIMES_B = 0.281


def family_z(times: int, entries: int = 9, alpha: float = ALPHA) -> float:
    """Return z from the tested times and entries alone (the fallback without correlations).

    :func:`in_band` uses it only when it is given no neighbour correlations (the reports
    give them: :func:`neighbour_z`).  The moments at neighbouring times are strongly
    correlated (each is the last one plus a small increment), so ``times`` x ``entries``
    tests are far fewer independent ones.  Their effective number is taken as
    m = entries A times^B and z as the two-sided Bonferroni value over m,
    z = Phi^-1(1 - alpha / (2 m)).  A = :data:`TIMES_A`, B = :data:`TIMES_B` are a
    least-squares fit of ln m to ln times from random half-splits of 15 000 seeded paths
    on grids of 0.01, 0.05 and 0.2 s (991, 199 and 50 tested times over 10 s) of the
    scenario whose moments decorrelate fastest: Fig. 4a (the heading relaxes in 1 s),
    95 % quantiles of max |z| 3.87, 3.78 and 3.66.  Fig. 3, whose moments accumulate
    slowly, has fewer independent tests (3.64, 3.52, 3.34), so there the test is
    conservative (about 2 % instead of 5 %; 0.5-1.5 % on Fig. 4b): how many of the tests
    are independent depends on the scenario's own correlation time, which the number of
    times and entries does not
    give.  ``times`` < 1 counts as 1.  For 991 times and 9 entries (10 s on the
    0.01 s grid) z = 3.87; for 91 times z = 3.66.
    """
    from scipy.special import ndtri  # on first use: writing theory.csv needs no scipy

    m = entries * TIMES_A * float(max(int(times), 1)) ** TIMES_B
    return float(ndtri(1.0 - alpha / (2.0 * m)))


def band_z(ratio: FloatArray, alpha: float = ALPHA) -> tuple[float, float]:
    """Return z of the band with the relative allowance, and the entries it counts.

    An entry whose allowance is r SEs can falsely leave only beyond (z + r) SE, so at the
    per-test level it counts as the fraction w = P(|N| > z + r) / P(|N| > z) of an entry
    (1 for the means, r = 0; ~0 for a covariance at r >~ 2).  The effective number of
    entries is 3 + the mean over tested times of w for the six covariances, and z solves
    z = :func:`family_z` (tested times, entries(z)) (a fixed point, 6 iterations).

    Parameters
    ----------
    ratio : (T, 6)
        relative |S_ij| / SE(S_ij) of each covariance entry at each tested time.

    Returns
    -------
    z, entries : float, float
    """
    from scipy.special import ndtr

    times = len(ratio)
    z = family_z(times, 9, alpha)
    entries = 9.0
    for _ in range(6):
        tail = ndtr(-z)
        w = ndtr(-(z + np.asarray(ratio))) / tail if tail > 0 else np.zeros_like(ratio)
        entries = 3.0 + float(np.sum(np.mean(w, axis=0))) if times else 9.0
        z = family_z(times, 1, alpha / entries) if entries > 0 else z
    return z, entries


def clump_fraction(x: FloatArray) -> FloatArray:
    """Return g(x): the share of the failed tests that start a new excursion.

    For a Gauss--Markov sequence with neighbour correlation rho, sampled as a stationary
    Ornstein--Uhlenbeck process U at gaps -ln rho, an excursion above a high level b that
    starts at a test is counted once however many later tests it also fails.  With
    x = b sqrt(2 (-ln rho)) the discretely sampled process (Siegmund's corrected
    diffusion; nu(x) in the approximation of Siegmund and Yakir 2007, The Statistics of
    Gene Mapping)::

        g(x) = x^2 nu(x) / 2 = x (Phi(x/2) - 1/2) / (x/2 Phi(x/2) + phi(x/2)),

    so that P(a new excursion at the test) = 2 Phibar(b) g(x) (two-sided).  Limits, exact:
    g(inf) = 1 (independent tests: each one counts fully) and g(0) = 0 (perfectly
    correlated: the test repeats the last).  For small x, g = x^2 / 2 (1 - 0.58 x): the
    continuous Ornstein--Uhlenbeck rate b^2 Phibar(b) per unit -ln rho (Pickands'
    constant 1).
    """
    from scipy.special import ndtr

    x = np.asarray(x, dtype=float)
    a = 0.5 * np.where(np.isfinite(x), x, 0.0)
    phi = np.exp(-0.5 * a * a) / math.sqrt(2.0 * math.pi)
    g = 2.0 * a * (ndtr(a) - 0.5) / (a * ndtr(a) + phi)
    return np.where(np.isfinite(x), g, 1.0)


def family_level(z: float, rho: FloatArray, ratio: FloatArray | None = None) -> float:
    """Return the family-wise false-exit probability of an exact theory at band half-width z.

    Each entry e is tested at T times; its score Z_e(t_k) is taken as a Gauss--Markov
    sequence with neighbour correlations rho[k, e] = Corr(Z_e(t_k), Z_e(t_k+1)) and the
    entries as independent::

        P(exit) = 1 - prod_e prod_k (1 - 2 Phibar(b_ek) g(b_ek sqrt(2 (-ln rho_e,k-1)))),

    b_ek = z + r_ek (r: the relative allowance in SEs, 0 for the means), g the
    :func:`clump_fraction` (g = 1 at the first tested time).  Limits: rho = 0 everywhere
    gives Sidak over all T x entries tests, 1 - (1 - 2 Phibar(z))^(T E); rho = 1 gives
    Sidak over the entries alone, 1 - (1 - 2 Phibar(z))^E.

    Parameters
    ----------
    z : float
        Band half-width in SE.
    rho : (T - 1, E)
        Neighbour correlations of each entry's score; NaN or <= 0 counts as independent.
    ratio : (T, E), optional
        The allowance of each entry at each time in SEs (default 0).
    """
    from scipy.special import ndtr

    rho = np.asarray(rho, dtype=float)
    times, entries = rho.shape[0] + 1, rho.shape[1]
    b = z + (np.zeros((times, entries)) if ratio is None else np.asarray(ratio, dtype=float))
    r = np.where(np.isfinite(rho) & (rho > 0.0), np.minimum(rho, 1.0), 0.0)
    with np.errstate(divide="ignore"):
        gap = -np.log(r)  # inf for independent neighbours
    g = np.ones((times, entries))
    with np.errstate(invalid="ignore"):
        g[1:] = clump_fraction(b[1:] * np.sqrt(2.0 * gap))
    g = np.where(np.isnan(g), 1.0, g)
    p = 2.0 * ndtr(-b) * g
    return float(-np.expm1(np.sum(np.log1p(-np.minimum(p, 1.0 - 1e-16)))))


def neighbour_z(
    rho: FloatArray, ratio: FloatArray | None = None, alpha: float = ALPHA
) -> tuple[float, float]:
    """Return z at which :func:`family_level` is ``alpha``, and the effective number of tests.

    z solves family_level(z, rho, ratio) = alpha (bisection on [0.5, 9] to 1e-6: the level
    falls monotonically in z; scipy.optimize would add half a second to every report's
    start-up); the effective number of tests is the m of independent tests with the same
    level at that z, m = ln(1 - alpha) / ln(1 - 2 Phibar(z)) (Sidak).  About 15 ms for
    1000 times x 9 entries.
    """
    from scipy.special import ndtr

    rho = np.asarray(rho, dtype=float)
    if rho.ndim != 2:
        raise ValueError(f"neighbour_z: rho must be (times - 1, entries), not {rho.shape}")
    lo, hi = 0.5, 9.0
    while hi - lo > 1e-6:
        mid = 0.5 * (lo + hi)
        if family_level(mid, rho, ratio) > alpha:
            lo = mid
        else:
            hi = mid
    z = 0.5 * (lo + hi)
    m = math.log1p(-alpha) / math.log1p(-2.0 * float(ndtr(-z)))
    return z, m


def neighbour_correlations(
    coef: Coefficients,
    t: FloatArray,
    mean: FloatArray,
    cov: FloatArray,
    cov_se: FloatArray | None = None,
    n: int | None = None,
) -> FloatArray:
    """Return Corr(Z_e(t_k), Z_e(t_k+1)) of the 9 entries' scores between neighbouring rows.

    The scores share the correlation of the ensemble's own estimates (the theory is fixed,
    or an independent ensemble).  The cross-time covariance C = Cov(X(t'), X(t)) of the
    process over one step of the EM map X' = X + h f(X) + sqrt(h) G xi' is, exactly,
    C = Sigma + h K with K = Cov(f(X), X), and Sigma' = Sigma + h (K + K^T) + h^2 Cov f +
    h E[G G^T] (closures.md section 3); the expectations over N(mean, cov) by the
    unscented rule (:mod:`braitenberg_ros.theory.closures`).  A gap of m > 1 steps uses
    the statistical linearisation A = K Sigma^+ (Stein: exact for a Gaussian law),
    C <- (I + h A) C and Sigma' <- (I + h A) Sigma' (I + h A)^T + Q with Q the one-step
    covariance left over.  For n paths, with Gaussian fourth moments::

        mean_i:   Corr = C_ii / sqrt(Sigma_ii Sigma'_ii)
        cov_ij:   Corr = (C_ii C_jj + C_ij C_ji) / sqrt((Sigma_ii Sigma_jj + Sigma_ij^2)
                                                     (Sigma'_ii Sigma'_jj + Sigma'_ij^2))

    (Cov(S_ij(t'), S_kl(t)) = (C_ik C_jl + C_il C_jk) / n; n cancels.)  Everything is
    taken from one model at (mean_k, cov_k), so that 1 - Corr, ~1e-5 on a 0.01 s grid, is
    not lost to the difference of the data's Sigma' and the model's C.

    With the data's ``cov_se`` and ``n``, 1 - Corr of a covariance is scaled by
    V_gauss / V_data, V_gauss = Sigma_ii Sigma_jj + Sigma_ij^2 and V_data = n SE(S_ij)^2
    (the measured per-path variance of a_i a_j; geometric mean of both times): the
    noise's share of the increment of a_i a_j, h (Sigma_ii N_jj + Sigma_jj N_ii +
    2 Sigma_ij N_ij), needs second moments only, while its variance is the law's own.
    Where the heading's law is far from Gaussian (Fig. 4b, bimodal: V_data < V_gauss)
    the Gaussian Corr of cov_thetatheta is too high (1 - Corr up to 40x too small) and the
    test 8 % liberal; scaled, z is within 0.01 of the one from the paths' own
    correlations (docs/theory.md).

    Parameters
    ----------
    coef : Coefficients
        f and G of the data's model at its step h (:func:`~braitenberg_ros.theory.coefficients`).
    t : (T,)
        Times of the rows in s (gaps are rounded to whole steps h, at least 1).
    mean, cov : (T, 3), (T, 3, 3)
        The ensemble's mean and covariance at those times.
    cov_se : (T, 3, 3), optional
        The standard errors of ``cov`` (fourth-moment, as in :func:`in_band`).
    n : int, optional
        The number of paths they are from (needed with ``cov_se``).

    Returns
    -------
    (T - 1, 9)
        In :data:`ENTRIES` order; NaN where a variance is zero (counted as independent).
    """
    from ..theory.closures import UNSCENTED, gaussian_points, map_expectations

    h = coef.h
    mu, S = np.asarray(mean, dtype=float)[:-1], np.asarray(cov, dtype=float)[:-1]
    X = gaussian_points(UNSCENTED, mu, S)  # (K, 6, 3)
    k, q, _ = X.shape
    f, G = coef.evaluate(X.reshape(k * q, 3))
    _, cxf, cf, N = map_expectations(
        X, UNSCENTED.weights, mu, f.reshape(k, q, 3), G.reshape(k, q, 3, 2)
    )
    K = np.swapaxes(cxf, 1, 2)  # Cov(f_a, X_b)
    C = S + h * K
    S2 = S + h * (K + np.swapaxes(K, 1, 2)) + (h * h) * cf + h * N
    steps = np.maximum(np.rint(np.diff(np.asarray(t, dtype=float)) / h).astype(int), 1)
    if np.any(steps > 1):
        A = K @ np.linalg.pinv(S, rcond=1e-12, hermitian=True)
        P = np.eye(3) + h * A
        Q = h * N + (h * h) * (cf - A @ S @ np.swapaxes(A, 1, 2))
        for j in range(1, int(steps.max())):
            on = steps > j
            C[on] = P[on] @ C[on]
            S2[on] = P[on] @ S2[on] @ np.swapaxes(P[on], 1, 2) + Q[on]
    d1 = np.diagonal(S, axis1=1, axis2=2)
    d2 = np.diagonal(S2, axis1=1, axis2=2)
    dc = np.diagonal(C, axis1=1, axis2=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        cols = [dc[:, i] / np.sqrt(d1[:, i] * d2[:, i]) for i in range(3)]
        for a, b in PAIRS:
            num = C[:, a, a] * C[:, b, b] + C[:, a, b] * C[:, b, a]
            v1 = S[:, a, a] * S[:, b, b] + S[:, a, b] ** 2
            v2 = S2[:, a, a] * S2[:, b, b] + S2[:, a, b] ** 2
            cols.append(num / np.sqrt(v1 * v2))
        rho = np.stack(cols, axis=1)
        if cov_se is not None and n is not None:
            full = np.asarray(cov, dtype=float)
            se = np.asarray(cov_se, dtype=float)
            vg = np.stack([full[:, a, a] * full[:, b, b] + full[:, a, b] ** 2 for a, b in PAIRS], 1)
            vd = np.stack([n * se[:, a, b] ** 2 for a, b in PAIRS], 1)
            scale = np.sqrt(vg[:-1] * vg[1:] / (vd[:-1] * vd[1:]))
            scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
            rho[:, 3:] = 1.0 - (1.0 - rho[:, 3:]) * scale
    return rho


@dataclass(frozen=True)
class BandResult:
    """Outcome of :func:`in_band`.

    Attributes
    ----------
    first_exit_time : float or None
        First t >= t0 at which an entry leaves its band, in s; None if none does.
    entry : str or None
        The entry that left (the largest excess over its band at that time).
    time_in_band : float
        first_exit_time, or the last time tested if the theory never leaves.
    max_abs_z : float
        Largest |deviation| / SE over the tested times and entries (the means and
        covariances alike, before the relative allowance); inf where the theory is not
        finite (a diverged closure), which counts as leaving the band.
    z, relative, t0, paths : float, float, float, int
        The measure's parameters: band half-width in SEs, the covariances' relative
        allowance, the first time tested (s), the number of paths.
    tested_times, entries, alpha : int, float, float
        What z was chosen for: the number of tested times, the effective number of
        entries (those the allowance leaves able to fail, 3 + the time-mean over the six
        covariances of P(|N| > z + r) / P(|N| > z)) and the nominal family-wise
        false-exit rate.
    rule : str
        How z was chosen: ``"neighbour"`` (:func:`neighbour_z`, from the scenario's own
        neighbour correlations), ``"times"`` (:func:`family_z` / :func:`band_z`, when no
        correlations are given) or ``"given"``.
    effective_tests : float or None
        For ``"neighbour"``: the number of independent tests with the same family-wise
        level at this z (:func:`neighbour_z`).
    min_neighbour_correlation : float or None
        For ``"neighbour"``: the smallest neighbour correlation of a tested entry.
    """

    first_exit_time: float | None
    entry: str | None
    time_in_band: float
    max_abs_z: float
    z: float
    relative: float
    t0: float
    paths: int
    tested_times: int = 0
    entries: float = 9.0
    alpha: float = ALPHA
    rule: str = "times"
    effective_tests: float | None = None
    min_neighbour_correlation: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields (a non-finite max_abs_z becomes None)."""
        out = asdict(self)
        if not np.isfinite(out["max_abs_z"]):
            out["max_abs_z"] = None
        return out


def _entries(mean: FloatArray, cov: FloatArray) -> FloatArray:
    return np.concatenate([mean, np.stack([cov[:, a, b] for a, b in PAIRS], axis=1)], axis=1)


def in_band(
    t: FloatArray,
    h: float,
    n: int,
    data_mean: FloatArray,
    data_cov: FloatArray,
    data_mean_se: FloatArray,
    data_cov_se: FloatArray,
    theory_mean: FloatArray,
    theory_cov: FloatArray,
    *,
    theory_mean_se: FloatArray | None = None,
    theory_cov_se: FloatArray | None = None,
    z: float | None = None,
    relative: float = 0.1,
    t0: float | None = None,
    rho: FloatArray | None = None,
) -> BandResult:
    """Test a theory against an ensemble with the measure of closures.md section 4.

    Parameters
    ----------
    t : (T,)
        Times in s (the data's and the theory's rows must match).
    h : float
        The data's step in s (t0 = max(10 h, 0.1 s) unless ``t0`` is given).
    n : int
        Paths in the ensemble.
    data_mean, data_cov, data_mean_se, data_cov_se : (T, 3), (T, 3, 3), (T, 3), (T, 3, 3)
        The ensemble's moments and their standard errors.
    theory_mean, theory_cov : (T, 3), (T, 3, 3)
        The theory's moments at the same times.
    theory_mean_se, theory_cov_se : optional
        The theory's own standard errors, if it is an estimate (added in quadrature).
    z : float, optional
        Band half-width in standard errors; default the value with a family-wise
        false-exit rate of 5 % for an exact theory: :func:`neighbour_z` from ``rho`` (the
        allowance counted per test), else :func:`band_z` with the allowance and
        :func:`family_z` without (a rule in the tested times and entries alone,
        conservative where the moments decorrelate slowly).
    relative : float
        The covariances' relative allowance (0.1).
    t0 : float, optional
        The first tested time in s.
    rho : (T - 1, 9), optional
        Neighbour correlations of the entries' scores between rows k and k + 1
        (:func:`neighbour_correlations`); only those between tested rows are used.
    """
    t = np.asarray(t, dtype=float)
    if not (len(t) == len(data_mean) == len(theory_mean)):
        raise ValueError(
            f"in_band: {len(t)} times, {len(data_mean)} data rows and "
            f"{len(theory_mean)} theory rows must be equal"
        )
    t0 = max(10.0 * h, 0.1) if t0 is None else float(t0)
    d = _entries(data_mean, data_cov)
    th = _entries(theory_mean, theory_cov)
    se2 = _entries(data_mean_se, data_cov_se) ** 2
    if theory_mean_se is not None and theory_cov_se is not None:
        se2 = se2 + _entries(theory_mean_se, theory_cov_se) ** 2
    # a floor at round-off: a noiseless ensemble has SE = 0 and must match to round-off
    se = np.sqrt(se2) + 1e-9 * (1.0 + np.abs(d))
    allow = np.zeros_like(d)
    allow[:, 3:] = relative * np.abs(d[:, 3:])
    dev = np.where(np.isfinite(th), np.abs(th - d), np.inf)  # a diverged theory has left
    tested = t >= t0 - 1e-12
    z, rule, extra = _choose_z(z, tested, allow / se, relative, rho)
    entries = _entries_able_to_fail(z, (allow / se)[tested, 3:]) if relative > 0 else 9.0
    excess = np.where(tested[:, None], (dev - allow) / se - z, -np.inf)
    zs = np.where(tested[:, None], dev / se, 0.0)
    bad = np.nonzero((excess > 0).any(axis=1))[0]
    last = float(t[tested][-1]) if tested.any() else float(t[-1])
    if bad.size:
        i = int(bad[0])
        exit_t, entry = float(t[i]), ENTRIES[int(np.argmax(excess[i]))]
    else:
        exit_t, entry = None, None
    return BandResult(
        exit_t,
        entry,
        exit_t if exit_t is not None else last,
        float(zs.max()) if tested.any() else 0.0,
        float(z),
        float(relative),
        t0,
        int(n),
        int(tested.sum()),
        round(entries, 3),
        ALPHA,
        rule,
        *extra,
    )


def _entries_able_to_fail(z: float, ratio: FloatArray) -> float:
    """3 + the time-mean over the covariances of P(|N| > z + r) / P(|N| > z)."""
    from scipy.special import ndtr

    if not len(ratio):
        return 9.0
    tail = float(ndtr(-z))
    w = ndtr(-(z + ratio)) / tail if tail > 0 else np.zeros_like(ratio)
    return 3.0 + float(np.sum(np.mean(w, axis=0)))


def _choose_z(
    z: float | None,
    tested: NDArray[np.bool_],
    ratio: FloatArray,
    relative: float,
    rho: FloatArray | None,
) -> tuple[float, str, tuple[float | None, float | None]]:
    """z of :func:`in_band`, the rule that chose it and its (effective tests, min rho)."""
    if z is not None:
        return float(z), "given", (None, None)
    if rho is not None and tested.sum() > 1:
        pairs = tested[:-1] & tested[1:]
        r = np.asarray(rho, dtype=float)[pairs]
        zn, m = neighbour_z(r, ratio[tested] if relative > 0 else None)
        lo = float(np.nanmin(r)) if np.isfinite(r).any() else None
        return zn, "neighbour", (round(m, 2), None if lo is None else round(lo, 6))
    if relative > 0:
        return band_z(ratio[tested, 3:])[0], "times", (None, None)
    return family_z(int(tested.sum()), 9), "times", (None, None)


def _split_sums(dev: FloatArray, split: FloatArray) -> FloatArray:
    """Sum d_i, d_i d_j and d_i^2 d_j^2 over the paths of each split half: (R, T, 15)."""
    mono = [dev[:, i] for i in range(3)]
    mono += [dev[:, a] * dev[:, b] for a, b in PAIRS]
    mono += [(dev[:, a] * dev[:, b]) ** 2 for a, b in PAIRS]
    P = np.stack(mono, axis=1)  # (T, 15, n)
    return np.einsum("tmn,nr->rtm", P, split, optimize=True)


def _half_entries(sums: FloatArray, n: float) -> tuple[FloatArray, FloatArray]:
    """Entries (..., 9) relative to the centring mean, and their SEs, from one half's sums."""
    s1, s2, s4 = sums[..., :3], sums[..., 3:9], sums[..., 9:]
    ia = [a for a, _ in PAIRS]
    ib = [b for _, b in PAIRS]
    m = s1 / n
    cov = (s2 - n * m[..., ia] * m[..., ib]) / (n - 1)
    var = np.maximum(cov[..., [0, 3, 5]], 0.0)
    cov_se = np.sqrt(np.maximum(s4 / n - (s2 / n) ** 2, 0.0) / n)
    return np.concatenate([m, cov], axis=-1), np.concatenate([np.sqrt(var / n), cov_se], -1)


def half_split_scores(
    traj: FloatArray,
    splits: int,
    rng: np.random.Generator,
    *,
    relative: tuple[float, ...] = (0.0,),
    rows: NDArray[np.bool_] | None = None,
    chunk: int = 50,
) -> FloatArray:
    """Calibrate the band: the largest band score of one random half against the other.

    Parameters
    ----------
    traj : (T, 3, n)
        Paths of one seeded ensemble.
    splits : int
        Random halvings R; half A is the "theory" of half B, an exact one.
    rng : Generator
        Draws the halvings.
    relative : tuple of float
        The covariances' relative allowances (of |B|), as :func:`in_band` applies them;
        one row of the result for each.
    rows : (T,) bool, optional
        The tested times (default all).
    chunk : int
        Time rows reduced at once (memory 15 chunk n doubles).

    Returns
    -------
    (len(relative), R) array
        max over tested rows and the 9 entries of (|A - B| - allowance) / sqrt(SE_A^2 +
        SE_B^2): the theory A leaves a band of half-width z iff its score exceeds z, so
        the family-wise false-exit rate at z is mean(score > z).  The SEs are those of
        the report to O(1/n): the fourth moments are taken about the whole ensemble's
        mean rather than each half's.
    """
    T, _, n = traj.shape
    rows = np.ones(T, bool) if rows is None else np.asarray(rows, bool)
    idx = np.nonzero(rows)[0]
    na = n // 2
    split = np.zeros((n, splits))
    for r in range(splits):
        split[rng.permutation(n)[:na], r] = 1.0
    best = np.full((len(relative), splits), -np.inf)
    for a in range(0, len(idx), chunk):
        sel = idx[a : a + chunk]
        x = traj[sel]
        dev = x - x.mean(axis=2, keepdims=True)
        tot = _split_sums(dev, np.ones((n, 1)))[0]
        sa = _split_sums(dev, split)
        ea, sea = _half_entries(sa, na)
        eb, seb = _half_entries(tot[None] - sa, n - na)
        centre = np.concatenate([x.mean(axis=2), np.zeros((len(sel), 6))], axis=1)
        b_abs = np.abs(eb + centre[None])
        se = np.sqrt(sea**2 + seb**2) + 1e-9 * (1.0 + b_abs)
        dev = np.abs(ea - eb)
        for k, rel in enumerate(relative):
            allow = np.zeros_like(eb)
            allow[..., 3:] = rel * b_abs[..., 3:]
            score = (dev - allow) / se
            best[k] = np.maximum(best[k], score.reshape(splits, -1).max(axis=1))
    return best
