# SPDX-License-Identifier: Apache-2.0
"""The ``braitenberg run`` subcommand: lockstep episodes of the ROS nodes in one process -> a bag.

Isolation (a run never sees another's messages): unless ``--domain-id`` is given, the run
takes a private ROS domain reserved with ``domain_coordinator`` (as ROS 2's own tests do,
so concurrent runs and tests on one machine never share one), and discovery is limited to
this host (``--discovery localhost``, the default).  The simulator refuses to start while
another node publishes its sensor topics, /clock or stamped answers, and names every
foreign publisher it sees (``RunResult.intruders``).

Before anything runs, the scenario is checked against the speed limits
(:func:`braitenberg_ros.model.limits.speed_check`): commands the simulator would refuse
make the run differ from ``simulate``.

Exit status: 0 -- every episode complete and reproducible; 2 -- bad input (a scenario whose
commands would exceed the speed limits included, unless ``--allow-irreproducible``);
3 -- the run completed but is NOT reproducible (lockstep timeouts, refused commands or
conflicting answers), unless ``--allow-irreproducible``; 4 -- no episode could start within
``--start-timeout`` (default :data:`DEFAULT_START_TIMEOUT` s; e.g. another run on the same
``--domain-id`` and namespace, or a foreign ``cmd_vel_stamped`` publisher): the error names
what the simulator waited for and who held it, and the bag is finished with what it
recorded (custom_data ``gave_up``; answers withheld as long mid-run end it the same way); 128 + N
after signal N (SIGINT 130, SIGHUP 129, SIGTERM 143): the bag is finished exactly as after Ctrl-C.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
from pathlib import Path
from typing import Any

from .checks import (
    CLIError,
    check_out_dir,
    float_option,
    int_option,
    load_scenario_arg,
    namespace_option,
    progress_bar,
    schema_option,
    seed_option,
)

log = logging.getLogger("braitenberg")

#: Exit status of a completed run that is not reproducible.
EXIT_IRREPRODUCIBLE = 3
#: Exit status of a run whose first episode could not start within ``--start-timeout``.
EXIT_NOT_STARTED = 4
#: ``--start-timeout`` [s] unless the option or the scenario file's ``start_timeout`` says.
DEFAULT_START_TIMEOUT = 60.0
#: Signals that stop a run and finish its bag.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
DISCOVERY = ("localhost", "subnet", "system_default")


@contextlib.contextmanager
def _domain(requested: int | None) -> Any:
    """Yield the run's ROS domain: ``requested``, or one reserved for this run alone."""
    if requested is not None:
        yield requested
        return
    from ..nodes.domains import reserved_domain

    try:
        import domain_coordinator  # noqa: F401  (its absence is said here, by name)
    except ImportError:
        raise CLIError(
            "a private ROS domain needs domain_coordinator (pip install "
            "ros-jazzy-domain-coordinator, or apt ros-jazzy-domain-coordinator); "
            "or choose one with --domain-id"
        ) from None
    with reserved_domain() as domain:
        yield domain


def cmd_run(args: argparse.Namespace) -> int:
    """Lockstep episodes with simulator, controller and recorder in one process -> a bag."""
    from ..model.limits import speed_check

    overrides = {"seed": args.seed} if args.seed is not None else None
    scenario = load_scenario_arg(args.scenario, overrides)
    if args.start_timeout is not None or "start_timeout" not in scenario.runtime:
        limit = DEFAULT_START_TIMEOUT if args.start_timeout is None else args.start_timeout
        scenario = scenario.replace(start_timeout=limit)
    out = Path(args.out)
    if out.suffix == ".bag":  # rosbags' AnyReader reads any '*.bag' path as a ROS 1 bag
        raise CLIError(
            f"--out {out}: a bag directory ending in '.bag' is read as a ROS 1 bag "
            "file by rosbags (and fails); choose a name without the '.bag' suffix"
        )
    if args.follow_clock and args.domain_id is None:
        raise CLIError(
            "--follow-clock needs --domain-id: the time source to follow is on a "
            "domain you choose (a run's own reserved domain has none)"
        )
    check_out_dir(out, False, new=True)
    controller = _controller(args.controller)
    check = speed_check(scenario)
    if check.problems:
        if not args.allow_irreproducible:
            raise CLIError(
                "; ".join(check.problems) + " (pass --allow-irreproducible to run "
                "anyway; the run would not equal 'simulate')"
            )
        for problem in check.problems:
            log.warning("%s", problem)
    _check_disk(args.episodes, scenario, out)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = args.discovery.upper()
    with _domain(args.domain_id) as domain:
        log.info(
            "ROS domain %d (%s; discovery %s)",
            domain,
            "given" if args.domain_id is not None else "reserved for this run",
            args.discovery,
        )
        return _run(args, scenario, out, domain, controller)


def _check_disk(episodes: int, scenario: Any, out: Path) -> None:
    """Say how large the bag gets; refuse (exit 2) one that cannot fit on the disk."""
    import shutil

    from ..engines.budget import gigabytes, run_bag_bytes

    need = run_bag_bytes(episodes, scenario.n_steps)
    log.info(
        "%d episode(s) x %d steps: a bag of at most about %s GB",
        episodes,
        scenario.n_steps,
        gigabytes(need),
    )
    probe = out.parent if out.parent.exists() else Path(".")
    try:
        free = shutil.disk_usage(probe).free
    except OSError:
        return
    if need > free:
        raise CLIError(
            f"--episodes {episodes} with {scenario.n_steps} steps each: the bag may "
            f"need up to {gigabytes(need)} GB and {gigabytes(free)} GB are free "
            f"under {probe.resolve()}; record fewer episodes or a shorter duration"
        )


def _controller(spec: str | None) -> Any:
    """Resolve the ``--controller MODULE:FACTORY`` factory (None: the package's own)."""
    if spec is None:
        return None
    from ..testing import load_factory

    try:
        return load_factory(spec)
    except ValueError as exc:
        raise CLIError(str(exc)) from None


def _run(args: argparse.Namespace, scenario: Any, out: Path, domain: int, controller: Any) -> int:
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from ..bags import BagError
    from ..model import ScenarioError
    from ..nodes.params import scenario_overrides
    from ..nodes.recorder import RecorderError, RecorderNode
    from ..nodes.runner import DEFAULT_EXECUTOR, StartTimeout, robot_namespaces, run

    ns = robot_namespaces(args.namespace, 1)[0]
    received: list[int] = []

    def note(signum: int, _frame: Any) -> None:
        # rclpy's own handlers (installed by init below, for SIGINT and SIGTERM) shut the
        # context down from their thread, which ends the spin (the bag is then finished
        # below), and then call the handler that was there before: this one, which only
        # notes the signal.  Shutting rclpy down from a Python handler instead could
        # deadlock on a lock the interrupted code holds.
        received.append(signum)

    def hangup(signum: int, frame: Any) -> None:
        note(signum, frame)
        os.kill(os.getpid(), signal.SIGTERM)  # then exactly what SIGTERM does

    previous = {s: signal.signal(s, hangup if s == signal.SIGHUP else note) for s in STOP_SIGNALS}
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.ALL)
    total = args.robots * args.episodes * scenario.n_steps
    robots = list(robot_namespaces(args.namespace, args.robots))  # the runner's
    update, close_bar = progress_bar(total, "steps", "step")
    shown = [0]

    def progress(done: int, _total: int) -> None:
        update(done - shown[0])
        shown[0] = done

    rec = None
    try:
        try:
            rec = RecorderNode(
                output=out,
                context=ctx,
                namespace=ns or None,
                namespaces=robots if args.robots > 1 else None,
                parameter_overrides=scenario_overrides(scenario),
                compression=args.compression,
                flush_interval=args.flush_interval,
                custom_data={
                    "command": "braitenberg run",
                    "episodes_requested": str(args.episodes),
                    "scenario_file_path": str(args.scenario),
                    "robots": str(args.robots),
                    "controller": args.controller
                    or "braitenberg_ros.nodes.controller:ControllerNode",
                },
            )
        except (RecorderError, BagError, ScenarioError) as exc:
            raise CLIError(str(exc)) from None
        log.info(
            "running %d lockstep episodes of %s (seed %d, %d steps of %g s)%s -> %s",
            args.episodes,
            args.scenario,
            scenario.seed,
            scenario.n_steps,
            scenario.step,
            f" on each of {', '.join(robots)}" if args.robots > 1 else "",
            out,
        )
        # run() returns once the recorder has taken everything published (res.drained).
        try:
            res = run(
                scenario,
                args.episodes,
                context=ctx,
                extra_nodes=[rec],
                executor=args.executor or DEFAULT_EXECUTOR,
                progress=progress,
                namespace=args.namespace,
                robots=args.robots,
                wait_for=[rec.get_fully_qualified_name()],
                controller=controller,
                publish_clock=not args.follow_clock,
            )
        except StartTimeout as exc:
            log.error("%s", exc)
            rec.close({"gave_up": str(exc), "reproducible": "false"})
            return EXIT_NOT_STARTED
        # Finish the bag even if a signal comes again now.
        for s in STOP_SIGNALS:
            signal.signal(s, signal.SIG_IGN)
        c = res.counts
        counts = rec.close(
            {
                "episodes": str(len(res.episodes)),
                "interrupted": str(res.interrupted).lower(),
                "reproducible": str(res.reproducible).lower(),
                "lockstep_timeouts": str(c.timeouts),
                "refused_commands": str(c.refused),
                "conflicting_answers": str(c.conflict),
                "ignored_answers": str(c.ignored),
                "intruders": "; ".join(res.intruders),
                "steps_per_second": f"{res.steps_per_second:.1f}",
            }
        )
    finally:
        close_bar()
        if rec is not None:
            rec.close()
            rec.destroy_node()
        rclpy.try_shutdown(context=ctx)
        for s, handler in previous.items():
            signal.signal(s, handler)
    return _summary(args, res, counts, out, received)


def _summary(
    args: argparse.Namespace, res: Any, counts: dict, out: Path, received: list[int]
) -> int:
    """Log what the run did and turn it into the exit status (module docstring)."""
    lost = {k: n - counts[k] for k, n in res.published.items() if k in counts and counts[k] < n}
    log.info(
        "wrote %s: %d episode(s), %.0f steps/s; %s",
        out,
        len(res.episodes),
        res.steps_per_second,
        ", ".join(f"{k} {v}" for k, v in counts.items()),
    )
    c = res.counts
    if lost and not res.interrupted:
        log.warning("messages published but not recorded: %s", lost)
    if res.intruders:
        log.warning(
            "foreign publishers on the run's topics (their messages never reached the state): %s",
            "; ".join(res.intruders),
        )
    if c.ignored:
        log.warning(
            "answers ignored: %d late, %d duplicate, %d stale, %d unexpected, %d withheld",
            c.late,
            c.duplicate,
            c.stale,
            c.unexpected,
            c.held,
        )
    if received or res.interrupted:
        signum = received[0] if received else signal.SIGINT
        log.warning(
            "stopped by %s after %d of %d episodes; the bag is finished",
            signal.Signals(signum).name,
            len(res.episodes),
            args.episodes * args.robots,
        )
        return 128 + int(signum)
    if not res.reproducible:
        log.error(
            "the run is NOT reproducible: %d lockstep timeouts, %d refused commands, %d "
            "conflicting answers; its episodes differ from 'simulate --model sensor'",
            c.timeouts,
            c.refused,
            c.conflict,
        )
        return 0 if args.allow_irreproducible else EXIT_IRREPRODUCIBLE
    return 0


def add_run(sub: argparse._SubParsersAction) -> None:
    """Register the ``run`` subcommand."""
    s = sub.add_parser(
        "run",
        help="simulator + controller + recorder in one process -> a bag",
        description="Run N lockstep episodes of the ROS 2 nodes (simulator, controller) in one "
        "process and record every topic into a rosbag2-compatible MCAP bag. Episode i equals "
        "path i of 'simulate --model sensor' with the same seed. The run is isolated: a "
        "private ROS domain and localhost discovery unless told otherwise. SIGINT (Ctrl-C), "
        "SIGTERM and SIGHUP stop the run and finish the bag. Exit status: 0 reproducible, "
        "2 bad input, 3 completed but not reproducible, 4 not started within "
        "--start-timeout, 128+N after signal N.",
    )
    s.add_argument("scenario", help="scenario file (a ROS 2 parameters YAML file, see config/)")
    s.add_argument(
        "--episodes",
        type=schema_option("episodes", low=1),
        required=True,
        help="number of episodes (1 to 1e6)",
    )
    s.add_argument(
        "--seed",
        type=seed_option(),
        help="root seed, 0 to 2**63 - 1 (default: the scenario's seed)",
    )
    s.add_argument("--out", required=True, help="bag directory to create (must not exist)")
    s.add_argument(
        "--executor",
        choices=("events", "single"),
        default=None,
        help="rclpy executor (default: the runner's, EventsExecutor)",
    )
    s.add_argument(
        "--compression",
        choices=("zstd", "lz4", "none"),
        default="zstd",
        help="MCAP chunk compression (default zstd)",
    )
    s.add_argument(
        "--flush-interval",
        type=float_option(0.0, 3600.0, low_open=True),
        default=0.25,
        metavar="S",
        help="finish a chunk once it is S seconds old (bounds a crash's loss; default 0.25)",
    )
    s.add_argument(
        "--namespace",
        type=namespace_option(),
        default="",
        help="ROS namespace of the nodes (default none)",
    )
    s.add_argument(
        "--robots",
        type=int_option(1, 100),
        default=1,
        help="vehicles, each in <namespace>/robot<r> with the same scenario and "
        "seed, robot0 the time source, all in one bag (analyze --namespace "
        "/robot<r>); default 1, in <namespace> itself",
    )
    s.add_argument(
        "--follow-clock",
        action="store_true",
        help="publish no /clock: step at the ticks of the lockstep time source "
        "already on the domain (e.g. another run with the same --domain-id and "
        "another --namespace), so both run at once on one time axis",
    )
    s.add_argument(
        "--controller",
        metavar="MODULE:FACTORY",
        default=None,
        help="your own controller: FACTORY(context=, namespace=, "
        "parameter_overrides=) -> rclpy Node, importable from MODULE, answering "
        "each sensor pair on cmd_vel_stamped with its stamp (default: the package's "
        "vehicle 3a controller); recorded in the bag's custom_data",
    )
    s.add_argument(
        "--domain-id",
        type=int_option(0, 232),
        default=None,
        help="ROS domain id, 0 to 232 (default: a free domain reserved for this run "
        "with domain_coordinator; it is logged)",
    )
    s.add_argument(
        "--discovery",
        choices=DISCOVERY,
        default="localhost",
        help="ROS_AUTOMATIC_DISCOVERY_RANGE of the run (default localhost: nothing "
        "leaves this machine)",
    )
    s.add_argument(
        "--start-timeout",
        type=float_option(0.0, 1e6),
        default=None,
        metavar="S",
        help="give up (exit 4, naming what the simulator waited for and who held "
        "it) if the first episode cannot start within S seconds, e.g. while another "
        "run shares the domain and namespace; 0 = no bound (default: the scenario's "
        f"start_timeout, else {DEFAULT_START_TIMEOUT:g})",
    )
    s.add_argument(
        "--allow-irreproducible",
        action="store_true",
        help="run a scenario whose commands would exceed the speed limits, and exit "
        "0 even if lockstep timeouts, refused commands or conflicting answers made "
        "the run differ from 'simulate' (it is still logged and stored in the bag)",
    )
    s.set_defaults(func=cmd_run)
