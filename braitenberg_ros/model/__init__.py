# SPDX-License-Identifier: Apache-2.0
"""Layer 1, the model: stimuli, connections, noise laws, geometry, scenarios, one step.

numpy/scipy only; nothing here imports rclpy.  The names below are imported on first use
(PEP 562), so that a light module (``model.enums``, ``model.contract``) or a command's
``--help`` does not pay for scipy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .lazy import lazy_names

if TYPE_CHECKING:  # pragma: no cover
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

#: Exported name -> the submodule defining it.
_SOURCES = {
    "Additive": ".noise",
    "Backend": ".enums",
    "Connection": ".connection",
    "Constant": ".stimulus",
    "DEFAULT_NODE": ".scenario",
    "Exponential": ".connection",
    "Gaussian": ".stimulus",
    "Linear": ".connection",
    "LinearGradient": ".stimulus",
    "Mode": ".enums",
    "Model": ".value",
    "ModelKind": ".enums",
    "NoiseLaw": ".noise",
    "Param": ".scenario",
    "Scenario": ".scenario",
    "ScenarioError": ".scenario",
    "SpeedCheck": ".limits",
    "Stimulus": ".stimulus",
    "Sum": ".stimulus",
    "Vanishing": ".noise",
    "Vehicle": ".vehicle",
    "check_speed_limits": ".limits",
    "integrate_pose": ".dynamics",
    "load_scenario": ".scenario",
    "load_untrusted": ".yaml_io",
    "sde_coefficients": ".dynamics",
    "sde_drift": ".dynamics",
    "sde_step": ".dynamics",
    "seed_sequence": ".rng",
    "sensor_drift": ".dynamics",
    "sensor_readings": ".dynamics",
    "sensor_step": ".dynamics",
    "speed_check": ".limits",
    "stream": ".rng",
    "wheel_twist": ".dynamics",
}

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


__getattr__, __dir__ = lazy_names(__name__, _SOURCES, __all__)
