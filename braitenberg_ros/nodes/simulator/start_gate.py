# SPDX-License-Identifier: Apache-2.0
"""The simulator's start gate: whom it waits for before the first episode.

DDS matches each side of a topic on its own discovery: a reader that counts a writer does
not mean the writer counts the reader, and a node whose command publisher is in the graph
may not have created its sensor subscriptions yet (a recorder's subscriptions then make
the sensor writers' counts look right).  A sample written before both sides are matched
is never delivered (volatile durability): a lost lockstep pair times out, a lost odometry
message leaves an episode incomplete in the bag.  So the gate holds the first episode until

* every node named in ``wait_for`` says ``ready = true`` on its latched ``<name>/ready``
  (the recorder's side: each of its readers matched with the publishers it sees), and the
  simulator's graph shows that node subscribed to each of the simulator's topics its
  report lists (so that the check below counts its readers);
* each of the simulator's writers is matched with every subscription of its type and a
  compatible QoS that the graph shows on its topic (the simulator's side);
* no rival publishes the simulator's topics (:meth:`.watch.GraphWatch.conflicting`);
* lockstep: exactly one node publishes ``cmd_vel_stamped``, the simulator's reader is
  matched with it, the graph shows it subscribed to both sensor topics, and its own
  latched ``~/ready`` (:class:`~.controller.ControllerNode` reports it) says ``true`` with
  its ``cmd_vel_stamped`` writer matched: the controller's side.  A controller that
  publishes no ``~/ready`` (not this package's) is waited for :data:`READY_GRACE` seconds
  and then taken as it is, with a warning: its first answer may miss the lockstep timeout.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.publisher import Publisher

from ..protocol.readiness import report_values, values_say_ready
from ..qos import STATUS_QOS, qos_compatible
from .graph_watch import GraphWatch

__all__ = ["READY_GRACE", "StartGate", "StartTimeout"]

#: How long [s] a controller without a ``~/ready`` report is waited for.
READY_GRACE = 2.0


class StartTimeout(RuntimeError):
    """The simulator waited ``start_timeout`` for the graph and gave up.

    Either the first episode could not start (the gate's blockers), or, ``during`` an
    episode, answers were withheld that long because several nodes answered or published
    its sensor topics.  The message names each blocker still there (what the simulator
    waited for and, where the graph tells, the node holding it); ``blockers`` lists them.
    """

    def __init__(
        self, node: str, timeout: float, blockers: Sequence[str], *, during: str | None = None
    ) -> None:
        self.blockers = tuple(blockers)
        what = f"{during}: answers withheld for" if during else "no episode started within"
        super().__init__(
            f"{node}: {what} start_timeout = {timeout:g} s; still waiting for: "
            f"{'; '.join(self.blockers)} (docs/ros.md, 'When a node fails')"
        )


class StartGate:
    """Why the simulator's first episode cannot start yet (see the module docstring).

    Parameters
    ----------
    node : Node
        The simulator.
    watch : GraphWatch
        Its graph watch (rivals are noted there as intruders).
    wait_for : iterable of str
        Nodes whose ``<name>/ready`` must say ``true``.
    writers : sequence of Publisher
        The simulator's publishers.
    lockstep : tuple or None
        ``(sub_cmd, pub_r, pub_l)``: the ``cmd_vel_stamped`` subscription and the sensor
        publishers, in lockstep mode; None in realtime.
    guard : callable
        Wraps the report callbacks (the node's :class:`~._main.Guard`).

    Attributes
    ----------
    named : tuple of str
        The ``wait_for`` nodes.
    unconfirmed : str or None
        A controller taken without a report (after :data:`READY_GRACE`).
    """

    def __init__(
        self,
        node: Node,
        watch: GraphWatch,
        wait_for: Iterable[str],
        writers: Sequence[Publisher],
        lockstep: tuple[Any, Any, Any] | None,
        guard: Callable[[Callable[..., Any]], Callable[..., Any]],
    ) -> None:
        self._node, self._watch, self._lockstep, self._guard = node, watch, lockstep, guard
        # each writer with its type's graph name (``pkg/msg/Type``)
        self._writers = [
            (p, f"{p.msg_type.__module__.split('.')[0]}/msg/{p.msg_type.__name__}") for p in writers
        ]
        self._reports: dict[str, dict[str, str]] = {}
        self._reporters: dict[str, str] = {}  # key -> the reporting node (fully qualified)
        self.named = tuple(wait_for)
        for name in self.named:
            self._listen(name, f"{name.rstrip('/')}/ready")
        self._seen: dict[str, float] = {}  # answering node -> first seen [steady s]
        self.unconfirmed: str | None = None

    def _listen(self, key: str, topic: str) -> None:
        self._reports[key] = {}
        self._node.create_subscription(
            DiagnosticArray,
            topic,
            self._guard(lambda msg, k=key: self._on_report(k, msg)),
            STATUS_QOS,
        )

    def _on_report(self, key: str, msg: DiagnosticArray) -> None:
        self._reports[key] = report_values(msg)
        self._reporters[key] = msg.status[0].hardware_id if msg.status else ""

    def _ready(self, key: str) -> bool:
        return values_say_ready(self._reports[key])

    def blockers(self) -> list[str]:
        """Return what the first episode waits for (empty: it can start)."""
        why = [f"{n}/ready" for n in self.named if not self._ready(n)]
        why += [w for n in self.named if self._ready(n) for w in self._unseen_readers(n)]
        why += self._unmatched_writers()
        rivals = self._watch.conflicting(blocking=True)
        self._watch.note(rivals)
        why += sorted(rivals)
        if self._lockstep is not None:
            why += self._controller()
        return why

    def _unseen_readers(self, key: str) -> list[str]:
        """List the reporter's subscriptions to our topics (report keys) not in our graph.

        Its readers may see our writers before our participant has their announcement;
        until it has, ``_unmatched_writers`` could not count them.
        """
        fq = self._reporters.get(key, "")
        ours = {p.topic_name for p, _ in self._writers}
        missing = [
            t
            for t in self._reports[key]
            if t in ours and fq not in self._watch.nodes(t, subscribers=True)
        ]
        return [f"{fq} subscribed to {' and '.join(missing)}"] if missing else []

    def _unmatched_writers(self) -> list[str]:
        out = []
        for p, kind in self._writers:
            seen = sum(
                i.topic_type == kind and qos_compatible(i.qos_profile, [p.qos_profile])
                for i in self._node.get_subscriptions_info_by_topic(p.topic_name)
            )
            matched = p.get_subscription_count()
            if matched < seen:
                out.append(f"{p.topic_name} matched with {matched} of {seen} subscriptions")
        return out

    def _controller(self) -> list[str]:
        sub_cmd, pub_r, pub_l = self._lockstep  # type: ignore[misc]
        answerers = self._watch.nodes(sub_cmd.topic_name)
        n = sub_cmd.get_publisher_count()
        if n != 1 or len(answerers) != 1:
            who = f": {', '.join(answerers)}" if answerers else ""
            return [f"one controller on sensors/* and {sub_cmd.topic_name} ({n} answering{who})"]
        fq = answerers[0]
        missing = [
            p.topic_name
            for p in (pub_r, pub_l)
            if fq not in self._watch.nodes(p.topic_name, subscribers=True)
        ]
        if missing:
            return [f"{fq} subscribed to {' and '.join(missing)}"]
        if fq not in self._seen:
            self._seen[fq] = time.monotonic()
            self._listen(fq, f"{fq}/ready")
        if self._ready(fq) and int(self._reports[fq].get(sub_cmd.topic_name, "0")) > 0:
            return []
        if self._watch.nodes(f"{fq}/ready"):
            return [f"{fq}/ready"]  # it reports: wait for its side of discovery
        if time.monotonic() - self._seen[fq] < READY_GRACE:
            return [f"{fq}/ready (or {READY_GRACE:g} s)"]
        self.unconfirmed = fq
        return []
