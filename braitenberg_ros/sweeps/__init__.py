# SPDX-License-Identifier: Apache-2.0
"""Parameter sweeps on Dask distributed: sweep files, tasks, stored points, tables.

Above the engines, the theory and the analysis, below the CLI (``braitenberg sweep``).

* :mod:`.spec` -- the sweep file, every point validated before anything runs;
* :mod:`.store` -- a point's seed and key, its atomic directory under ``DIR/points``;
* :mod:`.run` -- blocks of paths as Dask tasks, one fixed merge tree per point;
* :mod:`.tables` -- ``points.csv`` / ``points.parquet`` and ``moments.nc`` (xarray);
* :mod:`.plots` -- ``sweep.png``.
"""

from .run import SweepRun, run_sweep
from .spec import SweepError, SweepPoint, SweepSpec, load_sweep, parse_sweep

__all__ = [
    "SweepError",
    "SweepPoint",
    "SweepRun",
    "SweepSpec",
    "load_sweep",
    "parse_sweep",
    "run_sweep",
]
