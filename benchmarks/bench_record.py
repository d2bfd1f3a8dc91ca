# SPDX-License-Identifier: Apache-2.0
"""Benchmark of the kernel's record step: its 28 shifted sums with and without reassociation.

``kernels.record_sums`` adds, per recorded grid time, 28 sums over a chunk of paths (the
module docstring of :mod:`braitenberg_ros.engines.kernels` lists them).  Compiled with
``fastmath=False`` every sum is one serial chain of additions; with ``{"reassoc"}`` LLVM
vectorises them over the paths (the result then depends on the number of paths and the
data, not on memory alignment: ``test_recorded_sums_do_not_depend_on_memory_alignment``).
This compiles the same Python function both ways and times them interleaved, in ns per
path and record (the engine records every step at ``record_every`` 1).

    .venv/bin/python benchmarks/bench_record.py [--paths 1875] [--repeat 7]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the checkout, not an installed copy

import numba as nb  # noqa: E402
import numpy as np  # noqa: E402

from braitenberg_ros.engines import kernels  # noqa: E402


def _looped(record):  # type: ignore[no-untyped-def]
    @nb.njit
    def loop(reps, x, y, th, c, s, ref, acc, kept):  # type: ignore[no-untyped-def]
        for r in range(reps):
            record(r % ref.shape[0], x, y, th, c, s, ref, acc, kept, True)

    return loop


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--paths",
        type=int,
        default=1875,
        help="paths per chunk (Fig. 3: 1 875, a batch in one chunk)",
    )
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    py = kernels.record_sums.py_func
    variants = {
        "serial (fastmath=False)": nb.njit(nogil=True, error_model="numpy")(py),
        "reassociated (the kernel's)": kernels.record_sums,
    }
    n, reps, rows = args.paths, 20_000, 1001
    rng = np.random.default_rng(0)
    x, y, th = rng.normal(size=(3, n))
    c, s = np.cos(th), np.sin(th)
    loops = {k: _looped(f) for k, f in variants.items()}

    def fresh():  # type: ignore[no-untyped-def]
        return (
            x,
            y,
            th,
            c,
            s,
            np.zeros((rows, 3)),
            np.zeros((rows, kernels.ACC_WIDTH)),
            np.empty((0, rows, 3)),
        )

    for loop in loops.values():
        loop(10, *fresh())  # compile
    times: dict[str, list[float]] = {k: [] for k in loops}
    for _ in range(args.repeat):
        for k, loop in loops.items():
            a = fresh()
            t0 = time.perf_counter()
            loop(reps, *a)
            times[k].append(time.perf_counter() - t0)
    base = statistics.median(times["serial (fastmath=False)"])
    for k, v in times.items():
        m = statistics.median(v)
        print(
            f"{k:28s} {1e9 * m / (reps * n):6.2f} ns per path and record  "
            f"({base / m:.2f}x the serial one)"
        )


if __name__ == "__main__":
    main()
