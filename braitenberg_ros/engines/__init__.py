# SPDX-License-Identifier: Apache-2.0
"""Layer 2, the engines: vectorised Euler--Maruyama ensembles and the noiseless path.

The names below are imported on first use (PEP 562), so that a light submodule
(``engines.budget``, which ``braitenberg theory --step`` uses) does not pay for numba
and scipy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..model.lazy import lazy_names

if TYPE_CHECKING:  # pragma: no cover
    from .deterministic import noiseless_trajectory
    from .ensemble import (
        BACKENDS,
        MODELS,
        EnsembleResult,
        draw_noise,
        simulate_ensemble,
        time_grid,
    )
    from .stats import EnsembleStats

#: Exported name -> the submodule defining it.
_SOURCES = {
    "BACKENDS": ".ensemble",
    "MODELS": ".ensemble",
    "EnsembleResult": ".ensemble",
    "EnsembleStats": ".stats",
    "draw_noise": ".ensemble",
    "noiseless_trajectory": ".deterministic",
    "simulate_ensemble": ".ensemble",
    "time_grid": ".ensemble",
}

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


__getattr__, __dir__ = lazy_names(__name__, _SOURCES, __all__)
