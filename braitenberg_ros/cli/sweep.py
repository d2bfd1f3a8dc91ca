# SPDX-License-Identifier: Apache-2.0
"""The ``sweep`` subcommand: a parameter sweep on Dask distributed (:mod:`braitenberg_ros.sweeps`).

``braitenberg sweep SWEEP.yaml --out DIR [--scheduler ADDRESS] [--workers N]`` validates
every point of the sweep file, runs the points not yet stored in DIR on a LocalCluster (or
the scheduler at ADDRESS) with progress bars over points and paths, and writes
points.csv, points.parquet, moments.nc and sweep.png.  Bad input -- a sweep file error
naming the point and key, an unreachable scheduler, ``--workers`` < 1 -- is exit status 2
(:class:`~braitenberg_ros.cli.checks.CLIError`) before anything is computed.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

from .checks import CLIError, float_option

__all__ = ["add_sweep", "cmd_sweep"]

log = logging.getLogger("braitenberg")


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run a parameter sweep on Dask distributed -> points.csv, points.parquet, moments.nc."""
    from tqdm import tqdm

    from ..sweeps import SweepError, load_sweep, run_sweep

    if not args.verbose:  # Dask logs every worker's start and stop at INFO
        import distributed  # noqa: F401 - configures its loggers on import; quieten them after

        logging.getLogger("distributed").setLevel(logging.WARNING)
    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers {args.workers}: must be >= 1")
    if args.workers is not None and args.scheduler:
        raise CLIError(
            "--workers starts a LocalCluster of that size; with --scheduler the "
            "running cluster's workers are used: give one of the two"
        )
    try:
        spec = load_sweep(args.sweep)
    except SweepError as exc:
        raise CLIError(str(exc)) from None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CLIError(f"--out {out}: exists and is not a directory")
    bars: list[Any] = []

    def start(points: int, paths: int) -> None:
        bars.append(tqdm(total=points, desc="points", unit="point", disable=None, position=0))
        bars.append(
            tqdm(total=paths, desc="paths", unit="path", disable=None, position=1, unit_scale=True)
        )

    log.info(
        "sweep %s: %d point(s) x %d paths (%s model) -> %s",
        args.sweep,
        len(spec.points),
        spec.paths,
        spec.model,
        out,
    )
    try:
        res = run_sweep(
            spec,
            out,
            scheduler=args.scheduler,
            workers=args.workers,
            connect_timeout=args.connect_timeout,
            plots=not args.no_plots,
            on_start=start,
            on_paths=lambda n: bars[1].update(n),
            on_point=lambda i, row: bars[0].update(1),
        )
    except SweepError as exc:
        raise CLIError(str(exc)) from None
    finally:
        for bar in bars:
            bar.close()
    log.info(
        "%d point(s) computed, %d already in %s; wrote %s",
        len(res.computed),
        len(res.skipped),
        out,
        ", ".join(res.files),
    )
    return 0


def add_sweep(sub: argparse._SubParsersAction) -> None:
    """Register the ``sweep`` subcommand."""
    s = sub.add_parser(
        "sweep",
        help="parameter sweep on Dask distributed -> points.csv, moments.nc, sweep.png",
        description="Run every point of a sweep file (a scenario, a grid or list of points of "
        "flat scenario keys, paths per point, seed) as blocks of paths on Dask distributed: a "
        "LocalCluster here by default, or the scheduler at --scheduler. Finished points are "
        "stored under DIR/points as they complete; rerunning skips them. The tables do not "
        "depend on the number of workers or the block size. See config/sweeps/.",
    )
    s.add_argument("sweep", help="sweep file (YAML, see config/sweeps/)")
    s.add_argument("--out", required=True, help="output directory (created; resumed if it exists)")
    s.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="address of a running Dask scheduler (tcp://host:8786); default: start "
        "a LocalCluster on this machine",
    )
    s.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="LocalCluster worker processes (default: the CPUs available)",
    )
    s.add_argument(
        "--connect-timeout",
        type=float_option(0.0, 86400.0, low_open=True),
        default=5.0,
        metavar="S",
        help="give up on a scheduler that does not answer as one within S seconds, "
        "handshake included (default 5)",
    )
    s.add_argument("--no-plots", action="store_true", help="write the tables only")
    s.set_defaults(func=cmd_sweep)
