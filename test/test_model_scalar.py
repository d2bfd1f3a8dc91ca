# SPDX-License-Identifier: Apache-2.0
"""ScalarModel (the nodes' per-step model on floats) equals the array functions to the bit.

Every stimulus, noise law and connection type, in every combination, at seeded random
poses and normals (and at the edges: the vanishing noise's s_zero, a pose on the source),
against :func:`sensor_readings`, :func:`wheel_twist` and :func:`integrate_pose` on the
same values: the ROS loop's readings, commands and poses must be the batch model's, bit
for bit, whichever path computes them.  A type without ``*_scalar`` methods falls back
to its array method.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pytest
from numpy.typing import ArrayLike

from braitenberg_ros.model.connection import Exponential, Linear
from braitenberg_ros.model.dynamics import (
    ScalarModel,
    integrate_pose,
    sensor_readings,
    wheel_twist,
)
from braitenberg_ros.model.noise import Additive, Vanishing
from braitenberg_ros.model.stimulus import Constant, Gaussian, LinearGradient, Sum
from braitenberg_ros.model.value import Model
from braitenberg_ros.model.vehicle import Vehicle


@dataclass(frozen=True)
class ArrayOnlyGaussian:
    """A stimulus with no ``value_scalar``: ScalarModel must use ``value``."""

    inner: Gaussian

    def value(self, x: ArrayLike, y: ArrayLike) -> np.ndarray:
        return self.inner.value(x, y)


STIMULI = [
    Constant(0.7),
    LinearGradient(slope=(0.3, -0.1), offset=0.2),
    Gaussian(1.0, (0.5, -0.2), 2.0),
    Sum((Gaussian(1.0, (0.0, 0.0), 2.0), Gaussian(0.5, (3.0, 1.0), 0.7))),
    ArrayOnlyGaussian(Gaussian(2.0, (1.0, 1.0), 1.5)),
]
NOISES = [Additive(0.1), Vanishing(0.3, 1.0)]
CONNECTIONS = [Linear(1.0, 1.0), Exponential(1.2, 0.8)]


def _same(a: float, b: object) -> bool:
    return np.float64(a).tobytes() == np.float64(b).tobytes()


@pytest.mark.parametrize(
    ("stimulus", "noise", "connection"), list(itertools.product(STIMULI, NOISES, CONNECTIONS))
)
def test_scalar_model_is_bit_exact(stimulus, noise, connection) -> None:
    model = Model(stimulus, connection, noise, Vehicle(0.5, 0.3))
    h = 0.01
    fast = ScalarModel(model, h)
    rng = np.random.default_rng(20261225)
    poses = list(rng.uniform(-4.0, 4.0, (200, 3)))
    poses += [np.array([0.5, -0.2, 0.0]), np.array([1.0, 1.0, 7.0])]  # on a source
    for x, y, th in poses:
        xi = rng.standard_normal(2)
        (sr, sl), (vr, vl) = sensor_readings(model, h, (x, y, th), xi)
        got = fast.readings(float(x), float(y), float(th), *xi.tolist())
        assert all(isinstance(g, float) for g in got)
        assert all(map(_same, got, (sr, sl, vr, vl))), (got, (sr, sl, vr, vl))
        v, w = wheel_twist(model, (np.float64(sr), np.float64(sl)))
        gv, gw = fast.twist(got[0], got[1])
        assert _same(gv, v) and _same(gw, w)
        new = integrate_pose(h, (x, y, th), v, w)
        assert all(map(_same, fast.pose(float(x), float(y), float(th), gv, gw), new))


def test_vanishing_noise_edges() -> None:
    law = Vanishing(0.3, 1.0)
    for s in (1.0, 1.0 - 1e-16, 1.0 + 1e-16, 2.0, -3.0, 0.0, float("nan"), float("inf")):
        assert np.float64(law.sigma_scalar(s)).tobytes() == np.float64(law.sigma(s)).tobytes()
