# SPDX-License-Identifier: Apache-2.0
"""Sensor noise laws sigma(s): intensity of the white noise on each sensor.

A sensor reading is S + sigma(S) * (white noise); sampled and held for a step h,
its per-sample standard deviation is sigma / sqrt(h) (model-notes,
"Discretisation").  sigma has units of stimulus * sqrt(s).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Additive", "NoiseLaw", "Vanishing", "scalar_sigma"]

FloatArray = NDArray[np.float64]


def scalar_sigma(law: NoiseLaw) -> Callable[[float], float]:
    """sigma(s) for one reading as a float: ``sigma_scalar`` if the law has one, else ``sigma``.

    ``sigma_scalar`` (the built-in laws) equals :meth:`NoiseLaw.sigma` to the bit.
    """
    fast = getattr(law, "sigma_scalar", None)
    if fast is not None:
        return fast  # type: ignore[no-any-return]
    return lambda s: float(law.sigma(s))


@runtime_checkable
class NoiseLaw(Protocol):
    """sigma(s) >= 0 and its derivative."""

    def sigma(self, s: ArrayLike) -> FloatArray:
        """Noise intensity at stimulus level s."""
        ...

    def dsigma(self, s: ArrayLike) -> FloatArray:
        """Return d sigma / ds."""
        ...


@dataclass(frozen=True)
class Additive:
    """sigma(s) = sigma0, state-independent (the paper's additive noise).

    Parameters
    ----------
    sigma0 : float
        Noise intensity (>= 0), stimulus units * sqrt(s).
    """

    sigma0: float

    def sigma(self, s: ArrayLike) -> FloatArray:
        """sigma(s) = sigma0."""
        return np.full(np.shape(s), float(self.sigma0))

    def sigma_scalar(self, s: float) -> float:
        """sigma(s) = sigma0 for one reading: :meth:`sigma` for floats."""
        return float(self.sigma0)

    def dsigma(self, s: ArrayLike) -> FloatArray:
        """sigma'(s) = 0."""
        return np.zeros(np.shape(s))


@dataclass(frozen=True)
class Vanishing:
    """sigma(s) = sigma0 * max(0, 1 - s / s_zero): noise that vanishes at the source.

    The state-dependent noise of the paper's Fig. 2b: with a Gaussian source of
    amplitude A and ``s_zero = A`` the noise is zero exactly at the source.

    Parameters
    ----------
    sigma0 : float
        Intensity at s = 0 (>= 0).
    s_zero : float
        Stimulus level (> 0) at and beyond which sigma = 0.
    """

    sigma0: float
    s_zero: float

    def sigma(self, s: ArrayLike) -> FloatArray:
        """sigma(s) = sigma0 max(0, 1 - s/s_zero)."""
        s = np.asarray(s, dtype=float)
        return self.sigma0 * np.maximum(0.0, 1.0 - s / self.s_zero)

    def sigma_scalar(self, s: float) -> float:
        """sigma(s) = sigma0 max(0, 1 - s/s_zero) for one reading, as :meth:`sigma` computes it.

        ``np.maximum`` propagates a NaN, so this does too.
        """
        d = 1.0 - s / self.s_zero
        return float(self.sigma0 * (0.0 if d <= 0.0 else d))

    def dsigma(self, s: ArrayLike) -> FloatArray:
        """sigma'(s) = -sigma0/s_zero below s_zero, else 0."""
        s = np.asarray(s, dtype=float)
        return np.where(s < self.s_zero, -self.sigma0 / self.s_zero, 0.0)
