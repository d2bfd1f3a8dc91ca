# SPDX-License-Identifier: Apache-2.0
"""Constant gradient, linear connection, additive noise: exact heading results (Section III-B).

For S = offset + g . x (g = |grad S|, psi = atan2(g_y, g_x)), F(s) = a0 - a1 s and
sigma(s) = sigma0, the heading of the SDE model (eq. 6 corrected) decouples exactly from
the position.  With phi = theta - psi::

    dphi = -k sin(phi) dt + sqrt(2 D) dB,
    k = delta a1 g / d  [1/s],  D = a1^2 sigma0^2 / d^2  [1/s]

(dB = (dW_l - dW_r)/sqrt(2) is a standard Wiener process).  Results implemented here:

* Linearised variance, eqs. (15)-(16) *with the sign corrected* (the paper has it
  backwards): sigma_thth_dot = 2 a1^2 sigma0^2 / d^2 - 2 (delta/d) a1 (grad S . e) sigma_thth,
  so the up-gradient heading (grad S . e = g > 0) is the stable one.  From phi = 0 with zero
  variance: sigma_thth(t) = (D/k) (1 - exp(-2 k t)).
* Eq. (17): sigma_thth = a1 sigma0^2 / (d delta g) = D/k = 1/kappa, with time constant
  tau = d / (2 delta a1 g) = 1/(2k).  A small-noise approximation, *not* a bound.
* Exact stationary law of the wrapped heading: von Mises(psi, kappa), kappa = k/D =
  d delta g / (a1 sigma0^2).
* Exact transient of the circular moments m_n(t) = E exp(i n phi): the closed linear
  hierarchy m_n_dot = (k n/2)(m_{n-1} - m_{n+1}) - D n^2 m_n, m_0 = 1.
* Exact transient of E[phi^2] for the wrapped phi in (-pi, pi] from the Fourier series
  phi^2 = pi^2/3 + sum_{n>=1} 4 (-1)^n cos(n phi) / n^2.
* Long-run effective diffusion of the unwrapped heading, D / I0(kappa)^2 (Lifson-Jackson).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import integrate, linalg, special

from braitenberg_ros.model import Additive, Linear, LinearGradient, Scenario

__all__ = ["GradientTheory", "wrap_angle"]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

_N_CAP = 4096  # largest truncation of the moment hierarchy tried


def wrap_angle(a: ArrayLike) -> FloatArray:
    """Wrap angles to (-pi, pi]."""
    a = np.asarray(a, dtype=float)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


@dataclass(frozen=True)
class GradientTheory:
    """Exact heading theory for a constant gradient, linear F and additive noise.

    Parameters
    ----------
    g : float
        |grad S| in 1/m (> 0).
    psi : float
        Direction of grad S in rad.
    a1 : float
        Slope of the linear connection F = a0 - a1 s, in m/s per unit stimulus (> 0).
    sigma0 : float
        Additive sensor noise intensity (> 0), stimulus units * sqrt(s).
    wheelbase : float
        d in m.
    sensor_separation : float
        delta in m.
    """

    g: float
    psi: float
    a1: float
    sigma0: float
    wheelbase: float
    sensor_separation: float

    def __post_init__(self) -> None:
        for name in ("g", "a1", "sigma0", "wheelbase", "sensor_separation"):
            if not getattr(self, name) > 0:
                raise ValueError(f"GradientTheory: {name} must be > 0, got {getattr(self, name)!r}")

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> GradientTheory:
        """Build from a scenario with linear stimulus, linear connection and additive noise.

        Raises
        ------
        ValueError
            If the scenario is of another kind, or has zero gradient or zero noise (the
            stationary law is then degenerate).
        """
        stim, conn, noise = scenario.stimulus, scenario.connection, scenario.noise
        if not (
            isinstance(stim, LinearGradient)
            and isinstance(conn, Linear)
            and isinstance(noise, Additive)
        ):
            raise ValueError(
                "GradientTheory needs stimulus type 'linear', connection type 'linear' and "
                f"noise type 'additive'; scenario {scenario.source!r} has {scenario.types}"
            )
        if stim.magnitude == 0:
            raise ValueError("GradientTheory needs a non-zero gradient (use ConstantTheory)")
        if noise.sigma0 == 0:
            raise ValueError("GradientTheory needs noise.sigma0 > 0")
        v = scenario.vehicle
        return cls(
            stim.magnitude,
            stim.direction,
            float(conn.a1),
            float(noise.sigma0),
            v.wheelbase,
            v.sensor_separation,
        )

    # ---- coefficients -----------------------------------------------------------------
    @property
    def k(self) -> float:
        """Restoring rate k = delta a1 g / d in 1/s."""
        return self.sensor_separation * self.a1 * self.g / self.wheelbase

    @property
    def D(self) -> float:
        """Heading diffusion coefficient D = a1^2 sigma0^2 / d^2 in rad^2/s."""
        return (self.a1 * self.sigma0 / self.wheelbase) ** 2

    @property
    def kappa(self) -> float:
        """Von Mises concentration kappa = k / D = d delta g / (a1 sigma0^2) (dimensionless)."""
        return self.wheelbase * self.sensor_separation * self.g / (self.a1 * self.sigma0**2)

    @property
    def eq17_variance(self) -> float:
        """Eq. (17): sigma_thth = a1 sigma0^2 / (d delta g) in rad^2.

        The stationary point of the linearised variance equation about the up-gradient
        heading (sign of (15)-(16) corrected); equals 1/kappa.  A small-noise approximation
        of the wrapped variance, not a bound.
        """
        return self.a1 * self.sigma0**2 / (self.wheelbase * self.sensor_separation * self.g)

    @property
    def time_constant(self) -> float:
        """Variance time constant tau = d / (2 delta a1 g) = 1/(2k) in s."""
        return self.wheelbase / (2.0 * self.sensor_separation * self.a1 * self.g)

    def linearised_variance(self, t: ArrayLike, var0: float = 0.0) -> FloatArray:
        """Linearised heading variance about the up-gradient heading, eqs. (15)-(16) corrected.

        Solves sigma_thth_dot = 2 D - 2 k sigma_thth (i.e. 2 a1^2 sigma0^2/d^2 -
        2 (delta/d) a1 g sigma_thth at grad S . e = g):
        sigma_thth(t) = D/k + (var0 - D/k) exp(-2 k t); for a start at phi = 0 with zero
        variance, (D/k)(1 - exp(-2kt)) ~ 2 D t at small t.  Units rad^2.
        """
        t = np.asarray(t, dtype=float)
        s_inf = self.D / self.k
        return s_inf + (var0 - s_inf) * np.exp(-2.0 * self.k * t)

    # ---- von Mises stationary law -------------------------------------------------------
    def von_mises_pdf(self, phi: ArrayLike) -> FloatArray:
        """Stationary density of the wrapped heading theta, exp(kappa cos(theta - psi)) / (2 pi I0).

        The argument is the heading theta in rad (any branch); the density is per rad on a
        period.  Computed as exp(kappa (cos - 1)) / (2 pi i0e(kappa)) for stability.
        """
        phi = np.asarray(phi, dtype=float)
        kap = self.kappa
        return np.exp(kap * (np.cos(phi - self.psi) - 1.0)) / (2.0 * np.pi * special.i0e(kap))

    @property
    def von_mises_mean_resultant(self) -> float:
        """|E e^{i phi}| at stationarity, I1(kappa)/I0(kappa)."""
        return float(special.i1e(self.kappa) / special.i0e(self.kappa))

    @property
    def von_mises_circular_variance(self) -> float:
        """Circular variance of the stationary heading, 1 - I1(kappa)/I0(kappa)."""
        return 1.0 - self.von_mises_mean_resultant

    @property
    def von_mises_wrapped_variance(self) -> float:
        """E[phi^2] at stationarity for phi = theta - psi wrapped to (-pi, pi], in rad^2.

        phi^2 = pi^2/3 + sum 4 (-1)^n cos(n phi)/n^2 and E cos(n phi) = I_n(kappa)/I0(kappa),
        summed with ``scipy.special.ive`` until the terms are below 1e-17 (cross-checked in
        the tests against direct quadrature, :meth:`von_mises_wrapped_variance_quad`).
        """
        kap = self.kappa
        i0 = special.ive(0, kap)
        n_max = int(min(_N_CAP, 50 + 12 * math.sqrt(kap) + kap))
        n = np.arange(1, n_max + 1)
        ratio = special.ive(n, kap) / i0
        return float(np.pi**2 / 3.0 + np.sum(4.0 * (-1.0) ** n * ratio / n**2))

    def von_mises_wrapped_variance_quad(self) -> float:
        """Compute the same E[phi^2] by adaptive quadrature of phi^2 times the von Mises density."""
        kap = self.kappa
        w = lambda p: np.exp(kap * (np.cos(p) - 1.0))  # noqa: E731
        pts = [0.0] if kap > 1 else None
        num = integrate.quad(
            lambda p: p * p * w(p), -np.pi, np.pi, points=pts, epsabs=0.0, epsrel=1e-12, limit=200
        )[0]
        return float(num / (2.0 * np.pi * special.i0e(kap)))

    @property
    def effective_diffusion(self) -> float:
        """Long-run diffusion of the unwrapped heading, D / I0(kappa)^2 in rad^2/s.

        Lifson-Jackson for a periodic potential U(phi) = -k cos phi:
        D_eff = D / (<exp(U/D)> <exp(-U/D)>) = D / I0(kappa)^2 (computed with i0e).
        """
        kap = self.kappa
        return float(self.D * math.exp(-2.0 * kap) / special.i0e(kap) ** 2)

    # ---- exact transient -------------------------------------------------------------
    def hierarchy_matrix(self, n_max: int) -> FloatArray:
        """Build the (n_max+1)^2 matrix A of m_dot = A m, m = (m_0, ..., m_{n_max}).

        The hierarchy is closed with m_{n_max+1} = 0.

        Row 0 is zero (m_0 = 1); row n: A[n, n-1] = k n/2, A[n, n] = -D n^2,
        A[n, n+1] = -k n/2.
        """
        n = np.arange(n_max + 1, dtype=float)
        A = np.diag(-self.D * n**2)
        A[np.arange(1, n_max + 1), np.arange(0, n_max)] = 0.5 * self.k * n[1:]
        A[np.arange(1, n_max), np.arange(2, n_max + 1)] = -0.5 * self.k * n[1:-1]
        return A

    def _default_truncation(self, t_min: float) -> int:
        # |m_n| decays like exp(-D n^2 t) at short times and like exp(-n^2/(2 kappa)) at
        # stationarity; keep n until that is below ~1e-16 (ln 1e16 ~ 37), plus margin.
        rate = min(self.D * t_min, 0.5 / self.kappa) if t_min > 0 else 0.5 / self.kappa
        return int(min(_N_CAP, max(32, math.ceil(math.sqrt(37.0 / rate)) + 16)))

    def _solve_hierarchy(self, t: FloatArray, phi0: float, n: int) -> ComplexArray:
        A = self.hierarchy_matrix(n)
        phase = np.arange(n + 1) * phi0
        m = np.stack([np.cos(phase), np.sin(phase)], axis=1)  # real, imaginary parts
        out = np.empty((t.size, n + 1), dtype=complex)
        cache: dict[float, FloatArray] = {}
        t_prev = 0.0
        for j in np.argsort(t, kind="stable"):
            dt = float(t[j]) - t_prev
            if dt > 0:
                key = round(dt, 12)
                E = cache.get(key)
                if E is None:
                    E = linalg.expm(A * dt)
                    cache[key] = E
                m = E @ m
                m[0] = (1.0, 0.0)
                t_prev = float(t[j])
            out[j] = m[:, 0] + 1j * m[:, 1]
        return out

    def circular_moments(
        self, t: ArrayLike, phi0: float = 0.0, n_max: int | None = None, tol: float = 1e-10
    ) -> ComplexArray:
        """Exact circular moments m_n(t) = E exp(i n phi(t)), n = 0..n_max, shape (T, n_max+1).

        Solves the closed linear hierarchy (exact for the heading SDE, no closure)::

            m_n_dot = (k n / 2) (m_{n-1} - m_{n+1}) - D n^2 m_n,   m_0 = 1,
            m_n(0)  = exp(i n phi0)

        truncated at N >= n_max (m_{N+1} = 0) and propagated with ``scipy.linalg.expm``.
        N is chosen from kappa and the earliest positive time, then doubled until the
        requested moments change by less than ``tol`` (and, if all N are returned, until
        the moments beyond N are below ``tol``), at most N = 4096.  phi = theta - psi,
        so E exp(i n theta) = exp(i n psi) m_n.

        Parameters
        ----------
        t : array_like
            Times in s (>= 0, any order).
        phi0 : float
            Initial heading relative to the gradient, phi0 = theta0 - psi, rad.
        n_max : int, optional
            Highest moment returned (default: the truncation N used).
        tol : float
            Convergence tolerance of the doubling check.

        Raises
        ------
        RuntimeError
            If the doubling check does not converge below the cap.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if np.any(t < 0):
            raise ValueError("times must be >= 0")
        pos = t[t > 0]
        N = self._default_truncation(float(pos.min()) if pos.size else 0.0)
        if n_max is not None:
            N = max(N, int(n_max) + 8)
        keep = N if n_max is None else int(n_max)
        prev = self._solve_hierarchy(t, phi0, N)
        while True:
            N2 = 2 * N
            if N2 > _N_CAP:
                raise RuntimeError(f"circular moment hierarchy not converged at N = {N}")
            cur = self._solve_hierarchy(t, phi0, N2)
            err = np.max(np.abs(cur[:, : keep + 1] - prev[:, : keep + 1]))
            if n_max is None:  # all N moments are returned: the ones beyond must be negligible
                # (at t = 0 the truncation is exact: m_n(0) = exp(i n phi0) for every n)
                if pos.size:
                    err = max(err, float(np.max(np.abs(cur[t > 0, N + 1 :]))))
            if err < tol:
                return prev[:, : keep + 1] if n_max is not None else prev
            prev, N = cur, N2

    def wrapped_variance(self, t: ArrayLike, phi0: float = 0.0, tol: float = 1e-10) -> FloatArray:
        """Exact E[phi(t)^2] of the wrapped phi in (-pi, pi], rad^2, shape (T,).

        E phi^2 = pi^2/3 + sum_{n>=1} 4 (-1)^n Re m_n(t) / n^2, with m_n from
        :meth:`circular_moments` (all N moments of the converged truncation).  At t = 0 it
        is wrap(phi0)^2.  Tends to :attr:`von_mises_wrapped_variance`; ~ 2 D t at small t
        (from phi0 = 0).
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        m = self.circular_moments(t, phi0, tol=tol)
        n = np.arange(1, m.shape[1])
        out = np.pi**2 / 3.0 + (m[:, 1:].real * (4.0 * (-1.0) ** n / n**2)).sum(axis=1)
        return np.where(t == 0, float(wrap_angle(phi0)) ** 2, out)

    def mean_cos(self, t: ArrayLike, phi0: float = 0.0) -> FloatArray:
        """E cos(phi(t)) = Re m_1(t) (the ensemble's mean heading alignment with grad S)."""
        return self.circular_moments(t, phi0, n_max=1)[:, 1].real
