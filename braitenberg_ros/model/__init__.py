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
from .enums import Backend, Mode, ModelKind
from .limits import SpeedCheck, check_speed_limits, speed_check
from .noise import Additive, NoiseLaw, Vanishing
from .rng import seed_sequence, stream
from .scenario import DEFAULT_NODE, Param, Scenario, ScenarioError, load_scenario
from .stimulus import Constant, Gaussian, LinearGradient, Stimulus, Sum
from .value import Model
from .vehicle import Vehicle
from .yaml_io import load_untrusted

__all__ = [
    "DEFAULT_NODE",
    "Additive",
    "Backend",
    "Connection",
    "Constant",
    "Exponential",
    "Gaussian",
    "Linear",
    "LinearGradient",
    "Mode",
    "Model",
    "ModelKind",
    "NoiseLaw",
    "Param",
    "Scenario",
    "ScenarioError",
    "SpeedCheck",
    "Stimulus",
    "Sum",
    "Vanishing",
    "Vehicle",
    "check_speed_limits",
    "integrate_pose",
    "load_scenario",
    "load_untrusted",
    "sde_coefficients",
    "sde_drift",
    "sde_step",
    "seed_sequence",
    "sensor_drift",
    "sensor_readings",
    "sensor_step",
    "speed_check",
    "stream",
    "wheel_twist",
]
