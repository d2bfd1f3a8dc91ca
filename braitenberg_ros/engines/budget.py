# SPDX-License-Identifier: Apache-2.0
"""Memory a batch ensemble job needs, estimated and checked before it starts.

``simulate_ensemble`` keeps O(time rows) statistics per batch and the kept paths, and a
small list entry per batch of paths; nothing grows with paths x times (engines/ensemble.py).
A job too large for the machine used to run for many seconds and end in a MemoryError
traceback (issue 11, item 7: ``--paths 1e12``); :func:`check_memory` refuses it at once
with the memory it would need.  :func:`theory_bytes` and :func:`sweep_bytes` size the
other jobs that grow with their input (``theory --step``, ``sweep``), so that every
command says what a job needs before it starts and refuses what cannot fit.
"""

from __future__ import annotations

import math
import os

__all__ = [
    "RUN_STEP_BYTES",
    "TASK_BYTES",
    "SweepNeeds",
    "available_bytes",
    "check_memory",
    "ensemble_bytes",
    "gigabytes",
    "point_disk_bytes",
    "run_bag_bytes",
    "sweep_needs",
    "theory_bytes",
]

#: Bytes of statistics per recorded time row: mean (3), m2 (3x3), two complex circular
#: moments (EnsembleStats) plus the numba kernel's shift and sums (3 + 13), float64.
_ROW_BYTES = 8 * (3 + 9 + 4) + 8 * (3 + 13)
#: Bytes per batch of paths: its bounds, arguments, future and statistics header.
_BATCH_BYTES = 2048
#: Per worker process: its noise buffers (~2048 paths x 50 steps x 3 buffers) and the
#: interpreter with numpy, scipy and numba imported.
_WORKER_BYTES = 8 * 2**20 + 150 * 2**20
_PATHS_PER_BATCH = 2048
#: Per Dask task of a sweep, in the client and the scheduler together (its key, spec,
#: future, dependencies and state; distributed's docs: about 1 kB each side, rounded up).
TASK_BYTES = 4096
#: Per simulated step of a ROS run, in its bag: two sensor readings, a command, an
#: odometry message and a clock tick (measured: ~200 B with the default zstd chunks;
#: bounded here for any compression).
RUN_STEP_BYTES = 1024
#: Per recorded time row of a closure's solution: mean (3), covariance (9), components (1),
#: float64 / int64, held once while theory.csv is written from it.
_THEORY_ROW_BYTES = 8 * (3 + 9 + 1)
#: Per recorded time row of a stored sweep point on disk: moments.csv and theory.csv
#: (11 columns of ~20 characters) and stats.npz (the statistics row, float64).
_POINT_ROW_DISK = 2 * 11 * 20 + 8 * (3 + 9 + 9 + 9 + 4 + 2)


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
    return (
        rows * _ROW_BYTES * (3 + 2 * workers)
        + 2 * 24 * min(keep_paths, n_paths) * rows
        + _BATCH_BYTES * batches
        + _WORKER_BYTES * workers
    )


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


def gigabytes(n: float) -> str:
    """``n`` bytes in GB for a message: 3 significant digits, whole GB from 1 000 GB up."""
    gb = n / 1e9
    return f"{gb:.3g}" if gb < 1000 else f"{gb:,.0f}"


def check_memory(
    need: int,
    what: str,
    hint: str = "use fewer paths, a larger --record-every or fewer --keep-paths",
) -> None:
    """Raise ``MemoryError`` with a message if ``need`` bytes exceed what is available.

    ``what`` names the job's arguments for the message (e.g. ``"--paths 1000000000000"``),
    ``hint`` what to change.  Nothing is raised when the available memory cannot be read.
    """
    avail = available_bytes()
    if avail is not None and need > avail:
        raise MemoryError(
            f"{what}: the job needs about {gigabytes(need)} GB of memory and "
            f"{gigabytes(avail)} GB are available; {hint}"
        )


def theory_bytes(n_steps: int) -> int:
    """Estimate the peak memory of ``theory`` (one closure over ``n_steps`` steps), bytes.

    (n + 1) rows x (mean, covariance, components) x 2 (the solution and the interpolated
    copy written to theory.csv) + the interpreter (:data:`_WORKER_BYTES`).
    """
    return 2 * (int(n_steps) + 1) * _THEORY_ROW_BYTES + _WORKER_BYTES


def point_disk_bytes(n_steps: int, record_every: int = 1) -> int:
    """Estimate the disk space of one stored sweep point (bytes)."""
    rows = int(n_steps) // max(1, record_every) + 2
    return rows * _POINT_ROW_DISK + 16_384


class SweepNeeds:
    """What a sweep needs: work, tasks, memory here and per worker, disk (estimates).

    Attributes
    ----------
    points, paths, steps : int
        Points to compute, paths per point, steps per path (the longest point's).
    path_steps : int
        points x paths x steps: the work.
    tasks : int
        Dask tasks (blocks, merges and one report per point).
    client_bytes : int
        This process and the scheduler: the tasks (:data:`TASK_BYTES` each) and every
        point's time grid and stationary mask.
    worker_bytes : int
        One worker: a block's statistics and kept paths, a point's report
        (:func:`ensemble_bytes` of one block, plus :func:`theory_bytes`).
    disk_bytes : int
        The stored points (:func:`point_disk_bytes`).
    """

    def __init__(
        self,
        points: int,
        paths: int,
        steps: int,
        record_every: int,
        keep_paths: int,
        block_paths: int,
    ) -> None:
        self.points, self.paths, self.steps = int(points), int(paths), int(steps)
        rows = self.steps // max(1, record_every) + 2
        blocks = -(-self.paths // max(1, block_paths))
        self.path_steps = self.points * self.paths * self.steps
        self.tasks = self.points * (2 * blocks)
        self.client_bytes = self.tasks * TASK_BYTES + self.points * rows * 9 + _WORKER_BYTES
        self.worker_bytes = (
            ensemble_bytes(self.steps, min(self.paths, block_paths), record_every, keep_paths, 1)
            + theory_bytes(self.steps)
            - _WORKER_BYTES
        )
        self.disk_bytes = self.points * point_disk_bytes(self.steps, record_every)

    def describe(self) -> str:
        """One line for the log: the work and the memory and disk it needs."""
        return (
            f"{self.points} point(s) x {self.paths} paths x {self.steps} steps = "
            f"{self.path_steps:.3g} path-steps in {self.tasks} tasks; about "
            f"{gigabytes(self.client_bytes)} GB here, {gigabytes(self.worker_bytes)} GB per "
            f"worker, {gigabytes(self.disk_bytes)} GB on disk"
        )


def sweep_needs(
    points: int, paths: int, steps: int, record_every: int, keep_paths: int, block_paths: int
) -> SweepNeeds:
    """Return the :class:`SweepNeeds` of a sweep (see there)."""
    return SweepNeeds(points, paths, steps, record_every, keep_paths, block_paths)


def run_bag_bytes(episodes: int, n_steps: int) -> int:
    """Estimate (an upper bound) of the bag of ``run --episodes``: bytes on disk."""
    return int(episodes) * (int(n_steps) + 1) * RUN_STEP_BYTES + 65_536


#: Bytes ``analyze`` holds per odometry message of a bag: its CDR bytes (an Odometry with
#: both 6x6 covariances is 728 bytes), the stamp and decoded pose (32) and, for kept
#: episodes, the path row and its statistics' share (~100).
ANALYZE_ODOM_BYTES = 900


def analyze_bytes(odom_messages: int) -> int:
    """Estimate the memory ``analyze`` needs for a bag with ``odom_messages`` odometry [B]."""
    return int(odom_messages) * ANALYZE_ODOM_BYTES + 64 * 1024 * 1024
