# SPDX-License-Identifier: Apache-2.0
"""The sweep's results in one place: points.csv / points.parquet and moments.nc.

* ``points.csv`` and ``points.parquet`` -- one row per finished point, in the sweep's
  order: ``point``, ``key``, a column per swept flat key (``noise.sigma0``), ``seed`` (the
  point's root seed), ``paths``, every scalar of the point's ``summary.json`` flattened
  with dots (``theory.von_mises_wrapped_variance``, ``monte_carlo.final_mean.0``, ...)
  and the ``outcomes.*`` measured over all paths.  ``pandas.read_csv`` /
  ``pandas.read_parquet`` load it.
* ``moments.nc`` -- netCDF (scipy engine) that ``xarray.open_dataset`` opens, dims
  (point, t): ``n``, the moments.csv columns ``mean_x`` ... ``cov_thetatheta`` (theta
  unwrapped) and their standard errors ``mean_x_se`` ... (the covariances' from the fourth
  moments, SE(Sigma_ij)^2 = (M4_ij / n - (M2_ij / n)^2) / n), ``circ_m1_re/im`` =
  E e^{i theta}, and ``first_passage`` (paths first within the radius at t) where the
  scenario has a source.  Points on other time grids are
  NaN outside their own times.
"""

from __future__ import annotations

import logging
import os
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis.band import PAIRS
from ..analysis.report import MOMENT_COLUMNS
from .spec import SweepSpec
from .store import PointPlan, check_point, read_point

__all__ = ["collect", "write_tables"]

log = logging.getLogger(__name__)


def collect(out_dir: Path, plans: Sequence[PointPlan]) -> list[dict[str, Any]]:
    """Read the stored points of ``plans`` (finished, intact ones only), in sweep order.

    A point that fails :func:`~.store.check_point` (or cannot be read after all) is left
    out of the tables with a warning naming it; a resume recomputes it.
    """
    docs = []
    for plan in plans:
        problem = check_point(out_dir, plan.key)
        if problem == "absent":
            continue
        if problem is None:
            try:
                doc = read_point(out_dir, plan.key)
            except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as exc:
                problem = f"unreadable ({type(exc).__name__}: {exc})"
            else:
                if doc is not None:
                    docs.append(doc)
                    continue
                problem = "point.json is missing"
        log.warning(
            "%s: %s in %s: %s; left out of the tables (a resume recomputes it)",
            out_dir,
            plan.point.label(),
            Path(out_dir) / "points" / plan.key,
            problem,
        )
    return docs


def _replace_atomically(path: Path, write: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    write(tmp)
    os.replace(tmp, path)


def _dataset(docs: list[dict[str, Any]], spec: SweepSpec) -> Any:
    import xarray as xr

    t = np.unique(np.concatenate([d["arrays"]["t"] for d in docs]))
    n_p, n_t = len(docs), len(t)
    data: dict[str, np.ndarray] = {c: np.full((n_p, n_t), np.nan) for c in MOMENT_COLUMNS[2:]}
    for c in MOMENT_COLUMNS[2:]:  # standard errors (the cov ones from the fourth moments)
        data[f"{c}_se"] = np.full((n_p, n_t), np.nan)
    data["circ_m1_re"] = np.full((n_p, n_t), np.nan)
    data["circ_m1_im"] = np.full((n_p, n_t), np.nan)
    has_passage = any("passage" in d["arrays"] for d in docs)
    if has_passage:
        data["first_passage"] = np.full((n_p, n_t), np.nan)
    for i, d in enumerate(docs):
        st, rows = d["stats"], np.searchsorted(t, d["arrays"]["t"])
        mean_se, cov_se = st.mean_se, st.cov_se
        for c in range(3):
            data[MOMENT_COLUMNS[2 + c]][i, rows] = st.mean[:, c]
            data[f"{MOMENT_COLUMNS[2 + c]}_se"][i, rows] = mean_se[:, c]
        for name, (a, b) in zip(MOMENT_COLUMNS[5:], PAIRS, strict=True):
            data[name][i, rows] = st.cov[:, a, b]
            data[f"{name}_se"][i, rows] = cov_se[:, a, b]
        data["circ_m1_re"][i, rows] = st.circ_m1.real
        data["circ_m1_im"][i, rows] = st.circ_m1.imag
        if "passage" in d["arrays"]:
            data["first_passage"][i, rows] = d["arrays"]["passage"]
    variables = {k: (("point", "t"), v) for k, v in data.items()}
    variables["n"] = (("point",), np.array([d["stats"].n for d in docs], np.int32))
    coords: dict[str, Any] = {
        "point": [d["row"]["point"] for d in docs],
        "t": t,
        "key": ("point", [d["row"]["key"] for d in docs]),
    }
    for k in spec.keys:
        vals = [d["values"].get(k) for d in docs]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            coords[k] = ("point", np.array(vals, float))
        else:
            coords[k] = ("point", [str(v) for v in vals])
    ds = xr.Dataset(
        variables,
        coords=coords,
        attrs={
            "source": spec.source,
            "model": spec.model,
            "seed": spec.seed,
            "paths_per_point": spec.paths,
            "description": spec.description,
        },
    )
    ds["t"].attrs["units"] = "s"
    ds["first_passage" if has_passage else "n"].attrs["note"] = (
        "paths first within the success radius at t" if has_passage else "paths"
    )
    return ds


def write_tables(
    out_dir: Path, spec: SweepSpec, plans: Sequence[PointPlan], *, plots: bool = True
) -> list[str]:
    """(Re)write points.csv, points.parquet, moments.nc (and the plot) from the stored points.

    Returns the names of the files written (none when no point has finished).
    """
    import pandas as pd

    out_dir = Path(out_dir)
    docs = collect(out_dir, plans)
    if not docs:
        return []
    rows = [d["row"] for d in docs]
    cols: list[str] = []
    for r in rows:
        cols += [c for c in r if c not in cols]
    df = pd.DataFrame(rows, columns=cols)
    _replace_atomically(out_dir / "points.csv", lambda p: df.to_csv(p, index=False))
    _replace_atomically(out_dir / "points.parquet", lambda p: df.to_parquet(p, index=False))
    ds = _dataset(docs, spec)
    _replace_atomically(
        out_dir / "moments.nc", lambda p: ds.to_netcdf(p, engine="scipy", format="NETCDF3_64BIT")
    )
    files = ["points.csv", "points.parquet", "moments.nc"]
    if plots:
        from .plots import write_sweep_plot

        files += write_sweep_plot(out_dir, spec, df)
    return files
