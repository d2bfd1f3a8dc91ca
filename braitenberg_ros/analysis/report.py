# SPDX-License-Identifier: Apache-2.0
"""Tables and summary of an ensemble against the theory: the output of ``simulate`` and ``analyze``.

Both commands reduce an ensemble (batch-engine paths or recorded episodes) to
:class:`~braitenberg_ros.engines.EnsembleStats` on a common time grid and call
:func:`write_report`, which writes into the output directory:

* ``moments.csv`` -- ``t,n,mean_x,mean_y,mean_theta,cov_xx,cov_xy,cov_xtheta,cov_yy,
  cov_ytheta,cov_thetatheta`` (theta unwrapped along each path; t since the episode start);
* ``theory.csv`` -- the same columns (``n`` empty) from the chosen closure (``--closure``,
  default ``mixture``) of the theory of the model that produced the data (``sde`` for
  ``sde`` paths; ``sensor`` for ``sensor`` paths and recorded ROS episodes), propagated on
  the Euler--Maruyama moment map with the data's step h (:mod:`braitenberg_ros.theory`);
* ``summary.json`` -- scenario, model, seed, paths, the scalar exact results of the
  scenario and their Monte Carlo counterparts, and for *every* closure the in-band test of
  closures.md section 4 (:mod:`.band`: first exit time, the entry that left, the
  measure's parameters); for sensor or recorded data also the SDE-model theory's figure,
  labelled ``cross_model``;
* ``first_passage.csv`` (a Gaussian source) -- ``t,reached,monte_carlo,monte_carlo_se``:
  the theory's P(tau_R <= t) of having been within R (default the source's length) of
  the source (:func:`~braitenberg_ros.theory.first_passage`) beside the ensemble's, and
  in summary.json the largest gap and the median tau_R of both;
* PNG plots (:mod:`braitenberg_ros.analysis.plots`).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import __version__
from ..engines import EnsembleResult, noiseless_trajectory
from ..engines.blocks import Welford
from ..model.enums import ModelKind
from ..theory import (
    CLOSURES,
    ClosureError,
    ClosureSolution,
    GradientTheory,
    closure_moments,
    coefficients,
    first_passage,
    scalar_results,
    wrap_angle,
)
from ..theory.first_passage import has_source, quantile_time
from .band import BandResult, in_band, neighbour_correlations
from .csvfiles import (
    MOMENT_COLUMNS,
    read_moments_csv,
    write_first_passage_csv,
    write_moments_csv,
)

__all__ = [
    "MOMENT_COLUMNS",
    "Ensemble",
    "band_correlations",
    "band_lines",
    "closure_comparison",
    "ensemble_in_band",
    "first_passage_block",
    "monte_carlo_first_passage",
    "read_moments_csv",
    "theory_model_of",
    "write_first_passage_csv",
    "write_moments_csv",
    "write_report",
]

log = logging.getLogger(__name__)

#: What the report takes: an ensemble reduced to statistics, plus some paths for the plots
#: (from the batch engine, or read from a bag with ``source`` = the bag's path).
Ensemble = EnsembleResult


def monte_carlo_first_passage(
    ens: Ensemble, center: tuple[float, float], radius: float
) -> NDArray[np.float64] | None:
    """Return the ensemble's P(tau_R <= t) on its grid (first row with |(x, y) - c| <= R).

    The counts the simulation made in its own pass when they are for this disc
    (``simulate``: :func:`~braitenberg_ros.engines.simulate_ensemble` with ``goal``);
    else from the paths when every path is kept (recorded episodes); else, for
    batch-engine data, by simulating the same paths again (same seed and streams, so the
    same paths) with the kernel's first-passage scan, which doubles the Monte Carlo's
    cost.  None if none is possible.
    """
    goal = ((float(center[0]), float(center[1])), float(radius))
    if ens.passage is not None and ens.passage_goal == goal:
        return np.cumsum(ens.passage) / ens.n
    if ens.paths is not None and len(ens.paths) == ens.n:
        d2 = (ens.paths[:, :, 0] - center[0]) ** 2 + (ens.paths[:, :, 1] - center[1]) ** 2
        hit = np.maximum.accumulate(d2 <= radius * radius, axis=1)
        return np.asarray(hit.mean(axis=0), dtype=float)
    if ens.source != "simulate" or ens.model == "ros":
        return None
    from ..engines.blocks import Outcomes, simulate_block

    scn = ens.scenario
    grid = np.round(np.asarray(ens.t) / scn.step).astype(np.int64)
    res = simulate_block(scn, ens.model, ens.seed, 0, ens.n, grid, Outcomes(center, radius))
    if res.passage is None:
        return None
    return np.cumsum(res.passage) / ens.n


def first_passage_block(
    ens: Ensemble,
    out_dir: Path,
    radius: float | None = None,
    passage: NDArray[np.int64] | None = None,
) -> dict[str, Any] | None:
    """Theory against Monte Carlo first passage to the source; writes first_passage.csv.

    Returns the ``first_passage`` block of summary.json (None without a Gaussian source):
    radius, the largest gap sup_t |P_theory - P_MC| (both checking the disc at the data's
    grid times only) with the time and the MC's SE there,
    the median tau_R of both, and the theory's wall time.  ``passage`` (paths first within
    the radius at each grid row, as the sweeps measure it) is used when given.
    """
    if not has_source(ens.scenario):
        return None
    t0 = time.perf_counter()
    grid = np.round(np.asarray(ens.t) / ens.scenario.step).astype(np.int64)
    fp = first_passage(ens.scenario, theory_model_of(ens.model), radius, monitored=grid)
    wall = time.perf_counter() - t0
    reached = np.interp(ens.t, fp.t, fp.reached)
    mc = (
        np.cumsum(passage) / ens.n
        if passage is not None
        else monte_carlo_first_passage(ens, fp.center, fp.radius)
    )
    block: dict[str, Any] = {
        "center": list(fp.center),
        "radius": fp.radius,
        "theory_model": fp.model,
        "theory_median_s": quantile_time(ens.t, reached, 0.5),
        "theory_final": float(reached[-1]),
        "theory_wall_time_s": round(wall, 3),
    }
    if mc is None:
        write_first_passage_csv(out_dir / "first_passage.csv", ens.t, reached)
        block["monte_carlo"] = None
        return block
    se = np.sqrt(mc * (1.0 - mc) / ens.n)
    write_first_passage_csv(out_dir / "first_passage.csv", ens.t, reached, mc, se)
    gap = np.abs(reached - mc)
    i = int(np.argmax(gap))
    block.update(
        monte_carlo_median_s=quantile_time(ens.t, mc, 0.5),
        monte_carlo_final=float(mc[-1]),
        largest_gap=float(gap[i]),
        largest_gap_at_s=float(ens.t[i]),
        monte_carlo_se_at_gap=float(se[i]),
    )
    return block


def theory_model_of(data_model: str) -> str:
    """Return the model whose theory describes ``data_model`` data (``ros``: sensor paths)."""
    return str(ModelKind.SDE if data_model == ModelKind.SDE else ModelKind.SENSOR)


def _on_grid(sol: ClosureSolution, t: NDArray[np.float64]) -> ClosureSolution:
    """Return the solution at the data's times (exact where they are on the step grid)."""
    if len(sol.t) == len(t) and np.allclose(sol.t, t, rtol=0, atol=1e-9):
        return sol
    mean = np.column_stack([np.interp(t, sol.t, sol.mean[:, i]) for i in range(3)])
    cov = np.stack(
        [np.interp(t, sol.t, sol.cov[:, i, j]) for i in range(3) for j in range(3)], axis=1
    ).reshape(-1, 3, 3)
    comps = np.interp(t, sol.t, sol.components).round().astype(int)
    return ClosureSolution(
        sol.closure, sol.model, sol.h, t, mean, cov, comps, sol.saturated, sol.diverged_at
    )


def band_correlations(ens: Ensemble) -> NDArray[np.float64]:
    """Return the neighbour correlations of the in-band scores of ``ens`` (per entry).

    From the data's own mean, covariance and fourth moments (the covariances' SEs) and
    the drift and noise of the model that produced them (the sensor model's for sensor
    paths and recorded episodes), so that every closure of one report is tested with the
    same z.
    """
    st = ens.stats
    coef = coefficients(ens.scenario.model, theory_model_of(ens.model), ens.scenario.step)
    with np.errstate(all="ignore"):  # a non-finite correlation counts as independent
        return neighbour_correlations(coef, ens.t, st.mean, st.cov, st.cov_se, st.n)


def ensemble_in_band(
    ens: Ensemble, sol: ClosureSolution, rho: NDArray[np.float64] | None
) -> BandResult:
    """Apply the in-band test to ``sol`` (on ``ens``'s grid) against the ensemble ``ens``.

    ``rho``: the neighbour correlations of :func:`band_correlations` (z from the
    scenario's own correlations, as the reports choose it), or None for the rule in
    tested times and entries alone.
    """
    st = ens.stats
    return in_band(
        ens.t,
        ens.scenario.step,
        st.n,
        st.mean,
        st.cov,
        st.mean_se,
        st.cov_se,
        sol.mean,
        sol.cov,
        rho=rho,
    )


def _band_summary(
    ens: Ensemble, sol: ClosureSolution, wall: float, rho: NDArray[np.float64] | None
) -> dict[str, Any]:
    res = ensemble_in_band(ens, sol, rho)
    out = res.as_dict()
    out.update(
        theory_model=sol.model,
        step=sol.h,
        components_final=int(sol.components[-1]),
        saturated=sol.saturated,
        diverged_at=sol.diverged_at,
        wall_time_s=round(wall, 3),
    )
    return out


def closure_comparison(
    ens: Ensemble, closure: str = "mixture"
) -> tuple[dict[str, ClosureSolution], dict[str, Any]]:
    """Every closure of the data's model on the data's grid, and their in-band results.

    Returns the solutions by closure name and the ``closures`` block of summary.json
    (plus ``cross_model``: the SDE-model theory with ``closure``, for sensor or recorded
    data).
    """
    model = theory_model_of(ens.model)
    sols: dict[str, ClosureSolution] = {}
    block: dict[str, Any] = {}
    rho: NDArray[np.float64] | None
    try:
        rho = band_correlations(ens)
    except (ClosureError, np.linalg.LinAlgError) as err:
        log.warning(
            "in-band test: no neighbour correlations (%s); z from the tested times and "
            "entries alone (summary.json: rule 'times', conservative)",
            err,
        )
        rho = None
    for name in CLOSURES:
        t0 = time.perf_counter()
        sol = closure_moments(ens.scenario, model, name)
        wall = time.perf_counter() - t0
        sols[name] = _on_grid(sol, ens.t)
        block[name] = _band_summary(ens, sols[name], wall, rho)
        if sol.diverged_at is not None:
            log.warning(
                "closure %s (%s model): its moments overflow at t = %g s; they are "
                "NaN from then on (the closure is unstable here)",
                name,
                model,
                sol.diverged_at,
            )
        if sol.saturated:
            log.info(
                "closure %s: the mixture reached its maximum number of components; "
                "splits were refused from then on (summary.json: saturated)",
                name,
            )
    out: dict[str, Any] = {"closures": block}
    if model != ModelKind.SDE:
        t0 = time.perf_counter()
        cross = _on_grid(closure_moments(ens.scenario, "sde", closure), ens.t)
        out["cross_model"] = {
            "note": f"SDE-model theory against {ens.model} data: a different model, for "
            "comparison only",
            "closure": closure,
            **_band_summary(ens, cross, time.perf_counter() - t0, rho),
        }
    return sols, out


def band_lines(summary: dict[str, Any]) -> list[str]:
    """One line per closure: how long it stays in the Monte Carlo band (for the log)."""
    lines = []
    dur = summary.get("duration")
    for name, r in summary.get("closures", {}).items():
        left = (
            f"leaves at {r['first_exit_time']:g} s ({r['entry']})"
            if r["first_exit_time"] is not None
            else "in band for the whole run"
        )
        if r.get("diverged_at") is not None:
            left += f"; diverges at {r['diverged_at']:g} s"
        lines.append(
            f"{name:9s} ({r['theory_model']} theory): in band {r['time_in_band']:g} s"
            f" of {dur:g} s, {left}; z = {r['z']:g}, n = {r['paths']}"
        )
    fp = summary.get("first_passage")
    if fp and fp.get("largest_gap") is not None:
        lines.append(
            f"first passage to R = {fp['radius']:g} m: largest gap |P_theory - P_MC| "
            f"= {fp['largest_gap']:.4f} at {fp['largest_gap_at_s']:g} s (MC SE "
            f"{fp['monte_carlo_se_at_gap']:.4f}); median tau_R theory "
            f"{fp['theory_median_s']} s, Monte Carlo {fp['monte_carlo_median_s']} s"
        )
    cm = summary.get("cross_model")
    if cm:
        lines.append(
            f"cross-model ({cm['closure']}, sde theory vs {summary['model']} data): "
            f"in band {cm['time_in_band']:g} s"
        )
    return lines


def _stationary_heading(
    ens: Ensemble, late: NDArray[np.bool_], psi: float, heading: Welford | None
) -> dict[str, Any]:
    """E[phi^2] over the stationary window, its SE over paths, and the paths it used.

    From ``heading`` (every path's mean of phi^2 over the window, e.g. a sweep's) when
    given; else from the kept paths, under a name saying so when they are not all paths.
    """
    n_late = int(np.count_nonzero(late))
    if heading is not None and heading.n:
        w, name = heading, "stationary_wrapped_heading_variance"
    elif ens.paths is not None and len(ens.paths) > 1:
        per_path = np.mean(wrap_angle(ens.paths[:, late, 2] - psi) ** 2, axis=1)
        w = Welford.of(per_path)
        name = "stationary_wrapped_heading_variance" + ("" if w.n == ens.stats.n else "_kept_paths")
    else:
        return {}
    return {
        name: float(w.mean),
        f"{name}_se": float(w.std_error),
        "stationary_paths": w.n,
        "stationary_samples": w.n * n_late,
    }


def _monte_carlo_scalars(ens: Ensemble, heading: Welford | None = None) -> dict[str, Any]:
    """Monte Carlo counterparts of the scalar exact results (over all paths, or named)."""
    st = ens.stats
    out: dict[str, Any] = {
        "final_mean": [float(v) for v in st.mean[-1]],
        "final_cov": [[float(v) for v in row] for row in st.cov[-1]],
        "final_circular_variance": float(1.0 - abs(st.circ_m1[-1])),
    }
    try:
        gt = GradientTheory.from_scenario(ens.scenario)
    except ValueError:
        return out
    # stationary part: the last third of the run if it is past 3 time constants
    late = ens.t >= max(3.0 * gt.time_constant, 2.0 * ens.t[-1] / 3.0)
    if late.any():
        out |= _stationary_heading(ens, late, float(gt.psi), heading)
        out["stationary_circular_variance"] = float(1.0 - np.mean(np.abs(st.circ_m1[late])))
    return out


def write_report(
    ens: Ensemble,
    out_dir: Path,
    *,
    plots: bool = True,
    closure: str = "mixture",
    heading: Welford | None = None,
    radius: float | None = None,
    passage: NDArray[np.int64] | None = None,
) -> dict[str, Any]:
    """Write moments.csv, theory.csv, summary.json and the plots; return the summary.

    Parameters
    ----------
    ens : Ensemble
        The data.
    out_dir : Path
        Created if missing; existing report files in it are replaced.
    plots : bool
        Also write the PNG figures.
    closure : {"taylor", "unscented", "mixture"}
        The closure written to theory.csv (summary.json and moments.png have all three).
    heading : Welford, optional
        Every path's mean of phi^2 = wrap(theta - psi)^2 over the stationary window
        (:class:`~braitenberg_ros.engines.blocks.Outcomes`), for
        ``monte_carlo.stationary_wrapped_heading_variance`` over all paths; without it
        the kept paths are used, and the key ends in ``_kept_paths`` unless they are all.
    radius : float, optional
        Goal disc for first_passage.csv (a Gaussian source only; default its length).
    passage : (T,) int array, optional
        The Monte Carlo's first-passage counts at ``radius`` if already measured (sweeps);
        otherwise :func:`monte_carlo_first_passage` measures them.
    """
    if closure not in CLOSURES:
        raise ValueError(f"closure {closure!r}: must be one of {', '.join(CLOSURES)}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    scn = ens.scenario
    write_moments_csv(out_dir / "moments.csv", ens.t, ens.stats.mean, ens.stats.cov, ens.stats.n)
    sols, block = closure_comparison(ens, closure)
    sol = sols[closure]
    write_moments_csv(out_dir / "theory.csv", sol.t, sol.mean, sol.cov, None)
    chosen = block["closures"][closure]
    summary: dict[str, Any] = {
        "package_version": __version__,
        "source": ens.source,
        "model": ens.model,
        "seed": ens.seed,
        "paths": ens.stats.n,
        "step": scn.step,
        "duration": float(ens.t[-1]),
        "scenario": scn.to_params(runtime=False),
        # the theory of the model that produced the data: recorded ("ros") episodes are
        # sensor-model paths
        "theory_model": theory_model_of(ens.model),
        "closure": closure,
        "theory": scalar_results(scn),
        "monte_carlo": _monte_carlo_scalars(ens, heading),
        **block,
        # the closure of theory.csv, under the key earlier versions used
        "moment_closure": {
            "closure": closure,
            "departure_time": chosen["first_exit_time"],
            "entry": chosen["entry"],
            "time_in_band": chosen["time_in_band"],
            "max_abs_z": chosen["max_abs_z"],
        },
        "files": ["moments.csv", "theory.csv", "summary.json"],
    }
    fp = first_passage_block(ens, out_dir, radius, passage)
    if fp is not None:
        summary["first_passage"] = fp
        summary["files"].append("first_passage.csv")
    if ens.episodes is not None:
        summary["episodes"] = ens.episodes
    _write_summary(out_dir, summary)  # before any figure: a figure never costs the summary
    if plots:
        from .plots import write_plots

        _, noiseless = noiseless_trajectory(scn, theory_model_of(ens.model), ens.t)
        figures = write_plots(ens, sols, closure, block["closures"], noiseless, out_dir)
        if figures:
            summary["files"] += figures
            _write_summary(out_dir, summary)
    return summary


def _write_summary(out_dir: Path, summary: dict[str, Any]) -> None:
    """Write summary.json atomically (a reader sees the old or the new one, whole)."""
    tmp = out_dir / ".summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2, allow_nan=True) + "\n")
    tmp.replace(out_dir / "summary.json")
