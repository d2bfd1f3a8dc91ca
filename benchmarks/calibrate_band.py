# SPDX-License-Identifier: Apache-2.0
"""Calibrate the in-band test as the reports use it, by random half-splits (run on demand).

One seeded ensemble (default Fig. 3, SDE model, 15 000 paths, a seed the package does not
use elsewhere) is halved at random ``--splits`` times; each half A is an exact "theory" of
the other half B (its SEs added in quadrature), so every exit is a false one.  For the
report's grid (every step, h = 0.01 s) and coarser ones, from t0 = max(10 h, 0.1 s) to
the end, the script prints the family-wise false-exit rate (with its binomial SE),
without and with the 10 % covariance allowance, of:

* the reports' z: :func:`~braitenberg_ros.analysis.band.neighbour_z` from the
  scenario's own neighbour correlations
  (:func:`~braitenberg_ros.analysis.report.band_correlations`: the model's drift and
  noise at the ensemble's mean and covariance on the tested grid, the covariances'
  scaled by the ensemble's fourth moments);
* the same rule with the neighbour correlations measured on the paths themselves
  (Corr over paths of a_i(t_k), a_i(t_k+1) and of a_i a_j: a check of the model's);
* the rule in the tested times and entries alone (``family_z`` / ``band_z``, the
  fallback of ``in_band`` without correlations), and the fixed z = 3.5 used before;

and the 95 % quantile of the largest |z| (the z an oracle would choose).

    nice -n 10 .venv/bin/python benchmarks/calibrate_band.py --scenario NAME --seed SEED
        [--paths 15000] [--splits 400] [--every 1 5 20] [--json out.json]

(docs/theory.md: fig4a_gradient_up 41, fig2a_additive 43, fig3_moments 31,
fig2b_vanishing 47, fig4b_gradient_down 53.)

Exit status 1 if the reports' rate is more than 2 points off its nominal 5 % on a grid.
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

from braitenberg_ros.analysis.band import (  # noqa: E402
    ALPHA,
    PAIRS,
    band_z,
    family_z,
    half_split_scores,
    neighbour_correlations,
    neighbour_z,
)
from braitenberg_ros.engines import simulate_ensemble  # noqa: E402
from braitenberg_ros.model import load_scenario  # noqa: E402
from braitenberg_ros.theory import coefficients  # noqa: E402


def _rate(scores: np.ndarray, z: float) -> tuple[float, float]:
    p = float(np.mean(scores > z))
    return p, math.sqrt(max(p * (1 - p), 1.0 / len(scores)) / len(scores))


def path_correlations(traj: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Corr over the paths of q(t_k), q(t_k+1) for q = a_i and a_i a_j (a = X - mean)."""

    def q(r: int) -> np.ndarray:
        a = traj[r] - traj[r].mean(axis=1, keepdims=True)
        out = np.stack([a[i] for i in range(3)] + [a[i] * a[j] for i, j in PAIRS])
        return out - out.mean(axis=1, keepdims=True)

    idx = np.nonzero(rows)[0]
    rho = np.empty((len(idx) - 1, 9))
    prev = q(int(idx[0]))
    for k in range(1, len(idx)):
        cur = q(int(idx[k]))
        rho[k - 1] = (prev * cur).sum(1) / np.sqrt((prev * prev).sum(1) * (cur * cur).sum(1))
        prev = cur
    return rho


def _grid(args, scn, ens, traj, every: int) -> dict:  # type: ignore[no-untyped-def]
    first = max(10 * scn.step, 0.1)
    rows = np.zeros(len(ens.t), bool)
    rows[::every] = True
    rows &= ens.t >= first - 1e-12
    k = int(rows.sum())
    st = ens.stats
    c0 = time.process_time()
    coef = coefficients(scn.model, args.model, scn.step)
    rho = neighbour_correlations(
        coef, ens.t[rows], st.mean[rows], st.cov[rows], st.cov_se[rows], st.n
    )
    rule_cpu = time.process_time() - c0
    rho_paths = path_correlations(traj, rows)
    # the allowance in SEs of the difference of two halves: SE(half) = sqrt(2) SE(all)
    ratio = np.zeros((k, 9))
    for e, (a, b) in enumerate(PAIRS):
        ratio[:, 3 + e] = 0.1 * np.abs(st.cov[rows, a, b]) / (2.0 * st.cov_se[rows, a, b])
    scores = half_split_scores(
        traj, args.splits, np.random.default_rng(args.seed), relative=(0.0, 0.1), rows=rows
    )
    res: dict = {"every": every, "grid_s": every * scn.step, "tested_times": k}
    for rel, s in zip((0.0, 0.1), scores, strict=True):
        r = ratio if rel > 0 else None
        c0 = time.process_time()
        z, m = neighbour_z(rho, r)
        rule_cpu += time.process_time() - c0
        zp, _ = neighbour_z(rho_paths, r)
        zt = band_z(ratio[:, 3:])[0] if rel > 0 else family_z(k, 9)
        res[f"rel{rel:g}"] = {
            "q95": float(np.quantile(s, 0.95)),
            "z": z,
            "effective_tests": m,
            "rate": _rate(s, z),
            "z_paths": zp,
            "rate_paths": _rate(s, zp),
            "z_times": zt,
            "rate_times": _rate(s, zt),
            "rate_3.5": _rate(s, 3.5),
            "scores": s.tolist(),
        }
    res["rule_cpu_s"] = rule_cpu
    return res


def _line(res: dict) -> str:
    def pc(v: tuple[float, float]) -> str:
        return f"{100 * v[0]:.1f} +- {100 * v[1]:.1f} %"

    parts = [f"grid {res['grid_s']:.2f} s, {res['tested_times']} times"]
    for key, name in (("rel0", "no allowance"), ("rel0.1", "10 %")):
        r = res[key]
        parts.append(
            f"{name}: z {r['z']:.3f} (m_eff {r['effective_tests']:.0f}) {pc(r['rate'])}; "
            f"paths' rho z {r['z_paths']:.3f} {pc(r['rate_paths'])}; times rule z "
            f"{r['z_times']:.3f} {pc(r['rate_times'])}; z 3.5 {pc(r['rate_3.5'])}; "
            f"q95 {r['q95']:.3f}"
        )
    parts.append(f"rule CPU {1000 * res['rule_cpu_s']:.0f} ms")
    return "\n  ".join(parts)


def main() -> int:
    """Print the calibration table; exit 1 if the reports' test is > 2 points off its level."""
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
    t0, c0 = time.perf_counter(), time.process_time()
    ens = simulate_ensemble(scn, args.paths, args.model, seed=args.seed, keep_paths=args.paths)
    traj = np.ascontiguousarray(ens.paths.transpose(1, 2, 0))  # (T, 3, n)
    print(
        f"{args.scenario} {args.model}: {args.paths} paths, seed {args.seed}, "
        f"{args.splits} half-splits, load average {os.getloadavg()[0]:.1f} "
        f"(simulated in {time.perf_counter() - t0:.0f} s)",
        flush=True,
    )
    out = []
    for every in args.every:
        res = _grid(args, scn, ens, traj, every)
        out.append(res)
        print(_line(res), flush=True)
    print(
        f"load average {os.getloadavg()[0]:.1f}; CPU {time.process_time() - c0:.0f} s, "
        f"wall {time.perf_counter() - t0:.0f} s"
    )
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    worst = max(abs(r[k]["rate"][0] - ALPHA) for r in out for k in ("rel0", "rel0.1"))
    return 0 if worst <= 0.02 + 1e-9 else 1


if __name__ == "__main__":
    sys.exit(main())
