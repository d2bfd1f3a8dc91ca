# SPDX-License-Identifier: Apache-2.0
"""The CSV tables of a report: moments.csv, theory.csv and first_passage.csv.

Apart from the report (:mod:`.report`) so that ``braitenberg theory``, which writes
theory.csv and first_passage.csv and nothing else, imports neither the engines nor scipy.

* ``moments.csv`` and ``theory.csv`` -- :data:`MOMENT_COLUMNS`: ``t`` [s], ``n`` (paths;
  empty for theory), the mean (x [m], y [m], theta [rad]) and the six covariances
  (m^2, m rad, rad^2);
* ``first_passage.csv`` -- ``t`` [s], ``reached`` (the theory's P(tau_R <= t)) and, for
  data, ``monte_carlo``, ``monte_carlo_se``.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .band import ENTRIES, PAIRS

__all__ = ["MOMENT_COLUMNS", "read_moments_csv", "write_first_passage_csv", "write_moments_csv"]

#: Column names of moments.csv and theory.csv (contract).
MOMENT_COLUMNS = ("t", "n", *ENTRIES)


def write_moments_csv(
    path: Path,
    t: NDArray[np.float64],
    mean: NDArray[np.float64],
    cov: NDArray[np.float64],
    n: int | None,
) -> None:
    """Write the moments table (one row per time; ``n`` empty for theory)."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(MOMENT_COLUMNS)
        for i in range(len(t)):
            row = [repr(float(t[i])), "" if n is None else str(n)]
            row += [repr(float(v)) for v in mean[i]]
            row += [repr(float(cov[i, a, b])) for a, b in PAIRS]
            w.writerow(row)


def write_first_passage_csv(
    path: Path,
    t: NDArray[np.float64],
    reached: NDArray[np.float64],
    mc: NDArray[np.float64] | None = None,
    mc_se: NDArray[np.float64] | None = None,
) -> None:
    """Write ``t,reached`` (the theory's P(tau_R <= t)), and the Monte Carlo's if given."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "reached"] + ([] if mc is None else ["monte_carlo", "monte_carlo_se"]))
        for i in range(len(t)):
            row = [repr(float(t[i])), repr(float(reached[i]))]
            if mc is not None and mc_se is not None:
                row += [repr(float(mc[i])), repr(float(mc_se[i]))]
            w.writerow(row)


def read_moments_csv(path: Path) -> dict[str, NDArray[np.float64]]:
    """Read a moments table back into arrays keyed by column (``n`` as float, NaN if empty)."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return {
        c: np.array([float(r[c]) if r[c] != "" else math.nan for r in rows]) for c in MOMENT_COLUMNS
    }
