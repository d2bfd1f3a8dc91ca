"""The ``braitenberg`` command (layer 7): simulate, run, analyze, recover.

Examples
--------
::

    braitenberg simulate config/fig3_moments.yaml --paths 15000 --out out/fig3
    braitenberg run config/fig2a_additive.yaml --episodes 50 --out out/run.bag
    braitenberg analyze out/run.bag --out out/analysis
    braitenberg recover out/broken.bag --out out/recovered.bag

Errors in the input (a bad scenario, an existing output, a damaged bag) end the command
with exit status 2 and a message naming the problem; nothing already written is touched.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Callable, Sequence

from . import __version__

log = logging.getLogger("braitenberg")

EXIT_USAGE = 2


class CLIError(Exception):
    """A user-facing error: printed without a traceback, exit status 2."""


def _progress(total: int, desc: str, unit: str) -> tuple[Callable[[int], None], Callable[[], None]]:
    """A tqdm bar (to stderr, only on a terminal or when long) as (update, close)."""
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit=unit, disable=None, dynamic_ncols=True, leave=False)
    return bar.update, bar.close


def _check_out_dir(out: Path, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise CLIError(f"--out {out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise CLIError(
            f"--out {out}: directory exists and is not empty; choose another or pass --force "
            "to replace the report files in it"
        )


def _load(path: str, overrides: dict | None = None):
    from .model import ScenarioError, load_scenario

    try:
        return load_scenario(path, overrides)
    except ScenarioError as exc:
        raise CLIError(str(exc)) from None


# ---- simulate -----------------------------------------------------------------------
def cmd_simulate(args: argparse.Namespace) -> int:
    """Batch ensemble without ROS, then the report."""
    from .analysis import Ensemble, write_report
    from .engines import simulate_ensemble

    overrides = {"seed": args.seed} if args.seed is not None else None
    scenario = _load(args.scenario, overrides)
    out = Path(args.out)
    _check_out_dir(out, args.force)
    if args.paths < 1:
        raise CLIError(f"--paths {args.paths}: must be >= 1")
    if args.record_every < 1:
        raise CLIError(f"--record-every {args.record_every}: must be >= 1")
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
    ens = Ensemble(scenario, res.model, res.seed, res.t, res.stats, res.paths, "simulate")
    summary = write_report(ens, out, plots=not args.no_plots)
    log.info("wrote %s: %s", out, ", ".join(summary["files"]))
    return 0


# ---- parser -----------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The argument parser (every option documented in --help)."""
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
        "simulate", help="batch ensemble without ROS -> moments.csv, theory.csv, summary.json, plots",
        description="Simulate an ensemble of paths with the vectorised Euler-Maruyama engine "
        "(no ROS) and compare its moments with the corrected moment equations and exact "
        "results. Path i depends only on (seed, i).",
    )
    s.add_argument("scenario", help="scenario file (a ROS 2 parameters YAML file, see config/)")
    s.add_argument("--paths", type=int, required=True, help="number of paths (>= 1)")
    s.add_argument("--model", choices=("sde", "sensor"), default="sde",
                   help="sde: eq. (6) corrected (default); sensor: raw noisy readings at the "
                   "true sensor positions through F, as the ROS loop computes")
    s.add_argument("--seed", type=int, help="root seed (default: the scenario's seed)")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--record-every", type=int, default=1, metavar="R",
                   help="record the moments every R steps (default 1)")
    s.add_argument("--keep-paths", type=int, default=500, metavar="K",
                   help="keep K individual paths for the plots and histogram (default 500)")
    s.add_argument("--workers", type=int, default=None,
                   help="worker processes (default: all CPUs); results do not depend on it")
    s.add_argument("--no-plots", action="store_true", help="write the tables only")
    s.add_argument("--force", action="store_true",
                   help="write into a non-empty output directory, replacing report files")
    s.set_defaults(func=cmd_simulate)
    for extra in _EXTRA_COMMANDS:
        extra(sub)
    return p


#: Subcommands registered by later layers of the CLI (run, analyze, recover).
_EXTRA_COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = []


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``braitenberg`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.DEBUG if args.verbose else logging.WARNING if args.quiet else logging.INFO
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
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
