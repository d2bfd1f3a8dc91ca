# SPDX-License-Identifier: Apache-2.0
"""Calibrate the in-band test as the reports use it, by random half-splits (run on demand).

One seeded ensemble (default Fig. 3, SDE model, 15 000 paths, a seed the package does not
use elsewhere) is halved at random ``--splits`` times; each half A is an exact "theory" of
the other half B (its SEs added in quadrature), so every exit is a false one.  For the
report's grid (every step, h = 0.01 s) and coarser ones, from t0 = max(10 h, 0.1 s) to
the end, the script prints the family-wise false-exit rate (with its binomial SE) of:

* z = 3.5, the fixed value used before, with and without the 10 % covariance allowance;
* without the allowance, z = family_z(tested times, 9)
  (:func:`braitenberg_ros.analysis.band.family_z`); with it, the z of
  :func:`~braitenberg_ros.analysis.band.band_z` (the entries the allowance leaves
  able to fail counted): the values the reports now use;

and the 95 % quantile of the largest |z| with the effective number of independent tests
per entry that it implies (m_eff / 9, m_eff = alpha / (2 (1 - Phi(q95)))), to which
family_z's A times^B is fitted.

    .venv/bin/python benchmarks/calibrate_band.py [--paths 15000] [--splits 400]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from scipy.special import ndtr  # noqa: E402

from braitenberg_ros.analysis.band import (  # noqa: E402
    ALPHA,
    band_z,
    family_z,
    half_split_scores,
)

PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
from braitenberg_ros.engines import simulate_ensemble  # noqa: E402
from braitenberg_ros.model import load_scenario  # noqa: E402


def _rate(scores: np.ndarray, z: float) -> tuple[float, float]:
    p = float(np.mean(scores > z))
    return p, math.sqrt(max(p * (1 - p), 1.0 / len(scores)) / len(scores))


def main() -> int:
    """Print the calibration table; exit 1 if the reports' test is off its level by > 2 SE."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="fig3_moments")
    ap.add_argument("--model", default="sde")
    ap.add_argument("--paths", type=int, default=15000)
    ap.add_argument("--splits", type=int, default=400)
    ap.add_argument("--seed", type=int, default=31)
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument(
        "--every",
        type=int,
        nargs="*",
        default=[1, 5, 20],
        help="test every k-th step (1: the report's grid)",
    )
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    scn = load_scenario(ROOT / "config" / f"{args.scenario}.yaml")
    if args.duration:
        scn = scn.replace(duration=args.duration)
    t0 = time.perf_counter()
    ens = simulate_ensemble(scn, args.paths, args.model, seed=args.seed, keep_paths=args.paths)
    traj = np.ascontiguousarray(ens.paths.transpose(1, 2, 0))  # (T, 3, n)
    print(
        f"{args.scenario} {args.model}: {args.paths} paths, seed {args.seed}, "
        f"{args.splits} half-splits, load average {os.getloadavg()[0]:.1f} "
        f"(simulated in {time.perf_counter() - t0:.0f} s)"
    )
    first = max(10 * scn.step, 0.1)
    out = []
    for every in args.every:
        rows = np.zeros(len(ens.t), bool)
        rows[::every] = True
        rows &= ens.t >= first - 1e-12
        k = int(rows.sum())
        res = {"every": every, "grid_s": every * scn.step, "tested_times": k}
        rng = np.random.default_rng(args.seed)
        scores = half_split_scores(traj, args.splits, rng, relative=(0.0, 0.1), rows=rows)
        for rel, s in zip((0.0, 0.1), scores, strict=True):
            q95 = float(np.quantile(s, 0.95))
            zf = family_z(k, 9)
            if rel > 0:  # the reports' z: entries counted by band_z (halves: SE x 2)
                st = ens.stats
                ratio = np.stack(
                    [
                        rel * np.abs(st.cov[rows, a, b]) / (2.0 * st.cov_se[rows, a, b])
                        for a, b in PAIRS
                    ],
                    axis=1,
                )
                zf, res["entries"] = band_z(ratio)
            res[f"rel{rel:g}"] = {
                "q95": q95,
                "z3.5": _rate(s, 3.5),
                "family_z": zf,
                "at_family_z": _rate(s, zf),
                "scores": s.tolist(),
            }
            if rel == 0.0:
                m_eff = ALPHA / (2.0 * (1.0 - float(ndtr(q95))))
                res["m_eff_per_entry"] = m_eff / 9.0
        out.append(res)
        r0, r1 = res["rel0"], res["rel0.1"]
        print(
            f"grid {res['grid_s']:.2f} s, {k} times: q95 max|z| {r0['q95']:.2f} "
            f"(m_eff / 9 = {res['m_eff_per_entry']:.1f}); z = 3.5: {100 * r0['z3.5'][0]:.1f} "
            f"+- {100 * r0['z3.5'][1]:.1f} % (+10 %: {100 * r1['z3.5'][0]:.1f} "
            f"+- {100 * r1['z3.5'][1]:.1f} %); family z = {r0['family_z']:.3f}: "
            f"{100 * r0['at_family_z'][0]:.1f} +- {100 * r0['at_family_z'][1]:.1f} %; +10 % at "
            f"band z = {r1['family_z']:.3f} ({res['entries']:.2f} entries): "
            f"{100 * r1['at_family_z'][0]:.1f} +- {100 * r1['at_family_z'][1]:.1f} %",
            flush=True,
        )
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    worst = max(
        abs(r[k]["at_family_z"][0] - ALPHA) / r[k]["at_family_z"][1]
        for r in out
        for k in ("rel0", "rel0.1")
    )
    return 0 if worst <= 2.0 else 1


if __name__ == "__main__":
    sys.exit(main())
