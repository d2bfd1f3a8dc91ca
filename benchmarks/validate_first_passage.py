# SPDX-License-Identifier: Apache-2.0
"""Validate the first-passage theory against Monte Carlo (run on demand, not a timed test).

For every shipped scenario with a Gaussian source (and Fig. 3 with the exponential F of
issue 16, sensor model), both models: the Monte Carlo's P(tau_R <= t) from ``--paths``
seeded paths (the kernel's first-passage scan, R = the source's length) against
:func:`braitenberg_ros.theory.first_passage`; prints the largest gap, the medians and the
theory's cost against the ``mixture`` closure's (process time, one core, the least of
``--repeat`` interleaved runs of each).  Targets
(issue 16): sup_t |P_theory - P_MC| <= 0.02, medians within 0.1 s, cost <= 2x the mixture.

    .venv/bin/python benchmarks/validate_first_passage.py [--paths 15000] [--repeat 3]
        [--only fig2b] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from braitenberg_ros.engines import time_grid  # noqa: E402
from braitenberg_ros.engines.blocks import Outcomes, simulate_block  # noqa: E402
from braitenberg_ros.model import load_scenario  # noqa: E402
from braitenberg_ros.theory import closure_moments, first_passage  # noqa: E402
from braitenberg_ros.theory.first_passage import quantile_time  # noqa: E402

EXP = {"connection.type": "exponential", "connection.a0": 1.0, "connection.scale": 1.0}
CASES = [
    ("fig3_moments", {}, ("sde", "sensor")),
    ("fig2a_additive", {}, ("sde", "sensor")),
    ("fig2b_vanishing", {}, ("sde", "sensor")),
    ("fig3_moments", EXP, ("sensor",)),
]


def _costs(scn: Any, model: str, repeat: int) -> tuple[float, float, Any]:
    """Return the process times of the mixture closure and the first passage, and the latter.

    Each time is the least of ``repeat`` interleaved runs (other sessions on a shared
    core inflate single runs).
    """
    mix, cost, fp = np.inf, np.inf, None
    for _ in range(repeat):
        t0 = time.process_time()
        closure_moments(scn, model, "mixture")
        mix = min(mix, time.process_time() - t0)
        t0 = time.process_time()
        fp = first_passage(scn, model)
        cost = min(cost, time.process_time() - t0)
    return mix, cost, fp


def main() -> int:
    """Run the comparison; exit 1 if a target is missed."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--paths", type=int, default=15000)
    ap.add_argument("--seed", type=int, default=501)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=3, help="cost: least of R runs each")
    ap.add_argument("--only", default=None, help="run the cases whose label contains this")
    args = ap.parse_args()
    rows, fails = [], []
    print(f"load average {os.getloadavg()[0]:.1f}", flush=True)
    for name, over, models in CASES:
        scn = load_scenario(ROOT / "config" / f"{name}.yaml")
        if over:
            scn = scn.replace(**over)
        label = name + (" exp-F" if over else "")
        if args.only is not None and args.only not in label:
            continue
        grid = time_grid(scn)
        for model in models:
            mix, cost, fp = _costs(scn, model, args.repeat)
            res = simulate_block(
                scn, model, args.seed, 0, args.paths, grid, Outcomes(fp.center, fp.radius)
            )
            mc = np.cumsum(res.passage) / args.paths
            gap = np.abs(fp.reached - mc)
            i = int(np.argmax(gap))
            med_th, med_mc = fp.median(), quantile_time(fp.t, mc, 0.5)
            row = {
                "scenario": label,
                "model": model,
                "paths": args.paths,
                "largest_gap": float(gap[i]),
                "at_s": float(fp.t[i]),
                "se_at_gap": float(np.sqrt(mc[i] * (1 - mc[i]) / args.paths)),
                "median_theory_s": med_th,
                "median_mc_s": med_mc,
                "final_theory": float(fp.reached[-1]),
                "final_mc": float(mc[-1]),
                "cpu_s": round(cost, 2),
                "mixture_cpu_s": round(mix, 2),
                "cost_ratio": round(cost / max(mix, 1e-9), 2),
                # the survivors' figure alone below the free law's P(X_t in D): the lag
                # of the Gaussian re-fit that the bound corrects (docs/theory.md)
                "survivors_below_inside": float(np.max(fp.inside - fp.survivors)),
                "load_average": round(os.getloadavg()[0], 1),
            }
            rows.append(row)
            print(
                f"{label:22s} {model:6s}: sup gap {row['largest_gap']:.4f} at "
                f"{row['at_s']:.2f} s "
                f"(SE {row['se_at_gap']:.4f}); median theory {med_th} s, MC {med_mc} s; "
                f"P(T) {row['final_theory']:.3f} / {row['final_mc']:.3f}; cost {cost:.1f} s cpu "
                f"({cost / max(mix, 1e-9):.1f}x the mixture); survivors' figure up to "
                f"{row['survivors_below_inside']:.4f} below P(X_t in D)",
                flush=True,
            )
            if row["cost_ratio"] > 2.0:
                fails.append(f"{label} {model}: cost {row['cost_ratio']}x the mixture > 2x")
            if row["largest_gap"] > 0.02:
                fails.append(f"{label} {model}: sup gap {row['largest_gap']:.4f} > 0.02")
            both = med_th is not None and med_mc is not None
            late = both and abs(med_th - med_mc) > 0.1 + 1e-9  # type: ignore[operator]
            if (med_th is None) != (med_mc is None) or late:
                fails.append(f"{label} {model}: medians {med_th} / {med_mc} s")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "failures": fails}, indent=2) + "\n")
    for f in fails:
        print("target missed:", f)
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
