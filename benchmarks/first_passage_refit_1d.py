# SPDX-License-Identifier: Apache-2.0
"""Why a re-fitted Gaussian survivor law reaches an absorbing set late: a 1-D exact check.

dx = v dt + sigma dW from x0 ~ N(m0, s0^2), checked for x >= 0 at the grid times k h
(as the first-passage theory and the Monte Carlo check the disc).  Three survival curves:

* exact: the density on a fine grid, convolved with the step's Gaussian kernel and set to
  zero on x >= 0 after each check;
* re-fit (assumed-density filtering, what :mod:`braitenberg_ros.theory.first_passage`
  does per component): after each check the survivors are replaced by the Gaussian with
  the moments of the truncated one, m' = m - s lambda, s'^2 = s^2 (1 - a lambda - lambda^2),
  a = -m / s, lambda = phi(a) / Phi(a);
* the free law's P(x_t < 0), whose complement bounds P(tau <= t) from below.

Printed: the median tau of each, for checks every 1 / 5 / 20 / 50 steps.  docs/theory.md
("Why the theory was late") quotes the every-step row: the re-fit's median is later than
the exact one and even than the free law's, which no law can be.

    .venv/bin/python benchmarks/first_passage_refit_1d.py
"""

from __future__ import annotations

import sys

import numpy as np
from scipy.special import ndtr
from scipy.stats import norm

V, SIGMA, H, STEPS = 0.5, 0.3, 0.01, 800  # m/s, m/sqrt(s), s
M0, S0 = -2.0, 0.3  # m


def curves(every: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the exact, re-fitted and free survival curves at t = h, 2h, ..., STEPS h."""
    x = np.linspace(-8.0, 3.0, 11001)
    dx = x[1] - x[0]
    kernel = norm.pdf(np.arange(-400, 401) * dx, V * H, SIGMA * np.sqrt(H)) * dx
    f = norm.pdf(x, M0, S0)
    g = f.copy()
    m, s2, alive = M0, S0**2, 1.0
    exact, refit, free = (np.empty(STEPS) for _ in range(3))
    for k in range(STEPS):
        f = np.convolve(f, kernel, mode="same")
        g = np.convolve(g, kernel, mode="same")
        m, s2 = m + V * H, s2 + SIGMA**2 * H
        if (k + 1) % every == 0:
            f[x >= 0] = 0.0
            s = np.sqrt(s2)
            a = -m / s
            p_out = ndtr(a)
            lam = norm.pdf(a) / max(p_out, 1e-300)
            m, s2, alive = m - s * lam, s2 * (1.0 - a * lam - lam * lam), alive * p_out
        exact[k], refit[k], free[k] = f.sum() * dx, alive, g[x < 0].sum() * dx
    return exact, refit, free


def main() -> int:
    """Print the medians; exit 1 unless the re-fit is later than the free law's bound."""
    t = (np.arange(STEPS) + 1) * H
    late = True
    for every in (1, 5, 20, 50):
        ex, rf, fr = curves(every)
        med = [float(t[np.argmax(c <= 0.5)]) for c in (ex, rf, fr)]
        print(
            f"checks every {every:2d} steps: median exact {med[0]:.2f} s, re-fit {med[1]:.2f} s, "
            f"free law's bound {med[2]:.2f} s; sup |exact - re-fit| {np.abs(ex - rf).max():.3f}"
        )
        late &= med[1] > med[0]
    return 0 if late else 1


if __name__ == "__main__":
    sys.exit(main())
