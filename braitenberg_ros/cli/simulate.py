# SPDX-License-Identifier: Apache-2.0
"""The ``simulate`` subcommand: a batch ensemble without ROS, then the report."""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path
from typing import Any

from .checks import (
    CLIError,
    check_out_dir,
    int_option,
    load_scenario_arg,
    progress_bar,
    seed_option,
)
from .theory import add_closure_option, write_and_judge

log = logging.getLogger("braitenberg")


def cmd_simulate(args: argparse.Namespace) -> int:
    """Batch ensemble without ROS, then the report."""
    from ..engines import simulate_ensemble
    from ..engines.budget import check_memory, ensemble_bytes

    overrides = {"seed": args.seed} if args.seed is not None else None
    scenario = load_scenario_arg(args.scenario, overrides)
    out = Path(args.out)
    check_out_dir(out, args.force)
    workers = args.workers or (os.cpu_count() or 1)
    need = ensemble_bytes(
        scenario.n_steps, args.paths, args.record_every, min(args.keep_paths, args.paths), workers
    )
    try:
        check_memory(
            need,
            f"--paths {args.paths} --record-every {args.record_every} --keep-paths "
            f"{args.keep_paths} with {scenario.n_steps} steps",
        )
    except MemoryError as exc:
        raise CLIError(str(exc)) from None
    log.info(
        "simulating %d paths of %s (%s model, seed %d, %d steps of %g s; about %.3g GB of memory)",
        args.paths,
        args.scenario,
        args.model,
        scenario.seed,
        scenario.n_steps,
        scenario.step,
        need / 1e9,
    )
    goal = _goal(scenario)
    update, close = progress_bar(args.paths, "paths", "path")
    try:
        res = simulate_ensemble(
            scenario,
            args.paths,
            args.model,
            record_every=args.record_every,
            keep_paths=min(args.keep_paths, args.paths),
            workers=args.workers,
            progress=update,
            goal=goal,
        )
    finally:
        close()
    return write_and_judge(res, out, args)


def _goal(scenario: Any) -> tuple[tuple[float, float], float] | None:
    """Return the disc of the report's first passage (a Gaussian source), counted in the run."""
    from ..theory import goal_disc, has_source

    return goal_disc(scenario) if has_source(scenario) else None


def add_simulate(sub: argparse._SubParsersAction) -> None:
    """Register the ``simulate`` subcommand."""
    s = sub.add_parser(
        "simulate",
        help="batch ensemble without ROS -> moments.csv, theory.csv, summary.json, plots",
        description="Simulate an ensemble of paths with the vectorised Euler-Maruyama engine "
        "(no ROS) and compare its moments with the corrected moment equations and exact "
        "results. Path i depends only on (seed, i).",
    )
    s.add_argument("scenario", help="scenario file (a ROS 2 parameters YAML file, see config/)")
    s.add_argument("--paths", type=int_option(1), required=True, help="number of paths (>= 1)")
    s.add_argument(
        "--model",
        choices=("sde", "sensor"),
        default="sde",
        help="sde: eq. (6) corrected (default); sensor: raw noisy readings at the "
        "true sensor positions through F, as the ROS loop computes",
    )
    s.add_argument(
        "--seed",
        type=seed_option(),
        help="root seed, 0 to 2**63 - 1 (default: the scenario's seed)",
    )
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument(
        "--record-every",
        type=int_option(1),
        default=1,
        metavar="R",
        help="record the moments every R steps (default 1)",
    )
    s.add_argument(
        "--keep-paths",
        type=int_option(0),
        default=500,
        metavar="K",
        help="keep K individual paths for the plots and histogram (default 500)",
    )
    s.add_argument(
        "--workers",
        type=int_option(1, 1024),
        default=None,
        help="worker processes (default: all CPUs); results do not depend on it",
    )
    s.add_argument("--no-plots", action="store_true", help="write the tables only")
    s.add_argument(
        "--force",
        action="store_true",
        help="write into a non-empty output directory, replacing report files",
    )
    add_closure_option(s)
    s.set_defaults(func=cmd_simulate)
