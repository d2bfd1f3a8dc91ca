# SPDX-License-Identifier: Apache-2.0
"""The ``theory`` subcommand and the ``--closure`` option of ``simulate`` and ``analyze``.

``braitenberg theory SCENARIO --model sde|sensor --closure taylor|unscented|mixture
[--step H] --out DIR`` writes ``DIR/theory.csv`` (the moments.csv columns, ``n`` empty, a
row at every step from t = 0 to the duration) from :func:`~braitenberg_ros.theory.
closure_moments`, with no Monte Carlo, and for a scenario with a Gaussian source
``DIR/first_passage.csv`` (``t,reached``: P(tau_R <= t), the probability of having been
within R = ``--radius`` (default the source's length) of it, :func:`~braitenberg_ros.
theory.first_passage`) unless ``--no-first-passage``.  Bad input (an unknown closure or
model, a step that does not divide the duration, a scenario the closure cannot handle, a
radius <= 0, ``--radius`` for a scenario without a source or with ``--no-first-passage``)
is exit status 2 with a message naming it; a closure whose moments overflow writes NaN
rows from then on and exits 1.  :func:`log_bands` states, after ``simulate`` or
``analyze``, how long each closure stays in the Monte Carlo band.
"""

from __future__ import annotations

import argparse
import logging
import math
import time
from pathlib import Path
from typing import Any

from ..model.enums import Closure, ModelKind
from .checks import CLIError, check_out_dir

#: Choices of --closure and --model (from the enums: ``--help`` imports no scipy).
CLOSURES = tuple(str(c) for c in Closure)
MODELS = tuple(str(k) for k in ModelKind)

__all__ = ["add_closure_option", "add_theory", "cmd_theory", "log_bands", "write_and_judge"]

log = logging.getLogger("braitenberg")


def add_closure_option(s: argparse.ArgumentParser) -> None:
    """Add ``--closure`` (default mixture) to a report-writing subcommand."""
    s.add_argument(
        "--closure",
        choices=CLOSURES,
        default="mixture",
        help="closure written to theory.csv (default mixture); summary.json and "
        "moments.png compare every closure with the data",
    )


def log_bands(summary: dict[str, Any]) -> int:
    """State how long each closure stays in the band; 1 if theory.csv's closure diverged."""
    from ..analysis import band_lines

    for line in band_lines(summary):
        log.info("%s", line)
    if summary["closures"][summary["closure"]]["diverged_at"] is not None:
        log.error(
            "the %s closure of theory.csv diverges: its rows are NaN from then on (exit status 1)",
            summary["closure"],
        )
        return 1
    return 0


def write_and_judge(ens: Any, out: Path, args: argparse.Namespace, **report: Any) -> int:
    """Write the report of ``ens`` (simulate, analyze), state the bands; the exit status."""
    from ..analysis import write_report

    try:
        summary = write_report(ens, out, plots=not args.no_plots, closure=args.closure, **report)
    except OSError as exc:
        raise CLIError(f"--out {out}: cannot write the report: {exc.strerror or exc}") from None
    status = log_bands(summary)
    log.info("wrote %s: %s", out, ", ".join(summary["files"]))
    return status


def cmd_theory(args: argparse.Namespace) -> int:
    """Write a closure's moments on the EM moment map to theory.csv (no Monte Carlo)."""
    from ..analysis import write_first_passage_csv, write_moments_csv
    from ..model import ScenarioError, load_scenario
    from ..theory import ClosureError, closure_moments

    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        raise CLIError(str(exc)) from None
    out = Path(args.out)
    check_out_dir(out, args.force)
    _check_theory_size(scenario, args.step)
    want_fp = not args.no_first_passage and _check_radius(scenario, args)
    t0 = time.perf_counter()
    try:
        sol = closure_moments(scenario, args.model, args.closure, args.step)
    except ClosureError as exc:
        raise CLIError(f"{args.scenario}: {exc}") from None
    wall = time.perf_counter() - t0
    fp = _first_passage(scenario, args) if want_fp else None
    out.mkdir(parents=True, exist_ok=True)
    write_moments_csv(out / "theory.csv", sol.t, sol.mean, sol.cov, None)
    if fp is not None:
        write_first_passage_csv(out / "first_passage.csv", fp.t, fp.reached)
        med = fp.median()
        log.info(
            "first passage to |p - c| < %g m: P(tau <= %g s) = %.4f, median %s -> %s",
            fp.radius,
            fp.t[-1],
            fp.reached[-1],
            "not reached" if med is None else f"{med:g} s",
            out / "first_passage.csv",
        )
    log.info(
        "%s closure of the %s model, %d steps of %g s in %.2f s (%d component(s) at the end) -> %s",
        args.closure,
        args.model,
        len(sol.t) - 1,
        sol.h,
        wall,
        sol.components[-1],
        out / "theory.csv",
    )
    if sol.saturated:
        log.warning(
            "the mixture reached its maximum number of components; splits were "
            "refused from then on, so its later moments are less accurate"
        )
    if sol.diverged_at is not None:
        log.error(
            "the %s closure's moments overflow at t = %g s: theory.csv is NaN from "
            "then on (exit status 1)",
            args.closure,
            sol.diverged_at,
        )
        return 1
    return 0


def _check_theory_size(scenario: Any, step: float | None) -> None:
    """Refuse (exit 2) a ``--step`` whose number of steps or memory cannot fit; say the need."""
    if step is None:
        return
    from ..engines.budget import check_memory, theory_bytes
    from ..model.schema import MAX_STEPS

    if not (math.isfinite(step) and step > 0):
        raise CLIError(f"--step {step!r}: must be a positive number of seconds")
    n = scenario.duration / step
    what = f"--step {step:g} with the duration {scenario.duration:g} s of {scenario.source}"
    if n > MAX_STEPS:
        raise CLIError(
            f"{what}: {n:.3g} steps; at most {MAX_STEPS} (as for a scenario's "
            "duration / step): use a larger --step"
        )
    need = theory_bytes(round(n))
    log.info("theory: %d steps of %g s, about %.3g GB of memory", round(n), step, need / 1e9)
    try:
        check_memory(need, what, "use a larger --step")
    except MemoryError as exc:
        raise CLIError(str(exc)) from None


def _check_radius(scenario: Any, args: argparse.Namespace) -> bool:
    """Whether to write first_passage.csv; a bad --radius or one without a source: CLIError."""
    from ..theory import ClosureError, goal_disc, has_source

    if args.radius is None and not has_source(scenario):
        return False
    try:
        goal_disc(scenario, args.radius)
    except ClosureError as exc:
        raise CLIError(f"{args.scenario}: --radius: {exc}") from None
    return True


def _first_passage(scenario: Any, args: argparse.Namespace) -> Any:
    """Return the first-passage theory of the source (--radius checked already)."""
    from ..theory import ClosureError, first_passage

    try:
        return first_passage(scenario, args.model, args.radius, args.step)
    except ClosureError as exc:
        raise CLIError(f"{args.scenario}: --radius: {exc}") from None


def add_theory(sub: argparse._SubParsersAction) -> None:
    """Register the ``theory`` subcommand."""
    s = sub.add_parser(
        "theory",
        help="moment closure of a scenario -> theory.csv (no Monte Carlo)",
        description="Propagate the mean and covariance of the sde or sensor model with a "
        "moment closure on the Euler-Maruyama moment map, from the scenario's deterministic "
        "start, and write theory.csv (the moments.csv columns, n empty, a row at every step "
        "from t = 0 to the duration).",
    )
    s.add_argument("scenario", help="scenario file (a ROS 2 parameters YAML file, see config/)")
    s.add_argument(
        "--model",
        choices=MODELS,
        required=True,
        help="sde: eq. (6) corrected; sensor: raw noisy readings at the true sensor "
        "positions through F, as the ROS loop computes",
    )
    s.add_argument(
        "--closure",
        choices=CLOSURES,
        required=True,
        help="taylor: the corrected (13)-(14); unscented: 6-point cubature; "
        "mixture: Gaussian sum with adaptive splitting",
    )
    s.add_argument(
        "--step",
        type=float,
        default=None,
        metavar="H",
        help="step h in s (default the scenario's; must divide the duration)",
    )
    fp = s.add_mutually_exclusive_group()
    fp.add_argument(
        "--radius",
        type=float,
        default=None,
        metavar="R",
        help="goal disc |p - c| < R around the Gaussian source for first_passage.csv "
        "(m, > 0; default the source's length)",
    )
    fp.add_argument(
        "--no-first-passage",
        action="store_true",
        help="do not write first_passage.csv (for a Gaussian source its theory, a second "
        "Gaussian sum propagated with the goal disc absorbing, is most of the command's time)",
    )
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument(
        "--force",
        action="store_true",
        help="write into a non-empty output directory, replacing theory.csv",
    )
    s.set_defaults(func=cmd_theory)
