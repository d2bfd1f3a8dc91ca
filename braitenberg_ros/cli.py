# SPDX-License-Identifier: Apache-2.0
"""The ``braitenberg`` command (layer 7): simulate, run, analyze, recover.

Examples
--------
::

    braitenberg simulate config/fig3_moments.yaml --paths 15000 --out out/fig3
    braitenberg run config/fig2a_additive.yaml --episodes 50 --out out/run1
    braitenberg analyze out/run1 --out out/analysis
    braitenberg recover out/broken --out out/recovered

Errors in the input (a bad scenario, an existing output, a damaged bag) end the command
with exit status 2 and a message naming the problem; nothing already written is touched.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from . import __version__

log = logging.getLogger("braitenberg")

EXIT_USAGE = 2


class CLIError(Exception):
    """A user-facing error: printed without a traceback, exit status 2."""


def _progress(total: int, desc: str, unit: str) -> tuple[Callable[[int], None], Callable[[], None]]:
    """Make a tqdm bar (to stderr, only on a terminal or when long) as (update, close)."""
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
    from .analysis import write_report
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
    summary = write_report(res, out, plots=not args.no_plots)
    log.info("wrote %s: %s", out, ", ".join(summary["files"]))
    return 0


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


# ---- run ----------------------------------------------------------------------------
def cmd_run(args: argparse.Namespace) -> int:
    """Lockstep episodes with simulator, controller and recorder in one process -> a bag."""
    import signal

    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from .bags import BagError
    from .nodes.params import scenario_overrides
    from .nodes.recorder import RecorderError, RecorderNode
    from .nodes.runner import DEFAULT_EXECUTOR, run

    overrides = {"seed": args.seed} if args.seed is not None else None
    scenario = _load(args.scenario, overrides)
    out = Path(args.out)
    if out.exists() or out.is_symlink():
        raise CLIError(
            f"--out {out}: already exists; a bag is never overwritten (choose a new name)"
        )
    if args.episodes < 1:
        raise CLIError(f"--episodes {args.episodes}: must be >= 1")
    ns = "/" + args.namespace.strip("/") if args.namespace.strip("/") else ""
    ctx = Context()
    # rclpy's SIGINT handler shuts the context down, which ends the run's spin at once.
    rclpy.init(context=ctx, domain_id=args.domain_id,
               signal_handler_options=SignalHandlerOptions.SIGINT)
    total = args.episodes * scenario.n_steps
    update, close_bar = _progress(total, "steps", "step")
    shown = [0]

    def progress(done: int, _total: int) -> None:
        update(done - shown[0])
        shown[0] = done

    rec = None
    try:
        try:
            rec = RecorderNode(
                output=out, context=ctx, namespace=ns or None,
                parameter_overrides=scenario_overrides(scenario),
                compression=args.compression, flush_interval=args.flush_interval,
                custom_data={"command": "braitenberg run", "episodes_requested": str(args.episodes),
                             "scenario_file_path": str(args.scenario)},
            )
        except (RecorderError, BagError) as exc:
            raise CLIError(str(exc)) from None
        log.info("running %d lockstep episodes of %s (seed %d, %d steps of %g s) -> %s",
                 args.episodes, args.scenario, scenario.seed, scenario.n_steps, scenario.step, out)
        # run() returns once the recorder has taken everything published (res.drained).
        res = run(scenario, args.episodes, context=ctx, extra_nodes=[rec],
                  executor=args.executor or DEFAULT_EXECUTOR, progress=progress,
                  namespace=args.namespace)
        # Finish the bag even if Ctrl-C is pressed again now.
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            counts = rec.close({
                "episodes": str(len(res.episodes)), "interrupted": str(res.interrupted).lower(),
                "lockstep_timeouts": str(res.lockstep_timeouts),
                "steps_per_second": f"{res.steps_per_second:.1f}",
            })
        finally:
            signal.signal(signal.SIGINT, previous)
    finally:
        close_bar()
        if rec is not None:
            rec.close()
            rec.destroy_node()
        rclpy.try_shutdown(context=ctx)
    lost = {k: n - counts.get(k, 0) for k, n in res.published.items() if counts.get(k, 0) < n}
    log.info("wrote %s: %d episode(s), %.0f steps/s; %s", out, len(res.episodes),
             res.steps_per_second, ", ".join(f"{k} {v}" for k, v in counts.items()))
    if lost and not res.interrupted:
        log.warning("messages published but not recorded: %s", lost)
    if res.lockstep_timeouts:
        log.warning("%d lockstep timeouts: the run is not reproducible", res.lockstep_timeouts)
    if res.interrupted:
        log.warning("interrupted after %d of %d episodes; the bag is finished", len(res.episodes),
                    args.episodes)
        return 130
    return 0


def _add_run(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser(
        "run", help="simulator + controller + recorder in one process -> a bag",
        description="Run N lockstep episodes of the ROS 2 nodes (simulator, controller) in one "
        "process and record every topic into a rosbag2-compatible MCAP bag. Episode i equals "
        "path i of 'simulate --model sensor' with the same seed. Ctrl-C stops the run and "
        "finishes the bag.",
    )
    s.add_argument("scenario", help="scenario file (a ROS 2 parameters YAML file, see config/)")
    s.add_argument("--episodes", type=int, required=True, help="number of episodes (>= 1)")
    s.add_argument("--seed", type=int, help="root seed (default: the scenario's seed)")
    s.add_argument("--out", required=True, help="bag directory to create (must not exist)")
    s.add_argument("--executor", choices=("events", "single"), default=None,
                   help="rclpy executor (default: the runner's, EventsExecutor)")
    s.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd",
                   help="MCAP chunk compression (default zstd)")
    s.add_argument("--flush-interval", type=float, default=1.0, metavar="S",
                   help="finish a chunk once it is S seconds old "
                   "(bounds a crash's loss; default 1)")
    s.add_argument("--namespace", default="", help="ROS namespace of the nodes (default none)")
    s.add_argument("--domain-id", type=int, default=None,
                   help="ROS domain id (default $ROS_DOMAIN_ID or 0)")
    s.set_defaults(func=cmd_run)


# ---- analyze ----------------------------------------------------------------------
def cmd_analyze(args: argparse.Namespace) -> int:
    """Analyse a recorded bag -> moments.csv, theory.csv, summary.json, plots."""
    from .analysis import write_report
    from .analysis.bag import load_bag_ensemble
    from .bags import BagError
    from .model import ScenarioError

    out = Path(args.out)
    _check_out_dir(out, args.force)
    scenario = _load(args.scenario) if args.scenario else None
    try:
        ens = load_bag_ensemble(args.bag, scenario=scenario, namespace=args.namespace)
    except (BagError, ScenarioError) as exc:
        raise CLIError(str(exc)) from None
    log.info("%s: %d episode(s) of %d steps of %g s", args.bag, ens.stats.n,
             ens.scenario.n_steps, ens.scenario.step)
    summary = write_report(ens, out, plots=not args.no_plots)
    log.info("wrote %s: %s", out, ", ".join(summary["files"]))
    return 0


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
    s.set_defaults(func=cmd_analyze)


# ---- recover ----------------------------------------------------------------------
def cmd_recover(args: argparse.Namespace) -> int:
    """Rewrite the readable part of a bag whose writer died into a clean bag."""
    from .bags import BagError, recover_bag

    try:
        report = recover_bag(args.broken, args.out)
    except BagError as exc:
        raise CLIError(str(exc)) from None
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


_EXTRA_COMMANDS.extend([_add_run, _add_analyze, _add_recover])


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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
