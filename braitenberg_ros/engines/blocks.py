# SPDX-License-Identifier: Apache-2.0
"""One block of a point's paths reduced to mergeable statistics, merged in one fixed tree.

A point's paths are cut into *leaves* of :data:`LEAF` paths (path indices
``[k LEAF, (k+1) LEAF)``).  Each leaf is simulated by the batch engine, path i drawing
from ``stream(seed, i)``, the leaves of a block in one pass
(:func:`~braitenberg_ros.engines.batches.run_leaves`, each leaf's result that of
:func:`~braitenberg_ros.engines.batches.run_batch` over it alone, to the last bit), and
reduced to a :class:`BlockResult`: the per-time
:class:`~braitenberg_ros.engines.stats.EnsembleStats` and, where the scenario has them,
per-path outcomes (:class:`Outcomes`).  Results are combined by :func:`merge_level`,
pairing neighbours level by level (a complete binary tree over the leaves, missing
leaves at the end counting as empty).  A *block* of ``LEAF 2^j`` paths aligned on its
size is one node of that tree, so however the paths are cut into blocks (any
``block_paths = LEAF 2^j``) and whichever worker computed them, every floating-point
operation of the reduction happens in the same order: the merged statistics are
identical to the last bit (tested).

The statistics merge with Chan et al.'s pairwise update (:meth:`EnsembleStats.merge`);
per-path scalars with the same update (:class:`Welford`); counts are integers.
The outcomes are measured per path by the kernel as the paths are stepped
(:mod:`.goal_scan`, numba backend), or from the trajectories (numpy backend).
Memory per block: O(paths) for the kernel's outcomes, or, on the numpy backend, the
trajectories of a group of leaves, at most :data:`RUN_TRAJ_BYTES` (at least one leaf,
``LEAF x T x 3`` doubles for T grid times); plus O(T) per result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..model.enums import Backend
from ..model.scenario import Scenario
from .batches import run_leaves
from .ensemble import resolve_backend
from .goal_scan import goal_vector
from .stats import EnsembleStats

__all__ = [
    "LEAF",
    "RUN_TRAJ_BYTES",
    "BlockResult",
    "Outcomes",
    "Welford",
    "merge_level",
    "merge_tree",
    "simulate_block",
    "valid_block_paths",
]

#: Paths per leaf of the reduction tree.  Part of what determines a result's last bits
#: (a different leaf size changes the round-off, not the statistics).
LEAF = 256

#: Trajectories held at once per block when the outcomes are computed from every path
#: (numpy backend; bytes): the leaves of a block are simulated in groups of this size.
RUN_TRAJ_BYTES = 64 * 2**20


def valid_block_paths(block_paths: int) -> bool:
    """Whether ``block_paths`` is ``LEAF * 2**j`` (j >= 0): a node of the reduction tree."""
    q, r = divmod(int(block_paths), LEAF)
    return r == 0 and q >= 1 and q & (q - 1) == 0


@dataclass(frozen=True)
class Outcomes:
    """What to measure per path besides the per-time statistics (all optional).

    Attributes
    ----------
    center : (float, float) or None
        Source position c [m] (a Gaussian stimulus): per path, the first grid time with
        |(x, y) - c| <= ``radius`` and whether the path is within ``radius`` at the end.
    radius : float
        Success radius r [m].
    psi : float or None
        Stable heading psi [rad] of a constant gradient: per path, the mean over the grid
        times in ``late`` of phi^2, phi = theta - psi wrapped to (-pi, pi].
    late : ndarray of bool (T,) or None
        Grid rows of the stationary window.
    """

    center: tuple[float, float] | None = None
    radius: float = 0.0
    psi: float | None = None
    late: NDArray[np.bool_] | None = None


@dataclass
class Welford:
    """Count, mean and centred sum of squares of a per-path scalar (Chan merge)."""

    n: int = 0
    mean: float = 0.0
    m2: float = 0.0

    @classmethod
    def of(cls, values: NDArray[np.float64]) -> Welford:
        """Statistics of one batch of values."""
        if values.size == 0:
            return cls()
        mean = float(values.mean())
        return cls(int(values.size), mean, float(((values - mean) ** 2).sum()))

    def merge(self, other: Welford) -> Welford:
        """Combine with the next batch (Chan et al., 1979).

        n = n_a + n_b, delta = mean_b - mean_a, mean = mean_a + delta n_b / n,
        M2 = M2_a + M2_b + delta^2 n_a n_b / n.
        """
        if other.n == 0:
            return self
        if self.n == 0:
            return other
        n = self.n + other.n
        delta = other.mean - self.mean
        return Welford(
            n,
            self.mean + delta * (other.n / n),
            self.m2 + other.m2 + delta * delta * (self.n * other.n / n),
        )

    @property
    def std_error(self) -> float:
        """Standard error of the mean, sqrt(M2 / (n - 1) / n) (NaN below 2 values)."""
        return math.sqrt(self.m2 / (self.n - 1) / self.n) if self.n > 1 else math.nan


@dataclass
class BlockResult:
    """Reduced paths ``first .. first + stats.n - 1`` of one point.

    Attributes
    ----------
    first : int
        Index of the first path.
    stats : EnsembleStats
        Per-time statistics.
    passage : ndarray of int64 (T,) or None
        ``passage[k]``: paths first within the radius at grid row k (first passage).
    within_end : int
        Paths within the radius at the last grid time.
    heading : Welford
        Per-path late mean of phi^2 [rad^2] (n = 0 when not measured).
    kept : ndarray (k, T, 3) or None
        The first trajectories of the point (x [m], y [m], theta [rad]).
    """

    first: int
    stats: EnsembleStats
    passage: NDArray[np.int64] | None = None
    within_end: int = 0
    heading: Welford = field(default_factory=Welford)
    kept: NDArray[np.float64] | None = None

    def merge(self, other: BlockResult) -> BlockResult:
        """Merge with the next block (``other`` holds the later paths)."""
        if other.stats.n == 0:
            return self
        if self.stats.n == 0:
            return other
        passage = None
        if self.passage is not None:  # blocks of one run share its Outcomes: both count
            assert other.passage is not None
            passage = self.passage + other.passage
        if self.kept is None or other.kept is None:
            kept = self.kept if other.kept is None else other.kept
        else:
            kept = np.concatenate([self.kept, other.kept])
        return BlockResult(
            self.first,
            self.stats.merge(other.stats),
            passage,
            self.within_end + other.within_end,
            self.heading.merge(other.heading),
            kept,
        )


def merge_level(items: list[BlockResult]) -> list[BlockResult]:
    """One level of the tree: merge neighbours (0, 1), (2, 3), ...; an odd last one goes up."""
    out = [items[i].merge(items[i + 1]) for i in range(0, len(items) - 1, 2)]
    if len(items) % 2:
        out.append(items[-1])
    return out


def merge_tree(items: list[BlockResult]) -> BlockResult:
    """Return the root of the tree over ``items`` (in path order)."""
    if not items:
        raise ValueError("merge_tree needs at least one result")
    while len(items) > 1:
        items = merge_level(items)
    return items[0]


def _outcomes_numpy(
    traj: NDArray[np.float64],
    spec: Outcomes,
) -> tuple[NDArray[np.int64] | None, int, Welford]:
    """First passage counts, paths within the radius at the end, late heading statistics."""
    passage, within = None, 0
    if spec.center is not None:
        cx, cy = spec.center
        inside = (traj[:, :, 0] - cx) ** 2 + (traj[:, :, 1] - cy) ** 2 <= spec.radius**2
        hit = inside.any(axis=1)
        first = np.argmax(inside, axis=1)[hit]
        passage = np.bincount(first, minlength=traj.shape[1]).astype(np.int64)
        within = int(inside[:, -1].sum())
    heading = Welford()
    if spec.psi is not None and spec.late is not None and spec.late.any():
        heading = Welford.of(_late_phi2_numpy(traj, spec.psi, spec.late))
    return passage, within, heading


def _late_phi2_numpy(
    traj: NDArray[np.float64],
    psi: float,
    late: NDArray[np.bool_],
) -> NDArray[np.float64]:
    """Per path: mean over the late rows of phi^2, phi = theta - psi wrapped to [-pi, pi)."""
    phi = np.remainder(traj[:, late, 2] - psi + math.pi, 2 * math.pi) - math.pi
    return np.mean(phi * phi, axis=1)


def _passage_loops(traj, cx, cy, r2, passage):  # type: ignore[no-untyped-def]
    """Add each path's first row with |(x, y) - c|^2 <= r2 into ``passage``; count at the end."""
    n, t_len = traj.shape[0], traj.shape[1]
    within = 0
    for p in range(n):
        for k in range(t_len):
            dx = traj[p, k, 0] - cx
            dy = traj[p, k, 1] - cy
            if dx * dx + dy * dy <= r2:
                passage[k] += 1
                break
        dx = traj[p, t_len - 1, 0] - cx
        dy = traj[p, t_len - 1, 1] - cy
        if dx * dx + dy * dy <= r2:
            within += 1
    return within


try:  # the loops above compiled: ~20x faster than the numpy expressions (no temporaries)
    import numba as _nb

    _passage = _nb.njit(cache=True, nogil=True)(_passage_loops)
except ImportError:  # pragma: no cover - exercised only without numba
    _passage = None  # type: ignore[assignment]


def _outcomes(
    traj: NDArray[np.float64],
    spec: Outcomes,
) -> tuple[NDArray[np.int64] | None, int, Welford]:
    """:func:`_outcomes_numpy`, with the first-passage scan compiled where numba exists."""
    if _passage is None or spec.center is None:
        return _outcomes_numpy(traj, spec)
    passage = np.zeros(traj.shape[1], np.int64)
    within = int(
        _passage(
            traj, float(spec.center[0]), float(spec.center[1]), float(spec.radius) ** 2, passage
        )
    )
    heading = Welford()
    if spec.psi is not None and spec.late is not None and spec.late.any():
        heading = Welford.of(_late_phi2_numpy(traj, spec.psi, spec.late))
    return passage, within, heading


def _measured_leaves(
    scenario: Scenario,
    model: str,
    seed: int,
    start: int,
    stop: int,
    grid: NDArray[np.int64],
    spec: Outcomes,
    keep: int,
) -> list[BlockResult]:
    """Simulate the leaves of paths ``start..stop-1``, their outcomes measured by the kernel.

    The same counts as :func:`_outcomes` on the trajectories (first passage and the end
    test are the same comparisons); the late mean of phi^2 per path is the kernel's sum
    over the late rows divided by their number.
    """
    t_len = len(grid)
    late = spec.late if spec.psi is not None and spec.late is not None and spec.late.any() else None
    gvec = goal_vector(spec.center, spec.radius, None if late is None else spec.psi)
    goal = (gvec, np.zeros(t_len, np.bool_) if late is None else np.asarray(late, np.bool_))
    out = []
    leaves = run_leaves(scenario, model, seed, start, stop, grid, keep, "numba", LEAF, goal)
    for a, leaf in zip(range(start, stop, LEAF), leaves, strict=True):
        passage, within = None, 0
        if spec.center is not None and leaf.first_row is not None and leaf.end is not None:
            rows = leaf.first_row
            passage = np.bincount(rows[rows >= 0], minlength=t_len).astype(np.int64)
            dx = leaf.end[:, 0] - spec.center[0]
            dy = leaf.end[:, 1] - spec.center[1]
            within = int(np.count_nonzero(dx * dx + dy * dy <= gvec[2]))
        heading = Welford()
        if late is not None and leaf.late_phi2 is not None:
            heading = Welford.of(leaf.late_phi2 / int(np.count_nonzero(late)))
        out.append(BlockResult(a, leaf.stats, passage, within, heading, leaf.kept))
    return out


def simulate_block(
    scenario: Scenario,
    model: str,
    seed: int,
    start: int,
    stop: int,
    grid: NDArray[np.int64],
    outcomes: Outcomes | None = None,
    keep: int = 0,
    backend: str | None = None,
) -> BlockResult:
    """Simulate paths ``start .. stop-1`` leaf by leaf and reduce them as the tree does.

    Parameters
    ----------
    scenario : Scenario
    model : {"sde", "sensor"}
    seed : int
        Root seed: path i draws from ``stream(seed, i)``.
    start, stop : int
        Path range; ``start`` must be a multiple of :data:`LEAF`.
    grid : ndarray of int
        Step indices recorded (:func:`~braitenberg_ros.engines.ensemble.time_grid`).
    outcomes : Outcomes, optional
        Per-path outcomes to measure: by the kernel on the numba backend
        (:mod:`.goal_scan`), from each leaf's trajectories on the numpy one.
    keep : int
        Keep the trajectories of paths with index < ``keep``.
    backend : {"numba", "numpy"}, optional
        As in :func:`~braitenberg_ros.engines.simulate_ensemble`; runs in this thread.

    Returns
    -------
    BlockResult
        Equal, to the last bit, to the tree node over these leaves.
    """
    if start % LEAF or stop <= start:
        raise ValueError(
            f"block [{start}, {stop}): start must be a multiple of {LEAF}, stop > start"
        )
    backend = resolve_backend(backend, scenario)
    spec = outcomes or Outcomes()
    need_paths = spec.center is not None or spec.psi is not None
    if need_paths and backend == Backend.NUMBA:  # measured in the kernel: no trajectories
        return merge_tree(_measured_leaves(scenario, model, seed, start, stop, grid, spec, keep))
    # leaves run in groups, one pass each: all of them at once unless their trajectories
    # are needed for the outcomes, then as many as fit in RUN_TRAJ_BYTES
    group = stop - start
    if need_paths:
        group = LEAF * max(1, RUN_TRAJ_BYTES // (LEAF * len(grid) * 3 * 8))
    leaves = []
    for r0 in range(start, stop, group):
        r1 = min(r0 + group, stop)
        done = run_leaves(
            scenario, model, seed, r0, r1, grid, r1 if need_paths else keep, backend, LEAF
        )
        for a, leaf in zip(range(r0, r1, LEAF), done, strict=True):
            traj = leaf.kept
            passage, within, heading = (
                _outcomes(traj, spec) if need_paths and traj is not None else (None, 0, Welford())
            )
            kept = None
            if traj is not None and a < keep:
                kept = traj[: min(keep, a + LEAF) - a].copy()
            leaves.append(BlockResult(a, leaf.stats, passage, within, heading, kept))
        del done, traj
    return merge_tree(leaves)
