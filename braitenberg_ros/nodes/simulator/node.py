# SPDX-License-Identifier: Apache-2.0
"""The simulator node: wires the episode loop (:mod:`.episodes`) to ROS topics.

Publishes (relative names, so a namespace gives several robots; QoS in :mod:`.qos`):

* ``sensors/right``, ``sensors/left`` (sensor_msgs/msg/Illuminance) -- the noisy readings
  of step k, both stamped with the sim time t_k of the sample; ``illuminance`` is
  s = S(x_s) + sigma(S(x_s)) xi / sqrt(h) and ``variance`` is sigma(S(x_s))^2 / h;
* ``odom`` (nav_msgs/msg/Odometry) -- frame ``odom``, child ``base_link`` (with the
  ``frame_prefix``, derived from the namespace: ``robot1/odom``), the pose at t_k
  with a yaw quaternion and the twist held over the step that led to it (base frame);
  one message at the start of an episode and one after every step, n_steps + 1 in all.
  The covariances state what is known (see :func:`odom_covariance`);
* ``/clock`` (rosgraph_msgs/msg/Clock), unless ``publish_clock`` is false (one simulator
  per domain is the time source); the simulator steps from steady-clock timers; in
  lockstep every simulator with ``publish_clock`` false steps at the time source's ticks
  (one time axis for every robot: :mod:`.time_source`);
* ``episode`` (diagnostic_msgs/msg/DiagnosticArray, latched) -- one message per episode
  start: ``episode``, ``seed``, ``x0``, ``y0``, ``theta0``, ``step``, ``n_steps``,
  ``t_start``, ``mode`` (:class:`~braitenberg_ros.model.contract.EpisodeStart`);
* ``episode_end`` (the same type, latched) -- one message per episode end, stamped with its
  last step: its verdict, ``reproducible`` and why not (lockstep timeouts, refused,
  conflicting, stray or withheld answers, intruders; :class:`~braitenberg_ros.model.
  contract.EpisodeVerdict`), so that the bag and ``analyze`` know what the simulator knew;
* ``scenario`` (std_msgs/msg/String, latched) -- the scenario being run, as a scenario file.
* ``/tf`` (``odom -> base_link`` with every odom), ``/tf_static`` (the sensor and wheel
  frames) and ``robot_description`` (URDF): :mod:`.tf_output` (``publish_tf``).

Subscribes, by mode (parameter ``mode``):

* **lockstep** -- ``cmd_vel_stamped`` (geometry_msgs/msg/TwistStamped): header.stamp is
  the stamp of the sensor pair answered; only the answer to the pending pair is taken
  (exact pairing, :class:`~.episodes.EpisodeLoop`).  It starts once exactly one
  controller answers, the ``wait_for`` nodes say ready and no foreign publisher is on its
  topics; while an answer could come from several publishers it is withheld, and the
  pending pair is sent again once one answerer is left.  No answer within
  ``lockstep_timeout`` -> the step uses the last good command (counted: irreproducible);
  a late answer is recognised as late.
* **realtime** -- ``cmd_vel`` (geometry_msgs/msg/Twist, linear.x = v [m/s], angular.z =
  omega [rad/s]) for the controller and outside drivers; a steady timer at 1/h holds the
  latest good command; one older than ``command_timeout`` stops the vehicle.

Every wait for the graph is bounded by ``start_timeout`` if it is > 0: a first episode
that cannot start within that many seconds (a rival, a second controller, a ``wait_for``
node that never says ready), or answers withheld that long mid-episode, make the simulator
give up: an error naming each blocker and who holds it, ``gave_up`` done, ``main`` exits 1
and :func:`~braitenberg_ros.nodes.runner.run` raises :class:`.start_gate.StartTimeout`.

Service ``simulator/reset`` (std_srvs/srv/Trigger) starts a new episode at any time.
After the last of ``episodes`` the node keeps publishing odom and /clock at 1/h wall-clock
rate with the vehicle stopped, unless ``exit_when_done`` (``finished`` completes).
"""

from __future__ import annotations

import collections
import math
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

from geometry_msgs.msg import Twist, TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.constants import S_TO_NS
from rclpy.node import Node
from rclpy.task import Future
from std_srvs.srv import Trigger

from ...bags.cdr import CdrError, stamped_doubles
from ...model import contract as topic
from ...model.enums import Mode
from ...model.scenario import Scenario, ScenarioError
from ..frames import declare_frames
from ..qos import CMD_VEL_QOS
from ..scenario_params import ScenarioParameters
from ..spin import Guard, spin_node
from ..timing import period_stats, timer_period
from .episode_loop import EpisodeLoop, EpisodeRecord, Outcome
from .graph_watch import GraphWatch
from .start_gate import StartGate, StartTimeout
from .time_source import Follower, TimeSource
from .world_output import WorldOutput

__all__ = ["EpisodeRecord", "SimulatorNode", "main"]

_WARN_EVERY = 2.0  # [s] throttle of the loud warnings


class SimulatorNode(Node):
    """Braitenberg vehicle 3a world: pose, noisy sensors, sim time, episodes.

    Parameters
    ----------
    node_name : str
        Default ``simulator``.
    record_paths : bool
        Keep the (n_steps + 1, 3) poses of each episode in its :class:`EpisodeRecord`.
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ...).

    Raises
    ------
    ScenarioError
        If the parameters are not a valid scenario; the message names the key.

    Attributes
    ----------
    loop : EpisodeLoop
        The episode state machine (counters in ``loop.counts``).
    finished : rclpy.task.Future
        Done when the configured number of episodes has been completed.
    intruders : set of str
        Foreign publishers seen on the simulator's topics (``"topic <- node"``).
    """

    def __init__(
        self, node_name: str = "simulator", *, record_paths: bool = False, **kwargs: Any
    ) -> None:
        super().__init__(node_name, **kwargs)
        self._guard = Guard()
        self._p = ScenarioParameters(
            self,
            (
                "mode",
                "lockstep_timeout",
                "command_timeout",
                "max_linear_speed",
                "max_angular_speed",
                "episodes",
                "start_timeout",
            ),
            sections=(
                "stimulus.",
                "noise.",
                "vehicle.",
                "initial_pose",
                "step",
                "duration",
                "seed",
            ),
            node_keys=(
                "wait_for",
                "exit_when_done",
                "publish_clock",
                "scenario_file",
                "publish_tf",
            ),
            on_change=self._on_params,
        )
        rt, nv = self._p.runtime, self._p.node_values
        self.mode = Mode(rt["mode"])
        self.exit_when_done = bool(nv["exit_when_done"])
        self.finished: Future = Future()
        self.gave_up: Future = Future()  # its result: the StartTimeout (start_timeout)
        self._episode_callbacks: list[Callable[[EpisodeRecord], None]] = []
        self._step_ns = round(self.scenario.step * S_TO_NS)
        self.loop = EpisodeLoop(
            self.scenario,
            self,
            step_ns=self._step_ns,
            max_linear_speed=rt["max_linear_speed"],
            max_angular_speed=rt["max_angular_speed"],
            episodes=rt["episodes"],
            record_paths=record_paths,
        )
        self.watchdog_stops = 0
        self.tick_periods: collections.deque[float] = collections.deque(maxlen=100_000)
        self._last_tick: float | None = None
        self._cmd: tuple[float, float] | None = None  # realtime: last good command
        self._cmd_at = -math.inf  # its steady arrival time [s]
        self._moving = False
        self._sent_at = 0.0  # steady time the pending pair was sent [s]
        self._held = False
        self._held_since = 0.0  # steady time the current hold began [s]
        self._idle = None
        self._out = WorldOutput(
            self,
            self.scenario,
            publish_clock=bool(nv["publish_clock"]),
            frames=declare_frames(self),
            publish_tf=nv["publish_tf"],
        )
        g = self._guard
        # lockstep: one clock for every robot on the domain (time_source.py)
        self._source = self._follower = None
        if self.mode == Mode.LOCKSTEP and nv["publish_clock"]:
            self._source = TimeSource(
                self,
                self.loop,
                g,
                on_free=self._set_finished,
                lockstep_timeout=lambda: self._p.runtime["lockstep_timeout"],
            )
        elif self.mode == Mode.LOCKSTEP:
            self._follower = Follower(self, self.loop, g, idle_when_done=not self.exit_when_done)
        if self.mode == Mode.LOCKSTEP:
            # raw: stamp and twist are read from the CDR bytes (no message objects)
            self._sub_cmd = self.create_subscription(
                TwistStamped, topic.CMD_VEL_STAMPED, g(self._on_answer), CMD_VEL_QOS, raw=True
            )
        else:
            self._sub_cmd = self.create_subscription(
                Twist, topic.CMD_VEL, g(self._on_cmd), CMD_VEL_QOS
            )
        self.create_service(Trigger, "simulator/reset", g(self._on_reset))
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._watch = GraphWatch(self, self.mode, clock=self._out.pub_clock is not None)
        o = self._out
        self._start = StartGate(
            self,
            self._watch,
            nv["wait_for"],
            [
                p
                for p in (o.pub_r, o.pub_l, o.pub_odom, o.pub_clock, o.pub_episode, o.tf.pub_tf)
                if p
            ],
            (self._sub_cmd, o.pub_r, o.pub_l) if self.mode == Mode.LOCKSTEP else None,
            g,
        )
        self._gate_since = time.monotonic()
        self._gate = self.create_timer(0.01, g(self._try_start), clock=self._steady)
        self._graph_timer = self.create_timer(0.5, g(self._check_graph), clock=self._steady)
        self._timer = self.create_timer(self._period(), g(self._on_timer), clock=self._steady)
        self.get_logger().info(
            f"{self.mode} simulator: {self.scenario.types}, h = {self.scenario.step:g} s, "
            f"{self.scenario.n_steps} steps per episode, seed {self.scenario.seed}, episodes "
            f"{rt['episodes'] or 'until stopped'}"
            + (f", waiting for {', '.join(self._start.named)}" if self._start.named else "")
        )

    # ---- configuration ---------------------------------------------------------------
    def _period(self) -> float:
        rt = self._p.runtime
        if self.mode == Mode.REALTIME:
            return timer_period(self.scenario.step)
        return timer_period(min(0.05, 0.25 * float(rt["lockstep_timeout"])))

    def _on_params(self, scenario: Scenario, runtime: Mapping[str, Any], changed: set[str]) -> None:
        # Only limits and timeouts are writable here (the schema marks the rest read-only).
        self.loop.max_linear_speed = float(runtime["max_linear_speed"])
        self.loop.max_angular_speed = float(runtime["max_angular_speed"])

    def add_episode_callback(self, callback: Callable[[EpisodeRecord], None]) -> None:
        """Call ``callback(EpisodeRecord)`` whenever an episode ends (from the executor)."""
        self._episode_callbacks.append(callback)

    def destroy_node(self) -> None:
        """Destroy the node; callbacks still queued by an executor become no-ops."""
        self._guard.close()
        super().destroy_node()

    @property
    def scenario(self) -> Scenario:
        """The scenario being simulated."""
        return self._p.scenario

    @property
    def intruders(self) -> set[str]:
        """Foreign publishers seen on the simulator's topics (``"topic <- node"``)."""
        return self._watch.seen

    @property
    def clock_refusal(self) -> str | None:
        """Why this follower refuses the domain's time source (another step h), if it does."""
        return self._follower.error if self._follower is not None else None

    @property
    def published(self) -> dict[str, int]:
        """Messages published so far, per fully qualified topic name."""
        return self._out.published

    def realtime_stats(self) -> dict[str, float]:
        """Realtime timer statistics: ``rate`` [Hz], ``mean``, ``std``, ``max`` period [s]."""
        return period_stats(self.tick_periods)

    # Counters and state, read by tests and the runner (all kept by the loop).
    steps = property(lambda self: self.loop.steps, doc="Steps integrated (all episodes).")
    episodes_done = property(lambda self: self.loop.episodes_done, doc="Completed episodes.")
    episode_index = property(lambda self: self.loop.index, doc="Current episode index.")
    step_in_episode = property(lambda self: self.loop.k, doc="Steps in the current episode.")
    pose = property(lambda self: self.loop.pose, doc="Current (x [m], y [m], theta [rad]).")
    refused_commands = property(lambda self: self.loop.counts.refused, doc="Refused commands.")
    lockstep_timeouts = property(
        lambda self: self.loop.counts.timeouts, doc="Steps taken after a lockstep timeout."
    )

    # ---- start gate ------------------------------------------------------------------
    @property
    def start_failure(self) -> StartTimeout | None:
        """Why the first episode never started (``start_timeout`` expired), else None."""
        return self.gave_up.result() if self.gave_up.done() else None

    def _try_start(self) -> None:
        if self.gave_up.done():
            return  # the gate stays (a cancelled gate means "started"); the owner stops us
        why = self._start.blockers() + (self._follower.blockers() if self._follower else [])
        limit = float(self._p.runtime["start_timeout"])
        if why and limit > 0 and time.monotonic() - self._gate_since >= limit:
            self._give_up(StartTimeout(self.get_fully_qualified_name(), limit, why))
            return
        if why:
            rival = any(w.startswith("/clock <- ") for w in why)  # another time source
            self.get_logger().info(
                f"waiting before the first episode for: {'; '.join(why)}"
                + (
                    " (one time source per domain: publish_clock:=false makes this simulator "
                    "step at its ticks instead, at once)"
                    if rival
                    else ""
                ),
                throttle_duration_sec=_WARN_EVERY,
            )
            return
        self._gate.cancel()
        if self._start.unconfirmed:
            self.get_logger().warning(
                f"{self._start.unconfirmed} reports no ~/ready: starting without knowing that "
                "its readers see this simulator (its first answer may miss lockstep_timeout)"
            )
        self.get_logger().info(
            f"starting {self.mode} episodes"
            + (" at the time source's next tick" if self._follower else "")
        )
        if self._follower is not None:
            self._follower.begin()
        elif self.mode == Mode.LOCKSTEP:
            self.loop.start()

    # ---- graph ------------------------------------------------------------------------
    def _check_graph(self) -> None:
        new = self._watch.note(self._watch.foreign())
        if new:
            self.get_logger().error(
                f"FOREIGN PUBLISHERS on this simulator's topics: {'; '.join(sorted(new))}; "
                "their messages never reach the state, but check your set-up"
            )

    # ---- Sink (called by the loop; publishing is the output's) -------------------------
    def episode_started(self, index: int, t_ns: int) -> None:
        """Publish the latched episode message."""
        self._watch.new_episode()
        if self._idle is not None:  # a reset after the last episode: stepping again
            self.destroy_timer(self._idle)
            self._idle = None
        left = self.loop.quota  # episodes still to end, this one included (None: no end)
        self._out.episode(index, t_ns, self.mode, index + left if left else 0)

    def odometry(
        self, t_ns: int, pose: tuple[float, float, float], twist: tuple[float, float]
    ) -> None:
        """Publish /clock and odom at ``t_ns`` (and the tick, if this is the time source)."""
        self._out.pose(t_ns, pose, twist)
        if self._source is not None:
            self._source.tick(t_ns)

    def sensors(self, t_ns: int, s_r: float, s_l: float, var_r: float, var_l: float) -> None:
        """Publish the sensor pair (right first, same stamp)."""
        self._sent_at = time.monotonic()
        self._out.sensors(t_ns, s_r, s_l, var_r, var_l)

    def episode_ended(self, record: EpisodeRecord) -> None:
        """Attach the intruders seen, hand the record on, finish or go on."""
        self._check_graph()
        if self._watch.episode:
            record = replace(record, intruders=tuple(sorted(self._watch.episode)))
        verdict = record.verdict(self.scenario.n_steps)
        self._out.verdict(round(record.t_end * S_TO_NS), verdict)
        for cb in self._episode_callbacks:
            cb(record)
        if not verdict.reproducible or record.counts.ignored:
            self.get_logger().warning(
                f"episode {record.index}: {record.counts.describe()}: {verdict.describe()}"
            )
        if self.loop.done:
            self.get_logger().info(
                f"done: {self.loop.episodes_done} episode(s), {self.loop.steps} steps"
            )
            if (
                self.mode == Mode.LOCKSTEP
                and not self.exit_when_done
                and self._idle is None
                and self._follower is None
            ):  # a follower idles at the ticks
                # stay alive: odom and /clock at 1/h wall-clock rate until stopped or reset
                self._idle = self.create_timer(
                    timer_period(self.scenario.step),
                    self._guard(self._idle_step),
                    clock=self._steady,
                )
            if self._follower is not None:
                self._follower.finish()
            if self._source is not None:
                self._source.done()  # finished once no follower needs its ticks
            else:
                self._set_finished()

    def _set_finished(self) -> None:
        if not self.finished.done():
            self.finished.set_result(self.loop.episodes_done)

    def _idle_step(self) -> None:
        if self._source is None or not self._source.busy:  # else it steps with the followers
            self.loop.idle()

    # ---- commands -------------------------------------------------------------------
    def _on_answer(self, data: bytes) -> None:
        """Lockstep: take or classify an answer (exact pairing by stamp)."""
        n = self._sub_cmd.get_publisher_count()
        if n > 1:  # cannot tell who sent it: the pair is sent again once one is left
            self._withhold(
                f"{self._sub_cmd.topic_name} <- {n} publishers",
                f"{n} publishers on {self._sub_cmd.topic_name}: answers withheld "
                f"until one is left ({self.loop.counts.held + 1} so far)",
            )
            return
        try:
            stamp, (v, _, _, _, _, omega) = stamped_doubles(data, 6)  # linear, angular
        except CdrError as exc:
            self.loop.counts.unexpected += 1  # cannot say which step it answers
            self.get_logger().warning(
                f"unreadable answer on {self._sub_cmd.topic_name}: {exc}: ignored",
                throttle_duration_sec=1.0,
            )
            return
        outcome = self.loop.answer(stamp, v, omega)
        if outcome is not Outcome.TAKEN:
            what = (
                "refused, the step uses the last good command"
                if outcome is Outcome.REFUSED
                else "ignored"
            )
            self.get_logger().warning(
                f"{outcome.value} answer on {self._sub_cmd.topic_name} (stamp "
                f"{stamp / S_TO_NS:.9f} s, v = {v!r}, omega = "
                f"{omega!r}): {what}",
                throttle_duration_sec=1.0,
            )

    def _on_cmd(self, msg: Twist) -> None:
        """Realtime: keep the latest good command."""
        v, w = msg.linear.x, msg.angular.z
        if not self.loop.valid(v, w):
            self.loop.counts.refused += 1
            self.get_logger().warning(
                f"refused cmd_vel (v = {v!r} m/s, omega = {w!r} rad/s): must be finite with "
                f"|v| <= {self.loop.max_linear_speed:g} m/s and |omega| <= "
                f"{self.loop.max_angular_speed:g} rad/s",
                throttle_duration_sec=1.0,
            )
            return
        self._cmd, self._cmd_at = (v, w), time.monotonic()

    def _on_timer(self) -> None:
        loop, now = self.loop, time.monotonic()
        if self.mode == Mode.REALTIME:
            if self._last_tick is not None:
                self.tick_periods.append(now - self._last_tick)
            self._last_tick = now
            if self._gate.is_canceled() and not loop.done:
                fresh = now - self._cmd_at <= float(self._p.runtime["command_timeout"])
                if not fresh and loop.running and loop.k > 0 and self._moving:
                    self.watchdog_stops += 1
                    self.get_logger().warning(
                        "no fresh cmd_vel for command_timeout = "
                        f"{self._p.runtime['command_timeout']:g} s: stopping the vehicle",
                        throttle_duration_sec=_WARN_EVERY,
                    )
                self._moving = fresh
                loop.tick(self._cmd if fresh else None)
            elif loop.done and not self.exit_when_done:
                loop.idle()
            return
        if loop.done:
            return
        rivals = loop.pending_ns is not None and self._sensor_rivals()
        if rivals and not self._held:
            self._withhold(
                f"{self._out.pub_r.topic_name} <- another publisher",
                "another node publishes this simulator's sensor topics: the "
                "controller cannot tell the pairs apart; waiting until it is gone "
                "(at most start_timeout, if > 0)",
            )
        if self._held:
            if (
                not rivals
                and self._sub_cmd.get_publisher_count() == 1
                and loop.pending_ns is not None
            ):
                self._held = False
                self.get_logger().warning("one answerer left: sending the pending pair again")
                self._sent_at = now
                self._out.resend()
            else:
                self._bound_hold(now)
            return
        if loop.pending_ns is not None and now - self._sent_at > float(
            self._p.runtime["lockstep_timeout"]
        ):
            self.get_logger().warning(
                f"no answer within lockstep_timeout = {self._p.runtime['lockstep_timeout']:g} s "
                f"for episode {loop.index} step {loop.k}: stepping with the last command "
                f"({loop.counts.timeouts + 1} timeouts so far)",
                throttle_duration_sec=2.0,
            )
            loop.timeout()

    def _withhold(self, what: str, why: str) -> None:
        """Hold the pending pair (no timeout) until one answerer and one publisher are left."""
        if not self._held:
            self._held_since = time.monotonic()
        self._held = True
        self.loop.hold()
        self._watch.note({what})
        self.get_logger().error(why, throttle_duration_sec=_WARN_EVERY)

    def _bound_hold(self, now: float) -> None:
        """Give up once a hold has lasted ``start_timeout`` (> 0), naming the rivals."""
        limit = float(self._p.runtime["start_timeout"])
        if limit <= 0 or now - self._held_since < limit or self.gave_up.done():
            return
        topics = (self._sub_cmd.topic_name, self._out.pub_r.topic_name, self._out.pub_l.topic_name)
        found = {t: self._watch.nodes(t) for t in topics}  # one each when nothing holds
        rivals = [f"{t} <- {', '.join(nodes)}" for t, nodes in found.items() if len(nodes) > 1] or [
            f"one publisher on each of {', '.join(topics)}"
        ]
        self._give_up(
            StartTimeout(
                self.get_fully_qualified_name(),
                limit,
                rivals,
                during=f"episode {self.loop.index} step {self.loop.k}",
            )
        )

    def _give_up(self, failure: StartTimeout) -> None:
        """Log ``failure`` and complete ``gave_up``: ``main`` exits 1, ``run`` raises it."""
        self.get_logger().error(str(failure))
        self.gave_up.set_result(failure)

    def _sensor_rivals(self) -> bool:
        """Whether another node publishes sensors/* (a graph query; timer only)."""
        return any(
            self.count_publishers(p.topic_name) > 1 for p in (self._out.pub_r, self._out.pub_l)
        )

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self._gate.is_canceled():
            response.success = False
            response.message = "not started yet: the first episode starts when nothing blocks it"
            return response
        response.message = (
            self._follower.request_reset() if self._follower is not None else self.loop.reset()
        )
        response.success = True
        self.get_logger().info(f"reset: {response.message}")
        return response


def main(args: list[str] | None = None) -> int:
    """``ros2 run braitenberg_ros simulator [--ros-args --params-file SCENARIO]``.

    Returns 0 on a clean stop (SIGINT / SIGTERM) or after the last episode with
    ``exit_when_done``, 1 if the scenario is invalid (the error, naming the key, is logged)
    or if no episode could start within ``start_timeout`` (the error names each blocker).
    """
    return spin_node(
        SimulatorNode,
        args,
        name="simulator",
        errors=(ScenarioError,),
        until=lambda n: n.finished if n.exit_when_done else None,
        failure=lambda n: n.start_failure,
    )


if __name__ == "__main__":
    sys.exit(main())
