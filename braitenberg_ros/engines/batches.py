# SPDX-License-Identifier: Apache-2.0
"""One batch of paths in the calling thread: the numpy reference and the fused numba runner.

:func:`run_batch` simulates paths ``start..stop-1`` of a scenario, path i drawing its
normals from ``stream(seed, i)`` (right, left per step), and reduces them to
:class:`~braitenberg_ros.engines.stats.EnsembleStats` as it goes; the paths with index
< ``keep`` are returned too.  :func:`simulate_ensemble
<braitenberg_ros.engines.ensemble.simulate_ensemble>` runs batches on a process pool,
the sweeps (:mod:`braitenberg_ros.engines.blocks`) in Dask workers' threads.

* ``numpy`` backend (:func:`run_batch_numpy`): the model's vectorised step functions,
  the reference;
* ``numba`` backend (:func:`run_batch_numba`): fused kernels (:mod:`.kernels`) stepping
  chunks of paths with the per-path generator states computed in bulk (:mod:`.streams`)
  and their normals drawn by compiled PCG64 and ziggurat code (:mod:`.pcg64_normals`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..model.dynamics import sde_step, sensor_step
from ..model.enums import Backend, ModelKind
from ..model.rng import stream
from ..model.scenario import Scenario
from .stats import EnsembleStats
from .streams import BatchStreams

__all__ = [
    "KERNEL_CHUNK_PATHS",
    "KERNEL_MAX_BLOCK",
    "NOISE_BLOCK",
    "STEP_FUNCTIONS",
    "Goal",
    "Leaf",
    "Passage",
    "load_kernels",
    "run_batch",
    "run_batch_numba",
    "run_batch_numpy",
    "run_leaves",
    "warm_up",
]

STEP_FUNCTIONS = {ModelKind.SDE: sde_step, ModelKind.SENSOR: sensor_step}


def load_kernels():  # type: ignore[no-untyped-def]
    """Import :mod:`.kernels` on first use (importing numba costs ~0.2 s)."""
    from . import kernels

    return kernels


#: Steps per noise block: the block's normals (2 * B * K doubles) stay in cache.
NOISE_BLOCK = 50


def run_batch_numpy(
    scenario: Scenario,
    model: str,
    seed: int,
    start: int,
    stop: int,
    grid: NDArray[np.int64],
    keep: int,
    noise: NDArray[np.float64] | None = None,
    passage: Passage | None = None,
) -> tuple[EnsembleStats, NDArray[np.float64] | None]:
    """Simulate paths start..stop-1; return their statistics and the kept trajectories.

    ``noise`` (n_steps, 2, n_paths), when given, replaces the streams (columns start..stop-1).
    ``passage`` (c_x, c_y, r^2, counts): each path's first grid row with
    (x - c_x)^2 + (y - c_y)^2 <= r^2 [m^2] is added into the int64 (T,) ``counts`` as the
    rows are recorded (the kernel's comparison, :func:`.goal_scan.scan_goal`); the
    statistics and kept paths do not depend on it.

    Each path's generator draws its normals block by block (K steps at a time, in the
    order right, left per step -- the same numbers as one draw per step), and the
    states at the grid times of a block are reduced to statistics right away, so the
    working set is O(B K) whatever the duration.
    """
    step = STEP_FUNCTIONS[ModelKind(model)]
    mdl, h = scenario.model, scenario.step
    n = stop - start
    n_steps = scenario.n_steps
    gens = [stream(seed, i) for i in range(start, stop)] if noise is None else []
    K = NOISE_BLOCK
    raw = np.empty((n, K, 2))
    xi = np.empty((K, 2, n))
    rec = np.empty((K + 1, 3, n))
    stats = EnsembleStats.empty(len(grid))
    stats.n = n
    n_keep = max(0, min(keep, stop) - start)
    kept = np.empty((n_keep, len(grid), 3)) if n_keep else None
    state = np.empty((3, n))
    state[:] = np.asarray(scenario.initial_pose)[:, None]
    g = 0  # next grid row to record
    hit = np.zeros(n if passage is not None else 0, np.bool_)
    for k0 in range(0, n_steps + 1, K):
        kk = min(K, n_steps - k0)  # steps taken in this block
        if noise is None:
            for j, gen in enumerate(gens):
                gen.standard_normal(out=raw[j, :kk])
            xi[:kk] = raw[:, :kk].transpose(1, 2, 0)
        else:
            xi[:kk] = noise[k0 : k0 + kk, :, start:stop]
        g0 = g
        for k in range(k0, k0 + kk + 1):
            if g < len(grid) and k == grid[g]:
                rec[g - g0] = state
                g += 1
            if k < k0 + kk:
                state = step(mdl, h, state, xi[k - k0])
        if g > g0:
            stats.fill_rows(slice(g0, g), rec[: g - g0])
            if passage is not None:
                _count_passage(rec[: g - g0], g0, passage, hit)
            if kept is not None:
                kept[:, g0:g] = rec[: g - g0, :, :n_keep].transpose(2, 0, 1)
        # the state after the block is re-recorded as the first row of the next block
        # only if it is on the grid; it was stepped past otherwise.
        if k0 + kk >= n_steps:
            break
    return stats, kept


#: A first-passage count of the engine's own pass: (c_x [m], c_y [m], r^2 [m^2], counts),
#: ``counts`` an int64 (T,) array that the paths' first rows within the disc are added to.
Passage = tuple[float, float, float, NDArray[np.int64]]


def _count_passage(
    rec: NDArray[np.float64], row0: int, passage: Passage, hit: NDArray[np.bool_]
) -> None:
    """Add the paths first within the disc at rows row0.. of ``rec`` (R, 3, B) into the counts."""
    cx, cy, r2, counts = passage
    for j in range(rec.shape[0]):
        dx = rec[j, 0] - cx
        dy = rec[j, 1] - cy
        new = (dx * dx + dy * dy <= r2) & ~hit
        counts[row0 + j] += int(np.count_nonzero(new))
        hit |= new


#: Paths per chunk the kernel steps together (at most; a default batch is one chunk):
#: the per-step costs that do not grow with the paths (a dozen loops over them, the
#: record's reductions, the draws' pass for rejections) are shared by more paths, and
#: the chunk's columns (~35 doubles a path, 0.6 MB) stay in the core's L2 cache.
#: Batch of 1 875 Fig. 3 paths, thread CPU time, medians of 7 interleaved rounds (load
#: average 10-13 on 2 cores), chunks of 128 / 512 / 1 024 / 2 048 paths: SDE 13.1 /
#: 12.1 / 11.9 / 11.6 ns, sensor 14.7 / 13.2 / 13.1 / 12.6 ns per path-step.
KERNEL_CHUNK_PATHS = 2048
#: At most this many steps per kernel call.
KERNEL_MAX_BLOCK = 4096
#: Steps per block where the normals are drawn through numpy into a buffer first (the
#: compiled draws off): its 16 C K bytes stay at 8 MB.
FALLBACK_BLOCK = 256


def _chunking(n_paths: int, n_steps: int, fast: bool = True) -> tuple[int, int]:
    """Return (steps per block K, paths per chunk C) of the numba backend.

    The kernel draws each chunk's normals as it steps (:func:`.pcg64_normals.draw_step`),
    so the blocks are long (``fast``): one compiled call per chunk and block.  Where the
    draws fall back to numpy (~4 us of Python per path and block) the block's normals
    are drawn into a buffer first, in shorter blocks.  K does not change the numbers.
    """
    K = max(1, min(n_steps, KERNEL_MAX_BLOCK if fast else FALLBACK_BLOCK))
    C = max(1, min(n_paths, KERNEL_CHUNK_PATHS))
    return K, C


def run_batch_numba(
    scenario: Scenario,
    model: str,
    seed: int,
    start: int,
    stop: int,
    grid: NDArray[np.int64],
    keep: int,
    passage: Passage | None = None,
) -> tuple[EnsembleStats, NDArray[np.float64] | None]:
    """:func:`run_batch_numpy` with the fused kernels of :mod:`.kernels` (same noise, same result).

    Each path's normals are those of ``stream(seed, i)``, as in the numpy backend
    (block by block, right then left per step; the generator states are computed in bulk
    by :class:`.streams.BatchStreams` and the normals drawn by the kernel from them step
    by step, both bit-identical), so path i depends on (seed, i) alone.
    Per time block, the kernel steps chunks of C paths through the block, drawing their
    normals as it goes and adding each grid state into the batch's
    shifted sums (:func:`.kernels.block_stats`); nothing of size (paths x times) is
    stored except the kept paths.
    """
    goal: Goal | None = None
    if passage is not None:  # the kernel scans the disc at each grid row as it records
        gvec = np.array([passage[0], passage[1], passage[2], np.nan])
        goal = (gvec, np.zeros(len(grid), np.bool_))
    leaf = _run_leaves_numba(scenario, model, seed, start, stop, grid, keep, stop - start, goal)[0]
    if passage is not None and leaf.first_row is not None:
        rows = leaf.first_row
        passage[3][:] += np.bincount(rows[rows >= 0], minlength=len(grid))
    return leaf.stats, leaf.kept


class Leaf(NamedTuple):
    """One leaf of :func:`run_leaves`: statistics, kept paths and the per-path outcomes.

    ``first_row`` (int64, -1: never) and ``late_phi2`` (sums over the late rows of
    phi^2 [rad^2]) are per path of the leaf, measured when a goal was given (else None);
    ``end`` (paths, 3) is the state at the last grid time (numba backend; else None).
    """

    stats: EnsembleStats
    kept: NDArray[np.float64] | None
    end: NDArray[np.float64] | None = None
    first_row: NDArray[np.int64] | None = None
    late_phi2: NDArray[np.float64] | None = None


#: What the kernel measures per path besides the statistics: ``goal_vector(...)`` and
#: the late rows (:mod:`.goal_scan`); passage when the centre is set, phi^2 when psi is.
Goal = tuple[NDArray[np.float64], NDArray[np.bool_]]


def _chunk_noise(
    gens: BatchStreams, a: int, b: int, raw: NDArray[np.float64], kk: int, last: bool
) -> NDArray[np.float64] | NDArray[np.uint64]:
    """Return what the kernel draws the next ``kk`` steps of paths a..b-1 from.

    Their PCG64 states (the kernel draws the normals itself), or, where the compiled
    draws are off, the normals drawn through numpy into ``raw``.
    """
    states = gens.states(a, b)
    if states is not None:
        return states
    if kk:
        gens.fill_chunk(a, b, raw, kk, last)
    return raw[: b - a]


def _run_leaves_numba(
    scenario: Scenario,
    model: str,
    seed: int,
    start: int,
    stop: int,
    grid: NDArray[np.int64],
    keep: int,
    leaf: int,
    goal: Goal | None = None,
) -> list[Leaf]:
    """Paths ``start..stop-1`` in one pass, reduced leaf by leaf (``leaf`` paths each).

    Leaf m holds paths ``start + m leaf .. min(start + (m + 1) leaf, stop) - 1``; its
    result is identical, to the last bit, to ``run_batch_numba`` over those paths alone:
    its chunks of paths are the same (cut from the leaf's own start, of the size
    :func:`_chunking` gives the leaf), its shift is set by its own first path and its sums
    are separate.  What the pass shares is the per-call work: the generator states of
    all the paths are computed at once and the kernels are entered once per chunk,
    not per leaf and time block.  Paths with index < ``keep`` are returned per leaf.
    """
    kernels = load_kernels()
    p = kernels.kernel_params(scenario.model)
    h = scenario.step
    n = stop - start
    n_steps = scenario.n_steps
    bounds = [(a, min(a + leaf, n)) for a in range(0, n, leaf)]  # relative to start
    gens = BatchStreams(seed, start, stop)  # = stream(seed, i), i in start..stop-1
    fast = gens.states(0, 0) is not None  # the kernel draws the normals itself
    K = _chunking(1, n_steps, fast)[0]  # the steps per block do not depend on the paths
    sizes = [_chunking(b - a, n_steps)[1] for a, b in bounds]
    raw = np.empty((max(sizes), K, 2) if not fast else (0, 0, 2))
    state = np.empty((n, 3))
    state[:] = scenario.initial_pose
    T = len(grid)
    ref = np.zeros((len(bounds), T, 3))
    acc = np.zeros((len(bounds), T, kernels.ACC_WIDTH))
    n_keep = [max(0, min(keep - start, b) - a) for a, b in bounds]
    kept = [np.empty((k, T, 3)) for k in n_keep]
    gvec, late = goal if goal is not None else (np.full(4, np.nan), np.zeros(T, np.bool_))
    hit = np.full(n if not np.isnan(gvec[0]) else 0, -1, np.int64)
    phi2 = np.zeros(n if not np.isnan(gvec[3]) else 0)
    for k0 in range(0, max(n_steps, 1), K):
        kk = min(K, n_steps - k0)
        hi = k0 + kk + 1 if k0 + kk >= n_steps else k0 + kk  # the last block records its end
        g0, g1 = (int(v) for v in np.searchsorted(grid, [k0, hi]))
        rec_at = grid[g0:g1] - k0
        last = k0 + kk >= n_steps
        for m, (lo, hi_) in enumerate(bounds):
            C = sizes[m]
            for a in range(lo, hi_, C):
                b = min(a + C, hi_)
                noise = _chunk_noise(gens, a, b, raw, kk, last)
                kernels.run_block(
                    model,
                    p,
                    h,
                    state[a:b],
                    noise,
                    kk,
                    rec_at,
                    g0,
                    ref[m],
                    acc[m],
                    kept[m][a - lo : min(b - lo, n_keep[m])],
                    a == lo,
                    (gvec, hit[a:b], late, phi2[a:b]),
                )
    return [
        Leaf(
            kernels.block_stats(b - a, ref[m], acc[m]),
            kept[m] if n_keep[m] else None,
            state[a:b],
            hit[a:b] if hit.size else None,
            phi2[a:b] if phi2.size else None,
        )
        for m, (a, b) in enumerate(bounds)
    ]


def warm_up(model: str) -> None:
    """Compile (or load from the cache) the kernels in this process, before forking workers.

    Also imports :mod:`.pcg64_normals`, whose import compiles and checks the draws.
    """
    kernels = load_kernels()
    from . import pcg64_normals  # noqa: F401

    s = np.zeros((1, 3))
    p = kernels.KernelParams(
        np.zeros(1, np.int64), np.zeros((1, 4)), 0, np.ones(2), 0, np.zeros(2), 1.0, 1.0
    )
    kernels.run_block(
        model,
        p,
        0.1,
        s,
        np.zeros((1, 1, 2)),
        1,
        np.arange(2),
        0,
        np.zeros((2, 3)),
        np.zeros((2, kernels.ACC_WIDTH)),
        np.empty((0, 2, 3)),
    )


def run_batch(
    scenario: Scenario,
    model: str,
    seed: int,
    start: int,
    stop: int,
    grid: NDArray[np.int64],
    keep: int,
    backend: str,
) -> tuple[EnsembleStats, NDArray[np.float64] | None]:
    """Paths ``start..stop-1`` in this thread: their statistics and the kept trajectories.

    One batch of :func:`simulate_ensemble` (path i from ``stream(seed, i)``); paths with
    index < ``keep`` are returned, shape (k, T, 3).  ``backend`` as resolved by
    :func:`resolve_backend`.
    """
    run = run_batch_numba if backend == Backend.NUMBA else run_batch_numpy
    return run(scenario, model, seed, start, stop, grid, keep)


def run_leaves(
    scenario: Scenario,
    model: str,
    seed: int,
    start: int,
    stop: int,
    grid: NDArray[np.int64],
    keep: int,
    backend: str,
    leaf: int,
    goal: Goal | None = None,
) -> list[Leaf]:
    """Paths ``start..stop-1`` cut into leaves of ``leaf`` paths: each leaf's :func:`run_batch`.

    Entry m's statistics and kept paths are, to the last bit, those of ``run_batch(...,
    start + m leaf, min(start + (m + 1) leaf, stop), grid, keep, backend)``.  The numba
    backend computes all of them in one pass (:func:`_run_leaves_numba`: ~15 % less time
    than leaf by leaf at 256-path leaves) and, given a ``goal``, also each path's
    first-passage row, late phi^2 sum (:mod:`.goal_scan`) and end state, in O(paths)
    memory; the numpy backend runs the leaves one after another and measures no goal.

    Raises
    ------
    ValueError
        For an empty range or leaf, a goal on the numpy backend, or late rows that are not
        one per grid time.
    """
    if leaf < 1 or stop <= start:
        raise ValueError(
            f"leaves of {leaf} paths over [{start}, {stop}): need leaf >= 1, stop > start"
        )
    if goal is not None:
        if backend != Backend.NUMBA:
            raise ValueError(f"backend = {backend!r}: only the numba kernels measure a goal")
        if np.shape(goal[1]) != (len(grid),):
            raise ValueError(
                f"late rows of shape {np.shape(goal[1])}: must be ({len(grid)},), one per grid time"
            )
    if backend == Backend.NUMBA:
        return _run_leaves_numba(scenario, model, seed, start, stop, grid, keep, leaf, goal)
    return [
        Leaf(*run_batch_numpy(scenario, model, seed, a, min(a + leaf, stop), grid, keep))
        for a in range(start, stop, leaf)
    ]
