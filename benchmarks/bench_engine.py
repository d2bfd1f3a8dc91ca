# SPDX-License-Identifier: Apache-2.0
"""Benchmark of the batch engines on the Fig. 3 scenario (run on demand, not a test).

Measures, in one run on this machine, in path-steps per second (rounds interleaved:
every figure in each round, medians over ``--repeat`` rounds, so a change of load
affects all of them alike):

* the limit: drawing the same normals (2 per path-step, each path's own PCG64 stream)
  the fastest way the package knows -- the kernels' own draws
  (:func:`~braitenberg_ros.engines.pcg64_normals.draw_step`, chunks of
  ``KERNEL_CHUNK_PATHS`` paths in lock step, SIMD over the paths), with nothing
  else done per step; on 1 core and on all cores (one thread per core, each drawing
  its share of the chunks), both measured;
* the compiled per-path draws (:func:`~braitenberg_ros.engines.pcg64_normals.fill_chunk`,
  one path's whole block at a time) and numpy's own ``standard_normal`` (one generator,
  warm buffer), for comparison;
* what the cores deliver: a register-only integer chain and SIMD multiply-adds on an
  L1-resident array, on 1 thread and on one thread per core (each thread the work of
  one): the wall scaling is the share of the cores this process gets (the load of
  other processes), the CPU time per unit of work whether the threads slow each other
  (e.g. vCPUs that are SMT siblings on the host) -- what caps the engine's 1 -> all
  cores scaling besides the engine itself;
* a plain numpy baseline: one loop over steps, ``standard_normal`` for all paths each
  step from one generator (no per-path streams), the model's vectorised step function;
* ``simulate_ensemble`` (per-path streams, the reproducibility contract kept) with the
  ``numba`` backend (and, unless ``--skip-numpy-engine``, the ``numpy`` one) on 1 worker
  and on all cores,

for both models, and prints for the engine: the fraction of the limit on 1 and on all
cores, the scaling from 1 worker to all cores (with the limit's own scaling beside it)
and the ratio to the baseline, all from the same run, with the CPU time per path-step
of each (all threads and processes; on a loaded machine the CPU time still measures the
cost, when the wall time no longer does).  ``--million`` adds the wall time
and peak RSS of a 1 000 000-path run of Fig. 3 (SDE model, numba backend,
record_every=10) in a child process.

    .venv/bin/python benchmarks/bench_engine.py [--paths 15000] [--repeat 3] [--million]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the checkout, not an installed copy

import numba  # noqa: E402
import numpy as np  # noqa: E402

from braitenberg_ros.engines import batches, pcg64_normals, simulate_ensemble  # noqa: E402
from braitenberg_ros.engines.streams import BatchStreams  # noqa: E402
from braitenberg_ros.model import load_scenario  # noqa: E402
from braitenberg_ros.model.enums import ModelKind  # noqa: E402

SCENARIO = ROOT / "config" / "fig3_moments.yaml"


def baseline(scenario, n_paths: int, model: str) -> float:
    """Plain numpy: one generator, all paths' normals drawn each step; returns seconds."""
    step = batches.STEP_FUNCTIONS[ModelKind(model)]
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


@numba.njit(nogil=True)
def _draw_only(words, kk):  # type: ignore[no-untyped-def]
    """Draw ``kk`` steps of a chunk of paths as the kernels do, and nothing else."""
    n = words.shape[0]
    sh, sl = words[:, 0].copy(), words[:, 1].copy()
    ih, il = words[:, 2].copy(), words[:, 3].copy()
    xr, xl = np.empty(n), np.empty(n)
    rr, bad = np.empty(n, np.uint64), np.empty(n, np.bool_)
    hits = np.zeros(2, np.int64)
    total = 0.0
    for _ in range(kk):
        pcg64_normals.draw_step(sh, sl, ih, il, xr, xl, hits, rr, bad)
        total += xr[0] + xl[n - 1]  # keeps the draws alive
    return total


@numba.njit(nogil=True)
def _chain(n):  # type: ignore[no-untyped-def]
    """One dependent integer chain (xorshift): latency-bound, no memory, no SIMD."""
    x = np.uint64(88172645463325252)
    for _ in range(n):
        x ^= x << np.uint64(13)
        x ^= x >> np.uint64(7)
        x ^= x << np.uint64(17)
    return x


@numba.njit(nogil=True)
def _simd(a, reps):  # type: ignore[no-untyped-def]
    """Independent multiply-adds over an L1-resident array: SIMD-throughput-bound."""
    for _ in range(reps):
        for j in range(a.shape[0]):
            a[j] = a[j] * 0.999999 + 1e-7
    return a[0]


def cores_seconds(kind: str, threads: int) -> float:
    """Wall seconds of ``threads`` threads each doing the same work (``chain`` or ``simd``).

    On ``threads`` free cores the wall time equals one thread's: the wall scaling
    threads x t(1) / t(threads) says how much of the cores this process gets, the CPU
    time per unit of work whether the threads slow each other down (shared execution
    units of SMT siblings, frequency) -- for register-only work, not memory.
    """

    def one(_: int) -> None:
        if kind == "chain":
            _chain(30_000_000)
        else:
            _simd(np.ones(2048), 60_000)

    t0 = time.perf_counter()
    with cf.ThreadPoolExecutor(threads) as pool:
        list(pool.map(one, range(threads)))
    return time.perf_counter() - t0


def limit_seconds(seed: int, n_paths: int, n_steps: int, threads: int) -> float:
    """Wall seconds to draw all paths' normals by :func:`_draw_only`, chunk by chunk."""
    words = BatchStreams(seed, 0, n_paths).states(0, n_paths)
    C = batches.KERNEL_CHUNK_PATHS
    chunks = [words[a : a + C].copy() for a in range(0, n_paths, C)]

    def share(i: int) -> None:
        for w in chunks[i::threads]:
            _draw_only(w, n_steps)

    t0 = time.perf_counter()
    if threads == 1:
        share(0)
    else:
        with cf.ThreadPoolExecutor(threads) as pool:
            list(pool.map(share, range(threads)))
    return time.perf_counter() - t0


def fill_seconds(seed: int, n_paths: int, n_steps: int) -> float:
    """Wall seconds of the per-path compiled draws (fill_chunk) into a reused buffer."""
    streams = BatchStreams(seed, 0, n_paths)
    K, C = 1000, 64
    raw = np.empty((C, K, 2))
    t0 = time.perf_counter()
    for k0 in range(0, n_steps, K):
        for a in range(0, n_paths, C):
            streams.fill_chunk(a, min(a + C, n_paths), raw, min(K, n_steps - k0))
    return time.perf_counter() - t0


def numpy_seconds(n: int, chunk: int = 2**16) -> float:
    """Seconds to draw n standard normals with numpy (one PCG64) into a warm buffer."""
    rng = np.random.default_rng(0)
    out = np.empty(chunk)
    rng.standard_normal(out=out)
    t0 = time.perf_counter()
    for _ in range(n // chunk):
        rng.standard_normal(out=out)
    return (time.perf_counter() - t0) * n / (n // chunk * chunk)


def engine_seconds(scenario, n: int, model: str, workers: int, backend: str) -> float:
    """Wall seconds of one ``simulate_ensemble`` call (default batches and record step)."""
    t0 = time.perf_counter()
    simulate_ensemble(scenario, n, model, workers=workers, backend=backend)
    return time.perf_counter() - t0


def _cpu() -> float:
    """CPU seconds of this process (all its threads) and its reaped children."""
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + c.ru_utime + c.ru_stime


def rounds(
    runs: dict[str, Callable[[], float]],
    repeat: int,
) -> tuple[dict[str, float], dict[str, float]]:
    """Median wall and CPU seconds of each run over ``repeat`` interleaved rounds.

    A B C A B C ...; wall is what each run reports (the baseline times its loop only),
    CPU is that of the whole call, all threads and processes.
    """
    wall: dict[str, list[float]] = {k: [] for k in runs}
    cpu: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(repeat):
        for k, f in runs.items():
            c0 = _cpu()
            wall[k].append(f())
            cpu[k].append(_cpu() - c0)
            print(".", end="", flush=True, file=sys.stderr)
    print(file=sys.stderr)
    return (
        {k: statistics.median(v) for k, v in wall.items()},
        {k: statistics.median(v) for k, v in cpu.items()},
    )


def million() -> None:
    """Run the 1e6-path child; print its wall time and peak RSS as JSON."""
    scenario = load_scenario(SCENARIO)
    t0 = time.perf_counter()
    simulate_ensemble(scenario, 1_000_000, "sde", record_every=10, backend="numba")
    dt = time.perf_counter() - t0
    self_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"seconds": dt, "peak_rss_mb": self_kb / 1024}))


def report(
    t: dict[str, float], c: dict[str, float], ps: int, cores: int, models: list[str]
) -> None:
    """Print the rates and the ratios of one run (wall; CPU-ns per path-step beside)."""
    rate = {k: ps / v / 1e6 for k, v in t.items()}  # M path-steps/s, wall
    cns = {k: 1e9 * v / ps for k, v in c.items()}  # CPU-ns per path-step, all threads
    for kind, what in (("chain", "integer chain"), ("simd", "SIMD multiply-adds")):
        w1, wc = t[f"{kind} 1"], t[f"{kind} {cores}"]
        print(
            f"cores: {what} on {cores} threads (each the work of 1): wall scaling "
            f"{cores * w1 / wc:4.2f}x, CPU time per unit of work "
            f"{c[f'{kind} {cores}'] / cores / c[f'{kind} 1']:4.2f}x 1 thread's"
        )
    l1, lc = rate["limit 1"], rate[f"limit {cores}"]
    print(
        f"limit (the kernels' draws only): {l1:7.1f} M path-steps/s on 1 core "
        f"({1e3 / l1:5.2f} ns per path-step, {cns['limit 1']:5.2f} CPU-ns), {lc:7.1f} on "
        f"{cores} cores ({lc / l1:4.2f}x 1 core, {cns[f'limit {cores}']:5.2f} CPU-ns)"
    )
    print(
        f"compiled per-path draws (fill_chunk): {rate['fill_chunk']:7.1f} M path-steps/s "
        f"({cns['fill_chunk']:5.2f} CPU-ns); numpy standard_normal: "
        f"{rate['numpy normals']:7.1f} ({cns['numpy normals']:5.2f} CPU-ns), on 1 core"
    )
    for model in models:
        b = rate[f"{model} baseline"]
        print(
            f"{model:6s} plain numpy baseline   {b:7.1f} M path-steps/s "
            f"({cns[f'{model} baseline']:5.2f} CPU-ns)"
        )
        for backend in ("numpy", "numba"):
            if f"{model} {backend} 1" not in rate:
                continue
            k1, kc = f"{model} {backend} 1", f"{model} {backend} {cores}"
            r1, rc = rate[k1], rate[kc]
            print(
                f"{model:6s} engine {backend:5s} 1 worker  {r1:7.1f} M path-steps/s "
                f"({1e3 / r1:5.2f} ns per path-step, {r1 / l1:4.0%} of the limit, "
                f"{r1 / b:5.2f}x baseline); {cns[k1]:5.2f} CPU-ns "
                f"({cns['limit 1'] / cns[k1]:4.0%} of the limit's)"
            )
            print(
                f"{model:6s} engine {backend:5s} {cores} workers {rc:7.1f} M path-steps/s "
                f"({rc / lc:4.0%} of the limit on {cores} cores, {rc / b:5.2f}x baseline); "
                f"1 -> {cores} workers {rc / r1:4.2f}x (the limit: {lc / l1:4.2f}x); "
                f"{cns[kc]:5.2f} CPU-ns"
            )


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--paths", type=int, default=15000)
    ap.add_argument("--repeat", type=int, default=3, help="interleaved rounds (median)")
    ap.add_argument("--million", action="store_true", help="also measure peak RSS of 1e6 paths")
    ap.add_argument(
        "--skip-numpy-engine",
        action="store_true",
        help="do not time the (slow) numpy backend of the engine",
    )
    ap.add_argument("--models", default="sde,sensor", help="comma-separated")
    ap.add_argument("--child-million", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_million:
        million()
        return
    assert pcg64_normals.FAST_NORMALS, "the compiled draws failed their import check"
    scenario = load_scenario(SCENARIO)
    n, steps = args.paths, scenario.n_steps
    ps = n * steps
    models = args.models.split(",")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    cores = cores or 1
    print(
        f"scenario {SCENARIO.name}: {n} paths x {steps} steps = {ps:.3g} path-steps; "
        f"{cores} cores; median of {args.repeat} interleaved rounds; load average "
        f"{os.getloadavg()[0]:.2f}"
    )
    simulate_ensemble(scenario, 4, "sde", workers=1, backend="numba")  # compile / load cache
    _draw_only(BatchStreams(0, 0, 8).states(0, 8).copy(), 2)
    _chain(2)
    _simd(np.ones(8), 1)
    runs: dict[str, Callable[[], float]] = {
        "chain 1": lambda: cores_seconds("chain", 1),
        f"chain {cores}": lambda: cores_seconds("chain", cores),
        "simd 1": lambda: cores_seconds("simd", 1),
        f"simd {cores}": lambda: cores_seconds("simd", cores),
        "limit 1": lambda: limit_seconds(scenario.seed, n, steps, 1),
        f"limit {cores}": lambda: limit_seconds(scenario.seed, n, steps, cores),
        "fill_chunk": lambda: fill_seconds(scenario.seed, n, steps),
        "numpy normals": lambda: numpy_seconds(2 * ps),
    }
    for model in models:
        runs[f"{model} baseline"] = lambda m=model: baseline(scenario, n, m)
        for backend in ("numpy", "numba"):
            if backend == "numpy" and args.skip_numpy_engine:
                continue
            for w in sorted({1, cores}):
                runs[f"{model} {backend} {w}"] = lambda m=model, b=backend, w=w: engine_seconds(
                    scenario, n, m, w, b
                )
    t, c = rounds(runs, args.repeat)
    report(t, c, ps, cores, models)
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    if args.million:
        out = subprocess.run(
            [sys.executable, __file__, "--child-million"],
            capture_output=True,
            text=True,
            check=True,
        )
        r = json.loads(out.stdout)
        print(
            f"1e6 paths (sde, numba, record_every=10, all cores): {r['seconds']:.1f} s "
            f"({1e6 * steps / r['seconds'] / 1e6:.1f} M path-steps/s), peak RSS "
            f"{r['peak_rss_mb']:.0f} MB (one process; the workers are threads)"
        )


if __name__ == "__main__":
    main()
