# SPDX-License-Identifier: Apache-2.0
"""The in-band test: whether a theory's mean and covariance stay inside the Monte Carlo band.

closures.md section 4.  At each time t >= t0 = max(10 h, 0.1 s), with the ensemble's
n paths, mean m_i, covariance S_ij and their standard errors::

    means:        |mu_i - m_i|      <= z SE(m_i),               SE(m_i)^2  = S_ii / n
    covariances:  |Sigma_ij - S_ij| <= z SE(S_ij) + rel |S_ij|,
                  SE(S_ij)^2 = (mean[a_i^2 a_j^2] - S_ij^2) / n  (a = X - m)

(9 entries: 3 means, 6 covariances; SE from the fourth-moment sums of
:class:`~braitenberg_ros.engines.EnsembleStats`).  z = 3.5 by default: for an exact
theory (one random half of 15 000 paths against the other) the largest |z| over the 9
entries and 10 s has a 95 % quantile of 3.44-3.49, so z = 3.5 is a family-wise test at
about 5 %; use z ~ 4 for much longer runs.  Earlier than t0 the per-step wheel-speed
noise makes the increments heavy-tailed and the small-spread SEs unreliable.  When the
"theory" is itself an estimate (a second ensemble) its standard errors add in quadrature.

The result is the first exit time (None: in band throughout), the entry that left first
(the largest excess over its band at that time) and the parameters of the measure.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtri

__all__ = ["ALPHA", "CORRELATED_TIMES", "ENTRIES", "BandResult", "family_z", "in_band"]

FloatArray = NDArray[np.float64]

#: The nine entries, in moments.csv order.
ENTRIES = ("mean_x", "mean_y", "mean_theta", "cov_xx", "cov_xy", "cov_xtheta", "cov_yy",
           "cov_ytheta", "cov_thetatheta")
_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))

#: Nominal family-wise false-exit rate of the band for an exact theory.
ALPHA = 0.05
#: c of the effective number of independent tests per entry, 1 + c ln(tested times).
CORRELATED_TIMES = 2.45


def family_z(times: int, entries: int = 9, alpha: float = ALPHA) -> float:
    """Return the band half-width z (in SE) with a family-wise false-exit rate ``alpha``.

    The moments at neighbouring times are strongly correlated (each is the last one plus
    a small increment), so the ``times`` x ``entries`` tests are far fewer independent
    ones.  Their effective number is m = entries (1 + c ln times), c =
    :data:`CORRELATED_TIMES` (calibrated by random half-splits of 15 000 seeded paths,
    docs/theory.md), and z is the two-sided Bonferroni value over m:
    z = Phi^-1(1 - alpha / (2 m)).  ``times`` < 1 counts as 1.
    """
    m = entries * (1.0 + CORRELATED_TIMES * np.log(max(int(times), 1)))
    return float(ndtri(1.0 - alpha / (2.0 * m)))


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
    """

    first_exit_time: float | None
    entry: str | None
    time_in_band: float
    max_abs_z: float
    z: float
    relative: float
    t0: float
    paths: int

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields (a non-finite max_abs_z becomes None)."""
        out = asdict(self)
        if not np.isfinite(out["max_abs_z"]):
            out["max_abs_z"] = None
        return out


def _entries(mean: FloatArray, cov: FloatArray) -> FloatArray:
    return np.concatenate([mean, np.stack([cov[:, a, b] for a, b in _PAIRS], axis=1)], axis=1)


def in_band(
    t: FloatArray, h: float, n: int,
    data_mean: FloatArray, data_cov: FloatArray, data_mean_se: FloatArray,
    data_cov_se: FloatArray, theory_mean: FloatArray, theory_cov: FloatArray, *,
    theory_mean_se: FloatArray | None = None, theory_cov_se: FloatArray | None = None,
    z: float = 3.5, relative: float = 0.1, t0: float | None = None,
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
    z, relative : float
        Band half-width in standard errors (3.5) and the covariances' relative
        allowance (0.1).
    """
    t = np.asarray(t, dtype=float)
    if not (len(t) == len(data_mean) == len(theory_mean)):
        raise ValueError(f"in_band: {len(t)} times, {len(data_mean)} data rows and "
                         f"{len(theory_mean)} theory rows must be equal")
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
    excess = np.where(tested[:, None], (dev - allow) / se - z, -np.inf)
    zs = np.where(tested[:, None], dev / se, 0.0)
    bad = np.nonzero((excess > 0).any(axis=1))[0]
    last = float(t[tested][-1]) if tested.any() else float(t[-1])
    if bad.size:
        i = int(bad[0])
        exit_t, entry = float(t[i]), ENTRIES[int(np.argmax(excess[i]))]
    else:
        exit_t, entry = None, None
    return BandResult(exit_t, entry, exit_t if exit_t is not None else last,
                      float(zs.max()) if tested.any() else 0.0, float(z), float(relative),
                      t0, int(n))
