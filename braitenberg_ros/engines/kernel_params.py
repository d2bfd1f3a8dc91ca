# SPDX-License-Identifier: Apache-2.0
"""Translate model objects into the flat type codes and float arrays the numba kernels take.

Supported are the stimuli :class:`~braitenberg_ros.model.stimulus.Constant`,
``LinearGradient``, ``Gaussian`` and ``Sum`` of these, the connections ``Linear`` and
``Exponential`` and the noise laws ``Additive`` and ``Vanishing``; anything else is a
``TypeError`` (the engine then falls back to the numpy backend).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..model.connection import Exponential, Linear
from ..model.noise import Additive, Vanishing
from ..model.stimulus import Constant, Gaussian, LinearGradient, Stimulus, Sum
from ..model.value import Model

__all__ = ["MODEL_CODES", "KernelParams", "kernel_params"]

# type codes
STIM_CONSTANT, STIM_LINEAR, STIM_GAUSSIAN = 0, 1, 2
CONN_LINEAR, CONN_EXPONENTIAL = 0, 1
NOISE_ADDITIVE, NOISE_VANISHING = 0, 1
MODEL_CODES = {"sde": 0, "sensor": 1}


@dataclass(frozen=True)
class KernelParams:
    """A scenario's model as plain numbers for the kernels.

    Attributes
    ----------
    stim_kind : int64 array (P,)
        Type code of each stimulus part (0 constant, 1 linear, 2 Gaussian); S = sum of parts.
    stim_par : float64 array (P, 4)
        Constant: (level, -, -, -); linear: (g_x [1/m], g_y [1/m], offset, -);
        Gaussian: (A, c_x [m], c_y [m], L [m]).
    conn_kind : int
        0 linear F = a0 - a1 s; 1 exponential F = a0 exp(-s / scale).
    conn_par : float64 array (2,)
        (a0 [m/s], a1 [m/s per stimulus]) or (a0 [m/s], scale).
    noise_kind : int
        0 additive sigma = sigma0; 1 vanishing sigma = sigma0 max(0, 1 - s / s_zero).
    noise_par : float64 array (2,)
        (sigma0, -) or (sigma0, s_zero); sigma in stimulus * sqrt(s).
    wheelbase, sensor_separation : float
        d and delta in m.
    """

    stim_kind: NDArray[np.int64]
    stim_par: NDArray[np.float64]
    conn_kind: int
    conn_par: NDArray[np.float64]
    noise_kind: int
    noise_par: NDArray[np.float64]
    wheelbase: float
    sensor_separation: float


def _stim_parts(stim: Stimulus) -> list[tuple[int, tuple[float, float, float, float]]]:
    if isinstance(stim, Sum):
        out: list[tuple[int, tuple[float, float, float, float]]] = []
        for p in stim.parts:
            out += _stim_parts(p)
        return out
    if isinstance(stim, Constant):
        return [(STIM_CONSTANT, (float(stim.level), 0.0, 0.0, 0.0))]
    if isinstance(stim, LinearGradient):
        gx, gy = stim.slope
        return [(STIM_LINEAR, (float(gx), float(gy), float(stim.offset), 0.0))]
    if isinstance(stim, Gaussian):
        cx, cy = stim.center
        return [(STIM_GAUSSIAN, (float(stim.amplitude), float(cx), float(cy), float(stim.length)))]
    raise TypeError(
        f"stimulus {stim!r}: the numba kernels support Constant, LinearGradient, "
        "Gaussian and Sum of these"
    )


def kernel_params(model: Model) -> KernelParams:
    """Translate a :class:`~braitenberg_ros.model.value.Model` to :class:`KernelParams`.

    ``TypeError`` for unsupported types.

    A nested ``Sum`` is flattened (the kernels add the parts left to right, as ``Sum`` does).
    An empty ``Sum`` is S = 0, represented as one constant part of level 0.
    """
    stimulus, connection, noise, vehicle = (
        model.stimulus,
        model.connection,
        model.noise,
        model.vehicle,
    )
    parts = _stim_parts(stimulus) or [(STIM_CONSTANT, (0.0, 0.0, 0.0, 0.0))]
    kind = np.array([k for k, _ in parts], dtype=np.int64)
    par = np.array([p for _, p in parts], dtype=np.float64).reshape(len(parts), 4)
    if isinstance(connection, Linear):
        ck, cp = CONN_LINEAR, (connection.a0, connection.a1)
    elif isinstance(connection, Exponential):
        ck, cp = CONN_EXPONENTIAL, (connection.a0, connection.scale)
    else:
        raise TypeError(
            f"connection {connection!r}: the numba kernels support Linear and Exponential"
        )
    if isinstance(noise, Additive):
        nk, npar = NOISE_ADDITIVE, (noise.sigma0, 0.0)
    elif isinstance(noise, Vanishing):
        nk, npar = NOISE_VANISHING, (noise.sigma0, noise.s_zero)
    else:
        raise TypeError(f"noise {noise!r}: the numba kernels support Additive and Vanishing")
    return KernelParams(
        kind,
        par,
        ck,
        np.array(cp, dtype=np.float64),
        nk,
        np.array(npar, dtype=np.float64),
        float(vehicle.wheelbase),
        float(vehicle.sensor_separation),
    )
