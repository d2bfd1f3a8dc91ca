# SPDX-License-Identifier: Apache-2.0
"""Run N lockstep episodes with simulator + controller (+ extra nodes) in one process.

No launch system is needed: the nodes are composed on ONE executor in this process::

    from braitenberg_ros.model import load_scenario
    from braitenberg_ros.nodes.runner import run

    res = run(load_scenario("config/fig2a_additive.yaml"), episodes=10, seed=7)
    res.final_poses            # (10, 3): x [m], y [m], theta [rad] (unwrapped)
    res.steps_per_second

Episode ``i`` of the run uses the noise stream ``stream(seed, i)`` and therefore equals
path ``i`` of ``simulate_ensemble(scenario, n, model="sensor", seed=seed)`` to round-off
(randomness contract, design.md), provided the run is reproducible
(``RunResult.reproducible``: no lockstep timeout, refused command or conflicting answer).
Stray, duplicated, stale, late or foreign answers never reach the state; they are counted
in ``RunResult.counts`` and foreign publishers are named in ``RunResult.intruders``.
``robots=N`` runs N vehicles in ``<namespace>/robot<r>`` (same scenario and seed, so each
equals the batch model path for path), robot 0 being the one ``/clock`` publisher.

End of a run: once the simulator has published the last odom, ``run`` keeps spinning
until every extra node that offers ``received_all(published) -> bool`` (the recorder
does) says it has taken everything published (``RunResult.published``), bounded by
``drain_timeout``; only then are the nodes torn down.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future

from ..model.scenario import Scenario
from .controller import ControllerNode
from .executors import make_executor
from .params import scenario_overrides
from .simulator.episode_loop import AnswerCounts, EpisodeRecord
from .simulator.node import SimulatorNode
from .spin import spin_until

__all__ = [
    "DEFAULT_EXECUTOR",
    "EpisodeRecord",
    "NodeFactory",
    "ProgressCallback",
    "RunResult",
    "robot_namespaces",
    "run",
]

#: Executor used by :func:`run` unless told otherwise (see benchmarks/bench_lockstep.py).
DEFAULT_EXECUTOR = "events"

#: ``progress(steps_done, steps_total)``; called at most ~10 times a second and at every
#: episode end, from the executor thread.
ProgressCallback = Callable[[int, int], None]

#: An extra node, or a factory ``factory(context) -> Node`` building one on the run's context.
NodeFactory = Node | Callable[[Context], Node]


def robot_namespaces(namespace: str, robots: int) -> tuple[str, ...]:
    """Return each robot's namespace: ``("/ns",)`` for one, ``/ns/robot<r>`` for several.

    ``namespace`` is made absolute (``""`` stays the root: ``("",)``, ``/robot<r>``).
    """
    base = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return (base,) if robots == 1 else tuple(f"{base}/robot{r}" for r in range(robots))


@dataclass(frozen=True)
class RunResult:
    """Result of :func:`run`.

    Attributes
    ----------
    scenario : Scenario
        The scenario run (with the seed used).
    seed : int
        Root seed.
    executor : str
        ``"events"`` or ``"single"``.
    episodes : tuple of EpisodeRecord
        Completed episodes in order (of every robot, robot by robot).
    requested : int
        Episodes asked for.
    wall_time : float
        Wall-clock time of the whole run [s], start-up included.
    interrupted : bool
        True if Ctrl-C (or a context shutdown) stopped the run early.
    timed_out : bool
        True if ``timeout`` ended the run early.
    published : dict of str to int
        Messages the simulator and controller published, per fully qualified topic.
    drained : bool
        Whether every extra node with ``received_all`` reported it had taken everything
        published before the nodes were torn down (True if there is none).
    counts : AnswerCounts
        Lockstep answers over the whole run (aborted episodes and start-up included).
    intruders : tuple of str
        Foreign publishers seen on the run's topics (``"topic <- node"``).
    namespaces : tuple of str
        Namespace of each robot (``""`` for one robot without a namespace).
    """

    scenario: Scenario
    seed: int
    executor: str
    episodes: tuple[EpisodeRecord, ...]
    requested: int
    wall_time: float
    interrupted: bool = False
    timed_out: bool = False
    published: dict = field(default_factory=dict)
    drained: bool = True
    counts: AnswerCounts = field(default_factory=AnswerCounts)
    intruders: tuple[str, ...] = ()
    namespaces: tuple[str, ...] = ("",)

    @property
    def refused_commands(self) -> int:
        """Total refused commands (0 for a reproducible run)."""
        return self.counts.refused

    @property
    def reproducible(self) -> bool:
        """No timeout, refused command or conflicting answer: episodes equal the batch model."""
        return self.counts.reproducible

    @property
    def steps(self) -> int:
        """Steps integrated in completed episodes."""
        return sum(e.steps for e in self.episodes)

    @property
    def steps_per_second(self) -> float:
        """Lockstep throughput over the completed episodes [steps/s]."""
        wall = sum(e.wall_time for e in self.episodes)
        return self.steps / wall if wall > 0 else float("nan")

    @property
    def final_poses(self) -> np.ndarray:
        """(n_episodes, 3) final (x, y, theta)."""
        return np.array([e.final_pose for e in self.episodes], dtype=float).reshape(-1, 3)

    @property
    def paths(self) -> np.ndarray:
        """(n_episodes, n_steps + 1, 3) poses; requires ``keep_paths=True``."""
        if any(e.path is None for e in self.episodes):
            raise ValueError("paths were not kept: call run(..., keep_paths=True)")
        return np.stack([e.path for e in self.episodes]) if self.episodes else np.empty((0, 0, 3))

    @property
    def lockstep_timeouts(self) -> int:
        """Total lockstep timeouts (0 for a reproducible run)."""
        return self.counts.timeouts


def run(
    scenario: Scenario,
    episodes: int,
    seed: int | None = None,
    *,
    executor: str = DEFAULT_EXECUTOR,
    progress: ProgressCallback | None = None,
    extra_nodes: Iterable[NodeFactory] = (),
    context: Context | None = None,
    keep_paths: bool = False,
    namespace: str = "",
    robots: int = 1,
    wait_for: Sequence[str] = (),
    domain_id: int | None = None,
    timeout: float | None = None,
    drain_timeout: float = 10.0,
    simulator_params: Mapping[str, object] | None = None,
) -> RunResult:
    """Run ``episodes`` lockstep episodes of ``scenario`` in this process.

    Parameters
    ----------
    scenario : Scenario
        What to simulate; its runtime keys (e.g. ``lockstep_timeout``) apply, except that
        ``mode`` is forced to ``lockstep`` and ``episodes`` to the argument.
    episodes : int
        Number of episodes (>= 1) per robot; episode i uses ``stream(seed, i)``.
    seed : int, optional
        Root seed; default the scenario's.
    executor : {"events", "single"}
        ``rclpy.experimental.EventsExecutor`` (default: several times faster) or
        ``SingleThreadedExecutor`` (the fallback).
    progress : callable, optional
        ``progress(steps_done, steps_total)``.  For tqdm::

            bar = tqdm(total=episodes * scenario.n_steps, unit="step")
            run(..., progress=lambda done, total: bar.update(done - bar.n))

    extra_nodes : iterable
        Nodes to spin on the same executor (e.g. the recorder): a ``Node`` already built on
        ``context``, or a factory ``f(context) -> Node``.  Nodes built by factories are
        destroyed by ``run``; nodes passed in are left to the caller.  They are added before
        the simulator starts, so a recorder sees the first episode message.  A node with a
        ``received_all(published) -> bool`` method is spun until it returns True at the end.
    context : rclpy.context.Context, optional
        An initialised context to run on; default a private one, initialised here (with
        ``domain_id``) and shut down at the end.
    keep_paths : bool
        Keep every episode's (n_steps + 1, 3) poses in the result.
    namespace : str
        ROS namespace of the simulator and controller (keeps concurrent runs on one
        domain apart).
    robots : int
        Number of vehicles (>= 1).  With more than one, robot r runs in namespace
        ``<namespace>/robot<r>`` with the same scenario and seed (so each robot equals the
        batch model path for path), and only robot 0 publishes ``/clock``.
    wait_for : sequence of str
        The simulators' ``wait_for`` parameter (e.g. a recorder's name).
    domain_id : int, optional
        ROS domain of the private context (default: ``$ROS_DOMAIN_ID`` / 0).
    timeout : float, optional
        Give up after this many wall-clock seconds (``timed_out`` is then True); None: no
        limit.
    drain_timeout : float
        At most this long [s] for the extra nodes to take the last messages (see
        ``RunResult.drained``).
    simulator_params : mapping, optional
        Node-only keys for every simulator (e.g. ``{"publish_tf": False}``).

    Returns
    -------
    RunResult
        Completed episodes (all of them unless interrupted or timed out).

    Notes
    -----
    Ctrl-C (KeyboardInterrupt, or rclpy's shutdown of the context on SIGINT) stops the
    run cleanly: the nodes are destroyed, the private context is shut down, and the
    episodes completed so far are returned with ``interrupted=True``.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes!r}")
    if robots < 1:
        raise ValueError(f"robots must be >= 1, got {robots!r}")
    if seed is not None:
        scenario = scenario.replace(seed=int(seed))
    namespaces = robot_namespaces(namespace, robots)
    own_context = context is None
    if own_context:
        context = Context()
        rclpy.init(context=context, domain_id=domain_id)
    wall0 = time.perf_counter()
    done: list[list[EpisodeRecord]] = [[] for _ in namespaces]
    total = robots * episodes * scenario.n_steps
    built: list[Node] = []
    extras: list[Node] = []
    drainers: list[Node] = []
    published: dict[str, int] = {}
    ex = None
    interrupted = timed_out = False
    drained = True
    deadline = None if timeout is None else time.monotonic() + timeout
    sims: list[SimulatorNode] = []
    ctrls: list[ControllerNode] = []

    def steps_done() -> int:
        return sum(len(d) for d in done) * scenario.n_steps + sum(
            s.step_in_episode for s in sims if not s.finished.done())

    try:
        ex = make_executor(executor, context)
        for item in extra_nodes:
            node = item if isinstance(item, Node) else item(context)
            if not isinstance(item, Node):
                built.append(node)
            extras.append(node)
            ex.add_node(node)
        drainers = [n for n in extras if callable(getattr(n, "received_all", None))]
        for r, ns in enumerate(namespaces):
            overrides = scenario_overrides(scenario, mode="lockstep", episodes=int(episodes))
            ctrl = ControllerNode(context=context, namespace=ns or None,
                                  parameter_overrides=overrides)
            built.append(ctrl)
            ctrls.append(ctrl)
            overrides += [Parameter("publish_clock", value=r == 0),
                          Parameter("exit_when_done", value=True)]
            if wait_for:
                overrides.append(Parameter("wait_for", value=list(wait_for)))
            overrides += [Parameter(k, value=v) for k, v in (simulator_params or {}).items()]
            sim = SimulatorNode(context=context, namespace=ns or None,
                                parameter_overrides=overrides, record_paths=keep_paths)
            built.append(sim)
            sims.append(sim)

            def on_end(end: EpisodeRecord, mine: list[EpisodeRecord] = done[r]) -> None:
                if end.aborted:
                    return
                mine.append(end)
                if progress is not None:
                    progress(steps_done(), total)

            sim.add_episode_callback(on_end)
        if progress is not None:
            sims[0].create_timer(0.1, lambda: progress(steps_done(), total),
                                 clock=sims[0]._steady)
        for node in (*ctrls, *sims):
            ex.add_node(node)
        # One future for all simulators: the executor then spins in its own loop (a
        # predicate would return to Python after every callback).
        finished = Future()

        def on_finished(_: Future) -> None:
            if not finished.done() and all(s.finished.done() for s in sims):
                finished.set_result(True)

        for sim in sims:
            sim.finished.add_done_callback(on_finished)
        # Bounded slices, never timeout_sec=None: see _main (EventsExecutor, rclpy 7.1).
        spin_until(ex, finished, deadline, context=context)
        if not context.ok():
            interrupted = True
        elif not all(s.finished.done() for s in sims):
            timed_out = True
            sims[0].get_logger().error(
                f"run timed out after {timeout} s with {sum(map(len, done))}/"
                f"{robots * episodes} episodes")
        published = _published(sims, ctrls)
        if drainers and not interrupted:
            drained = spin_until(
                ex, lambda: all(n.received_all(published) for n in drainers),
                time.monotonic() + drain_timeout, context=context,
            )
            if not drained:
                sims[0].get_logger().warning(
                    f"extra nodes did not receive everything published within "
                    f"{drain_timeout:g} s"
                )
    except (KeyboardInterrupt, ExternalShutdownException):
        interrupted = True
    except _rclpy.RCLError:
        # a shutdown racing the executor's wait-set construction: an interruption
        if context.ok():
            raise
        interrupted = True
    finally:
        if sims:
            published = _published(sims, ctrls)
        if ex is not None:
            for node in built:
                ex.remove_node(node)
            ex.shutdown()
        for node in built:
            node.destroy_node()
        if own_context:
            rclpy.try_shutdown(context=context)
    counts = AnswerCounts()
    for sim in sims:
        for f in fields(counts):
            setattr(counts, f.name, getattr(counts, f.name) + getattr(sim.loop.counts, f.name))
    return RunResult(
        scenario=scenario, seed=scenario.seed, executor=executor,
        episodes=tuple(e for d in done for e in d), requested=robots * episodes,
        wall_time=time.perf_counter() - wall0,
        interrupted=interrupted, timed_out=timed_out and not interrupted,
        published=published, drained=drained and not (interrupted and drainers),
        counts=counts, intruders=tuple(sorted(set().union(*(s.intruders for s in sims)))),
        namespaces=namespaces,
    )


def _published(sims: Sequence[SimulatorNode], ctrls: Sequence[ControllerNode]) -> dict[str, int]:
    out: dict[str, int] = {}
    for node in (*sims, *ctrls):
        out.update(node.published)
    return out
