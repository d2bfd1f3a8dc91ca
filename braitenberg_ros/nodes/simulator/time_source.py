# SPDX-License-Identifier: Apache-2.0
"""One clock for several lockstep robots: a distributed barrier between simulators.

Every lockstep simulator on a domain steps on ONE time axis, whatever process it runs in.
One of them is the **time source** (``publish_clock`` true, the default): it publishes
``/clock`` and, on the reliable topic :data:`~braitenberg_ros.model.contract.TICK`
(std_msgs/msg/Header), each new sim time t it moves to, with the followers it waits for
named in ``frame_id``.  The others are **followers** (``publish_clock`` false): they
never advance time on their own.  The protocol, for the step from t to t + h::

    time source                               follower f
    -----------                               ----------
    /clock t, odom t, TICK t      ------>     odom t, sensors t (stamped t)
    own answer for t in                       answer for t in (or lockstep_timeout)
                                  <------     STEPPED (f, t): "nothing of mine due <= t"
    every joined f has done >= t
    (or lockstep_timeout: f is left behind)
    -> integrate, /clock t + h, odom, TICK t + h ...

so every robot's step k is stamped with the common t_0 + k h, each simulator's messages
of step t are published before ``/clock`` moves past t (a recorder's ``log_time``, the last
``/clock``, equals their stamps), and the robots' controllers work in parallel.

*Joining.*  A follower whose start gate has passed (its controller and ``wait_for`` nodes
ready) reports the last tick L it saw, at every tick until a tick names it; the time
source waits for it at every step after L, and the follower starts its first episode at
the first tick that names it (its t_0 is a tick, which the time source will not pass
before the follower's step is done: its
odometry is t_0 + k h on the common grid).  It must have seen two consecutive ticks h
apart first: a time source with another step h is refused, by name.  A follower that has
finished its episodes reports :data:`~braitenberg_ros.model.contract.STEPPED_FOREVER_NS`;
one that leaves the graph is dropped.  A time source whose own episodes are done keeps
stepping (vehicle stopped, ``odom`` and ``/clock`` only) as fast as its followers until
every one has finished, and only then is it ``finished``.

*Never waiting for ever.*  A follower that does not report within ``lockstep_timeout`` is
left behind (logged); when the next tick reaches it with its step still unanswered, the
follower takes that step with the last command, a lockstep timeout in its own episode's
verdict (irreproducible), and it is waited for again once its report catches up.  A
follower that missed ticks (several at once) aborts its episode and starts the next at the
tick it has (the aborted one is marked as such).  A follower without a time source says
so, loudly after :data:`NO_TIME_SOURCE_WARN`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.constants import S_TO_NS
from rclpy.node import Node
from std_msgs.msg import Header

from ...model.contract import STEPPED, STEPPED_FOREVER_NS, TICK
from ..qos import TICK_QOS
from .episode_loop import EpisodeLoop

__all__ = ["NO_TIME_SOURCE_WARN", "Follower", "TimeSource"]

#: After this long [s] without a time source (or without a tick while a step is due) a
#: follower logs an error, and again every as long.
NO_TIME_SOURCE_WARN = 10.0
_CHECK = 0.05  # [s] period of the barrier's own timer (timeouts, graph)
_GRAPH_EVERY = 0.5  # [s]

Guard = Callable[[Callable[..., Any]], Callable[..., Any]]


def _ns(sec: int, nanosec: int) -> int:
    return int(sec) * S_TO_NS + int(nanosec)


class TimeSource:
    """The time source's side: publish ticks, wait for every joined follower's step.

    Parameters
    ----------
    node : Node
        The simulator (publishes ``/clock``).
    loop : EpisodeLoop
        Its episode loop; its ``barrier`` is set here.
    guard : callable
        Wraps callbacks (the node's :class:`~braitenberg_ros.nodes.spin.Guard`).
    lockstep_timeout : callable
        Returns the longest wait [s] for a follower's report.
    on_free : callable
        Called once the loop is done and no follower is left to step for.

    Attributes
    ----------
    followers : dict of str to int
        Joined follower (fully qualified name) -> stamp its last report says it is done
        through [ns].
    left_behind : int
        Reports given up on after ``lockstep_timeout`` (summed over followers).
    """

    def __init__(
        self,
        node: Node,
        loop: EpisodeLoop,
        guard: Guard,
        *,
        lockstep_timeout: Callable[[], float],
        on_free: Callable[[], None],
    ) -> None:
        self._node, self._loop, self._timeout, self._on_free = node, loop, lockstep_timeout, on_free
        self.pub_tick = node.create_publisher(Header, TICK, TICK_QOS)
        self._sub = node.create_subscription(Header, STEPPED, guard(self._on_report), TICK_QOS)
        self._msg = Header()
        self.followers: dict[str, int] = {}
        self._behind: dict[str, int] = {}  # follower -> the tick it was left behind at
        self.left_behind = 0
        self.last_tick: int | None = None
        self._since = 0.0  # steady time the current wait began [s]
        self._graph_at = 0.0
        self._free_sent = False
        loop.barrier = self._due
        node.create_timer(_CHECK, guard(self._check), clock=Clock(clock_type=ClockType.STEADY_TIME))

    @property
    def busy(self) -> bool:
        """Some joined follower has not finished: keep stepping for it."""
        return any(d < STEPPED_FOREVER_NS for d in self.followers.values())

    def tick(self, t_ns: int) -> None:
        """Publish the tick t (after ``/clock`` t), once per new sim time, if anyone listens."""
        if self.last_tick is not None and t_ns <= self.last_tick:
            return
        self.last_tick = t_ns
        self._since = time.monotonic()
        if self.pub_tick.get_subscription_count():
            self._msg.stamp.sec, self._msg.stamp.nanosec = divmod(t_ns, S_TO_NS)
            self.pub_tick.publish(self._msg)

    def _listed(self) -> None:
        """Name the joined, unfinished followers in the ticks (a follower starts at one)."""
        self._msg.frame_id = ",".join(
            sorted(f for f, d in self.followers.items() if d < STEPPED_FOREVER_NS)
        )

    def _waiting_for(self, t_ns: int) -> list[str]:
        return [f for f, done in self.followers.items() if done < t_ns and f not in self._behind]

    def _due(self, t_ns: int) -> None:
        self._proceed()

    def _proceed(self) -> None:
        """Take the due step (or an idle one for the followers) if nobody is waited for."""
        loop = self._loop
        if loop.due_ns is not None:
            if not self._waiting_for(loop.due_ns):
                loop.proceed()
        elif loop.done and self.busy:
            if not self._waiting_for(loop.now_ns):
                loop.idle()  # /clock, odom and the tick at t + h (vehicle stopped)
        if loop.done and not self.busy and not self._free_sent:
            self._free_sent = True
            self._on_free()

    def done(self) -> None:
        """Say the last episode ended: free now, or once the followers have finished."""
        self._proceed()

    def _on_report(self, msg: Header) -> None:
        who, done = msg.frame_id, _ns(msg.stamp.sec, msg.stamp.nanosec)
        log = self._node.get_logger()
        if who not in self.followers:
            log.info(
                f"follower {who} joined: stepping with it from the tick after "
                f"{done / S_TO_NS:.9f} s"
            )
        elif done >= STEPPED_FOREVER_NS > self.followers[who]:
            log.info(f"follower {who} has finished")
        self.followers[who] = max(done, self.followers.get(who, done))
        self._listed()
        if who in self._behind and (self.last_tick is None or done >= self.last_tick):
            del self._behind[who]
            log.warning(f"follower {who} has caught up: waiting for it again")
        self._proceed()

    def _check(self) -> None:
        now = time.monotonic()
        if now - self._graph_at > _GRAPH_EVERY:
            self._graph_at = now
            self._drop_gone()
        loop = self._loop
        t = loop.due_ns if loop.due_ns is not None else (loop.now_ns if loop.done else None)
        if t is not None and now - self._since > float(self._timeout()):
            late = self._waiting_for(t)
            for who in late:
                self._behind[who] = t
                self.left_behind += 1
                self._node.get_logger().warning(
                    f"follower {who} did not finish its step at {t / S_TO_NS:.9f} s within "
                    f"lockstep_timeout = {float(self._timeout()):g} s: going on without it "
                    "(its step becomes a lockstep timeout)",
                    throttle_duration_sec=2.0,
                )
        self._proceed()

    def _drop_gone(self) -> None:
        here = {
            f"{i.node_namespace.rstrip('/')}/{i.node_name}"
            for i in self._node.get_publishers_info_by_topic(STEPPED)
        }
        for who in [f for f in self.followers if f not in here]:
            if self.followers[who] < STEPPED_FOREVER_NS:
                self._node.get_logger().warning(f"follower {who} left the graph unfinished")
            del self.followers[who]
            self._behind.pop(who, None)
        self._listed()


class Follower:
    """A follower's side: step at the time source's ticks, report each step done.

    Parameters
    ----------
    node : Node
        The simulator (``publish_clock`` false).
    loop : EpisodeLoop
        Its episode loop; its ``barrier`` is set here.
    guard : callable
        Wraps callbacks.
    idle_when_done : bool
        After the last episode, keep publishing odometry at every tick (vehicle stopped).

    Attributes
    ----------
    error : str or None
        Why this follower refuses the time source (another step h), if it does.
    """

    def __init__(
        self, node: Node, loop: EpisodeLoop, guard: Guard, *, idle_when_done: bool
    ) -> None:
        self._node, self._loop, self._idle = node, loop, idle_when_done
        self._name = node.get_fully_qualified_name()
        self._pub = node.create_publisher(Header, STEPPED, TICK_QOS)
        self._sub = node.create_subscription(Header, TICK, guard(self._on_tick), TICK_QOS)
        self._msg = Header(frame_id=self._name)
        self.last_tick: int | None = None
        self._checked = False  # two consecutive ticks h apart seen
        self.error: str | None = None
        self.armed = False
        self._reset = False
        self._tick_at = self._born = time.monotonic()
        self._warned = 0.0
        loop.barrier = self.report
        node.create_timer(1.0, guard(self._check), clock=Clock(clock_type=ClockType.STEADY_TIME))

    # ---- start -------------------------------------------------------------------------
    def time_sources(self) -> list[str]:
        """Fully qualified names of the tick publishers in the graph."""
        return [
            f"{i.node_namespace.rstrip('/')}/{i.node_name}"
            for i in self._node.get_publishers_info_by_topic(TICK)
        ]

    def blockers(self) -> list[str]:
        """Return what the first episode waits for on the clock's side (empty: join)."""
        if self.error:
            return [self.error]
        sources = self.time_sources()
        if len(sources) != 1:
            return [
                f"one time source on {TICK} (a lockstep simulator with publish_clock "
                f"true; {len(sources)} now: {', '.join(sources) or 'none'})"
            ]
        if not self._sub.get_publisher_count() or not self._pub.get_subscription_count():
            return [f"{TICK} and {STEPPED} matched with {sources[0]}"]
        if not self._checked:
            return [f"two ticks of {sources[0]} (to check its step h)"]
        return []

    def begin(self) -> None:
        """Join (the start gate has passed): the first episode starts at the next tick."""
        self.armed = True
        self._send(self.last_tick or 0)

    def request_reset(self) -> str:
        """Reset: the next episode starts at the next tick."""
        self._reset = True
        return "a new episode starts at the next tick"

    # ---- reports -------------------------------------------------------------------------
    def _send(self, t_ns: int) -> None:
        self._msg.stamp.sec, self._msg.stamp.nanosec = divmod(
            min(t_ns, STEPPED_FOREVER_NS), S_TO_NS
        )
        self._pub.publish(self._msg)

    def report(self, t_ns: int) -> None:
        """Barrier hook: the step at ``t_ns`` is answered; say so."""
        self._send(t_ns)

    def finish(self) -> None:
        """Say the last episode ended: the time source need not wait for this one."""
        self._send(STEPPED_FOREVER_NS)

    # ---- ticks ---------------------------------------------------------------------------
    def _on_tick(self, msg: Header) -> None:
        t = _ns(msg.stamp.sec, msg.stamp.nanosec)
        prev, self._tick_at = self.last_tick, time.monotonic()
        if self.error is not None:  # refused (said once, and in the start gate's wait)
            return
        if prev is not None and t <= prev:
            return
        self.last_tick = t
        h = self._loop.step_ns
        if prev is not None and not self._checked:
            if t - prev != h:
                self.error = (
                    f"the time source {', '.join(self.time_sources())} steps "
                    f"{(t - prev) / S_TO_NS:g} s, this simulator h = {h / S_TO_NS:g} "
                    "s: every robot on one clock needs the same step"
                )
                self._node.get_logger().error(f"REFUSED: {self.error}")
                return
            self._checked = True
        if (
            self.armed
            and self.error is None
            and (self._loop.running or self._loop.done or self._name in msg.frame_id.split(","))
        ):
            self._step_to(t)  # (the first episode at the first tick that waits for this one)
        elif self.armed and self.error is None:
            self._send(t)  # joining: again, in case the first report was not yet matched

    def _step_to(self, t: int) -> None:
        loop, log = self._loop, self._node.get_logger()
        if self._reset or not (loop.running or loop.done):
            self._reset = False
            if loop.running or loop.done:
                loop.reset(at_ns=t)
            else:
                loop.start(at_ns=t)
            return
        if loop.done:
            if self._idle:
                loop.idle(at_ns=t)
            return
        gap = t - loop.now_ns
        if gap == loop.step_ns:
            if loop.pending_ns is not None:  # the time source went on without this one
                log.warning(
                    f"tick {t / S_TO_NS:.9f} s came before the answer to step "
                    f"{loop.k}: stepping with the last command (a lockstep timeout)",
                    throttle_duration_sec=2.0,
                )
                loop.timeout()
            loop.proceed()
        elif gap > loop.step_ns:
            log.error(
                f"ticks missed ({gap / loop.step_ns:g} steps at once): episode "
                f"{loop.index} is aborted, the next starts at {t / S_TO_NS:.9f} s"
            )
            loop.reset(at_ns=t)

    def _check(self) -> None:
        now = time.monotonic()
        quiet = now - (self._tick_at if self.armed else self._born)
        if quiet < NO_TIME_SOURCE_WARN or now - self._warned < NO_TIME_SOURCE_WARN:
            return
        why = [] if self.armed else self.blockers()
        if (self.armed and self._loop.done) or (not self.armed and not why):
            return
        self._warned = now
        what = "no tick from the time source" if self.armed else f"waiting for {'; '.join(why)}"
        self._node.get_logger().error(
            f"{what} for {quiet:.0f} s: this simulator (publish_clock false) steps only at "
            f"the ticks of a lockstep simulator with publish_clock true on {TICK}"
        )
