# SPDX-License-Identifier: Apache-2.0
"""Stimulus fields S(x, y) with analytic gradient and Hessian.

All methods are vectorised: ``x`` and ``y`` are arrays of the same shape (or
scalars) in metres, in the world (``odom``) frame of REP-103.  The stimulus is
dimensionless intensity (think illuminance in arbitrary units).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Constant", "Gaussian", "LinearGradient", "Stimulus", "Sum", "scalar_value"]

FloatArray = NDArray[np.float64]


def _zeros(x: ArrayLike, y: ArrayLike, k: int) -> tuple[FloatArray, ...]:
    """``k`` independent zero arrays of the broadcast shape of x and y (vanishing derivatives)."""
    shape = np.broadcast(np.asarray(x), np.asarray(y)).shape
    return tuple(np.zeros(shape) for _ in range(k))


def scalar_value(stimulus: Stimulus) -> Callable[[float, float], float]:
    """S at one point (x, y) [m] as a float: ``value_scalar`` if it has one, else ``value``.

    ``value_scalar`` (the built-in stimuli) is :meth:`Stimulus.value`'s arithmetic on floats,
    equal to it to the bit; a stimulus without it is evaluated through ``value``.
    """
    fast = getattr(stimulus, "value_scalar", None)
    if fast is not None:
        return fast  # type: ignore[no-any-return]
    return lambda x, y: float(stimulus.value(x, y))


@runtime_checkable
class Stimulus(Protocol):
    """A scalar field S: R^2 -> R with first and second derivatives."""

    def value(self, x: ArrayLike, y: ArrayLike) -> FloatArray:
        """S(x, y)."""
        ...

    def gradient(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(dS/dx, dS/dy) in 1/m."""
        ...

    def hessian(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(S_xx, S_xy, S_yy) in 1/m^2."""
        ...


@dataclass(frozen=True)
class Constant:
    """Uniform stimulus S(x) = s0 (the paper's constant-stimulus case, grad S = 0).

    Parameters
    ----------
    level : float
        The constant level s0 (scenario key ``value``).
    """

    level: float

    def value(self, x: ArrayLike, y: ArrayLike) -> FloatArray:
        """S = s0 everywhere."""
        return np.full(np.broadcast(np.asarray(x), np.asarray(y)).shape, float(self.level))

    def value_scalar(self, x: float, y: float) -> float:
        """S = s0 at one point (x, y) [m]: :meth:`value` for floats."""
        return float(self.level)

    def gradient(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Gradient: grad S = 0."""
        return _zeros(x, y, 2)  # type: ignore[return-value]

    def hessian(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Hess S = 0."""
        return _zeros(x, y, 3)  # type: ignore[return-value]


@dataclass(frozen=True)
class LinearGradient:
    """Constant-gradient stimulus S(x) = offset + g . x (paper Section III-B).

    Parameters
    ----------
    slope : (float, float)
        The gradient g = grad S in 1/m (scenario key ``gradient``).  Its direction is
        psi = atan2(g_y, g_x).
    offset : float
        S at the origin.
    """

    slope: tuple[float, float]
    offset: float = 0.0

    @property
    def magnitude(self) -> float:
        """|grad S| in 1/m."""
        return float(np.hypot(*self.slope))

    @property
    def direction(self) -> float:
        """psi, the direction of grad S in rad."""
        return float(np.arctan2(self.slope[1], self.slope[0]))

    def value(self, x: ArrayLike, y: ArrayLike) -> FloatArray:
        """S(x) = offset + g . x."""
        gx, gy = self.slope
        return self.offset + gx * np.asarray(x, dtype=float) + gy * np.asarray(y, dtype=float)

    def value_scalar(self, x: float, y: float) -> float:
        """S = offset + g . x at one point [m]: :meth:`value`'s arithmetic on floats."""
        gx, gy = self.slope
        return float(self.offset + gx * x + gy * y)

    def gradient(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Gradient: grad S = g [1/m]."""
        shape = np.broadcast(np.asarray(x), np.asarray(y)).shape
        return np.full(shape, float(self.slope[0])), np.full(shape, float(self.slope[1]))

    def hessian(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Hess S = 0."""
        return _zeros(x, y, 3)  # type: ignore[return-value]


@dataclass(frozen=True)
class Gaussian:
    """Gaussian source S(x) = A exp(-|x - c|^2 / (2 L^2)) (the paper's point source).

    Parameters
    ----------
    amplitude : float
        A, the stimulus at the source (> 0).
    center : (float, float)
        c, the source position in m.
    length : float
        L, the length scale in m (> 0).

    Notes
    -----
    grad S = -S (x - c) / L^2 and Hess S = S [(x - c)(x - c)^T / L^4 - I / L^2].
    """

    amplitude: float
    center: tuple[float, float]
    length: float

    def _parts(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        dx = np.asarray(x, dtype=float) - self.center[0]
        dy = np.asarray(y, dtype=float) - self.center[1]
        s = self.amplitude * np.exp(-(dx * dx + dy * dy) / (2.0 * self.length**2))
        return dx, dy, s

    def value(self, x: ArrayLike, y: ArrayLike) -> FloatArray:
        """S(x) = A exp(-|x - c|^2 / (2 L^2))."""
        return self._parts(x, y)[2]

    def value_scalar(self, x: float, y: float) -> float:
        """S(x) = A exp(-|x - c|^2 / (2 L^2)) at one point [m], as :meth:`value` computes it.

        The same operations in the same order on floats (numpy's ``exp``, so the result
        is the array path's to the bit), without numpy's per-call cost on 0-d arrays.
        """
        dx = x - self.center[0]
        dy = y - self.center[1]
        return float(self.amplitude * np.exp(-(dx * dx + dy * dy) / (2.0 * self.length**2)))

    def gradient(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Gradient: grad S = -S (x - c) / L^2 [1/m]."""
        return self.value_and_gradient(x, y)[1]

    def value_and_gradient(
        self, x: ArrayLike, y: ArrayLike
    ) -> tuple[FloatArray, tuple[FloatArray, FloatArray]]:
        """S and grad S = -S (x - c) / L^2 from one exponential (the drift needs both)."""
        dx, dy, s = self._parts(x, y)
        k = -s / self.length**2
        return s, (k * dx, k * dy)

    def hessian(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(S_xx, S_xy, S_yy) = S [(x - c)(x - c)^T / L^4 - I / L^2] [1/m^2]."""
        dx, dy, s = self._parts(x, y)
        l2 = self.length**2
        l4 = l2 * l2
        return s * (dx * dx / l4 - 1.0 / l2), s * dx * dy / l4, s * (dy * dy / l4 - 1.0 / l2)


@dataclass(frozen=True)
class Sum:
    """Superposition of stimuli, S = sum_k S_k (derivatives add)."""

    parts: Sequence[Stimulus] = field(default_factory=tuple)

    def value(self, x: ArrayLike, y: ArrayLike) -> FloatArray:
        """S = sum_k S_k."""
        zero = np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape)
        return sum((p.value(x, y) for p in self.parts), zero)

    def value_scalar(self, x: float, y: float) -> float:
        """S = sum_k S_k at one point [m] (the parts' ``value_scalar``, summed from 0.0)."""
        return float(sum((scalar_value(p)(x, y) for p in self.parts), 0.0))

    def gradient(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Gradient: grad S = sum_k grad S_k."""
        gs = [p.gradient(x, y) for p in self.parts]
        return sum(g[0] for g in gs), sum(g[1] for g in gs)  # type: ignore[return-value]

    def hessian(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Hess S = sum_k Hess S_k."""
        hs = [p.hessian(x, y) for p in self.parts]
        return (
            sum(h[0] for h in hs),
            sum(h[1] for h in hs),  # type: ignore[return-value]
            sum(h[2] for h in hs),
        )
