# SPDX-License-Identifier: Apache-2.0
"""Layer 2, the engines: vectorised Euler--Maruyama ensembles and the noiseless path."""

from .deterministic import noiseless_trajectory
from .ensemble import BACKENDS, MODELS, EnsembleResult, draw_noise, simulate_ensemble, time_grid
from .stats import EnsembleStats

__all__ = [
    "BACKENDS",
    "MODELS",
    "EnsembleResult",
    "EnsembleStats",
    "draw_noise",
    "noiseless_trajectory",
    "simulate_ensemble",
    "time_grid",
]
