# SPDX-License-Identifier: Apache-2.0
"""The noiseless trajectory, integrated with ``scipy.integrate.solve_ivp`` (RK45, adaptive)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from ..model.dynamics import sde_drift, sensor_drift
from ..model.enums import ModelKind
from ..model.scenario import Scenario

__all__ = ["noiseless_trajectory"]


def noiseless_trajectory(
    scenario: Scenario,
    model: str = "sde",
    t_eval: NDArray[np.float64] | None = None,
    *,
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Noiseless (sigma = 0) trajectory of vehicle 3a.

    ``model="sde"`` integrates the drift of eq. (6): x' = F(S) e, th' = -(delta/d) F'(S) q
    (S, q at the midpoint); ``model="sensor"`` integrates the noiseless sensor model:
    v = (F(S_r) + F(S_l))/2, th' = (F(S_r) - F(S_l))/d with S at the true sensor
    positions.  The two differ at O(delta^2).

    Parameters
    ----------
    scenario : Scenario
    model : {"sde", "sensor"}
    t_eval : array, optional
        Output times in s; default the scenario's step grid 0, h, ..., T.
    rtol, atol : float
        solve_ivp tolerances.

    Returns
    -------
    t : ndarray (T,)
    states : ndarray (T, 3)
        (x [m], y [m], theta [rad]).
    """
    drifts = {ModelKind.SDE: sde_drift, ModelKind.SENSOR: sensor_drift}
    drift = drifts.get(model)  # type: ignore[call-overload]
    if drift is None:
        raise ValueError(f"model = {model!r}: must be 'sde' or 'sensor'")
    mdl = scenario.model
    if t_eval is None:
        t_eval = np.arange(scenario.n_steps + 1, dtype=np.float64) * scenario.step
    t_eval = np.asarray(t_eval, dtype=np.float64)
    sol = solve_ivp(
        lambda _t, s: drift(mdl, s),
        (0.0, float(t_eval[-1])),
        np.array(scenario.initial_pose, dtype=float),
        method="RK45",
        t_eval=t_eval,
        rtol=rtol,
        atol=atol,
    )
    if not sol.success:
        raise RuntimeError(f"noiseless trajectory failed: {sol.message}")
    return sol.t, sol.y.T
