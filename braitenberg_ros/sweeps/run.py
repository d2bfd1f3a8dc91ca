# SPDX-License-Identifier: Apache-2.0
"""Run a sweep on Dask distributed: blocks of paths as tasks, a fixed merge tree per point.

For every point not yet stored (:mod:`.store`), the paths are cut into blocks of
``block_paths`` (``LEAF 2^j``, aligned), one task each
(:func:`~braitenberg_ros.engines.blocks.simulate_block`, in the worker's thread: no
process pool of its own); the block results are merged by tasks pairing neighbours
level by level, the same tree whatever the block size, the number of workers or which
of them died (Dask recomputes a lost task from its inputs, and the inputs determine the
bits).  The root's result comes back to this process, which writes the point
atomically.  Earlier points have priority, so an interruption loses at most the points
in flight.

Without a scheduler address a ``LocalCluster`` of ``workers`` single-threaded worker
processes is started on this machine; with one, the client connects to it (and fails
within ``connect_timeout`` seconds if it cannot, handshake included, whatever answers on
the port: :mod:`.connect`).
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import shutil
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import __version__
from ..engines.blocks import LEAF, BlockResult, simulate_block
from ..engines.budget import check_memory, gigabytes, sweep_needs
from ..engines.ensemble import resolve_backend
from .connect import check_timeout, connect_scheduler
from .spec import SweepError, SweepSpec
from .store import PointPlan, check_point, plan_point, render_point, write_point
from .tables import write_tables

__all__ = ["SweepRun", "block_bounds", "default_block_paths", "merge_blocks", "run_sweep"]

log = logging.getLogger(__name__)

#: Largest automatic block (paths per task): keeps tasks short and progress granular.
MAX_AUTO_BLOCK = 16 * LEAF * 4


@dataclass
class SweepRun:
    """What a call of :func:`run_sweep` did."""

    plans: list[PointPlan]
    computed: list[int] = field(default_factory=list)  # point indices computed now
    skipped: list[int] = field(default_factory=list)  # already stored
    files: list[str] = field(default_factory=list)
    dashboard: str | None = None
    block_paths: int = 0


def default_block_paths(paths: int, threads: int) -> int:
    """Return the largest ``LEAF 2^j`` <= paths / threads, within [LEAF, MAX_AUTO_BLOCK].

    Few, long tasks: a 1 024-path block of Fig. 3 takes ~25 ms with the compiled kernels,
    short enough for Dask's per-task costs to show, so blocks are as large as the paths
    and threads allow (at most :data:`MAX_AUTO_BLOCK`, for granular progress); the points
    of a sweep keep the workers busy.
    """
    target = max(LEAF, min(MAX_AUTO_BLOCK, paths // max(threads, 1)))
    b = LEAF
    while 2 * b <= target:
        b *= 2
    return b


def block_bounds(paths: int, block_paths: int) -> list[tuple[int, int]]:
    """Path ranges [a, b) of the blocks: aligned on ``block_paths``, the last one partial."""
    return [(a, min(a + block_paths, paths)) for a in range(0, paths, block_paths)]


def merge_blocks(a: BlockResult, b: BlockResult) -> BlockResult:
    """Return the result of two blocks of one point as one (a Dask task: a plain function)."""
    return a.merge(b)


def _worker_state() -> tuple[str, str]:
    """(package version, module file) in a worker: it must run this package's code."""
    import braitenberg_ros

    return braitenberg_ros.__version__, os.path.dirname(braitenberg_ros.__file__)


def _connect(
    stack: ExitStack,
    scheduler: str | None,
    workers: int | None,
    connect_timeout: float,
    dashboard: bool,
) -> Any:
    from distributed import Client, LocalCluster

    if scheduler:
        client = connect_scheduler(scheduler, connect_timeout)  # bounded, whoever answers
        stack.callback(client.close)
    else:
        n = workers or len(os.sched_getaffinity(0))
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # a free port: never a clash
            silence_logs=logging.ERROR,
        )
        stack.callback(cluster.close)
        client = Client(cluster)
        stack.callback(client.close)
    mismatched = {w: v for w, v in client.run(_worker_state).items() if v[0] != __version__}
    if mismatched:
        raise SweepError(
            f"workers run another braitenberg_ros than this client ({__version__}): "
            + ", ".join(f"{w}: {v[0]} at {v[1]}" for w, v in mismatched.items())
        )
    return client


def _record_sweep(out: Path, spec: SweepSpec, plans: Sequence[PointPlan]) -> None:
    """Write DIR/sweep.json (what the tables describe); warn if DIR held another sweep."""
    doc = {
        "source": spec.source,
        "description": spec.description,
        "model": str(spec.model),
        "paths": spec.paths,
        "seed": spec.seed,
        "keys": list(spec.keys),
        "package_version": __version__,
        "points": [{"key": p.key, "seed": p.seed, **p.point.values} for p in plans],
    }
    path = out / "sweep.json"
    if path.is_file():
        try:
            old = {p["key"] for p in json.loads(path.read_text())["points"]}
        except (ValueError, KeyError, TypeError):
            old = set()
        new = {p.key for p in plans}
        if old != new:
            log.warning(
                "%s held another sweep (%d points, %d of them in this one): its stored "
                "points are kept under points/; the tables now describe %s",
                out,
                len(old),
                len(old & new),
                spec.source,
            )
    tmp = out / f".sweep.json.tmp-{os.getpid()}"
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    os.replace(tmp, path)


def _stored(out: Path, plan: PointPlan) -> bool:
    """Whether the point is stored intact (its files match its checksums)."""
    return check_point(out, plan.key) is None


def _check_size(
    spec: SweepSpec,
    todo: Sequence[PointPlan],
    out: Path,
    block_paths: int | None,
    local_workers: int | None,
) -> None:
    """Say what the points still to compute need; refuse (SweepError) what cannot fit here.

    Memory: this process and the scheduler hold every task and every point's time grid
    (plus, with a LocalCluster, each worker its block and report); disk: the stored points.
    """
    if not todo:
        return
    steps = max(pl.scenario.n_steps for pl in todo)
    block = block_paths or spec.block_paths or default_block_paths(spec.paths, 1)
    needs = sweep_needs(
        len(todo), spec.paths, steps, spec.record_every, min(spec.keep_paths, spec.paths), block
    )
    log.info("sweep %s: %s", spec.source, needs.describe())
    here = needs.client_bytes + (local_workers or 0) * needs.worker_bytes
    what = (
        f"{spec.source}: {len(todo)} point(s) x paths {spec.paths} x {steps} steps "
        f"({needs.tasks} Dask tasks)"
    )
    try:
        check_memory(
            here,
            what,
            "use fewer points or paths per point, a larger block_paths "
            "or record_every, or fewer keep_paths",
        )
    except MemoryError as exc:
        raise SweepError(str(exc)) from None
    probe = out
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        free = shutil.disk_usage(probe).free
    except OSError:
        return
    if needs.disk_bytes > free:
        raise SweepError(
            f"{what}: the stored points need about {gigabytes(needs.disk_bytes)} "
            f"GB on disk and {gigabytes(free)} GB are free under {probe}; use fewer "
            "points or a larger record_every"
        )


def _set_aside_damaged(out: Path, plans: Sequence[PointPlan]) -> list[PointPlan]:
    """Return the points to compute; move damaged ones to ``points/.damaged-<key>``, warned.

    A stored point is trusted only if it passes :func:`~.store.check_point`; one that does
    not (a flipped byte, a truncated, altered or deleted file, no checksums) is kept aside,
    not deleted, and recomputed.
    """
    todo = []
    for plan in plans:
        problem = check_point(out, plan.key)
        if problem is None:
            continue
        todo.append(plan)
        if problem == "absent":
            continue
        d = out / "points" / plan.key
        aside = d.with_name(f".damaged-{plan.key}")
        if aside.exists():
            shutil.rmtree(aside, ignore_errors=True)
        os.rename(d, aside)
        log.warning(
            "%s: %s stored in %s is damaged: %s; recomputing it (the damaged copy is kept in %s)",
            out,
            plan.point.label(),
            d,
            problem,
            aside,
        )
    return todo


def _lock(stack: ExitStack, out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    fh = open(out_dir / ".sweep.lock", "w")  # held until the run ends
    stack.callback(fh.close)
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise SweepError(f"--out {out_dir}: another sweep is writing into it") from None
    for stale in (out_dir / "points").glob(".tmp-*"):  # left by a crash: never complete
        shutil.rmtree(stale, ignore_errors=True)


def run_sweep(
    spec: SweepSpec,
    out_dir: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    block_paths: int | None = None,
    connect_timeout: float = 5.0,
    dashboard: bool = True,
    plots: bool = True,
    backend: str | None = None,
    on_paths: Callable[[int], None] | None = None,
    on_point: Callable[[int, dict[str, Any]], None] | None = None,
    on_start: Callable[[int, int], None] | None = None,
    client: Any = None,
) -> SweepRun:
    """Compute every point of ``spec`` not yet stored in ``out_dir``; write the tables.

    Parameters
    ----------
    spec : SweepSpec
        A validated sweep (:func:`~braitenberg_ros.sweeps.load_sweep`).
    out_dir : path
        Output directory; points already stored there are skipped.
    scheduler : str, optional
        Address of a running Dask scheduler; default: a LocalCluster here.
    workers : int, optional
        LocalCluster worker processes (default: the CPUs available to this process).
    block_paths : int, optional
        Paths per task (``LEAF 2^j``); default the sweep file's, else
        :func:`default_block_paths`.  The results do not depend on it.
    connect_timeout : float
        Seconds to wait for the scheduler before failing.
    dashboard : bool
        Serve the LocalCluster's dashboard (its address is in the result and logged).
    plots : bool
        Write the sweep plot.
    backend : {"numba", "numpy"}, optional
        Engine backend in the workers.
    on_paths, on_point, on_start : callable, optional
        Progress: ``on_paths(n)`` when a block of n paths finishes, ``on_point(index, row)``
        when a point is stored, ``on_start(points, paths)`` once the work is known.
    client : distributed.Client, optional
        Use this client (e.g. a test's cluster) instead of connecting.

    Returns
    -------
    SweepRun
    """
    connect_timeout = check_timeout(connect_timeout)
    out = Path(out_dir)
    plans = [plan_point(spec, p) for p in spec.points]
    run = SweepRun(plans)
    backend = resolve_backend(backend, spec.base)
    with ExitStack() as stack:
        pending = [pl for pl in plans if not _stored(out, pl)]
        local = (
            None if scheduler or client is not None else (workers or len(os.sched_getaffinity(0)))
        )
        _check_size(spec, pending, out, block_paths, local)  # before any cluster starts
        if client is None and pending:
            client = _connect(stack, scheduler, workers, connect_timeout, dashboard)
        _lock(stack, out)  # nothing is created in out_dir before the input is known good
        _record_sweep(out, spec, plans)
        todo = _set_aside_damaged(out, plans)
        run.skipped = [pl.point.index for pl in plans if pl not in todo]
        if run.skipped:
            log.info("%d of %d points already in %s: skipped", len(run.skipped), len(plans), out)
        try:
            if todo:
                run.dashboard = client.dashboard_link if dashboard else None
                if run.dashboard:
                    log.info("Dask dashboard: %s", run.dashboard)
                threads = sum(client.nthreads().values())
                if not threads:
                    log.warning("the scheduler has no workers yet: the tasks wait for some")
                run.block_paths = (
                    block_paths or spec.block_paths or default_block_paths(spec.paths, threads)
                )
                if on_start is not None:
                    on_start(len(todo), len(todo) * spec.paths)
                _compute(client, spec, todo, out, run, backend, on_paths, on_point)
        finally:  # also after Ctrl-C or a failure: the tables of what is finished
            run.files = write_tables(out, spec, plans, plots=plots)
    return run


def _compute(
    client: Any,
    spec: SweepSpec,
    todo: Sequence[PointPlan],
    out: Path,
    run: SweepRun,
    backend: str,
    on_paths: Callable[[int], None] | None,
    on_point: Callable[[int, dict[str, Any]], None] | None,
) -> None:
    from distributed import as_completed

    keep = min(spec.keep_paths, spec.paths)
    blocks: dict[str, int] = {}  # block task -> its paths
    finals: dict[str, PointPlan] = {}  # report task -> its point
    futures = []
    for rank, plan in enumerate(todo):
        prio = -rank  # earlier points first: an interruption loses only those in flight
        level = []
        for a, b in block_bounds(spec.paths, run.block_paths):
            fut = client.submit(
                simulate_block,
                plan.scenario,
                spec.model,
                plan.seed,
                a,
                b,
                plan.grid,
                plan.outcomes,
                keep,
                backend,
                priority=prio,
                key=f"block-{plan.key}-{a}-{b}",
            )
            blocks[fut.key] = b - a
            futures.append(fut)
            level.append(fut)
        depth = 0
        while len(level) > 1:  # the fixed tree: neighbours paired level by level
            depth += 1
            nxt = [
                client.submit(
                    merge_blocks,
                    level[i],
                    level[i + 1],
                    priority=prio,
                    key=f"merge-{plan.key}-{depth}-{i}",
                )
                for i in range(0, len(level) - 1, 2)
            ]
            level = nxt + ([level[-1]] if len(level) % 2 else [])
        fin = client.submit(
            render_point,
            level[0],
            plan,
            spec.model,
            backend,
            spec.closure,
            priority=prio,
            key=f"report-{plan.key}",
        )
        finals[fin.key] = plan
        futures.append(fin)
    pending = as_completed(futures)
    del futures, level  # only the iterator holds them now: finished results are released
    for fut in pending:
        if fut.key in blocks:
            if fut.status == "error":
                fut.result()  # raises the task's exception here
            if on_paths is not None:
                on_paths(blocks[fut.key])
        else:
            plan = finals[fut.key]
            row = write_point(out, plan, fut.result())
            run.computed.append(plan.point.index)
            if on_point is not None:
                on_point(plan.point.index, row)
        fut.release()
