"""Benchmark of the batch engines on the Fig. 3 scenario (run on demand, not a test).

Compares, in one run on this machine:

* the raw rate of drawing standard normals (2 per path-step): the limit;
* a plain numpy baseline: one loop over steps, ``standard_normal`` for all paths each
  step from one generator (no per-path streams), the same vectorised step function;
* ``simulate_ensemble`` (per-path streams, the reproducibility contract kept, all cores),

for both models, in path-steps per second, and the peak memory of a 1 000 000-path
run in a child process (``--million``).

    .venv/bin/python benchmarks/bench_engine.py [--paths 15000] [--million]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.engines.ensemble import _STEPS
from braitenberg_ros.model import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "config" / "fig3_moments.yaml"


def baseline(scenario, n_paths: int, model: str) -> float:
    """Plain numpy: one generator, all paths' normals drawn each step; returns seconds."""
    step = _STEPS[model]
    stim, conn, noise, veh, h = (scenario.stimulus, scenario.connection, scenario.noise,
                                 scenario.vehicle, scenario.step)
    rng = np.random.default_rng(0)
    x0, y0, th0 = scenario.initial_pose
    x, y, th = np.full(n_paths, x0), np.full(n_paths, y0), np.full(n_paths, th0)
    s1 = np.zeros(n_paths)
    t0 = time.perf_counter()
    for _ in range(scenario.n_steps):
        xi = rng.standard_normal((2, n_paths))
        x, y, th = step(stim, conn, noise, veh, h, x, y, th, xi[0], xi[1])
        s1 += th  # the baseline also accumulates a statistic per step
    return time.perf_counter() - t0


def normals_rate(n: int) -> float:
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    rng.standard_normal(n)
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--paths", type=int, default=15000)
    ap.add_argument("--million", action="store_true", help="also measure peak RSS of 1e6 paths")
    ap.add_argument("--child-million", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    scenario = load_scenario(SCENARIO)
    if args.child_million:
        t0 = time.perf_counter()
        simulate_ensemble(scenario, 1_000_000, "sde", record_every=10)
        dt = time.perf_counter() - t0
        self_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        child_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        print(json.dumps({"seconds": dt, "peak_rss_main_mb": self_kb / 1024,
                          "peak_rss_worker_mb": child_kb / 1024}))
        return
    n, steps = args.paths, scenario.n_steps
    ps = n * steps
    print(f"scenario {SCENARIO.name}: {n} paths x {steps} steps = {ps:.3g} path-steps")
    rate_normals = normals_rate(2 * ps) / 2
    print(f"raw normal draws (2 per path-step): {rate_normals / 1e6:8.2f} M path-steps/s  (limit)")
    for model in ("sde", "sensor"):
        tb = baseline(scenario, n, model)
        t0 = time.perf_counter()
        simulate_ensemble(scenario, n, model)
        te = time.perf_counter() - t0
        t0 = time.perf_counter()
        simulate_ensemble(scenario, n, model, workers=1)
        t1 = time.perf_counter() - t0
        print(f"{model:6s} baseline {ps / tb / 1e6:6.2f} M/s | engine 1 worker {ps / t1 / 1e6:6.2f} M/s "
              f"({tb / t1:4.2f}x) | engine all cores {ps / te / 1e6:6.2f} M/s ({tb / te:4.2f}x baseline)")
    if args.million:
        out = subprocess.run([sys.executable, __file__, "--child-million"], capture_output=True,
                             text=True, check=True)
        r = json.loads(out.stdout)
        print(f"1e6 paths (sde, record_every=10): {r['seconds']:.1f} s, peak RSS main "
              f"{r['peak_rss_main_mb']:.0f} MB, largest worker {r['peak_rss_worker_mb']:.0f} MB")


if __name__ == "__main__":
    main()
