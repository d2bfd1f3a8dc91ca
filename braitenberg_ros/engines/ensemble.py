# SPDX-License-Identifier: Apache-2.0
"""Vectorised Euler--Maruyama ensembles of vehicle 3a (SDE model and sensor model).

Paths are simulated in batches (a batch axis, as in diffrax); each batch draws the
noise of its paths from their own streams (:func:`braitenberg_ros.model.rng.stream`,
``(seed, i)`` alone determines path ``i``), steps all of them together and reduces its
trajectory to :class:`EnsembleStats` as it goes, so memory does not grow with the
number of paths.  Batches run on a process pool (``workers``); they are merged in
batch order (Chan's update), so the result does not depend on the number of workers.

Two backends compute the same thing (``backend``): ``"numba"`` (default when
importable) -- fused SIMD kernels (:mod:`.kernels`) that step chunks of paths and
accumulate the per-time statistics in the kernel, with the per-path generator states
computed in bulk (:mod:`.streams`, bit-identical to ``stream(seed, i)``); and
``"numpy"`` -- the model's vectorised step functions, the reference.  They draw the
same normals and agree path by path to ~1e-14 (round-off of exp/sin/cos).

Which model a result uses is part of the result (``model``):

* ``"sde"`` -- Euler--Maruyama of eq. (6), corrected (:func:`~braitenberg_ros.model.sde_step`);
* ``"sensor"`` -- raw noisy readings at the true sensor positions through F, twist held
  for the step (:func:`~braitenberg_ros.model.sensor_step`); exactly what the lockstep
  ROS loop computes, path i = episode i.

Both converge to the Ito solution with strong order 1/2 and weak order 1 (for the
sensor model only when it coincides with the SDE: linear F; see model-notes).
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import math
import multiprocessing as mp
import os
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..model.dynamics import sde_step, sensor_step
from ..model.rng import stream
from ..model.scenario import Scenario
from .stats import EnsembleStats
from .streams import BatchStreams

__all__ = ["BACKENDS", "MODELS", "EnsembleResult", "draw_noise", "simulate_ensemble", "time_grid"]

MODELS = ("sde", "sensor")
BACKENDS = ("numba", "numpy")
_STEPS = {"sde": sde_step, "sensor": sensor_step}
_log = logging.getLogger(__name__)


def _kernels():  # type: ignore[no-untyped-def]
    """Return the :mod:`.kernels` module, imported on first use (importing numba costs ~0.2 s)."""
    from . import kernels

    return kernels


@dataclass
class EnsembleResult:
    """Statistics of an ensemble on its time grid.

    Attributes
    ----------
    scenario : Scenario
    model : {"sde", "sensor", "ros"}
        The model the paths follow (``"ros"``: recorded lockstep episodes, which are
        sensor-model paths).
    seed : int
    t : ndarray (T,)
        Time since the start of the episode, s.
    stats : EnsembleStats
        n, mean (T, 3), covariance (T, 3, 3), circular sums.
    paths : ndarray (k, T, 3) or None
        The first ``keep_paths`` paths (x [m], y [m], theta [rad], unwrapped).
    backend : {"numba", "numpy"}
        Which implementation computed it (the numbers agree to round-off).
    source : str
        Where it came from: ``"simulate"``, or the path of the bag it was read from.
    """

    scenario: Scenario
    model: str
    seed: int
    t: NDArray[np.float64]
    stats: EnsembleStats
    paths: NDArray[np.float64] | None = None
    backend: str = "numpy"
    source: str = "simulate"

    @property
    def n(self) -> int:
        """Number of paths."""
        return self.stats.n

    @property
    def mean(self) -> NDArray[np.float64]:
        """Mean of (x, y, theta), (T, 3)."""
        return self.stats.mean

    @property
    def cov(self) -> NDArray[np.float64]:
        """Sample covariance of (x, y, theta), (T, 3, 3)."""
        return self.stats.cov

    @property
    def circ_m1(self) -> NDArray[np.complex128]:
        """E e^{i theta}, (T,)."""
        return self.stats.circ_m1

    @property
    def circ_m2(self) -> NDArray[np.complex128]:
        """E e^{2 i theta}, (T,)."""
        return self.stats.circ_m2


def time_grid(scenario: Scenario, record_every: int = 1) -> NDArray[np.int64]:
    """Step indices recorded: 0, r, 2r, ... and always the last step n_steps."""
    if record_every < 1:
        raise ValueError(f"record_every = {record_every!r}: must be an integer >= 1")
    idx = np.arange(0, scenario.n_steps + 1, record_every)
    if idx[-1] != scenario.n_steps:
        idx = np.append(idx, scenario.n_steps)
    return idx


def draw_noise(seed: int, start: int, stop: int, n_steps: int) -> NDArray[np.float64]:
    """Draw the standard normals of paths ``start..stop-1``, shape (n_steps, 2, B).

    ``[:, 0]`` is the right sensor's, ``[:, 1]`` the left's (the randomness contract).
    """
    xi = np.empty((n_steps, 2, stop - start))
    for j, i in enumerate(range(start, stop)):
        xi[:, :, j] = stream(seed, i).standard_normal((n_steps, 2))
    return xi


#: Steps per noise block: the block's normals (2 * B * K doubles) stay in cache.
NOISE_BLOCK = 50


def _run_batch(
    scenario: Scenario,
    model: str,
    seed: int,
    start: int,
    stop: int,
    grid: NDArray[np.int64],
    keep: int,
) -> tuple[EnsembleStats, NDArray[np.float64] | None]:
    """Simulate paths start..stop-1; return their statistics and the kept trajectories.

    Each path's generator draws its normals block by block (K steps at a time, in the
    order right, left per step -- the same numbers as one draw per step), and the
    states at the grid times of a block are reduced to statistics right away, so the
    working set is O(B K) whatever the duration.
    """
    step = _STEPS[model]
    stim, conn, noise, veh, h = (
        scenario.stimulus, scenario.connection, scenario.noise, scenario.vehicle, scenario.step
    )
    n = stop - start
    n_steps = scenario.n_steps
    gens = [stream(seed, i) for i in range(start, stop)]
    K = NOISE_BLOCK
    raw = np.empty((n, K, 2))
    xi = np.empty((K, 2, n))
    rec = np.empty((K + 1, 3, n))
    stats = EnsembleStats.empty(len(grid))
    stats.n = n
    n_keep = max(0, min(keep, stop) - start)
    kept = np.empty((n_keep, len(grid), 3)) if n_keep else None
    x0, y0, th0 = scenario.initial_pose
    x, y, th = np.full(n, x0), np.full(n, y0), np.full(n, th0)
    g = 0  # next grid row to record
    for k0 in range(0, n_steps + 1, K):
        kk = min(K, n_steps - k0)  # steps taken in this block
        for j, gen in enumerate(gens):
            gen.standard_normal(out=raw[j, :kk])
        xi[:kk] = raw[:, :kk].transpose(1, 2, 0)
        g0 = g
        for k in range(k0, k0 + kk + 1):
            if g < len(grid) and k == grid[g]:
                r = rec[g - g0]
                r[0], r[1], r[2] = x, y, th
                g += 1
            if k < k0 + kk:
                x, y, th = step(stim, conn, noise, veh, h, x, y, th, xi[k - k0, 0], xi[k - k0, 1])
        if g > g0:
            stats.fill_rows(slice(g0, g), rec[: g - g0])
            if kept is not None:
                kept[:, g0:g] = rec[: g - g0, :, :n_keep].transpose(2, 0, 1)
        # the state after the block is re-recorded as the first row of the next block
        # only if it is on the grid; it was stepped past otherwise.
        if k0 + kk >= n_steps:
            break
    return stats, kept


#: Noise buffer of one chunk of paths (2 normals per path and step), bytes: it stays in
#: the L2 cache between the generator writing it and the kernel reading it.
KERNEL_CHUNK_BYTES = 2**20
#: At most this many steps per noise block (bounds the chunk for long runs).
KERNEL_MAX_BLOCK = 8192


def _chunking(n_paths: int, n_steps: int) -> tuple[int, int]:
    """Return (steps per block K, paths per chunk C) of the numba backend.

    Each path's generator is called once per block (~4 us of Python each: long blocks),
    and a chunk's normals (16 C K bytes) should fit in :data:`KERNEL_CHUNK_BYTES`.
    """
    K = max(1, min(n_steps, KERNEL_MAX_BLOCK))
    C = max(1, min(n_paths, KERNEL_CHUNK_BYTES // (16 * K)))
    return K, C


def _run_batch_numba(
    scenario: Scenario,
    model: str,
    seed: int,
    start: int,
    stop: int,
    grid: NDArray[np.int64],
    keep: int,
) -> tuple[EnsembleStats, NDArray[np.float64] | None]:
    """:func:`_run_batch` with the fused kernels of :mod:`.kernels` (same noise, same result).

    Each path's normals are those of ``stream(seed, i)``, as in the numpy backend
    (block by block, right then left per step; the generator states are computed in bulk
    by :class:`.streams.BatchStreams`, bit-identical), so path i depends on (seed, i) alone.
    Per time block, chunks of C paths draw their normals into a cache-sized buffer and
    the kernel steps them through the block, adding each grid state into the batch's
    shifted sums (:func:`.kernels.block_stats`); nothing of size (paths x times) is
    stored except the kept paths.
    """
    kernels = _kernels()
    p = kernels.kernel_params(scenario.stimulus, scenario.connection, scenario.noise,
                              scenario.vehicle)
    h = scenario.step
    n = stop - start
    n_steps = scenario.n_steps
    K, C = _chunking(n, n_steps)
    gens = BatchStreams(seed, start, stop)  # = stream(seed, i), i in start..stop-1
    raw = np.empty((C, K, 2))
    state = np.empty((n, 3))
    state[:] = scenario.initial_pose
    T = len(grid)
    ref = np.zeros((T, 3))
    acc = np.zeros((T, 13))
    n_keep = max(0, min(keep, stop) - start)
    kept = np.empty((n_keep, T, 3))
    for k0 in range(0, max(n_steps, 1), K):
        kk = min(K, n_steps - k0)
        hi = k0 + kk + 1 if k0 + kk >= n_steps else k0 + kk  # the last block records its end
        g0, g1 = (int(v) for v in np.searchsorted(grid, [k0, hi]))
        rec_at = grid[g0:g1] - k0
        last = k0 + kk >= n_steps
        for a in range(0, n, C):
            b = min(a + C, n)
            if kk:
                for j in range(a, b):
                    gens.fill(j, raw[j - a, :kk], last)
            kernels.run_block(model, p, h, state[a:b], raw[: b - a], kk, rec_at, g0, ref, acc,
                              kept[a : min(b, n_keep)], a == 0)
    mean, m2, c1, c2 = kernels.block_stats(n, ref, acc)
    return EnsembleStats(n, mean, m2, c1, c2), (kept if n_keep else None)


def _warm_up(model: str) -> None:
    """Compile (or load from the cache) the kernels in this process, before forking workers."""
    kernels = _kernels()
    s = np.zeros((1, 3))
    p = kernels.KernelParams(np.zeros(1, np.int64), np.zeros((1, 4)), 0, np.ones(2), 0,
                             np.zeros(2), 1.0, 1.0)
    kernels.run_block(model, p, 0.1, s, np.zeros((1, 1, 2)), 1, np.arange(2), 0,
                      np.zeros((2, 3)), np.zeros((2, 13)), np.empty((0, 2, 3)))


def _resolve_backend(backend: str | None, scenario: Scenario) -> str:
    """``None``: numba when importable and the scenario's types are supported, else numpy."""
    if backend is not None and backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r}: must be one of {', '.join(BACKENDS)}")
    if backend == "numpy":
        return "numpy"
    kernels = _kernels()
    if not kernels.HAVE_NUMBA:
        if backend == "numba":
            raise ImportError("backend = 'numba' but numba is not importable")
        _log.debug("numba not importable: simulate_ensemble uses the numpy backend")
        return "numpy"
    try:
        kernels.kernel_params(scenario.stimulus, scenario.connection, scenario.noise,
                              scenario.vehicle)
    except TypeError as exc:
        if backend == "numba":
            raise
        _log.debug("numba kernels do not support this scenario (%s): numpy backend", exc)
        return "numpy"
    return "numba"


def _batch_bounds(n_paths: int, batch_size: int | None) -> list[tuple[int, int]]:
    """Path ranges of the batches; independent of the number of workers.

    An explicit ``batch_size`` gives fixed-size batches.  ``None`` splits into
    ceil(n / 2048) nearly equal batches, rounded up to a multiple of 4 when there is
    more than one, so that 1, 2 or 4 workers finish together.
    """
    if batch_size is not None:
        return [(a, min(a + batch_size, n_paths)) for a in range(0, n_paths, batch_size)]
    nb = math.ceil(n_paths / DEFAULT_BATCH)
    if nb > 1:
        nb = 4 * math.ceil(nb / 4)
    nb = min(nb, n_paths)
    return [(i * n_paths // nb, (i + 1) * n_paths // nb) for i in range(nb)]


#: Target paths per batch when ``batch_size`` is not given.
DEFAULT_BATCH = 2048


def _pool_context() -> mp.context.BaseContext:
    """``fork`` where it is safe (Linux, no other threads: starts in ms), else ``spawn``."""
    if sys.platform.startswith("linux") and threading.active_count() == 1:
        return mp.get_context("fork")
    return mp.get_context("spawn")


def simulate_ensemble(
    scenario: Scenario,
    n_paths: int,
    model: str = "sde",
    seed: int | None = None,
    *,
    record_every: int = 1,
    keep_paths: int = 0,
    workers: int | None = None,
    batch_size: int | None = None,
    progress: Callable[[int], None] | None = None,
    backend: str | None = None,
) -> EnsembleResult:
    """Simulate ``n_paths`` paths of the scenario and return their statistics.

    Parameters
    ----------
    scenario : Scenario
        Stimulus, connection, noise, vehicle, initial pose, step h [s], duration [s].
    n_paths : int
        Number of paths (>= 1).
    model : {"sde", "sensor"}
        Eq. (6) corrected, or the sensor model (see module docstring).
    seed : int, optional
        Root seed; default ``scenario.seed``.  Path i uses ``stream(seed, i)``.
    record_every : int
        Record every r-th step (and the last).
    keep_paths : int
        Return the first ``keep_paths`` trajectories too (for plots and tests).
    workers : int, optional
        Processes; default: the CPUs available, at most the number of batches.
        ``1`` runs in this process.  The result does not depend on it.
    batch_size : int, optional
        Paths per batch.  Default: ceil(n_paths / 2048) nearly equal batches, a multiple
        of 4 of them when more than one (so that the workers finish together).  Memory per
        worker is O(batch_size * block) either way; the batches, not the workers, fix
        the round-off of the merged statistics.
    progress : callable, optional
        Called with the number of paths each time a batch finishes.
    backend : {"numba", "numpy"}, optional
        ``"numba"``: fused compiled kernels (:mod:`.kernels`); ``"numpy"``: the model's
        vectorised step functions.  Both draw the same noise per path and agree to
        round-off.  Default: numba when importable and the scenario's types are
        supported, numpy otherwise (logged at debug level).

    Returns
    -------
    EnsembleResult
    """
    if model not in MODELS:
        raise ValueError(f"model = {model!r}: must be one of {', '.join(MODELS)}")
    if int(n_paths) < 1:
        raise ValueError(f"n_paths = {n_paths!r}: must be >= 1")
    if batch_size is not None and batch_size < 1:
        raise ValueError(f"batch_size = {batch_size!r}: must be >= 1")
    n_paths = int(n_paths)
    seed = scenario.seed if seed is None else int(seed)
    grid = time_grid(scenario, record_every)
    keep = max(0, min(int(keep_paths), n_paths))
    bounds = _batch_bounds(n_paths, batch_size)
    backend = _resolve_backend(backend, scenario)
    run = _run_batch_numba if backend == "numba" else _run_batch
    if workers is None:
        if hasattr(os, "sched_getaffinity"):
            workers = len(os.sched_getaffinity(0))
        else:
            workers = os.cpu_count() or 1
    workers = max(1, min(int(workers), len(bounds)))

    total = EnsembleStats.empty(len(grid))
    kept: list[NDArray[np.float64]] = []

    def absorb(res: tuple[EnsembleStats, NDArray[np.float64] | None], count: int) -> None:
        nonlocal total
        total = total.merge(res[0])
        if res[1] is not None:
            kept.append(res[1])
        if progress is not None:
            progress(count)

    args = [(scenario, model, seed, a, b, grid, keep) for a, b in bounds]
    if backend == "numba":
        _warm_up(model)  # compiled once here; forked workers inherit it
    if workers == 1:
        for a_ in args:
            absorb(run(*a_), a_[4] - a_[3])
    else:
        ctx = _pool_context()
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = [pool.submit(run, *a_) for a_ in args]
            for a_, fut in zip(args, futures, strict=True):  # merge in batch order: deterministic
                absorb(fut.result(), a_[4] - a_[3])

    paths = np.concatenate(kept) if kept else None
    t = np.asarray(grid * scenario.step, dtype=np.float64)
    return EnsembleResult(scenario, model, seed, t, total, paths, backend)
