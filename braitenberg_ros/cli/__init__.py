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
import sys
from collections.abc import Sequence

from .. import __version__
from .analyze import add_analyze
from .checks import EXIT_USAGE, CLIError
from .recover import add_recover
from .run import add_run
from .simulate import add_simulate
from .sweep import add_sweep
from .theory import add_theory

__all__ = ["EXIT_USAGE", "CLIError", "build_parser", "main"]

log = logging.getLogger("braitenberg")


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

    for add in (add_simulate, add_run, add_analyze, add_recover, add_theory, add_sweep):
        add(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``braitenberg`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.DEBUG if args.verbose else logging.WARNING if args.quiet else logging.INFO
    logging.basicConfig(
        level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr
    )
    try:
        return int(args.func(args) or 0)
    except CLIError as exc:
        log.error("%s", exc)
        return EXIT_USAGE
    except KeyboardInterrupt:
        log.warning("interrupted")
        return 130
