# SPDX-License-Identifier: Apache-2.0
"""Memory a batch ensemble job needs, estimated and checked before it starts.

``simulate_ensemble`` keeps O(time rows) statistics per batch and the kept paths, and a
small list entry per batch of paths; nothing grows with paths x times (engines/ensemble.py).
A job too large for the machine used to run for many seconds and end in a MemoryError
traceback (issue 11, item 7: ``--paths 1e12``); :func:`check_memory` refuses it at once
with the memory it would need.
"""

from __future__ import annotations

import math
import os

__all__ = ["available_bytes", "check_memory", "ensemble_bytes"]

#: Bytes of statistics per recorded time row: mean (3), m2 (3x3), two complex circular
#: moments (EnsembleStats) plus the numba kernel's shift and sums (3 + 13), float64.
_ROW_BYTES = 8 * (3 + 9 + 4) + 8 * (3 + 13)
#: Bytes per batch of paths: its bounds, arguments, future and statistics header.
_BATCH_BYTES = 2048
#: Per worker process: its noise buffers (~2048 paths x 50 steps x 3 buffers) and the
#: interpreter with numpy, scipy and numba imported.
_WORKER_BYTES = 8 * 2**20 + 150 * 2**20
_PATHS_PER_BATCH = 2048


def ensemble_bytes(
    n_steps: int, n_paths: int, record_every: int = 1, keep_paths: int = 0, workers: int = 1
) -> int:
    """Estimate the peak memory of ``simulate_ensemble`` plus its report, in bytes.

    Parameters
    ----------
    n_steps : int
        Steps per path (duration / h).
    n_paths : int
        Paths.
    record_every : int
        Recorded every r-th step: rows = n_steps / r + 2.
    keep_paths : int
        Paths kept in full (x, y, theta per row), held twice while they are concatenated.
    workers : int
        Processes; each holds one batch's statistics and buffers.

    Returns
    -------
    int
        A lower-bound estimate: rows x (3 + 2 workers) x statistics row (total, merge and
        report copies, and each worker's batch) + 48 B x kept paths x rows + 2 kB per batch
        + 158 MiB per worker.
    """
    rows = n_steps // max(1, record_every) + 2
    batches = math.ceil(n_paths / _PATHS_PER_BATCH)
    workers = max(1, min(workers, batches))
    return (rows * _ROW_BYTES * (3 + 2 * workers) + 2 * 24 * min(keep_paths, n_paths) * rows
            + _BATCH_BYTES * batches + _WORKER_BYTES * workers)


def available_bytes() -> int | None:
    """Memory available to a new job: ``MemAvailable`` of /proc/meminfo, else physical RAM."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def check_memory(need: int, what: str) -> None:
    """Raise ``MemoryError`` with a message if ``need`` bytes exceed what is available.

    ``what`` names the job's arguments for the message (e.g. ``"--paths 1000000000000"``).
    Nothing is raised when the available memory cannot be read.
    """
    avail = available_bytes()
    if avail is not None and need > avail:
        raise MemoryError(
            f"{what}: the job needs about {need / 1e9:.3g} GB of memory and "
            f"{avail / 1e9:.3g} GB are available; use fewer paths, a larger --record-every "
            "or fewer --keep-paths"
        )
