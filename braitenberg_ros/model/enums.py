# SPDX-License-Identifier: Apache-2.0
"""Names of the choices the package offers: model kind, engine backend, simulator mode, closure.

They are :class:`enum.StrEnum`, so a member equals its string (``ModelKind.SDE == "sde"``),
formats as it (CLI choices, JSON output, log lines) and can be built from it
(``ModelKind("sensor")``).
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["Backend", "Closure", "Mode", "ModelKind"]


class ModelKind(StrEnum):
    """Which stochastic model a path follows (model-notes, "Discretisation").

    ``SDE``: Euler--Maruyama of eq. (6), corrected; ``SENSOR``: raw noisy readings at the
    true sensor positions through F, the twist held for the step (what the ROS loop computes).
    """

    SDE = "sde"
    SENSOR = "sensor"


class Backend(StrEnum):
    """Implementation of the batch engine: fused numba kernels or the numpy reference."""

    NUMBA = "numba"
    NUMPY = "numpy"


class Mode(StrEnum):
    """Simulator pacing: ``LOCKSTEP`` waits for the answering command; ``REALTIME`` a 1/h timer."""

    LOCKSTEP = "lockstep"
    REALTIME = "realtime"


class Closure(StrEnum):
    """Moment closure of the theory (closures.md), in the order reports list them.

    ``TAYLOR``: the corrected (13)--(14); ``UNSCENTED``: 6-point cubature; ``MIXTURE``: a
    Gaussian sum with adaptive splitting.
    """

    TAYLOR = "taylor"
    UNSCENTED = "unscented"
    MIXTURE = "mixture"
