# SPDX-License-Identifier: Apache-2.0
"""Ensembles of vehicle 3a (SDE model and sensor model): batches of paths on a pool of workers.

Paths are simulated in batches (:mod:`.batches`) (a batch axis, as in diffrax); each batch draws the
noise of its paths from their own streams (:func:`braitenberg_ros.model.rng.stream`,
``(seed, i)`` alone determines path ``i``), steps all of them together and reduces its
trajectory to :class:`EnsembleStats` as it goes, so memory does not grow with the
number of paths.  Batches run on a pool of ``workers`` threads (numba backend) or
processes (numpy backend); they are merged in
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
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..model.enums import Backend, ModelKind
from ..model.rng import stream
from ..model.scenario import Scenario
from .batches import (  # noqa: F401
    STEP_FUNCTIONS,
    load_kernels,
    run_batch,
    run_batch_numba,
    run_batch_numpy,
    warm_up,
)
from .stats import EnsembleStats

__all__ = [
    "BACKENDS",
    "MODELS",
    "EnsembleResult",
    "draw_noise",
    "resolve_backend",
    "run_batch",
    "simulate_ensemble",
    "time_grid",
]

MODELS = tuple(ModelKind)
BACKENDS = tuple(Backend)
_log = logging.getLogger(__name__)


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
    episodes : dict or None
        For an ensemble read from a bag: the episodes kept and left out (with why), and
        where the simulator's verdicts came from (summary.json ``episodes``).
    passage : ndarray of int64 (T,) or None
        ``passage[k]``: paths first within ``passage_goal``'s disc at grid row k, counted
        in the simulation's own pass (``simulate_ensemble(..., goal=...)``).
    passage_goal : ((float, float), float) or None
        The disc of ``passage``: its centre c [m] and radius R [m].
    """

    scenario: Scenario
    model: str
    seed: int
    t: NDArray[np.float64]
    stats: EnsembleStats
    paths: NDArray[np.float64] | None = None
    backend: str = "numpy"
    source: str = "simulate"
    episodes: dict[str, Any] | None = None
    passage: NDArray[np.int64] | None = None
    passage_goal: tuple[tuple[float, float], float] | None = None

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
    """Draw the normals of paths ``start..stop-1``: (n_steps, 2, B), [:, 0] right, [:, 1] left."""
    xi = np.empty((n_steps, 2, stop - start))
    for j, i in enumerate(range(start, stop)):
        xi[:, :, j] = stream(seed, i).standard_normal((n_steps, 2))
    return xi


def _resolve_backend(backend: str | None, scenario: Scenario) -> str:
    """``None``: numba when importable and the scenario's types are supported, else numpy."""
    if backend is not None and backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r}: must be one of {', '.join(BACKENDS)}")
    if backend == Backend.NUMPY:
        return "numpy"
    kernels = load_kernels()
    if not kernels.HAVE_NUMBA:
        if backend == Backend.NUMBA:
            raise ImportError("backend = 'numba' but numba is not importable")
        _log.debug("numba not importable: simulate_ensemble uses the numpy backend")
        return "numpy"
    try:
        kernels.kernel_params(scenario.model)
    except TypeError as exc:
        if backend == Backend.NUMBA:
            raise
        _log.debug("numba kernels do not support this scenario (%s): numpy backend", exc)
        return "numpy"
    return "numba"


def resolve_backend(backend: str | None, scenario: Scenario) -> str:
    """Return the backend :func:`simulate_ensemble` would use (``None``: numba where supported)."""
    return _resolve_backend(backend, scenario)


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


def _pool(backend: str, workers: int) -> cf.Executor:
    """Threads for the numba backend, processes for the numpy one.

    The numba kernels and draws release the GIL (``nogil``) for the whole of a chunk of
    paths (~1 ms), so ``workers`` threads of one process run the batches in parallel
    without the ~80-170 ms a process pool takes to fork its workers and shut them down
    (measured on the 2-core development machine under load; the Fig. 3 run of 15 000
    paths takes ~0.2 s on two cores).  The numpy backend steps batches in small numpy
    operations that hold the GIL between them, so it keeps a process pool.
    """
    if backend == Backend.NUMBA:
        return cf.ThreadPoolExecutor(max_workers=workers)
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=_pool_context())


def _checked(model: str, n_paths: int, batch_size: int | None) -> tuple[ModelKind, int]:
    """Return the model kind and path count of :func:`simulate_ensemble` (else ValueError)."""
    if model not in MODELS:
        raise ValueError(f"model = {model!r}: must be one of {', '.join(MODELS)}")
    if int(n_paths) < 1:
        raise ValueError(f"n_paths = {n_paths!r}: must be >= 1")
    if batch_size is not None and batch_size < 1:
        raise ValueError(f"batch_size = {batch_size!r}: must be >= 1")
    return ModelKind(model), int(n_paths)


def _injected(
    noise: Any, want: tuple[int, int, int], backend: str | None
) -> tuple[NDArray[np.float64], Backend, int]:
    """Check injected normals; they run the numpy backend on one worker."""
    noise = np.asarray(noise, dtype=float)
    if noise.shape != want:
        raise ValueError(f"noise has shape {noise.shape}: must be (n_steps, 2, n_paths) = {want}")
    if backend not in (None, Backend.NUMPY):
        raise ValueError(f"backend = {backend!r}: injected noise runs the numpy backend")
    return noise, Backend.NUMPY, 1


def _run_counted(
    run: Callable[..., tuple[EnsembleStats, NDArray[np.float64] | None]],
    goal: tuple[tuple[float, float], float] | None,
    *args: Any,
) -> tuple[EnsembleStats, NDArray[np.float64] | None, NDArray[np.int64] | None]:
    """One batch, with its first-passage counts into ``goal``'s disc when one is given."""
    if goal is None:
        return (*run(*args), None)
    (cx, cy), r = goal
    counts = np.zeros(len(args[5]), np.int64)  # args: scenario, model, seed, a, b, grid, ...
    stats, kept = run(*args, passage=(float(cx), float(cy), float(r) ** 2, counts))
    return stats, kept, counts


def _cpus() -> int:
    """Return the number of CPUs this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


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
    noise: NDArray[np.float64] | None = None,
    goal: tuple[tuple[float, float], float] | None = None,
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
        Threads of this process (numba backend, whose kernels release the GIL) or
        processes (numpy backend); default: the CPUs available, at most the number of
        batches.  ``1`` runs in the calling thread.  The result does not depend on it.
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
    noise : array (n_steps, 2, n_paths), optional
        Injected standard normals instead of the streams: ``noise[k, 0, i]`` (right) and
        ``noise[k, 1, i]`` (left) drive step k of path i -- the layout of :func:`draw_noise`,
        so ``noise=draw_noise(seed, 0, n_paths, n_steps)`` reproduces the default.  For
        coupled runs (e.g. the same Brownian increments at step 2h).  Runs the numpy
        backend in this process.
    goal : ((c_x, c_y), R), optional
        Also count, in the same pass, each path's first grid row with
        |(x, y) - c| <= R (m): ``EnsembleResult.passage``.  The statistics and kept paths
        are the same, to the last bit, with and without it.

    Returns
    -------
    EnsembleResult
    """
    model, n_paths = _checked(model, n_paths, batch_size)
    seed = scenario.seed if seed is None else int(seed)
    grid = time_grid(scenario, record_every)
    keep = max(0, min(int(keep_paths), n_paths))
    bounds = _batch_bounds(n_paths, batch_size)
    if noise is not None:
        noise, backend, workers = _injected(noise, (scenario.n_steps, 2, n_paths), backend)
    backend = Backend(_resolve_backend(backend, scenario))
    run = run_batch_numba if backend == Backend.NUMBA else run_batch_numpy
    workers = max(1, min(int(_cpus() if workers is None else workers), len(bounds)))

    total = EnsembleStats.empty(len(grid))
    kept: list[NDArray[np.float64]] = []
    passage = np.zeros(len(grid), np.int64) if goal is not None else None

    def absorb(
        res: tuple[EnsembleStats, NDArray[np.float64] | None, NDArray[np.int64] | None],
        count: int,
    ) -> None:
        nonlocal total
        total = total.merge(res[0])
        if res[1] is not None:
            kept.append(res[1])
        if passage is not None and res[2] is not None:
            passage[:] += res[2]
        if progress is not None:
            progress(count)

    args: list[tuple[Any, ...]] = [(scenario, model, seed, a, b, grid, keep) for a, b in bounds]
    if noise is not None:
        args = [(*a_, noise) for a_ in args]
    if backend == Backend.NUMBA:
        warm_up(model)  # compiled (or loaded) once, before the worker threads call it
    if workers == 1:
        for a_ in args:
            absorb(_run_counted(run, goal, *a_), a_[4] - a_[3])
    else:
        with _pool(backend, workers) as pool:
            futures = [pool.submit(_run_counted, run, goal, *a_) for a_ in args]
            for a_, fut in zip(args, futures, strict=True):  # merge in batch order: deterministic
                absorb(fut.result(), a_[4] - a_[3])

    paths = np.concatenate(kept) if kept else None
    t = np.asarray(grid * scenario.step, dtype=np.float64)
    return EnsembleResult(
        scenario, model, seed, t, total, paths, backend, passage=passage, passage_goal=goal
    )
