# SPDX-License-Identifier: Apache-2.0
"""The start handshake's readiness report: a latched ``<node>/ready`` DiagnosticArray.

A publisher seeing a subscriber as matched does not mean that the subscriber has matched
that publisher yet: DDS discovery completes each side on its own, and a reliable,
volatile reader ignores samples from a writer it does not know yet.  So a node that must
not miss anything (the recorder) reports its *own* side on ``~/ready``
(diagnostic_msgs/msg/DiagnosticArray, latched with :data:`~.qos.STATUS_QOS`): one
status whose key/values are ``ready`` (``true``/``false``) followed by every topic it
takes and the number of publishers its subscription is matched with.  It is re-published
whenever that changes.

Whoever starts publishing (the simulator's ``wait_for`` parameter) waits until every node
it names says ``ready = true`` (:func:`says_ready` reads a report).

Sequence of a recorded run (any start order)::

    recorder:   subscribe contract topics ---- matched all publishers --> ~/ready: true
    controller: subscribe sensors, publish cmd_vel (answers whatever arrives)
    simulator:  publishers up; wait for the controller (lockstep) and for every node in
                wait_for to say ready = true; only then publish episode 0
"""

from __future__ import annotations

from collections.abc import Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from ..qos import STATUS_QOS

__all__ = [
    "READY_KEY",
    "READY_TOPIC",
    "ReadinessReporter",
    "ready_report",
    "report_values",
    "says_ready",
    "values_say_ready",
]

#: The readiness report's topic (private name: ``/<namespace>/<node name>/ready``).
READY_TOPIC = "~/ready"
#: The key/value saying whether the node is ready (``true`` / ``false``).
READY_KEY = "ready"


def ready_report(
    node_name: str, ready: bool, matched: Mapping[str, int], stamp: object | None = None
) -> DiagnosticArray:
    """Build the report of ``node_name`` (fully qualified): ``ready``, per-topic counts."""
    msg = DiagnosticArray()
    if stamp is not None:
        msg.header.stamp = stamp
    values = [KeyValue(key=READY_KEY, value="true" if ready else "false")]
    values += [KeyValue(key=k, value=str(v)) for k, v in matched.items()]
    waiting = [k for k, v in matched.items() if v == 0]
    msg.status = [
        DiagnosticStatus(
            level=DiagnosticStatus.OK if ready else DiagnosticStatus.WARN,
            name=f"{node_name}: ready",
            hardware_id=node_name,
            message="every topic matched"
            if ready
            else "waiting for publishers of " + (", ".join(waiting) or "every topic"),
            values=values,
        )
    ]
    return msg


def says_ready(msg: DiagnosticArray) -> bool:
    """Whether a readiness report says ``ready = true`` (a report without the key: no)."""
    return values_say_ready(report_values(msg))


def values_say_ready(values: Mapping[str, str]) -> bool:
    """:func:`says_ready` of a report already read with :func:`report_values`."""
    return values.get(READY_KEY, "").strip().lower() == "true"


def report_values(msg: DiagnosticArray) -> dict[str, str]:
    """Return the key/values of a readiness report: ``ready``, the matched count per topic."""
    return {kv.key: kv.value for status in msg.status for kv in status.values}


class ReadinessReporter:
    """Publish a node's latched ``~/ready`` whenever its state changes.

    Parameters
    ----------
    node : rclpy.node.Node
        The reporting node.
    """

    def __init__(self, node: Node) -> None:
        self._node = node
        self._pub = node.create_publisher(DiagnosticArray, READY_TOPIC, STATUS_QOS)
        self._last: tuple[bool, dict[str, int]] | None = None

    def update(self, ready: bool, matched: Mapping[str, int]) -> None:
        """Publish ``ready`` and the matched counts unless they are what was last sent."""
        state = (bool(ready), dict(matched))
        if state == self._last:
            return
        self._last = state
        self._pub.publish(
            ready_report(
                self._node.get_fully_qualified_name(),
                state[0],
                state[1],
                self._node.get_clock().now().to_msg(),
            )
        )
