# SPDX-License-Identifier: Apache-2.0
"""Tables and summary of an ensemble against the theory: the output of ``simulate`` and ``analyze``.

Both commands reduce an ensemble (batch-engine paths or recorded episodes) to
:class:`~braitenberg_ros.engines.EnsembleStats` on a common time grid and call
:func:`write_report`, which writes into the output directory:

* ``moments.csv`` -- ``t,n,mean_x,mean_y,mean_theta,cov_xx,cov_xy,cov_xtheta,cov_yy,
  cov_ytheta,cov_thetatheta`` (theta unwrapped along each path; t since the episode start);
* ``theory.csv`` -- the same columns from the moment equations (13)-(14), corrected
  (``n`` empty);
* ``summary.json`` -- scenario, model, seed, paths, the scalar exact results of the
  scenario, Monte Carlo counterparts and where the moment closure leaves the Monte
  Carlo band;
* PNG plots (:mod:`braitenberg_ros.analysis.plots`).
"""

from __future__ import annotations

import csv
import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import __version__
from ..engines import EnsembleResult, EnsembleStats, noiseless_trajectory
from ..theory import GradientTheory, moment_equations, scalar_results, wrap_angle

__all__ = ["MOMENT_COLUMNS", "Ensemble", "read_moments_csv", "write_moments_csv", "write_report"]

log = logging.getLogger(__name__)

#: Column names of moments.csv and theory.csv (contract).
MOMENT_COLUMNS = (
    "t", "n", "mean_x", "mean_y", "mean_theta",
    "cov_xx", "cov_xy", "cov_xtheta", "cov_yy", "cov_ytheta", "cov_thetatheta",
)
_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


#: What the report takes: an ensemble reduced to statistics, plus some paths for the plots
#: (from the batch engine, or read from a bag with ``source`` = the bag's path).
Ensemble = EnsembleResult


def write_moments_csv(
    path: Path, t: NDArray[np.float64], mean: NDArray[np.float64], cov: NDArray[np.float64],
    n: int | None,
) -> None:
    """Write the moments table (one row per time; ``n`` empty for theory)."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(MOMENT_COLUMNS)
        for i in range(len(t)):
            row = [repr(float(t[i])), "" if n is None else str(n)]
            row += [repr(float(v)) for v in mean[i]]
            row += [repr(float(cov[i, a, b])) for a, b in _PAIRS]
            w.writerow(row)


def read_moments_csv(path: Path) -> dict[str, NDArray[np.float64]]:
    """Read a moments table back into arrays keyed by column (``n`` as float, NaN if empty)."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return {
        c: np.array([float(r[c]) if r[c] != "" else math.nan for r in rows])
        for c in MOMENT_COLUMNS
    }


def _closure_departure(
    t: NDArray[np.float64], stats: EnsembleStats, th_mean: NDArray[np.float64],
    th_cov: NDArray[np.float64], z: float = 5.0,
) -> dict[str, Any]:
    """First time the moment equations leave the Monte Carlo band of the mean (|dev| > z SE).

    The standard error of the mean is sqrt(diag(cov)/n).  A departure that persists is the
    closure's error, not sampling noise; the report shows it rather than hiding it.
    """
    n = stats.n
    if n < 2:
        return {}
    var_mc = np.maximum(np.diagonal(stats.cov, axis1=1, axis2=2), 0.0)
    # Round-off scale of the data: at t = 0 every path is at the same pose and the
    # "spread" is rounding noise (~1e-16), which must not count as a departure.
    tiny = 1e-9 * (1.0 + np.abs(stats.mean))
    se = np.maximum(np.sqrt(var_mc / n), tiny)
    zs = np.abs(stats.mean - th_mean) / se
    out: dict[str, Any] = {"threshold_standard_errors": z, "max_mean_z": float(np.max(zs))}
    bad = np.nonzero((zs > z).any(axis=1))[0]
    out["departure_time"] = float(t[bad[0]]) if len(bad) else None
    var_th = np.diagonal(th_cov, axis1=1, axis2=2)
    rel = np.abs(var_th - var_mc) / np.maximum(var_mc, tiny)
    out["max_relative_variance_error"] = [float(v) for v in np.max(rel, axis=0)]
    return out


def _monte_carlo_scalars(ens: Ensemble) -> dict[str, Any]:
    """Monte Carlo counterparts of the scalar exact results."""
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
    if late.any() and ens.paths is not None and len(ens.paths) > 1:
        phi = wrap_angle(ens.paths[:, late, 2] - gt.psi)
        out["stationary_wrapped_heading_variance"] = float(np.mean(phi**2))
        out["stationary_samples"] = int(phi.size)
    if late.any():
        out["stationary_circular_variance"] = float(1.0 - np.mean(np.abs(st.circ_m1[late])))
    return out


def write_report(ens: Ensemble, out_dir: Path, *, plots: bool = True) -> dict[str, Any]:
    """Write moments.csv, theory.csv, summary.json and the plots; return the summary.

    Parameters
    ----------
    ens : Ensemble
    out_dir : Path
        Created if missing; existing report files in it are replaced.
    plots : bool
        Also write the PNG figures.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    scn = ens.scenario
    write_moments_csv(out_dir / "moments.csv", ens.t, ens.stats.mean, ens.stats.cov, ens.stats.n)
    sol = moment_equations(scn, ens.t)
    if not sol.success:
        log.warning("moment equations stopped early: %s", sol.message)
    write_moments_csv(out_dir / "theory.csv", sol.t, sol.mean, sol.cov, None)
    summary: dict[str, Any] = {
        "package_version": __version__,
        "source": ens.source,
        "model": ens.model,
        "seed": ens.seed,
        "paths": ens.stats.n,
        "step": scn.step,
        "duration": float(ens.t[-1]),
        "scenario": scn.to_params(runtime=False),
        # the moment equations and exact results describe the SDE model (eq. 6 corrected);
        # sensor-model and recorded ("ros") paths differ from it at O(delta^2) unless F is
        # linear, the noise additive and the stimulus linear
        "theory_model": "sde",
        "theory": scalar_results(scn),
        "monte_carlo": _monte_carlo_scalars(ens),
        "moment_closure": (
            _closure_departure(sol.t, _trim(ens.stats, len(sol.t)), sol.mean, sol.cov)
            if sol.success or len(sol.t) else {}
        ),
        "files": ["moments.csv", "theory.csv", "summary.json"],
    }
    if plots:
        from .plots import write_plots

        model = "sensor" if ens.model in ("sensor", "ros") else "sde"
        _, noiseless = noiseless_trajectory(scn, model, ens.t)
        summary["files"] += write_plots(ens, sol, noiseless, out_dir)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=True) + "\n")
    return summary


def _trim(stats: EnsembleStats, n_rows: int) -> EnsembleStats:
    if n_rows == len(stats.mean):
        return stats
    return EnsembleStats(
        stats.n, stats.mean[:n_rows], stats.m2[:n_rows], stats.c1[:n_rows], stats.c2[:n_rows]
    )
