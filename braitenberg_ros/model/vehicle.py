# SPDX-License-Identifier: Apache-2.0
"""Differential-drive geometry of Braitenberg vehicle 3a (REP-103: x forward, y left).

Conventions (model-notes): heading e = (cos th, sin th), left normal
e_p = (-sin th, cos th); right sensor at x - (delta/2) e_p, left sensor at
x + (delta/2) e_p; v = (v_r + v_l)/2, omega = (v_r - v_l)/d (omega > 0 turns left).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Vehicle"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Vehicle:
    """Wheelbase d and sensor separation delta, both in metres (> 0)."""

    wheelbase: float
    sensor_separation: float

    def sensor_positions(
        self, x: ArrayLike, y: ArrayLike, theta: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Sensor positions (x_r, y_r, x_l, y_l) in m for the pose (x, y, theta).

        x_r = x - (delta/2) e_p and x_l = x + (delta/2) e_p with e_p = (-sin th, cos th).
        """
        half = 0.5 * self.sensor_separation
        ox = -half * np.sin(theta)  # (delta/2) e_p, x component
        oy = half * np.cos(theta)
        xa, ya = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        return xa - ox, ya - oy, xa + ox, ya + oy

    def twist(self, v_r: ArrayLike, v_l: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Body twist from wheel speeds: v = (v_r + v_l)/2 [m/s], omega = (v_r - v_l)/d [rad/s]."""
        v_r = np.asarray(v_r, dtype=float)
        v_l = np.asarray(v_l, dtype=float)
        return 0.5 * (v_r + v_l), (v_r - v_l) / self.wheelbase
