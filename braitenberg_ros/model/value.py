# SPDX-License-Identifier: Apache-2.0
"""The Model value: the four parts of vehicle 3a that the dynamics need, frozen together.

A :class:`Model` is what :attr:`Scenario.model <braitenberg_ros.model.scenario.Scenario.model>`
hands out and what every step, drift and theory function takes first.  The scenario keeps
the rest (initial pose, step h, duration, seed, runtime keys).
"""

from __future__ import annotations

from dataclasses import dataclass

from .connection import Connection
from .noise import NoiseLaw
from .stimulus import Stimulus
from .vehicle import Vehicle

__all__ = ["Model"]


@dataclass(frozen=True)
class Model:
    """Stimulus S(x, y), connection F(s) [m/s], noise law sigma(s), vehicle geometry.

    Attributes
    ----------
    stimulus : Stimulus
        The field S (dimensionless), gradient in 1/m, Hessian in 1/m^2.
    connection : Connection
        F: reading -> wheel speed in m/s (decreasing for vehicle 3a).
    noise : NoiseLaw
        sigma(s) in stimulus units * sqrt(s).
    vehicle : Vehicle
        Wheelbase d and sensor separation delta in m.
    """

    stimulus: Stimulus
    connection: Connection
    noise: NoiseLaw
    vehicle: Vehicle
