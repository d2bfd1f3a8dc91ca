# SPDX-License-Identifier: Apache-2.0
"""Run a closure over a scenario on the EM moment map: the theory's mean and covariance in time.

:func:`closure_moments` is the one entry point for every closure (``taylor``,
``unscented``, ``mixture``; :mod:`.closures`, :mod:`.mixture`) and either model (``sde``,
``sensor``; :mod:`.coefficients`).  It steps the moment map with the step h (the
scenario's, or one that divides the duration) from the deterministic start
(mu = initial pose, Sigma = 0) and returns a row at every step, t = 0, h, ..., T.
No Monte Carlo is involved.  Where the model's per-step noise is skewed (the sensor
model with a nonlinear F) the mixture also carries each component's third cumulant
(:mod:`.mixture`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from braitenberg_ros.model import Scenario
from braitenberg_ros.model.enums import Closure

from .closures import gaussian_step, taylor_step
from .coefficients import ClosureError, coefficients
from .mixture import BEND, K_MAX, Mixture, mixture_metric

__all__ = ["CLOSURES", "ClosureSolution", "check_step", "closure_moments"]

FloatArray = NDArray[np.float64]

#: The closures, in the order reports list them (:class:`~braitenberg_ros.model.enums.Closure`).
CLOSURES = tuple(str(c) for c in Closure)


@dataclass(frozen=True)
class ClosureSolution:
    """The moments a closure predicts.

    Attributes
    ----------
    closure : str
        ``taylor``, ``unscented`` or ``mixture``.
    model : str
        ``sde`` or ``sensor``: the model whose theory this is.
    h : float
        The moment map's step in s.
    t : (T,) array
        0, h, ..., duration, in s.
    mean : (T, 3) array
        (x [m], y [m], theta [rad]).
    cov : (T, 3, 3) array
        Covariance (m^2, m rad, rad^2).
    components : (T,) int array
        Mixture components at each time (1 for the other closures).
    saturated : bool
        The mixture wanted more than its maximum number of components.
    diverged_at : float or None
        The time (s) at which the closure's moments overflowed a float (an unstable
        closure, e.g. ``taylor`` on Fig. 4b); the rows from then on are NaN.
    """

    closure: str
    model: str
    h: float
    t: FloatArray
    mean: FloatArray
    cov: FloatArray
    components: NDArray[np.int_]
    saturated: bool = False
    diverged_at: float | None = None


def check_step(scenario: Scenario, step: float | None) -> tuple[float, int]:
    """Return the step h and the number of steps; h must be > 0 and divide the duration.

    Raises
    ------
    ClosureError
        Naming the step, the duration and what would divide it.
    """
    T = scenario.duration
    if step is None:
        return scenario.step, scenario.n_steps
    h = float(step)
    if not (math.isfinite(h) and h > 0):
        raise ClosureError(f"--step {step!r}: must be a positive number of seconds")
    n = round(T / h)
    if n < 1 or abs(n * h - T) > 1e-9 * T:
        raise ClosureError(
            f"--step {h:g}: does not divide the duration {T:g} s of scenario "
            f"{scenario.source!r} (T / h = {T / h:.6g}, not an integer)"
        )
    return T / n, int(n)


def closure_moments(
    scenario: Scenario,
    model: str,
    closure: str,
    step: float | None = None,
    *,
    bend: float = BEND,
    k_max: int = K_MAX,
    tau: float | None = None,
    skew: bool = True,
) -> ClosureSolution:
    """Propagate the moments of ``model`` for ``scenario`` with ``closure``.

    Parameters
    ----------
    scenario : Scenario
        Any scenario; the start is deterministic (Sigma(0) = 0).
    model : {"sde", "sensor"}
        Whose theory: eq. (6) corrected, or the sensor model the ROS loop computes.
    closure : {"taylor", "unscented", "mixture"}
        How the expectations of the moment map are taken (:mod:`.closures`).
    step : float, optional
        h in s (default the scenario's); must divide the duration.
    bend, k_max, tau :
        The mixture's split trigger (accumulated bending, :mod:`.mixture`), maximum
        components and (for comparison only) closures.md's fixed threshold instead.
    skew : bool
        The mixture carries each component's third cumulant where the per-step noise is
        skewed (default; :mod:`.mixture`); False: Gaussian components whatever the noise
        (for comparison).

    Returns
    -------
    ClosureSolution
        If the moments overflow (the closure itself is unstable), the rows from that step
        on are NaN and ``diverged_at`` says when: a finding about the closure, not an error.

    Raises
    ------
    ClosureError
        An unknown closure or model, a step that does not divide the duration, or a
        scenario the closure cannot handle.
    """
    if closure not in CLOSURES:
        raise ClosureError(f"closure {closure!r}: must be one of {', '.join(CLOSURES)}")
    h, n = check_step(scenario, step)
    coef = coefficients(scenario.model, model, h, start=np.asarray(scenario.initial_pose))
    mean = np.empty((n + 1, 3))
    cov = np.empty((n + 1, 3, 3))
    comps = np.ones(n + 1, dtype=int)
    mu = np.asarray(scenario.initial_pose, dtype=float)
    S = np.zeros((3, 3))
    mean[0], cov[0] = mu, S
    mix = None
    diverged = None
    if closure == Closure.MIXTURE:
        metric = mixture_metric(scenario) if tau is not None else np.ones(3)
        mix = Mixture.start(mu, S, metric, bend, k_max, skew=skew and coef.skewness is not None)
        mix.tau = tau
    with np.errstate(over="raise", invalid="raise"):
        try:
            for k in range(n):
                if mix is not None:
                    mix.step(coef)
                    mu, S = mix.moments()
                    comps[k + 1] = len(mix.w)
                elif closure == Closure.TAYLOR:
                    mu, S = taylor_step(coef, mu, S)
                else:
                    m, c = gaussian_step(coef, mu[None], S[None])
                    mu, S = m[0], c[0]
                if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(S))):
                    raise FloatingPointError("non-finite moments")
                mean[k + 1], cov[k + 1] = mu, S
        except (FloatingPointError, np.linalg.LinAlgError):
            diverged = (k + 1) * h
            mean[k + 1 :], cov[k + 1 :] = np.nan, np.nan
            comps[k + 1 :] = comps[k]
    t = np.arange(n + 1, dtype=np.float64) * h
    return ClosureSolution(
        closure, model, h, t, mean, cov, comps, bool(mix is not None and mix.saturated), diverged
    )
