# SPDX-License-Identifier: Apache-2.0
"""Connection functions F(s): sensor reading -> wheel speed (m/s).

Vehicle 3a has ipsilateral, *decreasing* connections (F' < 0): each wheel slows
down as its own sensor reads more stimulus, so the vehicle turns towards
increasing S and stops where F(S) = 0.  All methods are vectorised.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Connection", "Exponential", "Linear", "scalar_F"]

FloatArray = NDArray[np.float64]


def scalar_F(connection: Connection) -> Callable[[float], float]:
    """F(s) [m/s] for one reading as a float: ``F_scalar`` if there is one, else ``F``.

    ``F_scalar`` (the built-in connections) equals :meth:`Connection.F` to the bit.
    """
    fast = getattr(connection, "F_scalar", None)
    if fast is not None:
        return fast  # type: ignore[no-any-return]
    return lambda s: float(connection.F(s))


@runtime_checkable
class Connection(Protocol):
    """A decreasing map F from a (noisy) reading to a wheel speed in m/s."""

    def F(self, s: ArrayLike) -> FloatArray:
        """Wheel speed F(s) in m/s."""
        ...

    def dF(self, s: ArrayLike) -> FloatArray:
        """F'(s) in m/s per unit stimulus."""
        ...

    def d2F(self, s: ArrayLike) -> FloatArray:
        """F''(s)."""
        ...


@dataclass(frozen=True)
class Linear:
    """F(s) = a0 - a1 s, the paper's linear connection (a1 > 0 for vehicle 3a).

    Parameters
    ----------
    a0 : float
        Speed at zero stimulus in m/s.
    a1 : float
        Slope in m/s per unit stimulus; must be > 0 so that F is decreasing.
    """

    a0: float
    a1: float

    def F(self, s: ArrayLike) -> FloatArray:
        """F(s) = a0 - a1 s [m/s]."""
        return self.a0 - self.a1 * np.asarray(s, dtype=float)

    def F_scalar(self, s: float) -> float:
        """F(s) = a0 - a1 s [m/s] for one reading: :meth:`F`'s arithmetic on floats."""
        return float(self.a0 - self.a1 * s)

    def dF(self, s: ArrayLike) -> FloatArray:
        """F'(s) = -a1."""
        return np.full(np.shape(s), -float(self.a1))

    def d2F(self, s: ArrayLike) -> FloatArray:
        """F''(s) = 0."""
        return np.zeros(np.shape(s))


@dataclass(frozen=True)
class Exponential:
    """F(s) = a0 exp(-s / scale), a nonlinear decreasing connection.

    Parameters
    ----------
    a0 : float
        Speed at zero stimulus in m/s (> 0).
    scale : float
        Stimulus scale (> 0); F' = -F/scale, F'' = F/scale^2.

    Notes
    -----
    With raw noisy readings (the *sensor model*), E[F(S + sigma xi / sqrt(h))] =
    F(S) exp(sigma^2 / (2 h scale^2)) exactly: a speed bias that grows without
    limit as h -> 0 (model-notes, "Discretisation").  The *SDE model* linearises
    the noise through F' and has no such bias.
    """

    a0: float
    scale: float = 1.0

    def F(self, s: ArrayLike) -> FloatArray:
        """F(s) = a0 exp(-s/scale) [m/s]."""
        return self.a0 * np.exp(-np.asarray(s, dtype=float) / self.scale)

    def F_scalar(self, s: float) -> float:
        """F(s) = a0 exp(-s/scale) [m/s] for one reading (numpy's exp: :meth:`F` to the bit)."""
        return float(self.a0 * np.exp(-s / self.scale))

    def dF(self, s: ArrayLike) -> FloatArray:
        """F'(s) = -F(s)/scale."""
        return -self.F(s) / self.scale

    def d2F(self, s: ArrayLike) -> FloatArray:
        """F''(s) = F(s)/scale^2."""
        return self.F(s) / self.scale**2
