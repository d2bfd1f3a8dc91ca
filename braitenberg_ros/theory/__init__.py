# SPDX-License-Identifier: Apache-2.0
"""Layer 3, theory: moment equations (corrected) and exact results for the SDE model.

* :func:`moment_equations` -- eqs. (9), (13), (14) corrected (the 1/2 in the trace term),
  mu and the full 3x3 Sigma integrated jointly, for any scenario.
* :class:`GradientTheory` -- constant gradient, linear F, additive noise (Section III-B):
  eq. (17), its time constant, the corrected sign of (15)-(16), the exact von Mises
  stationary law, the exact transient of the circular moments and of the wrapped
  variance, the Lifson-Jackson effective diffusion.
* :class:`ConstantTheory` -- constant stimulus: Var theta = 2 F'^2 sigma^2 t / d^2 and the
  exact mean (and covariance) of the pose.
* :func:`scalar_results` -- the scalar exact results of a scenario (for summary.json).

* :func:`closure_moments` -- the moments of either model (``sde``, ``sensor``; the sensor
  model's drift and diffusion in :mod:`.coefficients`) propagated on the Euler--Maruyama
  moment map by a closure: ``taylor`` (the corrected (13)-(14) on the map),
  ``unscented`` (6-point cubature), ``mixture`` (a Gaussian sum with an adaptive split
  trigger, :mod:`.mixture`).
* :func:`first_passage` -- P(tau_R <= t) of reaching the goal disc |p - c| < R, from the
  Gaussian sum with the disc absorbing (:mod:`.first_passage`).

:func:`moment_equations`, :class:`GradientTheory` and :class:`ConstantTheory` describe the
*SDE model* (eq. 6 corrected); for linear F, additive noise and a linear stimulus it
coincides with the sensor model.  Imports only numpy, scipy and
:mod:`braitenberg_ros.model`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..model.lazy import lazy_names

# Imported now: light (numpy), and two of their functions share their module's name, which
# an import of the submodule would otherwise rebind here to the module.
from .coefficients import MODELS, ClosureError, coefficients
from .first_passage import FirstPassage, first_passage, goal_disc, has_source
from .propagate import CLOSURES, ClosureSolution, check_step, closure_moments

if TYPE_CHECKING:  # pragma: no cover
    from braitenberg_ros.model import Scenario

    from .constant import ConstantTheory
    from .gradient import GradientTheory, wrap_angle
    from .moments import (
        MomentSolution,
        drift_hessian,
        drift_jacobian,
        moment_equations,
        moment_rhs,
        noise_matrix,
    )

#: Exported name -> the submodule defining it: imported on first use (PEP 562), so that
#: ``braitenberg theory`` pays for neither scipy's ODE solvers nor its Bessel functions.
_SOURCES = {
    "ConstantTheory": ".constant",
    "GradientTheory": ".gradient",
    "MomentSolution": ".moments",
    "drift_hessian": ".moments",
    "drift_jacobian": ".moments",
    "moment_equations": ".moments",
    "moment_rhs": ".moments",
    "noise_matrix": ".moments",
    "wrap_angle": ".gradient",
}

__all__ = [
    "CLOSURES",
    "MODELS",
    "ClosureError",
    "ClosureSolution",
    "ConstantTheory",
    "FirstPassage",
    "GradientTheory",
    "MomentSolution",
    "check_step",
    "closure_moments",
    "coefficients",
    "drift_hessian",
    "drift_jacobian",
    "first_passage",
    "goal_disc",
    "has_source",
    "moment_equations",
    "moment_rhs",
    "noise_matrix",
    "scalar_results",
    "wrap_angle",
]


def scalar_results(scenario: Scenario) -> dict[str, float]:
    """Return the scalar exact results that exist for a scenario (SDE model), for summary.json.

    Constant gradient (stimulus 'linear' with g > 0), linear connection, additive noise
    with sigma0 > 0:

    - ``eq17_heading_variance``: a1 sigma0^2 / (d delta g) [rad^2] (eq. 17, small-noise
      approximation);
    - ``von_mises_kappa``: d delta g / (a1 sigma0^2);
    - ``von_mises_wrapped_variance``: exact stationary E[phi^2], phi in (-pi, pi] [rad^2];
    - ``von_mises_circular_variance``: 1 - I1(kappa)/I0(kappa);
    - ``heading_variance_time_constant``: d / (2 delta a1 g) [s];
    - ``effective_heading_diffusion``: D / I0(kappa)^2 [rad^2/s].

    Constant stimulus: ``heading_diffusion_coefficient`` F'(s0)^2 sigma(s0)^2 / d^2
    [rad^2/s] (Var theta = 2 x this x t).  Any other scenario: ``{}``.
    """
    from braitenberg_ros.model import Additive, Constant, Linear, LinearGradient

    from .constant import ConstantTheory
    from .gradient import GradientTheory

    stim = scenario.stimulus
    if isinstance(stim, Constant):
        return {"heading_diffusion_coefficient": ConstantTheory.from_scenario(scenario).diffusion}
    if (
        isinstance(stim, LinearGradient)
        and stim.magnitude > 0
        and isinstance(scenario.connection, Linear)
        and isinstance(scenario.noise, Additive)
        and scenario.noise.sigma0 > 0
    ):
        g = GradientTheory.from_scenario(scenario)
        return {
            "eq17_heading_variance": g.eq17_variance,
            "von_mises_kappa": g.kappa,
            "von_mises_wrapped_variance": g.von_mises_wrapped_variance,
            "von_mises_circular_variance": g.von_mises_circular_variance,
            "heading_variance_time_constant": g.time_constant,
            "effective_heading_diffusion": g.effective_diffusion,
        }
    return {}


__getattr__, __dir__ = lazy_names(__name__, _SOURCES, __all__)
