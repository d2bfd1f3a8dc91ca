# SPDX-License-Identifier: Apache-2.0
"""Benchmark of the per-path normals of the numba backend (run on demand, not a test).

Times, interleaved in one run (A B C A B C ...; medians, as the machine may be shared),
in ns per standard normal, a chunk of ``--paths`` paths drawing ``--steps`` steps
(2 normals each):

* ``numpy raw``: one ``Generator.standard_normal(out=...)`` per path into a warm buffer,
  no state swap (the library's bare rate);
* ``numpy streams``: :class:`~braitenberg_ros.engines.streams.BatchStreams` with the
  compiled draws switched off (a state swap of a shared PCG64 per path, then numpy);
* ``compiled``: ``BatchStreams.fill_chunk`` through
  :mod:`~braitenberg_ros.engines.pcg64_normals` (one call for the chunk, path after
  path);
* ``kernels' draws``: :func:`~braitenberg_ros.engines.pcg64_normals.draw_step`, as the
  kernels draw: the chunk's paths in lock step, one step at a time, SIMD over the
  paths (the normals are not stored; the fastest way the package knows, the limit).

    .venv/bin/python benchmarks/bench_normals.py [--paths 128] [--steps 1000] [--repeat 41]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the checkout, not an installed copy

import numba  # noqa: E402
import numpy as np  # noqa: E402

from braitenberg_ros.engines import pcg64_normals, streams  # noqa: E402


@numba.njit(nogil=True)
def _lock_step(words, kk):  # type: ignore[no-untyped-def]
    """Draw ``kk`` steps of all paths of ``words`` (advanced in place) as the kernels do."""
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
    words[:, 0] = sh
    words[:, 1] = sl
    return total


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--paths", type=int, default=128)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=41, help="interleaved rounds (median)")
    args = ap.parse_args()
    n, k = args.paths, args.steps
    assert pcg64_normals.FAST_NORMALS, "the compiled draws failed their import check"
    fast = streams.BatchStreams(2**63 - 25, 0, n)
    pcg64_normals.FAST_NORMALS = False  # this BatchStreams draws through numpy
    slow = streams.BatchStreams(2**63 - 25, 0, n)
    pcg64_normals.FAST_NORMALS = True
    gen = np.random.default_rng(0)
    buf = np.empty((k, 2))
    raw = np.empty((n, k, 2))

    def numpy_raw() -> None:
        for _ in range(n):
            gen.standard_normal(out=buf)

    words = streams.BatchStreams(2**63 - 25, 0, n).states(0, n)
    runs = {
        "numpy raw": numpy_raw,
        "numpy streams": lambda: slow.fill_chunk(0, n, raw, k),
        "compiled": lambda: fast.fill_chunk(0, n, raw, k),
        "kernels' draws": lambda: _lock_step(words, k),
    }
    times: dict[str, list[float]] = {name: [] for name in runs}
    load0 = os.getloadavg()[0]
    for f in runs.values():
        f()  # warm
    for _ in range(args.repeat):
        for name, f in runs.items():
            t0 = time.perf_counter()
            f()
            times[name].append((time.perf_counter() - t0) * 1e9 / (2 * n * k))
    print(
        f"{n} paths x {k} steps x 2 normals per call; median of {args.repeat} interleaved "
        f"rounds; load average at the start {load0:.2f}"
    )
    ref = statistics.median(times["kernels' draws"])
    for name, v in times.items():
        med = statistics.median(v)
        print(
            f"{name:14s} {med:6.2f} ns/normal (min {min(v):5.2f}), "
            f"{med / ref:4.2f}x the kernels' draws"
        )
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
