# SPDX-License-Identifier: Apache-2.0
"""The ``braitenberg`` command (layer 7): simulate, run, analyze, recover, theory, sweep.

Examples
--------
::

    braitenberg simulate config/fig3_moments.yaml --paths 15000 --out out/fig3
    braitenberg run config/fig2a_additive.yaml --episodes 50 --out out/run1
    braitenberg analyze out/run1 --out out/analysis
    braitenberg recover out/broken --out out/recovered
    braitenberg theory config/fig3_moments.yaml --model sensor --closure mixture --out out/th
    braitenberg sweep config/sweeps/gradient_kappa.yaml --out out/kappa

Errors in the input (a bad scenario, an existing output, a damaged bag) end the command
with exit status 2 and a message naming the problem; nothing already written is touched.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from . import __version__
from .cli_checks import CLIError
from .cli_checks import check_out_dir as _check_out_dir
from .cli_checks import int_option as _int_option
from .cli_checks import seed_option as _seed_option
from .cli_sweep import add_sweep as _add_sweep
from .cli_theory import add_closure_option as _add_closure_option
from .cli_theory import add_theory as _add_theory
from .cli_theory import log_bands as _log_bands

log = logging.getLogger("braitenberg")

EXIT_USAGE = 2


def _progress(total: int, desc: str, unit: str) -> tuple[Callable[[int], None], Callable[[], None]]:
    """Open a tqdm bar (to stderr, only on a terminal or when long); return (update, close)."""
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit=unit, disable=None, dynamic_ncols=True, leave=False)
    return bar.update, bar.close


def _load(path: str, overrides: dict | None = None):
    from .model import ScenarioError, load_scenario

    try:
        return load_scenario(path, overrides)
    except ScenarioError as exc:
        raise CLIError(str(exc)) from None


# ---- simulate -----------------------------------------------------------------------
def cmd_simulate(args: argparse.Namespace) -> int:
    """Batch ensemble without ROS, then the report."""
    from .analysis import write_report
    from .engines import simulate_ensemble
    from .engines.budget import check_memory, ensemble_bytes

    overrides = {"seed": args.seed} if args.seed is not None else None
    scenario = _load(args.scenario, overrides)
    out = Path(args.out)
    _check_out_dir(out, args.force)
    workers = args.workers or (os.cpu_count() or 1)
    try:
        check_memory(
            ensemble_bytes(scenario.n_steps, args.paths, args.record_every,
                           min(args.keep_paths, args.paths), workers),
            f"--paths {args.paths} --record-every {args.record_every} --keep-paths "
            f"{args.keep_paths} with {scenario.n_steps} steps",
        )
    except MemoryError as exc:
        raise CLIError(str(exc)) from None
    log.info("simulating %d paths of %s (%s model, seed %d, %d steps of %g s)", args.paths,
             args.scenario, args.model, scenario.seed, scenario.n_steps, scenario.step)
    update, close = _progress(args.paths, "paths", "path")
    try:
        res = simulate_ensemble(
            scenario, args.paths, args.model, record_every=args.record_every,
            keep_paths=min(args.keep_paths, args.paths), workers=args.workers, progress=update,
        )
    finally:
        close()
    try:
        summary = write_report(res, out, plots=not args.no_plots, closure=args.closure)
    except OSError as exc:
        raise CLIError(f"--out {out}: cannot write the report: {exc}") from None
    status = _log_bands(summary)
    log.info("wrote %s: %s", out, ", ".join(summary["files"]))
    return status


# ---- parser -----------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser (every option documented in --help)."""
    p = argparse.ArgumentParser(
        prog="braitenberg",
        description="Braitenberg vehicle 3a with noisy sensors: batch ensembles, the ROS 2 "
        "pipeline, rosbag2 MCAP recording and analysis against the drift-diffusion theory.",
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    p.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser(
        "simulate",
        help="batch ensemble without ROS -> moments.csv, theory.csv, summary.json, plots",
        description="Simulate an ensemble of paths with the vectorised Euler-Maruyama engine "
        "(no ROS) and compare its moments with the corrected moment equations and exact "
        "results. Path i depends only on (seed, i).",
    )
    s.add_argument("scenario", help="scenario file (a ROS 2 parameters YAML file, see config/)")
    s.add_argument("--paths", type=_int_option(1), required=True, help="number of paths (>= 1)")
    s.add_argument("--model", choices=("sde", "sensor"), default="sde",
                   help="sde: eq. (6) corrected (default); sensor: raw noisy readings at the "
                   "true sensor positions through F, as the ROS loop computes")
    s.add_argument("--seed", type=_seed_option(),
                   help="root seed, 0 to 2**63 - 1 (default: the scenario's seed)")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--record-every", type=_int_option(1), default=1, metavar="R",
                   help="record the moments every R steps (default 1)")
    s.add_argument("--keep-paths", type=_int_option(0), default=500, metavar="K",
                   help="keep K individual paths for the plots and histogram (default 500)")
    s.add_argument("--workers", type=_int_option(1, 1024), default=None,
                   help="worker processes (default: all CPUs); results do not depend on it")
    s.add_argument("--no-plots", action="store_true", help="write the tables only")
    s.add_argument("--force", action="store_true",
                   help="write into a non-empty output directory, replacing report files")
    _add_closure_option(s)
    s.set_defaults(func=cmd_simulate)
    for add in (_add_run, _add_analyze, _add_recover, _add_theory, _add_sweep):
        add(sub)
    return p


# ---- run ----------------------------------------------------------------------------
def _add_run(sub: argparse._SubParsersAction) -> None:
    """Add the ``run`` subcommand (parser and handler in :mod:`braitenberg_ros.cli_run`)."""
    from .cli_run import add_run

    add_run(sub)


# ---- analyze ----------------------------------------------------------------------
def cmd_analyze(args: argparse.Namespace) -> int:
    """Analyse a recorded bag: write moments.csv, theory.csv, summary.json, plots."""
    from .analysis import write_report
    from .analysis.bag import load_bag_ensemble
    from .bags import BagError
    from .model import ScenarioError

    out = Path(args.out)
    _check_out_dir(out, args.force)
    scenario = _load(args.scenario) if args.scenario else None
    try:
        ens = load_bag_ensemble(args.bag, scenario=scenario, namespace=args.namespace,
                                skip_damaged=args.skip_damaged)
    except (BagError, ScenarioError) as exc:
        raise CLIError(str(exc)) from None
    log.info("%s: %d episode(s) of %d steps of %g s", args.bag, ens.stats.n,
             ens.scenario.n_steps, ens.scenario.step)
    try:
        summary = write_report(ens, out, plots=not args.no_plots, closure=args.closure)
    except OSError as exc:
        raise CLIError(f"cannot write the report into {out}: {exc.strerror or exc}") from None
    status = _log_bands(summary)
    log.info("wrote %s: %s", out, ", ".join(summary["files"]))
    return status


def _add_analyze(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser(
        "analyze", help="recorded bag -> moments.csv, theory.csv, summary.json, plots",
        description="Split a recorded bag (topics odom and episode) into episodes, put them on "
        "the common time grid (t since each episode's start, theta unwrapped) and compare their "
        "moments with the theory, as 'simulate' does.",
    )
    s.add_argument("bag", help="bag directory (from 'braitenberg run', the recorder or "
                   "'ros2 bag record -s mcap')")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--scenario", help="scenario file (default: the one stored in the bag)")
    s.add_argument("--namespace", default="", help="namespace of the recorded topics")
    s.add_argument("--no-plots", action="store_true", help="write the tables only")
    s.add_argument("--force", action="store_true",
                   help="write into a non-empty output directory, replacing report files")
    s.add_argument("--skip-damaged", action="store_true",
                   help="analyse a bag with damaged chunks (CRC failed) without them and the "
                   "episodes they held, with a warning (default: refuse it, exit 2)")
    _add_closure_option(s)
    s.set_defaults(func=cmd_analyze)


# ---- recover ----------------------------------------------------------------------
def cmd_recover(args: argparse.Namespace) -> int:
    """Rewrite the readable part of a bag whose writer died into a clean bag."""
    from .bags import BagError, recover_bag

    try:
        report = recover_bag(args.broken, args.out)
    except (BagError, OSError) as exc:
        raise CLIError(str(exc)) from None
    if report.damage:
        log.warning("left out %d damaged part(s) of %s (named above); the recovered bag holds "
                    "only CRC-checked data", len(report.damage), args.broken)
    log.info("%s", report.summary())
    return 0


def _add_recover(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser(
        "recover", help="rebuild a clean bag from one whose writer died",
        description="Read every complete chunk of a bag left without summary, footer or "
        "metadata.yaml (e.g. after SIGKILL) and write it into a new, clean bag.",
    )
    s.add_argument("broken", help="the damaged bag directory or .mcap file")
    s.add_argument("--out", required=True, help="new bag directory (must not exist)")
    s.set_defaults(func=cmd_recover)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``braitenberg`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.DEBUG if args.verbose else logging.WARNING if args.quiet else logging.INFO
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr)
    try:
        return int(args.func(args) or 0)
    except CLIError as exc:
        log.error("%s", exc)
        return EXIT_USAGE
    except KeyboardInterrupt:
        log.warning("interrupted")
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
