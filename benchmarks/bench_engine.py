# SPDX-License-Identifier: Apache-2.0
"""Benchmark of the batch engines on the Fig. 3 scenario (run on demand, not a test).

Compares, in one run on this machine, in path-steps per second:

* the raw rate of drawing standard normals (2 per path-step, PCG64, one core): the limit
  for anything that draws its own noise;
* a plain numpy baseline: one loop over steps, ``standard_normal`` for all paths each
  step from one generator (no per-path streams), the model's vectorised step function;
* ``simulate_ensemble`` (per-path streams, the reproducibility contract kept) with the
  ``numpy`` and the ``numba`` backend, 1 worker and all cores,

for both models, each the median of ``--repeat`` runs, with ratios to the baseline of
the same run; and (``--million``) the wall time and peak RSS of a 1 000 000-path run of
Fig. 3 (SDE model, numba backend, record_every=10) in a child process: main process and
largest worker.

    .venv/bin/python benchmarks/bench_engine.py [--paths 15000] [--repeat 3] [--million]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the checkout, not an installed copy

import numpy as np  # noqa: E402

from braitenberg_ros.engines import simulate_ensemble  # noqa: E402
from braitenberg_ros.engines.ensemble import _STEPS  # noqa: E402
from braitenberg_ros.model import load_scenario  # noqa: E402

SCENARIO = ROOT / "config" / "fig3_moments.yaml"


def baseline(scenario, n_paths: int, model: str) -> float:
    """Plain numpy: one generator, all paths' normals drawn each step; returns seconds."""
    step = _STEPS[model]
    m, h = scenario.model, scenario.step
    rng = np.random.default_rng(0)
    state = np.repeat(np.asarray(scenario.initial_pose, dtype=float)[:, None], n_paths, axis=1)
    s1 = np.zeros(n_paths)
    t0 = time.perf_counter()
    for _ in range(scenario.n_steps):
        xi = rng.standard_normal((2, n_paths))
        state = step(m, h, state, xi)
        s1 += state[2]  # the baseline also accumulates a statistic per step
    return time.perf_counter() - t0


def normals_seconds(n: int, chunk: int = 2**16) -> float:
    """Seconds to draw n standard normals (PCG64, one core) into a reused, warm buffer.

    (One call into a fresh n-sized array would mostly time page faults.)
    """
    rng = np.random.default_rng(0)
    out = np.empty(chunk)
    rng.standard_normal(out=out)
    t0 = time.perf_counter()
    for _ in range(n // chunk):
        rng.standard_normal(out=out)
    return (time.perf_counter() - t0) * n / (n // chunk * chunk)


def _cpu() -> float:
    """CPU seconds of this process and its reaped children (the pool's workers)."""
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + c.ru_utime + c.ru_stime


def timed(fn, *a, **kw) -> tuple[float, float]:
    """(wall, cpu) seconds of one call; for :func:`baseline` wall is its own loop time."""
    c0, t0 = _cpu(), time.perf_counter()
    out = fn(*a, **kw)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    return (out, cpu) if fn is baseline else (wall, cpu)


def median_of(repeat: int, fn, *a, **kw) -> tuple[float, float]:
    """Median wall and median CPU seconds of ``repeat`` calls."""
    runs = [timed(fn, *a, **kw) for _ in range(repeat)]
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--paths", type=int, default=15000)
    ap.add_argument("--repeat", type=int, default=3, help="runs per figure (median)")
    ap.add_argument("--million", action="store_true", help="also measure peak RSS of 1e6 paths")
    ap.add_argument("--skip-numpy-engine", action="store_true",
                    help="do not time the (slow) numpy backend of the engine")
    ap.add_argument("--child-million", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    scenario = load_scenario(SCENARIO)
    if args.child_million:
        t0 = time.perf_counter()
        simulate_ensemble(scenario, 1_000_000, "sde", record_every=10, backend="numba")
        dt = time.perf_counter() - t0
        self_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        child_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        print(json.dumps({"seconds": dt, "peak_rss_main_mb": self_kb / 1024,
                          "peak_rss_worker_mb": child_kb / 1024}))
        return
    n, steps = args.paths, scenario.n_steps
    ps = n * steps
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"scenario {SCENARIO.name}: {n} paths x {steps} steps = {ps:.3g} path-steps; "
          f"{cores} cores; median of {args.repeat}; load average {os.getloadavg()[0]:.2f}")
    simulate_ensemble(scenario, 4, "sde", workers=1, backend="numba")  # compile / load cache
    tn = statistics.median(normals_seconds(2 * ps) for _ in range(args.repeat))
    print(f"raw normal draws (2 per path-step): {ps / tn / 1e6:7.2f} M path-steps/s per core, "
          f"{cores * ps / tn / 1e6:7.2f} on {cores} cores  (the limit)")
    rows = []
    for model in ("sde", "sensor"):
        tb = median_of(args.repeat, baseline, scenario, n, model)
        res = {"baseline": tb}
        for backend in ("numpy", "numba"):
            if backend == "numpy" and args.skip_numpy_engine:
                continue
            for w in (1, cores):
                res[f"{backend} {w}w"] = median_of(args.repeat, simulate_ensemble, scenario, n,
                                                   model, workers=w, backend=backend)
        rows.append((model, res))
        tb_w, tb_c = tb
        print(f"{model:6s} baseline          {ps / tb_w / 1e6:6.2f} M path-steps/s wall, "
              f"{1e9 * tb_c / ps:6.1f} CPU-ns/path-step", flush=True)
        for k, (tw, tc) in res.items():
            if k != "baseline":
                print(f"{model:6s} engine {k:10s} {ps / tw / 1e6:6.2f} M path-steps/s wall "
                      f"({tb_w / tw:4.2f}x baseline), {1e9 * tc / ps:6.1f} CPU-ns/path-step "
                      f"({tb_c / tc:4.2f}x less CPU)", flush=True)
    if args.million:
        out = subprocess.run([sys.executable, __file__, "--child-million"], capture_output=True,
                             text=True, check=True)
        r = json.loads(out.stdout)
        print(f"1e6 paths (sde, numba, record_every=10, all cores): {r['seconds']:.1f} s "
              f"({1e6 * steps / r['seconds'] / 1e6:.1f} M path-steps/s), peak RSS main "
              f"{r['peak_rss_main_mb']:.0f} MB, largest worker {r['peak_rss_worker_mb']:.0f} MB")


if __name__ == "__main__":
    main()
