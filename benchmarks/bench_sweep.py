# SPDX-License-Identifier: Apache-2.0
"""Benchmark of ``braitenberg sweep`` on Dask against plain sequential runs (on demand).

Measured in one run on this machine, in path-steps per second.  The sequential run and
the Dask runs alternate ``--rounds`` times (the sequential one in a fresh child process)
and the medians are compared, so that a slow spell of this shared machine falls on both:

* **sequential**: the 16 points (Fig. 3, noise.sigma0 from 0.05 to 0.2) x ``--paths``
  one after another with ``simulate_ensemble(workers=2)`` (a process pool on both
  cores), also with ``write_report(plots=False)`` per point (what ``simulate
  --no-plots`` does), the sweep's own per-point work;
* **Dask, paths only**: the sweep's tasks (blocks of paths with their outcomes, the fixed
  merge tree) on a LocalCluster of 2 workers (started and warmed up before the clock
  starts) and of 1; the ratio to the plain sequential run is Dask's overhead (target
  >= 85 %), and 2 vs 1 workers the scaling;
* **sweep**: the whole :func:`~braitenberg_ros.sweeps.run_sweep`, which also builds each
  point's report (theory and three closures: at 15 000 paths this costs more than the
  paths), against the sequential run with the same report;
* **memory** (``--big N``): one point of N paths (default 10**7; record_every=10) on 2
  workers, the peak RSS of each worker (target < 2 GB, independent of N).

    .venv/bin/python benchmarks/bench_sweep.py [--paths 15000] [--big 10000000] [--quick]

``--quick`` runs a small version only to check that the script works.
"""

from __future__ import annotations

import argparse
import json
import logging
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the checkout, not an installed copy

import numpy as np  # noqa: E402

from braitenberg_ros.analysis import write_report  # noqa: E402
from braitenberg_ros.engines import simulate_ensemble  # noqa: E402
from braitenberg_ros.sweeps import parse_sweep, run_sweep  # noqa: E402
from braitenberg_ros.sweeps.store import plan_point  # noqa: E402

SCENARIO = ROOT / "config" / "fig3_moments.yaml"
log = logging.getLogger("bench_sweep")


def _spec(paths: int, points: int, record_every: int = 1):
    doc = {
        "scenario": str(SCENARIO),
        "paths": paths,
        "seed": 1,
        "record_every": record_every,
        "grid": {"noise.sigma0": [float(v) for v in np.linspace(0.05, 0.2, points)]},
    }
    return parse_sweep(doc, "bench-sweep", ROOT)


def _peak_rss_mb() -> float:
    """Peak resident set of this process, MB: VmHWM of /proc/self/status.

    Not ``getrusage().ru_maxrss``: Linux carries it across fork + exec, so a spawned
    worker would report its parent's peak.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def sequential(spec, report: bool) -> float:
    """Seconds for the points one after another on both cores (same seeds as the sweep)."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for i, point in enumerate(spec.points):
            plan = plan_point(spec, point)
            res = simulate_ensemble(
                plan.scenario,
                spec.paths,
                spec.model,
                plan.seed,
                workers=2,
                keep_paths=min(spec.keep_paths, spec.paths),
            )
            if report:
                write_report(res, Path(tmp) / str(i), plots=False)
    return time.perf_counter() - t0


def swept(spec, client) -> float:
    """Seconds for the sweep on ``client``'s cluster (into a fresh directory)."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run_sweep(spec, Path(tmp) / "out", client=client, plots=False)
        return time.perf_counter() - t0


def swept_paths_only(spec, client, outcomes: bool = True) -> float:
    """Seconds for the sweep's Dask part alone: the block tasks and merge trees, no report.

    The same tasks as :func:`run_sweep` submits (blocks with the outcomes, the fixed merge
    tree), each root fetched as it completes (as :func:`run_sweep` does; gathering them all
    at the end would add the transfer of every point's kept paths, ~0.2 GB, after the last
    task); the per-point report (theory, three closures) that
    ``run_sweep`` adds is left out, so this is Dask's overhead on the paths.  With
    ``outcomes=False`` the blocks skip the per-path outcomes (which keep every trajectory of a
    leaf and scan it): exactly the work ``simulate_ensemble`` does, so the ratio to the
    sequential run is Dask's overhead alone.
    """
    from braitenberg_ros.engines.blocks import Outcomes, simulate_block
    from braitenberg_ros.engines.ensemble import resolve_backend
    from braitenberg_ros.sweeps.run import block_bounds, default_block_paths, merge_blocks

    backend = resolve_backend(None, spec.base)
    block = default_block_paths(spec.paths, sum(client.nthreads().values()))
    keep = min(spec.keep_paths, spec.paths)
    t0 = time.perf_counter()
    roots = []
    for rank, point in enumerate(spec.points):
        plan = plan_point(spec, point)
        level = [
            client.submit(
                simulate_block,
                plan.scenario,
                spec.model,
                plan.seed,
                a,
                b,
                plan.grid,
                plan.outcomes if outcomes else Outcomes(),
                keep,
                backend,
                priority=-rank,
                pure=False,
            )
            for a, b in block_bounds(spec.paths, block)
        ]
        while len(level) > 1:
            nxt = [
                client.submit(merge_blocks, level[i], level[i + 1], priority=-rank, pure=False)
                for i in range(0, len(level) - 1, 2)
            ]
            level = nxt + ([level[-1]] if len(level) % 2 else [])
        roots.append(level[0])
    from distributed import as_completed

    for fut in as_completed(roots):  # as run_sweep does: each point fetched as it completes
        fut.result()
        fut.release()
    return time.perf_counter() - t0


def _baseline(args: argparse.Namespace, report: bool) -> float:
    """Seconds of :func:`sequential` in a fresh process with no threads.

    Here it could not fork its pool once a Dask client's threads exist (it would spawn
    workers that compile their kernels per point), and the measurements alternate with the
    Dask ones; the child's start-up (imports, kernels) is not timed.
    """
    cmd = [
        sys.executable,
        __file__,
        "--baseline",
        "--paths",
        str(args.paths),
        "--points",
        str(args.points),
    ] + (["--report"] if report else [])
    done = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return float(json.loads(done.stdout.strip().splitlines()[-1])["seconds"])


def _median(values: list[float]) -> float:
    return float(np.median(values))


def main() -> None:
    """Run the measurements and print them (and ``--json``)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--paths", type=int, default=15000)
    ap.add_argument("--points", type=int, default=16)
    ap.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="alternations of the sequential run and the Dask run (medians)",
    )
    ap.add_argument(
        "--big", type=int, default=10_000_000, help="paths of the memory point (0: skip it)"
    )
    ap.add_argument("--quick", action="store_true", help="small sizes: check the script works")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    ap.add_argument("--baseline", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--report", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.quick:
        args.paths, args.points, args.big, args.rounds = 1024, 4, 20_000, 1
    spec = _spec(args.paths, args.points)
    warm = _spec(2048, 2)  # the same kernels and array layouts as the measured points
    if args.baseline:  # the child of _baseline
        sequential(warm, False)
        print(json.dumps({"seconds": sequential(spec, args.report)}))
        return
    steps = spec.paths * len(spec.points) * spec.base.n_steps
    out: dict[str, float] = {"path_steps": steps, "rounds": args.rounds}
    from distributed import Client, LocalCluster

    def cluster(n: int) -> tuple[LocalCluster, Client]:
        c = LocalCluster(
            n_workers=n, threads_per_worker=1, dashboard_address=":0", silence_logs=logging.ERROR
        )
        cl = Client(c)
        swept(warm, cl)  # numba kernels loaded in every worker
        return c, cl

    # 2 workers: the sequential run and the Dask runs alternate, round by round
    seq, q2, p2 = [], [], []
    c2, cl2 = cluster(2)
    try:
        for _ in range(args.rounds):
            seq.append(_baseline(args, report=False))
            q2.append(swept_paths_only(spec, cl2, outcomes=False))
            p2.append(swept_paths_only(spec, cl2))
            log.info(
                "round: sequential %.2f s, Dask same work %.2f s, with outcomes %.2f s",
                seq[-1],
                q2[-1],
                p2[-1],
            )
        t_seq_rep = _baseline(args, report=True)
        t2 = swept(spec, cl2)
        if args.big:
            big = _spec(args.big, 1, record_every=10)
            cl2.restart()  # fresh workers: their peak RSS is the big point's
            swept(warm, cl2)
            t0 = time.perf_counter()
            swept(big, cl2)
            out["big_point_paths"] = args.big
            out["big_point_seconds"] = time.perf_counter() - t0
            rss = cl2.run(_peak_rss_mb)
            for i, v in enumerate(sorted(rss.values())):
                out[f"big_point_worker{i}_peak_rss_mb"] = v
            out["client_peak_rss_mb"] = _peak_rss_mb()
    finally:
        cl2.close()
        c2.close()
    c1, cl1 = cluster(1)  # alone: an idle second cluster would share the cores
    try:
        q1 = swept_paths_only(spec, cl1, outcomes=False)
        p1 = swept_paths_only(spec, cl1)
        t1 = swept(spec, cl1)
    finally:
        cl1.close()
        c1.close()
    t_seq, tq2, tp2 = _median(seq), _median(q2), _median(p2)
    out |= {
        "dask_same_work_2_workers_path_steps_per_s": steps / tq2,
        "ratio_dask_same_work_2_to_sequential (target >= 0.85)": t_seq / tq2,
        "ratio_dask_same_work_per_round": [a / b for a, b in zip(seq, q2, strict=True)],
        "scaling_same_work_2_over_1": q1 / tq2,
        "dask_paths_only_2_workers_path_steps_per_s": steps / tp2,
        "dask_paths_only_1_worker_path_steps_per_s": steps / p1,
        "ratio_dask_paths_with_outcomes_2_to_sequential": t_seq / tp2,
        "scaling_paths_only_2_over_1": p1 / tp2,
        "sequential_path_steps_per_s": steps / t_seq,
        "sequential_per_round_path_steps_per_s": [steps / t for t in seq],
        "sequential_with_report_path_steps_per_s": steps / t_seq_rep,
        "sweep_2_workers_path_steps_per_s": steps / t2,
        "sweep_1_worker_path_steps_per_s": steps / t1,
        "ratio_sweep2_to_sequential": t_seq / t2,
        "ratio_sweep2_to_sequential_with_report": t_seq_rep / t2,
        "throughput_per_worker_1": steps / t1,
        "throughput_per_worker_2": steps / t2 / 2,
        "scaling_2_over_1": t1 / t2,
    }
    for k, v in out.items():
        if isinstance(v, list):
            print(f"{k:45s} " + ", ".join(f"{x:,.3f}" for x in v))
        else:
            print(f"{k:45s} {v:,.3f}" if isinstance(v, float) else f"{k:45s} {v:,}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for noisy in ("distributed", "tornado", "bokeh"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    main()
