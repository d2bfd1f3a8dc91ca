# SPDX-License-Identifier: Apache-2.0
"""Validate the moment closures against Monte Carlo on every shipped scenario (run on demand).

For each scenario in config/ and both models, simulates 15 000 paths (numba engine) per
seed, propagates every closure of that model's theory on the EM moment map, and applies
the in-band test of closures.md section 4 (covariances + 10 %, from t >= max(10 h,
0.1 s), z chosen as the reports choose it, from the scenario's own neighbour
correlations: analysis/band.py, docs/theory.md).
Prints a table of the time each closure stays in band, the
theory's wall time on this process's one core, and checks the targets of issue 7:

* Fig. 3 (three seeds, both models): mixture >= 7 s of 10;
* Fig. 2a >= 7 s, Fig. 2b >= 5 s, Fig. 4a the whole run, Fig. 4b >= 5 s of 20 (mixture);
* Fig. 3 with F = exp(-s) (``fig3_exponential``: sigma^2 / (c^2 h) = 1, lognormal wheel
  speeds in the sensor model; issue 16): mixture >= 8 s of 10, both models;
* no drift of the mixture's mean heading: |z| of mean_theta at the end below 2.5 (issue 16);
* the mixture on fig3_exponential within 1.5x the cpu time of the Gaussian sum there;
* no drift of the mixture's mean on sharper stimuli (issue 16 item 2, :data:`DRIFT_CASES`,
  SDE model, 20 s, three seeds): |z| of mean_x, mean_y and mean_theta below 2.5 at 10 s
  and at 20 s (``--drift`` runs only these);
* a 10 s mixture theory of Fig. 3 in <= 2 s of wall time (one core; on a loaded machine
  this figure is not meaningful, and the script says so when the load average is high).

Exit status 0 if every target is met, 1 otherwise.  ``--json FILE`` writes the results.

    .venv/bin/python benchmarks/validate_closures.py [--paths 15000] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # the theory's cost on one core
os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the checkout, not an installed copy

import numpy as np  # noqa: E402

from braitenberg_ros.analysis.report import band_correlations, ensemble_in_band  # noqa: E402
from braitenberg_ros.engines import simulate_ensemble  # noqa: E402
from braitenberg_ros.model import Scenario, load_scenario  # noqa: E402
from braitenberg_ros.theory import CLOSURES, closure_moments  # noqa: E402

log = logging.getLogger("validate_closures")

#: scenario -> (seeds, mixture target in s; None = the whole run)
TARGETS = {
    "fig3_moments": ((3, 101, 202), 7.0),
    "fig2a_additive": ((7,), 7.0),
    "fig2b_vanishing": ((7,), 5.0),
    "fig4a_gradient_up": ((11,), None),
    "fig4b_gradient_down": ((12, 13, 14), 5.0),
    "fig3_exponential": ((3, 101, 202), 8.0),
}
#: scenarios that are a shipped one with some keys changed: name -> (config, keys)
DERIVED = {
    "fig3_exponential": (
        "fig3_moments",
        {"connection.type": "exponential", "connection.a0": 1.0, "connection.scale": 1.0},
    ),
}
COST_TARGET_S = 2.0
#: the skewed mixture's cost over the Gaussian sum's on fig3_exponential (issue 16)
COST_RATIO_TARGET = 1.5


def _cost_pair(scn: Scenario, model: str, repeats: int = 3) -> tuple[float, float]:
    """Median cpu times of the mixture with and without the third cumulant, alternating."""
    times: dict[bool, list[float]] = {True: [], False: []}
    for _ in range(repeats):
        for skew in (False, True):
            t0 = time.process_time()
            closure_moments(scn, model, "mixture", skew=skew)
            times[skew].append(time.process_time() - t0)
    return float(np.median(times[True])), float(np.median(times[False]))


#: Sharper-stimulus scenarios on which the mixture's mean drifted (issue 16 item 2):
#: label -> (scenario, overrides); SDE model, :data:`DRIFT_SEEDS`, 20 s.
DRIFT_CASES = {
    "fig3 L=1 a1=3": ("fig3_moments", {"stimulus.length": 1.0, "connection.a1": 3.0}),
    "fig3 L=1 sigma0=0.3": ("fig3_moments", {"stimulus.length": 1.0, "noise.sigma0": 0.3}),
    "fig3 L=1.2 a1=2 sigma0=0.2": (
        "fig3_moments",
        {"stimulus.length": 1.2, "connection.a1": 2.0, "noise.sigma0": 0.2},
    ),
}
DRIFT_SEEDS = (3, 101, 202)
DRIFT_TIMES = (10.0, 20.0)
DRIFT_Z = 2.5


def drift_cases(paths: int, workers: int | None, rows: list, failures: list) -> None:
    """Run :data:`DRIFT_CASES`: the mixture's mean against the Monte Carlo at 10 s and 20 s."""
    for label, (name, over) in DRIFT_CASES.items():
        scn = load_scenario(ROOT / "config" / f"{name}.yaml", {"duration": 20.0, **over})
        t0 = time.process_time()
        sol = closure_moments(scn, "sde", "mixture")
        cpu = time.process_time() - t0
        for seed in DRIFT_SEEDS:
            st = simulate_ensemble(scn, paths, "sde", seed=seed, workers=workers).stats
            zs = {}
            for tt in DRIFT_TIMES:
                k = int(round(tt / scn.step))
                z = (sol.mean[k] - st.mean[k]) / st.mean_se[k]
                zs[f"{tt:g}"] = [round(float(v), 2) for v in z]
                for name_i, zi in zip(("mean_x", "mean_y", "mean_theta"), z, strict=True):
                    if not abs(zi) < DRIFT_Z:
                        failures.append(
                            f"drift {label} seed {seed}: mixture {name_i} at {tt:g} s "
                            f"{zi:+.2f} SE from the Monte Carlo"
                        )
            rows.append(
                {"drift_case": label, "seed": seed, "z_mean": zs, "mixture_cpu_s": round(cpu, 2)}
            )
            log.info(
                "drift %-28s seed %3d: z (x/y/theta) %s  (mixture %.1f s cpu, %d components)",
                label,
                seed,
                "  ".join(f"{t} s: " + "/".join(f"{v:+.2f}" for v in z) for t, z in zs.items()),
                cpu,
                int(sol.components[-1]),
            )


def main() -> int:
    """Run the validation; return the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--paths", type=int, default=15000, help="Monte Carlo paths per seed")
    ap.add_argument("--workers", type=int, default=None, help="engine worker processes")
    ap.add_argument("--scenarios", nargs="*", default=list(TARGETS), help="subset to run")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    ap.add_argument("--drift", action="store_true", help="only the drift cases (issue 16)")
    ap.add_argument("--no-drift", action="store_true", help="skip the drift cases")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    ncpu = os.cpu_count() or 1
    rows: list = []
    failures: list = []
    if args.drift:
        args.scenarios = []
    for name in args.scenarios:
        seeds, target = TARGETS[name]
        base, keys = DERIVED.get(name, (name, {}))
        scn = load_scenario(ROOT / "config" / f"{base}.yaml")
        if keys:
            scn = scn.replace(**keys)
        for model in ("sde", "sensor"):
            sols, walls = {}, {}
            for closure in CLOSURES:
                t0 = time.process_time()
                sols[closure] = closure_moments(scn, model, closure)
                walls[closure] = time.process_time() - t0
            for seed in seeds:
                ens = simulate_ensemble(scn, args.paths, model, seed=seed, workers=args.workers)
                st = ens.stats
                row = {"scenario": name, "model": model, "seed": seed, "paths": st.n}
                rho = band_correlations(ens)
                for closure, sol in sols.items():
                    r = ensemble_in_band(ens, sol, rho)
                    row[closure] = {
                        "time_in_band": r.time_in_band,
                        "entry": r.entry,
                        "cpu_s": round(walls[closure], 3),
                        "components": int(sol.components[-1]),
                        "saturated": sol.saturated,
                    }
                with np.errstate(divide="ignore", invalid="ignore"):
                    zt = float((sols["mixture"].mean[-1, 2] - st.mean[-1, 2]) / st.mean_se[-1, 2])
                row["mixture"]["z_mean_theta_end"] = round(zt, 3)
                if not abs(zt) < 2.5:
                    failures.append(
                        f"{name} {model} seed {seed}: mixture mean_theta at the end "
                        f"{zt:+.2f} SE from the Monte Carlo"
                    )
                rows.append(row)
                got = row["mixture"]["time_in_band"]
                need = scn.duration if target is None else target
                ok = (row["mixture"]["entry"] is None) if target is None else got >= need
                if not ok:
                    failures.append(
                        f"{name} {model} seed {seed}: mixture in band {got:g} s, target {need:g} s"
                    )
                log.info(
                    "%-20s %-6s seed %3d: %s",
                    name,
                    model,
                    seed,
                    "  ".join(
                        f"{c} {row[c]['time_in_band']:5.2f} s ({row[c]['entry'] or 'in band'}, "
                        f"{row[c]['cpu_s']:.2f} s cpu)"
                        for c in CLOSURES
                    ),
                )
            if name == "fig3_exponential":  # against the Gaussian sum on the same scenario
                skewed, plain = _cost_pair(scn, model)
                ratio = skewed / plain
                log.info(
                    "%s %s: mixture %.2f s cpu, %.2f x the Gaussian sum's %.2f s "
                    "(medians of 3, alternating)",
                    name,
                    model,
                    skewed,
                    ratio,
                    plain,
                )
                if ratio > COST_RATIO_TARGET:
                    failures.append(
                        f"{name} {model}: mixture {ratio:.2f} x the Gaussian sum's cost "
                        f"> {COST_RATIO_TARGET:g}"
                    )
            if name == "fig3_moments":
                cost = walls["mixture"]
                if cost > COST_TARGET_S:
                    failures.append(
                        f"fig3 {model}: mixture theory {cost:.2f} s cpu > {COST_TARGET_S:g} s"
                    )
    if not args.no_drift:
        drift_cases(args.paths, args.workers, rows, failures)
    if load > 0.75 * ncpu:
        log.warning(
            "load average %.1f on %d cores: the cpu times above are inflated by the "
            "other processes; measure cost on a quiet machine",
            load,
            ncpu,
        )
    if args.json:
        args.json.write_text(
            json.dumps({"load_average": load, "rows": rows, "failures": failures}, indent=2) + "\n"
        )
    for f in failures:
        log.error("target missed: %s", f)
    if not failures:
        log.info("every target met")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
