# SPDX-License-Identifier: Apache-2.0
"""Online ensemble statistics up to fourth moments on a time grid, mergeable across batches.

Memory is O(T) whatever the number of paths: each batch contributes, per time point,
its count n, mean m and the centred sums (a = X - m, one path's deviation)::

    M2[i, j] = sum a_i a_j,   M3[i, j] = sum a_i^2 a_j,   M4[i, j] = sum a_i^2 a_j^2,

and batches are combined with the pairwise update of Chan, Golub & LeVeque (1979),
extended to these co-moments (as in Pebay 2008): the deviations of batch A about the
merged mean are a + c with c = m_A - m, and expanding the powers of a + c gives
(:func:`shift_sums`, exact algebra, no sum-of-squares cancellation)::

    sum (a_i + c_i)(a_j + c_j)     = S2_ij + c_i S1_j + c_j S1_i + n c_i c_j
    sum (a_i + c_i)^2 (a_j + c_j)  = S3_ij + c_j S2_ii + 2 c_i S2_ij + 2 c_i c_j S1_i
                                     + c_i^2 S1_j + n c_i^2 c_j
    sum (a_i + c_i)^2 (a_j + c_j)^2 = S4_ij + 2 c_j S3_ij + 2 c_i S3_ji + c_j^2 S2_ii
                                     + c_i^2 S2_jj + 4 c_i c_j S2_ij + 2 c_i c_j^2 S1_i
                                     + 2 c_i^2 c_j S1_j + n c_i^2 c_j^2

(S1 = 0 for centred sums; the numba kernel's sums about a reference path use the same
formulas with S1 != 0).  The set {M2, M3, M4} is closed under this update.  The fourth
moments give the standard error of each covariance entry (closures.md section 4)::

    SE(Sigma_ij)^2 = (M4_ij / n - (M2_ij / n)^2) / n.

The circular moments E e^{i theta} and E e^{2 i theta} are plain sums.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["EnsembleStats", "fast_shift_sums", "shift_sums", "use_shift_sums"]

FloatArray = NDArray[np.float64]


def shift_sums(
    n: int | float,
    s1: FloatArray,
    s2: FloatArray,
    s3: FloatArray,
    s4: FloatArray,
    c: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Power sums of d + c from those of d (the formulas of the module docstring).

    Parameters
    ----------
    n : int
        Number of paths.
    s1 : (T, 3)
        sum d_i.
    s2, s3, s4 : (T, 3, 3)
        sum d_i d_j, sum d_i^2 d_j, sum d_i^2 d_j^2.
    c : (T, 3)
        The shift added to every d.

    Returns
    -------
    s2, s3, s4 : (T, 3, 3)
        The same sums of d + c.
    """
    d2 = np.diagonal(s2, axis1=1, axis2=2)  # (T, 3): S2_ii
    ci, cj = c[:, :, None], c[:, None, :]
    s1i, s1j = s1[:, :, None], s1[:, None, :]
    out2 = s2 + ci * s1j + cj * s1i + n * ci * cj
    out3 = (
        s3
        + cj * d2[:, :, None]
        + 2.0 * ci * s2
        + 2.0 * ci * cj * s1i
        + ci * ci * s1j
        + n * ci * ci * cj
    )
    out4 = (
        s4
        + 2.0 * cj * s3
        + 2.0 * ci * s3.transpose(0, 2, 1)
        + cj * cj * d2[:, :, None]
        + ci * ci * d2[:, None, :]
        + 4.0 * ci * cj * s2
        + 2.0 * ci * cj * cj * s1i
        + 2.0 * ci * ci * cj * s1j
        + n * ci * ci * cj * cj
    )
    return out2, out3, 0.5 * (out4 + out4.transpose(0, 2, 1))


#: The implementation :meth:`EnsembleStats.merge` and the kernel's statistics call: this
#: module's, or its compiled twin (:mod:`.stats_compiled`, bit-identical, checked there).
_SHIFT = [shift_sums]


def use_shift_sums(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Make ``fn`` (a compiled twin of :func:`shift_sums`) the one used; return the previous."""
    previous = _SHIFT[0]
    _SHIFT[0] = fn
    return previous


def fast_shift_sums(
    n: int | float,
    s1: FloatArray,
    s2: FloatArray,
    s3: FloatArray,
    s4: FloatArray,
    c: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`shift_sums`, compiled where :mod:`.stats_compiled` is loaded (same bits)."""
    return _SHIFT[0](n, s1, s2, s3, s4, c)


@dataclass
class EnsembleStats:
    """Running statistics of (x, y, theta) over paths at T grid times.

    Attributes
    ----------
    n : int
        Number of paths accumulated.
    mean : ndarray, shape (T, 3)
        Mean of (x [m], y [m], theta [rad]) (theta unwrapped).
    m2 : ndarray, shape (T, 3, 3)
        Centred scatter sum_p a_i a_j (a = s_p - mean).
    c1, c2 : ndarray of complex, shape (T,)
        sum_p e^{i theta_p} and sum_p e^{2 i theta_p}.
    m3 : ndarray, shape (T, 3, 3)
        sum_p a_i^2 a_j (not symmetric).
    m4 : ndarray, shape (T, 3, 3)
        sum_p a_i^2 a_j^2 (symmetric).
    """

    n: int
    mean: FloatArray
    m2: FloatArray
    c1: NDArray[np.complex128]
    c2: NDArray[np.complex128]
    m3: FloatArray
    m4: FloatArray

    @classmethod
    def empty(cls, n_times: int) -> EnsembleStats:
        """No paths yet."""
        z = np.zeros((n_times, 3, 3))
        return cls(
            0,
            np.zeros((n_times, 3)),
            z,
            np.zeros(n_times, complex),
            np.zeros(n_times, complex),
            z.copy(),
            z.copy(),
        )

    @classmethod
    def from_paths(cls, traj: FloatArray, block: int = 64) -> EnsembleStats:
        """Statistics of one batch; ``traj`` has shape (T, 3, B) (time, component, path).

        Works through ``block`` time rows at a time so that the temporaries stay small.
        """
        t_len, _, n = traj.shape
        out = cls.empty(t_len)
        out.n = n
        for a in range(0, t_len, block):
            out.fill_rows(slice(a, min(a + block, t_len)), traj[a : a + block])
        return out

    def fill_rows(self, rows: slice, traj: FloatArray) -> None:
        """Set the statistics of time rows ``rows`` from their states ``traj`` (R, 3, B)."""
        mean = traj.mean(axis=2)
        dev = traj - mean[:, :, None]
        sq = dev * dev
        self.mean[rows] = mean
        devT = np.swapaxes(dev, 1, 2)
        self.m2[rows] = dev @ devT
        self.m3[rows] = sq @ devT
        self.m4[rows] = sq @ np.swapaxes(sq, 1, 2)
        c = np.cos(traj[:, 2, :])
        s = np.sin(traj[:, 2, :])
        self.c1[rows] = c.sum(axis=1) + 1j * s.sum(axis=1)
        self.c2[rows] = (c * c - s * s).sum(axis=1) + 2j * (c * s).sum(axis=1)

    def merge(self, other: EnsembleStats) -> EnsembleStats:
        """Combine with another batch (Chan et al. pairwise update, to fourth order)."""
        if other.n == 0:
            return self
        if self.n == 0:
            return other
        n = self.n + other.n
        delta = other.mean - self.mean
        mean = self.mean + delta * (other.n / n)
        zero = np.zeros_like(mean)
        a = fast_shift_sums(self.n, zero, self.m2, self.m3, self.m4, self.mean - mean)
        b = fast_shift_sums(other.n, zero, other.m2, other.m3, other.m4, other.mean - mean)
        return EnsembleStats(
            n, mean, a[0] + b[0], self.c1 + other.c1, self.c2 + other.c2, a[1] + b[1], a[2] + b[2]
        )

    def rows(self, n_rows: int) -> EnsembleStats:
        """Keep the statistics of the first ``n_rows`` times only."""
        return EnsembleStats(
            self.n,
            self.mean[:n_rows],
            self.m2[:n_rows],
            self.c1[:n_rows],
            self.c2[:n_rows],
            self.m3[:n_rows],
            self.m4[:n_rows],
        )

    @property
    def cov(self) -> FloatArray:
        """Unbiased sample covariance (T, 3, 3) (divides by n - 1)."""
        return self.m2 / max(self.n - 1, 1)

    @property
    def mean_se(self) -> FloatArray:
        """Standard error of each mean, sqrt(Sigma_ii / n), (T, 3)."""
        var = np.maximum(np.diagonal(self.cov, axis1=1, axis2=2), 0.0)
        return np.sqrt(var / max(self.n, 1))

    @property
    def cov_se(self) -> FloatArray:
        """Standard error of each covariance entry, (T, 3, 3).

        SE(Sigma_ij)^2 = (mean[a_i^2 a_j^2] - (mean[a_i a_j])^2) / n (closures.md section 4).
        """
        n = max(self.n, 1)
        var = self.m4 / n - (self.m2 / n) ** 2
        return np.sqrt(np.maximum(var, 0.0) / n)

    @property
    def circ_m1(self) -> NDArray[np.complex128]:
        """E e^{i theta} (T,)."""
        return self.c1 / max(self.n, 1)

    @property
    def circ_m2(self) -> NDArray[np.complex128]:
        """E e^{2 i theta} (T,)."""
        return self.c2 / max(self.n, 1)
