# SPDX-License-Identifier: Apache-2.0
"""The ``analyze`` subcommand: a recorded bag -> moments.csv, theory.csv, summary.json, plots."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from .checks import CLIError, check_out_dir, load_scenario_arg
from .theory import add_closure_option, write_and_judge

log = logging.getLogger("braitenberg")


def cmd_analyze(args: argparse.Namespace) -> int:
    """Analyse a recorded bag: write moments.csv, theory.csv, summary.json, plots."""
    from ..analysis.bag import load_bag_ensemble
    from ..bags import BagError
    from ..model import ScenarioError

    out = Path(args.out)
    check_out_dir(out, args.force)
    scenario = load_scenario_arg(args.scenario) if args.scenario else None
    _check_size(args.bag, args.namespace)
    try:
        ens = load_bag_ensemble(
            args.bag,
            scenario=scenario,
            namespace=args.namespace,
            skip_damaged=args.skip_damaged,
            include_irreproducible=args.include_irreproducible,
        )
    except (BagError, ScenarioError) as exc:
        raise CLIError(str(exc)) from None
    log.info(
        "%s: %d episode(s) of %d steps of %g s",
        args.bag,
        ens.stats.n,
        ens.scenario.n_steps,
        ens.scenario.step,
    )
    return write_and_judge(ens, out, args)


def add_analyze(sub: argparse._SubParsersAction) -> None:
    """Register the ``analyze`` subcommand."""
    s = sub.add_parser(
        "analyze",
        help="recorded bag -> moments.csv, theory.csv, summary.json, plots",
        description="Split a recorded bag (topics odom and episode) into episodes, put them on "
        "the common time grid (t since each episode's start, theta unwrapped) and compare their "
        "moments with the theory, as 'simulate' does.",
    )
    s.add_argument(
        "bag",
        help="bag directory (from 'braitenberg run', the recorder or 'ros2 bag record -s mcap')",
    )
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--scenario", help="scenario file (default: the one stored in the bag)")
    s.add_argument("--namespace", default="", help="namespace of the recorded topics")
    s.add_argument("--no-plots", action="store_true", help="write the tables only")
    s.add_argument(
        "--force",
        action="store_true",
        help="write into a non-empty output directory, replacing report files",
    )
    s.add_argument(
        "--skip-damaged",
        action="store_true",
        help="analyse a bag with damaged chunks (CRC failed) without them and the "
        "episodes they held, with a warning (default: refuse it, exit 2)",
    )
    s.add_argument(
        "--include-irreproducible",
        action="store_true",
        help="keep the episodes the simulator did not call reproducible (lockstep "
        "timeouts, refused, conflicting, stray or withheld answers, intruders), "
        "labelled in summary.json 'episodes' (default: leave them out, named in a "
        "warning)",
    )
    add_closure_option(s)
    s.set_defaults(func=cmd_analyze)


def _check_size(bag_path: str, namespace: str) -> None:
    """Say what the bag needs in memory; refuse (exit 2) a bag that cannot fit this machine."""
    from ..bags import BagError, open_bag
    from ..engines.budget import analyze_bytes, check_memory, gigabytes

    try:
        counts = open_bag(bag_path).message_counts
    except (BagError, OSError):
        return  # the reader names the problem below
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    need = analyze_bytes(counts.get(f"{ns}/odom", 0))
    log.info(
        "%s: %d odom messages, about %s GB of memory",
        bag_path,
        counts.get(f"{ns}/odom", 0),
        gigabytes(need),
    )
    try:
        check_memory(
            need,
            f"analyze {bag_path}",
            "analyse fewer episodes (split the bag, or record fewer per bag)",
        )
    except MemoryError as exc:
        raise CLIError(str(exc)) from None
