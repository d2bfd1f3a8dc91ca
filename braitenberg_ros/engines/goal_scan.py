# SPDX-License-Identifier: Apache-2.0
"""Per-path outcomes measured inside the kernel, at each grid time, as the paths are stepped.

A sweep's outcomes (:class:`~braitenberg_ros.engines.blocks.Outcomes`) are per-path
functions of the grid states: the first grid row at which |(x, y) - c| <= r (first
passage into the success disc of radius r [m] around the source c [m]) and, for a
constant gradient, the sum over the late grid rows of phi^2 [rad^2], phi = theta - psi
wrapped to [-pi, pi).  Measured here they need O(paths) memory instead of each path's
trajectory (paths x T x 3 doubles), and no second pass over it.  The comparisons and the
wrap are the same arithmetic as the trajectory-based scan of :mod:`.blocks` (same
first-passage rows, bit for bit; tested).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .fastmath import HAVE_NUMBA

__all__ = ["goal_vector", "scan_goal"]


def goal_vector(
    center: tuple[float, float] | None,
    radius: float,
    psi: float | None,
) -> NDArray[np.float64]:
    """(c_x [m], c_y [m], r^2 [m^2], psi [rad]) as the kernel reads them (NaN: unused)."""
    cx, cy = center if center is not None else (math.nan, math.nan)
    return np.array([cx, cy, float(radius) ** 2, math.nan if psi is None else psi])


def scan_goal(row, x, y, th, goal, hit, late, phi2):  # type: ignore[no-untyped-def]
    """Update the per-path outcomes with the states (x, y, th) of grid row ``row``.

    ``hit[j]`` (int64, -1 until then) becomes ``row`` the first time path j is within
    the disc (dx^2 + dy^2 <= r^2); ``phi2[j] += phi^2`` on the rows where ``late`` is
    true.  An empty ``hit`` or ``phi2`` skips that outcome.
    """
    n = x.shape[0]
    if hit.shape[0]:
        cx, cy, r2 = goal[0], goal[1], goal[2]
        for j in range(n):
            if hit[j] < 0:
                dx = x[j] - cx
                dy = y[j] - cy
                if dx * dx + dy * dy <= r2:
                    hit[j] = row
    if phi2.shape[0] and late[row]:
        psi = goal[3]
        two_pi = 2.0 * math.pi
        for j in range(n):
            p = (th[j] - psi + math.pi) % two_pi - math.pi  # np.remainder's sign rule
            phi2[j] += p * p


if HAVE_NUMBA:
    import numba as _nb

    scan_goal = _nb.njit(
        cache=True,
        nogil=True,
        fastmath=False,  # type: ignore[assignment]
        error_model="numpy",
    )(scan_goal)
