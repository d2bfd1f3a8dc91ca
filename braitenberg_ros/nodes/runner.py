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
equals the batch model path for path) on ONE time axis: robot 0 is the time source
(``/clock``), the others follow its ticks (:mod:`.simulator.time_source`), so every robot's
step is stamped on the common grid and a bag's ``log_time`` equals every odom stamp.
``publish_clock=False`` makes every robot of the run a follower of a time source elsewhere
on the domain (another run, or a launched simulator): two runs then step together.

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
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.executors import Executor, ExternalShutdownException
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
from .simulator.start_gate import StartTimeout
from .spin import spin_until

__all__ = [
    "DEFAULT_EXECUTOR",
    "ControllerFactory",
    "EpisodeRecord",
    "NodeFactory",
    "ProgressCallback",
    "RunResult",
    "StartTimeout",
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

#: Builds a robot's controller: ``factory(context=, namespace=, parameter_overrides=) -> Node``
#: (:class:`~braitenberg_ros.nodes.controller.ControllerNode` itself is one).
ControllerFactory = Callable[..., Node]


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
    controller: ControllerFactory | None = None,
    simulator_params: Mapping[str, object] | None = None,
    publish_clock: bool = True,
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
        batch model path for path), only robot 0 publishes ``/clock`` and the others step at
        its ticks (one time axis).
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
    controller : callable, optional
        Builds each robot's controller in place of :class:`ControllerNode`:
        ``controller(context=..., namespace=..., parameter_overrides=...) -> Node`` (the
        class itself, or any factory with those keywords).  It must answer each sensor pair
        on ``cmd_vel_stamped`` with the pair's stamp (lockstep); the run is then judged like
        any other (``RunResult.reproducible``, the episodes' verdicts).
    simulator_params : mapping, optional
        Node-only keys for every simulator (e.g. ``{"publish_tf": False}``).
    publish_clock : bool
        False: no robot of this run publishes ``/clock``; all follow the ticks of the one
        lockstep time source already on the domain (see :mod:`.simulator.time_source`).

    Returns
    -------
    RunResult
        Completed episodes (all of them unless interrupted or timed out).

    Raises
    ------
    StartTimeout
        If the scenario's ``start_timeout`` is > 0 and a simulator could not start its
        first episode within it (another run on the domain and namespace, a foreign
        ``cmd_vel_stamped`` publisher, a ``wait_for`` node never ready); the message names
        each blocker.  The nodes are torn down first.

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
    own_context = context is None
    if context is None:
        context = Context()
        rclpy.init(context=context, domain_id=domain_id)
    lockstep = _Lockstep(
        scenario,
        episodes,
        robot_namespaces(namespace, robots),
        context,
        progress=progress,
        controller=controller or ControllerNode,
        simulator_params=simulator_params or {},
        publish_clock=publish_clock,
    )
    try:
        lockstep.spin(
            executor,
            extra_nodes,
            keep_paths=keep_paths,
            wait_for=wait_for,
            deadline=None if timeout is None else time.monotonic() + timeout,
            drain_timeout=drain_timeout,
        )
    finally:
        lockstep.tear_down()
        if own_context:
            rclpy.try_shutdown(context=context)
    return lockstep.result(executor, timeout)


class _Lockstep:
    """One run of :func:`run`: build the nodes, spin until done, collect the result."""

    def __init__(
        self,
        scenario: Scenario,
        episodes: int,
        namespaces: tuple[str, ...],
        context: Context,
        *,
        progress: ProgressCallback | None,
        controller: ControllerFactory,
        simulator_params: Mapping[str, object],
        publish_clock: bool = True,
    ) -> None:
        self.publish_clock = publish_clock
        self.scenario, self.episodes, self.namespaces = scenario, episodes, namespaces
        self.context, self.progress, self.controller = context, progress, controller
        self.simulator_params = simulator_params
        self.wall0 = time.perf_counter()
        self.done: list[list[EpisodeRecord]] = [[] for _ in namespaces]
        self.total = len(namespaces) * episodes * scenario.n_steps
        self.built: list[Node] = []
        self.sims: list[SimulatorNode] = []
        self.ctrls: list[Node] = []
        self.published: dict[str, int] = {}
        self.ex: Executor | None = None
        self.interrupted = self.timed_out = False
        self.drained = True
        self.drainers: list[Node] = []

    # ---- build -------------------------------------------------------------------------
    def _steps_done(self) -> int:
        return sum(len(d) for d in self.done) * self.scenario.n_steps + sum(
            s.step_in_episode for s in self.sims if not s.finished.done()
        )

    def _add_extras(self, extra_nodes: Iterable[NodeFactory]) -> None:
        extras = []
        for item in extra_nodes:
            node = item if isinstance(item, Node) else item(self.context)
            if not isinstance(item, Node):
                self.built.append(node)
            extras.append(node)
            self.ex.add_node(node)
        self.drainers = [n for n in extras if callable(getattr(n, "received_all", None))]

    def _add_robot(self, r: int, ns: str, *, keep_paths: bool, wait_for: Sequence[str]) -> None:
        overrides = scenario_overrides(self.scenario, mode="lockstep", episodes=self.episodes)
        ctrl = self.controller(
            context=self.context, namespace=ns or None, parameter_overrides=list(overrides)
        )
        self.built.append(ctrl)
        self.ctrls.append(ctrl)
        overrides += [
            Parameter("publish_clock", value=r == 0 and self.publish_clock),
            Parameter("exit_when_done", value=True),
        ]
        if wait_for:
            overrides.append(Parameter("wait_for", value=list(wait_for)))
        overrides += [Parameter(k, value=v) for k, v in self.simulator_params.items()]
        sim = SimulatorNode(
            context=self.context,
            namespace=ns or None,
            parameter_overrides=overrides,
            record_paths=keep_paths,
        )
        self.built.append(sim)
        self.sims.append(sim)

        def on_end(end: EpisodeRecord, mine: list[EpisodeRecord] = self.done[r]) -> None:
            if end.aborted:
                return
            mine.append(end)
            if self.progress is not None:
                self.progress(self._steps_done(), self.total)

        sim.add_episode_callback(on_end)

    def _all_finished(self) -> Future:
        """One future for all simulators: the executor then spins in its own loop."""
        finished = Future()

        def on_finished(_: Future) -> None:
            if not finished.done() and (
                all(s.finished.done() for s in self.sims)
                or any(s.gave_up.done() for s in self.sims)
            ):
                finished.set_result(True)

        for sim in self.sims:
            sim.finished.add_done_callback(on_finished)
            sim.gave_up.add_done_callback(on_finished)  # start_timeout: no episode ran
        return finished

    # ---- spin --------------------------------------------------------------------------
    def spin(
        self,
        executor: str,
        extra_nodes: Iterable[NodeFactory],
        *,
        keep_paths: bool,
        wait_for: Sequence[str],
        deadline: float | None,
        drain_timeout: float,
    ) -> None:
        """Build every node, spin until the simulators finish, then drain the extra nodes."""
        try:
            self.ex = make_executor(executor, self.context)
            self._add_extras(extra_nodes)
            for r, ns in enumerate(self.namespaces):
                self._add_robot(r, ns, keep_paths=keep_paths, wait_for=wait_for)
            if self.progress is not None:
                progress, total = self.progress, self.total
                self.sims[0].create_timer(
                    0.1,
                    lambda: progress(self._steps_done(), total),
                    clock=Clock(clock_type=ClockType.STEADY_TIME),
                )
            for node in (*self.ctrls, *self.sims):
                self.ex.add_node(node)
            # Bounded slices, never timeout_sec=None: see spin (EventsExecutor, rclpy 7.1).
            spin_until(self.ex, self._all_finished(), deadline, context=self.context)
            _raise_start_failure(self.sims)  # run() tears the nodes down first
            self._after_spin()
            if self.drainers and not self.interrupted:
                self._drain(drain_timeout)
        except (KeyboardInterrupt, ExternalShutdownException):
            self.interrupted = True
        except _rclpy.RCLError:
            # a shutdown racing the executor's wait-set construction: an interruption
            if self.context.ok():
                raise
            self.interrupted = True

    def _after_spin(self) -> None:
        if not self.context.ok():
            self.interrupted = True
        elif not all(s.finished.done() for s in self.sims):
            self.timed_out = True
            self.sims[0].get_logger().error(
                f"run timed out with {sum(map(len, self.done))}/"
                f"{len(self.namespaces) * self.episodes} episodes"
            )
        self.published = _published(self.sims, self.ctrls)

    def _drain(self, drain_timeout: float) -> None:
        published = self.published
        self.drained = spin_until(
            self.ex,
            lambda: all(n.received_all(published) for n in self.drainers),
            time.monotonic() + drain_timeout,
            context=self.context,
        )
        if not self.drained:
            self.sims[0].get_logger().warning(
                f"extra nodes did not receive everything published within {drain_timeout:g} s"
            )

    # ---- collect -----------------------------------------------------------------------
    def tear_down(self) -> None:
        """Destroy the nodes this run built (and the executor)."""
        if self.sims:
            self.published = _published(self.sims, self.ctrls)
        if self.ex is not None:
            for node in self.built:
                self.ex.remove_node(node)
            self.ex.shutdown()
        for node in self.built:
            node.destroy_node()

    def result(self, executor: str, timeout: float | None) -> RunResult:
        """Return the :class:`RunResult` of the run."""
        counts = AnswerCounts()
        for sim in self.sims:
            for f in fields(counts):
                setattr(counts, f.name, getattr(counts, f.name) + getattr(sim.loop.counts, f.name))
        return RunResult(
            scenario=self.scenario,
            seed=self.scenario.seed,
            executor=executor,
            episodes=tuple(e for d in self.done for e in d),
            requested=len(self.namespaces) * self.episodes,
            wall_time=time.perf_counter() - self.wall0,
            interrupted=self.interrupted,
            timed_out=self.timed_out and not self.interrupted,
            published=self.published,
            drained=self.drained and not (self.interrupted and self.drainers),
            counts=counts,
            intruders=tuple(sorted(set().union(*(s.intruders for s in self.sims)))),
            namespaces=self.namespaces,
        )


def _raise_start_failure(sims: Sequence[SimulatorNode]) -> None:
    """Raise the first simulator's :class:`StartTimeout`, if one gave up."""
    for sim in sims:
        if sim.start_failure is not None:
            raise sim.start_failure


def _published(sims: Sequence[SimulatorNode], ctrls: Sequence[Node]) -> dict[str, int]:
    out: dict[str, int] = {}
    for node in (*sims, *ctrls):
        out.update(getattr(node, "published", {}))  # a user's controller may count nothing
    return out
