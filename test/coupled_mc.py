# SPDX-License-Identifier: Apache-2.0
"""Coupled Monte Carlo for the theory tests: the same paths at step h and at step 2h.

The engine runs both ensembles (``simulate_ensemble`` with injected noise): path i at
step h uses the normals of ``stream(seed, i)`` (the randomness contract), and at 2h the
same Brownian increments, xi'_k = (xi_{2k} + xi_{2k+1}) / sqrt(2).  The difference of an
estimate between the two runs measures the Euler step bias, which the tests add to
their error budget.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from braitenberg_ros.engines import draw_noise, simulate_ensemble
from braitenberg_ros.model import ModelKind, Scenario

__all__ = ["coupled_samples"]


def coupled_samples(
    sc: Scenario,
    n: int,
    seed: int,
    t_rec: Sequence[float],
    model: ModelKind = ModelKind.SDE,
    chunk: int = 4000,
) -> tuple[dict[float, np.ndarray], dict[float, np.ndarray]]:
    """Simulate coupled runs; return samples (3, n) of (x, y, theta) at the times ``t_rec``.

    Times in s.  Returns ``(at_h, at_2h)``: dicts time -> samples, of the paths at the
    scenario's step h and of the same paths (same Brownian increments) at 2h.  Every time
    must be an even number of steps h.  Paths are simulated ``chunk`` at a time (the
    injected noise of a chunk is 16 * chunk * n_steps bytes).
    """
    h = sc.step
    steps = {float(t): round(t / h) for t in t_rec}
    if any(k < 1 or k % 2 for k in steps.values()):
        raise ValueError(f"t_rec = {list(t_rec)}: every time must be an even number >= 2 of steps")
    m = max(steps.values())
    ra = math.gcd(*steps.values())
    rb = math.gcd(*(k // 2 for k in steps.values()))
    sc_a = sc.replace(duration=m * h)
    sc_b = sc.replace(step=2 * h, duration=m * h)
    out_a = {t: np.empty((3, n)) for t in steps}
    out_b = {t: np.empty((3, n)) for t in steps}
    for a in range(0, n, chunk):
        b = min(a + chunk, n)
        xi = draw_noise(seed, a, b, m)
        z = (xi[0::2] + xi[1::2]) / math.sqrt(2.0)
        res_a = simulate_ensemble(
            sc_a, b - a, model, seed, noise=xi, keep_paths=b - a, record_every=ra
        )
        res_b = simulate_ensemble(
            sc_b, b - a, model, seed, noise=z, keep_paths=b - a, record_every=rb
        )
        for t, k in steps.items():
            out_a[t][:, a:b] = res_a.paths[:, k // ra].T
            out_b[t][:, a:b] = res_b.paths[:, k // 2 // rb].T
    return out_a, out_b
