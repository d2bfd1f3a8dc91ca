# SPDX-License-Identifier: Apache-2.0
"""Online ensemble statistics on a time grid, mergeable across batches of paths.

Memory is O(T) whatever the number of paths: each batch contributes its count,
mean and centred scatter matrix per time point, and batches are combined with the
pairwise update of Chan, Golub & LeVeque (1979)::

    n = n_a + n_b,  delta = mean_b - mean_a,
    mean = mean_a + delta n_b / n,
    M2 = M2_a + M2_b + delta delta^T n_a n_b / n,

which is numerically stable (no sum-of-squares cancellation).  The circular moments
E e^{i theta} and E e^{2 i theta} are plain sums.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["EnsembleStats"]


@dataclass
class EnsembleStats:
    """Running statistics of (x, y, theta) over paths at T grid times.

    Attributes
    ----------
    n : int
        Number of paths accumulated.
    mean : ndarray, shape (T, 3)
        Mean of (x, y, theta) (theta unwrapped).
    m2 : ndarray, shape (T, 3, 3)
        Centred scatter sum_p (s_p - mean)(s_p - mean)^T.
    c1, c2 : ndarray of complex, shape (T,)
        sum_p e^{i theta_p} and sum_p e^{2 i theta_p}.
    """

    n: int
    mean: NDArray[np.float64]
    m2: NDArray[np.float64]
    c1: NDArray[np.complex128]
    c2: NDArray[np.complex128]

    @classmethod
    def empty(cls, n_times: int) -> EnsembleStats:
        """No paths yet."""
        return cls(
            0,
            np.zeros((n_times, 3)),
            np.zeros((n_times, 3, 3)),
            np.zeros(n_times, complex),
            np.zeros(n_times, complex),
        )

    @classmethod
    def from_paths(cls, traj: NDArray[np.float64], block: int = 64) -> EnsembleStats:
        """Statistics of one batch; ``traj`` has shape (T, 3, B) (time, component, path).

        Works through ``block`` time rows at a time so that the temporaries stay small.
        """
        t_len, _, n = traj.shape
        out = cls.empty(t_len)
        out.n = n
        for a in range(0, t_len, block):
            out.fill_rows(slice(a, min(a + block, t_len)), traj[a : a + block])
        return out

    def fill_rows(self, rows: slice, traj: NDArray[np.float64]) -> None:
        """Set the statistics of time rows ``rows`` from their states ``traj`` (R, 3, B)."""
        mean = traj.mean(axis=2)
        dev = traj - mean[:, :, None]
        self.mean[rows] = mean
        self.m2[rows] = np.einsum("tip,tjp->tij", dev, dev)
        c = np.cos(traj[:, 2, :])
        s = np.sin(traj[:, 2, :])
        self.c1[rows] = c.sum(axis=1) + 1j * s.sum(axis=1)
        self.c2[rows] = (c * c - s * s).sum(axis=1) + 2j * (c * s).sum(axis=1)

    def merge(self, other: EnsembleStats) -> EnsembleStats:
        """Combine with another batch (Chan et al. pairwise update)."""
        if other.n == 0:
            return self
        if self.n == 0:
            return other
        n = self.n + other.n
        delta = other.mean - self.mean
        mean = self.mean + delta * (other.n / n)
        m2 = self.m2 + other.m2 + np.einsum("ti,tj->tij", delta, delta) * (self.n * other.n / n)
        return EnsembleStats(n, mean, m2, self.c1 + other.c1, self.c2 + other.c2)

    @property
    def cov(self) -> NDArray[np.float64]:
        """Unbiased sample covariance (T, 3, 3) (divides by n - 1)."""
        return self.m2 / max(self.n - 1, 1)

    @property
    def circ_m1(self) -> NDArray[np.complex128]:
        """E e^{i theta} (T,)."""
        return self.c1 / max(self.n, 1)

    @property
    def circ_m2(self) -> NDArray[np.complex128]:
        """E e^{2 i theta} (T,)."""
        return self.c2 / max(self.n, 1)
