# SPDX-License-Identifier: Apache-2.0
"""Layer 1, the model: stimuli, connections, noise laws, geometry, scenarios, one step.

numpy/scipy only; nothing here imports rclpy.
"""

from .connection import Connection, Exponential, Linear
from .dynamics import (
    integrate_pose,
    sde_coefficients,
    sde_drift,
    sde_step,
    sensor_drift,
    sensor_readings,
    sensor_step,
    wheel_twist,
)
from .noise import Additive, NoiseLaw, Vanishing
from .rng import seed_sequence, stream
from .scenario import Param, Scenario, ScenarioError, load_scenario
from .stimulus import Constant, Gaussian, LinearGradient, Stimulus, Sum
from .vehicle import Vehicle

__all__ = [
    "Additive",
    "Connection",
    "Constant",
    "Exponential",
    "Gaussian",
    "Linear",
    "LinearGradient",
    "NoiseLaw",
    "Param",
    "Scenario",
    "ScenarioError",
    "Stimulus",
    "Sum",
    "Vanishing",
    "Vehicle",
    "integrate_pose",
    "load_scenario",
    "sde_coefficients",
    "sde_drift",
    "sde_step",
    "seed_sequence",
    "sensor_drift",
    "sensor_readings",
    "sensor_step",
    "stream",
    "wheel_twist",
]
